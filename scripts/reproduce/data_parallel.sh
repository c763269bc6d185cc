#!/usr/bin/env bash
# Data-parallel training on 1, 2 and 4 MPI ranks over loopback TCP, one thread per rank, beside one
# process on 1 and on all threads: the step time and the gradients' all-reduce per step, for the
# instruction model (batch 64 of R2R) and the demo detector (batch 4 of generated views). On a
# 2-core machine expect little speed-up: the point is the all-reduce's cost.
#   apt-get install openmpi-bin libopenmpi-dev libclang-dev
#   cargo build --release --features mpi
#   R2R=../shared/data/r2r scripts/reproduce/data_parallel.sh
# Writes results/parallel/loopback.txt.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
r2r="${R2R:-../shared/data/r2r}"
work="${WORK:-runs/data_parallel}"
out=results/parallel
mkdir -p "$out" "$work"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
mpi=(mpirun --oversubscribe --mca btl self,tcp --mca btl_tcp_if_include lo)

# A small R2R: the first 640 training paths (1,920 pairs: 30 steps of 64), 20 val_seen paths.
python3 - "$r2r" "$work/r2r" <<'PY'
import json, os, sys
src, dst = sys.argv[1], sys.argv[2]
os.makedirs(dst, exist_ok=True)
for split, n in [("train", 640), ("val_seen", 20)]:
    with open(os.path.join(src, f"R2R_{split}.json")) as f:
        entries = json.load(f)[:n]
    with open(os.path.join(dst, f"R2R_{split}.json"), "w") as f:
        json.dump(entries, f)
PY
python3 - configs/nmt_attention_cosine.json "$work/nmt.json" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))
c["train"]["epochs"] = 1
json.dump(c, open(sys.argv[2], "w"), indent=2)
PY

# The demo detector's configuration at batch 4, 12 steps, on two generated houses.
"$bin" world --out "$work/world" --seed 11 --houses 2 --config configs/world_short_edges.json >/dev/null
scan=$(head -1 "$work/world/scans.txt")
python3 - configs/detector_demo.json "$work/detector.json" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))
c["train"].update(batch_size=4, steps=12, log_every=12, checkpoint_every=12, warmup_steps=2)
json.dump(c, open(sys.argv[2], "w"), indent=2)
PY

# Seconds a step: metrics.csv's last `seconds` over the steps.
last_seconds() { tail -1 "$1/metrics.csv" | awk -F, '{print $NF}'; }

run_case() {
  local name=$1; shift
  rm -rf "$work/run_$name"
  local t0 t1
  t0=$(date +%s.%N)
  "$@" >"$work/log_$name.txt" 2>&1
  t1=$(date +%s.%N)
  local reduce
  reduce=$(grep -o "took [0-9.]* ms a step" "$work/log_$name.txt" | head -1 || true)
  echo "$name: wall $(echo "$t1 - $t0" | bc) s, metrics seconds $(last_seconds "$work/run_$name") ${reduce:+(all-reduce $reduce)}"
}

{
  echo "# $(date -u +%F), $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p'), $("${mpi[0]}" --version | head -1)"
  for round in 1 2; do
    echo "## round $round: train-nmt, 30 steps of 64 (seconds: the epoch with its 60-pair validation)"
    nmt=(train-nmt --config "$work/nmt.json" --r2r "$work/r2r")
    run_case "nmt_1proc_1thread" "$bin" --threads 1 "${nmt[@]}" --out "$work/run_nmt_1proc_1thread"
    run_case "nmt_1proc_2threads" "$bin" --threads 2 "${nmt[@]}" --out "$work/run_nmt_1proc_2threads"
    for np in 2 4; do
      run_case "nmt_${np}ranks" "${mpi[@]}" -np "$np" "$bin" --threads 1 "${nmt[@]}" --out "$work/run_nmt_${np}ranks"
    done
    echo "## round $round: train-detector, 12 steps of 4 images (seconds: the 12 steps)"
    det=(train-detector --config "$work/detector.json" --coco "$work/world/$scan/views_coco.json" --images "$work/world/$scan/views")
    run_case "det_1proc_1thread" "$bin" --threads 1 "${det[@]}" --out "$work/run_det_1proc_1thread"
    run_case "det_1proc_2threads" "$bin" --threads 2 "${det[@]}" --out "$work/run_det_1proc_2threads"
    for np in 2 4; do
      run_case "det_${np}ranks" "${mpi[@]}" -np "$np" "$bin" --threads 1 "${det[@]}" --out "$work/run_det_${np}ranks"
    done
  done
} 2>&1 | tee "$out/loopback.txt"

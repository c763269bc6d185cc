#!/usr/bin/env bash
# Trains the demo detector from nothing (a small ResNet-FPN Mask R-CNN at 360x480, photometric,
# scale and crop augmentation, repeat-factor sampling) on the views of 48 one-storey and 12
# two-storey houses rendered as the world renders them by default (`real` capture, 512-pixel faces,
# 640x480 views; seeds 1000.. and 1100..), drawn with configs/world_short_edges.json (the shipped
# detector's training houses) and copies it to models/detector/. It also renders the 3
# houses it never sees (seeds 2000..) that scripts/reproduce/detector.sh scores it on
# (`TRAIN=1 scripts/reproduce/detector.sh` does both), and 3 more (seeds 3000..) that each phase
# and inference setting was chosen on before the test houses saw it.
# Four phases, as the shipped model was trained: 12,000 steps along a cosine from lr 0.005
# (configs/detector_demo_real.json, in $RUN), then 8,000 more resumed from its last checkpoint
# along the cosine of a 20,000-step schedule, which restarts at 0.0018
# (configs/detector_demo_real_20k.json, in $RUN-phase2), then 16,000 more along the cosine of a
# 36,000-step schedule, restarting at 0.0021 (configs/detector_demo_real_36k.json, in
# $RUN-phase3), then 12,000 more along the cosine of a 48,000-step schedule, restarting at
# 0.00074 (configs/detector_demo_real_48k.json, in $RUN-phase4; the last two configurations turn
# on the flip and 1,000 / 600 proposals at test time). PHASES="<config> <config> ..."
# names others; phase k (k > 1) runs in $RUN-phase<k> from the last checkpoint of the phase before.
#   scripts/train/train_demo_detector.sh                                   # one process
#   NP=2 BIN=target/release/wayfinder scripts/train/train_demo_detector.sh # 2 MPI ranks
# Time on the 2-core machine (docs/RESULTS.md, "The demo detector for real captures"): about 25
# minutes for the views, then 48,000 steps at 0.7-0.95 s a step on 2 MPI ranks of one thread
# (about 11 hours when nothing else runs: 2.7 for the first phase, 1.8 for the second, 4 for the
# third, 2.7 for the fourth). NP > 1 needs a build with `--features mpi`; on 2 cores two ranks of
# one thread step 1.2-1.3x faster than one process of two threads (README, "On a cluster"). A
# killed run continues from its last checkpoint when the script runs again. The last checkpoint
# also ships (models/detector/checkpoint-*): CONTINUE=1 PHASES=<a config with more steps> trains
# on from it, in $RUN.
# Writes $RUN, $RUN-phase2, ... (checkpoints, metrics.csv, curves.png, model.bpk) and
# models/detector/.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
phases="${PHASES:-configs/detector_demo_real.json configs/detector_demo_real_20k.json configs/detector_demo_real_36k.json configs/detector_demo_real_48k.json}"
data="${DATA:-runs/detector_real_data}"
run="${RUN:-runs/detector_real}"
np="${NP:-1}"
[ -x "$bin" ] || cargo build --release --quiet
world() { # folder seed houses storeys
  [ -f "$1/scans.txt" ] || "$bin" world --out "$1" --seed "$2" --houses "$3" --storeys "$4" \
    --config configs/world_short_edges.json
}
world "$data/train/one" 1000 "${HOUSES:-48}" 1
world "$data/train/two" 1100 "${TWO_STOREY:-12}" 2
world "$data/test" 2000 3 1
world "$data/val" 3000 3 1
# One COCO file per split (image ids made unique, file names relative to the split's folder).
[ -f "$data/train/coco.json" ] || python3 scripts/train/merge_coco.py "$data/train" one two
[ -f "$data/test/coco.json" ] || python3 scripts/train/merge_coco.py "$data/test"
[ -f "$data/val/coco.json" ] || python3 scripts/train/merge_coco.py "$data/val"
if [ -n "${CONTINUE:-}" ] && ! ls "$run"/checkpoint-* >/dev/null 2>&1; then
  mkdir -p "$run"
  cp -r models/detector/checkpoint-* "$run"/
fi
launch=()
threads=()
if [ "$np" -gt 1 ]; then
  # One machine's ranks over loopback TCP (a cluster's launcher: README, "On a cluster").
  [ "$(id -u)" = 0 ] && export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
  launch=(mpirun --oversubscribe --mca btl self,tcp --mca btl_tcp_if_include lo -np "$np")
  threads=(--threads 1)
fi
last="" # the run folder of the phase before
k=0
for config in $phases; do
  k=$((k + 1))
  dir="$run"
  if [ -n "$last" ]; then
    dir="$run-phase$k"
    if ! ls "$dir"/checkpoint-* >/dev/null 2>&1; then
      mkdir -p "$dir"
      cp -r "$(ls -d "$last"/checkpoint-* | tail -1)" "$dir"/
    fi
  fi
  resume=()
  ls "$dir"/checkpoint-* >/dev/null 2>&1 && resume=(--resume)
  "${launch[@]}" "$bin" "${threads[@]}" train-detector --config "$config" \
    --coco "$data/train/coco.json" --images "$data/train" --out "$dir" "${resume[@]}"
  last="$dir"
done
run="$last"
mkdir -p models/detector
cp "$run/config.json" models/detector/config.json
cp "$run/model.bpk" "$run/metrics.csv" "$run/curves.png" models/detector/
rm -rf models/detector/checkpoint-*
# The last checkpoint (model, the optimiser's momentum, the step): enough to train on.
cp -r "$(ls -d "$run"/checkpoint-* | tail -1)" models/detector/
echo "shipped to models/detector/; scripts/reproduce/detector.sh scores it"

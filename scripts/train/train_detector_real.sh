#!/usr/bin/env bash
# Trains the demo detector for real captures (issue 26; configs/detector_demo_real.json: the demo's
# small ResNet-FPN Mask R-CNN at 360x480, a cosine schedule, photometric, scale and crop
# augmentation, repeat-factor sampling) on the views of 48 one-storey and 12 two-storey houses
# rendered `real` (seeds 1000.. and 1100..; the world's defaults: 512-pixel faces, 640x480 views),
# then scores it on 3 houses it never saw (seeds 2000..) as they are and degraded further
# (`eval-detector --degrade`). A killed run continues from its last checkpoint when the script
# runs again.
#   scripts/train/train_detector_real.sh
#   NP=2 BIN=runs/bin/wayfinder-mpi scripts/train/train_detector_real.sh   # 2 MPI ranks
# (NP > 1 needs a build with `--features mpi`; on 2 cores two ranks of one thread each step
# 1.4-1.5x faster than one process of two threads, README "On a cluster".)
# Writes $RUN (checkpoints, metrics.csv, curves.png, model.bpk) and $RUN/scores{,-degraded}.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
config="${CONFIG:-configs/detector_demo_real.json}"
data="${DATA:-runs/detector_real_data}"
run="${RUN:-runs/detector_real}"
np="${NP:-1}"
[ -x "$bin" ] || cargo build --release --quiet
world() { # folder seed houses storeys
  [ -f "$1/scans.txt" ] || "$bin" world --out "$1" --seed "$2" --houses "$3" --storeys "$4"
}
world "$data/train/one" 1000 "${HOUSES:-48}" 1
world "$data/train/two" 1100 "${TWO_STOREY:-12}" 2
world "$data/test" 2000 3 1
# One COCO file per split (image ids made unique, file names relative to the split's folder).
[ -f "$data/train/coco.json" ] || python3 scripts/train/merge_coco.py "$data/train" one two
[ -f "$data/test/coco.json" ] || python3 scripts/train/merge_coco.py "$data/test"
resume=()
ls "$run"/checkpoint-* >/dev/null 2>&1 && resume=(--resume)
launch=()
if [ "$np" -gt 1 ]; then
  # One machine's ranks over loopback TCP (a cluster's launcher: README, "On a cluster").
  [ "$(id -u)" = 0 ] && export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
  launch=(mpirun --oversubscribe --mca btl self,tcp --mca btl_tcp_if_include lo -np "$np")
  threads=(--threads 1)
else
  threads=()
fi
"${launch[@]}" "$bin" "${threads[@]}" train-detector --config "$config" \
  --coco "$data/train/coco.json" --images "$data/train" --out "$run" "${resume[@]}"
for kind in plain degraded; do
  flag=(); [ "$kind" = degraded ] && flag=(--degrade)
  out="$run/scores.json"; [ "$kind" = degraded ] && out="$run/scores-degraded.json"
  "$bin" eval-detector --config "$run/config.json" --weights "$run/model.bpk" \
    --coco "$data/test/coco.json" --images "$data/test" "${flag[@]}" --out "$out"
done

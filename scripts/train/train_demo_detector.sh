#!/usr/bin/env bash
# Trains the demo detector (configs/detector_demo.json: a small ResNet-FPN Mask R-CNN at 240x320) on
# the views of generated houses (seeds 1000.., 320x240 views), evaluates it on houses it never saw
# (seeds 2000..), and copies it to models/detector/. A killed run continues from its last checkpoint
# when the script runs again. The last checkpoint (model, optimizer and state) ships in
# models/detector/checkpoint-*/, so a later session can train on: raise `steps` and the milestones in
# configs/detector_demo.json, then
#   CONTINUE=1 scripts/train/train_demo_detector.sh
#   HOUSES=12 scripts/train/train_demo_detector.sh
# The shipped model is one run from scratch with the config as it is now (6,000 steps, warm-up 200,
# drops at 5,500 and 5,850); its time and AP are in docs/RESULTS.md (Detector).
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
# THREADS=1 leaves the other core to a second training run.
threads=(); [ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")
houses="${HOUSES:-12}"
data="${DATA:-runs/detector_data}"
run="${RUN:-runs/detector_demo}"
[ -x "$bin" ] || cargo build --release --quiet
for split in train test; do
  seed=$([ "$split" = train ] && echo 1000 || echo 2000)
  n=$([ "$split" = train ] && echo "$houses" || echo 3)
  [ -f "$data/$split/scans.txt" ] || "$bin" world --out "$data/$split" --seed "$seed" --houses "$n" --face-size 256 --view-size 320x240
  # One COCO file over every house of the split (image ids made unique per house).
  python3 scripts/train/merge_coco.py "$data/$split"
done
resume=()
if [ -n "${CONTINUE:-}" ] && ! ls "$run"/checkpoint-* >/dev/null 2>&1; then
  mkdir -p "$run"
  cp -r models/detector/checkpoint-* "$run"/
fi
ls "$run"/checkpoint-* >/dev/null 2>&1 && resume=(--resume)
"$bin" "${threads[@]}" train-detector --config configs/detector_demo.json --coco "$data/train/coco.json" --images "$data/train" --out "$run" "${resume[@]}"
mkdir -p models/detector
cp "$run/config.json" models/detector/config.json
cp "$run/model.bpk" "$run/metrics.csv" "$run/curves.png" models/detector/
rm -rf models/detector/checkpoint-*
cp -r "$(ls -d "$run"/checkpoint-* | tail -1)" models/detector/
"$bin" eval-detector --config models/detector/config.json --weights models/detector/model.bpk --coco "$data/test/coco.json" --images "$data/test"

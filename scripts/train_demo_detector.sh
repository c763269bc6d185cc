#!/usr/bin/env bash
# Trains the demo detector (configs/detector_demo.json: a small ResNet-FPN Mask R-CNN at 240x320) on
# the views of generated houses (seeds 1000.., 320x240 views), evaluates it on houses it never saw
# (seeds 2000..), and copies it to models/detector/. A killed run continues from its last checkpoint
# when the script runs again. The last checkpoint (model, optimizer and state) ships in
# models/detector/checkpoint-*/, so a later session can train on: raise `steps` and the milestones in
# configs/detector_demo.json, then
#   CONTINUE=1 scripts/train_demo_detector.sh
#   HOUSES=12 scripts/train_demo_detector.sh
# The shipped model is one run from scratch with the config as it is now (6,000 steps, warm-up 200,
# drops at 5,500 and 5,850): 3,375 s of training (56 minutes; 58 with the merge and the evaluation)
# on 2 cores, 2026-12-17 evening, 0.46-0.55 s a step on a quiet machine (0.70 while a cargo build
# shared it); box AP 0.155 and mask AP 0.150 on the unseen houses. The build before the host
# RoIAlign and max-pool training operations ran the same schedule in 96 minutes
# (results/detector/scratch/, box AP 0.149).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${BIN:-target/debug/wayfinder}"
# THREADS=1 leaves the other core to a second training run.
threads=(); [ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")
houses="${HOUSES:-12}"
data="${DATA:-runs/detector_data}"
run="${RUN:-runs/detector_demo}"
[ -x "$bin" ] || cargo build --quiet
for split in train test; do
  seed=$([ "$split" = train ] && echo 1000 || echo 2000)
  n=$([ "$split" = train ] && echo "$houses" || echo 3)
  [ -f "$data/$split/scans.txt" ] || "$bin" world --out "$data/$split" --seed "$seed" --houses "$n" --face-size 256 --view-size 320x240
  # One COCO file over every house of the split (image ids made unique per house).
  python3 scripts/merge_coco.py "$data/$split"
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

#!/usr/bin/env bash
# The demo detector's COCO box and mask AP on generated houses it never saw (seeds 2000..), and a
# picture of its detections on one view. TRAIN=1 first retrains it (scripts/train/train_demo_detector.sh,
# 45-70 minutes on 2 cores); otherwise the shipped models/detector is evaluated.
#   BIN=target/release/wayfinder scripts/reproduce/detector.sh
# Writes results/detector/{scores.json, table.md, detections.png, detections.json, curves.png}.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
data="${DATA:-runs/detector_data}"
out=results/detector
mkdir -p "$out"
if [ -n "${TRAIN:-}" ]; then
  BIN="$bin" scripts/train/train_demo_detector.sh
fi
if [ ! -f "$data/test/scans.txt" ]; then
  "$bin" world --out "$data/test" --seed 2000 --houses 3 --face-size 256 --view-size 320x240
fi
if [ ! -f "$data/test/coco.json" ]; then
  # One COCO file over the three test houses (as scripts/train/train_demo_detector.sh writes it).
  python3 scripts/train/merge_coco.py "$data/test"
fi
"$bin" eval-detector --config models/detector/config.json --weights models/detector/model.bpk \
  --coco "$data/test/coco.json" --images "$data/test" --json > "$out/scores.json"
scan=$(head -1 "$data/test/scans.txt")
view=$(ls "$data/test/$scan/views" | sed -n 5p)
"$bin" detect --config models/detector/config.json --weights models/detector/model.bpk \
  --image "$data/test/$scan/views/$view" --out "$out/detections.json" --overlay "$out/detections.png" >/dev/null
cp models/detector/curves.png "$out/curves.png"
python3 - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]
s = json.load(open(os.path.join(out, "scores.json")))
names = ["AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large"]
lines = ["| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
for kind, key in [("box", "bbox"), ("mask", "segm")]:
    lines.append(f"| {kind} | " + " | ".join("%.3f" % v for v in s[key][:6]) + " |")
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
print(f"{s.get('images', '?')} images of 3 unseen houses")
print("\n".join(lines))
PY

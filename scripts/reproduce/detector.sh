#!/usr/bin/env bash
# The demo detector's COCO box and mask AP, with a row per class, on the views of 3 houses it never
# saw (seeds 2000..) rendered as the world renders them by default (`real` capture, 640x480 views; the viewpoints of
# configs/world_short_edges.json, as the training houses'),
# as they are and degraded further (`eval-detector --degrade`: exposure x0.8-1.2, noise, JPEG 85),
# and a picture of its detections on one view. TRAIN=1 first retrains it from nothing
# (scripts/train/train_demo_detector.sh, about 11 hours on 2 cores); otherwise the shipped
# models/detector is evaluated.
#   BIN=target/release/wayfinder scripts/reproduce/detector.sh
# Writes results/detector/{scores.json, scores-degraded.json, table.md, detections.png,
# detections.json, curves.png}.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
data="${DATA:-runs/detector_real_data}"
out=results/detector
mkdir -p "$out"
if [ -n "${TRAIN:-}" ]; then
  BIN="$bin" DATA="$data" scripts/train/train_demo_detector.sh
fi
[ -f "$data/test/scans.txt" ] || "$bin" world --out "$data/test" --seed 2000 --houses 3 \
  --config configs/world_short_edges.json
# One COCO file over the three test houses (as scripts/train/train_demo_detector.sh writes it).
[ -f "$data/test/coco.json" ] || python3 scripts/train/merge_coco.py "$data/test"
for kind in plain degraded; do
  flag=(); name=scores
  [ "$kind" = degraded ] && flag=(--degrade) && name=scores-degraded
  "$bin" eval-detector --config models/detector/config.json --weights models/detector/model.bpk \
    --coco "$data/test/coco.json" --images "$data/test" "${flag[@]}" --out "$out/$name.json" >/dev/null
done
# A living room of the second test house (its views are the same on every machine), at the
# mapper's score threshold.
view="${VIEW:-GKqpuTy89Fq/views/c23bafe4d8d1f463408315c4f97ef63c_3.jpg}"
"$bin" detect --config models/detector/config.json --weights models/detector/model.bpk \
  --image "$data/test/$view" --out "$out/detections.json" --overlay "$out/detections.png" --score 0.5 >/dev/null
cp models/detector/curves.png "$out/curves.png"
python3 - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]
plain = json.load(open(os.path.join(out, "scores.json")))
degraded = json.load(open(os.path.join(out, "scores-degraded.json")))
names = ["AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large"]
lines = ["| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
for label, s in [("", plain), (", degraded", degraded)]:
    for kind, key in [("box", "bbox"), ("mask", "segm")]:
        lines.append(f"| {kind}{label} | " + " | ".join("%.3f" % v for v in s[key][:6]) + " |")
# The classes the guide names most, then the rest with ground truth in these views.
guide = ["door-stuff", "window-other", "window-blind", "bed", "couch", "table", "dining table",
         "chair", "toilet", "sink", "refrigerator", "stairs"]
rows = {c["name"]: c for c in plain["per_class"]}
rows_d = {c["name"]: c for c in degraded["per_class"]}
lines += ["", "| class | box AP | box AP50 | mask AP | mask AP50 | box AP50 degraded |",
          "|---|---|---|---|---|---|"]
order = [n for n in guide if n in rows] + sorted(n for n in rows if n not in guide)
for n in order:
    c = rows[n]
    if c["box_ap50"] < 0:
        continue  # no ground truth of this class in these views
    lines.append(f"| {n} | {c['box_ap']:.3f} | {c['box_ap50']:.3f} | {c['mask_ap']:.3f} | "
                 f"{c['mask_ap50']:.3f} | {rows_d[n]['box_ap50']:.3f} |")
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
print(f"{plain.get('images', '?')} views of 3 unseen houses")
print("\n".join(lines))
PY

#!/usr/bin/env bash
# The guide (thesis chapter 4) measured: for 30 seeded start/goal pairs over the 5 generated houses
# of mapping_5_1.sh, the share of instructions that name only objects truly visible (annotated) along
# the path, the share of routes that walk only true edges, and the guide latency; keywords from the
# annotations (the oracle) and from the shipped detector's detections, on each house's own graph and
# on the graphs mapped with the thesis's rule and ours. Then the demo's three routes.
#   BIN=target/release/wayfinder scripts/reproduce/guide.sh
# Needs results/mapping from mapping_5_1.sh (run first with SOURCES="annotations detector").
# Measured on the short-edge world, the default until 2026-12-25 (configs/world_short_edges.json),
# whose houses mapping_5_1.sh draws.
# Writes results/guide/{eval.csv, table.md, eval.<objects>.<map>.json, demo.txt,
# tqu3DYY6qxt_route_{1,2,3}.{png,json}}.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
maps="${MAPS:-results/mapping}"
out="${OUT:-results/guide}"
world="$maps/world"
if [ ! -f "$world/scans.txt" ]; then
  echo "no $world: run scripts/reproduce/mapping_5_1.sh first" >&2
  exit 1
fi
mkdir -p "$out"
echo "objects,map,summary" > "$out/eval.csv"
for objects in annotations detector; do
  for map in own thesis ours; do
    args=(eval-guide --scans "$world" --objects "$objects" --pairs 30 --seed 0 --out "$out/eval.$objects.$map.json")
    # Our rule uses no objects: one map for both sources.
    case "$map" in
      thesis) args+=(--map "$maps/{scan}.thesis.$objects.json") ;;
      ours) args+=(--map "$maps/{scan}.ours.none.json") ;;
    esac
    summary=$("$bin" "${args[@]}" 2>/dev/null | tail -1)
    echo "$objects,$map,\"$summary\"" >> "$out/eval.csv"
    echo "$objects / $map: $summary"
  done
done
python3 - "$out" <<'PY'
import json, os, statistics, sys
out = sys.argv[1]
lines = ["| keywords from | graph walked | instructions naming only visible objects | routes on true edges only | latency median (max) |",
         "|---|---|---|---|---|"]
names = {"own": "the house's own", "thesis": "mapped, thesis's rule", "ours": "mapped, our rule"}
for objects in ["annotations", "detector"]:
    for m in ["own", "thesis", "ours"]:
        recs = json.load(open(os.path.join(out, f"eval.{objects}.{m}.json")))
        n = len(recs)
        vis = sum(r["all_visible"] for r in recs)
        trav = sum(r["traversable"] for r in recs)
        lat = sorted(r["seconds"] * 1e3 for r in recs)
        lines.append(f"| {'detections' if objects == 'detector' else 'annotations'} | {names[m]} | {vis}/{n} | {trav}/{n} | {lat[len(lat) // 2]:.0f} ms ({lat[-1]:.0f} ms) |")
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
# The demo's three routes (the demo's house, the shipped detector, our rule), on the short-edge
# world as the houses above (configs/world_short_edges.json, our rule at 3.5 m).
demo="$(mktemp -d)"
"$bin" demo --routes 3 --out "$demo" --world-config configs/world_short_edges.json \
  --map-config configs/mapper_ours_3_5m.json 2>/dev/null | tee "$out/demo.txt"
scan=$(cat "$demo/scans.txt")
cp "$demo/${scan}"_route_*.png "$demo/${scan}"_route_*.json "$demo/${scan}_map.png" "$out/"
rm -rf "$demo"

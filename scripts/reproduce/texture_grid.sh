#!/usr/bin/env bash
# The texture test's settings (`floor_texture_std`, `floor_texture_ncc`) chosen on the tuning houses:
# our rule with each setting (and with the test off) over the first 5 two-storey houses of seeds
# 100, 300, 700 and 900 and the 5 one-storey seed-100 houses, each scored by eval-map (30 routes,
# seed 0, and 10 between storeys). One line per setting: F1, routes (between storeys) per set, and
# the routes summed. The choice: most routes summed, no set losing a route against the test off,
# then the highest least F1. Then the held-out sets (two storeys: seeds 1500, 2100, 2700 and 3900;
# three storeys: 3300; one storey: 300) with the chosen setting against the test off.
# The worlds come from (each with 5 houses; `map` writes its caches into them):
#   HOUSES=5 scripts/reproduce/storeys.sh
#   STOREYS=3 SEEDS=3300 HOUSES=5 OUT=results/mapping/storeys3 scripts/reproduce/storeys.sh
#   scripts/reproduce/mapping_5_1.sh
#   OUT=results/mapping/heldout SEED=300 SOURCES=annotations scripts/reproduce/mapping_5_1.sh
# then:
#   BIN=target/release/wayfinder scripts/reproduce/texture_grid.sh
# Measured on the short-edge world, the default until 2026-12-25 (configs/world_short_edges.json:
# edges up to 3.5 m, viewpoints 2.25 m apart), with our rule at 3.5 m as it was then
# (configs/mapper_ours_3_5m.json).
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/reproduce/map_score.sh
bin="${BIN:-target/release/wayfinder}"
s="results/mapping/storeys"
tuning="$s/world-100 $s/world-300 $s/world-700 $s/world-900 results/mapping/world"
heldout="$s/world-1500 $s/world-2100 $s/world-2700 $s/world-3900 results/mapping/storeys3/world-3300 results/mapping/heldout/world"
for world in $tuning $heldout; do
  if [ ! -f "$world/scans.txt" ] || [ "$(wc -l < "$world/scans.txt")" -lt 5 ]; then
    echo "texture_grid.sh: $world needs 5 houses (see this script's header)" >&2
    exit 1
  fi
done
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
n=0
score() { # score LABEL STD NCC WORLD...: one table row for our rule with the texture test's settings
  local label=$1 std=$2 ncc=$3; shift 3
  n=$((n + 1))
  local run="$tmp/$n" cfg="$tmp/$n.config.json" k=0
  mkdir -p "$run"
  python3 -c "import json, sys; c = json.load(open('configs/mapper_ours_3_5m.json')); c.update(floor_texture_std=float(sys.argv[1]), floor_texture_ncc=float(sys.argv[2])); json.dump(c, open(sys.argv[3], 'w'))" "$std" "$ncc" "$cfg"
  for world in "$@"; do
    k=$((k + 1))
    mkdir -p "$run/$k"
    for scan in $(head -n 5 "$world/scans.txt"); do
      map_score "$world" "$scan" "$cfg" "$tmp/map.json" "$run/$k/$scan.json" --objects annotations
    done
  done
  python3 - "$run" "$label" "$k" <<'PY'
import glob, json, os, sys
run, label, sets = sys.argv[1], sys.argv[2], int(sys.argv[3])
cells, total = [], 0
for k in range(1, sets + 1):
    t = {}
    for f in sorted(glob.glob(os.path.join(run, str(k), "*.json"))):
        for key, v in json.load(open(f)).items():
            if isinstance(v, int):
                t[key] = t.get(key, 0) + v
    p = t["correct_edges"] / max(t["predicted_edges"], 1)
    r = t["correct_edges"] / max(t["true_edges"], 1)
    f1 = 2 * p * r / (p + r) if p + r > 0 else 0.0
    cells.append(f"{f1:.3f}, {t['paths_traversable']} ({t['storey_paths_traversable']})")
    total += t["paths_traversable"]
print(f"| {label} | " + " | ".join(cells) + f" | {total} |")
PY
}
echo "| std, ncc | 100 | 300 | 700 | 900 | one storey 100 | routes |"
echo "|---|---|---|---|---|---|---|"
score off 0 0 $tuning
for std in 8 10 12; do
  for ncc in 0.0 0.1 0.2 0.3; do
    score "$std, $ncc" "$std" "$ncc" $tuning
  done
done
echo
echo "| std, ncc | 1500 | 2100 | 2700 | 3900 | three storeys 3300 | one storey 300 | routes |"
echo "|---|---|---|---|---|---|---|---|"
score off 0 0 $heldout
score "10, 0.2" 10 0.2 $heldout

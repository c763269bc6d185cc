#!/usr/bin/env bash
# `floor_plain_std` where it was not chosen: the two-storey houses of the short-edge world
# (storeys.sh's worlds, first 5 houses of each seed) mapped by our rule at 3.5 m as chosen there
# (configs/mapper_ours_3_5m.json) and by the same with `floor_plain_std` 1.5, objects from the
# annotations, each scored by eval-map (30 routes, seed 0, and 10 between storeys).
#   BIN=target/release/wayfinder [WORLDS=results/mapping/storeys] scripts/reproduce/plain_std_short_edges.sh
# Needs the worlds of `HOUSES=5 scripts/reproduce/storeys.sh` (their caches make it a minute).
# Writes results/mapping/storeys/plain_std.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/reproduce/map_score.sh
bin="${BIN:-target/release/wayfinder}"
worlds="${WORLDS:-results/mapping/storeys}"
out=results/mapping/storeys
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
cp configs/mapper_ours_3_5m.json "$tmp/without.json"
python3 -c 'import json, sys; c = json.load(open(sys.argv[1])); c["floor_plain_std"] = 1.5; json.dump(c, open(sys.argv[2], "w"))' \
  configs/mapper_ours_3_5m.json "$tmp/with.json"
for world in "$worlds"/world-*; do
  seed="${world##*/world-}"
  for scan in $(head -n 5 "$world/scans.txt"); do
    for rule in without with; do
      mkdir -p "$tmp/$rule/$seed"
      map_score "$world" "$scan" "$tmp/$rule.json" "$tmp/map.json" "$tmp/$rule/$seed/$scan.json" \
        --objects annotations
    done
  done
done
mkdir -p "$out"
PYTHONPATH=scripts/reproduce python3 - "$tmp" "$out/plain_std.md" <<'PY'
import glob, os, sys
from pooled import pooled, prf
tmp, dest = sys.argv[1:3]
seeds = sorted(os.listdir(os.path.join(tmp, "without")), key=int)
lines = ["| seed | F1, without | F1, with | routes, without | with | between storeys, without | with "
         "| houses at both route bars, without | with |", "|---|---|---|---|---|---|---|---|---|"]
sums = {r: [0, 0, 0] for r in ("without", "with")}
for seed in seeds:
    row = {}
    for rule in ("without", "with"):
        tot, _, scores = pooled(sorted(glob.glob(os.path.join(tmp, rule, seed, "*.json"))))
        bars = sum(s["paths_traversable"] >= 27 and s["storey_paths_traversable"] >= 8 for s in scores)
        row[rule] = (prf(tot)[2], tot["paths_traversable"], tot["storey_paths_traversable"], bars)
        for k, v in enumerate(row[rule][1:]):
            sums[rule][k] += v
    w, x = row["without"], row["with"]
    lines.append(f"| {seed} | {w[0]:.3f} | {x[0]:.3f} | {w[1]} | {x[1]} | {w[2]} | {x[2]} | {w[3]} | {x[3]} |")
w, x = sums["without"], sums["with"]
lines.append(f"| all | | | {w[0]} | {x[0]} | {w[1]} | {x[1]} | {w[2]} | {x[2]} |")
open(dest, "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY

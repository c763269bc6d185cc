#!/usr/bin/env bash
# Real capture, effect by effect: five houses held out from the mapper's tuning (seed 300) rendered
# `clean`, with each effect of the `real` preset alone (`world --capture-only`), and `real` (all of
# them), each mapped by our rule ($ours, below), the thesis's rule (configs/mapper.json,
# objects from the views' annotations) and the distance rule alone (2.25 m). `clean` and `real` are
# scored on HOUSES houses, each effect alone on the first EFFECT_HOUSES of them (the table has `clean`
# and `real` on those too, to compare row by row).
#   BIN=target/release/wayfinder HOUSES=5 EFFECT_HOUSES=3 [SEED=300] scripts/reproduce/capture_effects.sh
# Writes results/mapping/capture/{table.md, rules.csv}; the worlds stay in world-<effect>/.
# Measured on the short-edge world (configs/world_short_edges.json, the default until 2026-12-25:
# edges up to 3.5 m, viewpoints 2.25 m apart), with our rule at 3.5 m as it was then
# (configs/mapper_ours_3_5m.json); WORLD_CONFIG=configs/world.json OURS=configs/mapper_ours.json
# runs it on the default world.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/reproduce/map_score.sh
bin="${BIN:-target/release/wayfinder}"
world_config="${WORLD_CONFIG:-configs/world_short_edges.json}"
ours="${OURS:-configs/mapper_ours_3_5m.json}"
out="${OUT:-results/mapping/capture}"
houses="${HOUSES:-5}"
effect_houses="${EFFECT_HOUSES:-3}"
seed="${SEED:-300}"
effects="${EFFECTS:-clean exposure white_balance tone vignetting noise jpeg tripod shadows gloss rugs real}"
# RULES="ours distance" leaves out the thesis's rule (its SIFT takes about a minute a house).
rules="${RULES:-ours thesis distance}"
mkdir -p "$out"
printf '{"max_distance": 2.25, "use_objects": false, "use_sift": false}\n' > "$out/distance.config.json"
cp "$ours" "$out/ours.config.json"
cp configs/mapper.json "$out/thesis.config.json"
for e in $effects; do
  world="$out/world-$e"
  if [ ! -f "$world/scans.txt" ]; then
    case "$e" in
      clean|real) capture=(--capture "$e"); n="$houses" ;;
      *) capture=(--capture-only "$e"); n="$effect_houses" ;;
    esac
    "$bin" world --out "$world" --seed "$seed" --houses "$n" --config "$world_config" "${capture[@]}"
  fi
  case "$e" in clean|real) n="$houses" ;; *) n="$effect_houses" ;; esac
  for scan in $(head -n "$n" "$world/scans.txt"); do
    for rule in $rules; do
      map_score "$world" "$scan" "$out/$rule.config.json" "$world/$scan.$rule.json" \
        "$world/$scan.$rule.scores.json" --objects annotations
    done
  done
done
PYTHONPATH=scripts/reproduce python3 - "$out" "$houses" "$effect_houses" $effects <<'PY'
import os, sys
from pooled import pooled, prf
out, houses, effect_houses, effects = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
rules = ["ours", "thesis", "distance"]
rows = []
runs = [(e, effect_houses) for e in effects]
runs += [(e, houses) for e in effects if e in ("clean", "real") and houses != effect_houses]
for e, n in runs:
    world = os.path.join(out, f"world-{e}")
    scans = open(os.path.join(world, "scans.txt")).read().split()[:n]
    row = [e, len(scans)]
    for r in rules:
        files = [os.path.join(world, f"{scan}.{r}.scores.json") for scan in scans]
        if not all(os.path.exists(f) for f in files):
            row.append(None)
            continue
        s, worst, _ = pooled(files)
        p, rc, f1 = prf(s)
        row.append((p, rc, f1, worst, s["paths_traversable"], s["paths"]))
    rows.append(row)
with open(os.path.join(out, "rules.csv"), "w") as f:
    f.write("capture,houses,rule,precision,recall,f1,worst_house_f1,paths_traversable,paths\n")
    for row in rows:
        for r, v in zip(rules, row[2:]):
            if v is not None:
                f.write("%s,%d,%s,%.3f,%.3f,%.3f,%.3f,%d,%d\n" % ((row[0], row[1], r) + v))
lines = [
    "| capture | houses | ours: F1 (worst house) | ours: walkable routes | thesis: F1 | thesis: walkable | distance 2.25 m: F1 | distance: walkable |",
    "|---|---|---|---|---|---|---|---|",
]
def cells(v, worst=False):
    if v is None:
        return ["not run", "not run"]
    f1 = "%.3f (%.3f)" % (v[2], v[3]) if worst else "%.3f" % v[2]
    return [f1, "%d of %d" % (v[4], v[5])]
for row in rows:
    o, t, d = row[2:]
    lines.append("| " + " | ".join([row[0], str(row[1])] + cells(o, True) + cells(t) + cells(d)) + " |")
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY

#!/usr/bin/env bash
# Thesis section 5.1 on generated houses: the mapper's rules against the ground truth, with the
# objects from the views' annotations (the oracle) and from the shipped detector (models/detector;
# its detections are cached per scan in views_detected.json).
#   BIN=target/release/wayfinder HOUSES=5 [SOURCES="annotations detector"] [SEED=100] scripts/reproduce/mapping_5_1.sh
# Writes results/mapping/{rules.csv, table.md, <scan>.<rule>.<objects>.json, and pictures of the
# thesis's, the tuned thesis's and our rule's maps}.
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
out="${OUT:-results/mapping}"
houses="${HOUSES:-5}"
# Seed 100: the houses our rule was tuned on (tune_mapper.sh); OUT=results/mapping/heldout SEED=300
# scores the rules on the houses held out from the tuning.
seed="${SEED:-100}"
mkdir -p "$out"
if [ ! -f "$out/world/scans.txt" ]; then
  "$bin" world --out "$out/world" --seed "$seed" --houses "$houses" --config "$world_config"
fi
rule() { # name max_distance use_objects use_sift [extra settings]
  printf '{"max_distance": %s, "use_objects": %s, "use_sift": %s%s}\n' "$2" "$3" "$4" "${5:+, $5}" > "$out/$1.config.json"
}
rule distance 2.25 false false
rule distance+objects 2.25 true false
rule distance+sift 2.25 false true
rule thesis 2.25 true true
# Our free-floor test (src/mapper/floor.rs, with $ours's floor settings) alone
# beside the distance, and added to the thesis's rule.
floor=$(python3 -c 'import json; c = json.load(open("'"$ours"'")); print(", ".join("\"%s\": %s" % (k, json.dumps(v)) for k, v in c.items() if k.startswith("floor_") or k == "use_floor"))')
rule distance+floor 2.25 false false "$floor"
rule thesis+floor 2.25 true true "$floor"
# The thesis's conditions with their thresholds tuned (our rule before the free-floor test): 2.75 m,
# in either direction more than 10 SIFT matches and an object similarity of at least 0.34.
rule thesis-tuned 2.75 true true '"object_threshold": 0.34, "object_directions": "either", "sift_min_matches": 10, "sift_directions": "either"'
rule distance-3.5m 3.5 false false
# Ours ($ours: configs/mapper_ours_3_5m.json unless OURS names another), chosen by scripts/reproduce/tune_mapper.sh on other houses (seed
# 100 tuned, seed 300 held out): 3.5 m and the free-floor test; no object or SIFT condition.
cp "$ours" "$out/ours.config.json"
rules="distance distance+objects distance+sift thesis distance+floor thesis+floor thesis-tuned distance-3.5m ours"
sources="annotations"
[ -f models/detector/model.bpk ] && sources="annotations detector"
# SOURCES="annotations" leaves the detector out.
sources="${SOURCES:-$sources}"
# Runs "rule/source": a rule without objects is the same for every source.
runs=()
for r in $rules; do
  case "$r" in
    *objects*|thesis*) for s in $sources; do runs+=("$r/$s"); done ;;
    *) runs+=("$r/-") ;;
  esac
done
for scan in $(cat "$out/world/scans.txt"); do
  for run in "${runs[@]}"; do
    r="${run%/*}"; s="${run#*/}"; name="$r.${s/-/none}"
    png=(); case "$r" in thesis|thesis-tuned|ours) png=(--png "$out/$scan.$name.png") ;; esac
    objects=(--objects annotations); [ "$s" = detector ] && objects=(--objects detector)
    map_score "$out/world" "$scan" "$out/$r.config.json" "$out/$scan.$name.json" \
      "$out/$scan.$name.scores.json" "${objects[@]}" "${png[@]}"
  done
done
# What the free-floor test compares, for the pairs the README shows (seed 100's houses).
if [ "$seed" = 100 ]; then
  for pic in pass:OgfSg4uVwha:9:17 wall:OgfSg4uVwha:0:2 chair:S4EldXsCNW8:3:4 plant:rewHQomxsWz:19:26; do
    IFS=: read -r name scan a b <<< "$pic"
    "$bin" floor-pair --scans "$out/world" --scan "$scan" "$a" "$b" --config "$ours" \
      --out "$out/floor_$name.png"
  done
fi
PYTHONPATH=scripts/reproduce python3 - "$out" "${runs[@]}" <<'PY'
import os, sys
from pooled import pooled, prf
out, runs = sys.argv[1], sys.argv[2:]
scans = open(os.path.join(out, "world/scans.txt")).read().split()
rows = []
for run in runs:
    r, src = run.split("/")
    name = f"{r}.{'none' if src == '-' else src}"
    s, _, _ = pooled(os.path.join(out, f"{scan}.{name}.scores.json") for scan in scans)
    p, rc, f1 = prf(s)
    rows.append((r, src, p, rc, f1, s["connected_pairs_both"] / max(s["connected_pairs"], 1), s["paths_traversable"], s["paths"]))
with open(os.path.join(out, "rules.csv"), "w") as f:
    f.write("rule,objects,precision,recall,f1,connected_pairs_kept,paths_traversable,paths\n")
    for r in rows:
        f.write("%s,%s,%.3f,%.3f,%.3f,%.3f,%d,%d\n" % r)
lines = ["| rule | objects | precision | recall | F1 | connected pairs kept | traversable paths |", "|---|---|---|---|---|---|---|"]
for r in rows:
    lines.append("| %s | %s | %.3f | %.3f | %.3f | %.3f | %d of %d |" % r)
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
print(f"{len(scans)} houses")
print("\n".join(lines))
PY

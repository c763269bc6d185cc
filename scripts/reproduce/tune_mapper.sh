#!/usr/bin/env bash
# Chooses the mapper's own rule (configs/mapper_ours.json, here at 3.5 m) on generated houses and scores it on
# houses it was not chosen on: seed 100 (the houses of mapping_5_1.sh) tunes, seed 300 tests.
# Every candidate pair up to 3.5 m is decided once with its features kept (`map --decisions`), then
# scripts/reproduce/tune_mapper_rule.py searches the rule family and prints the best rules on both sets.
#   BIN=target/release/wayfinder HOUSES=5 scripts/reproduce/tune_mapper.sh
# Measured on the short-edge world, the default until 2026-12-25 (configs/world_short_edges.json:
# edges up to 3.5 m, viewpoints 2.25 m apart), with our rule at 3.5 m as it was then
# (configs/mapper_ours_3_5m.json).
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
out="${OUT:-results/mapping/tune}"
houses="${HOUSES:-5}"
mkdir -p "$out"
# Our rule's free-floor comparison with every pair kept and its pieces not joined, and the
# thesis's object and SIFT conditions computed too, so every rule of the family reads the same
# decisions. The witness under the tripod is off: it reads the kept edges of a rule already chosen
# (it was chosen after these settings, on the two-storey houses of storeys.sh).
python3 - "$out/all.config.json" <<'PY'
import json, sys
c = json.load(open("configs/mapper_ours_3_5m.json"))
c.update(use_objects=True, use_sift=True, floor_max_mismatch=1.0, floor_max_run=0, connect_components=False,
         floor_witness=0.0, floor_witness_max_run=0)
json.dump(c, open(sys.argv[1], "w"), indent=2)
PY
for set in tune:100 test:300; do
  name="${set%:*}"; seed="${set#*:}"
  world="$out/world-$seed"
  [ -f "$world/scans.txt" ] || "$bin" world --out "$world" --seed "$seed" --houses "$houses" \
    --config configs/world_short_edges.json
  mkdir -p "$out/$name"
  for scan in $(cat "$world/scans.txt"); do
    "$bin" map --scans "$world" --scan "$scan" --config "$out/all.config.json" --objects annotations \
      --out "$world/$scan.graph.json" --decisions "$out/$name/$scan.dec.json" >/dev/null
  done
done
python3 scripts/reproduce/tune_mapper_rule.py --tune "$out/tune" "$out/world-100" --test "$out/test" "$out/world-300" | tee "$out/rules.txt"

#!/usr/bin/env bash
# Two-storey houses: HOUSES houses of each seed of SEEDS (tuning 100; held out 300, 700, 900, 1500, 2100, 2700, 3900, 4500, 5100, 5700, 6300, 6900, 7500), each
# `world --storeys 2` (real capture), mapped by our rule ($ours, below) and the thesis's
# (configs/mapper.json), objects from the views' annotations, and scored by eval-map (30 random
# routes, and 10 between storeys); the stairs test's candidate pairs (floors 0.25 to 1.2 m apart)
# are listed against the truth for tuning its limits.
#   BIN=target/release/wayfinder HOUSES=3 [RULES="ours thesis"] [SEEDS="100 300"] scripts/reproduce/storeys.sh
# STOREYS=3 draws houses of three storeys instead (with OUT=results/mapping/storeys3, SEEDS=3300: held
# out from every choice, the limits as tuned on two storeys).
# Writes results/mapping/storeys/{table.md, stairs_candidates.csv}, and for the first held-out house
# map.png (our rule's map) and route_climb.png (the guide from its viewpoint 9 on the ground floor
# to 35 upstairs, over our map); the worlds stay in world-<seed>/.
# Measured on the short-edge world (configs/world_short_edges.json, the default until 2026-12-25:
# edges up to 3.5 m, viewpoints 2.25 m apart), with our rule at 3.5 m as it was then
# (configs/mapper_ours_3_5m.json); WORLD_CONFIG=configs/world.json OURS=configs/mapper_ours.json
# runs it on the default world (whose route up the stairs real_graphs.sh draws: viewpoints 9 and
# 35 are the short-edge seed-300 house's).
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/reproduce/map_score.sh
bin="${BIN:-target/release/wayfinder}"
world_config="${WORLD_CONFIG:-configs/world_short_edges.json}"
ours="${OURS:-configs/mapper_ours_3_5m.json}"
out="${OUT:-results/mapping/storeys}"
houses="${HOUSES:-3}"
rules="${RULES:-ours thesis}"
storeys="${STOREYS:-2}"
# 100: the tuning seed; 300, 700 and 900: held out, then looked into (their false edges led to
# `stairs_one_head`, the lower `stairs_max_standing` and `stairs_in_line`); 1500: held out from
# every choice; 2100: drawn in the ninth session of 2026-12-24, held out from every choice; 2700:
# drawn in the tenth session, after `join_sift_window` was chosen (the false edges of 1500, 2100 and
# 2700 were then looked into, which led to the texture test); 3900: drawn in the eleventh session,
# after the texture test was chosen, and never looked into before it was scored; 4500: drawn in the
# twelfth session, after `floor_clip_level` was chosen, and likewise scored before it was looked into;
# 5100: drawn in the thirteenth session, after `floor_pair_limit` was chosen, scored the same way;
# 5700 and 6300: drawn in the fourteenth, after the stood climbs' place in the joins; 6900 and 7500:
# drawn in the seventeenth (which changed no setting), scored before they were looked into.
seeds="${SEEDS:-100 300 700 900 1500 2100 2700 3900 4500 5100 5700 6300 6900 7500}"
mkdir -p "$out"
cp "$ours" "$out/ours.config.json"
cp configs/mapper.json "$out/thesis.config.json"
for seed in $seeds; do
  world="$out/world-$seed"
  [ -f "$world/scans.txt" ] || "$bin" world --out "$world" --seed "$seed" --houses "$houses" --storeys "$storeys" \
    --config "$world_config"
  for scan in $(head -n "$houses" "$world/scans.txt"); do
    for rule in $rules; do
      [ "$rule" = thesis ] && [ "$seed" = 100 ] && continue
      map_score "$world" "$scan" "$out/$rule.config.json" "$world/$scan.$rule.json" \
        "$world/$scan.$rule.scores.json" --objects annotations --decisions "$world/$scan.$rule.pairs.json"
    done
  done
done
SEEDS="$seeds" PYTHONPATH=scripts/reproduce python3 - "$out" "$houses" $rules <<'PY'
import json, os, sys
from pooled import pooled, prf
out, houses, rules = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
lines = ["| seed | rule | houses | P | R | F1 (worst house) | routes | routes between storeys |",
         "|---|---|---|---|---|---|---|---|"]
cands = ["seed,scan,climb,distance,mismatch,run,standing,true"]
for seed in os.environ["SEEDS"].split():
    world = os.path.join(out, f"world-{seed}")
    scans = open(os.path.join(world, "scans.txt")).read().split()[:houses]
    for rule in rules:
        files = [os.path.join(world, f"{s}.{rule}.scores.json") for s in scans]
        if not all(os.path.exists(f) for f in files):
            continue
        tot, worst, _ = pooled(files)
        p, r, f1 = prf(tot)
        lines.append(f"| {seed} | {rule} | {len(scans)} | {p:.3f} | {r:.3f} | {f1:.3f} ({worst:.3f}) | "
                     f"{tot['paths_traversable']} of {tot['paths']} | "
                     f"{tot['storey_paths_traversable']} of {tot['storey_paths']} |")
    for s in scans:
        f = os.path.join(world, f"{s}.ours.pairs.json")
        if not os.path.exists(f):
            continue
        truth = json.load(open(os.path.join(world, "connectivity", f"{s}_connectivity.json")))
        idx = {v["image_id"]: i for i, v in enumerate(truth)}
        for d in json.load(open(f)):
            if d["climb"] > 0.25 and d["floor"] is not None:
                t = truth[idx[d["a_id"]]]["unobstructed"][idx[d["b_id"]]]
                cands.append(f"{seed},{s},{d['climb']:.2f},{d['distance']:.2f},{d['floor']:.4f},"
                             f"{d['floor_run']},{d['standing_run']},{int(t)}")
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
open(os.path.join(out, "stairs_candidates.csv"), "w").write("\n".join(cands) + "\n")
print("\n".join(lines))
PY
# The first house of seed 300 (when SEEDS has it): our map, and a route up its stairs over it.
world="$out/world-300"
case " $seeds " in *" 300 "*) ;; *) exit 0 ;; esac
scan=$(head -n 1 "$world/scans.txt")
"$bin" map --scans "$world" --scan "$scan" --config "$out/ours.config.json" --objects annotations \
  --out "$world/$scan.ours.json" --png "$out/map.png" >/dev/null
ids=($(python3 -c 'import json, sys; t = json.load(open(sys.argv[1])); print(t[9]["image_id"], t[35]["image_id"])' \
  "$world/connectivity/${scan}_connectivity.json"))
"$bin" guide --scans "$world" --scan "$scan" --map "$world/$scan.ours.json" --from "${ids[0]}" --to "${ids[1]}" \
  --png "$out/route_climb.png" | tee "$out/route_climb.txt"

#!/usr/bin/env bash
# Houses whose navigation graphs are shaped like the real scans' (issue 25): `max_edge` and
# `spacing` chosen by the Kolmogorov-Smirnov distance of the edge lengths and of each viewpoint's
# nearest other one to the 90 real Matterport3D graphs (../shared/data/connectivity), on 60
# one-storey houses of seeds 100, 500 and 1100 (graphs only: tiny skyboxes, no views); reported
# on 40 of seeds 300 and 1300 and on the two-storey houses below. Those settings are the world's
# defaults (configs/world.json, since 2026-12-25). Then those two-storey houses (real capture)
# mapped by our rule, whose candidate distance follows the world's longest edge
# (configs/mapper_ours.json, 5 m), by the same rule at 3.5 m, the candidate distance its settings
# were first chosen at, for the recall the long edges cost, and by the thesis's rule
# (configs/mapper.json: 2.25 m, objects from the annotations, SIFT); likewise the one-storey
# houses of seeds 100 and 300. The recall by edge length pools the two-storey houses. Last, the
# first house of seed 300: our map, and a route from its first viewpoint downstairs to the
# farthest one upstairs, guided over the map (map.png, route_climb.png, route_climb.txt).
# WORLD_CONFIG names other world settings for the houses (not the grid).
#   BIN=target/release/wayfinder [REAL=../shared/data/connectivity] [OUT=results/mapping/real_graphs]
#     [SEEDS="100 300 ..."] [ONE_STOREY="100 300"] [STATS_SEED=1500] scripts/reproduce/real_graphs.sh
# A world already in OUT is mapped again, not drawn again: remove it after changing the settings.
# Writes results/mapping/real_graphs/{grid.md, stats.md, table.md, recall.md, near_obstacles.md,
# failures.txt, map.png, route_climb.png, route_climb.txt};
# the worlds stay in world-<seed>/ and graphs/.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/reproduce/map_score.sh
bin="${BIN:-target/release/wayfinder}"
out="${OUT:-results/mapping/real_graphs}"
real="${REAL:-../shared/data/connectivity}"
world_config="${WORLD_CONFIG:-configs/world.json}"
seeds="${SEEDS:-100 300 700 900 1500 2100 2700 3900 4500}"
# One-storey houses of the same settings, as README's mapping tables have them (world-1s-SEED).
one_storey="${ONE_STOREY:-100 300}"
mkdir -p "$out/graphs"

# The grid: graphs only, 20 one-storey houses of each of seeds 100, 500 and 1100 (tuning) and of
# 300 and 1300 (held out).
for gseed in 100 500 1100 300 1300; do
  for me in 3.5 4.5 5.0 5.5; do
    for sp in 2.25 2.5 2.75 3.0; do
      g="$out/graphs/s$gseed-$me-$sp"
      [ -f "$g/scans.txt" ] || "$bin" world --out "$g" --seed "$gseed" --houses 20 --max-edge "$me" \
        --spacing "$sp" --face-size 16 --no-views >/dev/null
    done
  done
done
PYTHONPATH=scripts/reproduce python3 - "$real" "$out" <<'PY'
import bisect, sys
from graph_shape import shape
real_dir, out = sys.argv[1:3]

def ks(a, b):
    return max(abs(bisect.bisect_right(a, x) / len(a) - bisect.bisect_right(b, x) / len(b))
               for x in a + b)

real = shape(real_dir)[:2]
lines = ["| houses | max_edge | spacing | edges | KS edge length | KS nearest viewpoint |",
         "|---|---|---|---|---|---|"]
for seeds, what in [((100, 500, 1100), "seeds 100, 500, 1100 (tuning)"),
                    ((300, 1300), "seeds 300, 1300 (held out)")]:
    for me in ["3.5", "4.5", "5.0", "5.5"]:
        for sp in ["2.25", "2.5", "2.75", "3.0"]:
            e, n, _ = shape(*(f"{out}/graphs/s{g}-{me}-{sp}/connectivity" for g in seeds))
            lines.append(f"| {what} | {me} | {sp} | {len(e)} | {ks(real[0], e):.3f} | {ks(real[1], n):.3f} |")
open(f"{out}/grid.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY

# Two-storey houses at the chosen settings (and one-storey ones), mapped at 5 m and at 3.5 m.
cp "$world_config" "$out/world.config.json"
cp configs/mapper_ours.json "$out/ours.config.json"
# The same rule at 3.5 m (configs/mapper_ours_3_5m.json is the rule as it was chosen there, before
# `floor_plain_std`).
python3 -c 'import json, sys; c = json.load(open("configs/mapper_ours.json")); c["max_distance"] = 3.5; json.dump(c, open(sys.argv[1], "w"), indent=2)' \
  "$out/ours_3_5m.config.json"
cp configs/mapper.json "$out/thesis.config.json"
for spec in $seeds $(for s in $one_storey; do echo "1s-$s"; done); do
  seed="${spec#1s-}"
  storeys=2
  [ "$spec" = "$seed" ] || storeys=1
  world="$out/world-$spec"
  [ -f "$world/scans.txt" ] || "$bin" world --out "$world" --seed "$seed" --houses 5 --storeys "$storeys" \
    --config "$out/world.config.json"
  for scan in $(head -n 5 "$world/scans.txt"); do
    for rule in ours ours_3_5m thesis; do
      map_score "$world" "$scan" "$out/$rule.config.json" "$world/$scan.$rule.json" \
        "$world/$scan.$rule.scores.json" --objects annotations --decisions "$world/$scan.$rule.pairs.json"
    done
  done
done
# The shapes side by side: seed 300 (graphs only) at the default and the chosen settings, and the
# two-storey houses of STATS_SEED (one of SEEDS).
stats_seed="${STATS_SEED:-1500}"
stats_world=()
[ -d "$out/world-$stats_seed/connectivity" ] && stats_world=("$out/world-$stats_seed/connectivity")
"$bin" graph-stats "$real" "$out/graphs/s300-3.5-2.25/connectivity" "$out/graphs/s300-5.0-2.75/connectivity" \
  "${stats_world[@]}" > "$out/stats.md"
SEEDS="$seeds" ONE_STOREY="$one_storey" PYTHONPATH=scripts/reproduce python3 - "$out" <<'PY'
import json, math, os, sys
from pooled import pooled, prf
out = sys.argv[1]
lines = ["| seed | rule | P | R | F1 (worst house) | routes | routes between storeys | houses at both route bars |",
         "|---|---|---|---|---|---|---|---|"]
bins = [0, 1, 2, 3, 3.5, 4, 4.5, math.inf]
# The recall by length of our rule at 5 m and at 3.5 m (the table's two columns).
rec = {r: [[0, 0] for _ in bins[1:]] for r in ["ours", "ours_3_5m"]}
one = ["1s-" + s for s in os.environ["ONE_STOREY"].split()]
for seed in os.environ["SEEDS"].split() + one:
    world = f"{out}/world-{seed}"
    scans = open(f"{world}/scans.txt").read().split()[:5]
    if seed not in one:
        for s in scans:
            truth = json.load(open(f"{world}/connectivity/{s}_connectivity.json"))
            idx = {v["image_id"]: i for i, v in enumerate(truth)}
            preds = {which: {v["image_id"]: v for v in json.load(open(f"{world}/{s}.{which}.json"))}
                     for which in rec}
            for i, v in enumerate(truth):
                for j in range(i + 1, len(truth)):
                    w = truth[j]
                    if not (v["included"] and w["included"] and v["unobstructed"][j]):
                        continue
                    d = math.dist((v["pose"][3], v["pose"][7]), (w["pose"][3], w["pose"][7]))
                    b = next(k for k in range(len(bins) - 1) if d < bins[k + 1])
                    for which, pred in preds.items():
                        rec[which][b][0] += 1
                        rec[which][b][1] += pred[v["image_id"]]["unobstructed"][idx[w["image_id"]]]
    for rule in ["ours", "ours_3_5m", "thesis"]:
        tot, worst, scores = pooled(f"{world}/{s}.{rule}.scores.json" for s in scans)
        bars = sum(sc["paths_traversable"] >= 27 and (
            sc["storey_paths"] == 0 or sc["storey_paths_traversable"] >= 8) for sc in scores)
        p, r, f1 = prf(tot)
        name = {"ours": "ours, 5 m", "ours_3_5m": "ours, 3.5 m", "thesis": "thesis"}[rule]
        label = f"{seed[3:]}, one storey" if seed in one else seed
        storey_routes = (f"{tot['storey_paths_traversable']} of {tot['storey_paths']}"
                         if tot["storey_paths"] else "-")
        lines.append(f"| {label} | {name} | {p:.3f} | {r:.3f} | {f1:.3f} ({worst:.3f}) | "
                     f"{tot['paths_traversable']} of {tot['paths']} | "
                     f"{storey_routes} | {bars} of {len(scans)} |")
open(f"{out}/table.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
rl = ["| true edge length (m) | true edges | recall, 5 m | recall, 3.5 m |", "|---|---|---|---|"]
for k in range(len(bins) - 1):
    n5, h5 = rec["ours"][k]
    n3, h3 = rec["ours_3_5m"][k]
    upper = f"{bins[k + 1]:g}" if bins[k + 1] < math.inf else "the longest"
    rl.append(f"| {bins[k]:g} to {upper} | {n5} | {h5 / max(n5, 1):.3f} | {h3 / max(n3, 1):.3f} |")
open(f"{out}/recall.md", "w").write("\n".join(rl) + "\n")
print("\n".join(rl))
PY
# How near the long true walks pass an obstacle, and how many the 5 m rule keeps.
python3 scripts/reproduce/near_obstacles.py "$out" ours 3.5 | tee "$out/near_obstacles.md"
# Which false edges spoil the routes of the houses that miss a route bar.
python3 scripts/reproduce/storeys_failures.py "$out" > "$out/failures.txt"
# The first house of seed 300 (when SEEDS has it): our map, and a route up its stairs over it:
# from its first viewpoint on the lowest floor to the viewpoint of the highest floor farthest from
# it.
world="$out/world-300"
case " $seeds " in *" 300 "*) ;; *) exit 0 ;; esac
scan=$(head -n 1 "$world/scans.txt")
"$bin" map --scans "$world" --scan "$scan" --config "$out/ours.config.json" --objects annotations \
  --out "$world/$scan.ours.json" --png "$out/map.png" >/dev/null
ids=($(python3 - "$world/connectivity/${scan}_connectivity.json" <<'PY'
import json, math, sys
t = [v for v in json.load(open(sys.argv[1])) if v["included"]]
floor = lambda v: v["pose"][11] - v["height"]
low, high = min(map(floor, t)), max(map(floor, t))
start = next(v for v in t if floor(v) - low < 0.25)
xy = lambda v: (v["pose"][3], v["pose"][7])
goal = max((v for v in t if high - floor(v) < 0.25), key=lambda v: math.dist(xy(v), xy(start)))
print(start["image_id"], goal["image_id"])
PY
))
"$bin" guide --scans "$world" --scan "$scan" --map "$world/$scan.ours.json" --from "${ids[0]}" --to "${ids[1]}" \
  --png "$out/route_climb.png" | tee "$out/route_climb.txt"

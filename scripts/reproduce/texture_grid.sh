#!/usr/bin/env bash
# The texture test's settings (`floor_texture_std`, `floor_texture_ncc`) chosen on the tuning houses:
# our rule with each setting (and with the test off) over the two-storey houses of seeds 100, 300,
# 700 and 900 of storeys.sh and the one-storey seed-100 houses of mapping_5_1.sh (run those first;
# their worlds are read, not written), each house scored by eval-map (30 routes, seed 0, and 10
# between storeys). Prints one line per setting: F1, routes and routes between storeys per set,
# the routes summed. The choice: most routes summed, no set losing a route against the test off,
# then the highest least F1. Then the same for the held-out seeds 1500, 2100 and 2700 and the
# three-storey 3300 with the chosen setting against the test off.
#   BIN=target/release/wayfinder scripts/reproduce/texture_grid.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
score() { # score TAG CONFIG WORLD...: one line of F1, routes (between storeys) per world
  local tag=$1 cfg=$2; shift 2
  for world in "$@"; do
    for scan in $(head -n 5 "$world/scans.txt"); do
      "$bin" map --scans "$world" --scan "$scan" --config "$cfg" --objects annotations \
        --out "$tmp/$scan.json" >/dev/null
      "$bin" eval-map --pred "$tmp/$scan.json" --truth "$world/connectivity/${scan}_connectivity.json" \
        --paths 30 --seed 0 --json > "$tmp/$tag.$(basename "$(dirname "$world")").$(basename "$world").$scan.json"
    done
  done
  python3 - "$tmp" "$tag" "$@" <<'PY'
import json, os, sys
tmp, tag, worlds = sys.argv[1], sys.argv[2], sys.argv[3:]
cells, total = [], 0
for w in worlds:
    t = {k: 0 for k in ["true_edges", "predicted_edges", "correct_edges", "paths_traversable", "storey_paths_traversable"]}
    for s in open(os.path.join(w, "scans.txt")).read().split()[:5]:
        d = json.load(open(os.path.join(tmp, f"{tag}.{os.path.basename(os.path.dirname(w))}.{os.path.basename(w)}.{s}.json")))
        for k in t:
            t[k] += d[k]
    p, r = t["correct_edges"] / t["predicted_edges"], t["correct_edges"] / t["true_edges"]
    cells.append(f"{2 * p * r / (p + r):.3f}, {t['paths_traversable']} ({t['storey_paths_traversable']})")
    total += t["paths_traversable"]
print(f"| {tag} | " + " | ".join(cells) + f" | {total} |")
PY
}
setting() { # setting STD NCC: our rule with the texture test's settings
  python3 -c "import json,sys; c=json.load(open('configs/mapper_ours.json')); c.update(floor_texture_std=float(sys.argv[1]), floor_texture_ncc=float(sys.argv[2])); json.dump(c, open(sys.argv[3], 'w'))" "$1" "$2" "$tmp/c.json"
  echo "$tmp/c.json"
}
tuning="results/mapping/storeys/world-100 results/mapping/storeys/world-300 results/mapping/storeys/world-700 results/mapping/storeys/world-900 results/mapping/world"
echo "| std, ncc | 100 | 300 | 700 | 900 | one storey 100 | routes |"
echo "|---|---|---|---|---|---|---|"
score off "$(setting 0 0)" $tuning
for std in 8 10 12; do
  for ncc in 0.0 0.1 0.2 0.3; do
    score "$std, $ncc" "$(setting "$std" "$ncc")" $tuning
  done
done
heldout="results/mapping/storeys/world-1500 results/mapping/storeys/world-2100 results/mapping/storeys/world-2700 results/mapping/storeys3/world-3300 results/mapping/heldout/world"
echo
echo "| std, ncc | 1500 | 2100 | 2700 | three storeys 3300 | one storey 300 | routes |"
echo "|---|---|---|---|---|---|---|"
score off "$(setting 0 0)" $heldout
score "10, 0.2" "$(setting 10 0.2)" $heldout

#!/usr/bin/env python3
"""A strict floor test first, then the joins by our rule: a diagnostic of issue 25, measured and not
kept (docs/RESULTS.md, "the light forgiven as gloss"). For each scan of WORLD (the first five of its
scans.txt), keeps the level edges and climbs that the STRICT run kept (not its joins), then joins the
pieces left with the LOOSE run's candidate pairs in `connect_components`' order (untested climbs
last, demoted climbs after the rest, then pairs the loose run kept, then least mismatch, then
shortest), writes the graph and scores it with `wayfinder eval-map --paths 30 --seed 0`. With STRICT
and LOOSE the same run it reproduces that run's scores.

    python3 scripts/reproduce/strict_first.py STRICT LOOSE WORLD...

reads WORLD/SCAN.{STRICT,LOOSE}.pairs.json (`map --decisions`, e.g. with `floor_gloss_tolerance`
0.25 and with our rule) and WORLD/connectivity; writes WORLD/SCAN.STRICT-LOOSE.json.
BIN (default target/release/wayfinder) is the binary that scores.
"""
import json
import os
import subprocess
import sys


def find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


def rejoin(strict, loose, n):
    """The edges: the strict run's kept ones, then joins from the loose run's candidates."""
    parent = list(range(n))
    edges = set()
    for key, d in strict.items():
        if d["navigable"] and not d["joined"]:
            parent[find(parent, d["a"])] = find(parent, d["b"])
            edges.add(key)
    mismatch = lambda d: d["floor"] if d["floor"] is not None else 0.0
    candidates = [
        d
        for key, d in loose.items()
        if key not in edges and mismatch(d) < 1.0 and d["joinable"] and strict[key]["joinable"]
    ]
    candidates.sort(
        key=lambda d: (
            d["climb"] > 0.25 and d["floor"] is None,
            d["demoted"],
            not (d["navigable"] and not d["joined"]),
            mismatch(d),
            d["distance"],
        )
    )
    for d in candidates:
        ra, rb = find(parent, d["a"]), find(parent, d["b"])
        if ra != rb:
            parent[ra] = rb
            edges.add((d["a"], d["b"]))
    return edges


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    strict_tag, loose_tag = sys.argv[1], sys.argv[2]
    binary = os.environ.get("BIN", "target/release/wayfinder")
    keys = ["true_edges", "predicted_edges", "correct_edges", "paths_traversable", "storey_paths_traversable"]
    for world in sys.argv[3:]:
        total = dict.fromkeys(keys, 0)
        per_house = []
        for scan in open(os.path.join(world, "scans.txt")).read().split()[:5]:
            read = lambda tag: {
                (d["a"], d["b"]): d for d in json.load(open(os.path.join(world, f"{scan}.{tag}.pairs.json")))
            }
            truth_path = os.path.join(world, "connectivity", f"{scan}_connectivity.json")
            truth = json.load(open(truth_path))
            n = len(truth)
            edges = rejoin(read(strict_tag), read(loose_tag), n)
            graph = json.loads(json.dumps(truth))
            for v in graph:
                v["unobstructed"] = [False] * n
            for a, b in edges:
                graph[a]["unobstructed"][b] = graph[b]["unobstructed"][a] = True
            out = os.path.join(world, f"{scan}.{strict_tag}-{loose_tag}.json")
            with open(out + ".tmp", "w") as f:
                json.dump(graph, f)
            os.replace(out + ".tmp", out)
            scored = subprocess.run(
                [binary, "eval-map", "--pred", out, "--truth", truth_path, "--paths", "30", "--seed", "0", "--json"],
                capture_output=True,
                text=True,
                check=True,
            )
            scores = json.loads(scored.stdout)
            for k in keys:
                total[k] += scores.get(k) or 0
            per_house.append(f"{scores['paths_traversable']}/{scores.get('storey_paths_traversable') or 0}")
        p = total["correct_edges"] / total["predicted_edges"]
        r = total["correct_edges"] / total["true_edges"]
        print(
            f"{world}: P {p:.3f} R {r:.3f} F1 {2 * p * r / (p + r):.3f} routes {total['paths_traversable']}"
            f" between storeys {total['storey_paths_traversable']}  per house {' '.join(per_house)}"
        )


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Which false edges spoil the routes of the houses that miss the issue's route bars (issue 25).

For every house of the storeys run's worlds whose `eval-map` scores walk fewer than 27 of 30 routes
or fewer than 8 of 10 between storeys, the predicted graph's fewest-edge path (the thesis's unit
weights, as `eval-map` takes it; ties may break another way) is followed between every two included viewpoints that the truth
connects, and each false edge is charged with the share of those paths it lies on. The false edges
carrying at least 5% are listed with their floor test (`map --decisions`), what the straight walk
meets in `layout.json` (`why_false.py`) and, for a join (`connect_components`), the true candidate
pairs between the two pieces it joined, least mismatched first. A diagnostic, not a measurement.

    [RULE=ours] python3 scripts/reproduce/storeys_failures.py OUT [SEED ...]
reads OUT/world-SEED/{scans.txt, SCAN.RULE.json, SCAN.RULE.pairs.json, SCAN.RULE.scores.json,
connectivity, SCAN/layout.json} as `storeys.sh` leaves them (every world-* folder without SEEDs;
the same for `real_graphs.sh`'s, whose 3.5 m rule is RULE=ours_3_5m).
"""
import collections
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import why_false  # noqa: E402

ROUTES, STOREY_ROUTES, CARRY = 27, 8, 0.05
RULE = os.environ.get("RULE", "ours")


def fewest_edge_paths(pa, cand):
    """For each start in cand, the BFS tree over pa: {goal: previous viewpoint}."""
    for src in cand:
        prev = {src: None}
        queue = [src]
        for x in queue:
            for y in pa[x]:
                if y not in prev:
                    prev[y] = x
                    queue.append(y)
        yield src, prev


def pieces_of(n, decisions):
    """Union-find roots of the graph of navigable decisions that were not joins."""
    parent = list(range(n))

    def root(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for d in decisions:
        if d["navigable"] and not d["joined"]:
            parent[root(d["a"])] = root(d["b"])
    return [root(i) for i in range(n)]


def house(world, scan):
    scores = json.load(open(f"{world}/{scan}.{RULE}.scores.json"))
    storeys_met = scores["storey_paths"] == 0 or scores["storey_paths_traversable"] >= STOREY_ROUTES
    if scores["paths_traversable"] >= ROUTES and storeys_met:
        return None
    truth = json.load(open(f"{world}/connectivity/{scan}_connectivity.json"))
    pred = json.load(open(f"{world}/{scan}.{RULE}.json"))
    decisions = json.load(open(f"{world}/{scan}.{RULE}.pairs.json"))
    layout = json.load(open(f"{world}/{scan}/layout.json"))
    n = len(truth)
    pa = [[j for j, u in enumerate(v["unobstructed"]) if u] for v in pred]
    ta = [{j for j, u in enumerate(v["unobstructed"]) if u} for v in truth]
    by_pair = {(min(d["a"], d["b"]), max(d["a"], d["b"])): d for d in decisions}
    cand = [i for i in range(n) if truth[i]["included"] and ta[i]]
    # The truth's components: only pairs it connects are routes.
    component, tadj = {}, [sorted(t) for t in ta]
    for src in cand:
        if src not in component:
            _, reach = next(fewest_edge_paths(tadj, [src]))
            for x in reach:
                component[x] = src
    carry, total = collections.Counter(), 0
    for src, prev in fewest_edge_paths(pa, cand):
        for goal in cand:
            if goal == src or goal not in prev or component[goal] != component[src]:
                continue
            total += 1
            false, x = set(), goal
            while prev[x] is not None:
                if x not in ta[prev[x]]:
                    false.add((min(x, prev[x]), max(x, prev[x])))
                x = prev[x]
            carry.update(false)
    lines = [f"{scan}: {scores['paths_traversable']} of {scores['paths']} routes, "
             f"{scores['storey_paths_traversable']} of {scores['storey_paths']} between storeys, "
             f"F1 {scores['f1']:.3f}"]
    obst = why_false.obstacles(layout)
    roots = pieces_of(n, decisions)
    for (a, b), c in carry.most_common():
        if c < CARRY * max(total, 1):
            break
        d = by_pair[(a, b)]
        _, hits = why_false.meets(layout, truth, obst, a, b)
        kind = "join" if d["joined"] else "edge"
        floor = "untested" if d["floor"] is None else f"{d['floor']:.3f} differ, run {d['floor_run']}"
        lines.append(f"  {kind} {a}-{b} on {c / total:.0%} of paths: {d['distance']:.2f} m, climb "
                     f"{d['climb']:.2f}, {floor}; meets {', '.join(hits) or 'nothing found'}")
        if d["joined"]:
            ends = {roots[a], roots[b]}
            true = sorted((e for e in decisions
                           if {roots[e["a"]], roots[e["b"]]} == ends and e["b"] in ta[e["a"]]),
                          key=lambda e: 9.0 if e["floor"] is None else e["floor"])
            for e in true[:3]:
                floor = "untested" if e["floor"] is None else f"{e['floor']:.3f} differ, run {e['floor_run']}"
                lines.append(f"      true candidate {e['a']}-{e['b']}: {e['distance']:.2f} m, {floor}")
            if not true:
                lines.append("      no true candidate between its pieces")
    return lines


def main():
    out = sys.argv[1]
    seeds = sys.argv[2:] or sorted((f[len("world-"):] for f in os.listdir(out) if f.startswith("world-")),
                                   key=lambda s: (s.startswith("1s-"), int(s.removeprefix("1s-"))))
    missing = 0
    for seed in seeds:
        world = f"{out}/world-{seed}"
        for scan in open(f"{world}/scans.txt").read().split():
            if not os.path.exists(f"{world}/{scan}.{RULE}.scores.json"):
                continue
            lines = house(world, scan)
            if lines:
                missing += 1
                print(f"seed {seed} " + "\n".join(lines))
    print(f"{missing} houses miss a route bar")


if __name__ == "__main__":
    main()

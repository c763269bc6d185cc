#!/usr/bin/env python3
"""Chooses the mapper's own rule ("ours") on tuning houses and scores it on other houses.

Input: per-pair decisions written by `wayfinder map --decisions` with every candidate pair up to the
largest distance tried (a config with max_distance 3.5 and the free-floor test on), and the houses'
true connectivity. The rule family: distance <= D, SIFT matches > T in `both` directions or
`either`, object similarity >= O in `both` or `either` (or objects unused), and the free-floor
test's share of differing points <= F (or the test unused) with, when the test is used, fewer than
K differing points in a row on a lane (or no such limit). The best F1 on the tuning houses is
reported with its F1 on the held-out houses (before `connect_components` joins a graph's pieces).

    python3 scripts/reproduce/tune_mapper_rule.py --tune DECISIONS_DIR WORLD_DIR --test DECISIONS_DIR WORLD_DIR
"""
import argparse
import glob
import json
import os


def load(dec_dir, world):
    rows = []
    for f in sorted(glob.glob(os.path.join(dec_dir, "*.dec.json"))):
        scan = os.path.basename(f).split(".")[0]
        truth = json.load(open(os.path.join(world, "connectivity", f"{scan}_connectivity.json")))
        idx = {v["image_id"]: i for i, v in enumerate(truth)}
        n_true = sum(
            1
            for i, v in enumerate(truth)
            for j, u in enumerate(v["unobstructed"])
            if u and j > i and v["included"] and truth[j]["included"]
        )
        pairs = []
        for d in json.load(open(f)):
            t = truth[idx[d["a_id"]]]["unobstructed"][idx[d["b_id"]]]
            pairs.append((t, d["distance"], d["objects"], d["sift"], d.get("floor"), d.get("floor_run")))
        rows.append((scan, n_true, pairs))
    return rows


def score(houses, rule):
    tp = pp = nt = 0
    for _, n_true, pairs in houses:
        nt += n_true
        for p in pairs:
            if rule(p):
                pp += 1
                tp += p[0]
    prec = tp / max(pp, 1)
    rec = tp / max(nt, 1)
    return (2 * prec * rec / (prec + rec) if prec + rec else 0.0), prec, rec


def rules():
    agg = {"both": min, "either": max}
    for dist in [2.25, 2.5, 2.75, 3.0, 3.25, 3.5]:
        for sd in ["both", "either"]:
            for t in [None, 0, 5, 10, 15, 20, 30, 40] if sd == "both" else [0, 5, 10, 15, 20, 30, 40]:
                for od in ["none", "both", "either"]:
                    for o in [0.25, 0.34, 0.5] if od != "none" else [0.0]:
                        for f in [None, 0.0, 0.01, 0.02, 0.03, 0.04, 0.06, 0.1]:
                            for k in [None, 2, 3, 4] if f is not None else [None]:
                                def rule(p, dist=dist, s=agg[sd], t=t, od=od, o=o, f=f, k=k):
                                    ok_o = od == "none" or agg[od](p[2]) >= o
                                    ok_f = f is None or (p[4] is not None and p[4] <= f)
                                    ok_k = k is None or (p[5] is not None and p[5] < k)
                                    ok_s = t is None or s(p[3]) > t
                                    return p[1] <= dist and ok_s and ok_o and ok_f and ok_k
                                yield (dist, sd, t, od, o, f, k), rule


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tune", nargs=2, required=True)
    ap.add_argument("--test", nargs=2, required=True)
    a = ap.parse_args()
    tune, test = load(*a.tune), load(*a.test)
    ranked = sorted(((score(tune, r), k, r) for k, r in rules()), key=lambda x: -x[0][0])
    print("rule (distance, sift directions, sift > (None: unused), object directions, object >=, floor <=, run <): tune F1 P R | test F1 P R")
    for (f, p, r), k, rule in ranked[:5]:
        tf, tp, tr = score(test, rule)
        print(f"{k}: {f:.3f} {p:.3f} {r:.3f} | {tf:.3f} {tp:.3f} {tr:.3f}")
    print("best without the free-floor test:")
    for (f, p, r), k, rule in [x for x in ranked if x[1][5] is None][:3]:
        tf, tp, tr = score(test, rule)
        print(f"{k}: {f:.3f} {p:.3f} {r:.3f} | {tf:.3f} {tp:.3f} {tr:.3f}")
    print("best of distance and the free-floor test alone:")
    for (f, p, r), k, rule in [x for x in ranked if x[1][1:5] == ("both", None, "none", 0.0) and x[1][5] is not None][:3]:
        tf, tp, tr = score(test, rule)
        print(f"{k}: {f:.3f} {p:.3f} {r:.3f} | {tf:.3f} {tp:.3f} {tr:.3f}")
    best_d = ranked[0][1][0]
    dist_only = lambda p: p[1] <= best_d
    print("distance only (%.2f m): tune %.3f %.3f %.3f | test %.3f %.3f %.3f"
          % ((best_d,) + score(tune, dist_only) + score(test, dist_only)))
    thesis = next(r for k, r in rules() if k == (2.25, "both", 20, "both", 0.5, None, None))
    print("thesis (2.25, both, 20, both, 0.5): tune %.3f %.3f %.3f | test %.3f %.3f %.3f"
          % (score(tune, thesis) + score(test, thesis)))


if __name__ == "__main__":
    main()

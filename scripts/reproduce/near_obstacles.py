#!/usr/bin/env python3
"""How near the true level walks of at least MIN metres pass an obstacle, and how many the map
keeps (issue 25, `real_graphs.sh`'s worlds). For each such walk of the ground truth that the mapper
judged (`map --decisions`), the distance from the straight walk to the nearest obstacle of its
storey in `layout.json` (`why_false.py`'s walls and footprints, the stairwell left out), and whether
the walk was kept, failed the floor test (share or run), or failed otherwise (the witness under a
tripod, a demotion). Walks within 0.3 m of a potted plant's pot, whose leaves spread 0.32 m, are
counted apart. A true walk keeps the body's 0.1 m from every obstacle, so the nearest bucket starts
there. A second table takes the walks of 1 m or more with nothing within 0.25 m by their length,
half a metre at a time. A diagnostic, not a measurement.

    python3 scripts/reproduce/near_obstacles.py OUT [RULE] [MIN]
reads OUT/world-*/{scans.txt, SCAN.RULE.pairs.json, connectivity, SCAN/layout.json}; RULE
defaults to `ours`, MIN to 3.5.
"""
import collections
import glob
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import why_false  # noqa: E402


def point_rect(p, r):
    x0, y0, x1, y1 = r
    return math.hypot(max(x0 - p[0], 0, p[0] - x1), max(y0 - p[1], 0, p[1] - y1))


def point_segment(p, a, b):
    vx, vy = b[0] - a[0], b[1] - a[1]
    n = vx * vx + vy * vy
    t = max(0.0, min(1.0, ((p[0] - a[0]) * vx + (p[1] - a[1]) * vy) / n)) if n else 0.0
    return math.hypot(a[0] + t * vx - p[0], a[1] + t * vy - p[1])


def segment_rect(a, b, r):
    """Distance from the segment a-b to the rectangle r (0 when they meet)."""
    if why_false.seg_hits_rect(a, b, r):
        return 0.0
    x0, y0, x1, y1 = r
    corners = [(x0, y0), (x0, y1), (x1, y0), (x1, y1)]
    return min([point_rect(a, r), point_rect(b, r)] + [point_segment(c, a, b) for c in corners])


def kind(near, plant):
    if plant < 0.3:
        return "within 0.3 m of a plant's pot"
    if near < 0.15:
        return "an obstacle 0.10 to 0.15 m off"
    if near < 0.25:
        return "an obstacle 0.15 to 0.25 m off"
    return "nothing within 0.25 m"


def main():
    out = sys.argv[1]
    rule = sys.argv[2] if len(sys.argv) > 2 else "ours"
    least = float(sys.argv[3]) if len(sys.argv) > 3 else 3.5
    count = collections.Counter()
    clear = collections.defaultdict(lambda: (0, 0))
    for world in sorted(glob.glob(f"{out}/world-*")):
        for scan in open(f"{world}/scans.txt").read().split()[:5]:
            pairs = f"{world}/{scan}.{rule}.pairs.json"
            if not os.path.exists(pairs):
                continue
            truth = json.load(open(f"{world}/connectivity/{scan}_connectivity.json"))
            layout = json.load(open(f"{world}/{scan}/layout.json"))
            obst = why_false.obstacles(layout)
            storey_of = layout.get("viewpoint_storeys", {})
            idx = {v["image_id"]: i for i, v in enumerate(truth)}
            pos = [(v["pose"][3], v["pose"][7]) for v in truth]
            for d in json.load(open(pairs)):
                if d["climb"] > 0.25 or d["distance"] < 1.0:
                    continue
                if not truth[idx[d["a_id"]]]["unobstructed"][idx[d["b_id"]]]:
                    continue
                a, b = pos[idx[d["a_id"]]], pos[idx[d["b_id"]]]
                here = [(n, segment_rect(a, b, r))
                        for n, r in obst.get(storey_of.get(d["a_id"], 0), []) if n != "stairwell"]
                near = min((x for _, x in here), default=9.0)
                plant = min((x for n, x in here if n == "potted plant"), default=9.0)
                floor_failed = d["floor"] is not None and (d["floor"] > 0.03 or d["floor_run"] > 3)
                state = "kept" if d["navigable"] else ("floor" if floor_failed else "other")
                if near >= 0.25 and plant >= 0.3:
                    band = math.floor(d["distance"] * 2) / 2
                    clear[band] = (clear[band][0] + 1, clear[band][1] + d["navigable"])
                if d["distance"] >= least:
                    count[(kind(near, plant), state)] += 1
    print(f"| true level walks of {least:g} m or more ({rule}) | walks | kept | failed the floor test | failed otherwise |")
    print("|---|---|---|---|---|")
    for k in ["nothing within 0.25 m", "an obstacle 0.15 to 0.25 m off", "an obstacle 0.10 to 0.15 m off",
              "within 0.3 m of a plant's pot"]:
        n = sum(count[(k, s)] for s in ["kept", "floor", "other"])
        print(f"| {k} | {n} | {count[(k, 'kept')]} | {count[(k, 'floor')]} | {count[(k, 'other')]} |")
    print()
    print(f"| true level walks with nothing within 0.25 m ({rule}), length (m) | walks | kept |")
    print("|---|---|---|")
    for band in sorted(clear):
        n, kept = clear[band]
        print(f"| {band:g} to {band + 0.5:g} | {n} | {kept} ({kept / n:.0%}) |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""What `stairs_one_foot` (src/mapper/mod.rs) would cost on the real Matterport3D graphs: of the
viewpoints with a climb down (a partner whose camera is 0.25 to 1.2 m lower), how many partners
below each has, and how many edges the rule drops when it keeps, per viewpoint and per floor below
(partners within 0.25 m of each other), one climb. The real graphs carry no floor mismatch, so the
kept one here is the nearest; the mapper keeps the least mismatched. Also how many scans the drop
leaves in more pieces (edges between included viewpoints only, as the simulator reads them).
For `stairs_one_head`, how many viewpoints with a climb up have a single partner above; for
`stairs_in_line`, how far the partners below a stop with a single partner above lie from it (the
angle at the stop; 180 degrees: straight on).

    python3 scripts/reproduce/one_foot_real.py [CONNECTIVITY_DIR]   # default ../shared/data/connectivity
"""
import collections
import glob
import json
import math
import os
import sys

STEP, CLIMB = 0.25, 1.2


def pieces(n, adj):
    seen, count = [False] * n, 0
    for s in range(n):
        if seen[s]:
            continue
        count += 1
        seen[s] = True
        stack = [s]
        while stack:
            u = stack.pop()
            for v in adj[u]:
                if not seen[v]:
                    seen[v] = True
                    stack.append(v)
    return count


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        os.path.dirname(__file__), "../../../shared/data/connectivity")
    files = sorted(glob.glob(os.path.join(root, "*_connectivity.json")))
    if not files:
        sys.exit(f"no *_connectivity.json under {root}")
    partners = collections.Counter()
    above = collections.Counter()
    angles = []
    edges = dropped = split = 0
    for f in files:
        vps = json.load(open(f))
        n = len(vps)
        pos = [(v["pose"][3], v["pose"][7], v["pose"][11]) for v in vps]
        inc = [v["included"] for v in vps]
        adj = [{j for j, u in enumerate(v["unobstructed"]) if u and j != i and inc[i] and inc[j]}
               for i, v in enumerate(vps)]
        edges += sum(len(a) for a in adj) // 2
        kept = [set(a) for a in adj]
        for i in range(n):
            down = sorted((j for j in adj[i] if STEP < pos[i][2] - pos[j][2] <= CLIMB),
                          key=lambda j: pos[j][2])
            if down:
                partners[len(down)] += 1
            while down:
                floor = [j for j in down if pos[j][2] - pos[down[0]][2] <= STEP]
                down = [j for j in down if j not in floor]
                near = min(floor, key=lambda j: (pos[i][0] - pos[j][0]) ** 2 + (pos[i][1] - pos[j][1]) ** 2)
                for j in floor:
                    if j != near and j in kept[i]:
                        kept[i].discard(j)
                        kept[j].discard(i)
                        dropped += 1
        split += pieces(n, kept) > pieces(n, adj)
        for i in range(n):
            up = [j for j in adj[i] if STEP < pos[j][2] - pos[i][2] <= CLIMB]
            if up:
                above[len(up)] += 1
            if len(up) != 1:
                continue
            u = up[0]
            for j in adj[i]:
                if STEP < pos[i][2] - pos[j][2] <= CLIMB:
                    a = math.atan2(pos[j][1] - pos[i][1], pos[j][0] - pos[i][0]) - \
                        math.atan2(pos[u][1] - pos[i][1], pos[u][0] - pos[i][0])
                    angles.append(abs(math.degrees((a + math.pi) % (2 * math.pi) - math.pi)))
    with_down = sum(partners.values())
    if not with_down:
        sys.exit(f"no viewpoint of the {len(files)} graphs under {root} climbs down")
    print(f"{len(files)} scans, {edges} edges; {with_down} viewpoints with a climb down")
    print("partners below: " + ", ".join(f"{k}: {partners[k]}" for k in sorted(partners)))
    print(f"a single partner below: {partners[1] / with_down:.1%}")
    print(f"one climb per viewpoint and floor below drops {dropped} edges ({dropped / edges:.1%}); "
          f"scans left in more pieces: {split}")
    with_up = sum(above.values())
    if not with_up or not angles:
        return
    print(f"{with_up} viewpoints with a climb up; a single partner above: {above[1] / with_up:.1%}")
    angles.sort()
    print(f"partners below a stop with one partner above: {len(angles)}, at a median angle "
          f"of {angles[len(angles) // 2]:.0f} degrees to it (180: opposite); at least 90: "
          f"{sum(a >= 90 for a in angles) / len(angles):.1%}, at least 120: "
          f"{sum(a >= 120 for a in angles) / len(angles):.1%}")


if __name__ == "__main__":
    main()

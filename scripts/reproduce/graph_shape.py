"""The shape of navigation graphs as `wayfinder graph-stats` takes it, for real_graphs.sh's grid
and scripts/fixtures/make_graph_shape_fixture.py: the horizontal lengths of the edges between
included viewpoints, and each included viewpoint's distance (3D) to its nearest other one."""
import glob
import json
import math


def shape(*dirs):
    """Sorted edge lengths and nearest-viewpoint distances over every `*_connectivity.json` of
    `dirs`, and the number of scans."""
    edges, nearest, scans = [], [], 0
    for f in sorted(f for d in dirs for f in glob.glob(f"{d}/*_connectivity.json")):
        t = json.load(open(f))
        scans += 1
        inc = [i for i, v in enumerate(t) if v["included"]]
        p = {i: (t[i]["pose"][3], t[i]["pose"][7], t[i]["pose"][11]) for i in inc}
        for i in inc:
            others = [math.dist(p[i], p[j]) for j in inc if j != i]
            if others:
                nearest.append(min(others))
            edges += [math.dist(p[i][:2], p[j][:2]) for j in inc
                      if j > i and t[i]["unobstructed"][j]]
    return sorted(edges), sorted(nearest), scans

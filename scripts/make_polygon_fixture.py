#!/usr/bin/env python3
"""Writes tests/fixtures/polygon_reference.json: polygons (convex, concave, partly outside the image,
degenerate) with pycocotools' RLE counts for each (`frPyObjects`) and their area.

    pip install pycocotools
    python3 scripts/make_polygon_fixture.py
"""
import json
import os

from pycocotools import mask as mask_utils

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "polygon_reference.json")

H, W = 37, 53
POLYGONS = [
    [3.2, 4.7, 30.1, 5.5, 28.4, 25.9, 6.0, 22.2],
    [10, 10, 40, 12, 25, 20, 42, 33, 8, 30],
    [-5.5, -3.0, 20.2, 2.0, 60.0, 40.0, 1.0, 36.9],
    [0.5, 0.5, 52.4, 0.6, 52.5, 36.4, 0.4, 36.5],
    [12.0, 12.0, 12.5, 12.0, 12.25, 12.7],
    [44.44, 3.33, 50.01, 17.77, 38.88, 19.99],
]


def main():
    cases = []
    for p in POLYGONS:
        r = mask_utils.frPyObjects([p], H, W)[0]
        cases.append({"polygon": p, "counts": rle_counts(r),
                      "area": int(mask_utils.area(r))})
    with open(OUT, "w") as f:
        json.dump({"source": "scripts/make_polygon_fixture.py (pycocotools)", "height": H, "width": W, "cases": cases}, f)
    print(f"wrote {OUT}")


def rle_counts(r):
    # Uncompressed counts (column-major runs, zeros first) of the decoded mask.
    m = mask_utils.decode(r).flatten(order="F")
    counts, cur, run = [], 0, 0
    for v in m:
        if v != cur:
            counts.append(run)
            run, cur = 0, v
        run += 1
    counts.append(run)
    return counts


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reference COCO RLE encodings from pycocotools for tests/fixtures/rle_reference.json.

    pip install pycocotools numpy
    python3 scripts/make_rle_fixture.py > tests/fixtures/rle_reference.json

Each case is a small binary mask (row-major, as nested lists) with what pycocotools computes:
the compressed counts string, the uncompressed counts, the area and the bounding box.
"""
import json

import numpy as np
from pycocotools import mask as mask_utils


def case(name, m):
    m = np.asfortranarray(m.astype(np.uint8))
    rle = mask_utils.encode(m)
    # Uncompressed counts: run lengths in column-major order, zeros first.
    flat = m.flatten(order="F")
    counts, current, run = [], 0, 0
    for v in flat:
        if v != current:
            counts.append(run)
            run, current = 0, v
        run += 1
    counts.append(run)
    return {
        "name": name,
        "height": int(m.shape[0]),
        "width": int(m.shape[1]),
        "mask": m.tolist(),
        "counts": rle["counts"].decode("ascii"),
        "uncompressed": counts,
        "area": int(mask_utils.area(rle)),
        "bbox": [float(v) for v in mask_utils.toBbox(rle)],
    }


rng = np.random.default_rng(7)
cases = []
cases.append(case("empty", np.zeros((4, 5))))
cases.append(case("full", np.ones((3, 4))))
m = np.zeros((6, 7)); m[1:4, 2:6] = 1
cases.append(case("rectangle", m))
m = np.zeros((5, 5)); m[0, 0] = 1
cases.append(case("top_left_pixel", m))
m = np.zeros((9, 11)); m[2:8, 1:4] = 1; m[0:3, 7:11] = 1
cases.append(case("two_blobs", m))
cases.append(case("random_sparse", rng.random((12, 10)) < 0.2))
cases.append(case("random_dense", rng.random((20, 17)) < 0.7))
# Long runs need multi-byte counts and negative differences.
m = np.zeros((60, 45)); m[3:58, 5:40] = 1; m[20:30, 15:25] = 0
cases.append(case("large_with_hole", m))
print(json.dumps(cases))

#!/usr/bin/env python3
"""Writes tests/fixtures/cocoeval_reference.json: a small COCO ground truth (4 images, 3 categories,
RLE masks, one crowd region, objects of every area range) and detections (boxes, scores, RLE masks;
some good, some shifted, some false), with pycocotools' COCOeval stats for `bbox` and `segm`.

    pip install pycocotools numpy
    python3 scripts/make_cocoeval_fixture.py
"""
import json
import os

import numpy as np
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "cocoeval_reference.json")


def rle(m):
    r = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
    r["counts"] = r["counts"].decode("ascii")
    return r


def main():
    rng = np.random.default_rng(3)
    H, W = 120, 160
    images, anns, dets = [], [], []
    aid = 1
    for img in range(1, 5):
        images.append({"id": img, "file_name": f"{img}.png", "width": W, "height": H})
        for k in range(int(rng.integers(3, 7))):
            cat = int(rng.integers(1, 4))
            side = [6, 20, 50, 110][int(rng.integers(0, 4))]
            w = int(max(3, side * rng.uniform(0.6, 1.2)))
            h = int(max(3, side * rng.uniform(0.6, 1.2)))
            w, h = min(w, W - 2), min(h, H - 2)
            x, y = int(rng.integers(0, W - w)), int(rng.integers(0, H - h))
            m = np.zeros((H, W), np.uint8)
            m[y:y + h, x:x + w] = 1
            if w > 8 and h > 8:
                m[y:y + h // 3, x:x + w // 3] = 0
            crowd = 1 if (img == 2 and k == 0) else 0
            r = rle(m)
            anns.append({"id": aid, "image_id": img, "category_id": cat, "iscrowd": crowd,
                         "area": float(mask_utils.area(r)), "bbox": [float(v) for v in mask_utils.toBbox(r)],
                         "segmentation": r})
            aid += 1
            # Detections: a shifted copy (sometimes of the wrong class), and now and then a false one.
            for _ in range(int(rng.integers(0, 3))):
                dx, dy = int(rng.integers(-w // 3 - 1, w // 3 + 2)), int(rng.integers(-h // 3 - 1, h // 3 + 2))
                dm = np.roll(np.roll(m, dy, 0), dx, 1)
                dr = rle(dm)
                dcat = cat if rng.uniform() < 0.8 else int(rng.integers(1, 4))
                dets.append({"image_id": img, "category_id": dcat, "score": round(float(rng.uniform(0.05, 1.0)), 4),
                             "bbox": [float(v) for v in mask_utils.toBbox(dr)], "segmentation": dr})
        for _ in range(2):
            x, y = int(rng.integers(0, W - 20)), int(rng.integers(0, H - 20))
            m = np.zeros((H, W), np.uint8)
            m[y:y + 15, x:x + 18] = 1
            r = rle(m)
            dets.append({"image_id": img, "category_id": int(rng.integers(1, 4)), "score": round(float(rng.uniform(0.05, 0.6)), 4),
                         "bbox": [float(v) for v in mask_utils.toBbox(r)], "segmentation": r})
    gt = {"images": images, "annotations": anns,
          "categories": [{"id": i, "name": f"c{i}", "supercategory": "x"} for i in range(1, 4)]}
    coco = COCO()
    coco.dataset = json.loads(json.dumps(gt))
    coco.createIndex()
    stats = {}
    for kind in ["bbox", "segm"]:
        d = json.loads(json.dumps(dets))
        if kind == "bbox":
            for x in d:
                x.pop("segmentation")
        res = coco.loadRes(d)
        e = COCOeval(coco, res, kind)
        e.evaluate()
        e.accumulate()
        e.summarize()
        stats[kind] = [float(v) for v in e.stats]
    with open(OUT, "w") as f:
        json.dump({"source": "scripts/make_cocoeval_fixture.py (pycocotools)", "gt": gt, "detections": dets, "stats": stats}, f)
    print(f"wrote {OUT}: {len(anns)} objects, {len(dets)} detections")


if __name__ == "__main__":
    main()

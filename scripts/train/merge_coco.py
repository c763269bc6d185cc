#!/usr/bin/env python3
"""Merges the `views_coco.json` of every house of a generated scans folder into one COCO file,
`DIR/coco.json`, with image ids made unique and file names relative to DIR
(`{scan}/views/{file}`), for train-detector and eval-detector.

    python3 scripts/train/merge_coco.py runs/detector_data/train
    python3 scripts/train/merge_coco.py runs/detector_data/train one two   # DIR/one, DIR/two

With subfolders, each is a scans folder of its own (`DIR/SUB/scans.txt`) and the file names are
`SUB/{scan}/views/{file}`.
"""
import json
import os
import sys


def main():
    root = sys.argv[1]
    subs = sys.argv[2:] or [""]
    out = {"images": [], "annotations": [], "categories": None}
    img_id = ann_id = 0
    scans = [(sub, scan) for sub in subs for scan in open(os.path.join(root, sub, "scans.txt")).read().split()]
    for sub, scan in scans:
        d = json.load(open(os.path.join(root, sub, scan, "views_coco.json")))
        out["categories"] = d["categories"]
        remap = {}
        for im in d["images"]:
            img_id += 1
            remap[im["id"]] = img_id
            out["images"].append({**im, "id": img_id, "file_name": os.path.join(sub, scan, "views", im["file_name"])})
        for a in d["annotations"]:
            ann_id += 1
            out["annotations"].append({**a, "id": ann_id, "image_id": remap[a["image_id"]]})
    tmp = os.path.join(root, "coco.json.tmp")
    json.dump(out, open(tmp, "w"))
    os.replace(tmp, os.path.join(root, "coco.json"))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reference SIFT results from OpenCV for tests/fixtures/sift_reference.json.

    pip install opencv-python-headless numpy
    python3 scripts/make_sift_fixture.py VIEW.jpg tests/fixtures

VIEW is any photo-like image (the tests use a view rendered by `wayfinder world`, see
tests/fixtures/README.md). The script writes, into the fixtures folder:
  sift_view.png           VIEW resized to 320x240 (lossless, so both sides read the same pixels)
  sift_pattern.png        a synthetic 256x192 image of blobs, squares and a checkerboard
  sift_view_rot30.png     sift_view.png rotated by 30 degrees and scaled by 0.8 about its centre
  sift_reference.json     OpenCV's keypoints (x, y, size, angle, response, octave) and descriptors
                          (hex) for the two first images, and for the pair (view, rotated view): the
                          affine matrix, OpenCV's ratio-0.7 matches and how many are geometrically
                          correct (within 3 px under the known transform).
"""
import json
import os
import sys

import cv2
import numpy as np


def features(path):
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    sift = cv2.SIFT_create()
    kps, desc = sift.detectAndCompute(img, None)
    return kps, desc


def record(path, name):
    kps, desc = features(path)
    return {
        "file": name,
        "keypoints": [
            {"x": k.pt[0], "y": k.pt[1], "size": k.size, "angle": k.angle, "response": k.response, "octave": k.octave}
            for k in kps
        ],
        "descriptors": [bytes(d.astype(np.uint8)).hex() for d in desc],
    }


def pattern():
    rng = np.random.default_rng(3)
    img = np.full((192, 256, 3), 128, np.uint8)
    for _ in range(25):
        c = (int(rng.integers(10, 246)), int(rng.integers(10, 182)))
        r = int(rng.integers(3, 18))
        color = tuple(int(v) for v in rng.integers(0, 256, 3))
        cv2.circle(img, c, r, color, -1)
    for _ in range(12):
        x, y = int(rng.integers(0, 230)), int(rng.integers(0, 170))
        s = int(rng.integers(6, 26))
        color = tuple(int(v) for v in rng.integers(0, 256, 3))
        cv2.rectangle(img, (x, y), (x + s, y + s), color, -1)
    for i in range(8):
        for j in range(8):
            if (i + j) % 2 == 0:
                img[140 + 6 * i:146 + 6 * i, 10 + 6 * j:16 + 6 * j] = 20
    return cv2.GaussianBlur(img, (0, 0), 0.8)


def main():
    src, out = sys.argv[1], sys.argv[2]
    view = cv2.resize(cv2.imread(src, cv2.IMREAD_COLOR), (320, 240), interpolation=cv2.INTER_AREA)
    view_path = os.path.join(out, "sift_view.png")
    cv2.imwrite(view_path, view)
    pattern_path = os.path.join(out, "sift_pattern.png")
    cv2.imwrite(pattern_path, pattern())
    m = cv2.getRotationMatrix2D((160.0, 120.0), 30.0, 0.8)
    rot = cv2.warpAffine(view, m, (320, 240), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    rot_path = os.path.join(out, "sift_view_rot30.png")
    cv2.imwrite(rot_path, rot)

    ka, da = features(view_path)
    kb, db = features(rot_path)
    matches = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    good = [p[0] for p in matches if len(p) == 2 and p[0].distance < 0.7 * p[1].distance]
    correct = 0
    for g in good:
        x, y = ka[g.queryIdx].pt
        px = m[0, 0] * x + m[0, 1] * y + m[0, 2]
        py = m[1, 0] * x + m[1, 1] * y + m[1, 2]
        qx, qy = kb[g.trainIdx].pt
        correct += (px - qx) ** 2 + (py - qy) ** 2 <= 9.0
    ref = {
        "opencv": cv2.__version__,
        "images": [record(view_path, "sift_view.png"), record(pattern_path, "sift_pattern.png")],
        "pair": {
            "a": "sift_view.png",
            "b": "sift_view_rot30.png",
            "matrix": m.tolist(),
            "keypoints_b": len(kb),
            "matches": len(good),
            "correct": int(correct),
        },
    }
    with open(os.path.join(out, "sift_reference.json"), "w") as f:
        json.dump(ref, f)
    print(f"view {len(ka)} keypoints, rotated {len(kb)}, {len(good)} matches, {correct} correct")


if __name__ == "__main__":
    main()

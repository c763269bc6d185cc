#!/usr/bin/env python3
"""OpenCV's side of `wayfinder bench sift A B`: detect + describe of A and ratio matching of A's
descriptors against B's, median of --repeat runs, with --threads OpenCV threads.

    pip install opencv-python-headless numpy
    python3 scripts/reference/bench_sift_opencv.py A B --threads 1
"""
import argparse
import time

import cv2


def median_ms(repeat, f):
    f()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    a = cv2.imread(args.a, cv2.IMREAD_COLOR)
    b = cv2.imread(args.b, cv2.IMREAD_COLOR)
    sift = cv2.SIFT_create()
    ka, da = sift.detectAndCompute(a, None)
    kb, db = sift.detectAndCompute(b, None)
    detect = median_ms(args.repeat, lambda: sift.detectAndCompute(a, None))
    bf = cv2.BFMatcher(cv2.NORM_L2)

    def match():
        return [p for p in bf.knnMatch(da, db, k=2) if len(p) == 2 and p[0].distance < 0.7 * p[1].distance]

    good = len(match())
    matching = median_ms(args.repeat, match)
    h, w = a.shape[:2]
    print(f"opencv {cv2.__version__} threads={args.threads} {w}x{h} keypoints={len(ka)} "
          f"detect+describe_ms={detect:.1f} match_ms={matching:.1f} ({len(da)}x{len(db)} descriptors, {good} good)")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Two photo-like 640x480 test images for the SIFT benchmark: 1/f^1.2 noise, whose statistics resemble
natural photographs' (about 1,300 and 900 OpenCV keypoints, like a 640x480 photo), at two seeds (the second shares the first's lower half, so the pair
matches in part). Written as PNG so both sides read the same pixels.

    python3 scripts/reference/make_bench_images.py OUT_DIR
"""
import sys

import cv2
import numpy as np


def pink(seed, h=480, w=640, beta=1.2, contrast=42.0):
    rng = np.random.default_rng(seed)
    f = np.fft.fft2(rng.standard_normal((h, w, 3)), axes=(0, 1))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    amp = 1.0 / np.maximum(np.sqrt(fx * fx + fy * fy), 1.0 / max(h, w)) ** beta
    img = np.real(np.fft.ifft2(f * amp[:, :, None], axes=(0, 1)))
    img = (img - img.mean()) / img.std()
    return np.clip(128 + contrast * img, 0, 255).astype(np.uint8)


out = sys.argv[1]
a = pink(1)
b = pink(2)
b[240:] = a[240:]
cv2.imwrite(f"{out}/bench_a.png", a)
cv2.imwrite(f"{out}/bench_b.png", b)

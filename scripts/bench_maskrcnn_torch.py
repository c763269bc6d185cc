#!/usr/bin/env python3
"""Times torchvision's Mask R-CNN ResNet-101 FPN (random weights, 43 classes + background, every box
kept so the heads see 100 detections) on one random image at the given size, the twin of
`wayfinder bench detector`: backbone + FPN, and end to end.

    pip install torch torchvision
    python3 scripts/bench_maskrcnn_torch.py --threads 2 --size 480x640
"""
import argparse
import statistics
import time

import torch
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.backbone_utils import resnet_fpn_backbone


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--size", default="480x640")
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    h, w = map(int, a.size.split("x"))
    backbone = resnet_fpn_backbone(backbone_name="resnet101", weights=None, trainable_layers=3)
    model = MaskRCNN(backbone, num_classes=44, min_size=min(h, w), max_size=max(h, w), box_score_thresh=0.0).eval()
    image = torch.rand(3, h, w)
    backbone_t, total_t, n = [], [], 0
    with torch.no_grad():
        for i in range(a.repeat + 1):
            images, _ = model.transform([image])
            t = time.perf_counter()
            model.backbone(images.tensors)
            b = time.perf_counter() - t
            t = time.perf_counter()
            out = model([image])[0]
            e = time.perf_counter() - t
            n = len(out["boxes"])
            if i:
                backbone_t.append(b)
                total_t.append(e)
    print(f"torchvision {__import__('torchvision').__version__} ({h}x{w}, {a.threads} threads, {n} detections): "
          f"backbone + FPN {statistics.median(backbone_t) * 1e3:.0f} ms, end to end {statistics.median(total_t) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Times torchvision's Mask R-CNN ResNet-101 FPN (random weights, 43 classes + background, every box
kept so the heads see 100 detections) on one random image at the given size, the twin of
`wayfinder bench detector`: backbone + FPN, and end to end.

    pip install torch torchvision
    python3 scripts/reference/bench_maskrcnn_torch.py --threads 2 --size 480x640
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
    p.add_argument("--train", action="store_true", help="time a training step (trainable_layers=3, SGD)")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    h, w = map(int, a.size.split("x"))
    backbone = resnet_fpn_backbone(backbone_name="resnet101", weights=None, trainable_layers=3)
    # Random weights with frozen identity batch norm overflow through 33 blocks: damp every residual
    # branch (bn3.weight = 0.2), as `wayfinder bench detector` does, so the heads see real boxes.
    with torch.no_grad():
        for name, buf in backbone.body.named_buffers():
            if name.endswith("bn3.weight"):
                buf.fill_(0.2)
    model = MaskRCNN(backbone, num_classes=44, min_size=min(h, w), max_size=max(h, w), box_score_thresh=0.0).eval()
    image = torch.rand(3, h, w)
    if a.train:
        return bench_train(model, image, a)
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


def bench_train(model, image, a):
    h, w = image.shape[1:]
    boxes = torch.tensor([[40.0, 50.0, 200.0, 220.0], [300.0, 100.0, 520.0, 400.0], [100.0, 300.0, 180.0, 460.0]])
    masks = torch.zeros(3, h, w, dtype=torch.uint8)
    for i, b in enumerate(boxes.int().tolist()):
        masks[i, b[1]:b[3], b[0]:b[2]] = 1
    target = {"boxes": boxes, "labels": torch.tensor([1, 2, 3]), "masks": masks}
    model.train()
    opt = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=0.001, momentum=0.9)
    times = []
    for i in range(a.repeat + 1):
        t = time.perf_counter()
        losses = model([image], [target])
        opt.zero_grad()
        sum(losses.values()).backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t)
    print(f"torchvision training step ({h}x{w}, trainable_layers 3, {a.threads} threads): {statistics.median(times) * 1e3:.0f} ms")


if __name__ == "__main__":
    main()

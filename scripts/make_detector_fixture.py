#!/usr/bin/env python3
"""Writes tests/fixtures/detector_tiny.safetensors: a tiny torchvision Mask R-CNN (ResNet-FPN
backbone, RPN, RoIAlign, box and mask heads) with a fixed seed and random weights (frozen batch norm
with random statistics), a fixed image, and the outputs of every stage, which src/detector/ must
reproduce.

    pip install torch torchvision safetensors
    python3 scripts/make_detector_fixture.py

The body is torchvision's `ResNet` with `Bottleneck` blocks of expansion 1 (instead of 4, to keep the
fixture small), layers [1, 1, 1, 1], width_per_group 8 and `FrozenBatchNorm2d`; the FPN is
torchvision's `BackboneWithFPN` (out_channels 16, `LastLevelMaxPool`). Keys: the model's state_dict
as torchvision names it (`backbone.`, `rpn.`, `roi_heads.`), `input` (1x3x64x96), `body.layer1..4` and
`fpn.0..3`, `fpn.pool`; then the whole `MaskRCNN` (5 classes, min_size 64, max_size 128, anchors 8 to
128, a 32-wide TwoMLPHead, a 16-channel mask head) on `image` (3x60x90 in [0, 1]): `transform.images`
(normalised, resized to 64x96, padded), `rpn.objectness.i` and `rpn.deltas.i` per level, `rpn.anchors`,
`rpn.proposals`, `box.roi_features`, `box.class_logits`, `box.box_regression`, `det.boxes`,
`det.scores`, `det.labels` (in the resized image), `mask.roi_features`, `mask.logits`, and the final
`out.boxes`, `out.scores`, `out.labels`, `out.masks` (original size). The config is in the metadata.
"""
import json
import os

import torch
from safetensors.torch import save_file
from torchvision.models.detection import MaskRCNN
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.mask_rcnn import MaskRCNNHeads, MaskRCNNPredictor
from torchvision.models.resnet import Bottleneck, ResNet
from torchvision.ops import FrozenBatchNorm2d
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "detector_tiny.safetensors")


class TinyBottleneck(Bottleneck):
    expansion = 1


def full_model(backbone):
    torch.manual_seed(1)
    num_classes = 5
    anchors = AnchorGenerator(sizes=((8,), (16,), (32,), (64,), (128,)), aspect_ratios=((0.5, 1.0, 2.0),) * 5)
    model = MaskRCNN(
        backbone,
        num_classes=None,
        min_size=64,
        max_size=128,
        rpn_anchor_generator=anchors,
        rpn_pre_nms_top_n_test=200,
        rpn_post_nms_top_n_test=50,
        box_head=TwoMLPHead(16 * 7 * 7, 32),
        box_predictor=FastRCNNPredictor(32, num_classes),
        box_score_thresh=0.0,
        box_detections_per_img=10,
        mask_head=MaskRCNNHeads(16, [16, 16, 16, 16], 1),
        mask_predictor=MaskRCNNPredictor(16, 16, num_classes),
    ).eval()
    # Larger RPN weights so that the objectness scores spread.
    with torch.no_grad():
        for p in model.rpn.head.parameters():
            p.mul_(3.0)
    image = torch.rand(3, 60, 90)
    out = {f"{k}": v.contiguous() for k, v in model.state_dict().items()}
    out["image"] = image
    with torch.no_grad():
        images, _ = model.transform([image])
        out["transform.images"] = images.tensors
        feats = model.backbone(images.tensors)
        levels = list(feats.values())
        objectness, deltas = model.rpn.head(levels)
        for i, (o, d) in enumerate(zip(objectness, deltas)):
            out[f"rpn.objectness.{i}"] = o
            out[f"rpn.deltas.{i}"] = d
        out["rpn.anchors"] = model.rpn.anchor_generator(images, levels)[0]
        proposals, _ = model.rpn(images, feats)
        out["rpn.proposals"] = proposals[0]
        rh = model.roi_heads
        box_feats = rh.box_roi_pool(feats, proposals, images.image_sizes)
        out["box.roi_features"] = box_feats
        logits, regression = rh.box_predictor(rh.box_head(box_feats))
        out["box.class_logits"] = logits
        out["box.box_regression"] = regression
        boxes, scores, labels = rh.postprocess_detections(logits, regression, proposals, images.image_sizes)
        out["det.boxes"], out["det.scores"], out["det.labels"] = boxes[0], scores[0], labels[0]
        mask_feats = rh.mask_roi_pool(feats, boxes, images.image_sizes)
        out["mask.roi_features"] = mask_feats
        out["mask.logits"] = rh.mask_predictor(rh.mask_head(mask_feats))
        final = model([image])[0]
        for k in ["boxes", "scores", "labels", "masks"]:
            out[f"out.{k}"] = final[k]
    out["det.labels"] = out["det.labels"].to(torch.int64)
    out["out.labels"] = out["out.labels"].to(torch.int64)
    return out


def main():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    layers, width = [1, 1, 1, 1], 8
    body = ResNet(TinyBottleneck, layers, width_per_group=width, norm_layer=FrozenBatchNorm2d)
    # Random frozen statistics so that the folding into scale and shift is exercised.
    for m in body.modules():
        if isinstance(m, FrozenBatchNorm2d):
            n = m.weight.shape[0]
            m.weight.copy_(1.0 + 0.2 * torch.randn(n))
            m.bias.copy_(0.1 * torch.randn(n))
            m.running_mean.copy_(0.1 * torch.randn(n))
            m.running_var.copy_(0.5 + torch.rand(n))
    in_channels = [64, 128, 256, 512]
    model = BackboneWithFPN(
        body,
        return_layers={"layer1": "0", "layer2": "1", "layer3": "2", "layer4": "3"},
        in_channels_list=in_channels,
        out_channels=16,
        extra_blocks=LastLevelMaxPool(),
    ).eval()
    x = torch.randn(1, 3, 64, 96)
    tensors = {f"backbone.{k}": v.contiguous() for k, v in model.state_dict().items()}
    tensors["input"] = x
    with torch.no_grad():
        feats = {}
        h = body.maxpool(body.relu(body.bn1(body.conv1(x))))
        for i in range(1, 5):
            h = getattr(body, f"layer{i}")(h)
            feats[f"body.layer{i}"] = h
        out = model(x)
    tensors.update(feats)
    for k, v in out.items():
        tensors[f"fpn.{k}"] = v
    tensors.update(full_model(model))
    config = {
        "layers": layers,
        "width_per_group": width,
        "expansion": 1,
        "fpn_out_channels": 16,
        "torchvision": __import__("torchvision").__version__,
        "torch": torch.__version__,
    }
    save_file({k: v.contiguous() for k, v in tensors.items()}, OUT, metadata={"config": json.dumps(config)})
    print(f"wrote {OUT} ({os.path.getsize(OUT)} bytes), {len(tensors)} tensors")


if __name__ == "__main__":
    main()

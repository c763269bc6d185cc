#!/usr/bin/env python3
"""Writes tests/fixtures/detector_train.safetensors: one training forward and backward of the tiny
torchvision Mask R-CNN of make_detector_fixture.py (same seeds, so the same weights) on a 60x90
image with two ground-truth objects, and torchvision's RoIAlign gradients, which the Rust training
code must reproduce.

    pip install torch torchvision safetensors
    python3 scripts/make_detector_train_fixture.py

torchvision draws the sampled anchors and RoIs at random; the script records what it drew
(`rpn.sampled_pos`, `rpn.sampled_neg`, `roi.sampled_pos`, `roi.sampled_neg`) so the Rust side can use
the same. Also: the training proposals (`train.proposals`, before the ground truth is added), the RoI
heads' sampled proposals, labels and regression targets, the mask targets, the five losses and the
gradients of their sum for a few weights (`grad.<key>`). RoIAlign alone: `roialign.input`, `.boxes`
(with the batch index column), `.out` and `.grad` (of sum(out * r)) for sampling ratio 2 and for the
adaptive ratio (-1).
"""
import os

import torch
import torchvision.models.detection._utils as det_utils
import torchvision.models.detection.roi_heads as roi_heads_mod
from safetensors.torch import save_file
from torchvision.ops import roi_align

import make_detector_fixture as base

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "detector_train.safetensors")

records = []
_orig_sampler = det_utils.BalancedPositiveNegativeSampler.__call__


def recording_sampler(self, matched_idxs):
    pos, neg = _orig_sampler(self, matched_idxs)
    records.append((pos[0].nonzero().squeeze(1), neg[0].nonzero().squeeze(1)))
    return pos, neg


det_utils.BalancedPositiveNegativeSampler.__call__ = recording_sampler

_orig_select = roi_heads_mod.RoIHeads.select_training_samples
selected = {}


def recording_select(self, proposals, targets):
    selected["in"] = proposals[0].detach().clone()
    out = _orig_select(self, proposals, targets)
    p, matched, labels, regression = out
    selected["proposals"], selected["labels"], selected["targets"] = p[0], labels[0], regression[0]
    selected["matched"] = matched[0]
    return out


roi_heads_mod.RoIHeads.select_training_samples = recording_select

_orig_project = roi_heads_mod.project_masks_on_boxes


def recording_project(gt_masks, boxes, matched_idxs, M):
    t = _orig_project(gt_masks, boxes, matched_idxs, M)
    selected["mask_targets"] = t
    return t


roi_heads_mod.project_masks_on_boxes = recording_project


def build():
    torch.manual_seed(0)
    body_layers, width = [1, 1, 1, 1], 8
    body = base.ResNet(base.TinyBottleneck, body_layers, width_per_group=width, norm_layer=base.FrozenBatchNorm2d)
    for m in body.modules():
        if isinstance(m, base.FrozenBatchNorm2d):
            n = m.weight.shape[0]
            m.weight.copy_(1.0 + 0.2 * torch.randn(n))
            m.bias.copy_(0.1 * torch.randn(n))
            m.running_mean.copy_(0.1 * torch.randn(n))
            m.running_var.copy_(0.5 + torch.rand(n))
    backbone = base.BackboneWithFPN(
        body,
        return_layers={"layer1": "0", "layer2": "1", "layer3": "2", "layer4": "3"},
        in_channels_list=[64, 128, 256, 512],
        out_channels=16,
        extra_blocks=base.LastLevelMaxPool(),
    )
    torch.randn(1, 3, 64, 96)  # the backbone fixture's input, to keep the random stream aligned
    torch.manual_seed(1)
    anchors = base.AnchorGenerator(sizes=((8,), (16,), (32,), (64,), (128,)), aspect_ratios=((0.5, 1.0, 2.0),) * 5)
    model = base.MaskRCNN(
        backbone, num_classes=None, min_size=60, max_size=90, rpn_anchor_generator=anchors,
        rpn_pre_nms_top_n_train=200, rpn_post_nms_top_n_train=50,
        box_head=base.TwoMLPHead(16 * 7 * 7, 32), box_predictor=base.FastRCNNPredictor(32, 5),
        box_batch_size_per_image=32,
        mask_head=base.MaskRCNNHeads(16, [16, 16, 16, 16], 1), mask_predictor=base.MaskRCNNPredictor(16, 16, 5),
    )
    with torch.no_grad():
        for p in model.rpn.head.parameters():
            p.mul_(3.0)
    return model


def main():
    torch.set_num_threads(1)
    model = build()
    model.train()
    torch.manual_seed(5)
    image = torch.rand(3, 60, 90)
    masks = torch.zeros(2, 60, 90, dtype=torch.uint8)
    masks[0, 10:40, 8:50] = 1
    masks[1, 30:58, 55:88] = 1
    masks[1, 30:40, 55:65] = 0
    boxes = torch.tensor([[8.0, 10.0, 50.0, 40.0], [55.0, 30.0, 88.0, 58.0]])
    target = {"boxes": boxes, "labels": torch.tensor([2, 4]), "masks": masks}
    torch.manual_seed(7)
    losses = model([image], [target])
    total = sum(losses.values())
    total.backward()
    out = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    out["image"] = image
    out["gt.boxes"] = boxes
    out["gt.labels"] = target["labels"].to(torch.int64)
    out["gt.masks"] = masks.to(torch.float32)
    (rpn_pos, rpn_neg), (roi_pos, roi_neg) = records
    out["rpn.sampled_pos"], out["rpn.sampled_neg"] = rpn_pos.to(torch.int64), rpn_neg.to(torch.int64)
    out["roi.sampled_pos"], out["roi.sampled_neg"] = roi_pos.to(torch.int64), roi_neg.to(torch.int64)
    out["train.proposals"] = selected["in"]
    out["roi.proposals"] = selected["proposals"].detach()
    out["roi.labels"] = selected["labels"].to(torch.int64)
    out["roi.matched"] = selected["matched"].to(torch.int64)
    out["roi.regression_targets"] = selected["targets"].detach()
    out["mask.targets"] = selected["mask_targets"].detach()
    for k, v in losses.items():
        out[f"loss.{k}"] = v.detach().reshape(1)
    for key in ["rpn.head.cls_logits.weight", "rpn.head.bbox_pred.weight", "roi_heads.box_predictor.cls_score.weight",
                "roi_heads.box_predictor.bbox_pred.weight", "roi_heads.mask_predictor.mask_fcn_logits.weight",
                "roi_heads.box_head.fc6.weight", "backbone.fpn.layer_blocks.0.0.weight", "backbone.body.layer4.0.conv3.weight"]:
        out[f"grad.{key}"] = dict(model.named_parameters())[key].grad.contiguous()
    # RoIAlign alone, with boxes partly outside the map.
    torch.manual_seed(9)
    x = torch.randn(2, 3, 12, 16, requires_grad=True)
    rois = torch.tensor([[0, 1.0, 2.0, 30.0, 20.0], [1, -6.0, -3.0, 10.0, 14.0], [0, 40.0, 30.0, 70.0, 52.0], [1, 3.3, 4.1, 5.0, 5.2]])
    out["roialign.input"] = x.detach()
    out["roialign.boxes"] = rois
    for name, ratio in [("2", 2), ("adaptive", -1)]:
        y = roi_align(x, rois, (7, 7), spatial_scale=0.25, sampling_ratio=ratio, aligned=False)
        r = torch.randn(y.shape)
        (g,) = torch.autograd.grad((y * r).sum(), x)
        out[f"roialign.{name}.out"] = y.detach()
        out[f"roialign.{name}.r"] = r
        out[f"roialign.{name}.grad"] = g
    save_file({k: v.contiguous() for k, v in out.items()}, OUT)
    print(f"wrote {OUT} ({os.path.getsize(OUT)} bytes)")
    print({k: float(v) for k, v in losses.items()})
    print("rpn sampled", len(rpn_pos), len(rpn_neg), "roi sampled", len(roi_pos), len(roi_neg))


if __name__ == "__main__":
    main()

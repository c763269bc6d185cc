#!/usr/bin/env python3
"""Writes tests/fixtures/detector_tiny.safetensors: a tiny torchvision ResNet-FPN backbone with a
fixed seed and random weights (frozen batch norm with random statistics), a fixed input, and the
outputs of every stage, which src/detector/ must reproduce.

    pip install torch torchvision safetensors
    python3 scripts/make_detector_fixture.py

The body is torchvision's `ResNet` with `Bottleneck` blocks of expansion 1 (instead of 4, to keep the
fixture small), layers [1, 1, 1, 1], width_per_group 8 and `FrozenBatchNorm2d`; the FPN is
torchvision's `BackboneWithFPN` (out_channels 16, `LastLevelMaxPool`). Keys: the model's state_dict
under `backbone.` as torchvision names them, `input` (1x3x64x96), `body.layer1..4` and
`fpn.0..3`, `fpn.pool`. The config the Rust side reads is in the metadata (`config`).
"""
import json
import os

import torch
from safetensors.torch import save_file
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.resnet import Bottleneck, ResNet
from torchvision.ops import FrozenBatchNorm2d
from torchvision.ops.feature_pyramid_network import LastLevelMaxPool

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "detector_tiny.safetensors")


class TinyBottleneck(Bottleneck):
    expansion = 1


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

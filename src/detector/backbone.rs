//! The ResNet body and the feature pyramid of torchvision's `resnet_fpn_backbone`: Bottleneck blocks
//! (stride on the 3x3 convolution, as torchvision's ResNet v1.5), frozen batch norm, FPN with 1x1
//! lateral and 3x3 output convolutions, nearest top-down upsampling and the extra max-pool level.
//! Field names follow torchvision's state_dict keys, so its checkpoints load by name (see
//! [`super::weights`]).

use burn::module::{Module, Param};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::tensor::activation::relu;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// torchvision's `FrozenBatchNorm2d`: `y = (x - mean) / sqrt(var + eps) * weight + bias` with every
/// statistic fixed, applied as one scale and shift per channel.
#[derive(Module, Debug)]
pub struct FrozenBatchNorm2d {
    pub weight: Param<Tensor<1>>,
    pub bias: Param<Tensor<1>>,
    pub running_mean: Param<Tensor<1>>,
    pub running_var: Param<Tensor<1>>,
}

impl FrozenBatchNorm2d {
    /// torchvision's epsilon.
    pub const EPS: f64 = 1e-5;

    /// The identity (weight 1, bias 0, mean 0, variance 1).
    pub fn new(channels: usize, device: &Device) -> Self {
        let frozen = |t: Tensor<1>| Param::from_tensor(t).set_require_grad(false);
        Self {
            weight: frozen(Tensor::ones([channels], device)),
            bias: frozen(Tensor::zeros([channels], device)),
            running_mean: frozen(Tensor::zeros([channels], device)),
            running_var: frozen(Tensor::ones([channels], device)),
        }
    }

    /// The per-channel scale and shift.
    pub fn scale_shift(&self) -> (Tensor<1>, Tensor<1>) {
        let scale = self.weight.val() * (self.running_var.val() + Self::EPS).sqrt().recip();
        let shift = self.bias.val() - self.running_mean.val() * scale.clone();
        (scale, shift)
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let c = self.weight.dims()[0];
        let (scale, shift) = self.scale_shift();
        x * scale.reshape([1, c, 1, 1]) + shift.reshape([1, c, 1, 1])
    }
}

/// The body's architecture, as torchvision's `ResNet` constructor takes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResNetConfig {
    /// Blocks per stage: [3, 4, 23, 3] for ResNet-101, [3, 4, 6, 3] for ResNet-50.
    pub layers: [usize; 4],
    /// `width_per_group` (64 for the standard ResNets).
    #[serde(default = "default_width")]
    pub width_per_group: usize,
    /// The Bottleneck's channel expansion (4 for every torchvision ResNet; tests use 1).
    #[serde(default = "default_expansion")]
    pub expansion: usize,
}

fn default_width() -> usize {
    64
}

fn default_expansion() -> usize {
    4
}

fn conv(
    i: usize,
    o: usize,
    k: usize,
    stride: usize,
    pad: usize,
    bias: bool,
    device: &Device,
) -> Conv2d {
    Conv2dConfig::new([i, o], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(bias)
        .init(device)
}

/// The shortcut's projection (torchvision's `downsample`: a strided 1x1 convolution and batch norm).
#[derive(Module, Debug)]
pub struct Downsample {
    pub conv: Conv2d,
    pub bn: FrozenBatchNorm2d,
}

/// torchvision's `Bottleneck`.
#[derive(Module, Debug)]
pub struct Bottleneck {
    pub conv1: Conv2d,
    pub bn1: FrozenBatchNorm2d,
    pub conv2: Conv2d,
    pub bn2: FrozenBatchNorm2d,
    pub conv3: Conv2d,
    pub bn3: FrozenBatchNorm2d,
    pub downsample: Option<Downsample>,
}

impl Bottleneck {
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(d) => d.bn.forward(d.conv.forward(x.clone())),
            None => x.clone(),
        };
        let out = relu(self.bn1.forward(self.conv1.forward(x)));
        let out = relu(self.bn2.forward(self.conv2.forward(out)));
        let out = self.bn3.forward(self.conv3.forward(out));
        relu(out + identity)
    }
}

/// The ResNet body up to `layer4` (no pooling head).
#[derive(Module, Debug)]
pub struct ResNetBody {
    pub conv1: Conv2d,
    pub bn1: FrozenBatchNorm2d,
    pub maxpool: MaxPool2d,
    pub layer1: Vec<Bottleneck>,
    pub layer2: Vec<Bottleneck>,
    pub layer3: Vec<Bottleneck>,
    pub layer4: Vec<Bottleneck>,
}

impl ResNetConfig {
    /// The output channels of the four stages.
    pub fn stage_channels(&self) -> [usize; 4] {
        [64, 128, 256, 512].map(|p| p * self.expansion)
    }

    pub fn init(&self, device: &Device) -> ResNetBody {
        let mut inplanes = 64;
        let mut stage = |planes: usize, blocks: usize, stride: usize| -> Vec<Bottleneck> {
            let width = planes * self.width_per_group / 64;
            let out = planes * self.expansion;
            (0..blocks.max(1))
                .map(|b| {
                    let (s, input) = if b == 0 { (stride, inplanes) } else { (1, out) };
                    let downsample =
                        (b == 0 && (stride != 1 || inplanes != out)).then(|| Downsample {
                            conv: conv(input, out, 1, s, 0, false, device),
                            bn: FrozenBatchNorm2d::new(out, device),
                        });
                    let block = Bottleneck {
                        conv1: conv(input, width, 1, 1, 0, false, device),
                        bn1: FrozenBatchNorm2d::new(width, device),
                        conv2: conv(width, width, 3, s, 1, false, device),
                        bn2: FrozenBatchNorm2d::new(width, device),
                        conv3: conv(width, out, 1, 1, 0, false, device),
                        bn3: FrozenBatchNorm2d::new(out, device),
                        downsample,
                    };
                    if b == 0 {
                        inplanes = out;
                    }
                    block
                })
                .collect()
        };
        let layer1 = stage(64, self.layers[0], 1);
        let layer2 = stage(128, self.layers[1], 2);
        let layer3 = stage(256, self.layers[2], 2);
        let layer4 = stage(512, self.layers[3], 2);
        ResNetBody {
            conv1: conv(3, 64, 7, 2, 3, false, device),
            bn1: FrozenBatchNorm2d::new(64, device),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }
}

impl ResNetBody {
    /// The outputs of `layer1` to `layer4` (strides 4, 8, 16, 32).
    pub fn forward(&self, x: Tensor<4>) -> [Tensor<4>; 4] {
        let mut h = self
            .maxpool
            .forward(relu(self.bn1.forward(self.conv1.forward(x))));
        let mut outs = Vec::with_capacity(4);
        for layer in [&self.layer1, &self.layer2, &self.layer3, &self.layer4] {
            for block in layer {
                h = block.forward(h);
            }
            outs.push(h.clone());
        }
        outs.try_into()
            .unwrap_or_else(|_| unreachable!("four stages"))
    }
}

/// torchvision's `FeaturePyramidNetwork` with `LastLevelMaxPool`.
#[derive(Module, Debug)]
pub struct Fpn {
    /// The 1x1 lateral convolutions (torchvision: `inner_blocks.i.0`).
    pub inner_blocks: Vec<Conv2d>,
    /// The 3x3 output convolutions (torchvision: `layer_blocks.i.0`).
    pub layer_blocks: Vec<Conv2d>,
}

impl Fpn {
    pub fn new(in_channels: &[usize], out_channels: usize, device: &Device) -> Self {
        Self {
            inner_blocks: in_channels
                .iter()
                .map(|&c| conv(c, out_channels, 1, 1, 0, true, device))
                .collect(),
            layer_blocks: in_channels
                .iter()
                .map(|_| conv(out_channels, out_channels, 3, 1, 1, true, device))
                .collect(),
        }
    }

    /// The pyramid levels for the body's stages, finest first, then the extra level ("pool": the
    /// coarsest output subsampled by 2).
    pub fn forward(&self, feats: &[Tensor<4>]) -> Vec<Tensor<4>> {
        let n = feats.len();
        let mut last_inner = self.inner_blocks[n - 1].forward(feats[n - 1].clone());
        let mut results = vec![self.layer_blocks[n - 1].forward(last_inner.clone())];
        for i in (0..n - 1).rev() {
            let lateral = self.inner_blocks[i].forward(feats[i].clone());
            let [_, _, h, w] = lateral.dims();
            let top_down = interpolate(
                last_inner,
                InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([h, w]),
            );
            last_inner = lateral + top_down;
            results.insert(0, self.layer_blocks[i].forward(last_inner.clone()));
        }
        let coarsest = results[n - 1].clone();
        // torchvision's LastLevelMaxPool: max_pool2d(kernel 1, stride 2), i.e. every other pixel.
        let pool = MaxPool2dConfig::new([1, 1]).with_strides([2, 2]).init();
        results.push(pool.forward(coarsest));
        results
    }
}

/// The backbone: body and pyramid.
#[derive(Module, Debug)]
pub struct Backbone {
    pub body: ResNetBody,
    pub fpn: Fpn,
}

impl Backbone {
    pub fn new(resnet: &ResNetConfig, fpn_channels: usize, device: &Device) -> Self {
        Self {
            body: resnet.init(device),
            fpn: Fpn::new(&resnet.stage_channels(), fpn_channels, device),
        }
    }

    /// The five pyramid levels ("0", "1", "2", "3", "pool": strides 4 to 64).
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<4>> {
        let stages = self.body.forward(x);
        self.fpn.forward(&stages)
    }
}

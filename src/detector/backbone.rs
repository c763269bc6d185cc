//! The ResNet body and the feature pyramid of torchvision's `resnet_fpn_backbone`: Bottleneck blocks
//! (stride on the 3x3 convolution, as torchvision's ResNet v1.5), frozen batch norm, FPN with 1x1
//! lateral and 3x3 output convolutions, nearest top-down upsampling and the extra max-pool level.
//! Field names follow torchvision's state_dict keys, so its checkpoints load by name (see
//! [`super::weights`]).

use burn::module::{Module, Param, RunningState};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Initializer, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use wayfinder_ops::HostMap;
use wayfinder_ops::conv::prepared::{self, Key, Prepared};
use wayfinder_ops::conv::{Epilogue, host_conv_prepared, train as host_train};
use wayfinder_ops::dispatch::{
    self, conv2d, explicit_padding, inference_padding, is_host_inference, training_padding,
};
use wayfinder_ops::host::to_vec as host_vec;

/// How the body normalises: torchvision builds `FrozenBatchNorm2d` for a pretrained backbone and a
/// trainable `BatchNorm2d` for one trained from scratch (`maskrcnn_resnet50_fpn(weights=None,
/// weights_backbone=None)`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Norm {
    /// Fixed statistics and affine parameters (fine-tuning a pretrained body).
    #[default]
    Frozen,
    /// Batch statistics while training (running averages kept, momentum 0.1) and a trainable
    /// scale and shift; the running statistics at inference.
    Batch,
}

/// torchvision's `FrozenBatchNorm2d` (`y = (x - mean) / sqrt(var + eps) * weight + bias` with every
/// statistic fixed) or, with [`Norm::Batch`], its `BatchNorm2d`: the same keys, so both load the same
/// state_dicts.
#[derive(Module, Debug)]
pub struct BatchNorm2d {
    pub weight: Param<Tensor<1>>,
    pub bias: Param<Tensor<1>>,
    pub running_mean: RunningState<Tensor<1>>,
    pub running_var: RunningState<Tensor<1>>,
    /// Whether training uses (and updates) batch statistics.
    pub batch_stats: bool,
}

impl BatchNorm2d {
    /// torchvision's epsilon.
    pub const EPS: f64 = 1e-5;
    /// torchvision's running-average momentum.
    pub const MOMENTUM: f64 = 0.1;

    /// The identity (weight 1, bias 0, mean 0, variance 1).
    pub fn new(channels: usize, norm: Norm, device: &Device) -> Self {
        let batch_stats = norm == Norm::Batch;
        let param = |t: Tensor<1>| Param::from_tensor(t).set_require_grad(batch_stats);
        Self {
            weight: param(Tensor::ones([channels], device)),
            bias: param(Tensor::zeros([channels], device)),
            running_mean: RunningState::new(Tensor::zeros([channels], device)),
            running_var: RunningState::new(Tensor::ones([channels], device)),
            batch_stats,
        }
    }

    /// The running mean and variance on `device`, with any pending update folded in.
    fn running(&self, device: &Device) -> (Tensor<1>, Tensor<1>) {
        (
            self.running_mean.value_sync().to_device(device),
            self.running_var.value_sync().to_device(device),
        )
    }

    /// The running mean and variance, any pending update folded in.
    pub fn running_stats(&self) -> [Tensor<1>; 2] {
        [
            self.running_mean.value_sync().detach(),
            self.running_var.value_sync().detach(),
        ]
    }

    /// Replaces the running mean and variance (as a forward pass's update does).
    pub fn set_running_stats(&self, [mean, var]: [Tensor<1>; 2]) {
        self.running_mean.update(mean.detach());
        self.running_var.update(var.detach());
    }

    /// The per-channel scale and shift of the running statistics.
    pub fn scale_shift(&self) -> (Tensor<1>, Tensor<1>) {
        let (mean, var) = self.running(&self.weight.device());
        let scale = self.weight.val() * (var + Self::EPS).sqrt().recip();
        let shift = self.bias.val() - mean * scale.clone();
        (scale, shift)
    }

    /// `self.forward(conv2d(c, x))`; where the convolution runs on the host (inference, fixed
    /// statistics) the normalisation is folded into it ([`host_conv_bn`]), and so it is for
    /// training on `flex` with fixed statistics: the convolution of the scaled weight (a
    /// differentiable product) with the shift as its bias.
    pub fn after_conv(&self, c: &Conv2d, x: Tensor<4>) -> Tensor<4> {
        if inference_padding(c, &x).is_some() {
            let device = x.device();
            let x = HostMap::from_tensor(x);
            return host_conv_bn(c, self, &x, Epilogue::default()).into_tensor(&device);
        }
        if let Some(pad) = training_padding(c, &x).filter(|_| !self.batch_stats) {
            let (scale, shift) = self.scale_shift();
            let o = scale.dims()[0];
            let weight = c.weight.val() * scale.clone().reshape([o, 1, 1, 1]);
            let bias = match &c.bias {
                Some(b) => b.val() * scale + shift,
                None => shift,
            };
            return host_train::conv2d(x, weight, Some(bias), c.stride, pad);
        }
        self.forward(conv2d(c, x))
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let c = self.weight.dims()[0];
        if self.batch_stats && x.device().is_autodiff() {
            let device = x.device();
            let [b, _, h, w] = x.dims();
            let x_count = b * h * w;
            let r = burn::tensor::module::batch_norm_train(
                x,
                self.weight.val(),
                self.bias.val(),
                Self::EPS,
            );
            // torchvision keeps the unbiased variance in its running average.
            let n = x_count as f64;
            let unbiased = r.variance * (n / (n - 1.0).max(1.0));
            let m = Self::MOMENTUM;
            let (mean, var) = self.running(&device);
            self.running_mean
                .update((mean * (1.0 - m) + r.mean * m).detach());
            self.running_var
                .update((var * (1.0 - m) + unbiased * m).detach());
            return r.output;
        }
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
    /// `frozen` (pretrained bodies, the default) or `batch` (training from scratch).
    #[serde(default)]
    pub norm: Norm,
}

fn default_width() -> usize {
    64
}

fn default_expansion() -> usize {
    4
}

/// torchvision's ResNet initialisation: `kaiming_normal_(mode="fan_out", nonlinearity="relu")`.
pub const KAIMING_FAN_OUT: Initializer = Initializer::KaimingNormal {
    gain: std::f64::consts::SQRT_2,
    fan_out_only: true,
};

/// A convolution with zero bias, initialised by `init`.
pub fn conv_init(
    [i, o]: [usize; 2],
    k: usize,
    stride: usize,
    pad: usize,
    bias: bool,
    init: Initializer,
    device: &Device,
) -> Conv2d {
    let mut c = Conv2dConfig::new([i, o], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(bias)
        .with_initializer(init)
        .init(device);
    c.bias = c
        .bias
        .map(|_| Param::from_tensor(Tensor::zeros([o], device)));
    c
}

/// The body's convolutions (no bias, torchvision's ResNet initialisation).
fn conv(i: usize, o: usize, k: usize, stride: usize, pad: usize, device: &Device) -> Conv2d {
    conv_init([i, o], k, stride, pad, false, KAIMING_FAN_OUT, device)
}

/// The shortcut's projection (torchvision's `downsample`: a strided 1x1 convolution and batch norm).
#[derive(Module, Debug)]
pub struct Downsample {
    pub conv: Conv2d,
    pub bn: BatchNorm2d,
}

/// torchvision's `Bottleneck`.
#[derive(Module, Debug)]
pub struct Bottleneck {
    pub conv1: Conv2d,
    pub bn1: BatchNorm2d,
    pub conv2: Conv2d,
    pub bn2: BatchNorm2d,
    pub conv3: Conv2d,
    pub bn3: BatchNorm2d,
    pub downsample: Option<Downsample>,
}

/// `bn(c(x))` and then `epilogue`, on the host, with the normalisation folded into the
/// convolution's weights and bias (fixed statistics: inference).
fn host_conv_bn(c: &Conv2d, bn: &BatchNorm2d, x: &HostMap, epilogue: Epilogue) -> HostMap {
    // The body's convolutions are built with explicit padding (`conv`); `after_conv` checks.
    let pad = explicit_padding(&c.padding).expect("explicit padding");
    let key = Key::default()
        .with(c.weight.val())
        .with_opt(c.bias.as_ref().map(|b| b.val()))
        .with(bn.weight.val())
        .with(bn.bias.val())
        .with(bn.running_mean.value_sync())
        .with(bn.running_var.value_sync());
    let p = prepared::get(key, || {
        let [o, _, kh, kw] = c.weight.dims();
        let (scale, shift) = bn.scale_shift();
        let (scale, mut bias) = (host_vec(scale), host_vec(shift));
        let mut w = host_vec(c.weight.val());
        let k = w.len() / o.max(1);
        for (row, s) in w.chunks_exact_mut(k.max(1)).zip(&scale) {
            row.iter_mut().for_each(|v| *v *= s);
        }
        if let Some(b) = &c.bias {
            for ((t, b), s) in bias.iter_mut().zip(host_vec(b.val())).zip(&scale) {
                *t += b * s;
            }
        }
        Prepared::new(w, Some(bias), [o, kh, kw])
    });
    host_conv_prepared(x, &p, c.stride, pad, epilogue)
}

impl Bottleneck {
    /// [`Self::forward`] on the host: bias, residual and ReLU applied as each convolution's
    /// output is finished, nothing converted between the blocks.
    fn forward_host(&self, x: &HostMap) -> HostMap {
        let identity = self
            .downsample
            .as_ref()
            .map(|d| host_conv_bn(&d.conv, &d.bn, x, Epilogue::default()));
        let out = host_conv_bn(&self.conv1, &self.bn1, x, Epilogue::RELU);
        let out = host_conv_bn(&self.conv2, &self.bn2, &out, Epilogue::RELU);
        let residual = identity.as_ref().unwrap_or(x);
        let epilogue = Epilogue {
            residual: Some(&residual.data),
            relu: true,
        };
        host_conv_bn(&self.conv3, &self.bn3, &out, epilogue)
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let identity = match &self.downsample {
            Some(d) => d.bn.after_conv(&d.conv, x.clone()),
            None => x.clone(),
        };
        let out = relu(self.bn1.after_conv(&self.conv1, x));
        let out = relu(self.bn2.after_conv(&self.conv2, out));
        let out = self.bn3.after_conv(&self.conv3, out);
        relu(out + identity)
    }
}

/// The ResNet body up to `layer4` (no pooling head).
#[derive(Module, Debug)]
pub struct ResNetBody {
    pub conv1: Conv2d,
    pub bn1: BatchNorm2d,
    pub maxpool: MaxPool2d,
    pub layer1: Vec<Bottleneck>,
    pub layer2: Vec<Bottleneck>,
    pub layer3: Vec<Bottleneck>,
    pub layer4: Vec<Bottleneck>,
}

impl ResNetBody {
    /// Every batch norm of the body, the stem's first, then block by block.
    pub fn batch_norms(&self) -> Vec<&BatchNorm2d> {
        let mut norms = vec![&self.bn1];
        for layer in [&self.layer1, &self.layer2, &self.layer3, &self.layer4] {
            for b in layer {
                norms.extend([&b.bn1, &b.bn2, &b.bn3]);
                if let Some(d) = &b.downsample {
                    norms.push(&d.bn);
                }
            }
        }
        norms
    }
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
                            conv: conv(input, out, 1, s, 0, device),
                            bn: BatchNorm2d::new(out, self.norm, device),
                        });
                    let block = Bottleneck {
                        conv1: conv(input, width, 1, 1, 0, device),
                        bn1: BatchNorm2d::new(width, self.norm, device),
                        conv2: conv(width, width, 3, s, 1, device),
                        bn2: BatchNorm2d::new(width, self.norm, device),
                        conv3: conv(width, out, 1, 1, 0, device),
                        bn3: BatchNorm2d::new(out, self.norm, device),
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
            conv1: conv(3, 64, 7, 2, 3, device),
            bn1: BatchNorm2d::new(64, self.norm, device),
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
    /// Scales every block's last normalisation (`bn3.weight`) to `w`. A randomly initialised body
    /// with frozen identity batch norm doubles its activations' variance in every block (a
    /// ResNet-101 overflows); benchmarks on random weights damp the residual branches so the heads
    /// see real boxes (torchvision's `zero_init_residual` with `w = 0`).
    pub fn damp_residuals(mut self, w: f32) -> Self {
        for layer in [
            &mut self.layer1,
            &mut self.layer2,
            &mut self.layer3,
            &mut self.layer4,
        ] {
            for block in layer.iter_mut() {
                let weight = &block.bn3.weight;
                let (c, device, grad) =
                    (weight.dims()[0], weight.device(), weight.is_require_grad());
                block.bn3.weight =
                    Param::from_tensor(Tensor::full([c], w, &device)).set_require_grad(grad);
            }
        }
        self
    }

    /// Whether [`Self::forward`] runs on the host: inference on `flex`, torchvision's max pool
    /// (no dilation, floor mode) and the convolutions' usual form.
    fn on_host(&self, device: &Device) -> bool {
        let convs = self.blocks().flat_map(|b| {
            let d = b.downsample.as_ref().map(|d| &d.conv);
            [&b.conv1, &b.conv2, &b.conv3].into_iter().chain(d)
        });
        is_host_inference(device)
            && dispatch::host_max_pool_padding(&self.maxpool).is_some()
            && std::iter::once(&self.conv1)
                .chain(convs)
                .all(|c| dispatch::host_conv_padding(c).is_some())
    }

    /// The stem's max pool (in training on `flex` the host operation with its own backward).
    fn stem_pool(&self, x: Tensor<4>) -> Tensor<4> {
        dispatch::max_pool2d(&self.maxpool, x)
    }

    fn blocks(&self) -> impl Iterator<Item = &Bottleneck> {
        [&self.layer1, &self.layer2, &self.layer3, &self.layer4]
            .into_iter()
            .flatten()
    }

    /// [`Self::forward`] on the host (see [`Bottleneck::forward_host`]).
    fn forward_host(&self, x: Tensor<4>) -> [Tensor<4>; 4] {
        let device = x.device();
        let x = HostMap::from_tensor(x);
        let h = host_conv_bn(&self.conv1, &self.bn1, &x, Epilogue::RELU);
        let p = &self.maxpool;
        let pad = dispatch::host_max_pool_padding(p).expect("checked by on_host");
        let mut h = wayfinder_ops::pool::host_max_pool(&h, p.kernel_size, p.stride, pad);
        let mut outs = Vec::with_capacity(4);
        for layer in [&self.layer1, &self.layer2, &self.layer3, &self.layer4] {
            for block in layer {
                h = block.forward_host(&h);
            }
            outs.push(h.clone().into_tensor(&device));
        }
        outs.try_into()
            .unwrap_or_else(|_| unreachable!("four stages"))
    }

    /// The outputs of `layer1` to `layer4` (strides 4, 8, 16, 32).
    pub fn forward(&self, x: Tensor<4>) -> [Tensor<4>; 4] {
        if self.on_host(&x.device()) {
            return self.forward_host(x);
        }
        let mut h = self.stem_pool(relu(self.bn1.after_conv(&self.conv1, x)));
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

/// torchvision's FPN initialisation: `kaiming_uniform_(a=1)`, bias 0.
const FPN_INIT: Initializer = Initializer::KaimingUniform {
    gain: 1.0,
    fan_out_only: false,
};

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
                .map(|&c| conv_init([c, out_channels], 1, 1, 0, true, FPN_INIT, device))
                .collect(),
            layer_blocks: in_channels
                .iter()
                .map(|_| {
                    conv_init(
                        [out_channels, out_channels],
                        3,
                        1,
                        1,
                        true,
                        FPN_INIT,
                        device,
                    )
                })
                .collect(),
        }
    }

    /// The pyramid levels for the body's stages, finest first, then the extra level ("pool": the
    /// coarsest output subsampled by 2).
    pub fn forward(&self, feats: &[Tensor<4>]) -> Vec<Tensor<4>> {
        let n = feats.len();
        let mut last_inner = conv2d(&self.inner_blocks[n - 1], feats[n - 1].clone());
        let mut results = vec![conv2d(&self.layer_blocks[n - 1], last_inner.clone())];
        for i in (0..n - 1).rev() {
            let lateral = conv2d(&self.inner_blocks[i], feats[i].clone());
            let [_, _, h, w] = lateral.dims();
            let top_down = interpolate(
                last_inner,
                InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([h, w]),
            );
            last_inner = lateral + top_down;
            results.insert(0, conv2d(&self.layer_blocks[i], last_inner.clone()));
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

#[cfg(test)]
mod tests {
    use super::*;

    fn values(t: Tensor<1>) -> Vec<f32> {
        t.into_data().try_into_vec_as::<f32>().unwrap()
    }

    /// Random affine parameters and running statistics, so that the folding is checked.
    fn randomise(bn: &mut BatchNorm2d, device: &Device) {
        use burn::tensor::Distribution::{Normal, Uniform};
        let c = bn.weight.dims()[0];
        let r = |d| Tensor::<1>::random([c], d, device);
        bn.weight = Param::from_tensor(r(Uniform(0.5, 1.5))).set_require_grad(false);
        bn.bias = Param::from_tensor(r(Normal(0.0, 0.1))).set_require_grad(false);
        bn.running_mean = RunningState::new(r(Normal(0.0, 0.1)));
        bn.running_var = RunningState::new(r(Uniform(0.5, 2.0)));
    }

    /// The host body (folded batch norm, fused residual and ReLU, host max pool, Winograd in
    /// layer1) gives Burn's tensor-by-tensor result, stage by stage, on two images.
    #[test]
    fn the_body_on_the_host_equals_the_tensor_path() {
        use burn::tensor::Distribution::Normal;
        let ad = Device::flex().autodiff();
        ad.seed(7);
        let config = ResNetConfig {
            layers: [1, 2, 1, 1],
            width_per_group: 16,
            expansion: 1,
            norm: Norm::Frozen,
        };
        let mut body = config.init(&ad);
        randomise(&mut body.bn1, &ad);
        for layer in [
            &mut body.layer1,
            &mut body.layer2,
            &mut body.layer3,
            &mut body.layer4,
        ] {
            for b in layer.iter_mut() {
                for bn in [&mut b.bn1, &mut b.bn2, &mut b.bn3] {
                    randomise(bn, &ad);
                }
                if let Some(d) = &mut b.downsample {
                    randomise(&mut d.bn, &ad);
                }
            }
        }
        // 130 x 98: odd maps for the max pool (65 x 49) and layer1 maps of 33 x 25, whose 3 x 3
        // convolutions (2 images, 442 tiles) take the Winograd path with its ReLU.
        let x = Tensor::<4>::random([2, 3, 130, 98], Normal(0.0, 1.0), &ad);
        let flex = Device::flex();
        assert!(!body.on_host(&ad));
        let reference = body.forward(x.clone());
        let body = body.valid();
        assert!(body.on_host(&flex));
        let ours = body.forward(x.inner());
        for (i, (a, r)) in ours.into_iter().zip(reference).enumerate() {
            let r = r.inner();
            assert_eq!(a.dims(), r.dims(), "stage {i}");
            let scale = r.clone().abs().max().into_scalar::<f32>();
            let d = (a - r).abs().max().into_scalar::<f32>();
            assert!(
                scale > 0.0 && d <= 1e-5 * scale,
                "stage {i}: {d} of {scale}"
            );
        }
    }

    #[test]
    fn batch_norm_trains_on_batch_statistics_and_infers_with_the_running_ones() {
        // Channel 0 holds 1, 2, 3, 4 (mean 2.5, biased variance 1.25, unbiased 5/3); channel 1 is 2.
        let cpu = Device::flex();
        let ad = cpu.clone().autodiff();
        let bn = BatchNorm2d::new(2, Norm::Batch, &ad);
        let x =
            Tensor::<4>::from_floats([[[[1.0, 2.0], [3.0, 4.0]], [[2.0, 2.0], [2.0, 2.0]]]], &ad);
        let y: Vec<f32> = bn.forward(x).into_data().try_into_vec_as::<f32>().unwrap();
        let s = (1.25f32 + 1e-5).sqrt();
        let want = [-1.5 / s, -0.5 / s, 0.5 / s, 1.5 / s, 0.0, 0.0, 0.0, 0.0];
        for (g, w) in y.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{y:?}");
        }
        let mean = values(bn.running_mean.value_sync());
        let var = values(bn.running_var.value_sync());
        assert!(
            (mean[0] - 0.25).abs() < 1e-6 && (mean[1] - 0.2).abs() < 1e-6,
            "{mean:?}"
        );
        let want_var = [0.9 + 0.1 * 5.0 / 3.0, 0.9];
        assert!(
            (var[0] - want_var[0]).abs() < 1e-6 && (var[1] - want_var[1]).abs() < 1e-6,
            "{var:?}"
        );
        assert!(bn.weight.is_require_grad());
        // Off autodiff the running statistics normalise: (2 - 0.2) / sqrt(0.9 + eps) on channel 1.
        let inference = bn.valid();
        let x = Tensor::<4>::from_floats([[[[2.5]], [[2.0]]]], &cpu);
        let y: Vec<f32> = inference
            .forward(x)
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        let want = [
            (2.5 - 0.25) / (want_var[0] + 1e-5).sqrt(),
            1.8 / (0.9f32 + 1e-5).sqrt(),
        ];
        assert!(
            (y[0] - want[0]).abs() < 1e-5 && (y[1] - want[1]).abs() < 1e-5,
            "{y:?}"
        );
        // Frozen normalisation never trains and ignores the batch.
        let frozen = BatchNorm2d::new(2, Norm::Frozen, &ad);
        assert!(!frozen.weight.is_require_grad());
        let x = Tensor::<4>::from_floats([[[[3.0]], [[4.0]]]], &ad);
        let y: Vec<f32> = frozen
            .forward(x)
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap();
        assert!(
            (y[0] - 3.0).abs() < 1e-4 && (y[1] - 4.0).abs() < 1e-4,
            "{y:?}"
        );
    }
}

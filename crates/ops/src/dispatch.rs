//! The one place that decides which form of an operation runs on a device.
//!
//! - Inference on `flex` (the CPU, no autodiff): the host kernels of this crate (convolution,
//!   deconvolution, max pool, RoIAlign, the GRU decoder's step).
//! - Training on `flex` (`Autodiff<Flex>`): the host operations with their own backward
//!   ([`crate::conv::train`], [`crate::pool::train`], [`crate::roi_align::train`]).
//! - Training on other devices: convolution as im2col and a matrix product of Burn tensors
//!   ([`crate::conv::im2col`]), whose gradients are matrix products too.
//! - Inference elsewhere: Burn's own operations.
//!
//! Every form gives the same numbers (the tests compare them with Burn's reference operations).
//! [`with_tensor_ops`] runs a closure with Burn's own forms everywhere (benchmarks set the two side
//! by side with it).

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::pool::MaxPool2d;
use burn::tensor::{Device, Tensor};

use crate::conv::{deconv, host_conv2d, im2col::im2col_conv, train};

thread_local! {
    static TENSOR_OPS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with Burn's tensor forms of every operation on this thread, as on a device without
/// host kernels: [`is_host_inference`] and [`is_host_training`] say no inside it.
pub fn with_tensor_ops<R>(f: impl FnOnce() -> R) -> R {
    /// Puts the flag back as it was, also when `f` panics.
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            TENSOR_OPS.with(|t| t.set(self.0));
        }
    }
    let _restore = Restore(TENSOR_OPS.with(|t| t.replace(true)));
    f()
}

fn host_kernels() -> bool {
    !TENSOR_OPS.with(|t| t.get())
}

/// Inference on `flex`: the host kernels run (an autodiff device on flex compares equal to flex).
pub fn is_host_inference(device: &Device) -> bool {
    !device.is_autodiff() && *device == Device::flex() && host_kernels()
}

/// Training on `flex`: the host operations with their own backward run.
pub fn is_host_training(device: &Device) -> bool {
    device.is_autodiff() && *device == Device::flex() && host_kernels()
}

/// On `flex`, trained or not: the host operations that have both forms (the GRU's pass, the
/// output layer's loss) run.
pub fn is_host(device: &Device) -> bool {
    *device == Device::flex() && host_kernels()
}

/// `[top, left, bottom, right]` of an explicit or no padding; `None` for `Same`.
pub fn explicit_padding(p: &PaddingConfig2d) -> Option<[usize; 4]> {
    match p {
        PaddingConfig2d::Valid => Some([0; 4]),
        PaddingConfig2d::Explicit(t, l, b, r) => Some([*t, *l, *b, *r]),
        PaddingConfig2d::Same => None,
    }
}

/// The padding the host convolution uses for `c`, or `None` where it does not take `c` (`Same`
/// padding, groups, dilation).
pub fn host_conv_padding(c: &Conv2d) -> Option<[usize; 4]> {
    explicit_padding(&c.padding).filter(|_| c.groups == 1 && c.dilation == [1, 1])
}

/// The padding where `c` on `x` runs on the host for inference ([`host_conv2d`]), else `None`.
pub fn inference_padding(c: &Conv2d, x: &Tensor<4>) -> Option<[usize; 4]> {
    is_host_inference(&x.device())
        .then(|| host_conv_padding(c))
        .flatten()
}

/// The padding where `c` on `x` trains on the host ([`train::conv2d`]), else `None`.
pub fn training_padding(c: &Conv2d, x: &Tensor<4>) -> Option<[usize; 4]> {
    is_host_training(&x.device())
        .then(|| host_conv_padding(c))
        .flatten()
}

/// Whether the host deconvolution takes `d`: its kernel tiles the output (kernel = stride, no
/// padding, one group, no dilation), as the mask head's 2 x 2 deconvolution.
pub fn deconv_tiles_output(d: &ConvTranspose2d) -> bool {
    let [_, _, kh, kw] = d.weight.dims();
    d.stride == [kh, kw]
        && d.padding == [0, 0]
        && d.padding_out == [0, 0]
        && d.dilation == [1, 1]
        && d.groups == 1
}

/// The padding where the host max pools take `p`: PyTorch's max pool (no dilation, floor mode,
/// explicit padding of at most half the kernel), else `None`.
pub fn host_max_pool_padding(p: &MaxPool2d) -> Option<[usize; 4]> {
    explicit_padding(&p.padding).filter(|&[t, l, b, r]| {
        p.dilation == [1, 1]
            && !p.ceil_mode
            && 2 * t.max(b) <= p.kernel_size[0]
            && 2 * l.max(r) <= p.kernel_size[1]
    })
}

/// `c.forward(x)`, on the host on `flex` (for inference, and with its own backward in training),
/// as im2col and a matrix product of Burn tensors on other autodiff devices, Burn's own elsewhere.
///
/// # Shapes
/// `x` `[n, c, h, w]` -> `[n, o, ho, wo]`.
pub fn conv2d(c: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let device = x.device();
    let bias = c.bias.as_ref().map(|b| b.val());
    if let Some(pad) = inference_padding(c, &x) {
        return host_conv2d(x, c.weight.val(), bias, c.stride, pad);
    }
    if let Some(pad) = training_padding(c, &x) {
        return train::conv2d(x, c.weight.val(), bias, c.stride, pad);
    }
    match host_conv_padding(c) {
        Some(pad) if device.is_autodiff() => im2col_conv(x, c.weight.val(), bias, c.stride, pad),
        _ => c.forward(x),
    }
}

/// `d.forward(x)`, on the host for inference on `flex` when its kernel tiles the output.
///
/// # Shapes
/// `x` `[n, c, h, w]` -> `[n, o, h * kh, w * kw]` on the host path.
pub fn conv_transpose2d(d: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    if !deconv_tiles_output(d) || !is_host_inference(&x.device()) {
        return d.forward(x);
    }
    deconv::host_deconv2d(x, d.weight.val(), d.bias.as_ref().map(|b| b.val()))
}

/// `p.forward(x)`; in training on `flex` the host operation with its own backward where it takes
/// the pool ([`crate::pool::train`]).
pub fn max_pool2d(p: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    match host_max_pool_padding(p) {
        Some(pad) if is_host_training(&x.device()) => {
            crate::pool::train::max_pool2d(x, p.kernel_size, p.stride, pad)
        }
        _ => p.forward(x),
    }
}

/// How RoIAlign pools on a device (see [`crate::roi_align`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoiAlignPath {
    /// Training on `flex`: the host pool with its own backward.
    HostTraining,
    /// Training elsewhere: the row-gathering form in tensor ops, whose backward is cheap.
    Rows,
    /// Inference on `flex`: the host pool.
    Host,
    /// Inference elsewhere: Burn's grid sampler, where the features already are.
    Grid,
}

/// The RoIAlign form that runs on `device`.
pub fn roi_align_path(device: &Device) -> RoiAlignPath {
    if is_host_training(device) {
        RoiAlignPath::HostTraining
    } else if device.is_autodiff() {
        RoiAlignPath::Rows
    } else if is_host_inference(device) {
        RoiAlignPath::Host
    } else {
        RoiAlignPath::Grid
    }
}

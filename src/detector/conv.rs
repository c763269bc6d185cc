//! Convolution as explicit matrix products.
//!
//! Burn 0.22 computes a convolution's weight gradient as another convolution whose input channels
//! are the batch and whose kernel is the whole output map; with one image per forward (as the
//! detector trains) that falls on `flex`'s direct small-channel path, which made the backward three
//! times the forward. Written as im2col (shifted, strided slices of the padded input, stacked) times
//! the weight matrix ([`im2col_conv`]), every gradient is a matrix product instead; [`conv2d`] takes
//! that path on autodiff devices other than `flex`. On an autodiff `flex` device it takes
//! [`super::conv_train`]'s host convolution with its own backward, and Burn's own convolution
//! elsewhere; all give the same numbers.
//!
//! For inference on `flex` (the CPU), [`host_conv2d`] and [`host_deconv2d`] do the same on the
//! host with `crates/gemm`'s kernel: the columns of all images' output positions at once (the mask
//! head's hundred 14 x 14 RoIs make one product, not a hundred), built in tiles that stay in cache
//! and multiplied straight into the output ([`Window`]), without `flex`'s channels-last copy,
//! per-tile result buffers and per-image products. Its 3 x 3 stride-1 convolutions of more than a
//! few hundred output tiles, most of the detector's arithmetic, go to [`super::winograd`] (2.25
//! times fewer multiplications). Their weights, with batch norm folded in and Winograd-transformed,
//! are made once per set of parameter tensors and kept ([`super::prepared`]).

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::tensor::{Device, Tensor, TensorData, s};
use rayon::prelude::*;

use std::cell::RefCell;
use std::sync::Arc;

use super::prepared::{self, Key, Prepared};
use super::{conv_train, winograd};
use crate::matmul::{Mat, matmul};

/// `c.forward(x)`: on the host on `flex` (for inference, and on an autodiff device with the
/// host backward of [`conv_train`]), as a matrix product of Burn tensors on other autodiff
/// devices, Burn's own elsewhere (see the module docs).
pub fn conv2d(c: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let device = x.device();
    let bias = c.bias.as_ref().map(|b| b.val());
    if let Some(pad) = host_padding(c, &x) {
        return host_conv2d(x, c.weight.val(), bias, c.stride, pad);
    }
    if let Some(pad) = train_padding(c, &x) {
        return train_conv2d(x, c.weight.val(), bias, c.stride, pad);
    }
    if !device.is_autodiff() || c.groups != 1 || c.dilation != [1, 1] {
        return c.forward(x);
    }
    match padding(c) {
        Some(pad) => im2col_conv(x, c.weight.val(), bias, c.stride, pad),
        None => c.forward(x),
    }
}

/// The padding when `c` on `x` trains on the host ([`train_conv2d`]): an autodiff `flex`
/// device, one group, no dilation.
pub fn train_padding(c: &Conv2d, x: &Tensor<4>) -> Option<[usize; 4]> {
    let device = x.device();
    (device.is_autodiff() && device == Device::flex())
        .then(|| host_takes(c))
        .flatten()
}

pub use conv_train::conv2d as train_conv2d;

/// `[top, left, bottom, right]` of an explicit or no padding.
pub fn padding(c: &Conv2d) -> Option<[usize; 4]> {
    explicit_padding(&c.padding)
}

/// `[top, left, bottom, right]` of a pool's explicit or no padding.
pub fn explicit_padding(p: &PaddingConfig2d) -> Option<[usize; 4]> {
    match p {
        PaddingConfig2d::Valid => Some([0; 4]),
        PaddingConfig2d::Explicit(t, l, b, r) => Some([*t, *l, *b, *r]),
        PaddingConfig2d::Same => None,
    }
}

/// Inference on `flex`: an autodiff device on flex compares equal to flex.
pub fn host_inference(device: &Device) -> bool {
    !device.is_autodiff() && *device == Device::flex()
}

/// The padding when `c` on `x` runs on the host: inference on `flex`, one group, no dilation.
pub fn host_padding(c: &Conv2d, x: &Tensor<4>) -> Option<[usize; 4]> {
    host_inference(&x.device()).then(|| host_takes(c)).flatten()
}

/// `d.forward(x)`, on the host for inference on `flex` when the kernel tiles the output (kernel
/// = stride, no padding, as the mask head's 2 x 2 deconvolution).
pub fn conv_transpose2d(d: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    if !host_takes_deconv(d) || !host_inference(&x.device()) {
        return d.forward(x);
    }
    host_deconv2d(x, d.weight.val(), d.bias.as_ref().map(|b| b.val()))
}

/// Whether the host deconvolution takes `d`: its kernel tiles the output (kernel = stride, no
/// padding, one group).
pub fn host_takes_deconv(d: &ConvTranspose2d) -> bool {
    let [_, _, kh, kw] = d.weight.dims();
    d.stride == [kh, kw]
        && d.padding == [0, 0]
        && d.padding_out == [0, 0]
        && d.dilation == [1, 1]
        && d.groups == 1
}

/// The padding when the host convolution takes `c` (not `Same`, one group, no dilation).
pub fn host_takes(c: &Conv2d) -> Option<[usize; 4]> {
    padding(c).filter(|_| c.groups == 1 && c.dilation == [1, 1])
}

/// `c` on a host map with `epilogue` fused, for inference chains that stay on the host (the
/// mask head).
///
/// # Panics
/// Unless [`host_takes`] `c`.
pub fn host_conv_module(c: &Conv2d, x: &HostMap, epilogue: Epilogue) -> HostMap {
    let pad = host_takes(c).expect("host convolution: Same padding, groups or dilation");
    let p = prepare(c.weight.val(), c.bias.as_ref().map(|b| b.val()));
    host_conv_prepared(x, &p, c.stride, pad, epilogue)
}

/// `weight` `[o, c, kh, kw]` and `bias` on the host, kept for the next call with the same
/// tensors ([`prepared`]).
pub fn prepare(weight: Tensor<4>, bias: Option<Tensor<1>>) -> Arc<Prepared> {
    let key = Key::default().with(weight.clone()).with_opt(bias.clone());
    prepared::get(key, || {
        let [o, _, kh, kw] = weight.dims();
        Prepared::new(host_vec(weight), bias.map(host_vec), [o, kh, kw])
    })
}

/// `d` on a host map, then ReLU when `relu`.
///
/// # Panics
/// Unless [`host_takes_deconv`] `d`.
pub fn host_deconv_module(d: &ConvTranspose2d, x: &HostMap, relu: bool) -> HostMap {
    assert!(
        host_takes_deconv(d),
        "host deconvolution: a kernel that does not tile its output"
    );
    let ws = host_vec(d.weight.val());
    let bias = d.bias.as_ref().map(|b| host_vec(b.val()));
    host_deconv(x, &ws, d.weight.dims(), bias.as_deref(), relu)
}

pub fn host_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 tensor data")
}

/// Output positions per column tile: about 32 MiB of columns (fewer, larger products, each
/// packing the weights once: the backbone 3-4% faster than with 8 MiB on a 2-core AVX2 EPYC).
pub(crate) fn tile_width(k: usize) -> usize {
    ((1usize << 23) / k.max(1)).clamp(256, 32768).div_ceil(32) * 32
}

/// A feature map `[n, c, h, w]` on the host, row-major: the ResNet body runs on these between
/// its convolutions for inference on `flex` (see `backbone::ResNetBody::forward`).
#[derive(Clone, Debug)]
pub struct HostMap {
    pub data: Vec<f32>,
    pub dims: [usize; 4],
}

impl HostMap {
    pub fn from_tensor(t: Tensor<4>) -> Self {
        let dims = t.dims();
        Self {
            data: host_vec(t),
            dims,
        }
    }

    /// Panics unless the data has the dims' size (the fields are public).
    fn check(&self, op: &str) {
        let [n, c, h, w] = self.dims;
        let want = n * c * h * w;
        assert_eq!(self.data.len(), want, "host {op}: data of {:?}", self.dims);
    }

    pub fn into_tensor(self, device: &Device) -> Tensor<4> {
        Tensor::from_data(TensorData::new(self.data, self.dims), device)
    }
}

/// What is done to each output of a host convolution after its bias: a residual of the output's
/// shape added, then ReLU; one pass with the bias.
#[derive(Clone, Copy, Default)]
pub struct Epilogue<'a> {
    pub residual: Option<&'a [f32]>,
    pub relu: bool,
}

impl Epilogue<'_> {
    pub const RELU: Self = Self {
        residual: None,
        relu: true,
    };
}

/// The host convolution of `x` (`[n, c, h, w]`) with `weight` `[o, c, kh, kw]` (stride, padding
/// `[top, left, bottom, right]`) on tensors.
pub fn host_conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    stride: [usize; 2],
    pad: [usize; 4],
) -> Tensor<4> {
    let device = x.device();
    let p = prepare(weight, bias);
    let y = host_conv_prepared(
        &HostMap::from_tensor(x),
        &p,
        stride,
        pad,
        Epilogue::default(),
    );
    y.into_tensor(&device)
}

/// The convolution of `x` with the prepared weights `p` ([`prepared`]: `[o, c, kh, kw]`
/// row-major, their bias, their Winograd transforms kept with them), stride, padding `[top,
/// left, bottom, right]` and `epilogue`, on the host: im2col columns of every image's output
/// positions, in tiles, times the weight matrix (3 x 3 stride-1 convolutions of many small
/// images by [`winograd`]).
pub fn host_conv_prepared(
    x: &HostMap,
    p: &Prepared,
    stride: [usize; 2],
    pad: [usize; 4],
    epilogue: Epilogue,
) -> HostMap {
    x.check("convolution");
    let [o, kh, kw] = p.dims;
    let g = Window::new(x.dims, [kh, kw], stride, pad, "convolution");
    let bias = p.bias.as_deref();
    let data = conv_slice(&x.data, &g, &p.weight, o, bias, epilogue, Some(p));
    HostMap {
        data,
        dims: g.output_dims(o),
    }
}

thread_local! {
    /// Column buffers given back on this thread, for the next convolution to reuse.
    static KEPT_COLUMNS: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
}

/// A column buffer of `len` floats, reused from an earlier convolution on this thread where
/// there is one (no zeroing, no page faults for tens of megabytes a convolution): its values are
/// left over and must be written before they are read, as [`Window::fill_columns`] and a
/// product that does not accumulate write them. Given back when dropped; a thread keeps two.
pub(crate) struct Columns(Vec<f32>, usize);

impl Columns {
    pub(crate) fn take(len: usize) -> Self {
        if len == 0 {
            return Self(Vec::new(), 0);
        }
        // The largest kept (they are kept largest first), so that it grows least.
        let mut v = KEPT_COLUMNS
            .with(|k| {
                let mut kept = k.borrow_mut();
                (!kept.is_empty()).then(|| kept.remove(0))
            })
            .unwrap_or_default();
        if v.len() < len {
            v.resize(len, 0.0);
        }
        Self(v, len)
    }
}

impl Drop for Columns {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        if v.is_empty() {
            return;
        }
        KEPT_COLUMNS.with(|k| {
            let mut kept = k.borrow_mut();
            kept.push(v);
            kept.sort_by_key(|v| std::cmp::Reverse(v.len()));
            kept.truncate(2);
        });
    }
}

impl std::ops::Deref for Columns {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.0[..self.1]
    }
}

impl std::ops::DerefMut for Columns {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.0[..self.1]
    }
}

/// A convolution's input `[n, c, h, w]`, kernel, stride, padding `[top, left, bottom, right]`
/// and output size `[ho, wo]`: what im2col needs.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Window {
    pub input: [usize; 4],
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub pad: [usize; 4],
    pub output: [usize; 2],
}

/// One run of a column tile's row: output positions `q .. q + len` of the tile, all in one
/// output row of image `b`; those in `inside` (tile positions) read the input plane from `src`
/// on, `stride` apart, the rest fall in the padding. `src` is `None` when the row is padding.
struct Run {
    b: usize,
    q: usize,
    len: usize,
    inside: std::ops::Range<usize>,
    src: Option<usize>,
}

impl Window {
    /// Panics (naming `op`) unless the padded input holds the kernel.
    pub fn new(
        input: [usize; 4],
        kernel: [usize; 2],
        stride: [usize; 2],
        pad: [usize; 4],
        op: &str,
    ) -> Self {
        let [_, _, h, w] = input;
        let [top, left, bottom, right] = pad;
        let ho = output_size(h, top + bottom, kernel[0], stride[0], op);
        let wo = output_size(w, left + right, kernel[1], stride[1], op);
        Self {
            input,
            kernel,
            stride,
            pad,
            output: [ho, wo],
        }
    }

    pub fn output_dims(&self, o: usize) -> [usize; 4] {
        [self.input[0], o, self.output[0], self.output[1]]
    }

    /// Rows of the columns (and of the weight matrix): `c kh kw`.
    pub fn depth(&self) -> usize {
        self.input[1] * self.kernel[0] * self.kernel[1]
    }

    /// 1 x 1, stride 1, no padding: the columns are the input itself.
    pub fn pointwise(&self) -> bool {
        self.kernel == [1, 1] && self.stride == [1, 1] && self.pad == [0; 4]
    }

    /// The runs of column row `r` (channel `r / (kh kw)`, kernel offset `(i, j)`) over the tile
    /// of positions `t0 .. t0 + tn` (all images' positions in order).
    fn runs(&self, r: usize, t0: usize, tn: usize, mut f: impl FnMut(Run)) {
        let [_, _, h, w] = self.input;
        let [kh, kw] = self.kernel;
        let [sh, sw] = self.stride;
        let [top, left, ..] = self.pad;
        let [_, wo] = self.output;
        let hw = self.output[0] * wo;
        let (i, j) = (r / kw % kh, r % kw);
        let mut q = 0;
        while q < tn {
            let idx = t0 + q;
            let (b, pos) = (idx / hw, idx % hw);
            let (yy, x0) = (pos / wo, pos % wo);
            let len = (wo - x0).min(tn - q);
            let (inside, src) = match (yy * sh + i).checked_sub(top).filter(|&iy| iy < h) {
                None => (q..q, None),
                Some(iy) => {
                    // Output columns [lo, hi) read inside the line, the rest pad.
                    let lo = left.saturating_sub(j).div_ceil(sw).clamp(x0, x0 + len);
                    let hi = (w + left)
                        .saturating_sub(j)
                        .div_ceil(sw)
                        .clamp(lo, x0 + len);
                    // The first column read: `lo sw + j - left` (when any is read).
                    let src = (lo < hi).then(|| iy * w + lo * sw + j - left);
                    (q + lo - x0..q + hi - x0, src)
                }
            };
            f(Run {
                b,
                q,
                len,
                inside,
                src,
            });
            q += len;
        }
    }

    /// The im2col columns of positions `t0 .. t0 + tn` into `cols` (`[c kh kw, tn]`, row-major):
    /// `cols[r, q]` is the input under kernel offset `r` at output position `t0 + q`, 0 in the
    /// padding.
    pub fn fill_columns(&self, xs: &[f32], t0: usize, tn: usize, cols: &mut [f32]) {
        let [_, c, h, w] = self.input;
        let [kh, kw] = self.kernel;
        let sw = self.stride[1];
        cols[..self.depth() * tn]
            .par_chunks_mut(tn)
            .enumerate()
            .for_each(|(r, row)| {
                let ci = r / (kh * kw);
                self.runs(r, t0, tn, |run| {
                    let plane = &xs[(run.b * c + ci) * h * w..][..h * w];
                    row[run.q..run.inside.start].fill(0.0);
                    row[run.inside.end..run.q + run.len].fill(0.0);
                    if let Some(src) = run.src {
                        let inside = &mut row[run.inside];
                        if sw == 1 {
                            inside.copy_from_slice(&plane[src..src + inside.len()]);
                        } else {
                            for (d, v) in inside.iter_mut().zip(plane[src..].iter().step_by(sw)) {
                                *d = *v;
                            }
                        }
                    }
                });
            });
    }

    /// The adjoint of [`Self::fill_columns`] (col2im): adds `cols` (`[c kh kw, tn]`) of
    /// positions `t0 .. t0 + tn` into `dx`, laid out channel-major `[c, n, h, w]` so that each
    /// channel's planes are one thread's.
    pub fn add_columns(&self, cols: &[f32], t0: usize, tn: usize, dx: &mut [f32]) {
        let [n, _, h, w] = self.input;
        let [kh, kw] = self.kernel;
        let sw = self.stride[1];
        let taps = kh * kw;
        dx.par_chunks_mut(n * h * w)
            .enumerate()
            .for_each(|(ci, planes)| {
                for r in ci * taps..(ci + 1) * taps {
                    let row = &cols[r * tn..(r + 1) * tn];
                    self.runs(r, t0, tn, |run| {
                        if let Some(src) = run.src {
                            let plane = &mut planes[run.b * h * w..][..h * w];
                            let values = &row[run.inside];
                            for (d, v) in plane[src..].iter_mut().step_by(sw).zip(values) {
                                *d += *v;
                            }
                        }
                    });
                }
            });
    }
}

/// [`host_conv_prepared`] of the row-major input `xs` laid out as `g.input`, taking the
/// Winograd weights from `prepared` (made from `weight`) when given.
pub(crate) fn conv_slice(
    xs: &[f32],
    g: &Window,
    weight: &[f32],
    o: usize,
    bias: Option<&[f32]>,
    epilogue: Epilogue,
    prepared: Option<&Prepared>,
) -> Vec<f32> {
    let [n, c, h, w] = g.input;
    assert_eq!(
        xs.len(),
        n * c * h * w,
        "host convolution: input of {:?}",
        g.input
    );
    let [ho, wo] = g.output;
    let (k, hw) = (g.depth(), ho * wo);
    let total = n * hw;
    assert_eq!(weight.len(), o * k, "host convolution: weight of {o} x {k}");
    if total == 0 || o == 0 {
        return vec![0.0; n * o * hw];
    }
    let wm = Mat::rows(weight, o, k, k);
    let plan = (g.kernel == [3, 3] && g.stride == [1, 1])
        .then(|| winograd::plan(n, c, ho, wo))
        .flatten();
    if let Some(plan) = plan {
        let mut out = match prepared {
            Some(p) => {
                winograd::conv3x3_transformed(plan, xs, g.input, p.winograd(plan), o, bias, g.pad)
            }
            None => winograd::conv3x3(plan, xs, g.input, weight, o, bias, g.pad),
        };
        finish(&mut out, (o, hw), None, epilogue);
        return out;
    }
    if g.pointwise() {
        // Each image's channels are the product's rows already: `[o, c] x [c, hw]` straight into
        // the image's output (no columns, no reordering), the images shared by the threads.
        let mut out = vec![0f32; n * o * hw];
        per_image(xs, &mut out, n, |x, y, parallel| {
            matmul(y, hw, wm, Mat::rows(x, k, hw, hw), false, parallel)
        });
        finish(&mut out, (o, hw), bias, epilogue);
        return out;
    }
    // [o, n * hw]: image b's positions are columns b * hw ..
    let mut y = vec![0f32; o * total];
    let tile = tile_width(k);
    let mut cols = Columns::take(k * tile.min(total));
    for t0 in (0..total).step_by(tile) {
        let tn = tile.min(total - t0);
        g.fill_columns(xs, t0, tn, &mut cols);
        let cm = Mat::rows(&cols, k, tn, tn);
        matmul(&mut y[t0..], total, wm, cm, false, true);
    }
    drop(cols);
    let mut out = transpose_blocks(y, [o, n], hw);
    finish(&mut out, (o, hw), bias, epilogue);
    out
}

/// The `[a, b, hw]` blocks of `y` as `[b, a, hw]` (channel-major `[o, n, hw]` to image-major
/// `[n, o, hw]` with `[a, b] = [o, n]`, and back with `[n, o]`); `y` itself when `a` or `b` is 1.
pub(crate) fn transpose_blocks(y: Vec<f32>, [a, b]: [usize; 2], hw: usize) -> Vec<f32> {
    if a == 1 || b == 1 {
        return y;
    }
    let mut out = vec![0f32; a * b * hw];
    out.par_chunks_mut(a * hw).enumerate().for_each(|(j, row)| {
        for (i, block) in row.chunks_mut(hw).enumerate() {
            block.copy_from_slice(&y[(i * b + j) * hw..(i * b + j + 1) * hw]);
        }
    });
    out
}

/// Adds the bias (per plane of `hw` values, cycling through the `o` channels) and applies the
/// epilogue, in one pass over `out`.
fn finish(out: &mut [f32], (o, hw): (usize, usize), bias: Option<&[f32]>, epilogue: Epilogue) {
    if let Some(b) = bias {
        assert_eq!(
            b.len(),
            o,
            "host convolution: bias of {} for {o} channels",
            b.len()
        );
    }
    if let Some(r) = epilogue.residual {
        assert_eq!(
            r.len(),
            out.len(),
            "host convolution: residual of another shape"
        );
    }
    if bias.is_none() && epilogue.residual.is_none() && !epilogue.relu {
        return;
    }
    out.par_chunks_mut(hw).enumerate().for_each(|(p, plane)| {
        let v = bias.map_or(0.0, |b| b[p % o]);
        // ReLU as PyTorch's: NaN stays NaN.
        let relu = |x: f32| if epilogue.relu && x < 0.0 { 0.0 } else { x };
        match epilogue.residual {
            Some(r) => {
                let r = &r[p * hw..(p + 1) * hw];
                plane
                    .iter_mut()
                    .zip(r)
                    .for_each(|(x, r)| *x = relu(*x + v + r));
            }
            None => plane.iter_mut().for_each(|x| *x = relu(*x + v)),
        }
    });
}

/// Output positions along one axis: `(size + padding - kernel) / stride + 1`; the padded input must
/// hold the kernel.
fn output_size(size: usize, padding: usize, kernel: usize, stride: usize, op: &str) -> usize {
    let room = (size + padding).checked_sub(kernel).unwrap_or_else(|| {
        panic!("host {op}: input of {size} (+{padding} padding) smaller than the kernel {kernel}")
    });
    room / stride + 1
}

/// `max_pool2d` of `x` on the host (kernel, stride, padding `[top, left, bottom, right]` counted
/// as minus infinity and at most half the kernel, as PyTorch requires; no dilation, floor mode;
/// a NaN in a window is its maximum, as in PyTorch).
pub fn host_max_pool(
    x: &HostMap,
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 4],
) -> HostMap {
    x.check("max pool");
    let (data, _, dims) = max_pool_planes(&x.data, x.dims, kernel, stride, pad);
    HostMap { data, dims }
}

/// [`host_max_pool`] of the `[n, c, h, w]` values `x`, with each output's position in its plane
/// (`y * w + x`, the first maximum in row-major order, as PyTorch's indices): the values, the
/// positions and the output's dimensions.
pub fn max_pool_planes(
    x: &[f32],
    [n, c, h, w]: [usize; 4],
    [kh, kw]: [usize; 2],
    [sh, sw]: [usize; 2],
    [top, left, bottom, right]: [usize; 4],
) -> (Vec<f32>, Vec<u32>, [usize; 4]) {
    assert!(
        2 * top.max(bottom) <= kh && 2 * left.max(right) <= kw,
        "host max pool: padding over half the kernel"
    );
    assert!(
        h * w <= u32::MAX as usize,
        "host max pool: a plane of {h} x {w}"
    );
    let ho = output_size(h, top + bottom, kh, sh, "max pool");
    let wo = output_size(w, left + right, kw, sw, "max pool");
    let dims = [n, c, ho, wo];
    let mut out = vec![0f32; n * c * ho * wo];
    let mut at = vec![0u32; out.len()];
    if out.is_empty() {
        return (out, at, dims);
    }
    out.par_chunks_mut(ho * wo)
        .zip(at.par_chunks_mut(ho * wo))
        .zip(x.par_chunks(h * w))
        .for_each(|((dst, pos), src)| {
            for y in 0..ho {
                let (y0, y1) = ((y * sh).saturating_sub(top), (y * sh + kh - top).min(h));
                for xx in 0..wo {
                    let (x0, x1) = ((xx * sw).saturating_sub(left), (xx * sw + kw - left).min(w));
                    let (mut m, mut best) = (f32::NEG_INFINITY, y0 * w + x0);
                    for yy in y0..y1 {
                        for (i, &v) in src[yy * w + x0..yy * w + x1].iter().enumerate() {
                            if v > m || (v.is_nan() && !m.is_nan()) {
                                (m, best) = (v, yy * w + x0 + i);
                            }
                        }
                    }
                    dst[y * wo + xx] = m;
                    pos[y * wo + xx] = best as u32;
                }
            }
        });
    (out, at, dims)
}

/// The transposed convolution of `x` `[n, c, h, w]` with `weight` `[c, o, kh, kw]` whose stride is
/// its kernel (each input pixel paints its own `kh x kw` block), on the host: per image, the
/// product of the transposed weight matrix and its pixels, then scattered into the blocks.
pub fn host_deconv2d(x: Tensor<4>, weight: Tensor<4>, bias: Option<Tensor<1>>) -> Tensor<4> {
    let device = x.device();
    let dims = weight.dims();
    let ws = host_vec(weight);
    let bias = bias.map(host_vec);
    host_deconv(&HostMap::from_tensor(x), &ws, dims, bias.as_deref(), false).into_tensor(&device)
}

/// [`host_deconv2d`] of a host map with the weight `[c, o, kh, kw]` given as `weight_dims`, then
/// ReLU (as PyTorch's: NaN stays NaN) when `relu`.
pub fn host_deconv(
    x: &HostMap,
    ws: &[f32],
    weight_dims: [usize; 4],
    bias: Option<&[f32]>,
    relu: bool,
) -> HostMap {
    x.check("deconvolution");
    let [n, c, h, w] = x.dims;
    let [wc, o, kh, kw] = weight_dims;
    assert_eq!(
        wc, c,
        "host deconvolution: weight for {wc} channels, input of {c}"
    );
    assert_eq!(
        ws.len(),
        c * o * kh * kw,
        "host deconvolution: weight of {weight_dims:?}"
    );
    if let Some(b) = bias {
        assert_eq!(
            b.len(),
            o,
            "host deconvolution: bias of {} for {o} channels",
            b.len()
        );
    }
    let (hw, rows) = (h * w, o * kh * kw);
    let (ho, wo) = (h * kh, w * kw);
    let dims = [n, o, ho, wo];
    if n * hw == 0 || rows == 0 {
        return HostMap {
            data: vec![0.0; n * o * ho * wo],
            dims,
        };
    }
    let xs = &x.data;
    let act = |v: f32| if relu && v < 0.0 { 0.0 } else { v };
    // z[(oc, i, j), q] = sum_ci weight[ci, (oc, i, j)] x[ci, q]: the weight read transposed, each
    // image's channels the product's rows as they are.
    let wt = Mat::transposed(ws, rows, c, rows);
    let image = |x: &[f32], planes: &mut [f32], parallel| {
        let mut z = vec![0f32; rows * hw];
        matmul(&mut z, hw, wt, Mat::rows(x, c, hw, hw), false, parallel);
        for (oc, plane) in planes.chunks_exact_mut(ho * wo).enumerate() {
            let v = bias.map_or(0.0, |bias| bias[oc]);
            for i in 0..kh {
                // The kw sources of output rows yy * kh + i, interleaved in order of writing.
                let srcs: Vec<&[f32]> = (0..kw)
                    .map(|j| &z[((oc * kh + i) * kw + j) * hw..][..hw])
                    .collect();
                for yy in 0..h {
                    let line = &mut plane[(yy * kh + i) * wo..(yy * kh + i + 1) * wo];
                    for (xx, block) in line.chunks_exact_mut(kw).enumerate() {
                        for (d, src) in block.iter_mut().zip(&srcs) {
                            *d = act(src[yy * w + xx] + v);
                        }
                    }
                }
            }
        }
    };
    let mut out = vec![0f32; n * o * ho * wo];
    // Image by image on each thread: the products stay in the cache for their scatter.
    per_image(xs, &mut out, n, image);
    HostMap { data: out, dims }
}

/// `f(input, output, parallel)` for each of the `n` images of `xs` and `out` (equal parts of
/// each): one image with its work on all threads (`parallel`), several shared among the threads,
/// each on one.
fn per_image(xs: &[f32], out: &mut [f32], n: usize, f: impl Fn(&[f32], &mut [f32], bool) + Sync) {
    if n <= 1 {
        f(xs, out, true);
        return;
    }
    let (xn, on) = (xs.len() / n, out.len() / n);
    xs.par_chunks(xn.max(1))
        .zip(out.par_chunks_mut(on.max(1)))
        .for_each(|(x, y)| f(x, y, false));
}

/// The convolution of `x` `[n, c, h, w]` with `weight` `[o, c, kh, kw]` as im2col and a matrix
/// product; `pad` is `[top, left, bottom, right]`.
pub fn im2col_conv(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    [sh, sw]: [usize; 2],
    [top, left, bottom, right]: [usize; 4],
) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let [o, _, kh, kw] = weight.dims();
    let (hp, wp) = (h + top + bottom, w + left + right);
    let (ho, wo) = ((hp - kh) / sh + 1, (wp - kw) / sw + 1);
    let x = if top + left + bottom + right > 0 {
        x.pad([(top, bottom), (left, right)], 0.0)
    } else {
        x
    };
    let cols = if kh == 1 && kw == 1 {
        let x = if sh == 1 && sw == 1 {
            x
        } else {
            x.slice(s![.., .., 0..(ho - 1) * sh + 1;sh as isize, 0..(wo - 1) * sw + 1;sw as isize])
        };
        x.reshape([n, c, ho * wo])
    } else {
        let mut shifts = Vec::with_capacity(kh * kw);
        for i in 0..kh {
            for j in 0..kw {
                shifts.push(x.clone().slice(s![
                    ..,
                    ..,
                    i..i + (ho - 1) * sh + 1;sh as isize,
                    j..j + (wo - 1) * sw + 1;sw as isize
                ]));
            }
        }
        // [n, c, kh * kw, ho, wo]: row c * kh * kw + i * kw + j, the weight's flattening.
        Tensor::stack::<5>(shifts, 2).reshape([n, c * kh * kw, ho * wo])
    };
    let wm = weight.reshape([1, o, c * kh * kw]);
    let mut y = wm.matmul(cols);
    if let Some(b) = bias {
        y = y + b.reshape([1, o, 1]);
    }
    y.reshape([n, o, ho, wo])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::{Device, Distribution};

    /// A bias of normal random values in place of the initial zeros, so that it is checked.
    fn random_bias(bias: &Option<Param<Tensor<1>>>) -> Option<Param<Tensor<1>>> {
        bias.as_ref()
            .map(|b| Param::from_tensor(b.val().random_like(Distribution::Normal(0.0, 1.0))))
    }

    /// A `k x k` convolution `[in, out]` (stride, symmetric padding) with a random bias if any.
    fn random_conv(
        channels: [usize; 2],
        k: usize,
        stride: usize,
        pad: usize,
        bias: bool,
        dev: &Device,
    ) -> Conv2d {
        let c = Conv2dConfig::new(channels, [k, k])
            .with_stride([stride, stride])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .with_bias(bias)
            .init(dev);
        Conv2d {
            bias: random_bias(&c.bias),
            ..c
        }
    }

    fn max_diff(a: Tensor<4>, b: Tensor<4>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// The largest difference of `ours` from `reference` in units of the reference's largest
    /// magnitude (at least 1): gradients summed over thousands of positions are in the hundreds,
    /// and another summation order (another CPU's kernel) moves them by a few 1e-3
    /// (1e-5 of their size; the CI machine's AVX-512 kernel gave 0.0019 on 2 x 64 x 72).
    fn relative_diff(ours: Tensor<4>, reference: Tensor<4>) -> f32 {
        let scale = reference.clone().abs().max().into_scalar::<f32>().max(1.0);
        max_diff(ours, reference) / scale
    }

    /// `ours` against Burn's convolution (`c.forward`) on an autodiff device: the values and the
    /// gradients of `x` (when `x_grad`), the weight and the bias, for `n` images of `h x w`.
    fn check_gradients(
        c: &Conv2d,
        [n, h, w]: [usize; 3],
        x_grad: bool,
        ours: impl Fn(&Conv2d, Tensor<4>) -> Tensor<4>,
        case: &str,
    ) {
        let dev = c.weight.device();
        let normal = Distribution::Normal(0.0, 1.0);
        let [o, i, _, _] = c.weight.dims();
        let x = Tensor::<4>::random([n, i, h, w], normal, &dev);
        let x = if x_grad { x.require_grad() } else { x };
        let reference = c.forward(x.clone());
        let up = Tensor::<4>::random(reference.dims(), normal, &dev);
        let y = ours(c, x.clone());
        assert_eq!(y.dims(), reference.dims(), "{case}");
        let d = max_diff(y.clone(), reference.clone());
        assert!(d < 1e-4, "{case}: values {d}");
        let g_ref = (reference * up.clone()).sum().backward();
        let g_ours = (y * up).sum().backward();
        if x_grad {
            let gx = |g| x.grad(g).unwrap();
            let d = relative_diff(gx(&g_ours), gx(&g_ref));
            assert!(d < 1e-4, "{case}: x gradient {d}");
        } else {
            assert!(x.grad(&g_ours).is_none(), "{case}: an x gradient");
        }
        let gw = |g| c.weight.val().grad(g).unwrap();
        let d = relative_diff(gw(&g_ours), gw(&g_ref));
        assert!(d < 1e-4, "{case}: weight gradient {d}");
        if let Some(b) = &c.bias {
            let gb = |g| b.val().grad(g).unwrap().reshape([1, 1, 1, o]);
            let d = relative_diff(gb(&g_ours), gb(&g_ref));
            assert!(d < 1e-4, "{case}: bias gradient {d}");
        }
    }

    /// Values and all gradients of both training paths (Burn tensors' im2col, the host
    /// convolution with its own backward) equal Burn's convolution, for every kind the detector
    /// uses: one image and several, stride 2, asymmetric padding, column tiles crossing images,
    /// the Winograd forward, no gradient for the input.
    #[test]
    fn training_convolutions_match_burns_with_gradients() {
        let dev = Device::flex().autodiff();
        dev.seed(3);
        // (in, out, kernel, stride, padding, bias, [n, height, width], x gradient)
        let cases = [
            (3, 4, 7, 2, 3, false, [2, 13, 10], true),
            (3, 4, 7, 2, 3, true, [1, 13, 10], false),
            (4, 5, 3, 1, 1, true, [2, 9, 8], true),
            (4, 5, 3, 1, 1, false, [1, 9, 8], true),
            (4, 5, 3, 2, 1, false, [3, 9, 8], true),
            (4, 6, 1, 1, 0, true, [2, 7, 5], true),
            (4, 6, 1, 1, 0, true, [1, 7, 5], true),
            (4, 6, 1, 2, 0, false, [2, 7, 5], true),
            // More positions (2 x 128 x 136) than one column tile (32,768).
            (4, 5, 3, 1, 1, true, [2, 128, 136], true),
            // Enough 2 x 2 output tiles for the Winograd forward.
            (16, 12, 3, 1, 1, true, [3, 20, 24], true),
        ];
        for (i, o, k, st, p, bias, size, x_grad) in cases {
            let c = random_conv([i, o], k, st, p, bias, &dev);
            let case = format!("{i} {o} {k} {st} {p} {bias} {size:?}");
            check_gradients(&c, size, x_grad, conv2d, &format!("host {case}"));
            let tensors = |c: &Conv2d, x| {
                let bias = c.bias.as_ref().map(|b| b.val());
                im2col_conv(x, c.weight.val(), bias, c.stride, padding(c).unwrap())
            };
            check_gradients(&c, size, x_grad, tensors, &format!("im2col {case}"));
        }
        // Asymmetric padding (top 2, left 0, bottom 1, right 2).
        let c = Conv2dConfig::new([3, 4], [3, 3])
            .with_stride([2, 1])
            .with_padding(PaddingConfig2d::Explicit(2, 0, 1, 2))
            .init(&dev);
        check_gradients(&c, [2, 8, 9], true, conv2d, "asymmetric padding");
        // The same padding at stride 1 on enough tiles for the input gradient by Winograd (the
        // larger cases above take it too: F4 at 128 x 136, F2 at 20 x 24).
        let c = Conv2dConfig::new([3, 4], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(2, 0, 1, 2))
            .init(&dev);
        check_gradients(
            &c,
            [1, 70, 70],
            true,
            conv2d,
            "asymmetric padding, stride 1",
        );
    }

    /// The host max pool equals Burn's on signed data, odd sizes and asymmetric padding, and a
    /// NaN in a window comes out, as in PyTorch.
    #[test]
    fn host_max_pool_matches_burns() {
        use burn::nn::pool::MaxPool2dConfig;
        let dev = Device::flex();
        dev.seed(9);
        // (kernel, stride, [top, left, bottom, right], height, width)
        let cases = [
            (3, 2, [1, 1, 1, 1], 7, 6),
            (3, 1, [1, 0, 0, 1], 5, 8),
            (2, 2, [0; 4], 9, 9),
            (3, 2, [0, 1, 1, 0], 8, 7),
        ];
        for (k, st, [t, l, b, r], h, w) in cases {
            let pool = MaxPool2dConfig::new([k, k])
                .with_strides([st, st])
                .with_padding(PaddingConfig2d::Explicit(t, l, b, r))
                .init();
            let x = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let reference = pool.forward(x.clone());
            let ours = host_max_pool(&HostMap::from_tensor(x), [k, k], [st, st], [t, l, b, r]);
            assert_eq!(ours.dims, reference.dims(), "case {k} {st} {h} {w}");
            assert_eq!(ours.data, host_vec(reference), "case {k} {st} {h} {w}");
        }
        let mut x = HostMap {
            data: vec![1.0, 2.0, 3.0, 4.0],
            dims: [1, 1, 2, 2],
        };
        x.data[1] = f32::NAN;
        let y = host_max_pool(&x, [2, 2], [1, 1], [0; 4]);
        assert!(y.data[0].is_nan());
    }

    /// The host convolution and deconvolution equal Burn's on `flex`, for every kind the
    /// detector uses, one image and several.
    #[test]
    fn host_convolutions_match_burns() {
        use burn::nn::conv::ConvTranspose2dConfig;
        let dev = Device::flex();
        dev.seed(5);
        let normal = Distribution::Normal(0.0, 1.0);
        // (in, out, kernel, stride, padding, bias, batch, height, width)
        let cases = [
            (3, 4, 7, 2, 3, false, 1, 13, 10),
            (4, 5, 3, 1, 1, true, 1, 9, 8),
            (4, 5, 3, 1, 1, true, 3, 9, 8),
            (4, 5, 3, 2, 1, false, 2, 9, 8),
            (40, 33, 3, 1, 1, true, 2, 14, 14),
            // Enough output tiles for the Winograd path.
            (16, 12, 3, 1, 1, true, 3, 20, 24),
            (4, 6, 1, 1, 0, true, 1, 7, 5),
            (4, 6, 1, 1, 0, false, 3, 7, 5),
            (4, 6, 1, 2, 0, false, 1, 7, 5),
        ];
        for (i, o, k, st, p, bias, n, h, w) in cases {
            let c = random_conv([i, o], k, st, p, bias, &dev);
            let x = Tensor::<4>::random([n, i, h, w], normal, &dev);
            let reference = c.forward(x.clone());
            let ours = conv2d(&c, x);
            assert_eq!(ours.dims(), reference.dims(), "case {i} {o} {k} {st} {n}");
            let d = max_diff(ours, reference);
            assert!(d < 1e-4, "case {i} {o} {k} {st} {n}: {d}");
        }
        // No RoIs: empty outputs of the right shape.
        let c = Conv2dConfig::new([4, 5], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&dev);
        let empty = Tensor::<4>::zeros([0, 4, 14, 14], &dev);
        assert_eq!(conv2d(&c, empty.clone()).dims(), [0, 5, 14, 14]);
        let d = ConvTranspose2dConfig::new([4, 3], [2, 2])
            .with_stride([2, 2])
            .init(&dev);
        assert_eq!(conv_transpose2d(&d, empty).dims(), [0, 3, 28, 28]);
        for (i, o, n, h, w) in [(6, 5, 1, 3, 4), (40, 7, 3, 5, 5)] {
            let d = ConvTranspose2dConfig::new([i, o], [2, 2])
                .with_stride([2, 2])
                .init(&dev);
            let d = ConvTranspose2d {
                bias: random_bias(&d.bias),
                ..d
            };
            let x = Tensor::<4>::random([n, i, h, w], normal, &dev);
            let reference = d.forward(x.clone());
            let ours = conv_transpose2d(&d, x);
            assert_eq!(ours.dims(), reference.dims());
            let diff = max_diff(ours, reference);
            assert!(diff < 1e-4, "deconv {i} {o} {n}: {diff}");
        }
    }
}

//! Convolution on the host, as explicit matrix products.
//!
//! For inference on `flex` (the CPU), [`host_conv2d`] computes a convolution with `crates/gemm`'s
//! kernel: the columns of all images' output positions at once (the mask head's hundred 14 x 14
//! RoIs make one product, not a hundred), built in tiles that stay in cache and multiplied straight
//! into the output ([`Window`]), without `flex`'s channels-last copy, per-tile result buffers and
//! per-image products. 3 x 3 stride-1 convolutions of more than a few hundred output tiles go to
//! [`winograd`] (2.25 times fewer multiplications). Weights, with batch norm folded in by the
//! caller where it has one and Winograd-transformed, are made once per set of parameter tensors
//! and kept ([`prepared`]).
//!
//! For training, [`train`] is the same convolution as a backend operation on `Autodiff<Flex>` with
//! its own backward, and [`im2col`] the same in Burn tensor operations for other autodiff devices
//! (Burn 0.22 computes a convolution's weight gradient as another convolution that falls on
//! `flex`'s slow direct path with one image per forward). [`deconv`] is the transposed convolution
//! whose kernel tiles its output. Which one runs is decided in [`crate::dispatch`].

pub mod deconv;
pub mod im2col;
pub mod prepared;
pub mod train;
pub mod winograd;

#[cfg(test)]
mod tests;

use burn::nn::conv::Conv2d;
use burn::tensor::Tensor;
use rayon::prelude::*;

use std::cell::RefCell;
use std::sync::Arc;

use self::prepared::{Key, Prepared};
use crate::dispatch::host_conv_padding;
use crate::host::{HostMap, to_vec};
use crate::matmul::{Mat, matmul};

/// `c` on a host map with `epilogue` fused, for inference chains that stay on the host (the
/// mask head).
///
/// # Panics
/// Unless [`host_conv_padding`] takes `c`.
pub fn host_conv_module(c: &Conv2d, x: &HostMap, epilogue: Epilogue) -> HostMap {
    let pad = host_conv_padding(c).expect("host convolution: Same padding, groups or dilation");
    let p = prepare(c.weight.val(), c.bias.as_ref().map(|b| b.val()));
    host_conv_prepared(x, &p, c.stride, pad, epilogue)
}

/// `weight` `[o, c, kh, kw]` and `bias` on the host, kept for the next call with the same
/// tensors ([`prepared`]).
pub fn prepare(weight: Tensor<4>, bias: Option<Tensor<1>>) -> Arc<Prepared> {
    let key = Key::default().with(weight.clone()).with_opt(bias.clone());
    prepared::get(key, || {
        let [o, _, kh, kw] = weight.dims();
        Prepared::new(to_vec(weight), bias.map(to_vec), [o, kh, kw])
    })
}

/// Output positions per column tile: about 32 MiB of columns (fewer, larger products, each
/// packing the weights once).
pub(crate) fn tile_width(k: usize) -> usize {
    ((1usize << 23) / k.max(1)).clamp(256, 32768).div_ceil(32) * 32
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
pub(crate) fn output_size(
    size: usize,
    padding: usize,
    kernel: usize,
    stride: usize,
    op: &str,
) -> usize {
    let room = (size + padding).checked_sub(kernel).unwrap_or_else(|| {
        panic!("host {op}: input of {size} (+{padding} padding) smaller than the kernel {kernel}")
    });
    room / stride + 1
}

/// `f(input, output, parallel)` for each of the `n` images of `xs` and `out` (equal parts of
/// each): one image with its work on all threads (`parallel`), several shared among the threads,
/// each on one.
pub(crate) fn per_image(
    xs: &[f32],
    out: &mut [f32],
    n: usize,
    f: impl Fn(&[f32], &mut [f32], bool) + Sync,
) {
    if n <= 1 {
        f(xs, out, true);
        return;
    }
    let (xn, on) = (xs.len() / n, out.len() / n);
    xs.par_chunks(xn.max(1))
        .zip(out.par_chunks_mut(on.max(1)))
        .for_each(|(x, y)| f(x, y, false));
}

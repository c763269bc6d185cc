//! RoIAlign (He et al. 2017) as torchvision's `roi_align` (`aligned=False`, fixed or adaptive
//! sampling ratio), in four forms chosen by [`crate::dispatch::roi_align_path`]: Burn's
//! `grid_sample_2d` (every backend), an equal row-gathering form whose backward is cheap (training
//! off `flex`), a host pool over channels-last features (inference on `flex`) and that pool as an
//! operation with its own backward ([`train`], training on `flex`). The sample points are computed
//! on the host (the boxes get no gradient, as in torchvision's training); each is bilinearly
//! sampled with border clamping, and a point outside `[-1, size]` contributes zero, exactly as
//! torchvision's kernel does.

pub mod train;

use burn::nn::pool::AvgPool2dConfig;
use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{Int, Tensor, TensorData};
use rayon::prelude::*;

use self::train::{Samples, pool};
use crate::dispatch::{RoiAlignPath, roi_align_path};
use crate::host::{data_to_vec, from_vec};

/// A box `[x1, y1, x2, y2]` in image coordinates.
pub type Box4 = [f32; 4];

/// The sampling grid of one box (torchvision: `sampling_ratio`, or `ceil(size / out)` when it is not
/// positive), rows and columns.
fn grid_of(b: &Box4, scale: f32, out: usize, sampling: i32) -> (usize, usize) {
    if sampling > 0 {
        return (sampling as usize, sampling as usize);
    }
    let bins = Bins::of(b, scale, out);
    (
        bins.bin_h.ceil().max(1.0) as usize,
        bins.bin_w.ceil().max(1.0) as usize,
    )
}

/// RoIAlign of `boxes` (image coordinates) on one image's feature map `features` (`[1, C, H, W]`) at
/// `scale`, `sampling` points per bin side (adaptive when not positive): `[R, C, out, out]`.
pub fn roi_align(
    features: Tensor<4>,
    boxes: &[Box4],
    scale: f32,
    out: usize,
    sampling: i32,
) -> Tensor<4> {
    let [_, c, _, _] = features.dims();
    let device = features.device();
    if boxes.is_empty() {
        return Tensor::zeros([0, c, out, out], &device);
    }
    // Boxes with the same grid go through one grid_sample.
    let grids: Vec<(usize, usize)> = boxes
        .iter()
        .map(|b| grid_of(b, scale, out, sampling))
        .collect();
    let mut kinds = grids.clone();
    kinds.sort_unstable();
    kinds.dedup();
    // Training on `flex` pools on the host with its own backward, on other devices takes the
    // row-gathering form, whose backward is cheap; inference on `flex` pools on the host, and on
    // other devices with the sampler, where the features already are.
    let pool = match roi_align_path(&device) {
        RoiAlignPath::HostTraining => roi_align_train_host,
        RoiAlignPath::Rows => roi_align_rows,
        RoiAlignPath::Host => roi_align_host,
        RoiAlignPath::Grid => roi_align_grid,
    };
    if kinds.len() == 1 {
        return pool(features, boxes, scale, out, kinds[0]);
    }
    let mut parts = Vec::new();
    let mut order = Vec::new();
    for g in kinds {
        let idx: Vec<usize> = (0..boxes.len()).filter(|&i| grids[i] == g).collect();
        let b: Vec<Box4> = idx.iter().map(|&i| boxes[i]).collect();
        parts.push(pool(features.clone(), &b, scale, out, g));
        order.extend(idx);
    }
    reorder(Tensor::cat(parts, 0), &order)
}

/// The rows of `stacked` (in `order`'s box order) put back into the boxes' order.
pub fn reorder(stacked: Tensor<4>, order: &[usize]) -> Tensor<4> {
    let device = stacked.device();
    let mut inverse = vec![0i64; order.len()];
    for (pos, &i) in order.iter().enumerate() {
        inverse[i] = pos as i64;
    }
    let n = inverse.len();
    stacked.select(
        0,
        Tensor::<1, Int>::from_data(TensorData::new(inverse, [n]), &device),
    )
}

/// A box's bins on a feature map at `scale` (torchvision: the box scaled, at least 1 pixel a side,
/// `out` bins a side) and the coordinates of their sample points.
#[derive(Clone, Copy)]
struct Bins {
    x1: f32,
    y1: f32,
    bin_w: f32,
    bin_h: f32,
}

impl Bins {
    fn of(b: &Box4, scale: f32, out: usize) -> Self {
        let (x1, y1) = (b[0] * scale, b[1] * scale);
        let roi_w = (b[2] * scale - x1).max(1.0);
        let roi_h = (b[3] * scale - y1).max(1.0);
        Self {
            x1,
            y1,
            bin_w: roi_w / out as f32,
            bin_h: roi_h / out as f32,
        }
    }

    /// Row of sample `iy` of `gh` in bin row `py`.
    fn y(&self, py: usize, iy: usize, gh: usize) -> f32 {
        self.y1 + py as f32 * self.bin_h + (iy as f32 + 0.5) * self.bin_h / gh as f32
    }

    /// Column of sample `ix` of `gw` in bin column `px`.
    fn x(&self, px: usize, ix: usize, gw: usize) -> f32 {
        self.x1 + px as f32 * self.bin_w + (ix as f32 + 0.5) * self.bin_w / gw as f32
    }
}

/// The sample points of a box's `out x out` bins (`gh x gw` points each) on an `h x w` map, bin by
/// bin (row-major) and within a bin row by row: each point's bin index and its bilinear corners
/// (`None` outside the map). The order torchvision's kernel sums in.
fn bin_samples(
    b: &Box4,
    scale: f32,
    out: usize,
    (gh, gw): (usize, usize),
    (h, w): (usize, usize),
) -> impl Iterator<Item = (usize, Option<[(usize, f32); 4]>)> {
    let bins = Bins::of(b, scale, out);
    (0..out * out).flat_map(move |bin| {
        let (py, px) = (bin / out, bin % out);
        (0..gh * gw).map(move |k| {
            let (iy, ix) = (k / gw, k % gw);
            let corners = bilinear_corners(bins.y(py, iy, gh), bins.x(px, ix, gw), h, w);
            (bin, corners)
        })
    })
}

fn roi_align_grid(
    features: Tensor<4>,
    boxes: &[Box4],
    scale: f32,
    out: usize,
    (gh, gw): (usize, usize),
) -> Tensor<4> {
    let [_, c, h, w] = features.dims();
    let device = features.device();
    let r = boxes.len();
    let (side_h, side_w) = (out * gh, out * gw);
    let mut grid = Vec::with_capacity(r * side_h * side_w * 2);
    let mut valid = Vec::with_capacity(r * side_h * side_w);
    let norm = |v: f32, n: usize| {
        if n > 1 {
            2.0 * v / (n - 1) as f32 - 1.0
        } else {
            0.0
        }
    };
    for b in boxes {
        let bins = Bins::of(b, scale, out);
        for py in 0..out {
            for iy in 0..gh {
                let y = bins.y(py, iy, gh);
                for px in 0..out {
                    for ix in 0..gw {
                        let x = bins.x(px, ix, gw);
                        let inside = y >= -1.0 && y <= h as f32 && x >= -1.0 && x <= w as f32;
                        valid.push(if inside { 1.0f32 } else { 0.0 });
                        let xc = x.clamp(0.0, (w - 1) as f32);
                        let yc = y.clamp(0.0, (h - 1) as f32);
                        grid.push(norm(xc, w));
                        grid.push(norm(yc, h));
                    }
                }
            }
        }
    }
    let grid = Tensor::<4>::from_data(TensorData::new(grid, [1, r * side_h, side_w, 2]), &device);
    let valid = Tensor::<4>::from_data(TensorData::new(valid, [1, 1, r * side_h, side_w]), &device);
    let options = GridSampleOptions::new(InterpolateMode::Bilinear)
        .with_padding_mode(GridSamplePaddingMode::Border)
        .with_align_corners(true);
    let samples = features.grid_sample_2d(grid, options) * valid;
    let samples = samples.reshape([c, r, side_h, side_w]).swap_dims(0, 1);
    AvgPool2dConfig::new([gh, gw])
        .with_strides([gh, gw])
        .init()
        .forward(samples)
}

/// torchvision's bilinear interpolation at `(y, x)` on an `h x w` map: the four corners' flat
/// indices and weights, or `None` when the point lies outside `[-1, size]` and contributes zero.
fn bilinear_corners(mut y: f32, mut x: f32, h: usize, w: usize) -> Option<[(usize, f32); 4]> {
    if y < -1.0 || y > h as f32 || x < -1.0 || x > w as f32 {
        return None;
    }
    y = y.max(0.0);
    x = x.max(0.0);
    let (mut y0, mut x0) = (y as usize, x as usize);
    let (y1, x1);
    if y0 >= h - 1 {
        y0 = h - 1;
        y1 = h - 1;
        y = y0 as f32;
    } else {
        y1 = y0 + 1;
    }
    if x0 >= w - 1 {
        x0 = w - 1;
        x1 = w - 1;
        x = x0 as f32;
    } else {
        x1 = x0 + 1;
    }
    let (ly, lx) = (y - y0 as f32, x - x0 as f32);
    let (hy, hx) = (1.0 - ly, 1.0 - lx);
    Some([
        (y0 * w + x0, hy * hx),
        (y0 * w + x1, hy * lx),
        (y1 * w + x0, ly * hx),
        (y1 * w + x1, ly * lx),
    ])
}

/// [`roi_align_grid`] for training: every bin is a weighted sum of rows of the feature map seen as
/// `[H * W, C]` (four corners per sample point, the average folded into the weights), taken with
/// `select`. Its backward is one row-wise `select_add`, where `grid_sample_2d`'s backward is four
/// element-wise scatters that made RoIAlign a fifth of a training step on `flex`.
fn roi_align_rows(
    features: Tensor<4>,
    boxes: &[Box4],
    scale: f32,
    out: usize,
    (gh, gw): (usize, usize),
) -> Tensor<4> {
    let [_, c, h, w] = features.dims();
    let device = features.device();
    let r = boxes.len();
    let k = gh * gw * 4;
    let mut index = Vec::with_capacity(r * out * out * k);
    let mut weight = Vec::with_capacity(r * out * out * k);
    let count = (gh * gw) as f32;
    for b in boxes {
        for (_, corners) in bin_samples(b, scale, out, (gh, gw), (h, w)) {
            for (i, wt) in corners.unwrap_or([(0, 0.0); 4]) {
                index.push(i as i64);
                weight.push(wt / count);
            }
        }
    }
    let n_bins = r * out * out;
    let rows = features.reshape([c, h * w]).transpose();
    let index = Tensor::<1, Int>::from_data(TensorData::new(index, [n_bins * k]), &device);
    let weight = Tensor::<3>::from_data(TensorData::new(weight, [n_bins, 1, k]), &device);
    let picked = rows.select(0, index).reshape([n_bins, k, c]);
    weight
        .matmul(picked)
        .reshape([r, out, out, c])
        .permute([0, 3, 1, 2])
}

/// Every sample point of `boxes` (bins of `gh x gw` points) as its four corners on an `h x w`
/// map, for [`train`]'s pooling; boxes in parallel.
fn samples_of(
    boxes: &[Box4],
    scale: f32,
    out: usize,
    (gh, gw): (usize, usize),
    (h, w): (usize, usize),
) -> Samples {
    let k = gh * gw * 4;
    let per_box = out * out * k;
    let (mut index, mut weight) = (
        vec![0u32; boxes.len() * per_box],
        vec![0f32; boxes.len() * per_box],
    );
    if per_box > 0 {
        index
            .par_chunks_mut(per_box)
            .zip(weight.par_chunks_mut(per_box))
            .zip(boxes.par_iter())
            .for_each(|((index, weight), b)| {
                let corners = bin_samples(b, scale, out, (gh, gw), (h, w))
                    .flat_map(|(_, corners)| corners.unwrap_or([(0, 0.0); 4]));
                for ((i, wt), (ci, cw)) in index.iter_mut().zip(weight.iter_mut()).zip(corners) {
                    (*i, *wt) = (ci as u32, cw);
                }
            });
    }
    Samples {
        boxes: boxes.len(),
        out,
        k,
        count: (gh * gw) as f32,
        index,
        weight,
    }
}

/// [`roi_align_grid`] for training on `flex`: the sample points' corners and weights handed to
/// [`train`]'s operation, which pools on the host and has its own backward.
fn roi_align_train_host(
    features: Tensor<4>,
    boxes: &[Box4],
    scale: f32,
    out: usize,
    grid: (usize, usize),
) -> Tensor<4> {
    let [_, _, h, w] = features.dims();
    let samples = samples_of(boxes, scale, out, grid, (h, w));
    train::roi_align(features, samples)
}

/// [`roi_align_grid`] for inference on a CPU device: the features copied out channels-last, so each
/// sample's four corners are four runs of C values added with their weights, torchvision's kernel
/// with the channel loop innermost; boxes in parallel (the pooling of the training operation,
/// [`train`]).
fn roi_align_host(
    features: Tensor<4>,
    boxes: &[Box4],
    scale: f32,
    out: usize,
    grid: (usize, usize),
) -> Tensor<4> {
    let [_, c, h, w] = features.dims();
    let device = features.device();
    let hwc = data_to_vec(features.reshape([c, h * w]).transpose().into_data());
    let pooled = pool(&hwc, c, &samples_of(boxes, scale, out, grid, (h, w)));
    from_vec(pooled, [boxes.len(), c, out, out], &device)
}

/// torchvision's RoIAlign of one box on a single-channel host plane (`h x w`, row-major), as its
/// CPU kernel computes it: used for training targets (ground-truth masks onto proposals).
pub fn roi_align_plane(
    plane: &[f32],
    h: usize,
    w: usize,
    b: &Box4,
    scale: f32,
    out: usize,
    sampling: i32,
) -> Vec<f32> {
    let grid = grid_of(b, scale, out, sampling);
    let count = (grid.0 * grid.1).max(1) as f32;
    let mut res = vec![0f32; out * out];
    for (bin, corners) in bin_samples(b, scale, out, grid, (h, w)) {
        res[bin] += corners.map_or(0.0, |cs| {
            cs.iter().map(|&(i, wt)| wt * plane[i]).sum::<f32>()
        });
    }
    for v in &mut res {
        *v /= count;
    }
    res
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;
    use burn::tensor::Distribution;

    fn boxes() -> Vec<Box4> {
        vec![
            [4.0, 4.0, 30.0, 20.0],
            [-10.0, -6.0, 12.0, 9.0],
            [40.0, 30.0, 52.0, 44.0],
            [100.0, 100.0, 120.0, 110.0],
            [8.0, 2.0, 9.0, 2.5],
            [5.0, 3.0, 28.0, 22.0],
        ]
    }

    fn flat(t: Tensor<4>) -> Vec<f32> {
        t.into_data().try_into_vec_as::<f32>().unwrap()
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max)
    }

    /// The row-gathering form of `boxes`, box by box with each box's grid.
    fn by_rows(x: &Tensor<4>, boxes: &[Box4], sampling: i32) -> Tensor<4> {
        let parts = boxes
            .iter()
            .map(|b| roi_align_rows(x.clone(), &[*b], 0.25, 7, grid_of(b, 0.25, 7, sampling)))
            .collect();
        Tensor::cat(parts, 0)
    }

    /// The training forms (the host operation on autodiff `flex`, row gathering elsewhere) and the
    /// host form (inference on `flex`) give the sampler's numbers, for boxes inside, across the
    /// border and wholly outside, with fixed and adaptive sampling; 37 channels, more than two of
    /// the host backward's channel blocks.
    #[test]
    fn training_and_host_forms_equal_the_sampler() {
        let cpu = Device::flex();
        cpu.seed(5);
        let x = Tensor::<4>::random([1, 37, 9, 12], Distribution::Normal(0.0, 1.0), &cpu);
        let ad = cpu.clone().autodiff();
        let xa = Tensor::<4>::from_data(x.to_data(), &ad);
        let boxes = boxes();
        for sampling in [2, -1] {
            // The sampler itself, box by box (each with its own grid).
            let want: Vec<f32> = boxes
                .iter()
                .flat_map(|b| {
                    let g = grid_of(b, 0.25, 7, sampling);
                    flat(roi_align_grid(x.clone(), &[*b], 0.25, 7, g))
                })
                .collect();
            for got in [
                roi_align(xa.clone(), &boxes, 0.25, 7, sampling),
                roi_align(x.clone(), &boxes, 0.25, 7, sampling),
                by_rows(&xa, &boxes, sampling),
            ] {
                let got = flat(got);
                let diff = max_diff(&want, &got);
                assert!(diff < 1e-5, "sampling {sampling}: {diff}");
                assert!(got.iter().any(|&v| v != 0.0));
            }
        }
    }

    /// The host training operation's gradient equals the row-gathering form's (Burn's own
    /// `select` and product backward), with boxes that overlap and boxes outside the map.
    #[test]
    fn host_training_gradient_equals_row_gathering() {
        let cpu = Device::flex();
        cpu.seed(6);
        let x = Tensor::<4>::random([1, 37, 9, 12], Distribution::Normal(0.0, 1.0), &cpu);
        let boxes = boxes();
        let ad = cpu.clone().autodiff();
        let r = Tensor::<4>::random([boxes.len(), 37, 7, 7], Distribution::Normal(0.0, 1.0), &ad);
        for sampling in [2, -1] {
            let grad = |rows: bool| {
                let xa = Tensor::<4>::from_data(x.to_data(), &ad).require_grad();
                let out = if rows {
                    by_rows(&xa, &boxes, sampling)
                } else {
                    roi_align(xa.clone(), &boxes, 0.25, 7, sampling)
                };
                let grads = (out * r.clone()).sum().backward();
                xa.grad(&grads)
                    .unwrap()
                    .into_data()
                    .try_into_vec_as::<f32>()
                    .unwrap()
            };
            let (host, rows) = (grad(false), grad(true));
            let diff = max_diff(&host, &rows);
            assert!(diff < 1e-5, "sampling {sampling}: {diff}");
            assert!(host.iter().filter(|&&v| v != 0.0).count() > host.len() / 4);
        }
    }
}

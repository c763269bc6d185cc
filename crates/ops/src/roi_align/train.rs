//! RoIAlign for training on `flex`, on the host, with its own backward.
//!
//! Written in tensor ops ([`super`]'s row-gathering form), a training step's RoIAlign
//! gathered every sample point's four corners as rows of the feature map (`select`: for the box
//! head of 2 x 128 RoIs, 7 x 7 bins of 2 x 2 samples, 200,000 rows of C channels), weighted them
//! with one product of a single row per bin (the slow path of the GEMM crate), and its backward
//! scattered the same rows back (`select_add`) into a zero map: about a tenth of the step in copies.
//! Here it is one backend-extension operation on `Autodiff<Flex>` (as [`crate::conv::train`]): the
//! forward pools each box from a channels-last copy of the map (as inference does), the backward
//! adds each sample's weighted output gradient into a channels-last gradient map, channel blocks
//! in parallel (no two threads write one value, so the sums come out in one order).

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::host::{flex_tensor as tensor, flex_values as values};

/// The sample points of every bin of `boxes` boxes pooled from one `[1, C, H, W]` map: each bin's
/// `k` corners (flat positions `y * W + x` and bilinear weights; a point outside the map has four
/// zero weights), bins of a box row-major, boxes in order; each bin's sum divided by `count`.
#[derive(Debug)]
pub struct Samples {
    pub boxes: usize,
    pub out: usize,
    pub k: usize,
    pub count: f32,
    pub index: Vec<u32>,
    pub weight: Vec<f32>,
}

impl Samples {
    fn check(&self, [n, _, h, w]: [usize; 4]) {
        let entries = self.boxes * self.out * self.out * self.k;
        assert_eq!(n, 1, "host RoIAlign: one image's map, not {n}");
        assert!(
            self.index.len() == entries && self.weight.len() == entries,
            "host RoIAlign: {} indices and {} weights for {entries} samples",
            self.index.len(),
            self.weight.len()
        );
        assert!(
            self.index.iter().all(|&i| (i as usize) < h * w),
            "host RoIAlign: a sample outside the {h} x {w} map"
        );
    }
}

#[backend_extension(Autodiff, Flex)]
pub trait HostRoiAlignBackend: burn::backend::Backend {
    /// RoIAlign of `features` (`[1, C, H, W]`) at `samples`: `[boxes, C, out, out]`.
    fn host_roi_align_train(
        features: FloatTensor<Self>,
        samples: Arc<Samples>,
    ) -> FloatTensor<Self>;
}

/// RoIAlign of `features` at `samples` on an autodiff `flex` device, differentiable in `features`.
pub fn roi_align(features: Tensor<4>, samples: Samples) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as HostRoiAlignBackend>::host_roi_align_train(
        features.into_dispatch(),
        Arc::new(samples),
    ))
}

/// `[c, hw]` planes as `[hw, c]` rows.
fn channels_last(planes: &[f32], c: usize, hw: usize) -> Vec<f32> {
    let mut rows = vec![0f32; hw * c];
    rows.par_chunks_mut(c.max(1) * 256)
        .enumerate()
        .for_each(|(block, dst)| {
            for (q, row) in dst.chunks_exact_mut(c).enumerate() {
                let pos = block * 256 + q;
                for (ch, v) in row.iter_mut().enumerate() {
                    *v = planes[ch * hw + pos];
                }
            }
        });
    rows
}

/// The pooled values `[boxes, c, out * out]` of the channels-last map `rows` (`[hw, c]`): boxes
/// in parallel, each bin's channels summed contiguously (torchvision's kernel with the channel loop
/// innermost), then written out strided. Inference on `flex` pools with it too.
pub(crate) fn pool(rows: &[f32], c: usize, s: &Samples) -> Vec<f32> {
    let bins = s.out * s.out;
    let mut pooled = vec![0f32; s.boxes * c * bins];
    if pooled.is_empty() {
        return pooled;
    }
    pooled
        .par_chunks_mut(c * bins)
        .enumerate()
        .for_each(|(r, dst)| {
            let mut acc = vec![0f32; c];
            for bin in 0..bins {
                let at = (r * bins + bin) * s.k;
                for (&i, &wt) in s.index[at..at + s.k].iter().zip(&s.weight[at..at + s.k]) {
                    if wt == 0.0 {
                        continue;
                    }
                    let i = i as usize;
                    for (a, v) in acc.iter_mut().zip(&rows[i * c..(i + 1) * c]) {
                        *a += wt * v;
                    }
                }
                for (ch, a) in acc.iter_mut().enumerate() {
                    dst[ch * bins + bin] = *a / s.count;
                    *a = 0.0;
                }
            }
        });
    pooled
}

/// Channels a task of the backward adds up (a cache line).
const BLOCK: usize = 16;

/// The gradient `[c, hw]` of the map given the pooled values' gradient `dy` (`[boxes, c, bins]`).
fn gradient(dy: &[f32], c: usize, hw: usize, s: &Samples) -> Vec<f32> {
    let bins = s.out * s.out;
    assert_eq!(
        dy.len(),
        s.boxes * c * bins,
        "host RoIAlign backward: output gradient"
    );
    // The gradient bin by bin with channels innermost, already divided by the count.
    let mut rows = vec![0f32; s.boxes * bins * c];
    rows.par_chunks_mut((bins * c).max(1))
        .zip(dy.par_chunks((c * bins).max(1)))
        .for_each(|(dst, src)| {
            for (ch, plane) in src.chunks_exact(bins).enumerate() {
                for (bin, &g) in plane.iter().enumerate() {
                    dst[bin * c + ch] = g / s.count;
                }
            }
        });
    // Per block of channels, its own channels-last gradient map.
    let blocks: Vec<Vec<f32>> = (0..c.div_ceil(BLOCK))
        .into_par_iter()
        .map(|b| {
            let (c0, width) = (b * BLOCK, BLOCK.min(c - b * BLOCK));
            let mut map = vec![0f32; hw * width];
            for (bin, g) in rows.chunks_exact(c).enumerate() {
                let g = &g[c0..c0 + width];
                let at = bin * s.k;
                for (&i, &wt) in s.index[at..at + s.k].iter().zip(&s.weight[at..at + s.k]) {
                    if wt == 0.0 {
                        continue;
                    }
                    let i = i as usize;
                    for (d, v) in map[i * width..(i + 1) * width].iter_mut().zip(g) {
                        *d += wt * v;
                    }
                }
            }
            map
        })
        .collect();
    let mut dx = vec![0f32; c * hw];
    dx.par_chunks_mut(hw.max(1))
        .enumerate()
        .for_each(|(ch, plane)| {
            let (map, j) = (&blocks[ch / BLOCK], ch % BLOCK);
            let width = BLOCK.min(c - ch / BLOCK * BLOCK);
            for (pos, v) in plane.iter_mut().enumerate() {
                *v = map[pos * width + j];
            }
        });
    dx
}

impl HostRoiAlignBackend for Flex {
    fn host_roi_align_train(features: FlexTensor, samples: Arc<Samples>) -> FlexTensor {
        let dims: [usize; 4] = features.shape().dims();
        samples.check(dims);
        let [_, c, h, w] = dims;
        let rows = channels_last(&values(&features), c, h * w);
        let out = pool(&rows, c, &samples);
        tensor(out, [samples.boxes, c, samples.out, samples.out])
    }
}

/// The backward of the pooling: the map's gradient.
#[derive(Debug)]
struct RoiAlignBackward;

impl Backward<Flex, 1> for RoiAlignBackward {
    /// The samples and the map's dimensions.
    type State = (Arc<Samples>, [usize; 4]);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dy = grads.consume::<Flex>(&ops.node);
        let (samples, dims) = ops.state;
        let [_, c, h, w] = dims;
        if let Some(node) = &ops.parents[0] {
            let dx = gradient(&values(&dy), c, h * w, &samples);
            grads.register::<Flex>(node.id, tensor(dx, dims));
        }
    }
}

impl<C: CheckpointStrategy> HostRoiAlignBackend for Autodiff<Flex, C> {
    fn host_roi_align_train(
        features: FloatTensor<Self>,
        samples: Arc<Samples>,
    ) -> FloatTensor<Self> {
        let dims: [usize; 4] = features.primitive().shape().dims();
        let out = <Flex as HostRoiAlignBackend>::host_roi_align_train(
            features.primitive().clone(),
            samples.clone(),
        );
        match RoiAlignBackward
            .prepare::<C>([features.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((samples, dims), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

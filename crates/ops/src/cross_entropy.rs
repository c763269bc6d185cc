//! An output layer and its softmax cross-entropy as one operation for training on `flex`, on the
//! host, with its own backward.
//!
//! Burn's autodiff keeps the logits, the log-probabilities of `log_softmax` and, for label
//! smoothing, their mean, each `[rows, vocabulary]`, and walks a gather, a mean and their
//! backwards over them. Here the output layer's logits are made once (one product), each row's
//! log-sum-exp is kept, and the backward turns the same buffer into the logits' gradient in place
//! (`softmax - target`) before the two products of the layer's gradients: one `[rows,
//! vocabulary]` buffer in all.
//!
//! The result is `[loss, nll]`: `loss` the mean over the kept rows of `(1 - eps) nll_i + eps
//! smooth_i` (label smoothing `eps`: `smooth_i` is the mean over the vocabulary of `-log p`), and
//! `nll` the sum of the kept rows' plain `-log p(target)`. Both are differentiable.

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, Flex, backend_extension};
use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::host::{flex_tensor as tensor, flex_values as values};
use crate::matmul::{Mat, matmul};
use crate::simd;

/// The targets of the rows: their word ids, which rows count (padding does not) and the label
/// smoothing.
#[derive(Clone, Debug)]
pub struct Targets {
    pub ids: Vec<u32>,
    pub keep: Vec<bool>,
    pub smoothing: f64,
}

impl Targets {
    /// The kept rows' count (at least 1, the loss's divisor).
    fn count(&self) -> usize {
        self.keep.iter().filter(|&&k| k).count().max(1)
    }
}

#[backend_extension(Autodiff, Flex)]
pub trait HostCrossEntropyBackend: burn::backend::Backend {
    /// `[loss, nll]` (see the module docs) of the logits `x w + bias` (`x` `[rows, d]`, `w` `[d,
    /// vocabulary]`, `bias` `[vocabulary]`).
    fn host_linear_cross_entropy(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        targets: Arc<Targets>,
    ) -> FloatTensor<Self>;
}

/// `[loss, nll]` of the output layer `x w + bias` against `targets` on `flex` (see the module
/// docs), differentiable in `x`, `w` and `bias` on an autodiff device.
pub fn linear_cross_entropy(
    x: Tensor<2>,
    w: Tensor<2>,
    bias: Tensor<1>,
    targets: Targets,
) -> Tensor<1> {
    Tensor::from_dispatch(
        <Dispatch as HostCrossEntropyBackend>::host_linear_cross_entropy(
            x.into_dispatch(),
            w.into_dispatch(),
            bias.into_dispatch(),
            Arc::new(targets),
        ),
    )
}

simd::multiversion!(
    /// The largest value of a row and its sum (in eight partial sums).
    fn max_and_sum(row: &[f32]) -> (f32, f32) => max_and_sum_body
);

#[inline(always)]
fn max_and_sum_body(row: &[f32]) -> (f32, f32) {
    let (mut max, mut acc) = ([f32::NEG_INFINITY; 8], [0f32; 8]);
    let mut chunks = row.chunks_exact(8);
    for c in &mut chunks {
        for k in 0..8 {
            max[k] = if c[k] > max[k] { c[k] } else { max[k] };
            acc[k] += c[k];
        }
    }
    let mut m = max.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut s: f32 = acc.iter().sum();
    for &v in chunks.remainder() {
        m = m.max(v);
        s += v;
    }
    (m, s)
}

simd::multiversion!(
    /// `sum_j exp(row_j - max)`.
    fn exp_sum(row: &[f32], max: f32) -> f32 => exp_sum_body
);

#[inline(always)]
fn exp_sum_body(row: &[f32], max: f32) -> f32 {
    // Eight partial sums, so the loop vectorises (and sums in the same order on every CPU).
    let mut acc = [0f32; 8];
    let mut chunks = row.chunks_exact(8);
    for c in &mut chunks {
        for k in 0..8 {
            acc[k] += simd::exp(c[k] - max);
        }
    }
    let tail: f32 = chunks.remainder().iter().map(|&v| simd::exp(v - max)).sum();
    acc.iter().sum::<f32>() + tail
}

simd::multiversion!(
    /// In place, the logits' gradient of a kept row: `scale exp(row_j - lse) - shift`.
    fn softmax_gradient(row: &mut [f32], lse: f32, scale: f32, shift: f32) => softmax_gradient_body
);

#[inline(always)]
fn softmax_gradient_body(row: &mut [f32], lse: f32, scale: f32, shift: f32) {
    for v in row.iter_mut() {
        *v = scale * simd::exp(*v - lse) - shift;
    }
}

/// What the backward keeps: the layer's input and weights, the logits and each row's
/// log-sum-exp.
#[derive(Clone, Debug)]
struct Saved {
    x: Vec<f32>,
    w: Vec<f32>,
    logits: Vec<f32>,
    lse: Vec<f32>,
}

/// The forward: `[loss, nll]` and the logits with their rows' log-sum-exp.
fn forward(
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    targets: &Targets,
) -> ([f32; 2], Vec<f32>, Vec<f32>) {
    let (rows, v) = (targets.ids.len(), bias.len());
    let d = x.len().checked_div(rows).unwrap_or(0);
    assert!(
        x.len() == rows * d && w.len() == d * v && targets.keep.len() == rows,
        "host cross-entropy: {} inputs, {} weights, {} keep flags for {rows} rows of vocabulary {v}",
        x.len(),
        w.len(),
        targets.keep.len()
    );
    if let Some(&bad) = targets.ids.iter().find(|&&t| t as usize >= v) {
        panic!("host cross-entropy: target {bad} outside the vocabulary of {v}");
    }
    let mut logits = vec![0f32; rows * v];
    for row in logits.chunks_exact_mut(v.max(1)) {
        row.copy_from_slice(bias);
    }
    matmul(
        &mut logits,
        v,
        Mat::rows(x, rows, d, d),
        Mat::rows(w, d, v, v),
        true,
        true,
    );
    let per_row: Vec<(f32, f64, f64)> = logits
        .par_chunks(v.max(1))
        .zip(targets.ids.par_iter())
        .map(|(row, &t)| {
            let (max, sum) = max_and_sum(row);
            let lse = max + exp_sum(row, max).ln();
            let nll = f64::from(lse - row[t as usize]);
            let mean = f64::from(sum) / v as f64;
            (lse, nll, f64::from(lse) - mean)
        })
        .collect();
    let eps = targets.smoothing;
    let (mut loss, mut nll) = (0f64, 0f64);
    for (&(_, n, smooth), _) in per_row.iter().zip(&targets.keep).filter(|(_, k)| **k) {
        loss += (1.0 - eps) * n + eps * smooth;
        nll += n;
    }
    loss /= targets.count() as f64;
    let lse = per_row.iter().map(|r| r.0).collect();
    ([loss as f32, nll as f32], logits, lse)
}

/// The gradients of `x` (`[rows, d]`), `w` (`[d, v]`) and `bias` given `g = [d loss, d nll]`.
fn backward(saved: Saved, targets: &Targets, g: [f32; 2], [d, v]: [usize; 2]) -> [Vec<f32>; 3] {
    let Saved {
        x,
        w,
        mut logits,
        lse,
    } = saved;
    let rows = targets.ids.len();
    let eps = targets.smoothing as f32;
    let a = g[0] / targets.count() as f32;
    // d l_ij = (a + c) p_ij - (a (1 - eps) + c) [j = t_i] - a eps / V on kept rows (c = g[1]).
    logits
        .par_chunks_mut(v.max(1))
        .enumerate()
        .for_each(|(i, row)| {
            if targets.keep[i] {
                softmax_gradient(row, lse[i], a + g[1], a * eps / v as f32);
                row[targets.ids[i] as usize] -= a * (1.0 - eps) + g[1];
            } else {
                row.fill(0.0);
            }
        });
    let dl = logits;
    let mut dx = vec![0f32; rows * d];
    matmul(
        &mut dx,
        d,
        Mat::rows(&dl, rows, v, v),
        Mat::transposed(&w, v, d, v),
        false,
        true,
    );
    let mut dw = vec![0f32; d * v];
    matmul(
        &mut dw,
        v,
        Mat::transposed(&x, d, rows, d),
        Mat::rows(&dl, rows, v, v),
        false,
        true,
    );
    // The bias: column sums, in blocks of columns on the threads (each summed in row order).
    let mut db = vec![0f32; v];
    db.par_chunks_mut(256).enumerate().for_each(|(block, dst)| {
        for row in dl.chunks_exact(v) {
            for (d, &g) in dst.iter_mut().zip(&row[block * 256..]) {
                *d += g;
            }
        }
    });
    [dx, dw, db]
}

impl HostCrossEntropyBackend for Flex {
    fn host_linear_cross_entropy(
        x: FlexTensor,
        w: FlexTensor,
        bias: FlexTensor,
        targets: Arc<Targets>,
    ) -> FlexTensor {
        let (out, _, _) = forward(&values(&x), &values(&w), &values(&bias), &targets);
        tensor(out.to_vec(), [2])
    }
}

/// The backward of the layer and its loss.
#[derive(Debug)]
struct CrossEntropyBackward;

impl Backward<Flex, 3> for CrossEntropyBackward {
    type State = (Arc<Targets>, Saved, [usize; 2]);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dy = grads.consume::<Flex>(&ops.node);
        let dy = values(&dy);
        let (targets, saved, [d, v]) = ops.state;
        let rows = targets.ids.len();
        let [dx, dw, db] = backward(saved, &targets, [dy[0], dy[1]], [d, v]);
        let [p_x, p_w, p_b] = &ops.parents;
        if let Some(node) = p_x {
            grads.register::<Flex>(node.id, tensor(dx, [rows, d]));
        }
        if let Some(node) = p_w {
            grads.register::<Flex>(node.id, tensor(dw, [d, v]));
        }
        if let Some(node) = p_b {
            grads.register::<Flex>(node.id, tensor(db, [v]));
        }
    }
}

impl<C: CheckpointStrategy> HostCrossEntropyBackend for Autodiff<Flex, C> {
    fn host_linear_cross_entropy(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        targets: Arc<Targets>,
    ) -> FloatTensor<Self> {
        let prep = CrossEntropyBackward
            .prepare::<C>([x.node(), w.node(), bias.node()])
            .compute_bound()
            .stateful();
        let (xv, wv, bv) = (
            values(x.primitive()),
            values(w.primitive()),
            values(bias.primitive()),
        );
        let (out, logits, lse) = forward(&xv, &wv, &bv, &targets);
        let out = tensor(out.to_vec(), [2]);
        match prep {
            OpsKind::Tracked(prep) => {
                let (d, v) = (wv.len() / bv.len().max(1), bv.len());
                let saved = Saved {
                    x: xv.into_owned(),
                    w: wv.into_owned(),
                    logits,
                    lse,
                };
                prep.finish((targets, saved, [d, v]), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation::log_softmax;
    use burn::tensor::{Device, Distribution, Int, TensorData};

    use crate::host::to_vec;

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// `[loss, nll]` and the gradients of `x`, `w` and `bias` (through `2 loss + 0.5 nll`, so
    /// both outputs' gradients count) equal Burn's `log_softmax`, `gather` and mean on autodiff
    /// `flex`, with padded rows, with and without label smoothing; the forward alone on `flex`
    /// gives the same values.
    #[test]
    fn host_loss_and_its_gradients_equal_burns_tensor_form() {
        let cpu = Device::flex();
        cpu.seed(9);
        let ad = cpu.clone().autodiff();
        let (rows, d, v) = (7, 5, 37);
        let x = Tensor::<2>::random([rows, d], Distribution::Normal(0.0, 1.0), &cpu).into_data();
        let w = Tensor::<2>::random([d, v], Distribution::Normal(0.0, 0.7), &cpu).into_data();
        let bias = Tensor::<1>::random([v], Distribution::Normal(0.0, 0.3), &cpu).into_data();
        let ids: Vec<u32> = (0..rows as u32).map(|i| (i * 11 + 3) % v as u32).collect();
        let keep: Vec<bool> = (0..rows).map(|i| i % 3 != 2).collect();
        for eps in [0.0, 0.1] {
            let targets = Targets {
                ids: ids.clone(),
                keep: keep.clone(),
                smoothing: eps,
            };
            let run = |ours: bool| {
                let x_t = Tensor::<2>::from_data(x.clone(), &ad).require_grad();
                let w_t = Tensor::<2>::from_data(w.clone(), &ad).require_grad();
                let b_t = Tensor::<1>::from_data(bias.clone(), &ad).require_grad();
                let out = if ours {
                    linear_cross_entropy(x_t.clone(), w_t.clone(), b_t.clone(), targets.clone())
                } else {
                    let logits = x_t.clone().matmul(w_t.clone()) + b_t.clone().unsqueeze();
                    let logp = log_softmax(logits, 1);
                    let t: Vec<i64> = ids.iter().map(|&t| i64::from(t)).collect();
                    let t = Tensor::<2, Int>::from_data(TensorData::new(t, [rows, 1]), &ad);
                    let m: Vec<f32> = keep.iter().map(|&k| f32::from(u8::from(k))).collect();
                    let m = Tensor::<1>::from_data(TensorData::new(m, [rows]), &ad);
                    let nll = (logp.clone().gather(1, t).reshape([rows]).neg() * m.clone()).sum();
                    let smooth = (logp.mean_dim(1).reshape([rows]).neg() * m).sum();
                    let n = targets.count() as f64;
                    let loss = nll.clone().mul_scalar((1.0 - eps) / n) + smooth.mul_scalar(eps / n);
                    Tensor::cat(vec![loss, nll], 0)
                };
                let weight = Tensor::<1>::from_data(TensorData::new(vec![2.0f32, 0.5], [2]), &ad);
                let grads = (out.clone() * weight).sum().backward();
                [
                    to_vec(out),
                    to_vec(x_t.grad(&grads).expect("d x")),
                    to_vec(w_t.grad(&grads).expect("d w")),
                    to_vec(b_t.grad(&grads).expect("d bias")),
                ]
            };
            let (ours, theirs) = (run(true), run(false));
            for (k, what) in ["loss, nll", "d x", "d w", "d bias"].iter().enumerate() {
                let diff = max_diff(&ours[k], &theirs[k]);
                assert!(diff < 2e-5, "{what}, smoothing {eps}: {diff}");
                assert!(ours[k].iter().any(|&g| g != 0.0), "{what}: all zero");
            }
            // A padded row has no gradient.
            assert!(ours[1][2 * d..3 * d].iter().all(|&g| g == 0.0));
            let plain = linear_cross_entropy(
                Tensor::from_data(x.clone(), &cpu),
                Tensor::from_data(w.clone(), &cpu),
                Tensor::from_data(bias.clone(), &cpu),
                targets,
            );
            assert_eq!(to_vec(plain), ours[0], "flex forward, smoothing {eps}");
        }
    }
}

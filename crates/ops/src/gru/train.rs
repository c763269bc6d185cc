//! A GRU's pass over a whole sequence for training on `flex`, on the host, with its own backward
//! (back-propagation through time).
//!
//! Burn's autodiff records a GRU step as a dozen tensor operations (the hidden product, slices,
//! sigmoid, tanh, the products and sums of the gates, the padding mask), each with its own
//! backward, and a sequence as thirty such steps: at the shapes of the instruction model that is
//! half of a training step. Here the pass is one backend-extension operation on `Autodiff<Flex>`
//! (as [`crate::conv::train`]). Its input is the input projection of every step (`x W_ih + b_ih`,
//! one product the caller makes, whose gradient Burn takes); per step the forward makes one hidden
//! product and the vectorised gates ([`super::gates`]' equations), keeping each row's `r`, `z`, `n`
//! and `W_hn h + b_hn`; the backward walks the steps back with one product per step for the state's
//! gradient, and makes the hidden weights' gradient as one product over all steps at the end.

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

/// The shape of a pass: `batch` rows of `steps` steps of a GRU of `hidden` units.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub batch: usize,
    pub steps: usize,
    pub hidden: usize,
    /// `keep[i * steps + t]`: step `t` of row `i` is a real token; on a padded one the state stays
    /// as it was (so the last output is each row's state at its last token). Empty: every step.
    pub keep: Vec<bool>,
    /// Walk the steps from the last to the first (the outputs stay in step order).
    pub reverse: bool,
}

impl Sequence {
    fn kept(&self, row: usize, t: usize) -> bool {
        self.keep.is_empty() || self.keep[row * self.steps + t]
    }

    /// The steps in the order they are walked.
    fn order(&self) -> Vec<usize> {
        if self.reverse {
            (0..self.steps).rev().collect()
        } else {
            (0..self.steps).collect()
        }
    }

    fn check(&self, gi: usize, w_hh: usize, b_hh: usize, h0: usize) {
        let (b, s, h) = (self.batch, self.steps, self.hidden);
        assert!(
            gi == b * s * 3 * h && w_hh == h * 3 * h && b_hh == 3 * h && h0 == b * h,
            "host GRU: {gi}, {w_hh}, {b_hh} and {h0} values for batch {b}, {s} steps, hidden {h}"
        );
        assert!(
            self.keep.is_empty() || self.keep.len() == b * s,
            "host GRU: {} keep flags for batch {b} of {s} steps",
            self.keep.len()
        );
    }
}

#[backend_extension(Autodiff, Flex)]
pub trait HostGruBackend: burn::backend::Backend {
    /// The states `[batch, steps, hidden]` of a GRU pass from the input projections `gi` (`[batch,
    /// steps, 3 hidden]`, gates r, z, n), the hidden weights `w_hh` (`[hidden, 3 hidden]`) and
    /// bias `b_hh` (`[3 hidden]`) and the initial state `h0` (`[batch, hidden]`).
    fn host_gru_sequence(
        gi: FloatTensor<Self>,
        w_hh: FloatTensor<Self>,
        b_hh: FloatTensor<Self>,
        h0: FloatTensor<Self>,
        seq: Arc<Sequence>,
    ) -> FloatTensor<Self>;
}

/// A GRU's pass over a sequence on `flex` (see the module docs): the states `[batch, steps,
/// hidden]`, differentiable in all four inputs on an autodiff device.
pub fn gru_sequence(
    gi: Tensor<3>,
    w_hh: Tensor<2>,
    b_hh: Tensor<1>,
    h0: Tensor<2>,
    seq: Sequence,
) -> Tensor<3> {
    Tensor::from_dispatch(<Dispatch as HostGruBackend>::host_gru_sequence(
        gi.into_dispatch(),
        w_hh.into_dispatch(),
        b_hh.into_dispatch(),
        h0.into_dispatch(),
        Arc::new(seq),
    ))
}

simd::multiversion!(
    /// One row's step (as [`super::gates`]) that also keeps `r`, `z`, `n` and `gh_n` in `saved`
    /// (`[4 hd]`, in that order) for the backward.
    fn gates_keeping(gi: &[f32], gh: &[f32], h: &mut [f32], saved: &mut [f32]) => gates_keeping_body
);

#[inline(always)]
fn gates_keeping_body(gi: &[f32], gh: &[f32], h: &mut [f32], saved: &mut [f32]) {
    let hd = h.len();
    let (gi_r, rest) = gi[..3 * hd].split_at(hd);
    let (gi_z, gi_n) = rest.split_at(hd);
    let (gh_r, rest) = gh[..3 * hd].split_at(hd);
    let (gh_z, gh_n) = rest.split_at(hd);
    let (sr, rest) = saved[..4 * hd].split_at_mut(hd);
    let (sz, rest) = rest.split_at_mut(hd);
    let (sn, sg) = rest.split_at_mut(hd);
    for j in 0..hd {
        let r = 1.0 / (1.0 + simd::exp(-(gi_r[j] + gh_r[j])));
        let z = 1.0 / (1.0 + simd::exp(-(gi_z[j] + gh_z[j])));
        let n = 1.0 - 2.0 / (simd::exp(2.0 * (gi_n[j] + r * gh_n[j])) + 1.0);
        h[j] = n + z * (h[j] - n);
        sr[j] = r;
        sz[j] = z;
        sn[j] = n;
        sg[j] = gh_n[j];
    }
}

simd::multiversion!(
    /// One row's step backward: from the gradient `g` of its new state, the state before it `hp`
    /// and `saved` ([`gates_keeping`]), the gradients of the input projection `dgi` and of the
    /// hidden projection `dgh` (`[3 hd]` each) and the state's gradient through `z` alone, `dh`.
    fn gates_backward(
        saved: &[f32],
        hp: &[f32],
        g: &[f32],
        dgi: &mut [f32],
        dgh: &mut [f32],
        dh: &mut [f32],
    ) => gates_backward_body
);

#[inline(always)]
fn gates_backward_body(
    saved: &[f32],
    hp: &[f32],
    g: &[f32],
    dgi: &mut [f32],
    dgh: &mut [f32],
    dh: &mut [f32],
) {
    let hd = dh.len();
    let (sr, rest) = saved[..4 * hd].split_at(hd);
    let (sz, rest) = rest.split_at(hd);
    let (sn, sg) = rest.split_at(hd);
    let (di_r, rest) = dgi[..3 * hd].split_at_mut(hd);
    let (di_z, di_n) = rest.split_at_mut(hd);
    let (dh_r, rest) = dgh[..3 * hd].split_at_mut(hd);
    let (dh_z, dh_n) = rest.split_at_mut(hd);
    let (hp, g) = (&hp[..hd], &g[..hd]);
    for j in 0..hd {
        let (r, z, n) = (sr[j], sz[j], sn[j]);
        // h' = n + z (h - n): through n, through z, and straight to h.
        let dn = g[j] * (1.0 - z);
        let dz = g[j] * (hp[j] - n);
        // n = tanh(a_n), a_n = gi_n + r gh_n; r, z = sigmoid(a).
        let da_n = dn * (1.0 - n * n);
        let da_r = da_n * sg[j] * r * (1.0 - r);
        let da_z = dz * z * (1.0 - z);
        di_r[j] = da_r;
        di_z[j] = da_z;
        di_n[j] = da_n;
        dh_r[j] = da_r;
        dh_z[j] = da_z;
        dh_n[j] = da_n * r;
        dh[j] = g[j] * z;
    }
}

/// What the backward keeps of a forward pass: the hidden weights, and per step (in step order,
/// `[steps, batch, ..]`) the state before it and the gates.
#[derive(Clone, Debug)]
struct Saved {
    w_hh: Vec<f32>,
    before: Vec<f32>,
    gates: Vec<f32>,
}

/// The forward pass: the states `[batch, steps, hidden]` and, when `keep_saved`, what the
/// backward needs.
fn forward(
    seq: &Sequence,
    gi: &[f32],
    w_hh: &[f32],
    b_hh: &[f32],
    h0: &[f32],
    keep_saved: bool,
) -> (Vec<f32>, Option<Saved>) {
    seq.check(gi.len(), w_hh.len(), b_hh.len(), h0.len());
    let (b, s, h) = (seq.batch, seq.steps, seq.hidden);
    let mut out = vec![0f32; b * s * h];
    let mut state = h0.to_vec();
    let (mut before, mut gates) = if keep_saved {
        (vec![0f32; s * b * h], vec![0f32; s * b * 4 * h])
    } else {
        (Vec::new(), vec![0f32; b * 4 * h])
    };
    let mut gh = vec![0f32; b * 3 * h];
    for t in seq.order() {
        if keep_saved {
            before[t * b * h..][..b * h].copy_from_slice(&state);
        }
        // gh = state W_hh + b_hh.
        for row in gh.chunks_exact_mut(3 * h) {
            row.copy_from_slice(b_hh);
        }
        matmul(
            &mut gh,
            3 * h,
            Mat::rows(&state, b, h, h),
            Mat::rows(w_hh, h, 3 * h, 3 * h),
            true,
            true,
        );
        let saved = if keep_saved {
            &mut gates[t * b * 4 * h..][..b * 4 * h]
        } else {
            &mut gates[..]
        };
        state
            .par_chunks_mut(h)
            .zip(saved.par_chunks_mut(4 * h))
            .enumerate()
            .filter(|(i, _)| seq.kept(*i, t))
            .for_each(|(i, (row, saved))| {
                let gi_row = &gi[(i * s + t) * 3 * h..][..3 * h];
                gates_keeping(gi_row, &gh[i * 3 * h..][..3 * h], row, saved)
            });
        for (i, row) in state.chunks_exact(h).enumerate() {
            out[(i * s + t) * h..][..h].copy_from_slice(row);
        }
    }
    let saved = keep_saved.then(|| Saved {
        w_hh: w_hh.to_vec(),
        before,
        gates,
    });
    (out, saved)
}

/// The gradients of a pass's four inputs (in [`HostGruBackend::host_gru_sequence`]'s order) given
/// its states' gradient `dy` (`[batch, steps, hidden]`).
fn backward(seq: &Sequence, saved: &Saved, dy: &[f32]) -> [Vec<f32>; 4] {
    let (b, s, h) = (seq.batch, seq.steps, seq.hidden);
    assert_eq!(dy.len(), b * s * h, "host GRU backward: output gradient");
    let mut dgi = vec![0f32; b * s * 3 * h];
    // The hidden projection's gradient, `[steps, batch, 3 hidden]` (zero on padded steps).
    let mut dgh = vec![0f32; s * b * 3 * h];
    let mut dh = vec![0f32; b * h];
    let mut g = vec![0f32; b * h];
    for t in seq.order().into_iter().rev() {
        for (i, gr) in g.chunks_exact_mut(h).enumerate() {
            let dyr = &dy[(i * s + t) * h..][..h];
            for ((g, &d), &c) in gr.iter_mut().zip(dyr).zip(&dh[i * h..][..h]) {
                *g = d + c;
            }
        }
        let dgh_t = &mut dgh[t * b * 3 * h..][..b * 3 * h];
        let gates = &saved.gates[t * b * 4 * h..][..b * 4 * h];
        let before = &saved.before[t * b * h..][..b * h];
        // Row i's slice of `dgi` is step t of row i: hand each row its own.
        let dgi_rows: Vec<&mut [f32]> = dgi
            .chunks_exact_mut(s * 3 * h)
            .map(|row| &mut row[t * 3 * h..][..3 * h])
            .collect();
        dh.par_chunks_mut(h)
            .zip(dgh_t.par_chunks_mut(3 * h))
            .zip(dgi_rows)
            .enumerate()
            .for_each(|(i, ((dh, dgh), dgi))| {
                let gr = &g[i * h..][..h];
                if seq.kept(i, t) {
                    let sv = &gates[i * 4 * h..][..4 * h];
                    gates_backward(sv, &before[i * h..][..h], gr, dgi, dgh, dh);
                } else {
                    dh.copy_from_slice(gr);
                }
            });
        // dh += dgh_t W_hh^T.
        matmul(
            &mut dh,
            h,
            Mat::rows(dgh_t, b, 3 * h, 3 * h),
            Mat::transposed(&saved.w_hh, 3 * h, h, 3 * h),
            true,
            true,
        );
    }
    // dW_hh = sum over steps of before_t^T dgh_t: one product over all steps' rows.
    let mut dw = vec![0f32; h * 3 * h];
    matmul(
        &mut dw,
        3 * h,
        Mat::transposed(&saved.before, h, s * b, h),
        Mat::rows(&dgh, s * b, 3 * h, 3 * h),
        false,
        true,
    );
    let mut db = vec![0f32; 3 * h];
    for row in dgh.chunks_exact(3 * h) {
        for (d, &v) in db.iter_mut().zip(row) {
            *d += v;
        }
    }
    [dgi, dw, db, dh]
}

fn dims(seq: &Sequence) -> [usize; 3] {
    [seq.batch, seq.steps, seq.hidden]
}

impl HostGruBackend for Flex {
    fn host_gru_sequence(
        gi: FlexTensor,
        w_hh: FlexTensor,
        b_hh: FlexTensor,
        h0: FlexTensor,
        seq: Arc<Sequence>,
    ) -> FlexTensor {
        let (gi, w, bias, h0) = (values(&gi), values(&w_hh), values(&b_hh), values(&h0));
        tensor(forward(&seq, &gi, &w, &bias, &h0, false).0, dims(&seq))
    }
}

/// The backward of the pass: the gradients of the input projections, the hidden weights and
/// bias, and the initial state.
#[derive(Debug)]
struct GruBackward;

impl Backward<Flex, 4> for GruBackward {
    type State = (Arc<Sequence>, Saved);

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dy = grads.consume::<Flex>(&ops.node);
        let (seq, saved) = ops.state;
        let [dgi, dw, db, dh0] = backward(&seq, &saved, &values(&dy));
        let (b, s, h) = (seq.batch, seq.steps, seq.hidden);
        let [p_gi, p_w, p_b, p_h0] = &ops.parents;
        if let Some(node) = p_gi {
            grads.register::<Flex>(node.id, tensor(dgi, [b, s, 3 * h]));
        }
        if let Some(node) = p_w {
            grads.register::<Flex>(node.id, tensor(dw, [h, 3 * h]));
        }
        if let Some(node) = p_b {
            grads.register::<Flex>(node.id, tensor(db, [3 * h]));
        }
        if let Some(node) = p_h0 {
            grads.register::<Flex>(node.id, tensor(dh0, [b, h]));
        }
    }
}

impl<C: CheckpointStrategy> HostGruBackend for Autodiff<Flex, C> {
    fn host_gru_sequence(
        gi: FloatTensor<Self>,
        w_hh: FloatTensor<Self>,
        b_hh: FloatTensor<Self>,
        h0: FloatTensor<Self>,
        seq: Arc<Sequence>,
    ) -> FloatTensor<Self> {
        let prep = GruBackward
            .prepare::<C>([gi.node(), w_hh.node(), b_hh.node(), h0.node()])
            .compute_bound()
            .stateful();
        let (gv, wv, bv, hv) = (
            values(gi.primitive()),
            values(w_hh.primitive()),
            values(b_hh.primitive()),
            values(h0.primitive()),
        );
        match prep {
            OpsKind::Tracked(prep) => {
                let (out, saved) = forward(&seq, &gv, &wv, &bv, &hv, true);
                let saved = saved.expect("the forward keeps what the backward needs");
                let out = tensor(out, dims(&seq));
                prep.finish((seq, saved), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(tensor(
                forward(&seq, &gv, &wv, &bv, &hv, false).0,
                dims(&seq),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation::sigmoid;
    use burn::tensor::{Device, Distribution, TensorData};

    use crate::host::to_vec;

    /// The same pass as Burn tensor operations (the equations of [`super::super::gates`], the
    /// padding as `h + m (h' - h)`), whose gradients Burn's autodiff takes.
    fn reference(
        gi: Tensor<3>,
        w_hh: Tensor<2>,
        b_hh: Tensor<1>,
        h0: Tensor<2>,
        seq: &Sequence,
    ) -> Tensor<3> {
        let (b, s, h) = (seq.batch, seq.steps, seq.hidden);
        let device = gi.device();
        let mut state = h0;
        let mut outs = vec![None; s];
        for t in seq.order() {
            let x = gi
                .clone()
                .slice([0..b, t..t + 1, 0..3 * h])
                .reshape([b, 3 * h]);
            let gh = state.clone().matmul(w_hh.clone()) + b_hh.clone().unsqueeze();
            let r = sigmoid(x.clone().slice([0..b, 0..h]) + gh.clone().slice([0..b, 0..h]));
            let z = sigmoid(x.clone().slice([0..b, h..2 * h]) + gh.clone().slice([0..b, h..2 * h]));
            let n = (x.slice([0..b, 2 * h..3 * h]) + r * gh.slice([0..b, 2 * h..3 * h])).tanh();
            let next = n.clone() + z * (state.clone() - n);
            let m: Vec<f32> = (0..b)
                .map(|i| f32::from(u8::from(seq.kept(i, t))))
                .collect();
            let m = Tensor::<2>::from_data(TensorData::new(m, [b, 1]), &device);
            state = state.clone() + m * (next - state);
            outs[t] = Some(state.clone());
        }
        Tensor::stack(outs.into_iter().flatten().collect(), 1)
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    /// The host pass's states and the gradients of all four inputs equal Burn's tensor form's, in
    /// both directions, with padded steps (rows of different lengths) and without, on autodiff
    /// `flex`; the forward alone on `flex` gives the same states.
    #[test]
    fn host_pass_and_its_gradients_equal_burns_tensor_form() {
        let cpu = Device::flex();
        cpu.seed(5);
        let ad = cpu.clone().autodiff();
        let (b, s, h) = (4, 6, 9);
        let lengths = [6, 3, 1, 5];
        let random = |dims: Vec<usize>, std: f64| {
            Tensor::<1>::random(
                [dims.iter().product::<usize>()],
                Distribution::Normal(0.0, std),
                &cpu,
            )
            .into_data()
        };
        let gi = random(vec![b, s, 3 * h], 1.0);
        let w = random(vec![h, 3 * h], 0.4);
        let bias = random(vec![3 * h], 0.3);
        let h0 = random(vec![b, h], 0.5);
        let dy = random(vec![b, s, h], 1.0);
        for (reverse, padded) in [(false, true), (true, true), (false, false), (true, false)] {
            let keep = if padded {
                (0..b * s).map(|k| k % s < lengths[k / s]).collect()
            } else {
                Vec::new()
            };
            let seq = Sequence {
                batch: b,
                steps: s,
                hidden: h,
                keep,
                reverse,
            };
            let run = |ours: bool| {
                let gi_t: Tensor<3> = Tensor::<1>::from_data(gi.clone(), &ad)
                    .reshape([b, s, 3 * h])
                    .require_grad();
                let w_t: Tensor<2> = Tensor::<1>::from_data(w.clone(), &ad)
                    .reshape([h, 3 * h])
                    .require_grad();
                let b_t = Tensor::<1>::from_data(bias.clone(), &ad).require_grad();
                let h0_t: Tensor<2> = Tensor::<1>::from_data(h0.clone(), &ad)
                    .reshape([b, h])
                    .require_grad();
                let y = if ours {
                    gru_sequence(
                        gi_t.clone(),
                        w_t.clone(),
                        b_t.clone(),
                        h0_t.clone(),
                        seq.clone(),
                    )
                } else {
                    reference(gi_t.clone(), w_t.clone(), b_t.clone(), h0_t.clone(), &seq)
                };
                let weight: Tensor<3> = Tensor::<1>::from_data(dy.clone(), &ad).reshape([b, s, h]);
                let grads = (y.clone() * weight).sum().backward();
                let g = |x: Option<Tensor<1>>| to_vec(x.expect("a gradient"));
                [
                    to_vec(y),
                    g(gi_t.grad(&grads).map(|x| x.reshape([b * s * 3 * h]))),
                    g(w_t.grad(&grads).map(|x| x.reshape([h * 3 * h]))),
                    g(b_t.grad(&grads)),
                    g(h0_t.grad(&grads).map(|x| x.reshape([b * h]))),
                ]
            };
            let (ours, theirs) = (run(true), run(false));
            let case = format!("reverse {reverse}, padded {padded}");
            for (k, what) in ["states", "d gi", "d w_hh", "d b_hh", "d h0"]
                .iter()
                .enumerate()
            {
                let d = max_diff(&ours[k], &theirs[k]);
                assert!(d < 2e-5, "{what}, {case}: {d}");
                assert!(
                    ours[k].iter().any(|&v| v != 0.0),
                    "{what}, {case}: all zero"
                );
            }
            // The forward alone, on flex.
            let plain = |d: &TensorData| Tensor::<1>::from_data(d.clone(), &cpu);
            let y = gru_sequence(
                plain(&gi).reshape([b, s, 3 * h]),
                plain(&w).reshape([h, 3 * h]),
                plain(&bias),
                plain(&h0).reshape([b, h]),
                seq.clone(),
            );
            assert!(
                max_diff(&to_vec(y), &ours[0]) == 0.0,
                "flex forward, {case}"
            );
        }
    }
}

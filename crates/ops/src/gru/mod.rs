//! A GRU's step on the host (PyTorch's `nn.GRU` gate order r, z, n), for greedy decoding on
//! `flex`: the input projections of many steps as one product, the hidden projection of a batch
//! as another, and the gates vectorised (the exponentials of [`crate::simd::exp`], compiled for
//! AVX2 + FMA where the CPU has them) and split over the threads. For training, [`train`] is a
//! whole sequence's pass as one backend operation on `Autodiff<Flex>` with its own backward.

use rayon::prelude::*;

pub mod train;

use crate::matmul::product;
use crate::simd;

simd::multiversion!(
    /// `h = n + z (h - n)` for one row: `r, z = sigmoid(gi + gh)` (first `2 hd` columns), `n =
    /// tanh(gi_n + r gh_n)`, with `sigmoid(x) = 1 / (1 + e^-x)` and `tanh(x) = 1 - 2 / (e^2x + 1)`.
    fn gates(gi: &[f32], gh: &[f32], h: &mut [f32]) => gates_body
);

#[inline(always)]
fn gates_body(gi: &[f32], gh: &[f32], h: &mut [f32]) {
    let hd = h.len();
    let (gi_r, rest) = gi.split_at(hd);
    let (gi_z, gi_n) = rest.split_at(hd);
    let (gh_r, rest) = gh.split_at(hd);
    let (gh_z, gh_n) = rest.split_at(hd);
    for j in 0..hd {
        let r = 1.0 / (1.0 + simd::exp(-(gi_r[j] + gh_r[j])));
        let z = 1.0 / (1.0 + simd::exp(-(gi_z[j] + gh_z[j])));
        let n = 1.0 - 2.0 / (simd::exp(2.0 * (gi_n[j] + r * gh_n[j])) + 1.0);
        h[j] = n + z * (h[j] - n);
    }
}

/// A GRU's weights on the host, row-major: `w_ih` `[e, 3h]`, `w_hh` `[h, 3h]` (inputs times
/// weights, Burn's `Linear` layout), biases `[3h]`.
#[derive(Clone, Debug)]
pub struct HostGru {
    pub hidden: usize,
    pub w_ih: Vec<f32>,
    pub b_ih: Vec<f32>,
    pub w_hh: Vec<f32>,
    pub b_hh: Vec<f32>,
}

impl HostGru {
    /// The input projections `x W_ih + b_ih` of `rows` inputs of `e` values: `[rows, 3h]`.
    pub fn project(&self, x: &[f32], rows: usize, e: usize) -> Vec<f32> {
        product(x, (rows, e), &self.w_ih, 3 * self.hidden, Some(&self.b_ih))
    }

    /// One step of every row of `state` (`[b, h]`) from its projected input (row `i` of `gi` at
    /// `gi[i * gi_rs..]`); rows whose `keep` is false stay as they are (padding).
    pub fn step(&self, gi: &[f32], gi_rs: usize, state: &mut [f32], keep: Option<&[bool]>) {
        let (h, b) = (self.hidden, state.len() / self.hidden);
        let gh = product(state, (b, h), &self.w_hh, 3 * h, Some(&self.b_hh));
        state
            .par_chunks_mut(h)
            .enumerate()
            .filter(|(i, _)| keep.is_none_or(|k| k[*i]))
            .for_each(|(i, row)| gates(&gi[i * gi_rs..][..3 * h], &gh[i * 3 * h..][..3 * h], row));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{GruConfig, Initializer};
    use burn::tensor::{Device, Distribution, Tensor};

    use crate::host::to_vec;

    /// Steps of the host GRU equal Burn's `nn::Gru` (the same gate equations, PyTorch's
    /// `n = tanh(W_in x + b_in + r (W_hn h + b_hn))`), over a sequence of a batch of three.
    #[test]
    fn host_steps_equal_burns_gru() {
        let dev = Device::flex();
        dev.seed(4);
        let (b, s, e, h) = (3, 5, 6, 7);
        let gru = GruConfig::new(e, h, true)
            .with_initializer(Initializer::Normal {
                mean: 0.0,
                std: 0.5,
            })
            .init(&dev);
        let x = Tensor::<3>::random([b, s, e], Distribution::Normal(0.0, 1.0), &dev);
        let reference = to_vec(gru.forward(x.clone(), None));
        // Burn keeps one controller per gate, each weight [in, h] and bias [h]: for each of
        // W_ih, b_ih, W_hh, b_hh, interleave the three gates' rows as [in, 3h] in the order r z n.
        let gates = [&gru.reset_gate, &gru.update_gate, &gru.new_gate];
        let cat = |rows: usize, pick: &dyn Fn(&burn::nn::GateController) -> Vec<f32>| {
            let parts: Vec<Vec<f32>> = gates.iter().map(|g| pick(g)).collect();
            let mut out = Vec::with_capacity(rows * 3 * h);
            for r in 0..rows {
                for p in &parts {
                    out.extend_from_slice(&p[r * h..(r + 1) * h]);
                }
            }
            out
        };
        let bias = |l: &burn::nn::Linear| to_vec(l.bias.as_ref().unwrap().val());
        let host = HostGru {
            hidden: h,
            w_ih: cat(e, &|g| to_vec(g.input_transform.weight.val())),
            b_ih: cat(1, &|g| bias(&g.input_transform)),
            w_hh: cat(h, &|g| to_vec(g.hidden_transform.weight.val())),
            b_hh: cat(1, &|g| bias(&g.hidden_transform)),
        };
        let xs = to_vec(x);
        let mut state = vec![0f32; b * h];
        for t in 0..s {
            let step: Vec<f32> = (0..b)
                .flat_map(|i| xs[(i * s + t) * e..][..e].to_vec())
                .collect();
            let gi = host.project(&step, b, e);
            host.step(&gi, 3 * h, &mut state, None);
            for i in 0..b {
                for j in 0..h {
                    let (ours, theirs) = (state[i * h + j], reference[(i * s + t) * h + j]);
                    assert!(
                        (ours - theirs).abs() < 1e-5,
                        "step {t} row {i} unit {j}: {ours} vs {theirs}"
                    );
                }
            }
        }
        // A row that is not kept stays as it was.
        let before = state.clone();
        let gi = host.project(&vec![1.0; b * e], b, e);
        host.step(&gi, 3 * h, &mut state, Some(&[true, false, true]));
        assert_eq!(state[h..2 * h], before[h..2 * h]);
        assert_ne!(state[..h], before[..h]);
    }
}

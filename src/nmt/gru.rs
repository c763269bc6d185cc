//! A single-layer GRU with PyTorch's formula and parameter layout (`nn.GRU`, gates stacked r, z, n),
//! built for speed on Burn: the input projections of all three gates and all steps are one matrix
//! product, the hidden one is one per step, and padded steps are masked so one pass serves a padded
//! batch in either direction (what PyTorch's packed sequences give). On `flex` the pass is one host
//! operation with its own backward.
//!
//! Burn's own `nn::Gru` computes the same function with six products per step, a `slice_assign` into
//! the output per step, and no final state for padded batches; [`Gru::to_burn`] converts ours into it
//! (a test checks that both agree), so weights move freely between the two and PyTorch.

use burn::module::{Module, Param};
use burn::nn::Initializer;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};

use wayfinder_ops::gru::train::{Sequence, gru_sequence};

use crate::error::{Error, Result};

/// `r = σ(W_ir x + b_ir + W_hr h + b_hr)`, `z = σ(W_iz x + b_iz + W_hz h + b_hz)`,
/// `n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))`, `h' = (1 - z) ⊙ n + z ⊙ h`.
#[derive(Module, Debug)]
pub struct Gru {
    /// `[d_input, 3 d_hidden]`: PyTorch's `weight_ih_l0` transposed.
    pub weight_ih: Param<Tensor<2>>,
    /// `[d_hidden, 3 d_hidden]`: PyTorch's `weight_hh_l0` transposed.
    pub weight_hh: Param<Tensor<2>>,
    pub bias_ih: Param<Tensor<1>>,
    pub bias_hh: Param<Tensor<1>>,
    pub d_hidden: usize,
}

/// PyTorch `nn.GRU` parameters in its layout (`[3H, in]`, `[3H, H]`, `[3H]`, `[3H]`), row-major.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct TorchGruWeights {
    pub weight_ih: Vec<f32>,
    pub weight_hh: Vec<f32>,
    pub bias_ih: Vec<f32>,
    pub bias_hh: Vec<f32>,
}

impl Gru {
    /// A GRU initialised as PyTorch does: every parameter uniform in `±1/sqrt(d_hidden)`.
    pub fn new(d_input: usize, d_hidden: usize, device: &Device) -> Self {
        let k = 1.0 / (d_hidden as f64).sqrt();
        let init = Initializer::Uniform { min: -k, max: k };
        Self {
            weight_ih: init.init([d_input, 3 * d_hidden], device),
            weight_hh: init.init([d_hidden, 3 * d_hidden], device),
            bias_ih: init.init([3 * d_hidden], device),
            bias_hh: init.init([3 * d_hidden], device),
            d_hidden,
        }
    }

    pub fn d_input(&self) -> usize {
        self.weight_ih.dims()[0]
    }

    /// Loads PyTorch `nn.GRU` weights (`weight_ih_l0` etc.), checking every shape; `what` names the
    /// layer in errors.
    pub fn from_torch(
        w: &TorchGruWeights,
        d_input: usize,
        d_hidden: usize,
        what: &str,
        device: &Device,
    ) -> Result<Self> {
        let h3 = 3 * d_hidden;
        for (name, got, want) in [
            ("weight_ih", w.weight_ih.len(), h3 * d_input),
            ("weight_hh", w.weight_hh.len(), h3 * d_hidden),
            ("bias_ih", w.bias_ih.len(), h3),
            ("bias_hh", w.bias_hh.len(), h3),
        ] {
            if got != want {
                return Err(Error::Invalid(format!(
                    "{what}.{name}: {got} values, expected {want} for input {d_input}, hidden {d_hidden}"
                )));
            }
        }
        let matrix = |v: &[f32], rows: usize, cols: usize| {
            Tensor::<2>::from_data(TensorData::new(v.to_vec(), [rows, cols]), device).transpose()
        };
        let vector = |v: &[f32]| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [h3]), device);
        Ok(Self {
            weight_ih: Param::from_tensor(matrix(&w.weight_ih, h3, d_input)),
            weight_hh: Param::from_tensor(matrix(&w.weight_hh, h3, d_hidden)),
            bias_ih: Param::from_tensor(vector(&w.bias_ih)),
            bias_hh: Param::from_tensor(vector(&w.bias_hh)),
            d_hidden,
        })
    }

    /// The input part of the gates for one step: `x W_ih + b_ih`, `[batch, 3H]`.
    pub fn project_input(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.weight_ih.val()) + self.bias_ih.val().unsqueeze()
    }

    /// One step from the projected input `gi` (`[batch, 3H]`) and the state `h` (`[batch, H]`).
    pub fn step(&self, gi: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let hd = self.d_hidden;
        let [b, _] = gi.dims();
        let gh = h.clone().matmul(self.weight_hh.val()) + self.bias_hh.val().unsqueeze();
        let rz = sigmoid(gi.clone().slice([0..b, 0..2 * hd]) + gh.clone().slice([0..b, 0..2 * hd]));
        let r = rz.clone().slice([0..b, 0..hd]);
        let z = rz.slice([0..b, hd..2 * hd]);
        let n = (gi.slice([0..b, 2 * hd..3 * hd]) + r * gh.slice([0..b, 2 * hd..3 * hd])).tanh();
        // (1 - z) n + z h = n + z (h - n)
        n.clone() + z * (h - n)
    }

    /// Runs over the steps of `x` (`[batch, steps, d_input]`), forwards or `reverse`d, from `h0`
    /// (zeros by default). `keep` (`[batch * steps]`, row-major: step `t` of row `i` at `i * steps
    /// + t`; true for a real token) keeps the state unchanged on padded steps, so the final state is
    /// each sequence's state at its last real token and a reverse pass starts at each sequence's own
    /// end. Returns the states `[batch, steps, hidden]` in input order and the final state.
    ///
    /// The input projections of all steps are one product. On `flex` the pass itself is one host
    /// operation with its own backward ([`wayfinder_ops::gru::train`]); elsewhere it is Burn tensor
    /// operations step by step ([`Self::tensor_pass`]); both give the same numbers.
    pub fn forward(
        &self,
        x: Tensor<3>,
        keep: Option<&[bool]>,
        h0: Option<Tensor<2>>,
        reverse: bool,
    ) -> (Tensor<3>, Tensor<2>) {
        let [b, s, e] = x.dims();
        let hd = self.d_hidden;
        let device = self.weight_hh.device();
        let h0 = h0.unwrap_or_else(|| Tensor::zeros([b, hd], &device));
        if s == 0 {
            return (Tensor::zeros([b, 0, hd], &device), h0);
        }
        let gi = self
            .project_input(x.reshape([b * s, e]))
            .reshape([b, s, 3 * hd]);
        let states = if wayfinder_ops::dispatch::is_host(&device) {
            let seq = Sequence {
                batch: b,
                steps: s,
                hidden: hd,
                keep: keep.map(<[bool]>::to_vec).unwrap_or_default(),
                reverse,
            };
            gru_sequence(gi, self.weight_hh.val(), self.bias_hh.val(), h0, seq)
        } else {
            self.tensor_pass(gi, keep, h0, reverse)
        };
        let last = if reverse { 0 } else { s - 1 };
        let final_state = states
            .clone()
            .slice([0..b, last..last + 1, 0..hd])
            .reshape([b, hd]);
        (states, final_state)
    }

    /// [`Self::forward`]'s pass from the projected inputs `gi` (`[batch, steps, 3H]`) as Burn
    /// tensor operations, one [`Self::step`] per step, padded steps masked as `h + m (h' - h)`.
    pub fn tensor_pass(
        &self,
        gi: Tensor<3>,
        keep: Option<&[bool]>,
        h0: Tensor<2>,
        reverse: bool,
    ) -> Tensor<3> {
        let [b, s, g] = gi.dims();
        let device = gi.device();
        let mut h = h0;
        let mut outputs: Vec<Option<Tensor<2>>> = vec![None; s];
        let order: Vec<usize> = if reverse {
            (0..s).rev().collect()
        } else {
            (0..s).collect()
        };
        for t in order {
            let x = gi.clone().slice([0..b, t..t + 1, 0..g]).reshape([b, g]);
            let next = self.step(x, h.clone());
            h = match keep {
                Some(k) => {
                    let m: Vec<f32> = (0..b).map(|i| f32::from(u8::from(k[i * s + t]))).collect();
                    let m = Tensor::<2>::from_data(TensorData::new(m, [b, 1]), &device);
                    h.clone() + m * (next - h)
                }
                None => next,
            };
            outputs[t] = Some(h.clone());
        }
        Tensor::stack(outputs.into_iter().flatten().collect(), 1)
    }

    /// The same GRU as Burn's `nn::Gru` (gate Linears stored `[in, out]`, `reset_after`).
    pub fn to_burn(&self) -> burn::nn::gru::Gru {
        use burn::nn::gru::GruConfig;
        let hd = self.d_hidden;
        let d_in = self.d_input();
        let device = self.weight_ih.device();
        let mut gru = GruConfig::new(d_in, hd, true)
            .with_reset_after(true)
            .init(&device);
        let cols = |t: Tensor<2>, g: usize| {
            let rows = t.dims()[0];
            Param::from_tensor(t.slice([0..rows, g * hd..(g + 1) * hd]))
        };
        let part = |t: Tensor<1>, g: usize| Some(Param::from_tensor(t.narrow(0, g * hd, hd)));
        for (g, gate) in [
            (0, &mut gru.reset_gate),
            (1, &mut gru.update_gate),
            (2, &mut gru.new_gate),
        ] {
            gate.input_transform.weight = cols(self.weight_ih.val(), g);
            gate.input_transform.bias = part(self.bias_ih.val(), g);
            gate.hidden_transform.weight = cols(self.weight_hh.val(), g);
            gate.hidden_transform.bias = part(self.bias_hh.val(), g);
        }
        gru
    }
}

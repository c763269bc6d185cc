//! Adam's update on the host: one pass over a parameter, its gradient and both moments.
//!
//! Burn's `Adam` updates a parameter as nine tensor operations (the two moments' products and
//! sums, the gradient's square, the square root, the bias corrections, the quotient, the step),
//! each reading and writing whole tensors: at the instruction model's seven million parameters that
//! is a tenth of a training step. [`HostAdam`] makes the same update in one vectorised pass on
//! `flex`, in place where the buffers are not shared, with the same operations in the same order
//! (so the same numbers), and hands every other device to Burn's `Adam`. Its state is Burn's
//! [`AdamState`], so checkpoints of either load into the other.

use burn::optim::{
    Adam, AdamConfig, AdamState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer,
    grad_clipping::GradientClippingConfig,
};
use burn::tensor::{DType, Device, Tensor, TensorData};
use rayon::prelude::*;

use crate::dispatch;

/// The scalars of one Adam update at step `time` (counted from 1), as Burn's `Adam` rounds them.
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    pub lr: f32,
    pub beta_1: f32,
    pub beta_2: f32,
    /// `sqrt(1 - beta_2^time) / (1 - beta_1^time)`.
    pub factor: f32,
    /// `epsilon * sqrt(1 - beta_2^time)`.
    pub epsilon: f32,
}

impl AdamStep {
    pub fn new(lr: LearningRate, beta_1: f32, beta_2: f32, epsilon: f32, time: usize) -> Self {
        let time = time as i32;
        let correction_2 = (1.0 - beta_2.powi(time)).sqrt();
        Self {
            lr: lr as f32,
            beta_1,
            beta_2,
            factor: correction_2 / (1.0 - beta_1.powi(time)),
            epsilon: epsilon * correction_2,
        }
    }
}

/// One Adam update in place: `m = beta_1 m + (1 - beta_1) g`, `v = beta_2 v + (1 - beta_2) g^2`,
/// `p -= lr (factor m) / (sqrt(v) + epsilon)` (the moments start at zero).
///
/// # Panics
/// Unless the four buffers have one length.
pub fn adam_update(param: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32], s: AdamStep) {
    let n = param.len();
    assert!(
        grad.len() == n && m.len() == n && v.len() == n,
        "host Adam: a parameter of {n} values with {}, {} and {} values of gradient and moments",
        grad.len(),
        m.len(),
        v.len()
    );
    const CHUNK: usize = 1 << 14;
    param
        .par_chunks_mut(CHUNK)
        .zip(grad.par_chunks(CHUNK))
        .zip(m.par_chunks_mut(CHUNK))
        .zip(v.par_chunks_mut(CHUNK))
        .for_each(|(((p, g), m), v)| update_chunk(p, g, m, v, s));
}

fn update_chunk(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], s: AdamStep) {
    let (f1, f2) = (1.0 - s.beta_1, 1.0 - s.beta_2);
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = *m * s.beta_1 + g * f1;
        *v = *v * s.beta_2 + (g * g) * f2;
        *p -= ((*m * s.factor) / (v.sqrt() + s.epsilon)) * s.lr;
    }
}

/// Adam as Burn's `AdamConfig` builds it (no AMSGrad, no weight decay), updating on the host on
/// `flex` ([`adam_update`]) and through Burn's `Adam` elsewhere and inside
/// [`dispatch::with_tensor_ops`].
#[derive(Clone)]
pub struct HostAdam {
    tensor: Adam,
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
}

impl HostAdam {
    pub fn new(beta_1: f32, beta_2: f32, epsilon: f32) -> Self {
        let tensor = AdamConfig::new()
            .with_beta_1(beta_1)
            .with_beta_2(beta_2)
            .with_epsilon(epsilon)
            .build();
        Self {
            tensor,
            beta_1,
            beta_2,
            epsilon,
        }
    }

    /// The module optimiser, with gradient clipping as `AdamConfig::init` adds it.
    pub fn init(self, clipping: Option<GradientClippingConfig>) -> ModuleOptimizer {
        let optim = ModuleOptimizer::from(self);
        match clipping {
            Some(c) => optim.with_grad_clipping(c.init()),
            None => optim,
        }
    }
}

impl Optimizer for HostAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let device = tensor.device();
        let f32s = [&tensor, &grad]
            .into_iter()
            .chain(
                state
                    .iter()
                    .flat_map(|s| [&s.momentum.moment_1, &s.momentum.moment_2]),
            )
            .all(|t| t.dtype() == DType::F32);
        let amsgrad = state
            .as_ref()
            .is_some_and(|s| s.momentum.max_moment_2.is_some());
        if !dispatch::is_host(&device) || !f32s || amsgrad {
            return self.tensor.step(lr, tensor, grad, state);
        }
        let dims = tensor.dims();
        let (time, m, v) = match state {
            Some(s) => {
                let AdaptiveMomentumState {
                    time,
                    moment_1,
                    moment_2,
                    ..
                } = s.momentum;
                (time, moment_1.into_data(), moment_2.into_data())
            }
            None => (
                0,
                TensorData::zeros::<f32, _>(dims),
                TensorData::zeros::<f32, _>(dims),
            ),
        };
        // Moved out of the tensors where their buffers are not shared (`flex` copies otherwise).
        let (mut p, g, mut m, mut v) = (tensor.into_data(), grad.into_data(), m, v);
        let time = time + 1;
        let s = AdamStep::new(lr, self.beta_1, self.beta_2, self.epsilon, time);
        // The dtypes were checked above, so the slices are f32.
        let slice = "host Adam: f32 values";
        adam_update(
            p.as_mut_slice::<f32>().expect(slice),
            g.as_slice::<f32>().expect(slice),
            m.as_mut_slice::<f32>().expect(slice),
            v.as_mut_slice::<f32>().expect(slice),
            s,
        );
        let back = |d: TensorData| Tensor::<D>::from_data(d, &device);
        let momentum = AdaptiveMomentumState::new(time, back(m), back(v));
        (back(p), Some(AdamState::new(momentum)))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device) -> Self::State<D> {
        AdamState::new(state.momentum.to_device(device))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::GradientsParams;
    use burn::tensor::Distribution;

    fn grads(model: &Linear, x: &Tensor<2>, scale: f32) -> GradientsParams {
        let loss = model.forward(x.clone()).mul_scalar(scale).tanh().sum();
        GradientsParams::from_grads(loss.backward(), model)
    }

    fn values(model: &Linear) -> Vec<f32> {
        let mut out = crate::host::to_vec(model.weight.val());
        out.extend(crate::host::to_vec(model.bias.as_ref().unwrap().val()));
        out
    }

    /// Three steps (the first from no state, the last with a learning rate of its own) of the host
    /// update and of Burn's `Adam`, with and without clipping, give the same parameters; a state
    /// saved by either optimiser resumes in the other.
    #[test]
    fn matches_burn_adam_and_shares_its_state() {
        let device = Device::flex().autodiff();
        device.seed(7);
        for clip in [None, Some(0.05)] {
            let clipping = || clip.map(GradientClippingConfig::Norm);
            let mut burn_cfg = AdamConfig::new()
                .with_beta_1(0.85)
                .with_beta_2(0.99)
                .with_epsilon(1e-7);
            if let Some(c) = clip {
                burn_cfg = burn_cfg.with_grad_clipping(Some(GradientClippingConfig::Norm(c)));
            }
            let mut reference = burn_cfg.init();
            let mut host = HostAdam::new(0.85, 0.99, 1e-7).init(clipping());
            let start: Linear = LinearConfig::new(40, 30).init(&device);
            let (mut a, mut b) = (start.clone(), start.clone());
            for (step, lr) in [1e-2, 1e-2, 3e-3].into_iter().enumerate() {
                let x = Tensor::<2>::random([8, 40], Distribution::Normal(0.0, 1.0), &device);
                let scale = 1.0 + step as f32;
                let (ga, gb) = (grads(&a, &x, scale), grads(&b, &x, scale));
                a = reference.step(lr, a, ga);
                b = host.step(lr, b, gb);
                let (va, vb) = (values(&a), values(&b));
                let worst = va
                    .iter()
                    .zip(&vb)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0.0f32, f32::max);
                assert!(
                    worst <= 1e-7,
                    "clip {clip:?}, step {step}: differs by {worst}"
                );
            }
            assert_ne!(values(&a), values(&start));

            // Each optimiser's state resumes in the other.
            let x = Tensor::<2>::random([8, 40], Distribution::Normal(0.0, 1.0), &device);
            let from_host = burn_cfg.init().load_record(host.to_record());
            let from_burn = HostAdam::new(0.85, 0.99, 1e-7)
                .init(clipping())
                .load_record(reference.to_record());
            let (mut burn_resumed, mut host_resumed) = (from_host, from_burn);
            let c = burn_resumed.step(1e-2, a.clone(), grads(&a, &x, 1.0));
            let d = host_resumed.step(1e-2, b.clone(), grads(&b, &x, 1.0));
            let e = reference.step(1e-2, a.clone(), grads(&a, &x, 1.0));
            for (name, other) in [("Burn from host state", &c), ("host from Burn state", &d)] {
                let worst = values(&e)
                    .iter()
                    .zip(&values(other))
                    .map(|(p, q)| (p - q).abs())
                    .fold(0.0f32, f32::max);
                assert!(worst <= 1e-7, "{name}: differs by {worst}");
            }
        }
    }

    /// The update by hand for one value over two steps.
    #[test]
    fn two_steps_by_hand() {
        let (b1, b2, eps, lr) = (0.9f32, 0.999f32, 1e-8f32, 0.1);
        let (mut p, mut m, mut v) = ([1.0f32], [0.0f32], [0.0f32]);
        adam_update(
            &mut p,
            &[0.5],
            &mut m,
            &mut v,
            AdamStep::new(lr, b1, b2, eps, 1),
        );
        // Step 1: the bias-corrected moments are g and g^2, so the step is lr * g / |g| = 0.1.
        assert!((p[0] - 0.9).abs() < 1e-6, "{}", p[0]);
        adam_update(
            &mut p,
            &[-0.5],
            &mut m,
            &mut v,
            AdamStep::new(lr, b1, b2, eps, 2),
        );
        // Step 2: m = 0.9 * 0.05 - 0.05 = -0.005, corrected by 1 - 0.9^2 to -0.005 / 0.19;
        // v = 0.999 * 0.00025 + 0.001 * 0.25, corrected by 1 - 0.999^2 to 0.25; so the step is
        // 0.1 * (-0.005 / 0.19) / 0.5.
        let want = 0.9 + 0.1 * (0.005 / 0.19) / 0.5;
        assert!((p[0] - want).abs() < 1e-6, "{} against {want}", p[0]);
    }
}

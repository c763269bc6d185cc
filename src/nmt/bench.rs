//! Timing of one training step and of greedy decoding on synthetic batches of a fixed shape (the
//! shape of `scripts/reference/bench_nmt_torch.py`, so the two can be run side by side).

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wayfinder_ops::adam::HostAdam;

use super::model::{ModelConfig, Padded, Seq2Seq};
use crate::error::Result;
use crate::stats::median;

/// The benchmark's shape.
#[derive(Clone, Debug)]
pub struct BenchShape {
    pub batch: usize,
    pub source_len: usize,
    pub target_len: usize,
    pub vocab: usize,
}

/// Medians (seconds) of a training step (forward, backward, Adam) and of greedy decoding a batch;
/// on `flex` also of the training step as Burn's tensor operations (the path before the host GRU
/// pass and fused loss), timed interleaved with it.
#[derive(Clone, Debug)]
pub struct BenchTimes {
    pub train_step: f64,
    /// The optimiser's update inside the training step ([`HostAdam`] on `flex`).
    pub optimiser: f64,
    pub train_step_tensor_ops: Option<f64>,
    pub greedy: f64,
}

/// Random token batches of `shape` (ids from 3, so no special token inside).
pub fn random_batch(shape: &BenchShape, seed: u64) -> (Padded, Padded) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut seqs = |len: usize, eos: bool| {
        Padded::new(
            (0..shape.batch)
                .map(|_| {
                    let mut s: Vec<usize> = (0..len - usize::from(eos))
                        .map(|_| rng.random_range(3..shape.vocab))
                        .collect();
                    if eos {
                        s.push(super::vocab::EOS);
                    }
                    s
                })
                .collect(),
        )
    };
    let source = seqs(shape.source_len, false);
    let target = seqs(shape.target_len, true);
    (source, target)
}

/// Waits for the device to finish `model`'s pending work (by reading one of its parameters), so
/// a clock stopped after it times that work.
fn wait(model: &Seq2Seq) {
    let _ = model.output.bias.as_ref().map(|b| b.val().into_data());
}

/// Times `repeat` greedy decodes of the model as initialised, then `repeat` training steps (after
/// one warm-up each); on `flex` each training step is followed by one of a second model stepped
/// with Burn's tensor operations ([`wayfinder_ops::dispatch::with_tensor_ops`]).
pub fn run(
    config: &ModelConfig,
    shape: &BenchShape,
    repeat: usize,
    device: &Device,
) -> Result<BenchTimes> {
    let train_device = device.clone().autodiff();
    train_device.seed(0);
    let mut model = config.init(shape.vocab, &train_device)?;
    let (source, target) = random_batch(shape, 1);
    // Greedy decoding of the model as initialised, so every row runs to the length limit: after
    // training steps on these targets (which all end with `<EOS>`) a model may end every row
    // early, after a number of steps that differs from one implementation to another.
    let fresh = model.valid();
    let mut decodes = Vec::new();
    for i in 0..=repeat {
        let t = Instant::now();
        let out = fresh.greedy(&source, shape.target_len);
        std::hint::black_box(out);
        if i > 0 {
            decodes.push(t.elapsed().as_secs_f64());
        }
    }
    drop(fresh);
    let both = wayfinder_ops::dispatch::is_host_training(&train_device);
    let mut tensor_model = if both { Some(model.clone()) } else { None };
    let mut optim = HostAdam::new(0.9, 0.999, 1e-8).init(None);
    let mut tensor_optim = AdamConfig::new().with_epsilon(1e-8).init();
    let (mut steps, mut updates, mut tensor_steps) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..=repeat {
        let t = Instant::now();
        let (loss, _, _) = model.loss(&source, &target, 0.0);
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        wait(&model);
        let u = Instant::now();
        model = optim.step(1e-3, model, grads);
        wait(&model);
        if i > 0 {
            steps.push(t.elapsed().as_secs_f64());
            updates.push(u.elapsed().as_secs_f64());
        }
        if let Some(m) = tensor_model.take() {
            let t = Instant::now();
            let m = wayfinder_ops::dispatch::with_tensor_ops(|| {
                let (loss, _, _) = m.loss(&source, &target, 0.0);
                let grads = GradientsParams::from_grads(loss.backward(), &m);
                tensor_optim.step(1e-3, m, grads)
            });
            wait(&m);
            if i > 0 {
                tensor_steps.push(t.elapsed().as_secs_f64());
            }
            tensor_model = Some(m);
        }
    }
    Ok(BenchTimes {
        train_step: median(&steps),
        optimiser: median(&updates),
        train_step_tensor_ops: both.then(|| median(&tensor_steps)),
        greedy: median(&decodes),
    })
}

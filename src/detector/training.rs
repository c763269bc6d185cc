//! Mask R-CNN's training loop (`train-detector`): SGD with momentum 0.9 and weight decay 1e-4 (the
//! thesis's setting, Figure FA1.2), linear warm-up, a step schedule, gradient clipping, checkpoints
//! every N steps with resume in a [`RunDir`], a clear stop on a NaN or infinite loss,
//! `metrics.csv` and a PNG of the loss curves. And `eval-detector`: COCO box and mask AP of a model
//! on a COCO set.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{GradientsParams, SgdConfig};
use burn::tensor::Device;
use burn::tensor::{Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::augment::{self, AugmentConfig, Draw};
use super::backbone::BatchNorm2d;
use super::data::{self, Entry};
use super::losses::Sampling;
use super::{MaskRcnn, MaskRcnnConfig};
use crate::coco::{Rle, Segmentation};
use crate::coco_eval::{DetectionResult, IouType, Summary, evaluate};
use crate::error::{Error, Result};
use crate::parallel::{self, Ranks};
use crate::plot::{Chart, Panel};
use crate::progress::Progress;
use crate::run_dir::{self, MetricsRow, RunDir};

/// How the detector trains (`configs/detector_*.json`: `{"model": ..., "train": ...}`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorTrainConfig {
    pub batch_size: usize,
    pub steps: usize,
    pub lr: f64,
    pub momentum: f64,
    pub weight_decay: f64,
    pub warmup_steps: usize,
    pub warmup_factor: f64,
    /// Steps at which the learning rate is multiplied by `gamma`.
    pub milestones: Vec<usize>,
    pub gamma: f64,
    #[serde(default)]
    pub grad_clip: Option<f32>,
    pub hflip_prob: f64,
    /// Photometric, scale and crop augmentation (none when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<AugmentConfig>,
    /// Repeat-factor sampling (LVIS): an image whose rarest class is in a share `f` of the images
    /// is seen `max(1, sqrt(repeat_threshold / f))` times an epoch (the fraction by a seeded draw).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub repeat_threshold: Option<f64>,
    /// The learning rate after warm-up: `steps` (drops by `gamma` at the milestones) or `cosine`
    /// (half a cosine from `lr` to 0 over the steps after warm-up).
    #[serde(default)]
    pub schedule: Schedule,
    pub checkpoint_every: usize,
    pub log_every: usize,
    pub seed: u64,
}

/// A model and its training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorRunConfig {
    pub model: MaskRcnnConfig,
    pub train: DetectorTrainConfig,
}

/// The learning-rate schedule after warm-up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    #[default]
    Steps,
    Cosine,
}

impl DetectorTrainConfig {
    /// The learning rate at `step` (0-based): linear warm-up from `warmup_factor`, then the steps
    /// or the cosine.
    pub fn lr_at(&self, step: usize) -> f64 {
        let warm = if step < self.warmup_steps {
            let a = step as f64 / self.warmup_steps as f64;
            self.warmup_factor * (1.0 - a) + a
        } else {
            1.0
        };
        let after = match self.schedule {
            Schedule::Steps => {
                let decays = self.milestones.iter().filter(|&&m| step >= m).count();
                self.gamma.powi(decays as i32)
            }
            Schedule::Cosine => {
                let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
                let t = (step.saturating_sub(self.warmup_steps) as f64 / span).min(1.0);
                0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        };
        self.lr * warm * after
    }

    /// The settings' consistency, as a message for the configuration's error.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.batch_size == 0 || self.checkpoint_every == 0 || self.log_every == 0 {
            return Err(
                "train: batch_size, checkpoint_every and log_every must be positive".into(),
            );
        }
        if self.schedule == Schedule::Cosine && !self.milestones.is_empty() {
            return Err("train: milestones belong to the `steps` schedule, not `cosine`".into());
        }
        if self
            .repeat_threshold
            .is_some_and(|t| !(t > 0.0 && t <= 1.0))
        {
            return Err("train: repeat_threshold must be in (0, 1]".into());
        }
        self.augment.as_ref().map_or(Ok(()), AugmentConfig::check)
    }
}

/// Each image's repeat factor under repeat-factor sampling with threshold `t` (LVIS, Gupta et al.
/// 2019): `max over its classes c of max(1, sqrt(t / f_c))`, `f_c` the share of images holding
/// class c.
pub fn repeat_factors(entries: &[Entry], t: f64) -> Vec<f64> {
    let mut holding: std::collections::HashMap<usize, usize> = Default::default();
    for e in entries {
        let mut classes: Vec<usize> = e.objects.iter().map(|o| o.1).collect();
        classes.sort_unstable();
        classes.dedup();
        for c in classes {
            *holding.entry(c).or_default() += 1;
        }
    }
    let n = entries.len() as f64;
    entries
        .iter()
        .map(|e| {
            e.objects
                .iter()
                .map(|o| (t / (holding[&o.1] as f64 / n)).sqrt().max(1.0))
                .fold(1.0, f64::max)
        })
        .collect()
}

/// The images of epoch `epoch` in order: every image once (or, with `repeats`, `floor(r)` times
/// and once more with probability `r - floor(r)`), shuffled by (seed, epoch).
pub fn epoch_order(n: usize, repeats: Option<&[f64]>, seed: u64, epoch: usize) -> Vec<usize> {
    let key = seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9);
    let mut order: Vec<usize> = match repeats {
        None => (0..n).collect(),
        Some(r) => {
            let mut draw = ChaCha8Rng::seed_from_u64(crate::nmt::model::mix64(key));
            (0..n)
                .flat_map(|i| {
                    let whole = r[i].floor();
                    let extra = usize::from(draw.random::<f64>() < r[i] - whole);
                    std::iter::repeat_n(i, whole as usize + extra)
                })
                .collect()
        }
    };
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(key));
    order
}

/// Steps' batches over epochs of varying length (repeat-factor sampling): the epoch holding a
/// step, found by walking the epochs from the first.
struct Epochs<'a> {
    n: usize,
    repeats: Option<&'a [f64]>,
    seed: u64,
    batch: usize,
    epoch: usize,
    first_step: usize,
    order: Vec<usize>,
}

impl<'a> Epochs<'a> {
    fn new(n: usize, repeats: Option<&'a [f64]>, seed: u64, batch: usize) -> Self {
        Self {
            n,
            repeats,
            seed,
            batch,
            epoch: 0,
            first_step: 0,
            order: epoch_order(n, repeats, seed, 0),
        }
    }

    /// The images of `step`'s batch (steps asked in increasing order).
    fn batch(&mut self, step: usize) -> &[usize] {
        while step >= self.first_step + self.order.len().div_ceil(self.batch).max(1) {
            self.first_step += self.order.len().div_ceil(self.batch).max(1);
            self.epoch += 1;
            self.order = epoch_order(self.n, self.repeats, self.seed, self.epoch);
        }
        let k = step - self.first_step;
        let end = ((k + 1) * self.batch).min(self.order.len());
        &self.order[(k * self.batch).min(end)..end]
    }
}

/// The trainable part: the stages below `trainable_layers` (counted from layer4) are frozen, as
/// torchvision's `resnet_fpn_backbone(trainable_layers=...)`; frozen batch norm never trains.
pub fn freeze_layers(mut m: MaskRcnn, trainable: usize) -> MaskRcnn {
    let b = &mut m.backbone.body;
    if trainable < 5 {
        b.conv1 = b.conv1.clone().no_grad();
    }
    let freeze = |layer: &mut Vec<super::backbone::Bottleneck>| {
        *layer = layer.drain(..).map(|blk| blk.no_grad()).collect();
    };
    if trainable < 4 {
        freeze(&mut b.layer1);
    }
    if trainable < 3 {
        freeze(&mut b.layer2);
    }
    if trainable < 2 {
        freeze(&mut b.layer3);
    }
    if trainable < 1 {
        freeze(&mut b.layer4);
    }
    m
}

/// One row of `metrics.csv`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepMetrics {
    pub step: usize,
    pub lr: f64,
    pub total: f64,
    pub objectness: f64,
    pub rpn_box_reg: f64,
    pub classifier: f64,
    pub box_reg: f64,
    pub mask: f64,
    pub seconds: f64,
}

impl MetricsRow for StepMetrics {
    const HEADER: &'static str =
        "step,lr,total,objectness,rpn_box_reg,classifier,box_reg,mask,seconds";

    fn csv(&self) -> String {
        format!(
            "{},{:.6},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.1}",
            self.step,
            self.lr,
            self.total,
            self.objectness,
            self.rpn_box_reg,
            self.classifier,
            self.box_reg,
            self.mask,
            self.seconds
        )
    }

    fn chart(rows: &[Self]) -> Chart {
        let x = run_dir::column(rows, |r| r.step as f64);
        let s = |f: fn(&Self) -> f64| run_dir::column(rows, f);
        Chart {
            title: "DETECTOR TRAINING".into(),
            x_label: "STEP".into(),
            panels: vec![
                Panel {
                    y_label: "TOTAL LOSS".into(),
                    series: vec![("TOTAL".into(), x.clone(), s(|r| r.total))],
                },
                Panel {
                    y_label: "LOSS TERMS".into(),
                    series: vec![
                        ("RPN OBJ".into(), x.clone(), s(|r| r.objectness)),
                        ("CLASS".into(), x.clone(), s(|r| r.classifier)),
                        ("BOX".into(), x.clone(), s(|r| r.box_reg + r.rpn_box_reg)),
                        ("MASK".into(), x, s(|r| r.mask)),
                    ],
                },
            ],
        }
    }
}

/// What a checkpoint's `state.json` holds: besides the rows, the sums of the log window still open
/// at the checkpoint and the training seconds so far, so that a resumed run logs what the run left
/// alone would have.
#[derive(Serialize, Deserialize)]
struct RunState {
    step: usize,
    metrics: Vec<StepMetrics>,
    #[serde(default)]
    window: [f64; 6],
    #[serde(default)]
    window_steps: usize,
    #[serde(default)]
    seconds: f64,
}

/// Loads our own checkpoint (`.bpk`) into a model of `cfg`.
pub fn load_bpk(cfg: &MaskRcnnConfig, path: &Path, device: &Device) -> Result<MaskRcnn> {
    let mut m = cfg.init(device);
    run_dir::load_weights(&mut m, path, "detector weights")?;
    Ok(m)
}

/// Where the training reads and writes.
pub struct DetectorPaths {
    pub config: PathBuf,
    pub coco: PathBuf,
    pub images: PathBuf,
    pub out: PathBuf,
}

/// Trains (or resumes) a detector; returns the logged metrics. Reports a bar over the steps, the
/// data's warnings and a resume as `info`, and a line per logged step as `detail`.
///
/// Over several MPI `ranks` the run is data-parallel: rank r takes its part of each batch's images
/// ([`Ranks::part`]), each image's loss over the whole batch's size as in one process, and one
/// all-reduce sums the gradients and loss terms; every image's flip and samples come from its own
/// generator, seeded by (seed, step, place in the batch), and batch norm's running statistics are
/// combined as if the images had passed in order ([`merge_running_stats`]), so each rank takes
/// the step of one process. The root writes the run folder.
pub fn train(
    paths: &DetectorPaths,
    device: &Device,
    resume: bool,
    stop_after: Option<usize>,
    progress: &dyn Progress,
    ranks: &Ranks,
) -> Result<Vec<StepMetrics>> {
    let run_config: DetectorRunConfig = crate::io::read_json(&paths.config)?;
    run_config
        .model
        .check()
        .map_err(|e| Error::format(&paths.config, e.to_string()))?;
    let (cfg, t) = (&run_config.model, &run_config.train);
    t.check().map_err(|e| Error::format(&paths.config, e))?;
    // The root writes the folder; the other ranks only read it.
    let run = RunDir::for_rank(&paths.out, 6, ranks.is_root())?;
    let previous = run.resume_point(resume)?;
    let loaded = data::load(&paths.coco, &paths.images, &cfg.class_names)?;
    for w in &loaded.warnings {
        progress.info(&format!("warning: {}: {w}", paths.coco.display()));
    }
    let entries: Vec<Entry> = loaded
        .entries
        .into_iter()
        .filter(|e| !e.objects.is_empty())
        .collect();
    if entries.is_empty() {
        return Err(Error::format(&paths.coco, "no image with a usable object"));
    }
    if ranks.is_root() {
        crate::io::write_json(&paths.out.join("config.json"), &run_config)?;
    }
    let train_device = device.clone().autodiff();
    train_device.seed(t.seed);
    let mut sgd = SgdConfig::new()
        .with_momentum(Some(MomentumConfig {
            momentum: t.momentum,
            dampening: 0.0,
            nesterov: false,
        }))
        .with_weight_decay(Some(WeightDecayConfig::new(t.weight_decay as f32)));
    if let Some(c) = t.grad_clip {
        sgd = sgd.with_gradient_clipping(Some(GradientClippingConfig::Norm(c)));
    }
    let mut optim = sgd.init();
    let mut model = freeze_layers(cfg.init(&train_device), cfg.trainable_layers);
    parallel::initialise_in_order(&model);
    let mut state = RunState {
        step: 0,
        metrics: Vec::new(),
        window: [0.0; 6],
        window_steps: 0,
        seconds: 0.0,
    };
    if let Some(checkpoint) = &previous {
        model = freeze_layers(
            load_bpk(cfg, &checkpoint.model_path(), &train_device)?,
            cfg.trainable_layers,
        );
        optim = checkpoint.load_optimizer(optim)?;
        state = checkpoint.state()?;
        progress.info(&format!(
            "train-detector: resuming after step {}",
            checkpoint.number
        ));
    }
    if ranks.size() > 1 {
        progress.info(&format!(
            "train-detector: data-parallel over {} ranks, {} images per batch",
            ranks.size(),
            t.batch_size
        ));
    }
    parallel::check_replicas(ranks, &model, "the start")?;
    if state.step > t.steps {
        return Err(Error::Invalid(format!(
            "train-detector: the checkpoint in {} is at step {}, past this schedule's {} steps: raise `train.steps` in {} or start another folder",
            paths.out.display(),
            state.step,
            t.steps,
            paths.config.display()
        )));
    }
    let last = run_dir::stop_at(state.step, t.steps, stop_after);
    let repeats = t.repeat_threshold.map(|r| repeat_factors(&entries, r));
    let mut epochs = Epochs::new(entries.len(), repeats.as_deref(), t.seed, t.batch_size);
    let crop_keep = t.augment.as_ref().map_or(0.0, |a| a.crop_keep);
    progress.start_detailed("training", (last - state.step) as u64);
    let start = std::time::Instant::now();
    let seconds_before = state.seconds;
    let (mut sums, mut n_sum) = (state.window, state.window_steps);
    let first = state.step;
    for step in state.step..last {
        // The order of an epoch is seeded by (seed, epoch); each image's augmentation and samples
        // by (seed, step, its place in the batch).
        let batch: Vec<&Entry> = epochs.batch(step).iter().map(|&i| &entries[i]).collect();
        let mine = ranks.part(batch.len());
        let mut rngs: Vec<ChaCha8Rng> = mine
            .clone()
            .map(|i| ChaCha8Rng::seed_from_u64(image_seed(t.seed, step, i)))
            .collect();
        let draws: Vec<Draw> = batch[mine.clone()]
            .iter()
            .zip(&mut rngs)
            .map(|(e, r)| Draw::new(t.augment.as_ref(), t.hflip_prob, e.width, e.height, r))
            .collect();
        train_device.seed(t.seed.wrapping_add(step as u64));
        let samples = augment::decode_batch(&batch[mine.clone()], &draws, crop_keep)?;
        let norms: Vec<&BatchNorm2d> = model
            .backbone
            .body
            .batch_norms()
            .into_iter()
            .filter(|bn| bn.batch_stats && ranks.is_mpi())
            .collect();
        let before: Vec<[Tensor<1>; 2]> = norms.iter().map(|bn| bn.running_stats()).collect();
        let mut total = None;
        // The five loss terms, summed over the ranks with the gradients.
        let mut parts = [0f64; 5];
        let n_batch = batch.len() as f64;
        for ((s, rng), d) in samples.iter().zip(&mut rngs).zip(&draws) {
            let (input, padded, size) = super::transform::prepare(
                &s.image,
                cfg.image_mean,
                cfg.image_std,
                cfg.min_size * d.scale,
                cfg.max_size * d.scale,
                32,
            );
            let target = data::resize_target(&s.target, size);
            let l = model.losses(cfg, input, padded, size, &target, Sampling::Random(rng));
            for (p, v) in parts.iter_mut().zip([
                &l.objectness,
                &l.rpn_box_reg,
                &l.classifier,
                &l.box_reg,
                &l.mask,
            ]) {
                *p += v.clone().into_scalar::<f64>() / n_batch;
            }
            let tl = l.total().div_scalar(n_batch);
            total = Some(match total {
                None => tl,
                Some(acc) => acc + tl,
            });
        }
        let grads = match total {
            Some(total) => GradientsParams::from_grads(total.backward(), &model),
            None => GradientsParams::new(),
        };
        let grads = parallel::sum_gradients(ranks, &model, grads, &mut parts)?;
        merge_running_stats(ranks, &norms, &before, mine, batch.len())?;
        if batch.is_empty() {
            continue;
        }
        let value: f64 = parts.iter().sum();
        if !value.is_finite() {
            progress.finish();
            return Err(Error::Invalid(format!(
                "train-detector: the loss became {value} at step {step} (terms {parts:?}): lower the learning rate or set grad_clip"
            )));
        }
        let lr = t.lr_at(step);
        model = optim.step(lr, model, grads);
        run_dir::kill_point("step");
        sums[0] += value;
        for i in 0..5 {
            sums[i + 1] += parts[i];
        }
        n_sum += 1;
        progress.advance(1);
        progress.status(&format!("loss {value:.3}"));
        let done = step + 1;
        if done % t.log_every == 0 || done == t.steps {
            let n = n_sum.max(1) as f64;
            state.metrics.push(StepMetrics {
                step: done,
                lr,
                total: sums[0] / n,
                objectness: sums[1] / n,
                rpn_box_reg: sums[2] / n,
                classifier: sums[3] / n,
                box_reg: sums[4] / n,
                mask: sums[5] / n,
                seconds: seconds_before + start.elapsed().as_secs_f64(),
            });
            progress.detail(&format!(
                "step {done}/{}: loss {:.4} (lr {lr:.5})",
                t.steps,
                sums[0] / n
            ));
            sums = [0.0; 6];
            n_sum = 0;
        }
        if done % t.checkpoint_every == 0 || done == last {
            state.step = done;
            (state.window, state.window_steps) = (sums, n_sum);
            state.seconds = seconds_before + start.elapsed().as_secs_f64();
            // `valid` also folds batch norm's pending running-statistics update into the shared
            // state, which saving alone would miss.
            let inference = model.valid();
            parallel::check_replicas(ranks, &inference, &format!("step {done}"))?;
            if ranks.is_root() {
                let mut outputs = crate::io::StagedFiles::default();
                run_dir::stage_weights(&mut outputs, &inference, &paths.out.join("model.bpk"))?;
                run.stage_metrics(&mut outputs, &state.metrics)?;
                run.save_checkpoint(done, &model, &optim, &state, outputs)?;
                run.prune()?;
            }
        }
    }
    progress.finish();
    // Resumed where the schedule ends (a finished run, or a phase started from the last
    // checkpoint of one): no step wrote the model and the curves, so write them from the
    // checkpoint, as its own last step did.
    if first >= last && ranks.is_root() {
        let mut outputs = crate::io::StagedFiles::default();
        run_dir::stage_weights(&mut outputs, &model.valid(), &paths.out.join("model.bpk"))?;
        run.stage_metrics(&mut outputs, &state.metrics)?;
        outputs.commit()?;
    }
    parallel::report_reduce(ranks, progress, "train-detector");
    Ok(state.metrics)
}

/// The seed of image `place` of step `step`'s batch (its flip and its box and anchor samples).
fn image_seed(seed: u64, step: usize, place: usize) -> u64 {
    crate::nmt::model::mix64(seed ^ crate::nmt::model::mix64((step as u64) << 16 ^ place as u64))
}

/// Batch norm's running statistics after a step whose images were split over the ranks, as one
/// process would have them. Image j (of `batch`) moves a statistic to `a r + m s_j` (`a = 1 - m`),
/// so after the batch `r_B = a^B r_0 + sum_j m a^(B-1-j) s_j`; the rank holding images [lo, hi)
/// ended at `R = a^(hi-lo) r_0 + sum_(lo<=j<hi) m a^(hi-1-j) s_j`, and `a^(B-hi) (R - a^(hi-lo)
/// r_0)` is its share of the sum, which one all-reduce adds up.
fn merge_running_stats(
    ranks: &Ranks,
    norms: &[&BatchNorm2d],
    before: &[[Tensor<1>; 2]],
    mine: std::ops::Range<usize>,
    batch: usize,
) -> Result<()> {
    if norms.is_empty() {
        return Ok(());
    }
    let a = 1.0 - BatchNorm2d::MOMENTUM;
    let (own, after) = (a.powi(mine.len() as i32), a.powi((batch - mine.end) as i32));
    let mut shares = Vec::new();
    for (bn, [mean0, var0]) in norms.iter().zip(before) {
        let [mean, var] = bn.running_stats();
        for (now, then) in [(mean, mean0), (var, var0)] {
            let share = (now - then.clone().mul_scalar(own)).mul_scalar(after);
            shares.extend(share.into_data().convert::<f64>().iter::<f64>());
        }
    }
    ranks.all_reduce_sum(&mut shares)?;
    let all = a.powi(batch as i32);
    let mut offset = 0;
    for (bn, [mean0, var0]) in norms.iter().zip(before) {
        let c = mean0.dims()[0];
        let device = mean0.device();
        let merged = |then: &Tensor<1>, offset: usize| {
            let sum: Vec<f32> = shares[offset..offset + c]
                .iter()
                .map(|&v| v as f32)
                .collect();
            then.clone().mul_scalar(all)
                + Tensor::<1>::from_data(TensorData::new(sum, [c]), &device)
        };
        bn.set_running_stats([merged(mean0, offset), merged(var0, offset + c)]);
        offset += 2 * c;
    }
    Ok(())
}

/// What [`eval`] scores: COCO box and mask AP over `images` views, and the set's category names
/// (by id) for the per-category rows.
pub struct DetectorScores {
    pub boxes: Summary,
    pub masks: Summary,
    pub images: usize,
    pub categories: std::collections::BTreeMap<u32, String>,
}

/// The views [`eval`] scores: a COCO set over an images folder, its first `limit` images (all when
/// `None`), each degraded further by [`augment::degradation`] where `degrade`.
pub struct EvalSet<'a> {
    pub coco: &'a Path,
    pub images: &'a Path,
    pub limit: Option<usize>,
    pub degrade: bool,
}

/// COCO box and mask AP of `model` on a COCO set, with a bar over the images.
///
/// Split over ranks (MPI ranks, or shards of a job array that leave their parts in
/// `split.parts_dir`), each takes its part of the images and the merging process scores them all (the
/// others return `None`): the same summaries as one process.
pub fn eval(
    cfg: &MaskRcnnConfig,
    model: &MaskRcnn,
    set: &EvalSet,
    progress: &dyn Progress,
    split: &parallel::Split,
) -> Result<Option<DetectorScores>> {
    let (ranks, parts_dir) = (split.ranks, split.parts_dir);
    let (coco, images, limit, degrade) = (set.coco, set.images, set.limit, set.degrade);
    let loaded = data::load(coco, images, &cfg.class_names)?;
    let category_of: std::collections::HashMap<usize, u32> =
        loaded.class_of.iter().map(|(&c, &k)| (k, c)).collect();
    let mut gt = loaded.coco.clone();
    let entries: Vec<&Entry> = loaded
        .entries
        .iter()
        .take(limit.unwrap_or(usize::MAX))
        .collect();
    let keep: std::collections::HashSet<u64> = entries.iter().map(|e| e.image_id).collect();
    gt.images.retain(|i| keep.contains(&i.id));
    gt.annotations.retain(|a| keep.contains(&a.image_id));
    let mine = &entries[ranks.part(entries.len())];
    progress.start("evaluating", mine.len() as u64);
    let mut results = Vec::new();
    for e in mine {
        let s = if degrade {
            augment::decode(e, &augment::degradation(e.image_id), 0.0)?
        } else {
            data::decode(e, false)?
        };
        for d in model.detect(cfg, &s.image) {
            let Some(&category_id) = category_of.get(&d.label) else {
                continue;
            };
            let bits: Vec<bool> = d.mask.iter().map(|&p| p > 0.5).collect();
            let b = d.bbox;
            results.push(DetectionResult {
                image_id: e.image_id,
                category_id,
                bbox: [
                    b[0] as f64,
                    b[1] as f64,
                    (b[2] - b[0]) as f64,
                    (b[3] - b[1]) as f64,
                ],
                score: d.score as f64,
                segmentation: Some(Segmentation::from_rle(&Rle::encode(
                    &bits,
                    e.width as u32,
                    e.height as u32,
                ))),
            });
        }
        progress.advance(1);
    }
    progress.finish();
    let bytes = serde_json::to_vec(&results)
        .map_err(|e| Error::Invalid(format!("eval-detector: detections: {e}")))?;
    let Some(parts) = split.collect(&bytes)? else {
        return Ok(None);
    };
    let mut results = Vec::new();
    for (k, p) in parts.iter().enumerate() {
        let part: Vec<DetectionResult> = serde_json::from_slice(p)
            .map_err(|e| Error::format(parts_dir, format!("part {k} of {}: {e}", parts.len())))?;
        results.extend(part);
    }
    Ok(Some(DetectorScores {
        boxes: evaluate(&gt, &results, IouType::Bbox),
        masks: evaluate(&gt, &results, IouType::Segm),
        images: entries.len(),
        categories: gt
            .categories
            .iter()
            .map(|c| (c.id, c.name.clone()))
            .collect(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(classes: &[usize]) -> Entry {
        Entry {
            image_id: 0,
            file: PathBuf::new(),
            width: 1,
            height: 1,
            objects: classes
                .iter()
                .map(|&c| {
                    (
                        [0.0, 0.0, 1.0, 1.0],
                        c,
                        Rle {
                            height: 1,
                            width: 1,
                            counts: vec![0, 1],
                        },
                    )
                })
                .collect(),
        }
    }

    #[test]
    fn repeat_factors_follow_the_rarest_class() {
        // Class 1 in three images of four, class 2 in one, class 3 in two: at t = 0.5 class 2
        // repeats sqrt(0.5 / 0.25) = sqrt 2, class 3 sqrt(0.5 / 0.5) = 1; at t = 1 class 1
        // sqrt(4 / 3), class 2 2 and class 3 sqrt 2.
        let entries = [entry(&[1]), entry(&[1, 2, 2]), entry(&[1, 3]), entry(&[3])];
        let r = repeat_factors(&entries, 0.5);
        assert_eq!(r, vec![1.0, 2f64.sqrt(), 1.0, 1.0]);
        let r = repeat_factors(&entries, 1.0);
        assert_eq!(r, vec![(4f64 / 3.0).sqrt(), 2.0, 2f64.sqrt(), 2f64.sqrt()]);
    }

    #[test]
    fn epochs_shuffle_as_before_and_repeat_by_factor() {
        // Without repeats an epoch is 0..n shuffled by (seed, epoch), as the loop had it.
        let mut want: Vec<usize> = (0..10).collect();
        want.shuffle(&mut ChaCha8Rng::seed_from_u64(
            3 ^ 2u64.wrapping_mul(0x9E37_79B9),
        ));
        assert_eq!(epoch_order(10, None, 3, 2), want);
        // With factors 1, 2.5 and 1: image 1 comes 2 or 3 times, about half of each.
        let (mut threes, mut total) = (0, 0);
        for e in 0..200 {
            let o = epoch_order(3, Some(&[1.0, 2.5, 1.0]), 7, e);
            let ones = o.iter().filter(|&&i| i == 1).count();
            assert!(ones == 2 || ones == 3);
            assert_eq!(o.iter().filter(|&&i| i != 1).count(), 2);
            threes += usize::from(ones == 3);
            total += o.len();
        }
        assert!((70..130).contains(&threes), "{threes}");
        // Batches walk the epochs in order, whatever their lengths; an epoch's last batch may be short.
        let factors = [1.0, 2.5, 1.0];
        let mut epochs = Epochs::new(3, Some(&factors), 7, 2);
        let mut walked = Vec::new();
        let mut step = 0;
        while walked.len() < total {
            walked.extend_from_slice(epochs.batch(step));
            step += 1;
        }
        let each: Vec<usize> = (0..200)
            .flat_map(|e| epoch_order(3, Some(&factors), 7, e))
            .collect();
        assert_eq!(walked, each);
    }

    #[test]
    fn cosine_falls_from_lr_to_zero_after_warm_up() {
        let mut t: DetectorTrainConfig = serde_json::from_value(serde_json::json!({
            "batch_size": 2, "steps": 110, "lr": 0.01, "momentum": 0.9, "weight_decay": 0.0001,
            "warmup_steps": 10, "warmup_factor": 0.001, "milestones": [], "gamma": 0.1,
            "hflip_prob": 0.5, "checkpoint_every": 10, "log_every": 10, "seed": 0,
            "schedule": "cosine"
        }))
        .unwrap();
        assert!((t.lr_at(0) - 0.01 * 0.001).abs() < 1e-12);
        assert!((t.lr_at(10) - 0.01).abs() < 1e-12);
        assert!((t.lr_at(60) - 0.005).abs() < 1e-12);
        assert!(
            (t.lr_at(35) - 0.01 * 0.5 * (1.0 + std::f64::consts::FRAC_PI_4.cos())).abs() < 1e-12
        );
        assert!(t.lr_at(110).abs() < 1e-12);
        assert!(t.check().is_ok());
        t.milestones = vec![50];
        assert!(t.check().unwrap_err().contains("milestones"));
    }
}

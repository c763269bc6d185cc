//! `train-detector`: SGD with momentum 0.9 and weight decay 1e-4 (the thesis's setting, Figure FA1.2),
//! linear warm-up, a step schedule, gradient clipping, checkpoints every N steps with resume, a
//! clear stop on a NaN or infinite loss, `metrics.csv` and a PNG of the loss curves. And
//! `eval-detector`: COCO box and mask AP of a model on a COCO set.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{GradientsParams, SgdConfig};
use burn::store::{BurnpackStore, ModuleSnapshot};
use burn::tensor::Device;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::data::{self, Entry};
use super::train::Sampling;
use super::{MaskRcnn, MaskRcnnConfig};
use crate::coco::{Rle, Segmentation};
use crate::coco_eval::{DetectionResult, IouType, Summary, evaluate};
use crate::error::{Error, IoContext, Result};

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

impl DetectorTrainConfig {
    /// The learning rate at `step` (0-based): linear warm-up from `warmup_factor`, then the steps.
    pub fn lr_at(&self, step: usize) -> f64 {
        let warm = if step < self.warmup_steps {
            let a = step as f64 / self.warmup_steps as f64;
            self.warmup_factor * (1.0 - a) + a
        } else {
            1.0
        };
        let decays = self.milestones.iter().filter(|&&m| step >= m).count();
        self.lr * warm * self.gamma.powi(decays as i32)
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

#[derive(Serialize, Deserialize)]
struct RunState {
    step: usize,
    metrics: Vec<StepMetrics>,
}

fn checkpoint_dir(out: &Path, step: usize) -> PathBuf {
    out.join(format!("checkpoint-{step:06}"))
}

fn latest(out: &Path) -> Result<Option<(usize, PathBuf)>> {
    if !out.exists() {
        return Ok(None);
    }
    let mut best: Option<(usize, PathBuf)> = None;
    for e in std::fs::read_dir(out).at(out)? {
        let e = e.at(out)?;
        let name = e.file_name().to_string_lossy().to_string();
        if let Some(n) = name
            .strip_prefix("checkpoint-")
            .and_then(|s| s.parse().ok())
            && e.path().join("state.json").exists()
            && best.as_ref().is_none_or(|(b, _)| n > *b)
        {
            best = Some((n, e.path()));
        }
    }
    Ok(best)
}

fn save_bpk<M: ModuleSnapshot>(m: &M, path: &Path) -> Result<()> {
    let tmp = path.with_extension("bpk.tmp");
    let mut store = BurnpackStore::from_file(&tmp);
    m.save_into(&mut store)
        .map_err(|e| Error::format(&tmp, e.to_string()))?;
    std::fs::rename(&tmp, path).at(path)
}

/// Loads our own checkpoint (`.bpk`) into a model of `cfg`.
pub fn load_bpk(cfg: &MaskRcnnConfig, path: &Path, device: &Device) -> Result<MaskRcnn> {
    if !path.is_file() {
        return Err(Error::Missing {
            path: path.to_path_buf(),
            what: "detector weights".into(),
        });
    }
    let mut m = cfg.init(device);
    let mut store = BurnpackStore::from_file(path);
    let r = m
        .load_from(&mut store)
        .map_err(|e| Error::format(path, e.to_string()))?;
    if let Some((key, _)) = r.missing.first() {
        return Err(Error::format(path, format!("missing weight `{key}`")));
    }
    if let Some(e) = r.errors.first() {
        return Err(Error::format(
            path,
            format!("weights do not fit the configuration: {e:?}"),
        ));
    }
    Ok(m)
}

fn write_metrics(out: &Path, rows: &[StepMetrics]) -> Result<()> {
    let mut csv =
        String::from("step,lr,total,objectness,rpn_box_reg,classifier,box_reg,mask,seconds\n");
    for r in rows {
        csv.push_str(&format!(
            "{},{:.6},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.1}\n",
            r.step,
            r.lr,
            r.total,
            r.objectness,
            r.rpn_box_reg,
            r.classifier,
            r.box_reg,
            r.mask,
            r.seconds
        ));
    }
    crate::io::write_atomic(&out.join("metrics.csv"), csv.as_bytes())?;
    let x: Vec<f64> = rows.iter().map(|r| r.step as f64).collect();
    let s = |f: fn(&StepMetrics) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    let chart = crate::plot::Chart {
        title: "DETECTOR TRAINING".into(),
        x_label: "STEP".into(),
        panels: vec![
            crate::plot::Panel {
                y_label: "TOTAL LOSS".into(),
                series: vec![("TOTAL".into(), x.clone(), s(|r| r.total))],
            },
            crate::plot::Panel {
                y_label: "LOSS TERMS".into(),
                series: vec![
                    ("RPN OBJ".into(), x.clone(), s(|r| r.objectness)),
                    ("CLASS".into(), x.clone(), s(|r| r.classifier)),
                    ("BOX".into(), x.clone(), s(|r| r.box_reg + r.rpn_box_reg)),
                    ("MASK".into(), x, s(|r| r.mask)),
                ],
            },
        ],
    };
    crate::io::write_image(&out.join("curves.png"), &chart.render())
}

/// Where the training reads and writes.
pub struct DetectorPaths {
    pub config: PathBuf,
    pub coco: PathBuf,
    pub images: PathBuf,
    pub out: PathBuf,
}

/// Trains (or resumes) a detector; returns the logged metrics.
pub fn train(
    paths: &DetectorPaths,
    device: &Device,
    resume: bool,
    stop_after: Option<usize>,
) -> Result<Vec<StepMetrics>> {
    let run: DetectorRunConfig = crate::io::read_json(&paths.config)?;
    run.model
        .check()
        .map_err(|e| Error::format(&paths.config, e.to_string()))?;
    let (cfg, t) = (&run.model, &run.train);
    if t.batch_size == 0 || t.checkpoint_every == 0 || t.log_every == 0 {
        return Err(Error::format(
            &paths.config,
            "train: batch_size, checkpoint_every and log_every must be positive",
        ));
    }
    std::fs::create_dir_all(&paths.out).at(&paths.out)?;
    let previous = latest(&paths.out)?;
    if previous.is_some() && !resume {
        return Err(Error::Invalid(format!(
            "{} already holds checkpoints: pass --resume to continue it, or choose another --out",
            paths.out.display()
        )));
    }
    let loaded = data::load(&paths.coco, &paths.images, &cfg.class_names)?;
    for w in &loaded.warnings {
        eprintln!("warning: {}: {w}", paths.coco.display());
    }
    let entries: Vec<Entry> = loaded
        .entries
        .into_iter()
        .filter(|e| !e.objects.is_empty())
        .collect();
    if entries.is_empty() {
        return Err(Error::format(&paths.coco, "no image with a usable object"));
    }
    crate::io::write_json(&paths.out.join("config.json"), &run)?;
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
    let mut state = RunState {
        step: 0,
        metrics: Vec::new(),
    };
    if let (true, Some((step, dir))) = (resume, &previous) {
        model = freeze_layers(
            load_bpk(cfg, &dir.join("model.bpk"), &train_device)?,
            cfg.trainable_layers,
        );
        let p = dir.join("optimizer.bpk");
        optim = optim
            .load(&p)
            .map_err(|e| Error::format(&p, format!("{e:?}")))?;
        state = crate::io::read_json(&dir.join("state.json"))?;
        eprintln!("train-detector: resuming after step {step}");
    }
    let last = t.steps.min(
        state
            .step
            .saturating_add(stop_after.unwrap_or(usize::MAX).max(1)),
    );
    let per_epoch = entries.len().div_ceil(t.batch_size);
    let bar = crate::cli::progress((last - state.step) as u64, "training");
    let log_lines = !std::io::IsTerminal::is_terminal(&std::io::stderr());
    let start = std::time::Instant::now();
    let mut sums = [0f64; 6];
    let mut n_sum = 0usize;
    for step in state.step..last {
        // The order of an epoch is seeded by (seed, epoch); the flips and samples by (seed, step).
        let epoch = step / per_epoch;
        let mut order: Vec<usize> = (0..entries.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(
            t.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9),
        ));
        let k = step % per_epoch;
        let batch: Vec<&Entry> = order[k * t.batch_size..((k + 1) * t.batch_size).min(order.len())]
            .iter()
            .map(|&i| &entries[i])
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(t.seed.wrapping_add(1 + step as u64));
        train_device.seed(t.seed.wrapping_add(step as u64));
        let samples = data::decode_batch(&batch, t.hflip_prob, &mut rng)?;
        let mut total = None;
        let mut parts = [0f64; 5];
        for s in &samples {
            let (input, padded, size) = super::transform::prepare(
                &s.image,
                cfg.image_mean,
                cfg.image_std,
                cfg.min_size,
                cfg.max_size,
                32,
            );
            let target = data::resize_target(&s.target, size);
            let l = model.losses(
                cfg,
                input,
                padded,
                size,
                &target,
                Sampling::Random(&mut rng),
            );
            for (p, v) in parts.iter_mut().zip([
                &l.objectness,
                &l.rpn_box_reg,
                &l.classifier,
                &l.box_reg,
                &l.mask,
            ]) {
                *p += v.clone().into_scalar::<f64>() / samples.len() as f64;
            }
            let tl = l.total().div_scalar(samples.len() as f64);
            total = Some(match total {
                None => tl,
                Some(acc) => acc + tl,
            });
        }
        let Some(total) = total else { continue };
        let value: f64 = parts.iter().sum();
        if !value.is_finite() {
            bar.abandon();
            return Err(Error::Invalid(format!(
                "train-detector: the loss became {value} at step {step} (terms {parts:?}): lower the learning rate or set grad_clip"
            )));
        }
        let grads = GradientsParams::from_grads(total.backward(), &model);
        let lr = t.lr_at(step);
        model = optim.step(lr, model, grads);
        sums[0] += value;
        for i in 0..5 {
            sums[i + 1] += parts[i];
        }
        n_sum += 1;
        bar.inc(1);
        bar.set_message(format!("loss {value:.3}"));
        let done = step + 1;
        if done % t.log_every == 0 || done == last {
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
                seconds: start.elapsed().as_secs_f64(),
            });
            if log_lines {
                eprintln!(
                    "step {done}/{}: loss {:.4} (lr {lr:.5})",
                    t.steps,
                    sums[0] / n
                );
            }
            sums = [0.0; 6];
            n_sum = 0;
        }
        if done % t.checkpoint_every == 0 || done == last {
            state.step = done;
            // `valid` also folds batch norm's pending running-statistics update into the shared
            // state, which saving alone would miss.
            let inference = model.valid();
            let staged = crate::io::StagedDir::new(&checkpoint_dir(&paths.out, done))?;
            save_bpk(&model, &staged.path().join("model.bpk"))?;
            let p = staged.path().join("optimizer.bpk");
            optim
                .save(&p)
                .map_err(|e| Error::format(&p, format!("{e:?}")))?;
            crate::io::write_json(&staged.path().join("state.json"), &state)?;
            staged.commit()?;
            save_bpk(&inference, &paths.out.join("model.bpk"))?;
            write_metrics(&paths.out, &state.metrics)?;
            for old in std::fs::read_dir(&paths.out).at(&paths.out)?.flatten() {
                let name = old.file_name().to_string_lossy().to_string();
                if let Some(n) = name
                    .strip_prefix("checkpoint-")
                    .and_then(|s| s.parse::<usize>().ok())
                    && n + 2 * t.checkpoint_every <= done
                {
                    std::fs::remove_dir_all(old.path()).at(old.path())?;
                }
            }
        }
    }
    bar.finish();
    Ok(state.metrics)
}

/// COCO box and mask AP of `model` on a COCO set (`limit` images at most).
pub fn eval(
    cfg: &MaskRcnnConfig,
    model: &MaskRcnn,
    coco: &Path,
    images: &Path,
    limit: Option<usize>,
) -> Result<(Summary, Summary, usize)> {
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
    let bar = crate::cli::progress(entries.len() as u64, "evaluating");
    let mut results = Vec::new();
    for e in &entries {
        let s = data::decode(e, false)?;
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
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((
        evaluate(&gt, &results, IouType::Bbox),
        evaluate(&gt, &results, IouType::Segm),
        entries.len(),
    ))
}

//! `detect` and `bench detector`: Mask R-CNN on images.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::coco::{Rle, Segmentation};
use crate::detector::overlay::overlay;
use crate::detector::transform::Chw;
use crate::detector::{MaskRcnn, MaskRcnnConfig};
use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::parallel::Ranks;
use crate::progress::Progress;
use crate::stats::median;

#[derive(Debug, Args)]
pub struct DetectArgs {
    /// Model configuration (e.g. configs/maskrcnn_r101_fpn.json).
    #[arg(long)]
    pub config: PathBuf,
    /// Weights: a torchvision state_dict (`.pth` or `.safetensors`, torchvision's key names) or our
    /// own checkpoint (`.bpk`).
    #[arg(long)]
    pub weights: PathBuf,
    /// Images to detect in.
    #[arg(long, num_args = 1.., required = true)]
    pub image: Vec<PathBuf>,
    /// Output JSON: per image its detections with COCO RLE masks.
    #[arg(long)]
    pub out: PathBuf,
    /// Draw the first image's detections (boxes, masks, names) into this PNG.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Keep (write and draw) only detections scoring at least this, e.g. 0.5 as `map` does
    /// (default: every detection the model returns, down to its `box_score_thresh`).
    #[arg(long)]
    pub score: Option<f32>,
}

#[derive(Debug, Args)]
pub struct TrainDetectorArgs {
    /// Training configuration: `{"model": ..., "train": ...}` (e.g. configs/detector_demo.json).
    #[arg(long)]
    pub config: PathBuf,
    /// COCO instances JSON.
    #[arg(long)]
    pub coco: PathBuf,
    /// The images folder the COCO file names.
    #[arg(long)]
    pub images: PathBuf,
    /// Run folder (checkpoints, metrics.csv, curves.png, model.bpk).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the run in --out from its newest checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many steps in this invocation (resume later).
    #[arg(long)]
    pub stop_after: Option<usize>,
}

#[derive(Debug, Args)]
pub struct EvalDetectorArgs {
    /// Model configuration (or a run's config.json).
    #[arg(long)]
    pub config: PathBuf,
    /// Weights (`.bpk` of ours, or a torchvision state_dict).
    #[arg(long)]
    pub weights: PathBuf,
    /// COCO instances JSON.
    #[arg(long)]
    pub coco: PathBuf,
    /// The images folder.
    #[arg(long)]
    pub images: PathBuf,
    /// Evaluate the first N images only.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Score the views degraded further than their capture: exposure x0.8-1.2, noise of 2.5/255,
    /// JPEG 85 (drawn per image id).
    #[arg(long)]
    pub degrade: bool,
    /// Print the scores as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also write the scores (the JSON) to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Shard K of N of a job array (e.g. `$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`): this
    /// process takes its part of the images and the last shard to finish scores them all (needs
    /// --out). Under mpirun the ranks split the work by themselves.
    #[arg(long)]
    pub shard: Option<super::Shard>,
}

#[derive(Debug, Args)]
pub struct BenchDetectorArgs {
    /// Model configuration (default: configs/maskrcnn_r101_fpn.json).
    #[arg(long, default_value = "configs/maskrcnn_r101_fpn.json")]
    pub config: PathBuf,
    /// Image size HEIGHTxWIDTH; the model runs at this size (min/max size set to it).
    #[arg(long, default_value = "480x640")]
    pub size: String,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Time a training step (forward, backward, SGD) instead of inference.
    #[arg(long)]
    pub train: bool,
}

#[derive(Serialize)]
struct JsonDetection {
    label: usize,
    class_name: String,
    score: f32,
    #[serde(rename = "box")]
    bbox: [f32; 4],
    mask: Segmentation,
}

#[derive(Serialize)]
struct JsonImage {
    image: String,
    width: usize,
    height: usize,
    detections: Vec<JsonDetection>,
}

/// A model and its configuration from files, on `device`.
pub fn load_model(
    config: &Path,
    weights: &Path,
    device: DeviceChoice,
) -> Result<(MaskRcnnConfig, MaskRcnn)> {
    crate::detector::load::load_model(config, weights, &device.device()?)
}

pub fn detect(args: &DetectArgs, device: DeviceChoice) -> Result<()> {
    let (cfg, model) = load_model(&args.config, &args.weights, device)?;
    let bars = super::progress::Bars::new();
    bars.start("detecting", args.image.len() as u64);
    let mut out = Vec::with_capacity(args.image.len());
    for (k, path) in args.image.iter().enumerate() {
        let img = crate::io::read_rgb(path)?;
        let mut dets = model.detect(&cfg, &Chw::from_rgb(&img));
        if let Some(min) = args.score {
            dets.retain(|d| d.score >= min);
        }
        let (w, h) = (img.width(), img.height());
        if k == 0
            && let Some(o) = &args.overlay
        {
            crate::io::write_image(o, &overlay(&img, &dets, &cfg.class_names))?;
        }
        out.push(JsonImage {
            image: path.to_string_lossy().to_string(),
            width: w as usize,
            height: h as usize,
            detections: dets
                .iter()
                .map(|d| {
                    let bits: Vec<bool> = d.mask.iter().map(|&p| p > 0.5).collect();
                    JsonDetection {
                        label: d.label,
                        class_name: cfg
                            .class_names
                            .get(d.label.wrapping_sub(1))
                            .cloned()
                            .unwrap_or_default(),
                        score: d.score,
                        bbox: d.bbox,
                        mask: Segmentation::from_rle(&Rle::encode(&bits, w, h)),
                    }
                })
                .collect(),
        });
        bars.advance(1);
    }
    bars.finish();
    crate::io::write_json(&args.out, &out)?;
    let n: usize = out.iter().map(|i| i.detections.len()).sum();
    println!(
        "{n} detections in {} image(s) -> {}",
        out.len(),
        args.out.display()
    );
    Ok(())
}

/// A random model for the benchmarks, its residual branches damped (bn3 = 0.2, as
/// scripts/reference/bench_maskrcnn_torch.py does) so that its activations stay finite.
fn damped(cfg: &MaskRcnnConfig, dev: &burn::tensor::Device) -> crate::detector::MaskRcnn {
    let mut model = cfg.init(dev);
    model.backbone.body = model.backbone.body.damp_residuals(0.2);
    model
}

pub fn bench(args: &BenchDetectorArgs, device: DeviceChoice) -> Result<()> {
    use rand::{Rng, SeedableRng};
    let (h, w) = args
        .size
        .split_once('x')
        .and_then(|(h, w)| Some((h.parse::<usize>().ok()?, w.parse::<usize>().ok()?)))
        .ok_or_else(|| Error::Invalid(format!("--size `{}`: expected HEIGHTxWIDTH", args.size)))?;
    let mut cfg = MaskRcnnConfig::load(&crate::shipped::resolve_shipped(&args.config))?;
    cfg.min_size = h.min(w) as f64;
    cfg.max_size = h.max(w) as f64;
    // Random weights score everything low: keep every box so the heads see 100 detections.
    cfg.box_score_thresh = 0.0;
    if args.train {
        return bench_train(&cfg, h, w, args.repeat, device);
    }
    let dev = device.device()?;
    dev.seed(0);
    let model = damped(&cfg, &dev);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let img = Chw {
        data: (0..3 * h * w).map(|_| rng.random::<f32>()).collect(),
        height: h,
        width: w,
    };
    let (data, padded, size) = crate::detector::transform::prepare(
        &img,
        cfg.image_mean,
        cfg.image_std,
        cfg.min_size,
        cfg.max_size,
        32,
    );
    let (mut backbone, mut cold, mut total, mut count) = (Vec::new(), Vec::new(), Vec::new(), 0);
    let run_backbone = || {
        let x = burn::tensor::Tensor::<4>::from_data(
            burn::tensor::TensorData::new(data.clone(), [1, 3, padded[0], padded[1]]),
            &dev,
        );
        let t = Instant::now();
        let levels = model.backbone.forward(x);
        let _ = levels[0].clone().into_data();
        t.elapsed().as_secs_f64()
    };
    for i in 0..=args.repeat.max(1) {
        // As the first detection with these weights: nothing prepared yet.
        wayfinder_ops::conv::prepared::clear();
        let c = run_backbone();
        let b = run_backbone();
        let t = Instant::now();
        let dets = model.detect(&cfg, &img);
        let e = t.elapsed().as_secs_f64();
        count = dets.len();
        if i > 0 {
            backbone.push(b);
            cold.push(c);
            total.push(e);
        }
    }
    println!(
        "mask r-cnn ({}, {h}x{w}, {} threads, {count} detections): backbone + FPN {:.0} ms, end to end {:.0} ms",
        device.name(),
        rayon::current_num_threads(),
        median(&backbone) * 1e3,
        median(&total) * 1e3
    );
    println!(
        "  backbone + FPN of a first detection (weights not yet prepared): {:.0} ms",
        median(&cold) * 1e3
    );
    // Where the time goes: each stage's median over the repetitions.
    let mut stages: Vec<(&'static str, Vec<f64>)> = Vec::new();
    for _ in 0..args.repeat.max(1) {
        let mut t = Instant::now();
        let mut k = 0;
        model.trace_timed(&cfg, data.clone(), padded, size, &mut |name| {
            if stages.len() <= k {
                stages.push((name, Vec::new()));
            }
            stages[k].1.push(t.elapsed().as_secs_f64());
            t = Instant::now();
            k += 1;
        });
    }
    let parts: Vec<String> = stages
        .into_iter()
        .map(|(name, times)| format!("{name} {:.0}", median(&times) * 1e3))
        .collect();
    let passes = if cfg.test_flip {
        " (one pass; the end to end above has two, test_flip)"
    } else {
        ""
    };
    println!("  stages (ms){passes}: {}", parts.join(", "));
    let (kept, hits) = wayfinder_ops::conv::prepared::stats();
    println!("  inference weights prepared once: {kept} kept, {hits} uses of kept ones");
    Ok(())
}

pub fn train(args: &TrainDetectorArgs, device: DeviceChoice, ranks: &Ranks) -> Result<()> {
    use crate::detector::training::{DetectorPaths, train};
    let paths = DetectorPaths {
        config: args.config.clone(),
        coco: args.coco.clone(),
        images: args.images.clone(),
        out: args.out.clone(),
    };
    let progress = super::progress::for_rank(ranks);
    let metrics = train(
        &paths,
        &device.device()?,
        args.resume,
        args.stop_after,
        progress.as_ref(),
        ranks,
    )?;
    if let Some(m) = metrics.last().filter(|_| ranks.is_root()) {
        println!(
            "train-detector: step {}: loss {:.4}; model {}, curves {}",
            m.step,
            m.total,
            args.out.join("model.bpk").display(),
            args.out.join("curves.png").display()
        );
    }
    Ok(())
}

pub fn eval(args: &EvalDetectorArgs, device: DeviceChoice, ranks: &Ranks) -> Result<()> {
    let mut shard = None;
    let ranks = super::Shard::or_job(args.shard, ranks, args.out.as_deref(), &mut shard)?;
    let (cfg, model) = load_model(&args.config, &args.weights, device)?;
    let parts_dir = super::parts_dir(args.out.as_deref());
    let scores = crate::detector::training::eval(
        &cfg,
        &model,
        &crate::detector::training::EvalSet {
            coco: &args.coco,
            images: &args.images,
            limit: args.limit,
            degrade: args.degrade,
        },
        super::progress::for_rank(ranks).as_ref(),
        &crate::parallel::Split {
            ranks,
            parts_dir: &parts_dir,
        },
    )?;
    let Some(scores) = scores else {
        super::shard_done("eval-detector", ranks);
        return Ok(());
    };
    let (boxes, masks, n) = (&scores.boxes, &scores.masks, scores.images);
    // Per category with ground truth in the set (pycocotools: -1 where a category has none).
    let per_class: Vec<_> = boxes
        .per_category
        .iter()
        .zip(&masks.per_category)
        .filter(|(b, _)| b.ap50 > -1.0)
        .map(|(b, m)| {
            let name = scores
                .categories
                .get(&b.category_id)
                .cloned()
                .unwrap_or_default();
            (name, b, m)
        })
        .collect();
    let summary = serde_json::json!({
        "images": n,
        "bbox": boxes.stats,
        "segm": masks.stats,
        "per_class": per_class.iter().map(|(name, b, m)| serde_json::json!({
            "category_id": b.category_id,
            "name": name,
            "box_ap": b.ap,
            "box_ap50": b.ap50,
            "mask_ap": m.ap,
            "mask_ap50": m.ap50,
        })).collect::<Vec<_>>(),
    });
    if let Some(out) = &args.out {
        crate::io::write_json(out, &summary)?;
    }
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "{n} images: box AP {:.3} (AP50 {:.3}, AP75 {:.3}); mask AP {:.3} (AP50 {:.3}, AP75 {:.3})",
            boxes.ap(),
            boxes.ap50(),
            boxes.ap75(),
            masks.ap(),
            masks.ap50(),
            masks.ap75()
        );
        println!(
            "{:<16} {:>7} {:>9} {:>8} {:>10}",
            "class", "box AP", "box AP50", "mask AP", "mask AP50"
        );
        for (name, b, m) in &per_class {
            println!(
                "{name:<16} {:>7.3} {:>9.3} {:>8.3} {:>10.3}",
                b.ap, b.ap50, m.ap, m.ap50
            );
        }
    }
    Ok(())
}

/// One training step of `cfg` on a random image with three random objects.
fn bench_train(
    cfg: &MaskRcnnConfig,
    h: usize,
    w: usize,
    repeat: usize,
    device: DeviceChoice,
) -> Result<()> {
    use burn::optim::momentum::MomentumConfig;
    use burn::optim::{GradientsParams, SgdConfig};
    use rand::{Rng, SeedableRng};
    let dev = device.device()?.autodiff();
    dev.seed(0);
    let mut model =
        crate::detector::training::freeze_layers(damped(cfg, &dev), cfg.trainable_layers);
    let mut optim = SgdConfig::new()
        .with_momentum(Some(MomentumConfig {
            momentum: 0.9,
            dampening: 0.0,
            nesterov: false,
        }))
        .init();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let img = Chw {
        data: (0..3 * h * w).map(|_| rng.random::<f32>()).collect(),
        height: h,
        width: w,
    };
    let boxes: Vec<[f32; 4]> = vec![
        [40.0, 50.0, 200.0, 220.0],
        [300.0, 100.0, 520.0, 400.0],
        [100.0, 300.0, 180.0, 460.0],
    ];
    let masks = boxes
        .iter()
        .map(|b| {
            (0..h * w)
                .map(|i| {
                    let (x, y) = ((i % w) as f32, (i / w) as f32);
                    f32::from(u8::from(x >= b[0] && x < b[2] && y >= b[1] && y < b[3]))
                })
                .collect()
        })
        .collect();
    let target = crate::detector::losses::Target {
        boxes,
        labels: vec![1, 2, 3],
        masks,
        height: h,
        width: w,
    };
    let (data, padded, size) = crate::detector::transform::prepare(
        &img,
        cfg.image_mean,
        cfg.image_std,
        cfg.min_size,
        cfg.max_size,
        32,
    );
    // Per repetition: forward (to the summed loss), backward, optimiser step, whole step.
    let mut times: [Vec<f64>; 4] = Default::default();
    for i in 0..=repeat.max(1) {
        let t = Instant::now();
        let l = model.losses(
            cfg,
            data.clone(),
            padded,
            size,
            &target,
            crate::detector::losses::Sampling::Random(&mut rng),
        );
        let total = l.total();
        let _ = total.to_data();
        let forward = t.elapsed().as_secs_f64();
        let grads = total.backward();
        let backward = t.elapsed().as_secs_f64();
        let grads = GradientsParams::from_grads(grads, &model);
        model = optim.step(0.001, model, grads);
        let _ = model.rpn.head.conv.weight.val().into_data();
        let step = t.elapsed().as_secs_f64();
        if i > 0 {
            let parts = [forward, backward - forward, step - backward, step];
            for (v, p) in times.iter_mut().zip(parts) {
                v.push(p);
            }
        }
    }
    let [forward, backward, optimiser, step] = times.map(|v| median(&v) * 1e3);
    println!(
        "mask r-cnn training step ({}, {h}x{w}, trainable_layers {}, {} threads): {step:.0} ms \
         (forward {forward:.0}, backward {backward:.0}, optimiser {optimiser:.0})",
        device.name(),
        cfg.trainable_layers,
        rayon::current_num_threads(),
    );
    Ok(())
}

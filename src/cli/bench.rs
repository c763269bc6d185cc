//! `bench`: speed measurements (never in tests). Each prints its own rounds; compare runs made
//! side by side in one session (absolute times drift between hours).

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::{detect, nmt};
use crate::detector::load::load_folder;
use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::mapper::MapperConfig;
use crate::mapper::pipeline::{MapRequest, Objects, map_scan};
use crate::progress::Silent;
use crate::stats::median_ms;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// SIFT detect + describe of A, and ratio matching of A's descriptors against B's.
    Sift(BenchSiftArgs),
    /// Mapping time per viewpoint of a scan through the real pipeline, by stage, for the thesis's
    /// rule and ours.
    Map(BenchMapArgs),
    /// One encoder-decoder training step and one greedy decode of a random batch.
    Nmt(nmt::BenchNmtArgs),
    /// Mask R-CNN inference on one random image: backbone + FPN, and end to end.
    Detector(detect::BenchDetectorArgs),
    /// f32 matrix products of this project's shapes: our kernel (crates/gemm) against the `gemm`
    /// crate's, on one thread and on all.
    Gemm(BenchGemmArgs),
}

#[derive(Debug, Args)]
pub struct BenchGemmArgs {
    /// Products as MxNxK, each optionally followed by t (lhs stored transposed) and/or u (rhs
    /// stored transposed), e.g. 64x1536x512u. Default: the shapes of
    /// `scripts/reference/bench_gemm_torch.py`.
    #[arg(long, value_delimiter = ',')]
    pub shapes: Vec<String>,
    /// Timed repetitions (the fastest is reported).
    #[arg(long, default_value_t = 7)]
    pub repeat: usize,
}

#[derive(Debug, Args)]
pub struct BenchMapArgs {
    /// Scans folder (Matterport layout).
    #[arg(long)]
    pub scans: PathBuf,
    /// Scan id.
    #[arg(long)]
    pub scan: String,
    /// Take the objects from Mask R-CNN on every view with this detector folder (config.json and
    /// its weights) instead of the scan's annotations.
    #[arg(long)]
    pub detector: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct BenchSiftArgs {
    /// The image to detect and describe.
    pub a: PathBuf,
    /// A second image to match against.
    pub b: PathBuf,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 10)]
    pub repeat: usize,
}

pub fn run(command: &BenchCommand, device: DeviceChoice) -> Result<()> {
    match command {
        BenchCommand::Sift(args) => bench_sift(args),
        BenchCommand::Map(args) => bench_map(args, device),
        BenchCommand::Nmt(args) => nmt::bench(args, device),
        BenchCommand::Detector(args) => detect::bench(args, device),
        BenchCommand::Gemm(args) => bench_gemm(args),
    }
}

/// The products `bench gemm` times by default (`scripts/reference/bench_gemm_torch.py` times the
/// same): the instruction generator's step (batch 64, hidden 512, vocabulary 3000, and the
/// transposed products of its backward) and ResNet convolutions as im2col products.
pub const GEMM_SHAPES: &str = "1024x1024x1024,64x1536x512,64x1536x512u,512x1536x64t,1920x3000x512,1920x512x3000u,512x3000x1920t,256x19200x576u,256x196x2304u";

fn bench_gemm(args: &BenchGemmArgs) -> Result<()> {
    use wayfinder_ops::matmul::{Kernel, best_seconds};
    let shapes: Vec<String> = if args.shapes.is_empty() {
        GEMM_SHAPES.split(',').map(str::to_string).collect()
    } else {
        args.shapes.clone()
    };
    println!(
        "f32 products, GFLOP/s (best of {}); own kernel on this CPU: {}",
        args.repeat,
        gemm::own_f32_kernel()
    );
    for spec in &shapes {
        let bad = || Error::Invalid(format!("bench gemm: {spec:?} is not MxNxK[t][u]"));
        let dims: &str = spec.trim_end_matches(['t', 'u']);
        let flags = &spec[dims.len()..];
        let d: Vec<usize> = dims
            .split('x')
            .map(|v| v.parse().map_err(|_| bad()))
            .collect::<Result<_>>()?;
        let [m, n, k] = d[..] else { return Err(bad()) };
        let transposed = (flags.contains('t'), flags.contains('u'));
        let mut line = format!("{spec:>18}:");
        for (threads, parallel) in [(1, false), (rayon::current_num_threads(), true)] {
            for (name, kernel) in [("gemm crate", Kernel::GemmCrate), ("ours", Kernel::Ours)] {
                let best = best_seconds([m, n, k], transposed, kernel, parallel, args.repeat);
                let gflops = 2.0 * (m * n * k) as f64 / best / 1e9;
                line.push_str(&format!(" {threads}T {name} {gflops:.1},"));
            }
        }
        println!("{}", line.trim_end_matches(','));
    }
    Ok(())
}

fn bench_sift(args: &BenchSiftArgs) -> Result<()> {
    let params = crate::sift::SiftParams::default();
    let pa = crate::sift::load_plane(&args.a)?;
    let pb = crate::sift::load_plane(&args.b)?;
    let (ka, da) = crate::sift::detect_and_compute(&pa, &params)?;
    let (_, db) = crate::sift::detect_and_compute(&pb, &params)?;
    let detect = median_ms(args.repeat, || {
        crate::sift::detect_and_compute(&pa, &params)
    });
    let good = crate::sift::matching::ratio_matches(&da, &db, 0.7).len();
    let matching = median_ms(args.repeat, || {
        crate::sift::matching::ratio_matches(&da, &db, 0.7)
    });
    println!(
        "wayfinder threads={} {}x{} keypoints={} detect+describe_ms={detect:.1} match_ms={matching:.1} ({}x{} descriptors, {good} good)",
        rayon::current_num_threads(),
        pa.width,
        pa.height,
        ka.len(),
        da.len(),
        db.len()
    );
    Ok(())
}

/// Maps the scan with the thesis's rule and with ours through the real pipeline (nothing cached)
/// and prints each stage's time per viewpoint.
fn bench_map(args: &BenchMapArgs, device: DeviceChoice) -> Result<()> {
    let detector = match &args.detector {
        Some(dir) => Some(load_folder(dir, None, None, &device.device()?)?),
        None => None,
    };
    for (name, config) in [
        ("thesis's rule", MapperConfig::default()),
        ("our rule", MapperConfig::ours()),
    ] {
        let objects = match &detector {
            Some(d) => Objects::detected_by(d, 0.5),
            None => Objects::Annotations,
        };
        let request = MapRequest {
            scans: &args.scans,
            scan: &args.scan,
            objects,
            config: &config,
            cache: false,
        };
        let outcome = map_scan(&request, &Silent)?;
        let n = outcome.viewpoints.len().max(1) as f64;
        let s = outcome.seconds;
        println!(
            "{name}: {} viewpoints, {} candidate pairs, {} edges, threads={}; per viewpoint: objects ({}) {:.1} ms, features (skybox, 8 views, {}) {:.1} ms, decisions {:.2} ms",
            outcome.viewpoints.len(),
            outcome.decisions.len(),
            outcome.edges(),
            rayon::current_num_threads(),
            if detector.is_some() {
                "Mask R-CNN"
            } else {
                "annotations"
            },
            s.objects / n * 1e3,
            features_used(&config),
            s.features / n * 1e3,
            s.decide / n * 1e3,
        );
    }
    Ok(())
}

/// The per-viewpoint features a rule computes.
fn features_used(config: &MapperConfig) -> &'static str {
    match (config.use_sift, config.use_floor) {
        (true, true) => "SIFT, floor map",
        (true, false) => "SIFT",
        (false, true) => "floor map",
        (false, false) => "nothing else",
    }
}

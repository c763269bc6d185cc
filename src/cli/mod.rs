//! The command line: argument definitions (clap derive), a file per command family, each parsing
//! its arguments, calling the library and printing. Progress from the library is drawn by
//! [`progress::Bars`].

use clap::{Parser, Subcommand};

mod bench;
mod demo;
mod detect;
pub mod guide;
mod map;
mod nmt;
pub mod progress;
mod sift;
mod tagger;
mod world;

use crate::device::DeviceChoice;
use crate::error::Result;

/// Robotic mapping and guiding users through natural language instructions.
#[derive(Debug, Parser)]
#[command(name = "wayfinder", version, about)]
pub struct Cli {
    /// Compute device for the neural networks.
    #[arg(long, global = true, value_enum, default_value_t = DeviceChoice::Flex)]
    pub device: DeviceChoice,
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The main job on the built-in default: generate a house, map it, score the map and guide
    /// through it.
    Demo(demo::DemoArgs),
    /// Generate procedural houses written exactly as Matterport3D scans are.
    World(world::WorldArgs),
    /// Cut perspective views from a scan's skybox faces.
    Views(world::ViewsArgs),
    /// Map a scan: a reachability graph from its images, in Matterport's connectivity format.
    Map(map::MapArgs),
    /// Score a predicted graph against the ground truth.
    EvalMap(map::EvalMapArgs),
    /// The shape of navigation graphs: edge lengths, spacing, climbs, storeys (one column per
    /// file or folder).
    GraphStats(map::GraphStatsArgs),
    /// Our free-floor test of two viewpoints: the share of differing points, and a picture of both
    /// floor maps with the walk.
    FloorPair(map::FloorPairArgs),
    /// Train the part-of-speech tagger (averaged perceptron) on UD English EWT.
    TrainTagger(tagger::TrainTaggerArgs),
    /// Train the instruction generator (GRU encoder-decoder) on R2R.
    TrainNmt(nmt::TrainNmtArgs),
    /// Write the instruction for a keyword phrase.
    Translate(nmt::TranslateArgs),
    /// Score an instruction model on an R2R split (BLEU-1, BLEU-4, perplexity).
    EvalNmt(nmt::EvalNmtArgs),
    /// Guide from a start to a goal viewpoint: path, keywords and an English instruction.
    Guide(guide::GuideArgs),
    /// Guide random start/goal pairs and measure the instructions and the latency.
    EvalGuide(guide::EvalGuideArgs),
    /// Detect objects (Mask R-CNN): boxes, classes, scores and masks.
    Detect(detect::DetectArgs),
    /// Train Mask R-CNN on COCO-format data.
    TrainDetector(detect::TrainDetectorArgs),
    /// COCO box and mask AP of a detector on COCO-format data.
    EvalDetector(detect::EvalDetectorArgs),
    /// Detect SIFT keypoints and descriptors in an image.
    Sift(sift::SiftArgs),
    /// Count the SIFT matches of two images that pass Lowe's ratio test.
    SiftMatch(sift::SiftMatchArgs),
    /// Benchmarks (speed is measured here, never in tests).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Check the compute device with a small tensor computation.
    Info,
}

/// `WIDTHxHEIGHT`, e.g. `640x480`.
fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or("expected WIDTHxHEIGHT, e.g. 640x480")?;
    let w = w.parse().map_err(|_| format!("bad width `{w}`"))?;
    let h = h.parse().map_err(|_| format!("bad height `{h}`"))?;
    Ok((w, h))
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    if let Some(n) = cli.threads {
        // Fails only when the pool already exists (e.g. a second call in tests): keep it then.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global();
    }
    match cli.command {
        Command::Demo(args) => demo::demo(&args, cli.device),
        Command::World(args) => world::world_cmd(&args),
        Command::Views(args) => world::views_cmd(&args),
        Command::Map(args) => map::map_cmd(&args, cli.device),
        Command::EvalMap(args) => map::eval_map_cmd(&args),
        Command::GraphStats(args) => map::graph_stats_cmd(&args),
        Command::FloorPair(args) => map::floor_pair(&args),
        Command::TrainTagger(args) => tagger::train_tagger(&args),
        Command::TrainNmt(args) => nmt::train(&args, cli.device),
        Command::Translate(args) => nmt::translate(&args, cli.device),
        Command::EvalNmt(args) => nmt::eval(&args, cli.device),
        Command::Guide(args) => guide::guide(&args, cli.device),
        Command::EvalGuide(args) => guide::eval_guide(&args, cli.device),
        Command::Sift(args) => sift::sift_cmd(&args),
        Command::SiftMatch(args) => sift::sift_match_cmd(&args),
        Command::Bench(command) => bench::run(&command, cli.device),
        Command::Detect(args) => detect::detect(&args, cli.device),
        Command::TrainDetector(args) => detect::train(&args, cli.device),
        Command::EvalDetector(args) => detect::eval(&args, cli.device),
        Command::Info => {
            let sum = crate::device::check_device(cli.device)?;
            println!("device {}: ok (2x2 matmul sum {sum})", cli.device.name());
            println!("threads: {}", rayon::current_num_threads());
            Ok(())
        }
    }
}

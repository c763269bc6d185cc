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

/// `--shard K/N`: shard K (from 0) of a job array of N.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub k: usize,
    pub n: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let bad = || format!("`{s}`: expected K/N with 0 <= K < N, e.g. 0/4");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k >= n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }
}

impl Shard {
    /// The ranks batch work splits over: this shard's place when `shard` is given (kept in
    /// `slot`), else the job's `ranks`.
    fn or_job<'a>(
        shard: Option<Shard>,
        ranks: &'a crate::parallel::Ranks,
        out: Option<&std::path::Path>,
        slot: &'a mut Option<crate::parallel::Ranks>,
    ) -> Result<&'a crate::parallel::Ranks> {
        match shard {
            Some(s) => Ok(slot.insert(s.ranks(ranks, out)?)),
            None => Ok(ranks),
        }
    }

    /// This shard's place, checked: a job array's shards leave their parts beside `out`, and
    /// under mpirun the ranks split the work without it.
    fn ranks(
        self,
        mpi: &crate::parallel::Ranks,
        out: Option<&std::path::Path>,
    ) -> Result<crate::parallel::Ranks> {
        if mpi.is_mpi() {
            return Err(crate::Error::Invalid(
                "--shard is for job arrays: under mpirun the ranks split the work by themselves"
                    .into(),
            ));
        }
        if out.is_none() && self.n > 1 {
            return Err(crate::Error::Invalid(
                "--shard needs --out: the shards leave their parts beside it and the last one merges them"
                    .into(),
            ));
        }
        crate::parallel::Ranks::shard(self.k, self.n)
    }
}

/// Where the shards of a job array writing `out` leave their parts: `<out>.parts/`.
fn parts_dir(out: Option<&std::path::Path>) -> std::path::PathBuf {
    let mut p = out
        .unwrap_or(std::path::Path::new("wayfinder"))
        .as_os_str()
        .to_owned();
    p.push(".parts");
    p.into()
}

/// What a shard that did not merge says (an MPI rank other than the root says nothing).
fn shard_done(command: &str, ranks: &crate::parallel::Ranks) {
    if ranks.is_shard() {
        println!(
            "{command}: shard {}/{} done; the last shard to finish merges the parts",
            ranks.rank(),
            ranks.size()
        );
    }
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

/// Runs a parsed command line. Call it once, from the main thread: that thread becomes one of
/// the global thread pool's workers for the rest of the process.
pub fn run(cli: Cli) -> Result<()> {
    // The main thread is one of the pool's workers: with one thread the work runs inline
    // instead of being handed to a worker that the main thread waits for (a wake-up per
    // operation; `bench detector --train --threads 1` steps 1.4x faster inline), and with n
    // threads n of them work. The default size is rayon's (RAYON_NUM_THREADS, else the cores).
    // So nothing may hand the pool work from another thread, or with `rayon::spawn`, and then
    // wait for it outside rayon: with one thread that work would run only when the main thread
    // next calls into rayon (nothing does today; Burn and gemm use par_iter from the caller).
    let mut pool = rayon::ThreadPoolBuilder::new().use_current_thread();
    if let Some(n) = cli.threads {
        pool = pool.num_threads(n.max(1));
    }
    let _ = pool.build_global();
    // Under mpirun or srun: this process's rank (MPI initialised here, finalised on return).
    let ranks = crate::parallel::Ranks::from_env()?;
    let result = command(cli.command, cli.device, &ranks);
    if let Err(e) = &result
        && ranks.is_mpi()
    {
        // The other ranks would wait for this one in their next collective: end the job.
        eprintln!("Error on rank {} of {}: {e}", ranks.rank(), ranks.size());
        ranks.abort(1);
    }
    result
}

fn command(command: Command, device: DeviceChoice, ranks: &crate::parallel::Ranks) -> Result<()> {
    match command {
        Command::Demo(args) => demo::demo(&args, device),
        Command::World(args) => world::world_cmd(&args),
        Command::Views(args) => world::views_cmd(&args),
        Command::Map(args) => map::map_cmd(&args, device, ranks),
        Command::EvalMap(args) => map::eval_map_cmd(&args),
        Command::GraphStats(args) => map::graph_stats_cmd(&args),
        Command::FloorPair(args) => map::floor_pair(&args),
        Command::TrainTagger(args) => tagger::train_tagger(&args),
        Command::TrainNmt(args) => nmt::train(&args, device, ranks),
        Command::Translate(args) => nmt::translate(&args, device),
        Command::EvalNmt(args) => nmt::eval(&args, device, ranks),
        Command::Guide(args) => guide::guide(&args, device),
        Command::EvalGuide(args) => guide::eval_guide(&args, device),
        Command::Sift(args) => sift::sift_cmd(&args),
        Command::SiftMatch(args) => sift::sift_match_cmd(&args),
        Command::Bench(command) => bench::run(&command, device),
        Command::Detect(args) => detect::detect(&args, device),
        Command::TrainDetector(args) => detect::train(&args, device, ranks),
        Command::EvalDetector(args) => detect::eval(&args, device, ranks),
        Command::Info => {
            let sum = crate::device::check_device(device)?;
            println!("device {}: ok (2x2 matmul sum {sum})", device.name());
            // The main thread is worker 0 of the pool (`run`): a parallel operation's work
            // runs on it too, inline when there is one thread.
            let main_works = rayon::current_thread_index() == Some(0);
            println!(
                "threads: {}{}",
                rayon::current_num_threads(),
                if main_works {
                    ", the main thread one of them"
                } else {
                    ""
                }
            );
            Ok(())
        }
    }
}

//! The command line: argument definitions (clap derive) and the dispatch to the library.

use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

mod detect;
pub mod guide;
mod nmt;

use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::matterport::{self, ScansDir};
use crate::views::{self, Skybox, ViewSpec};
use crate::world::{self, House, WorldConfig};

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
    Demo(DemoArgs),
    /// Generate procedural houses written exactly as Matterport3D scans are.
    World(WorldArgs),
    /// Cut perspective views from a scan's skybox faces.
    Views(ViewsArgs),
    /// Map a scan: a reachability graph from its images, in Matterport's connectivity format.
    Map(MapArgs),
    /// Score a predicted graph against the ground truth.
    EvalMap(EvalMapArgs),
    /// Our free-floor test of two viewpoints: the share of differing points, and a picture of both
    /// floor maps with the walk.
    FloorPair(FloorPairArgs),
    /// Train the part-of-speech tagger (averaged perceptron) on UD English EWT.
    TrainTagger(TrainTaggerArgs),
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
    Sift(SiftArgs),
    /// Count the SIFT matches of two images that pass Lowe's ratio test.
    SiftMatch(SiftMatchArgs),
    /// Benchmarks (speed is measured here, never in tests).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Check the compute device with a small tensor computation.
    Info,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output folder.
    #[arg(long, default_value = "wayfinder-demo")]
    pub out: PathBuf,
    /// Seed of the generated house.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Routes to guide through the mapped house.
    #[arg(long, default_value_t = 1)]
    pub routes: usize,
    /// The instruction model folder.
    #[arg(long, default_value = "models/nmt")]
    pub nmt: PathBuf,
    /// The house generator's settings (default: configs/world.json's values).
    #[arg(long)]
    pub world_config: Option<PathBuf>,
    /// The mapper's settings (default: our rule, configs/mapper_ours.json's values;
    /// configs/mapper.json is the thesis's, which leaves the default house in pieces).
    #[arg(long)]
    pub map_config: Option<PathBuf>,
    /// Where the mapper and the guide take the views' objects from: a detector (`--detector`, the
    /// shipped one by default) or the generated house's annotations (the oracle).
    #[arg(long, value_enum, default_value_t = ObjectSource::Detector)]
    pub objects: ObjectSource,
    /// The detector folder (config.json and model.bpk).
    #[arg(long, default_value = "models/detector")]
    pub detector: PathBuf,
}

#[derive(Debug, Args)]
pub struct WorldArgs {
    /// Scans folder to write (Matterport layout).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed: the same seed writes the same houses.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of houses.
    #[arg(long, default_value_t = 1)]
    pub houses: usize,
    /// Generator settings (JSON, see configs/world.json); the flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Fewest rooms per house.
    #[arg(long)]
    pub min_rooms: Option<usize>,
    /// Most rooms per house.
    #[arg(long)]
    pub max_rooms: Option<usize>,
    /// Side of each skybox face in pixels.
    #[arg(long)]
    pub face_size: Option<u32>,
    /// Width and height of the annotated views, e.g. 640x480.
    #[arg(long, value_parser = parse_size)]
    pub view_size: Option<(u32, u32)>,
    /// Longest ground-truth edge in metres.
    #[arg(long)]
    pub max_edge: Option<f32>,
    /// Skip the annotated views (skyboxes and graph only).
    #[arg(long)]
    pub no_views: bool,
}

#[derive(Debug, Args)]
pub struct ViewsArgs {
    /// Scans folder (Matterport layout).
    #[arg(long)]
    pub scans: PathBuf,
    /// Scan id.
    #[arg(long)]
    pub scan: String,
    /// Only this viewpoint (default: every viewpoint of the scan).
    #[arg(long)]
    pub viewpoint: Option<String>,
    /// Output folder for `{viewpoint}_{index}.jpg`.
    #[arg(long)]
    pub out: PathBuf,
    /// View width in pixels.
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// View height in pixels.
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 60.0)]
    pub vfov: f64,
    /// Number of headings, evenly spaced from heading 0.
    #[arg(long, default_value_t = 8)]
    pub headings: usize,
    /// Elevation in degrees.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub elevation: f64,
}

/// Where the mapper takes each view's objects from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectSource {
    /// The scan's COCO annotations of its views (`{scan}/views_coco.json`): the oracle.
    Annotations,
    /// Mask R-CNN on every view (`--detector`); the detections are written to
    /// `{scan}/views_detected.json` and reused while the detector and the scan are unchanged.
    Detector,
}

#[derive(Debug, Args)]
pub struct FloorPairArgs {
    /// Scans folder (Matterport layout).
    #[arg(long)]
    pub scans: PathBuf,
    /// Scan id.
    #[arg(long)]
    pub scan: String,
    /// The two viewpoints: ids, or indices in the connectivity file.
    #[arg(num_args = 2, required = true)]
    pub viewpoints: Vec<String>,
    /// Mapper settings (JSON; default: our rule, configs/mapper_ours.json's values).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The picture: both floor maps (north up), the walk's points green where they agree, red where not.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct MapArgs {
    /// Scans folder (Matterport layout).
    #[arg(long)]
    pub scans: PathBuf,
    /// Scan id.
    #[arg(long)]
    pub scan: String,
    /// Object source: a detector (the shipped demo detector by default; a real scan has no
    /// annotations) or the scan's annotations (the oracle of generated houses, for experiments).
    #[arg(long, value_enum, default_value_t = ObjectSource::Detector)]
    pub objects: ObjectSource,
    /// The detector folder for `--objects detector`: config.json and model.bpk (ours) or
    /// model.safetensors / model.pth (torchvision's key names).
    #[arg(long, default_value = "models/detector")]
    pub detector: PathBuf,
    /// The detector's configuration, instead of `--detector`'s config.json.
    #[arg(long)]
    pub detector_config: Option<PathBuf>,
    /// The detector's weights, instead of `--detector`'s model file.
    #[arg(long)]
    pub detector_weights: Option<PathBuf>,
    /// Detections below this score are not objects.
    #[arg(long, default_value_t = 0.5)]
    pub score: f32,
    /// Mapper settings (JSON, see configs/mapper.json).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output connectivity JSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Also draw the map: predicted edges green where the scan's own graph has them, red where not,
    /// missing true edges dashed.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Also write every candidate pair's decision (JSON: the two viewpoint ids, their distance,
    /// the object similarities and SIFT matches in both directions, the free-floor test's share of
    /// differing points, navigable or not, and joined or not by `connect_components`).
    #[arg(long)]
    pub decisions: Option<PathBuf>,
    /// Recompute the SIFT features and floor maps instead of reading the cache.
    #[arg(long)]
    pub no_cache: bool,
}

#[derive(Debug, Args)]
pub struct EvalMapArgs {
    /// The predicted connectivity JSON.
    #[arg(long, required_unless_present = "distance_rule")]
    pub pred: Option<PathBuf>,
    /// The ground-truth connectivity JSON (with --distance-rule: a file, or a folder of them).
    #[arg(long)]
    pub truth: PathBuf,
    /// Instead of --pred, score the distance rule alone (thesis condition 1) at this distance (m),
    /// computed from the truth's poses.
    #[arg(long, conflicts_with = "pred")]
    pub distance_rule: Option<f64>,
    /// Random start/goal pairs for the traversability measure (the thesis: 30).
    #[arg(long, default_value_t = 30)]
    pub paths: usize,
    /// Seed of those pairs.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the scores as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TrainTaggerArgs {
    /// The UD English EWT folder (en_ewt-ud-{train,dev,test}.conllu).
    #[arg(long)]
    pub ewt: PathBuf,
    /// Output model (JSON).
    #[arg(long, default_value = "models/tagger.json")]
    pub out: PathBuf,
    /// Training passes.
    #[arg(long, default_value_t = 8)]
    pub iterations: usize,
    /// Shuffling seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Args)]
pub struct SiftArgs {
    /// The image.
    pub image: PathBuf,
    /// Output JSON: {"keypoints": [...], "descriptors": [[u8; 128], ...]}.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct SiftMatchArgs {
    /// The query image.
    pub a: PathBuf,
    /// The train image.
    pub b: PathBuf,
    /// Lowe's ratio (thesis: 0.7).
    #[arg(long, default_value_t = 0.7)]
    pub ratio: f32,
    /// Print the matched pairs as JSON instead of the count.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// SIFT detect + describe of A, and ratio matching of A's descriptors against B's.
    Sift(BenchSiftArgs),
    /// Mapping time per viewpoint of a scan, split into views, objects, SIFT and matching.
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
    /// stored transposed), e.g. 64x1536x512u. Default: the shapes of `scripts/bench_gemm_torch.py`.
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
    /// Scan id (its views' annotations are the object source).
    #[arg(long)]
    pub scan: String,
    /// Also time Mask R-CNN on every view with this detector folder (config.json, model.bpk).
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

fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or("expected WIDTHxHEIGHT, e.g. 640x480")?;
    let w = w.parse().map_err(|_| format!("bad width `{w}`"))?;
    let h = h.parse().map_err(|_| format!("bad height `{h}`"))?;
    Ok((w, h))
}

/// A progress bar with wayfinder's style.
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>12} [{bar:40.cyan/blue}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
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
        Command::Demo(args) => demo(&args, cli.device),
        Command::World(args) => world_cmd(&args),
        Command::Views(args) => views_cmd(&args),
        Command::Map(args) => map_cmd(&args, cli.device),
        Command::EvalMap(args) => eval_map_cmd(&args),
        Command::FloorPair(args) => floor_pair(&args),
        Command::TrainTagger(args) => train_tagger(&args),
        Command::TrainNmt(args) => nmt::train(&args, cli.device),
        Command::Translate(args) => nmt::translate(&args, cli.device),
        Command::EvalNmt(args) => nmt::eval(&args, cli.device),
        Command::Guide(args) => guide::guide(&args, cli.device),
        Command::EvalGuide(args) => guide::eval_guide(&args, cli.device),
        Command::Sift(args) => sift_cmd(&args),
        Command::SiftMatch(args) => sift_match_cmd(&args),
        Command::Bench(BenchCommand::Sift(args)) => bench_sift(&args),
        Command::Bench(BenchCommand::Map(args)) => bench_map(&args, cli.device),
        Command::Bench(BenchCommand::Nmt(args)) => nmt::bench(&args, cli.device),
        Command::Bench(BenchCommand::Detector(args)) => detect::bench(&args, cli.device),
        Command::Bench(BenchCommand::Gemm(args)) => bench_gemm(&args),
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

fn world_config(args: &WorldArgs) -> Result<WorldConfig> {
    let mut config: WorldConfig = match &args.config {
        Some(path) => crate::io::read_json(path)?,
        None => WorldConfig::default(),
    };
    if let Some(v) = args.min_rooms {
        config.min_rooms = v;
        config.max_rooms = config.max_rooms.max(v);
    }
    if let Some(v) = args.max_rooms {
        config.max_rooms = v;
        config.min_rooms = config.min_rooms.min(v);
    }
    if let Some(v) = args.face_size {
        config.face_size = v;
    }
    if let Some((w, h)) = args.view_size {
        config.view_width = w;
        config.view_height = h;
    }
    if let Some(v) = args.max_edge {
        config.max_edge = v;
    }
    if args.no_views {
        config.views = false;
    }
    config.validate()?;
    Ok(config)
}

/// Generates and writes houses; returns their summaries.
pub fn generate_world(
    out: &Path,
    seed: u64,
    houses: usize,
    config: &WorldConfig,
) -> Result<Vec<world::HouseSummary>> {
    if houses == 0 {
        return Err(Error::Invalid("--houses must be at least 1".into()));
    }
    let mut summaries = Vec::new();
    for index in 0..houses {
        let house = House::generate(seed, index, config);
        let bar = progress(house.viewpoints.len() as u64, &house.scan);
        let summary = world::write_house(&house, out, config, &bar)?;
        bar.finish_and_clear();
        eprintln!(
            "{}: {} rooms, {} viewpoints, {} edges, {} objects, {} annotations -> {}",
            summary.scan,
            summary.rooms,
            summary.viewpoints,
            summary.edges,
            summary.objects,
            summary.annotations,
            summary.dir.display()
        );
        summaries.push(summary);
    }
    Ok(summaries)
}

fn world_cmd(args: &WorldArgs) -> Result<()> {
    let config = world_config(args)?;
    generate_world(&args.out, args.seed, args.houses, &config)?;
    Ok(())
}

fn demo(args: &DemoArgs, device: DeviceChoice) -> Result<()> {
    let config: WorldConfig = match &args.world_config {
        Some(p) => crate::io::read_json(p)?,
        None => WorldConfig::default(),
    };
    let summaries = generate_world(&args.out, args.seed, 1, &config)?;
    let s = &summaries[0];
    println!("generated house {} in {}", s.scan, args.out.display());
    println!(
        "  floor plan and ground-truth graph: {}",
        s.dir.join("floorplan.png").display()
    );
    println!(
        "  skybox faces:                      {}",
        s.dir.join("matterport_skybox_images").display()
    );
    println!(
        "  8 views per viewpoint:             {}",
        s.dir.join("views").display()
    );
    println!(
        "  object ground truth (COCO):        {}",
        s.dir.join("views_coco.json").display()
    );
    let truth = ScansDir::new(&args.out).connectivity_path(&s.scan);
    println!("  navigation graph:                  {}", truth.display());
    // Map it and score the map.
    let map = MapArgs {
        scans: args.out.clone(),
        scan: s.scan.clone(),
        objects: args.objects,
        detector: args.detector.clone(),
        detector_config: None,
        detector_weights: None,
        score: 0.5,
        config: args.map_config.clone(),
        out: args.out.join(format!("{}_map.json", s.scan)),
        png: Some(args.out.join(format!("{}_map.png", s.scan))),
        decisions: None,
        no_cache: false,
    };
    let (rule, name): (crate::mapper::MapperConfig, String) = match &args.map_config {
        Some(p) => (
            crate::mapper::MapperConfig::read(p)?,
            format!("the rule of {}", p.display()),
        ),
        None => (
            crate::mapper::MapperConfig::ours(),
            "our rule (configs/mapper_ours.json; the thesis's: --map-config configs/mapper.json)"
                .into(),
        ),
    };
    println!("mapping with {name}");
    map_with(&map, &rule, device)?;
    eval_map_cmd(&EvalMapArgs {
        pred: Some(map.out.clone()),
        truth,
        distance_rule: None,
        paths: 30,
        seed: args.seed,
        json: false,
    })?;
    demo_routes(args, &s.scan, &map.out, device)
}

/// The demo's guiding: start viewpoints drawn with the seed, each goal the farthest viewpoint on the
/// map, the instruction printed and the route drawn.
fn demo_routes(args: &DemoArgs, scan: &str, map: &Path, device: DeviceChoice) -> Result<()> {
    use rand::{Rng, SeedableRng};
    let viewpoints = matterport::read_connectivity(map)?;
    let detected = args
        .out
        .join(scan)
        .join(crate::mapper::detect::DETECTIONS_FILE);
    let objects_file = (args.objects == ObjectSource::Detector).then_some(detected.as_path());
    let (objects, spec) = guide::load_objects(&args.out, scan, objects_file)?;
    let translator =
        crate::nmt::train::Translator::load(&guide::resolve_shipped(&args.nmt), &device.device()?)?;
    let scans = ScansDir::new(&args.out);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let starts: Vec<usize> = (0..viewpoints.len())
        .filter(|&i| viewpoints[i].included && viewpoints[i].unobstructed.iter().any(|&e| e))
        .collect();
    if starts.is_empty() {
        return Err(Error::Invalid(format!(
            "the map {} has no edge to walk",
            map.display()
        )));
    }
    for r in 0..args.routes {
        let from = starts[rng.random_range(0..starts.len())];
        let hops = guide::hops_from(&viewpoints, from);
        let Some(to) =
            (0..viewpoints.len()).max_by_key(|&i| (hops[i].unwrap_or(0), std::cmp::Reverse(i)))
        else {
            continue;
        };
        if to == from {
            continue;
        }
        let q = crate::guide::Query {
            scan,
            viewpoints: &viewpoints,
            objects: &objects,
            from,
            to,
            weight: crate::guide::EdgeWeight::Hops,
            spec,
            seed: args.seed.wrapping_add(r as u64),
        };
        let g = guide::guide_query(&q, &translator)?;
        let png = args.out.join(format!("{scan}_route_{}.png", r + 1));
        let picture = crate::guide::route::render(&viewpoints, &g, |id, view| {
            guide::view_image(&scans, scan, &viewpoints, id, view)
        });
        crate::io::write_image(&png, &picture)?;
        let json = args.out.join(format!("{scan}_route_{}.json", r + 1));
        crate::io::write_json(&json, &g)?;
        println!();
        println!(
            "route {}: {} -> {} ({} viewpoints)",
            r + 1,
            &g.from[..8.min(g.from.len())],
            &g.to[..8.min(g.to.len())],
            g.path.len()
        );
        println!("  keywords:    {}", g.phrase);
        println!("  instruction: {}", g.instruction);
        println!("  picture:     {}", png.display());
    }
    Ok(())
}

fn views_cmd(args: &ViewsArgs) -> Result<()> {
    if args.headings == 0 {
        return Err(Error::Invalid("--headings must be at least 1".into()));
    }
    if args.width == 0 || args.height == 0 || !(args.vfov > 0.0 && args.vfov < 180.0) {
        return Err(Error::Invalid(
            "--width/--height must be positive and --vfov in (0, 180)".into(),
        ));
    }
    let scans = ScansDir::new(&args.scans);
    let all = scans.viewpoints(&args.scan)?;
    let selected: Vec<&matterport::Viewpoint> = match &args.viewpoint {
        Some(id) => vec![matterport::find_viewpoint(&all, &args.scan, id)?],
        None => all.iter().collect(),
    };
    views::check_skyboxes(&scans, &args.scan, &selected)?;
    // Write into a staging folder inside --out and move the files in only when all are done.
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    let staged = crate::io::StagedDir::new(&args.out.join(".views"))?;
    let bar = progress(selected.len() as u64, "views");
    selected.par_iter().try_for_each(|v| -> Result<()> {
        let skybox = Skybox::load(&scans, &args.scan, &v.image_id)?;
        for i in 0..args.headings {
            let spec = ViewSpec {
                width: args.width,
                height: args.height,
                vfov_deg: args.vfov,
                heading_deg: i as f64 * 360.0 / args.headings as f64,
                elevation_deg: args.elevation,
            };
            let image = skybox.view(v, &spec);
            crate::io::write_image(
                &staged.path().join(views::view_file_name(&v.image_id, i)),
                &image,
            )?;
        }
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    let n = staged.move_files_into(&args.out)?;
    println!("wrote {n} views to {}", args.out.display());
    Ok(())
}

/// SIFT keypoints and descriptors of an image file.
fn sift_features(
    path: &Path,
) -> Result<(Vec<crate::sift::Keypoint>, Vec<crate::sift::Descriptor>)> {
    let plane = crate::sift::load_plane(path)?;
    crate::sift::detect_and_compute(&plane, &crate::sift::SiftParams::default()).map_err(
        |e| match e {
            Error::Invalid(m) => Error::format(path, m),
            other => other,
        },
    )
}

fn sift_cmd(args: &SiftArgs) -> Result<()> {
    let (keypoints, descriptors) = sift_features(&args.image)?;
    #[derive(serde::Serialize)]
    struct Out<'a> {
        keypoints: &'a [crate::sift::Keypoint],
        descriptors: Vec<&'a [u8]>,
    }
    let out = Out {
        keypoints: &keypoints,
        descriptors: descriptors.iter().map(|d| &d[..]).collect(),
    };
    let bytes = serde_json::to_vec(&out).map_err(|err| Error::Json {
        path: args.out.clone(),
        err,
    })?;
    crate::io::write_atomic(&args.out, &bytes)?;
    println!("{} keypoints -> {}", keypoints.len(), args.out.display());
    Ok(())
}

fn sift_match_cmd(args: &SiftMatchArgs) -> Result<()> {
    if !(args.ratio > 0.0 && args.ratio <= 1.0) {
        return Err(Error::Invalid("--ratio must be in (0, 1]".into()));
    }
    let (fa, fb) = rayon::join(|| sift_features(&args.a), || sift_features(&args.b));
    let ((_, da), (_, db)) = (fa?, fb?);
    let matches = crate::sift::matching::ratio_matches(&da, &db, args.ratio);
    if args.json {
        println!("{}", serde_json::to_string(&matches).expect("serialisable"));
    } else {
        println!("{}", matches.len());
    }
    Ok(())
}

/// The median of `repeat` timings of `f`, in milliseconds (one warm-up run first).
fn median_ms<T>(repeat: usize, mut f: impl FnMut() -> T) -> f64 {
    std::hint::black_box(f());
    let mut times: Vec<f64> = (0..repeat.max(1))
        .map(|_| {
            let start = std::time::Instant::now();
            std::hint::black_box(f());
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// The products `bench gemm` times by default (`scripts/bench_gemm_torch.py` times the same): the
/// instruction generator's step (batch 64, hidden 512, vocabulary 3000, and the transposed
/// products of its backward) and ResNet convolutions as im2col products.
pub const GEMM_SHAPES: &str = "1024x1024x1024,64x1536x512,64x1536x512u,512x1536x64t,1920x3000x512,1920x512x3000u,512x3000x1920t,256x19200x576u,256x196x2304u";

fn bench_gemm(args: &BenchGemmArgs) -> Result<()> {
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
        let (ta, tb) = (flags.contains('t'), flags.contains('u'));
        let a: Vec<f32> = (0..m * k).map(|i| (i % 17) as f32 / 17.0 - 0.5).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i % 13) as f32 / 13.0 - 0.5).collect();
        let mut c = vec![0f32; m * n];
        let (a_cs, a_rs) = if ta { (m as isize, 1) } else { (1, k as isize) };
        let (b_cs, b_rs) = if tb { (k as isize, 1) } else { (1, n as isize) };
        let mut line = format!("{spec:>18}:");
        for (threads, par) in [
            (1, gemm::Parallelism::None),
            (rayon::current_num_threads(), gemm::Parallelism::Rayon(0)),
        ] {
            for (name, own) in [("gemm crate", false), ("ours", true)] {
                let mut best = f64::INFINITY;
                for _ in 0..args.repeat.max(1) + 1 {
                    let t = std::time::Instant::now();
                    // SAFETY: the buffers hold the shapes the strides describe.
                    unsafe {
                        let f = if own {
                            gemm::gemm::<f32>
                        } else {
                            gemm::gemm_original::<f32>
                        };
                        f(
                            m,
                            n,
                            k,
                            c.as_mut_ptr(),
                            1,
                            n as isize,
                            false,
                            a.as_ptr(),
                            a_cs,
                            a_rs,
                            b.as_ptr(),
                            b_cs,
                            b_rs,
                            0.0,
                            1.0,
                            false,
                            false,
                            false,
                            par,
                        );
                    }
                    best = best.min(t.elapsed().as_secs_f64());
                }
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

fn map_cmd(args: &MapArgs, device: DeviceChoice) -> Result<()> {
    let config: crate::mapper::MapperConfig = match &args.config {
        Some(p) => crate::mapper::MapperConfig::read(p)?,
        None => crate::mapper::MapperConfig::default(),
    };
    map_with(args, &config, device)
}

/// `map` with its settings read: `args.config` is not looked at.
fn map_with(
    args: &MapArgs,
    config: &crate::mapper::MapperConfig,
    device: DeviceChoice,
) -> Result<()> {
    use crate::mapper;
    let scans = ScansDir::new(&args.scans);
    let viewpoints = scans.viewpoints(&args.scan)?;
    if viewpoints.is_empty() {
        return Err(Error::format(
            scans.connectivity_path(&args.scan),
            "the scan has no viewpoints",
        ));
    }
    let included: Vec<&matterport::Viewpoint> = viewpoints.iter().filter(|v| v.included).collect();
    views::check_skyboxes(&scans, &args.scan, &included)?;
    let objects = match args.objects {
        ObjectSource::Annotations => {
            let path = args.scans.join(&args.scan).join("views_coco.json");
            if !path.is_file() {
                return Err(Error::Missing {
                    path,
                    what: "the scan's view annotations (--objects annotations)".into(),
                });
            }
            mapper::features::objects_from_annotations(&path)?
        }
        ObjectSource::Detector => {
            let dir = guide::resolve_shipped(&args.detector);
            let cfg_path = args
                .detector_config
                .clone()
                .unwrap_or_else(|| dir.join("config.json"));
            // Our checkpoint, or a torchvision state_dict with the same configuration.
            let weights = args.detector_weights.clone().unwrap_or_else(|| {
                ["model.bpk", "model.safetensors", "model.pth"]
                    .iter()
                    .map(|f| dir.join(f))
                    .find(|p| p.is_file())
                    .unwrap_or_else(|| dir.join("model.bpk"))
            });
            let (det_cfg, model) = detect::load_model(&cfg_path, &weights, device)?;
            let detector = mapper::detect::ViewDetector {
                model: &model,
                config: &det_cfg,
                weights: &weights,
                score_thresh: args.score,
                view_size: (config.view_width, config.view_height),
            };
            let bar = progress(included.len() as u64, "detecting");
            let path =
                mapper::detect::detect_scan(&scans, &args.scan, &viewpoints, &detector, &bar)?;
            bar.finish_and_clear();
            println!("objects detected -> {}", path.display());
            mapper::features::objects_from_annotations(&path)?
        }
    };
    let cache = (!args.no_cache).then(|| args.scans.join(&args.scan).join("mapper_cache"));
    let bar = progress(viewpoints.len() as u64, "features");
    let features = mapper::features::compute(
        &scans,
        &args.scan,
        &viewpoints,
        &objects,
        config,
        cache.as_deref(),
        &bar,
    )?;
    bar.finish_and_clear();
    let decisions = mapper::decide(&viewpoints, &features, config);
    let graph = mapper::to_connectivity(&viewpoints, &decisions);
    matterport::write_connectivity(&args.out, &graph)?;
    let edges = decisions.iter().filter(|d| d.navigable).count();
    println!(
        "{} viewpoints, {} candidate pairs, {edges} edges -> {}",
        viewpoints.len(),
        decisions.len(),
        args.out.display()
    );
    if let Some(png) = &args.png {
        crate::io::write_image(png, &map_picture(&graph, &viewpoints))?;
        println!("map picture -> {}", png.display());
    }
    if let Some(path) = &args.decisions {
        let rows: Vec<serde_json::Value> = decisions
            .iter()
            .map(|d| {
                let mut v = serde_json::to_value(d).unwrap_or_default();
                v["a_id"] = viewpoints[d.a].image_id.clone().into();
                v["b_id"] = viewpoints[d.b].image_id.clone().into();
                v
            })
            .collect();
        crate::io::write_json(path, &rows)?;
        println!("pair decisions -> {}", path.display());
    }
    Ok(())
}

/// A top-down plot of a predicted graph over the truth: viewpoints, predicted edges (green when
/// true, red when not) and missing true edges (dashed grey).
pub fn map_picture(
    pred: &[matterport::Viewpoint],
    truth: &[matterport::Viewpoint],
) -> image::RgbImage {
    let pos: Vec<[f32; 2]> = truth
        .iter()
        .map(|v| [v.pose[3] as f32, v.pose[7] as f32])
        .collect();
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for p in &pos {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let mut canvas = crate::draw::Canvas::new([lo[0], lo[1], hi[0], hi[1]], 60.0, 1.0);
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            let (p, t) = (pred[i].unobstructed[j], truth[i].unobstructed[j]);
            if t && !p {
                canvas.line(pos[i], pos[j], 1.5, [150, 150, 150], Some(6.0));
            }
        }
    }
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            if pred[i].unobstructed[j] {
                let color = if truth[i].unobstructed[j] {
                    [40, 170, 60]
                } else {
                    [220, 40, 40]
                };
                canvas.line(pos[i], pos[j], 2.5, color, None);
            }
        }
    }
    for p in &pos {
        canvas.disc(*p, 5.0, [30, 60, 200]);
    }
    canvas.image
}

/// The distance rule alone on a graph's own poses: every included pair within `d` metres.
fn distance_rule_graph(truth: &[matterport::Viewpoint], d: f64) -> Vec<matterport::Viewpoint> {
    let xy: Vec<[f64; 2]> = truth.iter().map(|v| [v.pose[3], v.pose[7]]).collect();
    let decisions: Vec<crate::mapper::PairDecision> = crate::mapper::candidate_pairs(&xy, d)
        .into_iter()
        .map(|(a, b)| crate::mapper::PairDecision {
            a,
            b,
            distance: (xy[a][0] - xy[b][0]).hypot(xy[a][1] - xy[b][1]),
            objects: [0.0; 2],
            sift: [0; 2],
            floor: None,
            navigable: truth[a].included && truth[b].included,
            joined: false,
        })
        .collect();
    crate::mapper::to_connectivity(truth, &decisions)
}

fn eval_map_cmd(args: &EvalMapArgs) -> Result<()> {
    let files: Vec<PathBuf> = if args.truth.is_dir() {
        let mut f: Vec<PathBuf> = std::fs::read_dir(&args.truth)
            .map_err(|e| Error::io(&args.truth, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.to_string_lossy().ends_with("_connectivity.json"))
            .collect();
        f.sort();
        f
    } else {
        vec![args.truth.clone()]
    };
    if files.is_empty() {
        return Err(Error::Missing {
            path: args.truth.clone(),
            what: "connectivity files".into(),
        });
    }
    if files.len() > 1 && args.pred.is_some() {
        return Err(Error::Invalid(
            "--pred scores one graph: give --truth a file".into(),
        ));
    }
    let mut total = crate::mapper::eval::MapScores::default();
    for file in &files {
        let truth = matterport::read_connectivity(file)?;
        let pred = match (&args.pred, args.distance_rule) {
            (Some(p), _) => matterport::read_connectivity(p)?,
            (None, Some(d)) => distance_rule_graph(&truth, d),
            (None, None) => unreachable!("clap requires one of them"),
        };
        crate::mapper::check_same_viewpoints(&pred, &truth, file)?;
        total.add(&crate::mapper::eval::evaluate(
            &pred, &truth, args.paths, args.seed,
        ));
    }
    let s = total.finish();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&s).expect("serialisable")
        );
    } else {
        if files.len() > 1 {
            println!(
                "{} graphs (edges summed; connected pairs and paths pooled)",
                files.len()
            );
        }
        println!(
            "edges: predicted {} true {} correct {}",
            s.predicted_edges, s.true_edges, s.correct_edges
        );
        println!(
            "precision {:.3} recall {:.3} F1 {:.3}",
            s.precision, s.recall, s.f1
        );
        println!("connected pairs kept {:.3}", s.connected_pairs_kept);
        println!(
            "paths traversable {} of {} ({} found)",
            s.paths_traversable, s.paths, s.paths_found
        );
    }
    Ok(())
}

fn floor_pair(args: &FloorPairArgs) -> Result<()> {
    use crate::mapper::floor::{self, FloorMap};
    let config = match &args.config {
        Some(p) => crate::mapper::MapperConfig::read(p)?,
        None => crate::mapper::MapperConfig::ours(),
    };
    let scans = ScansDir::new(&args.scans);
    let viewpoints = scans.viewpoints(&args.scan)?;
    let find = |name: &str| -> Result<&matterport::Viewpoint> {
        viewpoints
            .iter()
            .find(|v| v.image_id == name)
            .or_else(|| name.parse::<usize>().ok().and_then(|i| viewpoints.get(i)))
            .ok_or_else(|| {
                Error::format(
                    scans.connectivity_path(&args.scan),
                    format!(
                        "no viewpoint `{name}` (an id or an index below {})",
                        viewpoints.len()
                    ),
                )
            })
    };
    let (va, vb) = (find(&args.viewpoints[0])?, find(&args.viewpoints[1])?);
    let map = |v: &matterport::Viewpoint| -> Result<FloorMap> {
        let sky = Skybox::load(&scans, &args.scan, &v.image_id)?;
        Ok(FloorMap::project(
            &sky,
            v,
            config.floor_radius(),
            config.floor_cell,
        ))
    };
    let (ma, mb) = (map(va)?, map(vb)?);
    let (pa, pb) = (va.position(), vb.position());
    let (a, b) = ([pa[0], pa[1]], [pb[0], pb[1]]);
    let settings = config.floor();
    let m = if crate::mapper::same_floor(va, vb, &config) {
        floor::mismatch(&ma, &mb, a, b, &settings)
    } else {
        println!("the two viewpoints stand on different floors");
        1.0
    };
    println!(
        "{} -> {}: {:.2} m, {} test points, {:.1}% differ ({} at most {:.1}%)",
        va.image_id,
        vb.image_id,
        (a[0] - b[0]).hypot(a[1] - b[1]),
        floor::walk_points(a, b, &settings).len(),
        100.0 * m,
        if m <= config.floor_max_mismatch {
            "passes:"
        } else {
            "fails:"
        },
        100.0 * config.floor_max_mismatch
    );
    crate::io::write_image(&args.out, &floor::pair_picture(&ma, &mb, a, b, &settings))?;
    println!("picture -> {}", args.out.display());
    Ok(())
}

fn bench_map(args: &BenchMapArgs, device: DeviceChoice) -> Result<()> {
    use std::time::Instant;
    let config = crate::mapper::MapperConfig::default();
    let scans = ScansDir::new(&args.scans);
    let viewpoints = scans.viewpoints(&args.scan)?;
    let n = viewpoints.len().max(1) as f64;
    let t = Instant::now();
    let skyboxes: Vec<Skybox> = viewpoints
        .par_iter()
        .map(|v| Skybox::load(&scans, &args.scan, &v.image_id))
        .collect::<Result<_>>()?;
    let load = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let views: Vec<Vec<image::RgbImage>> = viewpoints
        .par_iter()
        .zip(&skyboxes)
        .map(|(v, sky)| {
            (0..views::VIEWS_PER_VIEWPOINT)
                .map(|i| {
                    sky.view(
                        v,
                        &ViewSpec::r2r(i).with_size(config.view_width, config.view_height),
                    )
                })
                .collect()
        })
        .collect();
    let cut = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let objects = crate::mapper::features::objects_from_annotations(
        &args.scans.join(&args.scan).join("views_coco.json"),
    )?;
    let objects_time = t.elapsed().as_secs_f64();
    let detection = match &args.detector {
        Some(dir) => {
            let dir = guide::resolve_shipped(dir);
            let (cfg, model) =
                detect::load_model(&dir.join("config.json"), &dir.join("model.bpk"), device)?;
            let t = Instant::now();
            let mut count = 0;
            for img in views.iter().flatten() {
                count += model
                    .detect(&cfg, &crate::detector::transform::Chw::from_rgb(img))
                    .len();
            }
            let ms = t.elapsed().as_secs_f64() / n * 1e3;
            format!(", detection (Mask R-CNN, {count} boxes) {ms:.1} ms")
        }
        None => String::new(),
    };
    let t = Instant::now();
    let params = crate::sift::SiftParams::default();
    let descriptors: Vec<Vec<Vec<crate::sift::Descriptor>>> = views
        .par_iter()
        .map(|vs| {
            vs.iter()
                .map(|img| {
                    crate::sift::detect_and_compute(&crate::sift::Plane::from_rgb(img), &params)
                        .map(|(_, d)| d)
                })
                .collect::<Result<_>>()
        })
        .collect::<Result<_>>()?;
    let sift_time = t.elapsed().as_secs_f64();
    // Our free-floor test's maps, timed apart (the thesis's rule does not use them).
    let ours = crate::mapper::MapperConfig::ours();
    let t = Instant::now();
    let floors: Vec<crate::mapper::floor::FloorMap> = viewpoints
        .par_iter()
        .zip(&skyboxes)
        .map(|(v, sky)| {
            crate::mapper::floor::FloorMap::project(sky, v, ours.floor_radius(), ours.floor_cell)
        })
        .collect();
    let floor_time = t.elapsed().as_secs_f64();
    let mut features: Vec<crate::mapper::ViewpointFeatures> = viewpoints
        .iter()
        .zip(descriptors)
        .map(|(v, ds)| crate::mapper::ViewpointFeatures::assemble(v, &objects, ds))
        .collect();
    let t = Instant::now();
    let decisions = crate::mapper::decide(&viewpoints, &features, &config);
    let matching = t.elapsed().as_secs_f64();
    for (f, m) in features.iter_mut().zip(floors) {
        f.floor = Some(m);
    }
    let floor_config = crate::mapper::MapperConfig {
        use_objects: false,
        use_sift: false,
        use_floor: true,
        ..ours
    };
    let t = Instant::now();
    let floor_decisions = crate::mapper::decide(&viewpoints, &features, &floor_config);
    let floor_test = t.elapsed().as_secs_f64();
    println!(
        "{} viewpoints, {} candidate pairs, threads={}; per viewpoint: load skybox {:.1} ms, cut 8 views {:.1} ms, objects (annotations) {:.2} ms, SIFT of 8 views {:.1} ms, matching {:.1} ms{detection}",
        viewpoints.len(),
        decisions.len(),
        rayon::current_num_threads(),
        load / n * 1e3,
        cut / n * 1e3,
        objects_time / n * 1e3,
        sift_time / n * 1e3,
        matching / n * 1e3
    );
    println!(
        "our free-floor test: floor maps {:.1} ms per viewpoint, {} pairs tested in {:.2} ms per viewpoint",
        floor_time / n * 1e3,
        floor_decisions.len(),
        floor_test / n * 1e3
    );
    Ok(())
}

fn train_tagger(args: &TrainTaggerArgs) -> Result<()> {
    use crate::nmt::tagger::{Tagger, read_conllu};
    let train = read_conllu(&args.ewt.join("en_ewt-ud-train.conllu"))?;
    let dev = read_conllu(&args.ewt.join("en_ewt-ud-dev.conllu"))?;
    let test = read_conllu(&args.ewt.join("en_ewt-ud-test.conllu"))?;
    let start = std::time::Instant::now();
    let tagger = Tagger::train(&train, args.iterations, args.seed);
    println!(
        "trained on {} sentences in {:.1} s: accuracy dev {:.4}, test {:.4}",
        train.len(),
        start.elapsed().as_secs_f64(),
        tagger.accuracy(&dev),
        tagger.accuracy(&test)
    );
    tagger.save(&args.out)?;
    println!("tagger -> {}", args.out.display());
    Ok(())
}

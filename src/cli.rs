//! The command line: argument definitions (clap derive) and the dispatch to the library.

use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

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
    /// The main job on the built-in default: generate a house and its views.
    Demo(DemoArgs),
    /// Generate procedural houses written exactly as Matterport3D scans are.
    World(WorldArgs),
    /// Cut perspective views from a scan's skybox faces.
    Views(ViewsArgs),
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
        Command::Demo(args) => demo(&args),
        Command::World(args) => world_cmd(&args),
        Command::Views(args) => views_cmd(&args),
        Command::Sift(args) => sift_cmd(&args),
        Command::SiftMatch(args) => sift_match_cmd(&args),
        Command::Bench(BenchCommand::Sift(args)) => bench_sift(&args),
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

fn demo(args: &DemoArgs) -> Result<()> {
    let config = WorldConfig::default();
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
    println!(
        "  navigation graph:                  {}",
        ScansDir::new(&args.out)
            .connectivity_path(&s.scan)
            .display()
    );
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

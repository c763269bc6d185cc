//! `map`, `eval-map` and `floor-pair`: mapping a scan, scoring a map, and our free-floor test of
//! one pair.

use std::path::PathBuf;

use clap::Args;

use super::progress::Bars;
use crate::detector::load::load_folder;
use crate::device::DeviceChoice;
use crate::error::Result;
use crate::mapper::MapperConfig;
use crate::mapper::floor::TopDown;
use crate::mapper::pipeline::{self, MapOutcome, MapRequest, Objects};
use crate::parallel::Ranks;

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

#[derive(Clone, Debug, Args)]
pub struct MapArgs {
    /// Scans folder (Matterport layout).
    #[arg(long)]
    pub scans: PathBuf,
    /// Scan id.
    #[arg(long, required_unless_present = "all", default_value = "")]
    pub scan: String,
    /// Map every scan of the folder (`scans.txt`, else its connectivity files' scans): `--out`,
    /// and `--png` and `--decisions` when given, are then folders of `{scan}_connectivity.json`
    /// (Matterport's connectivity layout, for eval-map), `{scan}_map.png` and
    /// `{scan}_decisions.json`. Under mpirun the ranks share the scans out.
    #[arg(long, conflicts_with = "scan")]
    pub all: bool,
    /// With --all: shard K of N of a job array (e.g. `$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`)
    /// maps its part of the scans.
    #[arg(long, requires = "all")]
    pub shard: Option<super::Shard>,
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
    /// Mapper settings (JSON; default: our rule, configs/mapper_ours.json's values; the thesis's
    /// is configs/mapper.json).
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
    /// Recompute everything (SIFT features, floor maps, detections) instead of reusing what the
    /// scan's caches hold.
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
pub struct GraphStatsArgs {
    /// Connectivity files or folders of them (each pooled on its own: one column each).
    #[arg(required = true)]
    pub graphs: Vec<PathBuf>,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
}

impl MapArgs {
    /// The mapper's settings: `--config`, else our rule.
    fn rule(&self) -> Result<MapperConfig> {
        match &self.config {
            Some(p) => MapperConfig::read(p),
            None => Ok(MapperConfig::ours()),
        }
    }
}

pub fn map_cmd(args: &MapArgs, device: DeviceChoice, ranks: &Ranks) -> Result<()> {
    let rule = args.rule()?;
    if !args.all {
        return map_with(args, &rule, rule.use_objects, device).map(drop);
    }
    let mut shard = None;
    let ranks = super::Shard::or_job(args.shard, ranks, Some(&args.out), &mut shard)?;
    let scans = crate::matterport::ScansDir::new(&args.scans).scans()?;
    let mine = &scans[ranks.part(scans.len())];
    for dir in [Some(&args.out), args.png.as_ref(), args.decisions.as_ref()]
        .into_iter()
        .flatten()
    {
        std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
    }
    let mut edges = 0;
    for (i, scan) in mine.iter().enumerate() {
        println!("scan {} of {} ({scan}):", i + 1, mine.len());
        let one = MapArgs {
            scan: scan.clone(),
            all: false,
            shard: None,
            out: args.out.join(format!("{scan}_connectivity.json")),
            png: args.png.as_ref().map(|d| d.join(format!("{scan}_map.png"))),
            decisions: args
                .decisions
                .as_ref()
                .map(|d| d.join(format!("{scan}_decisions.json"))),
            ..args.clone()
        };
        let (outcome, _) = map_with(&one, &rule, rule.use_objects, device)?;
        edges += outcome.edges();
    }
    let mut totals = [mine.len() as f64, edges as f64];
    if ranks.is_mpi() {
        ranks.all_reduce_sum(&mut totals)?;
    }
    if ranks.is_root() || ranks.is_shard() {
        let whose = if ranks.is_shard() {
            format!("shard {}/{}: ", ranks.rank(), ranks.size())
        } else {
            String::new()
        };
        println!(
            "{whose}{} scans mapped, {} edges -> {}",
            totals[0],
            totals[1],
            args.out.display()
        );
    }
    Ok(())
}

/// `map` with the rule `config` (`args.config` is not looked at): maps, writes the graph, the
/// picture and the decisions asked for, and prints where they went; returns the map and, when a
/// picture was drawn, the house's top-down picture under it. Without `objects` (a rule without the
/// object condition) the views' objects are neither detected nor read.
pub fn map_with(
    args: &MapArgs,
    config: &MapperConfig,
    objects: bool,
    device: DeviceChoice,
) -> Result<(MapOutcome, Option<TopDown>)> {
    // Our checkpoint, or a torchvision state_dict with the same configuration.
    let detector = match args.objects {
        ObjectSource::Detector if objects => Some(load_folder(
            &args.detector,
            args.detector_config.as_deref(),
            args.detector_weights.as_deref(),
            &device.device()?,
        )?),
        _ => None,
    };
    let request = MapRequest {
        scans: &args.scans,
        scan: &args.scan,
        objects: match &detector {
            Some(d) => Objects::detected_by(d, args.score),
            None if !objects => Objects::Unused,
            None => Objects::Annotations,
        },
        config,
        cache: !args.no_cache,
    };
    let outcome = pipeline::map_scan(&request, &Bars::new())?;
    if let Some(path) = &outcome.detections {
        println!("objects detected -> {}", path.display());
    }
    crate::matterport::write_connectivity(&args.out, &outcome.graph)?;
    println!(
        "{} viewpoints, {} candidate pairs, {} edges -> {}",
        outcome.viewpoints.len(),
        outcome.decisions.len(),
        outcome.edges(),
        args.out.display()
    );
    let mut top = None;
    if let Some(png) = &args.png {
        let t = pipeline::top_down(&args.scans, &args.scan, &outcome.viewpoints)?;
        let picture = pipeline::map_picture(&outcome.graph, &outcome.viewpoints, Some(&t));
        crate::io::write_image(png, &picture)?;
        println!("map picture -> {}", png.display());
        top = Some(t);
    }
    if let Some(path) = &args.decisions {
        crate::io::write_json(path, &pipeline::decision_records(&outcome))?;
        println!("pair decisions -> {}", path.display());
    }
    Ok((outcome, top))
}

pub fn eval_map_cmd(args: &EvalMapArgs) -> Result<()> {
    let pred = match (&args.pred, args.distance_rule) {
        (Some(p), _) => pipeline::Prediction::Graph(p),
        (None, Some(d)) => pipeline::Prediction::DistanceRule(d),
        (None, None) => unreachable!("clap requires one of them"),
    };
    let (files, s) = pipeline::score_maps(pred, &args.truth, args.paths, args.seed)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&s).expect("serialisable")
        );
    } else {
        if files > 1 {
            println!("{files} graphs (edges summed; connected pairs and paths pooled)");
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
        if s.storey_paths > 0 {
            println!(
                "paths between storeys traversable {} of {} ({} found)",
                s.storey_paths_traversable, s.storey_paths, s.storey_paths_found
            );
        }
    }
    Ok(())
}

pub fn floor_pair(args: &FloorPairArgs) -> Result<()> {
    let config = match &args.config {
        Some(p) => MapperConfig::read(p)?,
        None => MapperConfig::ours(),
    };
    let [a, b] = [&args.viewpoints[0], &args.viewpoints[1]];
    let t = pipeline::floor_pair(&args.scans, &args.scan, [a, b], &config)?;
    if !t.same_floor {
        println!("the two viewpoints stand on different floors");
    }
    let run = if config.floor_max_run > 0 {
        format!(
            ", at most {} in a row ({} here)",
            config.floor_max_run - 1,
            t.run
        )
    } else {
        String::new()
    };
    let stray = if t.penalty > 0.0 {
        format!(
            " (with {:.0}% added: the walk's own colour transfer strays from the pair's)",
            100.0 * t.penalty
        )
    } else {
        String::new()
    };
    println!(
        "{} -> {}: {:.2} m, {} test points, {:.1}% differ{stray} ({} at most {:.1}%{run})",
        t.ids[0],
        t.ids[1],
        t.distance,
        t.points,
        100.0 * t.mismatch,
        if t.clear { "passes:" } else { "fails:" },
        100.0 * config.floor_max_mismatch
    );
    match t.pair_deviation {
        Some(d) => println!(
            "the walk's own colour transfer strays {d:.3} (log units) from the pair's (limit {})",
            config.floor_pair_limit
        ),
        None if config.floor().photometric.is_some() => {
            println!(
                "no pair's transfer: fewer than {} points of floor around both cameras",
                crate::mapper::floor::PAIR_MIN_POINTS
            )
        }
        None => {}
    }
    crate::io::write_image(&args.out, &t.picture)?;
    println!("picture -> {}", args.out.display());
    Ok(())
}

pub fn graph_stats_cmd(args: &GraphStatsArgs) -> Result<()> {
    let shapes = args
        .graphs
        .iter()
        .map(|p| pipeline::graph_shape(p))
        .collect::<Result<Vec<_>>>()?;
    if args.json {
        let named: Vec<serde_json::Value> = args
            .graphs
            .iter()
            .zip(&shapes)
            .map(|(p, s)| serde_json::json!({"graphs": p.display().to_string(), "shape": s}))
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&named).expect("serialisable")
        );
        return Ok(());
    }
    use crate::mapper::eval::ShapeSummary;
    let row = |name: &str, f: &dyn Fn(&ShapeSummary) -> String| {
        (name.to_string(), shapes.iter().map(f).collect::<Vec<_>>())
    };
    let mut rows = vec![
        row("scans", &|s| s.scans.to_string()),
        row("viewpoints (included)", &|s| s.viewpoints.to_string()),
        row("edges", &|s| s.edges.to_string()),
        row("scans over 2 m of camera height", &|s| {
            s.multi_storey_scans.to_string()
        }),
    ];
    for k in 0..3 {
        for q in 0..5 {
            let name = {
                let (what, spread) = shapes[0].spreads()[k];
                format!("{what} {}", spread.quantiles()[q].0)
            };
            rows.push(row(&name, &|s| {
                format!("{:.2}", s.spreads()[k].1.quantiles()[q].1)
            }));
        }
    }
    rows.push(row("edges climbing > 0.5 m", &|s| {
        format!("{:.1}%", 100.0 * s.climbing_share)
    }));
    rows.push(row("degree mean", &|s| format!("{:.2}", s.degree.mean)));
    let header: Vec<String> = args
        .graphs
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    println!("| | {} |", header.join(" | "));
    println!("|---{}|", "|---".repeat(header.len()));
    for (name, cells) in rows {
        println!("| {name} | {} |", cells.join(" | "));
    }
    Ok(())
}

//! `guide` and `eval-guide`: from a start and a goal on a map to an English instruction.

use std::path::PathBuf;

use clap::Args;

use super::map::ObjectSource;
use super::progress::Bars;
use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::guide::eval::{EvalScan, EvalSummary};
use crate::guide::{self, EdgeWeight, Query};
use crate::matterport::{self, ScansDir};
use crate::nmt::translate::Translator;

/// `--keyword-score`, shared by `guide`, `eval-guide` and `demo`.
#[derive(Debug, Args)]
pub struct KeywordScoreArg {
    /// The least detector score of an object the guide names (annotations score 1); a leg of the
    /// route with nothing scored so high names what the detections hold.
    #[arg(long = "keyword-score", default_value_t = guide::KEYWORD_SCORE)]
    pub keyword_score: f32,
}

impl KeywordScoreArg {
    /// The score, checked to lie between 0 and 1.
    pub fn get(&self) -> Result<f32> {
        let score = self.keyword_score;
        if (0.0..=1.0).contains(&score) {
            Ok(score)
        } else {
            Err(Error::Invalid(format!(
                "`--keyword-score` must be a score between 0 and 1, not {score}"
            )))
        }
    }
}

#[derive(Debug, Args)]
pub struct GuideArgs {
    /// Scans folder (Matterport layout).
    #[arg(long)]
    pub scans: PathBuf,
    /// Scan id.
    #[arg(long)]
    pub scan: String,
    /// The reachability graph (connectivity JSON, e.g. from `map`); default: the scan's own graph.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Start viewpoint id.
    #[arg(long)]
    pub from: String,
    /// Goal viewpoint id.
    #[arg(long)]
    pub to: String,
    /// The instruction model folder.
    #[arg(long, default_value = "models/nmt")]
    pub nmt: PathBuf,
    /// The views' objects (COCO JSON); default: the scan's `views_coco.json`.
    #[arg(long)]
    pub objects: Option<PathBuf>,
    /// Edge weights for Dijkstra.
    #[arg(long, value_enum, default_value_t = EdgeWeight::Hops)]
    pub weight: EdgeWeight,
    #[command(flatten)]
    pub keywords: KeywordScoreArg,
    /// Seed of the keyword draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the path, keywords, phrase, instruction and an R2R record as JSON.
    #[arg(long)]
    pub json: bool,
    /// Draw the route (map, path and keyword views) into this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct EvalGuideArgs {
    /// Scans folder (Matterport layout).
    #[arg(long)]
    pub scans: PathBuf,
    /// Scan ids (default: every scan of the folder).
    #[arg(long)]
    pub scan: Vec<String>,
    /// The instruction model folder.
    #[arg(long, default_value = "models/nmt")]
    pub nmt: PathBuf,
    /// Random start/goal pairs in all.
    #[arg(long, default_value_t = 30)]
    pub pairs: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write every query's guidance here (JSON).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where the keywords come from: the views' annotations (`views_coco.json`, the oracle) or the
    /// detections that `map --objects detector` wrote (`views_detected.json`). Either way an
    /// instruction is checked against the annotations.
    #[arg(long, value_enum, default_value_t = ObjectSource::Annotations)]
    pub objects: ObjectSource,
    /// The graph to walk, `{scan}` standing for the scan id (e.g. `out/{scan}_map.json`, as `map`
    /// or `demo` wrote it); default: each scan's own navigation graph. On a predicted graph the
    /// routes are also checked against the scan's own graph.
    #[arg(long)]
    pub map: Option<String>,
    #[command(flatten)]
    pub keywords: KeywordScoreArg,
}

pub fn guide(args: &GuideArgs, device: DeviceChoice) -> Result<()> {
    let keyword_score = args.keywords.get()?;
    let scans = ScansDir::new(&args.scans);
    let map_path = args
        .map
        .clone()
        .unwrap_or_else(|| scans.connectivity_path(&args.scan));
    scans.require_scan(&args.scan)?;
    let viewpoints = matterport::read_connectivity(&map_path)?;
    let (objects, spec) = guide::load_objects(&args.scans, &args.scan, args.objects.as_deref())?;
    let translator = Translator::load(&args.nmt, &device.device()?)?;
    let q = Query {
        scan: &args.scan,
        viewpoints: &viewpoints,
        objects: &objects,
        from: guide::viewpoint_index(&viewpoints, &args.scan, &args.from)?,
        to: guide::viewpoint_index(&viewpoints, &args.scan, &args.to)?,
        weight: args.weight,
        keyword_score,
        spec,
        seed: args.seed,
    };
    let g = guide::answer(&q, &translator)?;
    if let Some(png) = &args.png {
        let top = crate::mapper::pipeline::top_down(&args.scans, &args.scan, &viewpoints)?;
        let picture = guide::route::render(&viewpoints, &g, Some(&top), |id, view| {
            guide::view_image(&scans, &args.scan, &viewpoints, id, view)
        });
        crate::io::write_image(png, &picture)?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&g).map_err(|e| Error::Invalid(e.to_string()))?
        );
    } else {
        println!("{}", g.instruction);
        eprintln!("path: {} viewpoints; keywords: {}", g.path.len(), g.phrase);
        if let Some(png) = &args.png {
            eprintln!("route picture: {}", png.display());
        }
    }
    Ok(())
}

/// Reads one scan for eval-guide: the `--map` graph (`{scan}` replaced) and the keyword objects
/// that `--objects` names.
fn load_eval_scan(args: &EvalGuideArgs, scans: &ScansDir, scan: &str) -> Result<EvalScan> {
    let map = args
        .map
        .as_ref()
        .map(|template| PathBuf::from(template.replace("{scan}", scan)));
    let detections = match args.objects {
        ObjectSource::Annotations => None,
        ObjectSource::Detector => {
            let path = args
                .scans
                .join(scan)
                .join(crate::mapper::detect::DETECTIONS_FILE);
            if !path.is_file() {
                return Err(Error::Missing {
                    path,
                    what: "the scan's detections (`wayfinder map --objects detector` writes them)"
                        .into(),
                });
            }
            Some(path)
        }
    };
    EvalScan::load(scans, scan, map.as_deref(), detections.as_deref())
}

pub fn eval_guide(args: &EvalGuideArgs, device: DeviceChoice) -> Result<()> {
    let keyword_score = args.keywords.get()?;
    let scans = ScansDir::new(&args.scans);
    let ids = if args.scan.is_empty() {
        scans.scans()?
    } else {
        args.scan.clone()
    };
    if ids.is_empty() || args.pairs == 0 {
        return Err(Error::Invalid(
            "eval-guide needs at least one scan and one pair".into(),
        ));
    }
    let translator = Translator::load(&args.nmt, &device.device()?)?;
    // The scans the pairs visit (pair k is in scan k mod n).
    let loaded: Vec<EvalScan> = ids
        .iter()
        .take(args.pairs)
        .map(|scan| load_eval_scan(args, &scans, scan))
        .collect::<Result<_>>()?;
    let run = guide::eval::evaluate(
        &loaded,
        args.pairs,
        args.seed,
        keyword_score,
        &translator,
        &Bars::new(),
    );
    if run.records.is_empty() {
        return Err(Error::Invalid("no query could be answered".into()));
    }
    let s = EvalSummary::of(&run);
    let source = match args.objects {
        ObjectSource::Annotations => "annotations",
        ObjectSource::Detector => "detections",
    };
    println!(
        "{} queries over {} scan(s){}, keywords from the {source}: {:.1}% of instructions name only objects visible along the path; {}/{} routes walk only true edges; guide latency median {:.0} ms (max {:.0} ms)",
        s.queries,
        loaded.len(),
        if s.failed > 0 {
            format!(" ({} more without an answer)", s.failed)
        } else {
            String::new()
        },
        100.0 * s.all_visible as f64 / s.queries as f64,
        s.traversable,
        s.queries,
        s.median_seconds * 1e3,
        s.max_seconds * 1e3
    );
    if let Some(out) = &args.out {
        crate::io::write_json(out, &run.records)?;
    }
    Ok(())
}

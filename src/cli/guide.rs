//! `guide` and `eval-guide`: from a start and a goal on a map to an English instruction.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use image::RgbImage;

use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::guide::{self, EdgeWeight, Guidance, Query};
use crate::mapper::features::{ObjectMap, objects_from_annotations};
use crate::matterport::{self, ScansDir, Viewpoint};
use crate::nmt::train::Translator;
use crate::views::{Skybox, ViewSpec};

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
    #[arg(long, value_enum, default_value_t = crate::cli::ObjectSource::Annotations)]
    pub objects: crate::cli::ObjectSource,
    /// The graph to walk, `{scan}` standing for the scan id (e.g. `out/{scan}_map.json`, as `map`
    /// or `demo` wrote it); default: each scan's own navigation graph. On a predicted graph the
    /// routes are also checked against the scan's own graph.
    #[arg(long)]
    pub map: Option<String>,
}

/// A shipped model path: as given, or under the crate's folder when run from elsewhere.
pub fn resolve_shipped(path: &Path) -> PathBuf {
    if path.exists() || path.is_absolute() {
        return path.to_path_buf();
    }
    let beside = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    if beside.exists() {
        beside
    } else {
        path.to_path_buf()
    }
}

/// The objects of a scan's views (`--objects`, or the scan's `views_coco.json`) and the camera of
/// those views (R2R's, at the size of the file's images).
pub fn load_objects(
    scans: &Path,
    scan: &str,
    objects: Option<&Path>,
) -> Result<(ObjectMap, ViewSpec)> {
    let path = objects
        .map(Path::to_path_buf)
        .unwrap_or_else(|| scans.join(scan).join("views_coco.json"));
    if !path.is_file() {
        return Err(Error::Missing {
            path,
            what: "the objects of the scan's views (COCO JSON; --objects)".into(),
        });
    }
    #[derive(serde::Deserialize)]
    struct Size {
        width: u32,
        height: u32,
    }
    #[derive(serde::Deserialize)]
    struct Images {
        images: Vec<Size>,
    }
    let sizes: Images = crate::io::read_json(&path)?;
    let spec = match sizes.images.first() {
        Some(s) => ViewSpec::r2r(0).with_size(s.width, s.height),
        None => ViewSpec::r2r(0),
    };
    Ok((objects_from_annotations(&path)?, spec))
}

/// A view of a viewpoint: the scan's `views/{vp}_{i}.jpg` when written, else cut from the skybox.
pub fn view_image(
    scans: &ScansDir,
    scan: &str,
    viewpoints: &[Viewpoint],
    id: &str,
    view: usize,
) -> Option<RgbImage> {
    let file = scans
        .root()
        .join(scan)
        .join("views")
        .join(crate::views::view_file_name(id, view));
    if let Ok(img) = crate::io::read_rgb(&file) {
        return Some(img);
    }
    let vp = viewpoints.iter().find(|v| v.image_id == id)?;
    let skybox = Skybox::load(scans, scan, id).ok()?;
    Some(skybox.view(vp, &ViewSpec::r2r(view)))
}

/// Plans a query and writes its instruction.
pub fn guide_query(q: &Query, translator: &Translator) -> Result<Guidance> {
    let mut g = guide::plan(q)?;
    let words: Vec<String> = g.phrase.split_whitespace().map(String::from).collect();
    if words.is_empty() {
        return Err(Error::Invalid(format!(
            "no object is seen along the path from `{}` to `{}`: nothing to name",
            g.from, g.to
        )));
    }
    let ids = translator.phrase_ids(&words)?;
    let sentence = translator.translate(&[ids]).remove(0);
    g.instruction = crate::nmt::detokenize(&sentence);
    g.r2r.instructions = vec![g.instruction.clone()];
    Ok(g)
}

fn index_of(viewpoints: &[Viewpoint], scan: &str, id: &str) -> Result<usize> {
    matterport::find_viewpoint(viewpoints, scan, id)?;
    Ok(viewpoints
        .iter()
        .position(|v| v.image_id == id)
        .unwrap_or(0))
}

pub fn guide(args: &GuideArgs, device: DeviceChoice) -> Result<()> {
    let scans = ScansDir::new(&args.scans);
    let map_path = args
        .map
        .clone()
        .unwrap_or_else(|| scans.connectivity_path(&args.scan));
    scans.require_scan(&args.scan)?;
    let viewpoints = matterport::read_connectivity(&map_path)?;
    let (objects, spec) = load_objects(&args.scans, &args.scan, args.objects.as_deref())?;
    let translator = Translator::load(&resolve_shipped(&args.nmt), &device.device()?)?;
    let q = Query {
        scan: &args.scan,
        viewpoints: &viewpoints,
        objects: &objects,
        from: index_of(&viewpoints, &args.scan, &args.from)?,
        to: index_of(&viewpoints, &args.scan, &args.to)?,
        weight: args.weight,
        spec,
        seed: args.seed,
    };
    let g = guide_query(&q, &translator)?;
    if let Some(png) = &args.png {
        let picture = guide::route::render(&viewpoints, &g, |id, view| {
            view_image(&scans, &args.scan, &viewpoints, id, view)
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

/// Hop distances from `from` over the navigable edges.
pub fn hops_from(viewpoints: &[Viewpoint], from: usize) -> Vec<Option<usize>> {
    let mut dist = vec![None; viewpoints.len()];
    dist[from] = Some(0);
    let mut queue = std::collections::VecDeque::from([from]);
    while let Some(i) = queue.pop_front() {
        for (j, &e) in viewpoints[i].unobstructed.iter().enumerate() {
            if e && viewpoints[j].included && dist[j].is_none() {
                dist[j] = Some(dist[i].unwrap_or(0) + 1);
                queue.push_back(j);
            }
        }
    }
    dist
}

/// The class names (with their word counts) that a sentence mentions.
fn named_classes(sentence: &[String]) -> Vec<u32> {
    let mut found = Vec::new();
    for id in 1..=crate::classes::CLASSES.len() as u32 {
        let Some(name) = crate::classes::spoken_name(id) else {
            continue;
        };
        let words: Vec<&str> = name.split_whitespace().collect();
        if sentence
            .windows(words.len())
            .any(|w| w.iter().zip(&words).all(|(a, b)| a == b))
        {
            found.push(id);
        }
    }
    found
}

#[derive(serde::Serialize)]
struct EvalRecord {
    guidance: Guidance,
    named: Vec<String>,
    all_visible: bool,
    /// Every step of the route is an edge of the scan's own graph.
    traversable: bool,
    seconds: f64,
}

/// One scan as eval-guide reads it: the graph walked, the scan's own graph, the objects keywords
/// are chosen from and the annotated objects instructions are checked against.
struct EvalScan {
    graph: Vec<Viewpoint>,
    truth: Vec<Viewpoint>,
    objects: ObjectMap,
    annotated: ObjectMap,
    spec: ViewSpec,
}

fn load_eval_scan(args: &EvalGuideArgs, scans: &ScansDir, scan: &str) -> Result<EvalScan> {
    let truth = scans.viewpoints(scan)?;
    let graph = match &args.map {
        Some(template) => {
            let path = PathBuf::from(template.replace("{scan}", scan));
            let graph = matterport::read_connectivity(&path)?;
            crate::mapper::check_same_viewpoints(&graph, &truth, &path)?;
            graph
        }
        None => truth.clone(),
    };
    let (annotated, spec) = load_objects(&args.scans, scan, None)?;
    let objects = match args.objects {
        crate::cli::ObjectSource::Annotations => annotated.clone(),
        crate::cli::ObjectSource::Detector => {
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
            objects_from_annotations(&path)?
        }
    };
    Ok(EvalScan {
        graph,
        truth,
        objects,
        annotated,
        spec,
    })
}

pub fn eval_guide(args: &EvalGuideArgs, device: DeviceChoice) -> Result<()> {
    use rand::{Rng, SeedableRng};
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
    let translator = Translator::load(&resolve_shipped(&args.nmt), &device.device()?)?;
    // The scans the pairs visit (pair k is in scan k mod n).
    let loaded: Vec<EvalScan> = ids
        .iter()
        .take(args.pairs)
        .map(|scan| load_eval_scan(args, &scans, scan))
        .collect::<Result<_>>()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let mut records = Vec::new();
    let (mut visible_ok, mut traversable_ok, mut latencies) = (0usize, 0usize, Vec::new());
    let bar = crate::cli::progress(args.pairs as u64, "queries");
    for k in 0..args.pairs {
        let scan = &ids[k % loaded.len()];
        let s = &loaded[k % loaded.len()];
        // Starts with somewhere to go: an included viewpoint with an edge.
        let included: Vec<usize> = (0..s.graph.len())
            .filter(|&i| s.graph[i].included && s.graph[i].unobstructed.iter().any(|&e| e))
            .collect();
        if included.is_empty() {
            continue;
        }
        let from = included[rng.random_range(0..included.len())];
        let reachable: Vec<usize> = hops_from(&s.graph, from)
            .iter()
            .enumerate()
            .filter(|(i, d)| *i != from && d.is_some())
            .map(|(i, _)| i)
            .collect();
        if reachable.is_empty() {
            continue;
        }
        let to = reachable[rng.random_range(0..reachable.len())];
        let q = Query {
            scan,
            viewpoints: &s.graph,
            objects: &s.objects,
            from,
            to,
            weight: EdgeWeight::Hops,
            spec: s.spec,
            seed: args.seed.wrapping_add(k as u64),
        };
        let t = Instant::now();
        let g = match guide_query(&q, &translator) {
            Ok(g) => g,
            Err(e) => {
                bar.println(format!("query {k}: {e}"));
                continue;
            }
        };
        let seconds = t.elapsed().as_secs_f64();
        // Everything the path's viewpoints truly see (the annotations), in any of their 8 views.
        let seen: std::collections::HashSet<u32> = g
            .path
            .iter()
            .flat_map(|vp| (0..crate::views::VIEWS_PER_VIEWPOINT).map(move |v| (vp.clone(), v)))
            .flat_map(|key| s.annotated.get(&key).cloned().unwrap_or_default())
            .map(|(c, _)| c)
            .collect();
        let words = crate::nmt::r2r::tokenize(&g.instruction);
        let named = named_classes(&words);
        let all_visible = named.iter().all(|c| seen.contains(c));
        let index = |id: &str| s.truth.iter().position(|v| v.image_id == id);
        let traversable = g.path.windows(2).all(|w| {
            matches!((index(&w[0]), index(&w[1])), (Some(a), Some(b)) if s.truth[a].unobstructed.get(b) == Some(&true))
        });
        visible_ok += usize::from(all_visible);
        traversable_ok += usize::from(traversable);
        latencies.push(seconds);
        records.push(EvalRecord {
            named: named
                .iter()
                .filter_map(|&c| crate::classes::spoken_name(c).map(String::from))
                .collect(),
            guidance: g,
            all_visible,
            traversable,
            seconds,
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    if records.is_empty() {
        return Err(Error::Invalid("no query could be answered".into()));
    }
    latencies.sort_by(f64::total_cmp);
    let median = latencies[latencies.len() / 2];
    let source = match args.objects {
        crate::cli::ObjectSource::Annotations => "annotations",
        crate::cli::ObjectSource::Detector => "detections",
    };
    println!(
        "{} queries over {} scan(s), keywords from the {source}: {:.1}% of instructions name only objects visible along the path; {}/{} routes walk only true edges; guide latency median {:.0} ms (max {:.0} ms)",
        records.len(),
        loaded.len(),
        100.0 * visible_ok as f64 / records.len() as f64,
        traversable_ok,
        records.len(),
        median * 1e3,
        latencies.last().copied().unwrap_or(0.0) * 1e3
    );
    if let Some(out) = &args.out {
        crate::io::write_json(out, &records)?;
    }
    Ok(())
}

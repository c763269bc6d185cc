//! `demo`: the main job on the built-in default: generate a house, map it, score the map and
//! guide through it.

use std::path::{Path, PathBuf};

use clap::Args;

use super::map::{EvalMapArgs, MapArgs, ObjectSource, eval_map_cmd, map_with};
use super::progress::Bars;
use crate::device::DeviceChoice;
use crate::error::{Error, Result};
use crate::mapper::floor::TopDown;
use crate::matterport::{self, ScansDir};
use crate::world::WorldConfig;
use crate::world::generate::generate_world;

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
    /// The capture preset (`real`, the default, or `clean`); replaces the world config's `capture`.
    #[arg(long)]
    pub capture: Option<crate::world::Preset>,
    /// Storeys of the house (1 to 3; default: the world config's, 1).
    #[arg(long)]
    pub storeys: Option<usize>,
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
    /// Detections below this score are not objects.
    #[arg(long, default_value_t = 0.5)]
    pub score: f32,
    #[command(flatten)]
    pub keywords: super::guide::KeywordScoreArg,
}

pub fn demo(args: &DemoArgs, device: DeviceChoice) -> Result<()> {
    // Checked before the house is drawn; `demo_routes` reads it.
    args.keywords.get()?;
    let mut config: WorldConfig = match &args.world_config {
        Some(p) => crate::io::read_json(p)?,
        None => WorldConfig::default(),
    };
    if let Some(p) = args.capture {
        config.capture = crate::world::CaptureConfig::preset(p);
    }
    if let Some(n) = args.storeys {
        config.storeys = n;
    }
    config.validate()?;
    let summaries = generate_world(&args.out, args.seed, 1, &config, &Bars::new())?;
    let s = &summaries[0];
    println!("generated house {} in {}", s.scan, args.out.display());
    for (what, file) in [
        ("floor plan and ground-truth graph", "floorplan.png"),
        ("skybox faces", "matterport_skybox_images"),
        ("8 views per viewpoint", "views"),
        ("object ground truth (COCO)", "views_coco.json"),
    ] {
        println!("  {:<35}{}", format!("{what}:"), s.dir.join(file).display());
    }
    let truth = ScansDir::new(&args.out).connectivity_path(&s.scan);
    println!("  navigation graph:                  {}", truth.display());
    // Map it and score the map.
    let map = MapArgs {
        scans: args.out.clone(),
        scan: s.scan.clone(),
        all: false,
        shard: None,
        objects: args.objects,
        detector: args.detector.clone(),
        detector_config: None,
        detector_weights: None,
        score: args.score,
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
    // A rule with the object condition detects every view; without it, the guide detects only the
    // views its routes' keywords read.
    let (_, top) = map_with(&map, &rule, rule.use_objects, device)?;
    eval_map_cmd(&EvalMapArgs {
        pred: Some(map.out.clone()),
        truth,
        distance_rule: None,
        paths: 30,
        seed: args.seed,
        json: false,
    })?;
    demo_routes(args, &s.scan, &map.out, &rule, top.as_ref(), device)
}

/// The demo's guiding: start viewpoints drawn with the seed, each goal the farthest viewpoint on the
/// map, the instruction printed and the route drawn (over `top`, the map picture's top-down
/// picture of the house). With detected objects and a `rule` that did not detect them for the map,
/// the views the routes' keywords read are detected first.
fn demo_routes(
    args: &DemoArgs,
    scan: &str,
    map: &Path,
    rule: &crate::mapper::MapperConfig,
    top: Option<&TopDown>,
    device: DeviceChoice,
) -> Result<()> {
    let viewpoints = matterport::read_connectivity(map)?;
    let scans = ScansDir::new(&args.out);
    let routes = crate::guide::demo_routes(&viewpoints, args.routes, args.seed)
        .ok_or_else(|| Error::Invalid(format!("the map {} has no edge to walk", map.display())))?;
    let weight = crate::guide::EdgeWeight::Hops;
    let objects_file = match args.objects {
        ObjectSource::Annotations => None,
        ObjectSource::Detector if rule.use_objects => Some(
            args.out
                .join(scan)
                .join(crate::mapper::detect::DETECTIONS_FILE),
        ),
        ObjectSource::Detector => {
            let detector =
                crate::detector::load::load_folder(&args.detector, None, None, &device.device()?)?;
            let paths: Vec<Vec<usize>> = routes
                .iter()
                .filter_map(|&(_, from, to)| {
                    crate::guide::shortest_path(&viewpoints, from, to, weight)
                })
                .collect();
            let path = crate::guide::detect_along(
                &scans,
                scan,
                &viewpoints,
                &paths,
                &crate::mapper::detect::ViewDetector {
                    model: &detector.model,
                    config: &detector.config,
                    weights: &detector.weights,
                    score_thresh: args.score,
                    view_size: (rule.view_width, rule.view_height),
                },
                &Bars::new(),
            )?;
            println!("objects along the routes detected -> {}", path.display());
            Some(path)
        }
    };
    let (objects, spec) = crate::guide::load_objects(&args.out, scan, objects_file.as_deref())?;
    let translator = crate::nmt::translate::Translator::load(&args.nmt, &device.device()?)?;
    for (r, from, to) in routes {
        let q = crate::guide::Query {
            scan,
            viewpoints: &viewpoints,
            objects: &objects,
            from,
            to,
            weight,
            keyword_score: args.keywords.keyword_score,
            spec,
            seed: args.seed.wrapping_add(r as u64),
        };
        let g = crate::guide::answer(&q, &translator)?;
        let png = args.out.join(format!("{scan}_route_{}.png", r + 1));
        let picture = crate::guide::route::render(&viewpoints, &g, top, |id, view| {
            crate::guide::view_image(&scans, scan, &viewpoints, id, view)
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

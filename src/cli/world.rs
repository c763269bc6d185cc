//! `world` and `views`: generating houses, and cutting views from a scan's skyboxes.

use std::path::PathBuf;

use super::parse_size;
use super::progress::Bars;
use crate::error::{Error, Result};
use crate::matterport::ScansDir;
use crate::views;
use crate::world::WorldConfig;
use crate::world::generate::generate_world;
use clap::Args;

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
    /// Storeys per house (1 to 3), joined by flights of stairs (default: the configuration's, 1).
    #[arg(long)]
    pub storeys: Option<usize>,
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
    /// The grid the viewpoints of a room are drawn around, in metres (2.75 by default).
    #[arg(long)]
    pub spacing: Option<f32>,
    /// Skip the annotated views (skyboxes and graph only).
    #[arg(long)]
    pub no_views: bool,
    /// The capture preset: `real` (the default: per-panorama exposure, noise, JPEG, the tripod,
    /// shadows, gloss, rugs) or `clean` (the renderer's pictures); replaces the config's `capture`.
    #[arg(long)]
    pub capture: Option<crate::world::Preset>,
    /// Only these capture effects of `real`, the others off (comma-separated: exposure,
    /// white_balance, tone, vignetting, noise, jpeg, tripod, shadows, gloss, rugs).
    #[arg(long, conflicts_with = "capture", value_delimiter = ',')]
    pub capture_only: Option<Vec<String>>,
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

fn world_config(args: &WorldArgs) -> Result<WorldConfig> {
    let mut config: WorldConfig = match &args.config {
        Some(path) => crate::io::read_json(path)?,
        None => WorldConfig::default(),
    };
    if let Some(v) = args.storeys {
        config.storeys = v;
    }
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
    if let Some(v) = args.spacing {
        config.spacing = v;
    }
    if args.no_views {
        config.views = false;
    }
    if let Some(p) = args.capture {
        config.capture = crate::world::CaptureConfig::preset(p);
    }
    if let Some(effects) = &args.capture_only {
        let names: Vec<&str> = effects.iter().map(String::as_str).collect();
        config.capture = crate::world::CaptureConfig::only(&names)
            .map_err(|e| Error::Invalid(format!("--capture-only: {e}")))?;
    }
    config.validate()?;
    Ok(config)
}

pub fn world_cmd(args: &WorldArgs) -> Result<()> {
    if args.houses == 0 {
        return Err(Error::Invalid("--houses must be at least 1".into()));
    }
    let config = world_config(args)?;
    generate_world(&args.out, args.seed, args.houses, &config, &Bars::new())?;
    Ok(())
}

pub fn views_cmd(args: &ViewsArgs) -> Result<()> {
    if args.headings == 0 {
        return Err(Error::Invalid("--headings must be at least 1".into()));
    }
    if args.width == 0 || args.height == 0 || !(args.vfov > 0.0 && args.vfov < 180.0) {
        return Err(Error::Invalid(
            "--width/--height must be positive and --vfov in (0, 180)".into(),
        ));
    }
    let camera = views::Camera {
        width: args.width,
        height: args.height,
        vfov_deg: args.vfov,
        headings: args.headings,
        elevation_deg: args.elevation,
    };
    let scans = ScansDir::new(&args.scans);
    let n = views::write_views(
        &scans,
        &args.scan,
        args.viewpoint.as_deref(),
        &camera,
        &args.out,
        &Bars::new(),
    )?;
    println!("wrote {n} views to {}", args.out.display());
    Ok(())
}

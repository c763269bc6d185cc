//! Answering a guide query from files and a trained instruction model: the objects of a scan's
//! views, a viewpoint's index, hop distances on the map, the planned route put into English, and
//! the views the route picture shows.

use std::path::Path;

use image::RgbImage;

use super::{Guidance, Query, plan};
use crate::error::{Error, Result};
use crate::mapper::detect::{ROUTE_DETECTIONS_FILE, ViewDetector, detect_views};
use crate::mapper::features::{ObjectMap, objects_from_annotations};
use crate::matterport::{self, ScansDir, Viewpoint};
use crate::nmt::translate::Translator;
use crate::progress::Progress;
use crate::views::{Skybox, ViewSpec};

/// Detects the objects of the views the keywords of `paths` (indices into `viewpoints`) read
/// ([`super::keyword_views`]) and writes them to the scan's [`ROUTE_DETECTIONS_FILE`]: for a map
/// made without objects, guiding needs these views only, not the whole scan's. Returns the file.
pub fn detect_along(
    scans: &ScansDir,
    scan: &str,
    viewpoints: &[Viewpoint],
    paths: &[Vec<usize>],
    detector: &ViewDetector,
    progress: &dyn Progress,
) -> Result<std::path::PathBuf> {
    let mut wanted: std::collections::BTreeMap<usize, std::collections::BTreeSet<usize>> =
        Default::default();
    for path in paths {
        for (i, view) in super::keyword_views(viewpoints, path) {
            wanted.entry(i).or_default().insert(view);
        }
    }
    let views: Vec<(&Viewpoint, Vec<usize>)> = wanted
        .into_iter()
        .map(|(i, views)| (&viewpoints[i], views.into_iter().collect()))
        .collect();
    progress.start("detecting along the routes", views.len() as u64);
    let path = detect_views(
        scans,
        scan,
        &views,
        ROUTE_DETECTIONS_FILE,
        detector,
        true,
        progress,
    )?;
    progress.finish();
    Ok(path)
}

/// The objects of a scan's views (`objects`, or the scan's `views_coco.json` under the scans folder
/// `scans`) and the camera of those views (R2R's, at the size of the file's images).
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

/// A view of a viewpoint: the scan's `views/{vp}_{i}.jpg` when written, else cut from the skybox;
/// `None` when neither can be read.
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

/// The index of viewpoint `id` in `viewpoints`, or an error naming the scan and the id.
pub fn viewpoint_index(viewpoints: &[Viewpoint], scan: &str, id: &str) -> Result<usize> {
    matterport::find_viewpoint(viewpoints, scan, id)?;
    Ok(viewpoints
        .iter()
        .position(|v| v.image_id == id)
        .unwrap_or(0))
}

/// Hop distances from `from` over the navigable edges (`unobstructed`) into included viewpoints;
/// `None` where the map does not reach.
pub fn hops_from(viewpoints: &[Viewpoint], from: usize) -> Vec<Option<usize>> {
    let adj = crate::graph::adjacency(viewpoints.len(), |i, j| {
        viewpoints[i].unobstructed.get(j) == Some(&true) && viewpoints[j].included
    });
    crate::graph::hops(&adj, from)
}

/// Plans a query ([`plan`]) and writes its instruction with `translator`. A route along which no
/// object is seen is an error (there is nothing to name).
pub fn answer(q: &Query, translator: &Translator) -> Result<Guidance> {
    let mut g = plan(q)?;
    if g.leg_phrases.is_empty() {
        return Err(Error::Invalid(format!(
            "no object is seen along the path from `{}` to `{}`: nothing to name",
            g.from, g.to
        )));
    }
    // One instruction per leg, the legs decoded together.
    let ids = g
        .leg_phrases
        .iter()
        .map(|p| translator.phrase_ids(&p.split_whitespace().map(String::from).collect::<Vec<_>>()))
        .collect::<Result<Vec<_>>>()?;
    let sentences: Vec<String> = translator
        .translate(&ids)
        .iter()
        .map(|s| crate::nmt::detokenize(s))
        .collect();
    g.instruction = sentences.join(" ");
    g.r2r.instructions = vec![g.instruction.clone()];
    Ok(g)
}

/// The demo's routes on a map: for each of `routes` rounds a start drawn with `seed` among the
/// included viewpoints that have an edge, and as goal the viewpoint farthest from it in hops (the
/// lowest index among the farthest); rounds whose goal is the start are skipped. Returns `(round,
/// from, to)` for each route.
pub fn demo_routes(
    viewpoints: &[Viewpoint],
    routes: usize,
    seed: u64,
) -> Option<Vec<(usize, usize, usize)>> {
    use rand::{Rng, SeedableRng};
    let starts: Vec<usize> = (0..viewpoints.len())
        .filter(|&i| viewpoints[i].included && viewpoints[i].unobstructed.iter().any(|&e| e))
        .collect();
    if starts.is_empty() {
        return None;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for r in 0..routes {
        let from = starts[rng.random_range(0..starts.len())];
        let hops = hops_from(viewpoints, from);
        let to = (0..viewpoints.len())
            .max_by_key(|&i| (hops[i].unwrap_or(0), std::cmp::Reverse(i)))
            .unwrap_or(from);
        if to != from {
            out.push((r, from, to));
        }
    }
    Some(out)
}

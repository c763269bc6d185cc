//! Per-viewpoint features for the mapper: the objects of each of the 8 views, sorted left to right
//! so the views read as one panorama, and each view's SIFT descriptors, cached on disk per viewpoint
//! (keyed by the skybox files and the settings) so a rerun with other thresholds redoes nothing.

use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::path::Path;

use rayon::prelude::*;

use super::MapperConfig;
use super::floor::{self, FloorMap};
use crate::coco::Dataset;
use crate::error::{Error, IoContext, Result};
use crate::matterport::{SKYBOX_FACES, ScansDir, Viewpoint};
use crate::progress::Progress;
use crate::sift::{self, Descriptor, Plane, SiftParams};
use crate::views::{Skybox, VIEWS_PER_VIEWPOINT, ViewSpec};

/// One view's objects (category ids, left to right) and SIFT descriptors.
#[derive(Clone, Debug, Default)]
pub struct ViewFeatures {
    pub classes: Vec<u32>,
    /// Boxes `[x, y, w, h]` of the objects, in the same order.
    pub boxes: Vec<[f64; 4]>,
    pub descriptors: Vec<Descriptor>,
}

/// The 8 views of one viewpoint, its floor map when the free-floor test is used, and its skybox
/// when the stairs test judges a pair of it (a sloped walk is sampled in the panoramas themselves).
#[derive(Clone, Debug, Default)]
pub struct ViewpointFeatures {
    pub views: Vec<ViewFeatures>,
    pub floor: Option<FloorMap>,
    pub skybox: Option<Skybox>,
}

impl ViewpointFeatures {
    /// A viewpoint's features from its objects and its 8 views' descriptors.
    pub fn assemble(v: &Viewpoint, objects: &ObjectMap, descriptors: Vec<Vec<Descriptor>>) -> Self {
        let views = descriptors
            .into_iter()
            .enumerate()
            .map(|(i, descriptors)| {
                let objs = objects
                    .get(&(v.image_id.clone(), i))
                    .map(Vec::as_slice)
                    .unwrap_or_default();
                ViewFeatures {
                    classes: objs.iter().map(|o| o.class_id).collect(),
                    boxes: objs.iter().map(|o| o.bbox).collect(),
                    descriptors,
                }
            })
            .collect();
        Self {
            views,
            floor: None,
            skybox: None,
        }
    }
}

/// One object in a view: its category, its box `[x, y, w, h]` and the detector's score (1 for an
/// annotation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewObject {
    pub class_id: u32,
    pub bbox: [f64; 4],
    pub score: f32,
}

/// Objects per (viewpoint, view index), from a COCO file of the views, left to right.
pub type ObjectMap = HashMap<(String, usize), Vec<ViewObject>>;

/// Reads the objects of a scan's views from its COCO annotations (`views_coco.json`): the oracle
/// object source. Images name their viewpoint and view index by the `viewpoint`/`heading_index`
/// fields or by the file name `{viewpoint}_{index}.jpg`.
pub fn objects_from_annotations(path: &Path) -> Result<ObjectMap> {
    let coco: Dataset = crate::io::read_json(path)?;
    let mut image_key = HashMap::new();
    for img in &coco.images {
        let key = match (&img.viewpoint, img.heading_index) {
            (Some(v), Some(i)) => (v.clone(), i as usize),
            _ => {
                let stem = img
                    .file_name
                    .trim_end_matches(".jpg")
                    .trim_end_matches(".png");
                let (v, i) = stem.rsplit_once('_').ok_or_else(|| {
                    Error::format(
                        path,
                        format!(
                            "image {}: `{}` is not `{{viewpoint}}_{{index}}.jpg`",
                            img.id, img.file_name
                        ),
                    )
                })?;
                let i = i.parse().map_err(|_| {
                    Error::format(
                        path,
                        format!("image {}: bad view index in `{}`", img.id, img.file_name),
                    )
                })?;
                (v.to_string(), i)
            }
        };
        image_key.insert(img.id, key);
    }
    let mut objects: ObjectMap = HashMap::new();
    for a in &coco.annotations {
        let key = image_key.get(&a.image_id).ok_or_else(|| {
            Error::format(
                path,
                format!("annotation {} names unknown image {}", a.id, a.image_id),
            )
        })?;
        objects.entry(key.clone()).or_default().push(ViewObject {
            class_id: a.category_id,
            bbox: a.bbox,
            score: a.score.unwrap_or(1.0) as f32,
        });
    }
    for list in objects.values_mut() {
        // Left to right by the box centre.
        list.sort_by(|p, q| {
            (p.bbox[0] + p.bbox[2] / 2.0).total_cmp(&(q.bbox[0] + q.bbox[2] / 2.0))
        });
    }
    Ok(objects)
}

/// Feeds the sizes and modification times of a viewpoint's skybox files to `h`, so a cache keyed by
/// it goes stale when a face is rewritten.
pub(super) fn hash_skyboxes(scans: &ScansDir, scan: &str, viewpoint: &str, h: &mut impl Hasher) {
    for k in 0..SKYBOX_FACES {
        if let Ok(meta) = std::fs::metadata(scans.skybox_path(scan, viewpoint, k)) {
            meta.len().hash(h);
            meta.modified().ok().hash(h);
        }
    }
}

/// A key for the cached SIFT of one viewpoint: the skybox files' sizes and times and the settings.
fn cache_key(
    scans: &ScansDir,
    scan: &str,
    viewpoint: &str,
    config: &MapperConfig,
    params: &SiftParams,
) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (config.view_width, config.view_height).hash(&mut h);
    serde_json::to_string(params)
        .unwrap_or_default()
        .hash(&mut h);
    hash_skyboxes(scans, scan, viewpoint, &mut h);
    h.finish()
}

const MAGIC: &[u8; 4] = b"WFS1";

fn read_cache(path: &Path, key: u64) -> Option<Vec<Vec<Descriptor>>> {
    let bytes = std::fs::read(path).ok()?;
    let (head, mut rest) = bytes.split_at_checked(12)?;
    if &head[..4] != MAGIC || u64::from_le_bytes(head[4..12].try_into().ok()?) != key {
        return None;
    }
    let mut views = Vec::with_capacity(VIEWS_PER_VIEWPOINT);
    for _ in 0..VIEWS_PER_VIEWPOINT {
        let (n, r) = rest.split_at_checked(4)?;
        let n = u32::from_le_bytes(n.try_into().ok()?) as usize;
        let (d, r) = r.split_at_checked(n * 128)?;
        views.push(
            d.chunks_exact(128)
                .map(|c| c.try_into().expect("128 bytes"))
                .collect(),
        );
        rest = r;
    }
    rest.is_empty().then_some(views)
}

fn write_cache(path: &Path, key: u64, views: &[Vec<Descriptor>]) -> Result<()> {
    let mut bytes = MAGIC.to_vec();
    bytes.extend_from_slice(&key.to_le_bytes());
    for v in views {
        bytes.extend_from_slice(&(v.len() as u32).to_le_bytes());
        for d in v {
            bytes.extend_from_slice(d);
        }
    }
    crate::io::write_atomic(path, &bytes)
}

/// The SIFT descriptors of a viewpoint's 8 views.
fn sift_of_skybox(
    skybox: &Skybox,
    v: &Viewpoint,
    config: &MapperConfig,
    params: &SiftParams,
) -> Result<Vec<Vec<Descriptor>>> {
    (0..VIEWS_PER_VIEWPOINT)
        .map(|i| {
            let spec = ViewSpec::r2r(i).with_size(config.view_width, config.view_height);
            let plane = Plane::from_rgb(&skybox.view(v, &spec));
            sift::detect_and_compute(&plane, params).map(|(_, d)| d)
        })
        .collect()
}

/// One viewpoint's SIFT descriptors of its 8 views, from the cache under `cache` or computed from
/// its skybox (`skybox`, or read when `None`) and cached.
fn sift_descriptors(
    scans: &ScansDir,
    scan: &str,
    v: &Viewpoint,
    config: &MapperConfig,
    cache: Option<&Path>,
    skybox: Option<&Skybox>,
) -> Result<Vec<Vec<Descriptor>>> {
    let params = SiftParams::default();
    let file = cache.map(|d| d.join(format!("{}.sift", v.image_id)));
    let key = cache_key(scans, scan, &v.image_id, config, &params);
    if let Some(d) = file.as_deref().and_then(|p| read_cache(p, key)) {
        return Ok(d);
    }
    let d = match skybox {
        Some(skybox) => sift_of_skybox(skybox, v, config, &params)?,
        None => sift_of_skybox(&Skybox::load(scans, scan, &v.image_id)?, v, config, &params)?,
    };
    if let Some(p) = &file {
        write_cache(p, key, &d)?;
    }
    Ok(d)
}

/// One viewpoint's SIFT descriptors (when the config uses SIFT) and floor map (when it uses the
/// free-floor test), each from the cache or computed; the skybox is read only when one is missing.
fn viewpoint_features(
    scans: &ScansDir,
    scan: &str,
    v: &Viewpoint,
    config: &MapperConfig,
    cache: Option<&Path>,
) -> Result<(Vec<Vec<Descriptor>>, Option<FloorMap>)> {
    let (radius, cell) = (config.floor_radius(), config.floor_cell);
    // Floor maps of different extents (rules with other distances) live side by side.
    let floor_file = cache.map(|d| d.join(format!("{}.r{:.0}.floor", v.image_id, radius * 1000.0)));
    let floor_key = floor::cache_key(
        |h| hash_skyboxes(scans, scan, &v.image_id, h),
        v,
        radius,
        cell,
    );
    let mut floor_map = match &floor_file {
        Some(p) if config.use_floor => floor::read_cache(p, floor_key, cell, v),
        _ => None,
    };
    let need_floor = config.use_floor && floor_map.is_none();
    let skybox = if need_floor {
        Some(Skybox::load(scans, scan, &v.image_id)?)
    } else {
        None
    };
    let descriptors = if config.use_sift {
        sift_descriptors(scans, scan, v, config, cache, skybox.as_ref())?
    } else {
        vec![Vec::new(); VIEWS_PER_VIEWPOINT]
    };
    if let Some(skybox) = &skybox {
        let m = FloorMap::project(skybox, v, radius, cell);
        if let Some(p) = &floor_file {
            floor::write_cache(p, floor_key, &m)?;
        }
        floor_map = Some(m);
    }
    Ok((descriptors, floor_map))
}

/// Adds the SIFT descriptors of the viewpoints marked in `need` to their `features` (from the
/// cache or computed, in parallel), for the joins' ranking (`MapperConfig::join_sift_window`).
pub fn add_sift(
    scans: &ScansDir,
    scan: &str,
    viewpoints: &[Viewpoint],
    need: &[bool],
    config: &MapperConfig,
    cache: Option<&Path>,
    features: &mut [ViewpointFeatures],
) -> Result<()> {
    features
        .par_iter_mut()
        .zip(viewpoints.par_iter().zip(need))
        .filter(|(_, (v, need))| **need && v.included)
        .try_for_each(|(f, (v, _))| {
            let descriptors = sift_descriptors(scans, scan, v, config, cache, None)?;
            for (view, d) in f.views.iter_mut().zip(descriptors) {
                view.descriptors = d;
            }
            Ok(())
        })
}

/// Features of every viewpoint: objects from `objects`, SIFT and floor maps (when the config uses
/// them) computed in parallel and cached under `cache`.
pub fn compute(
    scans: &ScansDir,
    scan: &str,
    viewpoints: &[Viewpoint],
    objects: &ObjectMap,
    config: &MapperConfig,
    cache: Option<&Path>,
    progress: &dyn Progress,
) -> Result<Vec<ViewpointFeatures>> {
    if let Some(dir) = cache {
        std::fs::create_dir_all(dir).at(dir)?;
    }
    let on_stairs = stairs_viewpoints(viewpoints, config);
    viewpoints
        .par_iter()
        .zip(&on_stairs)
        .map(|(v, &on_stairs)| {
            // Excluded viewpoints take no part in the graph (the simulator's rule): no features.
            let (descriptors, floor) = if v.included {
                viewpoint_features(scans, scan, v, config, cache)?
            } else {
                (vec![Vec::new(); VIEWS_PER_VIEWPOINT], None)
            };
            progress.advance(1);
            let mut f = ViewpointFeatures::assemble(v, objects, descriptors);
            f.floor = floor;
            if on_stairs {
                f.skybox = Some(Skybox::load(scans, scan, &v.image_id)?);
            }
            Ok(f)
        })
        .collect()
}

/// Which viewpoints have a pair the stairs test judges ([`MapperConfig::stairs_candidate`]).
fn stairs_viewpoints(viewpoints: &[Viewpoint], config: &MapperConfig) -> Vec<bool> {
    let mut on = vec![false; viewpoints.len()];
    if config.stairs_max_climb <= config.floor_max_step || !config.use_floor {
        return on;
    }
    let xy: Vec<[f64; 2]> = viewpoints.iter().map(|v| [v.pose[3], v.pose[7]]).collect();
    for (a, b) in super::candidate_pairs(&xy, config.max_distance) {
        let (va, vb) = (&viewpoints[a], &viewpoints[b]);
        let distance = (xy[a][0] - xy[b][0]).hypot(xy[a][1] - xy[b][1]);
        let climb = (super::floor_height(va) - super::floor_height(vb)).abs();
        if va.included && vb.included && config.stairs_candidate(climb, distance) {
            on[a] = true;
            on[b] = true;
        }
    }
    on
}

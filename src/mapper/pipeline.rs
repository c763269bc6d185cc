//! Mapping a scan end to end, as `wayfinder map` and `bench map` run it: the scan's viewpoints,
//! the objects of their views (ground-truth annotations or a detector's), the per-viewpoint
//! features, the pair decisions and the connectivity graph; and the pictures and baselines that go
//! with a map.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::detect::{ViewDetector, detect_scan};
use super::eval::{MapScores, evaluate};
use super::features::{self, objects_from_annotations};
use super::floor::{self, FloorMap};
use super::{
    MapperConfig, PairDecision, candidate_pairs, check_same_viewpoints, join, join_sift_viewpoints,
    judge, same_floor, to_connectivity,
};
use crate::detector::load::LoadedDetector;
use crate::detector::{MaskRcnn, MaskRcnnConfig};
use crate::error::{Error, Result};
use crate::matterport::{ScansDir, Viewpoint, read_connectivity};
use crate::progress::Progress;
use crate::views::Skybox;

/// Where the objects of the views come from.
pub enum Objects<'a> {
    /// Nowhere: the rule uses no objects (ours), so none are read or detected.
    Unused,
    /// The scan's `views_coco.json` (ground truth).
    Annotations,
    /// A detector run on every view (its detections cached in the scan's `views_detected.json`).
    Detector {
        model: &'a MaskRcnn,
        config: &'a MaskRcnnConfig,
        /// The weights file, for the detections' cache key.
        weights: &'a Path,
        /// Detections scoring below this are dropped.
        score_thresh: f32,
    },
}

impl<'a> Objects<'a> {
    /// The objects `detector` finds on the views, those scoring below `score_thresh` dropped.
    pub fn detected_by(detector: &'a LoadedDetector, score_thresh: f32) -> Self {
        Objects::Detector {
            model: &detector.model,
            config: &detector.config,
            weights: &detector.weights,
            score_thresh,
        }
    }
}

/// What to map.
pub struct MapRequest<'a> {
    /// The scans folder (Matterport's layout).
    pub scans: &'a Path,
    pub scan: &'a str,
    pub objects: Objects<'a>,
    pub config: &'a MapperConfig,
    /// Keep per-viewpoint features under `{scan}/mapper_cache` and the detections in
    /// `{scan}/views_detected.json`, and reuse them; without, everything is recomputed.
    pub cache: bool,
}

/// Seconds spent in each stage of [`map_scan`].
#[derive(Clone, Copy, Debug, Default)]
pub struct StageSeconds {
    /// Reading the annotations, or detecting on every view.
    pub objects: f64,
    /// Skyboxes loaded, views cut, SIFT and floor maps (as the rule uses them).
    pub features: f64,
    /// The pair decisions and the graph.
    pub decide: f64,
}

/// A mapped scan.
pub struct MapOutcome {
    /// The scan's viewpoints as its connectivity file has them (poses, inclusion).
    pub viewpoints: Vec<Viewpoint>,
    /// Every candidate pair with its tests.
    pub decisions: Vec<PairDecision>,
    /// The map in Matterport's connectivity format.
    pub graph: Vec<Viewpoint>,
    /// The detections file, when a detector made the objects.
    pub detections: Option<PathBuf>,
    pub seconds: StageSeconds,
}

impl MapOutcome {
    /// The number of navigable pairs (the map's edges).
    pub fn edges(&self) -> usize {
        self.decisions.iter().filter(|d| d.navigable).count()
    }
}

/// Maps `request.scan`: objects, features, decisions, graph. Reports the detection and feature
/// stages to `progress`.
pub fn map_scan(request: &MapRequest, progress: &dyn Progress) -> Result<MapOutcome> {
    let scans = ScansDir::new(request.scans);
    let scan = request.scan;
    let config = request.config;
    let viewpoints = scans.viewpoints(scan)?;
    if viewpoints.is_empty() {
        return Err(Error::format(
            scans.connectivity_path(scan),
            "the scan has no viewpoints",
        ));
    }
    let included: Vec<&Viewpoint> = viewpoints.iter().filter(|v| v.included).collect();
    crate::views::check_skyboxes(&scans, scan, &included)?;
    let start = Instant::now();
    let (objects, detections) = match &request.objects {
        Objects::Unused => (Default::default(), None),
        Objects::Annotations => {
            let path = request.scans.join(scan).join("views_coco.json");
            if !path.is_file() {
                return Err(Error::Missing {
                    path,
                    what: "the scan's view annotations (--objects annotations)".into(),
                });
            }
            (objects_from_annotations(&path)?, None)
        }
        Objects::Detector {
            model,
            config: det_cfg,
            weights,
            score_thresh,
        } => {
            let detector = ViewDetector {
                model,
                config: det_cfg,
                weights,
                score_thresh: *score_thresh,
                view_size: (config.view_width, config.view_height),
            };
            progress.start("detecting", included.len() as u64);
            let path = detect_scan(
                &scans,
                scan,
                &viewpoints,
                &detector,
                request.cache,
                progress,
            )?;
            progress.finish();
            (objects_from_annotations(&path)?, Some(path))
        }
    };
    let objects_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let cache = request
        .cache
        .then(|| request.scans.join(scan).join("mapper_cache"));
    progress.start("features", viewpoints.len() as u64);
    let mut features = features::compute(
        &scans,
        scan,
        &viewpoints,
        &objects,
        config,
        cache.as_deref(),
        progress,
    )?;
    progress.finish();
    let features_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let mut decisions = judge(&viewpoints, &features, config);
    // The joins' near ties read SIFT: only the viewpoints they involve get it.
    let need = join_sift_viewpoints(viewpoints.len(), &decisions, config);
    if need.contains(&true) {
        features::add_sift(
            &scans,
            scan,
            &viewpoints,
            &need,
            config,
            cache.as_deref(),
            &mut features,
        )?;
    }
    join(&viewpoints, &features, config, &mut decisions);
    let graph = to_connectivity(&viewpoints, &decisions);
    Ok(MapOutcome {
        viewpoints,
        decisions,
        graph,
        detections,
        seconds: StageSeconds {
            objects: objects_seconds,
            features: features_seconds,
            decide: start.elapsed().as_secs_f64(),
        },
    })
}

/// The distance rule alone on a graph's own poses: every included pair within `d` metres.
pub fn distance_rule_graph(truth: &[Viewpoint], d: f64) -> Vec<Viewpoint> {
    let xy: Vec<[f64; 2]> = truth.iter().map(|v| [v.pose[3], v.pose[7]]).collect();
    let decisions: Vec<PairDecision> = candidate_pairs(&xy, d)
        .into_iter()
        .map(|(a, b)| PairDecision {
            a,
            b,
            distance: (xy[a][0] - xy[b][0]).hypot(xy[a][1] - xy[b][1]),
            objects: [0.0; 2],
            sift: [0; 2],
            floor: None,
            floor_run: None,
            standing_run: None,
            climb: (super::floor_height(&truth[a]) - super::floor_height(&truth[b])).abs(),
            navigable: truth[a].included && truth[b].included,
            joinable: true,
            joined: false,
            demoted: false,
            witness: None,
            witness_run: None,
        })
        .collect();
    to_connectivity(truth, &decisions)
}

/// How far around each camera the top-down picture reaches (m), and the floor left to the next
/// camera around each (its tripod).
const TOP_DOWN_RADIUS: f64 = 3.0;
const TOP_DOWN_SKIP: f64 = 0.45;

/// The top-down picture of `scan` from its included viewpoints' skyboxes (floor maps of 4 cm
/// cells, mosaicked): what the map and route pictures are drawn over.
pub fn top_down(scans: &Path, scan: &str, viewpoints: &[Viewpoint]) -> Result<floor::TopDown> {
    use rayon::prelude::*;
    let dir = ScansDir::new(scans);
    let included: Vec<(usize, &Viewpoint)> = viewpoints
        .iter()
        .enumerate()
        .filter(|(_, v)| v.included)
        .collect();
    let maps = included
        .par_iter()
        .map(|(_, v)| {
            let sky = Skybox::load(&dir, scan, &v.image_id)?;
            Ok(FloorMap::project(&sky, v, TOP_DOWN_RADIUS, 0.04))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(floor::TopDown {
        viewpoints: included.iter().map(|(i, _)| *i).collect(),
        cameras: included
            .iter()
            .map(|(_, v)| [v.position()[0], v.position()[1]])
            .collect(),
        maps,
        skip: TOP_DOWN_SKIP,
    })
}

/// Paints `top` under a plot of `panels` (one per storey), washed towards white so that the
/// lines over it stand out: each panel from the maps of its storey's level.
pub fn paint_top_down(
    canvas: &mut crate::draw::Canvas,
    top: &floor::TopDown,
    panels: &[crate::draw::Panel],
) {
    let mut on_level: Vec<Vec<bool>> = Vec::new();
    for panel in panels {
        let mut flags = vec![false; panel.pos.len()];
        for &i in &panel.storey.level {
            flags[i] = true;
        }
        on_level.push(flags);
    }
    canvas.paint(|p| {
        let k = panels
            .iter()
            .position(|q| (q.x_range.0..q.x_range.1).contains(&p[0]))?;
        let (shift, level) = (panels[k].shift, &on_level[k]);
        top.color_among([(p[0] - shift) as f64, p[1] as f64], |i| {
            level.get(i).copied().unwrap_or(false)
        })
        .map(|c| c.map(|v| (v as f32 * 0.7 + 255.0 * 0.3) as u8))
    });
}

/// A top-down plot of a predicted graph over the truth: viewpoints, predicted edges (green when
/// true, red when not) and missing true edges (dashed grey), over the house's top-down picture
/// when given; one panel per storey ([`crate::draw::Canvas::over_storeys`]), a flight's stops and
/// their edges on the storeys below and above it.
pub fn map_picture(
    pred: &[Viewpoint],
    truth: &[Viewpoint],
    top: Option<&floor::TopDown>,
) -> image::RgbImage {
    let (mut canvas, panels) = crate::draw::Canvas::over_storeys(truth);
    if let Some(top) = top {
        paint_top_down(&mut canvas, top, &panels);
    }
    let n = truth.len();
    for panel in &panels {
        for i in 0..n {
            for j in i + 1..n {
                let (p, t) = (pred[i].unobstructed[j], truth[i].unobstructed[j]);
                if let Some((a, b)) = panel.edge(i, j).filter(|_| t && !p) {
                    canvas.line(a, b, 1.5, [150, 150, 150], Some(6.0));
                }
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                if let Some((a, b)) = panel.edge(i, j).filter(|_| pred[i].unobstructed[j]) {
                    let color = if truth[i].unobstructed[j] {
                        [40, 170, 60]
                    } else {
                        [220, 40, 40]
                    };
                    canvas.line(a, b, 2.5, color, None);
                }
            }
        }
        for p in panel.pos.iter().flatten() {
            canvas.disc(*p, 5.0, [30, 60, 200]);
        }
    }
    canvas.captions(&panels);
    canvas.image
}

/// Every pair decision of a map as a JSON record, with the two viewpoints' ids (`a_id`, `b_id`).
pub fn decision_records(outcome: &MapOutcome) -> Vec<serde_json::Value> {
    outcome
        .decisions
        .iter()
        .map(|d| {
            let mut v = serde_json::to_value(d).unwrap_or_default();
            v["a_id"] = outcome.viewpoints[d.a].image_id.clone().into();
            v["b_id"] = outcome.viewpoints[d.b].image_id.clone().into();
            v
        })
        .collect()
}

/// The map [`score_maps`] scores.
#[derive(Clone, Copy, Debug)]
pub enum Prediction<'a> {
    /// A predicted connectivity file (against one truth file).
    Graph(&'a Path),
    /// The distance rule alone at this distance (metres), on each truth's own poses.
    DistanceRule(f64),
}

/// The connectivity files `path` names: itself, or a folder's `*_connectivity.json` (sorted); none
/// is an error.
pub fn connectivity_files(path: &Path) -> Result<Vec<PathBuf>> {
    let files: Vec<PathBuf> = if path.is_dir() {
        let mut f: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| Error::io(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.to_string_lossy().ends_with("_connectivity.json"))
            .collect();
        f.sort();
        f
    } else {
        vec![path.to_path_buf()]
    };
    if files.is_empty() {
        return Err(Error::Missing {
            path: path.to_path_buf(),
            what: "connectivity files".into(),
        });
    }
    Ok(files)
}

/// The pooled shape of the graphs `path` names ([`connectivity_files`]).
pub fn graph_shape(path: &Path) -> Result<super::eval::ShapeSummary> {
    let mut shape = super::eval::GraphShape::default();
    for file in connectivity_files(path)? {
        shape.add(&read_connectivity(&file)?);
    }
    Ok(shape.summary())
}

/// Scores `pred` against `truth` (a connectivity file, or for the distance rule a folder of
/// `*_connectivity.json`), `paths` random start/goal pairs each from `seed`: the number of graphs
/// and the pooled scores.
pub fn score_maps(
    pred: Prediction,
    truth: &Path,
    paths: usize,
    seed: u64,
) -> Result<(usize, MapScores)> {
    let files = connectivity_files(truth)?;
    if files.len() > 1 && matches!(pred, Prediction::Graph(_)) {
        return Err(Error::Invalid(
            "--pred scores one graph: give --truth a file".into(),
        ));
    }
    let mut total = MapScores::default();
    for file in &files {
        let truth = read_connectivity(file)?;
        let pred = match pred {
            Prediction::Graph(p) => read_connectivity(p)?,
            Prediction::DistanceRule(d) => distance_rule_graph(&truth, d),
        };
        check_same_viewpoints(&pred, &truth, file)?;
        total.add(&evaluate(&pred, &truth, paths, seed));
    }
    Ok((files.len(), total.finish()))
}

/// Our free-floor test of one pair, with its picture.
pub struct PairTest {
    pub ids: [String; 2],
    /// Horizontal distance, metres.
    pub distance: f64,
    /// Test points along the walk.
    pub points: usize,
    /// The share of differing points plus the walk's penalty (1 where the floors differ).
    pub mismatch: f64,
    /// `floor_pair_limit`'s penalty in that share (the walk's own transfer strays from the pair's).
    pub penalty: f64,
    /// How far the walk's own colour transfer strays from the pair's ([`floor::pair_deviation`],
    /// log units), which `floor_pair_limit` bounds; `None` where the pair has no transfer (fewer
    /// than [`floor::PAIR_MIN_POINTS`] points of floor around both cameras) or the test is not
    /// photometric.
    pub pair_deviation: Option<f64>,
    /// The most differing points in a row along one lane.
    pub run: usize,
    /// The walk passes the free-floor test (`floor_max_mismatch`, `floor_max_run`).
    pub clear: bool,
    pub same_floor: bool,
    /// Both floor maps (north up), the walk's points green where they agree, red where not.
    pub picture: image::RgbImage,
}

/// The free-floor test of viewpoints `names` (ids, or indices in the connectivity file) of
/// `scan` under `config`.
pub fn floor_pair(
    scans: &Path,
    scan: &str,
    names: [&str; 2],
    config: &MapperConfig,
) -> Result<PairTest> {
    let scans = ScansDir::new(scans);
    let viewpoints = scans.viewpoints(scan)?;
    let find = |name: &str| -> Result<&Viewpoint> {
        viewpoints
            .iter()
            .find(|v| v.image_id == name)
            .or_else(|| name.parse::<usize>().ok().and_then(|i| viewpoints.get(i)))
            .ok_or_else(|| {
                Error::format(
                    scans.connectivity_path(scan),
                    format!(
                        "no viewpoint `{name}` (an id or an index below {})",
                        viewpoints.len()
                    ),
                )
            })
    };
    let (va, vb) = (find(names[0])?, find(names[1])?);
    let map = |v: &Viewpoint| -> Result<FloorMap> {
        let sky = Skybox::load(&scans, scan, &v.image_id)?;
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
    let same_floor = same_floor(va, vb, config);
    let walk = floor::test_walk(&ma, &mb, a, b, &settings);
    let pair_deviation = floor::pair_deviation(&ma, &mb, a, b, &walk, &settings);
    let (mismatch, run, clear) = if same_floor {
        (
            walk.mismatch(),
            walk.longest_run(),
            walk.clear(config.floor_max_mismatch, config.floor_max_run),
        )
    } else {
        (1.0, walk.points.len(), false)
    };
    Ok(PairTest {
        ids: [va.image_id.clone(), vb.image_id.clone()],
        distance: (a[0] - b[0]).hypot(a[1] - b[1]),
        points: walk.points.len(),
        mismatch,
        penalty: walk.penalty,
        pair_deviation,
        run,
        clear,
        same_floor,
        picture: floor::pair_picture(&ma, &mb, &walk),
    })
}

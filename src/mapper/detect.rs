//! The mapper's learned object source: Mask R-CNN on every view of every included viewpoint (thesis
//! section 3.3). The detections are written as a COCO instances file of the views
//! (`{scan}/views_detected.json`, the schema of `views_coco.json` plus a `score` per object), so the
//! mapper and the guide read detected and annotated objects the same way. The file carries a key of
//! the detector, the settings and the skybox files; a rerun with the same key reuses it.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::coco::{Annotation, Category, Dataset, Image, Rle, Segmentation};
use crate::detector::transform::Chw;
use crate::detector::{MaskRcnn, MaskRcnnConfig};
use crate::error::Result;
use crate::matterport::{ScansDir, Viewpoint};
use crate::progress::Progress;
use crate::views::{Skybox, VIEWS_PER_VIEWPOINT, ViewSpec};

/// The detections file of a scan, beside its `views_coco.json`.
pub const DETECTIONS_FILE: &str = "views_detected.json";
/// The detections of only the views some routes' keywords read ([`detect_views`]), kept apart so
/// they are never taken for a whole scan's.
pub const ROUTE_DETECTIONS_FILE: &str = "views_detected_routes.json";

/// What the detections were made with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectionInfo {
    /// The detector's weights file.
    pub weights: String,
    /// Detections below this score are dropped.
    pub score_thresh: f32,
    /// Hash of the weights file (size, time), the model config, the view size, the threshold and the
    /// scan's skybox files: the cache key.
    pub key: String,
}

/// A detections file: a COCO dataset of the views with the detector's settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Detections {
    pub info: DetectionInfo,
    #[serde(flatten)]
    pub dataset: Dataset,
}

/// The detector and its settings as the mapper uses it.
pub struct ViewDetector<'a> {
    pub model: &'a MaskRcnn,
    pub config: &'a MaskRcnnConfig,
    pub weights: &'a Path,
    pub score_thresh: f32,
    /// The size views are cut at before the detector (which resizes them to its own `min_size`).
    pub view_size: (u32, u32),
}

/// The category id of detector class `label` (1-based): the thesis class id where the name is one
/// of the 43, else `1000 + label` (a detector trained on other classes still yields consistent ids).
fn category_id(config: &MaskRcnnConfig, label: usize) -> u32 {
    config
        .class_names
        .get(label.wrapping_sub(1))
        .and_then(|n| crate::classes::class_id(n))
        .unwrap_or(1000 + label as u32)
}

fn cache_key(
    scans: &ScansDir,
    scan: &str,
    views: &[(&Viewpoint, Vec<usize>)],
    d: &ViewDetector,
) -> String {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    if let Ok(meta) = std::fs::metadata(d.weights) {
        meta.len().hash(&mut h);
        meta.modified().ok().hash(&mut h);
    }
    serde_json::to_string(d.config)
        .unwrap_or_default()
        .hash(&mut h);
    d.view_size.hash(&mut h);
    d.score_thresh.to_bits().hash(&mut h);
    for (v, headings) in views {
        v.image_id.hash(&mut h);
        headings.hash(&mut h);
        super::features::hash_skyboxes(scans, scan, &v.image_id, &mut h);
    }
    format!("{:016x}", h.finish())
}

/// Detects the objects of the 8 views of every included viewpoint and writes them to
/// `{scan}/views_detected.json` (atomically), unless that file already holds detections with the
/// same key (when `reuse`). Each viewpoint is a unit of `progress`. Returns the file's path.
pub fn detect_scan(
    scans: &ScansDir,
    scan: &str,
    viewpoints: &[Viewpoint],
    detector: &ViewDetector,
    reuse: bool,
    progress: &dyn Progress,
) -> Result<PathBuf> {
    let views: Vec<(&Viewpoint, Vec<usize>)> = viewpoints
        .iter()
        .filter(|v| v.included)
        .map(|v| (v, (0..VIEWS_PER_VIEWPOINT).collect()))
        .collect();
    detect_views(
        scans,
        scan,
        &views,
        DETECTIONS_FILE,
        detector,
        reuse,
        progress,
    )
}

/// Detects the objects of the given views (a viewpoint and its view indices, 0 to 7) and writes
/// them to `{scan}/{file}` in the schema of [`detect_scan`]'s file, with the same reuse rule (the
/// key covers the views chosen). Each viewpoint is a unit of `progress`.
pub fn detect_views(
    scans: &ScansDir,
    scan: &str,
    views: &[(&Viewpoint, Vec<usize>)],
    file: &str,
    detector: &ViewDetector,
    reuse: bool,
    progress: &dyn Progress,
) -> Result<PathBuf> {
    let path = scans.root().join(scan).join(file);
    let key = cache_key(scans, scan, views, detector);
    if reuse
        && let Ok(old) = crate::io::read_json::<Detections>(&path)
        && old.info.key == key
    {
        progress.advance(views.len() as u64);
        return Ok(path);
    }
    let categories: Vec<Category> = detector
        .config
        .class_names
        .iter()
        .enumerate()
        .map(|(i, name)| Category {
            id: category_id(detector.config, i + 1),
            name: name.clone(),
            supercategory: crate::classes::supercategory(name).into(),
        })
        .collect();
    let mut dataset = Dataset {
        categories,
        ..Dataset::default()
    };
    let (w, h) = detector.view_size;
    // Boxes under the mapper's threshold are dropped before NMS, so the mask head runs only on the
    // detections kept. The same detections come out: a lower-scoring box never suppresses a higher.
    let config = MaskRcnnConfig {
        box_score_thresh: detector.config.box_score_thresh.max(detector.score_thresh),
        ..detector.config.clone()
    };
    for (v, headings) in views {
        let skybox = Skybox::load(scans, scan, &v.image_id)?;
        for &i in headings {
            let image = skybox.view(v, &ViewSpec::r2r(i).with_size(w, h));
            let image_id = dataset.images.len() as u64 + 1;
            dataset.images.push(Image {
                id: image_id,
                file_name: crate::views::view_file_name(&v.image_id, i),
                width: w,
                height: h,
                viewpoint: Some(v.image_id.clone()),
                heading_index: Some(i as u32),
            });
            for det in detector.model.detect(&config, &Chw::from_rgb(&image)) {
                if det.score < detector.score_thresh {
                    continue;
                }
                let bits: Vec<bool> = det.mask.iter().map(|&p| p > 0.5).collect();
                let area = bits.iter().filter(|&&b| b).count() as f64;
                let b = det.bbox;
                dataset.annotations.push(Annotation {
                    id: dataset.annotations.len() as u64 + 1,
                    image_id,
                    category_id: category_id(detector.config, det.label),
                    bbox: [
                        b[0] as f64,
                        b[1] as f64,
                        (b[2] - b[0]) as f64,
                        (b[3] - b[1]) as f64,
                    ],
                    area,
                    iscrowd: 0,
                    segmentation: Segmentation::from_rle(&Rle::encode(&bits, w, h)),
                    score: Some(det.score as f64),
                });
            }
        }
        progress.advance(1);
    }
    let out = Detections {
        info: DetectionInfo {
            weights: detector.weights.display().to_string(),
            score_thresh: detector.score_thresh,
            key,
        },
        dataset,
    };
    crate::io::write_json(&path, &out)?;
    Ok(path)
}

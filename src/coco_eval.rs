//! COCO average precision exactly as pycocotools' `COCOeval` computes it (`evaluate`, `accumulate`,
//! `summarize`) for boxes and masks: IoU thresholds 0.50:0.05:0.95, 101 recall points, area ranges
//! all/small/medium/large, at most 100 detections per image, crowd ground truth matched without
//! penalty.

use std::collections::{BTreeSet, HashMap};

use serde::{Deserialize, Serialize};

use crate::coco::{Annotation, Dataset, Rle, RleCounts, Segmentation};

/// One detection in COCO's results format.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct DetectionResult {
    pub image_id: u64,
    pub category_id: u32,
    /// `[x, y, w, h]`.
    pub bbox: [f64; 4],
    pub score: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmentation: Option<Segmentation>,
}

/// Which IoU the evaluation uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IouType {
    Bbox,
    Segm,
}

/// `COCOeval.stats`: AP, AP50, AP75, AP small/medium/large, AR@1, AR@10, AR@100, AR small/medium/large;
/// and each category's AP and AP50 (all areas, 100 detections) from `COCOeval.eval['precision']`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub stats: [f64; 12],
    pub per_category: Vec<CategoryAp>,
}

/// One category's AP (IoU 0.50:0.95) and AP50, -1 where it has no ground truth: pycocotools'
/// `precision[:, :, k, 0, -1]` averaged over the values above -1 (and `precision[0, :, k, 0, -1]`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CategoryAp {
    pub category_id: u32,
    pub ap: f64,
    pub ap50: f64,
}

impl Summary {
    pub fn ap(&self) -> f64 {
        self.stats[0]
    }
    pub fn ap50(&self) -> f64 {
        self.stats[1]
    }
    pub fn ap75(&self) -> f64 {
        self.stats[2]
    }
}

const AREAS: [[f64; 2]; 4] = [[0.0, 1e10], [0.0, 1024.0], [1024.0, 9216.0], [9216.0, 1e10]];
const MAX_DETS: [usize; 3] = [1, 10, 100];

/// numpy's `linspace(start, stop, num)`: `arange(num) * step + start`, the last value `stop`.
fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    let step = (stop - start) / (num - 1) as f64;
    let mut v: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
    v[num - 1] = stop;
    v
}

fn iou_thresholds() -> Vec<f64> {
    linspace(0.5, 0.95, 10)
}

fn recall_thresholds() -> Vec<f64> {
    linspace(0.0, 1.0, 101)
}

fn bbox_iou(d: &[f64; 4], g: &[f64; 4], crowd: bool) -> f64 {
    let (dx2, dy2) = (d[0] + d[2], d[1] + d[3]);
    let (gx2, gy2) = (g[0] + g[2], g[1] + g[3]);
    let w = dx2.min(gx2) - d[0].max(g[0]);
    let h = dy2.min(gy2) - d[1].max(g[1]);
    if w <= 0.0 || h <= 0.0 {
        return 0.0;
    }
    let inter = w * h;
    let union = if crowd {
        d[2] * d[3]
    } else {
        d[2] * d[3] + g[2] * g[3] - inter
    };
    inter / union
}

fn decode(seg: &Segmentation) -> Option<(Vec<bool>, u64)> {
    match seg {
        Segmentation::Rle { size, counts } => {
            let rle = match counts {
                RleCounts::Compressed(s) => Rle::from_compressed(s, size[0], size[1])?,
                RleCounts::Plain(c) => Rle {
                    height: size[0],
                    width: size[1],
                    counts: c.clone(),
                },
            };
            let area = rle.area();
            Some((rle.decode(), area))
        }
        Segmentation::Polygons(_) => None,
    }
}

fn mask_iou(d: &(Vec<bool>, u64), g: &(Vec<bool>, u64), crowd: bool) -> f64 {
    let inter = d.0.iter().zip(&g.0).filter(|(a, b)| **a && **b).count() as f64;
    let union = if crowd {
        d.1 as f64
    } else {
        (d.1 + g.1) as f64 - inter
    };
    if union <= 0.0 { 0.0 } else { inter / union }
}

/// The per-image, per-category match record of `evaluateImg`.
struct ImageEval {
    /// Detection scores (sorted, at most `maxDet`).
    scores: Vec<f64>,
    /// `[threshold][detection]`: matched to a ground truth.
    matched: Vec<Vec<bool>>,
    /// `[threshold][detection]`: ignored.
    ignored: Vec<Vec<bool>>,
    /// Ground truths that are not ignored.
    num_gt: usize,
}

/// Evaluates `results` against `gt` (pycocotools' `COCOeval` with default parameters).
pub fn evaluate(gt: &Dataset, results: &[DetectionResult], kind: IouType) -> Summary {
    let thresholds = iou_thresholds();
    let image_ids: BTreeSet<u64> = gt.images.iter().map(|i| i.id).collect();
    let cat_ids: BTreeSet<u32> = gt.categories.iter().map(|c| c.id).collect();
    let mut gts: HashMap<(u64, u32), Vec<&Annotation>> = HashMap::new();
    for a in &gt.annotations {
        gts.entry((a.image_id, a.category_id)).or_default().push(a);
    }
    let mut dts: HashMap<(u64, u32), Vec<&DetectionResult>> = HashMap::new();
    for d in results {
        dts.entry((d.image_id, d.category_id)).or_default().push(d);
    }
    // evaluateImg for every category, area range and image (maxDet = the largest).
    let max_det = *MAX_DETS.last().unwrap_or(&100);
    let mut evals: HashMap<(u32, usize, u64), ImageEval> = HashMap::new();
    for &c in &cat_ids {
        for &img in &image_ids {
            let g = gts.get(&(img, c)).cloned().unwrap_or_default();
            let mut d = dts.get(&(img, c)).cloned().unwrap_or_default();
            if g.is_empty() && d.is_empty() {
                continue;
            }
            // Detections by score, descending (a stable sort), at most maxDet.
            d.sort_by(|a, b| b.score.total_cmp(&a.score));
            d.truncate(max_det);
            let g_masks: Vec<Option<(Vec<bool>, u64)>> = match kind {
                IouType::Segm => g.iter().map(|a| decode(&a.segmentation)).collect(),
                IouType::Bbox => vec![None; g.len()],
            };
            let d_masks: Vec<Option<(Vec<bool>, u64)>> = match kind {
                IouType::Segm => d
                    .iter()
                    .map(|r| r.segmentation.as_ref().and_then(decode))
                    .collect(),
                IouType::Bbox => vec![None; d.len()],
            };
            let iou = |di: usize, gi: usize| -> f64 {
                let crowd = g[gi].iscrowd != 0;
                match (kind, &d_masks[di], &g_masks[gi]) {
                    (IouType::Segm, Some(dm), Some(gm)) => mask_iou(dm, gm, crowd),
                    (IouType::Segm, _, _) => 0.0,
                    (IouType::Bbox, _, _) => bbox_iou(&d[di].bbox, &g[gi].bbox, crowd),
                }
            };
            // pycocotools' loadRes takes a result's area from its bbox when it has one, masks or not.
            let d_area: Vec<f64> = d.iter().map(|r| r.bbox[2] * r.bbox[3]).collect();
            for (ai, rng) in AREAS.iter().enumerate() {
                let g_ignore: Vec<bool> = g
                    .iter()
                    .map(|a| a.iscrowd != 0 || a.area < rng[0] || a.area > rng[1])
                    .collect();
                // Ground truth: not ignored first (a stable sort).
                let mut g_order: Vec<usize> = (0..g.len()).collect();
                g_order.sort_by_key(|&i| g_ignore[i]);
                let t_n = thresholds.len();
                let mut gtm = vec![vec![false; g.len()]; t_n];
                let mut dtm = vec![vec![false; d.len()]; t_n];
                let mut dt_ig = vec![vec![false; d.len()]; t_n];
                for (ti, &t) in thresholds.iter().enumerate() {
                    for di in 0..d.len() {
                        let mut best = t.min(1.0 - 1e-10);
                        let mut m: Option<usize> = None;
                        for &gi in &g_order {
                            if gtm[ti][gi] && g[gi].iscrowd == 0 {
                                continue;
                            }
                            if let Some(mi) = m
                                && !g_ignore[mi]
                                && g_ignore[gi]
                            {
                                break;
                            }
                            let v = iou(di, gi);
                            if v < best {
                                continue;
                            }
                            best = v;
                            m = Some(gi);
                        }
                        if let Some(mi) = m {
                            dt_ig[ti][di] = g_ignore[mi];
                            dtm[ti][di] = true;
                            gtm[ti][mi] = true;
                        }
                    }
                }
                for ti in 0..t_n {
                    for di in 0..d.len() {
                        if !dtm[ti][di] && (d_area[di] < rng[0] || d_area[di] > rng[1]) {
                            dt_ig[ti][di] = true;
                        }
                    }
                }
                evals.insert(
                    (c, ai, img),
                    ImageEval {
                        scores: d.iter().map(|r| r.score).collect(),
                        matched: dtm,
                        ignored: dt_ig,
                        num_gt: g_ignore.iter().filter(|&&i| !i).count(),
                    },
                );
            }
        }
    }
    // accumulate: precision[t][r][k][a][m] and recall[t][k][a][m], -1 where undefined.
    let rec_thr = recall_thresholds();
    let (t_n, r_n, k_n) = (thresholds.len(), rec_thr.len(), cat_ids.len());
    let mut precision =
        vec![vec![vec![vec![vec![-1.0; MAX_DETS.len()]; AREAS.len()]; k_n]; r_n]; t_n];
    let mut recall = vec![vec![vec![vec![-1.0; MAX_DETS.len()]; AREAS.len()]; k_n]; t_n];
    for (ki, &c) in cat_ids.iter().enumerate() {
        for ai in 0..AREAS.len() {
            for (mi, &md) in MAX_DETS.iter().enumerate() {
                let es: Vec<&ImageEval> = image_ids
                    .iter()
                    .filter_map(|&i| evals.get(&(c, ai, i)))
                    .collect();
                if es.is_empty() {
                    continue;
                }
                let mut entries: Vec<(f64, usize, usize)> = Vec::new();
                for (ei, e) in es.iter().enumerate() {
                    for di in 0..e.scores.len().min(md) {
                        entries.push((e.scores[di], ei, di));
                    }
                }
                // np.argsort(-scores, kind='mergesort'): stable.
                entries.sort_by(|a, b| b.0.total_cmp(&a.0));
                let npig: usize = es.iter().map(|e| e.num_gt).sum();
                if npig == 0 {
                    continue;
                }
                for ti in 0..t_n {
                    let (mut tp, mut fp) = (0f64, 0f64);
                    let mut rc = Vec::new();
                    let mut pr = Vec::new();
                    for &(_, ei, di) in &entries {
                        let e = es[ei];
                        if e.ignored[ti][di] {
                            continue;
                        }
                        if e.matched[ti][di] {
                            tp += 1.0;
                        } else {
                            fp += 1.0;
                        }
                        rc.push(tp / npig as f64);
                        pr.push(tp / (fp + tp + f64::EPSILON));
                    }
                    recall[ti][ki][ai][mi] = rc.last().copied().unwrap_or(0.0);
                    for i in (1..pr.len()).rev() {
                        if pr[i] > pr[i - 1] {
                            pr[i - 1] = pr[i];
                        }
                    }
                    for (ri, &thr) in rec_thr.iter().enumerate() {
                        // np.searchsorted(rc, recThrs, side='left')
                        let pi = rc.partition_point(|&v| v < thr);
                        precision[ti][ri][ki][ai][mi] = if pi < pr.len() { pr[pi] } else { 0.0 };
                    }
                }
            }
        }
    }
    // summarize.
    let ap_of = |t: Option<usize>, k: Option<usize>, ai: usize, mi: usize| -> f64 {
        let mut vals = Vec::new();
        for (ti, per_r) in precision.iter().enumerate() {
            if t.is_some_and(|t| t != ti) {
                continue;
            }
            for per_k in per_r {
                for (ki, per_a) in per_k.iter().enumerate() {
                    if k.is_some_and(|k| k != ki) {
                        continue;
                    }
                    let v = per_a[ai][mi];
                    if v > -1.0 {
                        vals.push(v);
                    }
                }
            }
        }
        if vals.is_empty() {
            -1.0
        } else {
            vals.iter().sum::<f64>() / vals.len() as f64
        }
    };
    let ar = |ai: usize, mi: usize| -> f64 {
        let vals: Vec<f64> = recall
            .iter()
            .flat_map(|per_k| per_k.iter().map(move |per_a| per_a[ai][mi]))
            .filter(|&v| v > -1.0)
            .collect();
        if vals.is_empty() {
            -1.0
        } else {
            vals.iter().sum::<f64>() / vals.len() as f64
        }
    };
    // iouThrs index of .5 and .75.
    let t50 = thresholds.iter().position(|&t| (t - 0.5).abs() < 1e-9);
    let t75 = thresholds.iter().position(|&t| (t - 0.75).abs() < 1e-9);
    let ap = |t: Option<usize>, ai: usize, mi: usize| ap_of(t, None, ai, mi);
    let last = MAX_DETS.len() - 1;
    let per_category = cat_ids
        .iter()
        .enumerate()
        .map(|(ki, &category_id)| CategoryAp {
            category_id,
            ap: ap_of(None, Some(ki), 0, last),
            ap50: ap_of(t50, Some(ki), 0, last),
        })
        .collect();
    Summary {
        per_category,
        stats: [
            ap(None, 0, 2),
            ap(t50, 0, 2),
            ap(t75, 0, 2),
            ap(None, 1, 2),
            ap(None, 2, 2),
            ap(None, 3, 2),
            ar(0, 0),
            ar(0, 1),
            ar(0, 2),
            ar(1, 2),
            ar(2, 2),
            ar(3, 2),
        ],
    }
}

//! Mask R-CNN's training targets and losses as torchvision computes them: anchor and proposal
//! matching (`Matcher`, with low-quality matches for the RPN), the balanced positive/negative
//! sampler, regression targets through the box coder, mask targets by RoIAligning the ground-truth
//! masks onto the proposals, and the five losses (RPN objectness BCE and smooth-L1 with beta 1/9,
//! classification cross entropy, box smooth-L1, mask BCE on the ground-truth class).

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::Rng;
use rand::seq::SliceRandom;

use super::boxes::{Box4, encode, iou};
use super::roi_align::multi_scale_roi_align;
use super::rpn::{self, ProposalSettings};
use super::{MaskRcnn, MaskRcnnConfig};
use wayfinder_ops::roi_align::roi_align_plane;

/// Matched to nothing: below the low threshold (background).
pub const BELOW_LOW: i64 = -1;
/// Between the thresholds (ignored).
pub const BETWEEN: i64 = -2;

/// torchvision's `Matcher`: each prediction's best ground truth when its IoU is at least `high`,
/// [`BELOW_LOW`] under `low`, [`BETWEEN`] in between; with `allow_low_quality`, every prediction
/// that is some ground truth's best match (ties included) keeps its best match whatever its IoU.
pub fn match_predictions(
    gt: &[Box4],
    preds: &[Box4],
    high: f32,
    low: f32,
    allow_low_quality: bool,
) -> Vec<i64> {
    if gt.is_empty() {
        return vec![BELOW_LOW; preds.len()];
    }
    let quality: Vec<Vec<f32>> = gt
        .iter()
        .map(|g| preds.iter().map(|p| iou(g, p)).collect())
        .collect();
    let mut matches = Vec::with_capacity(preds.len());
    let mut best_all = Vec::with_capacity(preds.len());
    for j in 0..preds.len() {
        // torch.max over dim 0 returns the first of equal maxima.
        let (mut best, mut val) = (0usize, quality[0][j]);
        for (i, q) in quality.iter().enumerate().skip(1) {
            if q[j] > val {
                best = i;
                val = q[j];
            }
        }
        best_all.push(best as i64);
        matches.push(if val < low {
            BELOW_LOW
        } else if val < high {
            BETWEEN
        } else {
            best as i64
        });
    }
    if allow_low_quality {
        for q in &quality {
            let top = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            for (j, &v) in q.iter().enumerate() {
                if v == top {
                    matches[j] = best_all[j];
                }
            }
        }
    }
    matches
}

/// torchvision's `BalancedPositiveNegativeSampler` for one image: up to `batch * fraction`
/// positives (labels >= 1) and the rest negatives (labels == 0), drawn at random. Both lists are
/// returned in ascending index order.
pub fn sample(
    labels: &[i64],
    batch: usize,
    fraction: f32,
    rng: &mut impl Rng,
) -> (Vec<usize>, Vec<usize>) {
    let mut pos: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] >= 1).collect();
    let mut neg: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == 0).collect();
    let num_pos = ((batch as f32 * fraction) as usize).min(pos.len());
    let num_neg = (batch - num_pos).min(neg.len());
    pos.shuffle(rng);
    neg.shuffle(rng);
    pos.truncate(num_pos);
    neg.truncate(num_neg);
    pos.sort_unstable();
    neg.sort_unstable();
    (pos, neg)
}

/// One image's ground truth: boxes, labels (1-based) and masks (`h x w`, row-major, 0 or 1).
#[derive(Clone, Debug)]
pub struct Target {
    pub boxes: Vec<Box4>,
    pub labels: Vec<usize>,
    pub masks: Vec<Vec<f32>>,
    pub height: usize,
    pub width: usize,
}

/// Which anchors and RoIs to use: drawn at random in training, or given (to reproduce torchvision).
pub enum Sampling<'a, R: Rng> {
    Random(&'a mut R),
    Given {
        rpn: (Vec<usize>, Vec<usize>),
        roi: (Vec<usize>, Vec<usize>),
    },
}

/// The losses of one image, each a scalar tensor, and what was computed on the way.
pub struct Losses {
    pub objectness: Tensor<1>,
    pub rpn_box_reg: Tensor<1>,
    pub classifier: Tensor<1>,
    pub box_reg: Tensor<1>,
    pub mask: Tensor<1>,
    /// The RPN's training proposals (before the ground truth is added).
    pub proposals: Vec<Box4>,
    /// The sampled RoIs, their labels and regression targets.
    pub rois: Vec<Box4>,
    pub roi_labels: Vec<i64>,
    pub roi_targets: Vec<[f32; 4]>,
    /// The mask targets of the positive RoIs, `m x m` each.
    pub mask_targets: Vec<Vec<f32>>,
}

impl Losses {
    /// L = L_cls + L_reg + L_mask (thesis equation 3.2) plus the RPN's two terms.
    pub fn total(&self) -> Tensor<1> {
        self.objectness.clone()
            + self.rpn_box_reg.clone()
            + self.classifier.clone()
            + self.box_reg.clone()
            + self.mask.clone()
    }
}

fn ints(v: &[i64], device: &Device) -> Tensor<1, Int> {
    Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), device)
}

fn floats<const D: usize>(v: Vec<f32>, shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// Smooth L1 (`beta`), summed.
pub fn smooth_l1_sum(pred: Tensor<2>, target: Tensor<2>, beta: f64) -> Tensor<1> {
    let d = (pred - target).abs();
    let quadratic = d.clone().powf_scalar(2.0).mul_scalar(0.5 / beta);
    let linear = d.clone().sub_scalar(0.5 * beta);
    let small = d.lower_elem(beta);
    linear.mask_where(small, quadratic).sum()
}

/// Binary cross entropy with logits, averaged (PyTorch's numerically stable form).
pub fn bce_with_logits_mean(x: Tensor<1>, y: Tensor<1>) -> Tensor<1> {
    let loss = x.clone().clamp_min(0.0) - x.clone() * y + x.abs().neg().exp().add_scalar(1.0).log();
    loss.mean()
}

impl MaskRcnn {
    /// The training forward of one prepared image (as from [`super::transform::prepare`]) with its
    /// target in the resized image's coordinates.
    pub fn losses<R: Rng>(
        &self,
        cfg: &MaskRcnnConfig,
        data: Vec<f32>,
        padded: [usize; 2],
        image_size: [usize; 2],
        target: &Target,
        sampling: Sampling<'_, R>,
    ) -> Losses {
        let device = self.backbone.body.conv1.weight.device();
        let x = floats(data, [1, 3, padded[0], padded[1]], &device);
        let levels = self.backbone.forward(x);
        // RPN: anchors, head outputs flattened as torchvision's concat_box_prediction_layers.
        let head = self.rpn.head.forward(&levels);
        let sizes: Vec<[usize; 2]> = levels.iter().map(|l| [l.dims()[2], l.dims()[3]]).collect();
        let anchors = rpn::level_anchors(&cfg.anchor_sizes, &cfg.aspect_ratios, padded, &sizes);
        let mut obj_parts = Vec::new();
        let mut delta_parts = Vec::new();
        let mut host_obj = Vec::new();
        let mut host_deltas = Vec::new();
        for (o, d) in &head {
            let [_, a, h, w] = o.dims();
            obj_parts.push(o.clone().permute([0, 2, 3, 1]).reshape([h * w * a]));
            delta_parts.push(
                d.clone()
                    .reshape([1, a, 4, h, w])
                    .permute([0, 3, 4, 1, 2])
                    .reshape([h * w * a, 4]),
            );
            let (ho, hd) = rpn::flatten_level(o.clone(), d.clone());
            host_obj.push(ho);
            host_deltas.push(hd);
        }
        let objectness = Tensor::cat(obj_parts, 0);
        let deltas = Tensor::cat(delta_parts, 0);
        let all_anchors: Vec<Box4> = anchors.iter().flatten().copied().collect();
        let matched = match_predictions(
            &target.boxes,
            &all_anchors,
            cfg.rpn_fg_iou_thresh,
            cfg.rpn_bg_iou_thresh,
            true,
        );
        let labels: Vec<i64> = matched
            .iter()
            .map(|&m| {
                if m >= 0 {
                    1
                } else if m == BELOW_LOW {
                    0
                } else {
                    -1
                }
            })
            .collect();
        let (rpn_sample, roi_given, mut rng) = match sampling {
            Sampling::Random(r) => {
                let s = sample(
                    &labels,
                    cfg.rpn_batch_size_per_image,
                    cfg.rpn_positive_fraction,
                    r,
                );
                (s, None, Some(r))
            }
            Sampling::Given { rpn, roi } => (rpn, Some(roi), None),
        };
        let (pos, neg) = &rpn_sample;
        let mut sampled: Vec<usize> = pos.iter().chain(neg).copied().collect();
        sampled.sort_unstable();
        let sampled_i: Vec<i64> = sampled.iter().map(|&i| i as i64).collect();
        let obj_sel = objectness.select(0, ints(&sampled_i, &device));
        let obj_lab: Vec<f32> = sampled.iter().map(|&i| labels[i] as f32).collect();
        let objectness_loss =
            bce_with_logits_mean(obj_sel, floats(obj_lab, [sampled.len()], &device));
        let pos_i: Vec<i64> = pos.iter().map(|&i| i as i64).collect();
        let rpn_targets: Vec<f32> = pos
            .iter()
            .flat_map(|&i| encode(target.boxes[matched[i] as usize], all_anchors[i], [1.0; 4]))
            .collect();
        let rpn_box_reg = if pos.is_empty() {
            Tensor::zeros([1], &device)
        } else {
            smooth_l1_sum(
                deltas.select(0, ints(&pos_i, &device)),
                floats(rpn_targets, [pos.len(), 4], &device),
                1.0 / 9.0,
            )
            .div_scalar(sampled.len().max(1) as f64)
        };
        // Training proposals from the (detached) head outputs.
        let settings = ProposalSettings {
            pre_nms_top_n: cfg.rpn_pre_nms_top_n_train,
            post_nms_top_n: cfg.rpn_post_nms_top_n_train,
            nms_thresh: cfg.rpn_nms_thresh,
            score_thresh: cfg.rpn_score_thresh,
            min_size: 1e-3,
        };
        let (proposals, _) =
            rpn::proposals(&host_obj, &host_deltas, &anchors, image_size, &settings);
        // RoI heads: proposals and the ground truth, matched at 0.5, sampled.
        let mut candidates = proposals.clone();
        candidates.extend(target.boxes.iter().copied());
        let matched = match_predictions(
            &target.boxes,
            &candidates,
            cfg.box_fg_iou_thresh,
            cfg.box_bg_iou_thresh,
            false,
        );
        let labels: Vec<i64> = matched
            .iter()
            .map(|&m| match m {
                BELOW_LOW => 0,
                BETWEEN => -1,
                m => target.labels[m as usize] as i64,
            })
            .collect();
        let (rpos, rneg) = match (roi_given, rng.as_mut()) {
            (Some(given), _) => given,
            (None, Some(r)) => sample(
                &labels,
                cfg.box_batch_size_per_image,
                cfg.box_positive_fraction,
                *r,
            ),
            (None, None) => unreachable!("either given or random"),
        };
        let mut keep: Vec<usize> = rpos.iter().chain(&rneg).copied().collect();
        keep.sort_unstable();
        let rois: Vec<Box4> = keep.iter().map(|&i| candidates[i]).collect();
        let roi_labels: Vec<i64> = keep.iter().map(|&i| labels[i]).collect();
        let roi_matched: Vec<usize> = keep.iter().map(|&i| matched[i].max(0) as usize).collect();
        let roi_targets: Vec<[f32; 4]> = rois
            .iter()
            .zip(&roi_matched)
            .map(|(r, &m)| encode(target.boxes[m], *r, cfg.bbox_reg_weights))
            .collect();
        let pooled = &levels[..levels.len() - 1];
        let box_features = multi_scale_roi_align(
            pooled,
            &rois,
            image_size,
            cfg.box_output_size,
            cfg.box_sampling_ratio as i32,
        );
        let (class_logits, box_regression) = self.box_outputs(box_features);
        let n = rois.len();
        let k = cfg.num_classes();
        let logp = log_softmax(class_logits, 1);
        let lab: Vec<i64> = roi_labels.iter().map(|&l| l.max(0)).collect();
        let classifier = logp
            .gather(
                1,
                Tensor::<1, Int>::from_data(TensorData::new(lab.clone(), [n]), &device)
                    .reshape([n, 1]),
            )
            .neg()
            .mean();
        let positive: Vec<usize> = (0..n).filter(|&i| roi_labels[i] > 0).collect();
        let box_reg = if positive.is_empty() {
            Tensor::zeros([1], &device)
        } else {
            let rows: Vec<i64> = positive
                .iter()
                .map(|&i| (i * k) as i64 + roi_labels[i])
                .collect();
            let pred = box_regression
                .reshape([n * k, 4])
                .select(0, ints(&rows, &device));
            let tgt: Vec<f32> = positive.iter().flat_map(|&i| roi_targets[i]).collect();
            smooth_l1_sum(pred, floats(tgt, [positive.len(), 4], &device), 1.0 / 9.0)
                .div_scalar(n.max(1) as f64)
        };
        // Masks of the positive RoIs.
        let m = 2 * cfg.mask_output_size;
        let pos_boxes: Vec<Box4> = positive.iter().map(|&i| rois[i]).collect();
        let mask_targets: Vec<Vec<f32>> = positive
            .iter()
            .map(|&i| {
                let g = &target.masks[roi_matched[i]];
                roi_align_plane(g, target.height, target.width, &rois[i], 1.0, m, -1)
            })
            .collect();
        let mask = if positive.is_empty() {
            Tensor::zeros([1], &device)
        } else {
            let feats = multi_scale_roi_align(
                pooled,
                &pos_boxes,
                image_size,
                cfg.mask_output_size,
                cfg.mask_sampling_ratio as i32,
            );
            let logits = self.mask_logits(feats);
            let p = positive.len();
            let rows: Vec<i64> = positive
                .iter()
                .enumerate()
                .map(|(j, &i)| (j * k) as i64 + roi_labels[i])
                .collect();
            let chosen = logits
                .reshape([p * k, m * m])
                .select(0, ints(&rows, &device))
                .reshape([p * m * m]);
            let tgt: Vec<f32> = mask_targets.iter().flatten().copied().collect();
            bce_with_logits_mean(chosen, floats(tgt, [p * m * m], &device))
        };
        Losses {
            objectness: objectness_loss,
            rpn_box_reg,
            classifier,
            box_reg,
            mask,
            proposals,
            rois,
            roi_labels,
            roi_targets,
            mask_targets,
        }
    }
}

//! Mask R-CNN as torchvision builds it (`MaskRCNN` on `resnet_fpn_backbone`; thesis section 3.4.1,
//! Appendix A), in native Burn modules whose field names follow torchvision's state_dict keys: the
//! ResNet-FPN backbone ([`backbone`]), the RPN ([`rpn`]), RoIAlign ([`roi_align`]), the box head
//! (TwoMLPHead + FastRCNNPredictor) and the mask head (4 convolutions, a deconvolution, the
//! predictor), with the image transform and the way back to the original image ([`transform`]).

pub mod augment;
pub mod backbone;
pub mod boxes;
pub mod data;
pub mod load;
pub mod losses;
pub mod overlay;
pub mod roi_align;
pub mod roi_heads;
pub mod rpn;
pub mod training;
pub mod transform;
pub mod weights;

use burn::module::{Module, Param};
use burn::nn::LinearConfig;
use burn::nn::conv::ConvTranspose2dConfig;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use self::backbone::{Backbone, ResNetConfig};
use self::boxes::Box4;
use self::roi_heads::{FastRcnnPredictor, MaskRcnnPredictor, RoiHeads, TwoMlpHead};
use self::rpn::{ProposalSettings, Rpn, RpnHead};
use crate::error::{Error, Result};

fn default_mean() -> [f32; 3] {
    [0.485, 0.456, 0.406]
}
fn default_std() -> [f32; 3] {
    [0.229, 0.224, 0.225]
}

/// Every hyperparameter, named after torchvision's `MaskRCNN` / `resnet_fpn_backbone` arguments.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaskRcnnConfig {
    /// Class names without the background (class id i + 1 is `class_names[i]`).
    pub class_names: Vec<String>,
    pub backbone: ResNetConfig,
    pub fpn_out_channels: usize,
    /// Stages whose weights train (counted from layer4; 3 = layer2..layer4).
    pub trainable_layers: usize,
    pub min_size: f64,
    pub max_size: f64,
    #[serde(default = "default_mean")]
    pub image_mean: [f32; 3],
    #[serde(default = "default_std")]
    pub image_std: [f32; 3],
    /// One anchor size per pyramid level.
    pub anchor_sizes: Vec<f32>,
    pub aspect_ratios: Vec<f32>,
    pub rpn_pre_nms_top_n_train: usize,
    pub rpn_pre_nms_top_n_test: usize,
    pub rpn_post_nms_top_n_train: usize,
    pub rpn_post_nms_top_n_test: usize,
    pub rpn_nms_thresh: f32,
    pub rpn_fg_iou_thresh: f32,
    pub rpn_bg_iou_thresh: f32,
    pub rpn_batch_size_per_image: usize,
    pub rpn_positive_fraction: f32,
    pub rpn_score_thresh: f32,
    pub box_output_size: usize,
    pub box_sampling_ratio: usize,
    pub representation_size: usize,
    pub box_score_thresh: f32,
    pub box_nms_thresh: f32,
    pub box_detections_per_img: usize,
    pub box_fg_iou_thresh: f32,
    pub box_bg_iou_thresh: f32,
    pub box_batch_size_per_image: usize,
    pub box_positive_fraction: f32,
    pub bbox_reg_weights: [f32; 4],
    pub mask_output_size: usize,
    pub mask_sampling_ratio: usize,
    pub mask_layers: Vec<usize>,
    pub mask_predictor_channels: usize,
    /// Test-time augmentation: detect on the image and on its mirror image and merge the two
    /// (twice the inference time). Off unless set.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub test_flip: bool,
}

impl MaskRcnnConfig {
    /// Reads a model configuration, or the `model` part of a training configuration.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let v: serde_json::Value = crate::io::read_json(path)?;
        let v = match v.get("model") {
            Some(m) if v.get("train").is_some() => m.clone(),
            _ => v,
        };
        let c: Self = serde_json::from_value(v).map_err(|err| Error::Json {
            path: path.to_path_buf(),
            err,
        })?;
        c.check().map_err(|e| Error::format(path, e.to_string()))?;
        Ok(c)
    }

    pub fn check(&self) -> Result<()> {
        if self.class_names.is_empty() {
            return Err(Error::Invalid("class_names is empty".into()));
        }
        if self.anchor_sizes.len() != 5 || self.aspect_ratios.is_empty() {
            return Err(Error::Invalid(
                "anchor_sizes needs one size per pyramid level (5) and aspect_ratios at least one"
                    .into(),
            ));
        }
        if self.mask_layers.is_empty() || self.min_size <= 0.0 || self.max_size < self.min_size {
            return Err(Error::Invalid(
                "mask_layers must not be empty and 0 < min_size <= max_size".into(),
            ));
        }
        Ok(())
    }

    /// Classes with the background.
    pub fn num_classes(&self) -> usize {
        self.class_names.len() + 1
    }

    pub fn init(&self, device: &Device) -> MaskRcnn {
        let c = self.fpn_out_channels;
        let k = self.num_classes();
        let r = self.representation_size;
        let pool = self.box_output_size;
        let mut mask_head = Vec::new();
        let mut prev = c;
        for &l in &self.mask_layers {
            mask_head.push(backbone::conv_init(
                [prev, l],
                3,
                1,
                1,
                true,
                backbone::KAIMING_FAN_OUT,
                device,
            ));
            prev = l;
        }
        let m = self.mask_predictor_channels;
        MaskRcnn {
            backbone: Backbone::new(&self.backbone, c, device),
            rpn: Rpn {
                head: RpnHead::new(c, self.aspect_ratios.len(), device),
            },
            roi_heads: RoiHeads {
                box_head: TwoMlpHead {
                    fc6: LinearConfig::new(c * pool * pool, r).init(device),
                    fc7: LinearConfig::new(r, r).init(device),
                },
                box_predictor: FastRcnnPredictor {
                    cls_score: LinearConfig::new(r, k).init(device),
                    bbox_pred: LinearConfig::new(r, 4 * k).init(device),
                },
                mask_head,
                mask_predictor: MaskRcnnPredictor {
                    conv5_mask: {
                        let mut d = ConvTranspose2dConfig::new([prev, m], [2, 2])
                            .with_stride([2, 2])
                            // torchvision's kaiming_normal_(fan_out) of a transposed weight
                            // [in, out, 2, 2] counts in x 2 x 2.
                            .with_initializer(burn::nn::Initializer::Normal {
                                mean: 0.0,
                                std: (2.0 / (prev * 4) as f64).sqrt(),
                            })
                            .init(device);
                        d.bias = d
                            .bias
                            .map(|_| Param::from_tensor(Tensor::zeros([m], device)));
                        d
                    },
                    mask_fcn_logits: backbone::conv_init(
                        [m, k],
                        1,
                        1,
                        0,
                        true,
                        backbone::KAIMING_FAN_OUT,
                        device,
                    ),
                },
            },
        }
    }
}

/// The whole model.
#[derive(Module, Debug)]
pub struct MaskRcnn {
    pub backbone: Backbone,
    pub rpn: Rpn,
    pub roi_heads: RoiHeads,
}

/// One detection in the original image.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// Class id (1-based; 0 is the background).
    pub label: usize,
    pub score: f32,
    pub bbox: Box4,
    /// Mask probabilities over the original image, row-major.
    pub mask: Vec<f32>,
}

/// Every stage's output for one image (for tests and benchmarks).
pub struct Trace {
    pub padded_size: [usize; 2],
    pub image_size: [usize; 2],
    pub levels: Vec<Tensor<4>>,
    pub proposals: Vec<Box4>,
    pub box_features: Tensor<4>,
    pub class_logits: Tensor<2>,
    pub box_regression: Tensor<2>,
    /// Detections in the resized image: boxes, scores, labels.
    pub boxes: Vec<Box4>,
    pub scores: Vec<f32>,
    pub labels: Vec<usize>,
    pub mask_features: Tensor<4>,
    pub mask_logits: Tensor<4>,
}

fn host(t: Tensor<2>) -> Vec<f32> {
    wayfinder_ops::host::to_vec(t)
}

impl MaskRcnn {
    fn device(&self) -> Device {
        self.backbone.body.conv1.weight.device()
    }

    /// The mask head's logits for RoI features `[R, C, 14, 14]`: `[R, classes, 28, 28]`.
    pub fn mask_logits(&self, x: Tensor<4>) -> Tensor<4> {
        self.roi_heads.mask_logits(x)
    }

    /// The box head's class logits and box regression for RoI features.
    pub fn box_outputs(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        self.roi_heads.box_outputs(x)
    }

    /// Inference on one prepared image (`[3][ph * pw]`, padded size, resized size).
    pub fn trace(
        &self,
        cfg: &MaskRcnnConfig,
        data: Vec<f32>,
        padded: [usize; 2],
        image_size: [usize; 2],
    ) -> Trace {
        self.trace_timed(cfg, data, padded, image_size, &mut |_| {})
    }

    /// [`Self::trace`], calling `mark` with each stage's name as it ends (the device synchronised
    /// first, so a timer around the calls measures the stage): backbone + FPN, RPN, box RoIAlign,
    /// box head, postprocess, mask RoIAlign, mask head. One pass: `test_flip` is [`Self::detect`]'s.
    pub fn trace_timed(
        &self,
        cfg: &MaskRcnnConfig,
        data: Vec<f32>,
        padded: [usize; 2],
        image_size: [usize; 2],
        mark: &mut dyn FnMut(&'static str),
    ) -> Trace {
        let device = self.device();
        let mut stage = |name: &'static str| {
            let _ = device.sync();
            mark(name);
        };
        let b = self.boxes_timed(cfg, data, padded, image_size, &mut stage);
        let mask_features = self.mask_features(cfg, &b.levels, &b.boxes, image_size);
        stage("mask RoIAlign");
        let mask_logits = self.roi_heads.mask_logits(mask_features.clone());
        stage("mask head");
        Trace {
            padded_size: padded,
            image_size,
            levels: b.levels,
            proposals: b.proposals,
            box_features: b.box_features,
            class_logits: b.class_logits,
            box_regression: b.box_regression,
            boxes: b.boxes,
            scores: b.scores,
            labels: b.labels,
            mask_features,
            mask_logits,
        }
    }

    /// Everything up to the detections' boxes (the stages before the mask head).
    fn boxes_timed(
        &self,
        cfg: &MaskRcnnConfig,
        data: Vec<f32>,
        padded: [usize; 2],
        image_size: [usize; 2],
        stage: &mut dyn FnMut(&'static str),
    ) -> Boxes {
        let device = self.device();
        let x =
            Tensor::<4>::from_data(TensorData::new(data, [1, 3, padded[0], padded[1]]), &device);
        let levels = self.backbone.forward(x);
        stage("backbone + FPN");
        // RPN.
        let head = self.rpn.head.forward(&levels);
        let sizes: Vec<[usize; 2]> = levels.iter().map(|l| [l.dims()[2], l.dims()[3]]).collect();
        let anchors = rpn::level_anchors(&cfg.anchor_sizes, &cfg.aspect_ratios, padded, &sizes);
        let (objectness, deltas): (Vec<Vec<f32>>, Vec<Vec<[f32; 4]>>) = head
            .into_iter()
            .map(|(o, d)| rpn::flatten_level(o, d))
            .unzip();
        let settings = ProposalSettings {
            pre_nms_top_n: cfg.rpn_pre_nms_top_n_test,
            post_nms_top_n: cfg.rpn_post_nms_top_n_test,
            nms_thresh: cfg.rpn_nms_thresh,
            score_thresh: cfg.rpn_score_thresh,
            min_size: 1e-3,
        };
        let (proposals, _) = rpn::proposals(&objectness, &deltas, &anchors, image_size, &settings);
        stage("RPN");
        // Box head.
        let box_features = roi_align::multi_scale_roi_align(
            &levels[..levels.len() - 1],
            &proposals,
            image_size,
            cfg.box_output_size,
            cfg.box_sampling_ratio as i32,
        );
        stage("box RoIAlign");
        let (class_logits, box_regression) = self.roi_heads.box_outputs(box_features.clone());
        stage("box head");
        let (boxes, scores, labels) = self.roi_heads.postprocess(
            cfg,
            &proposals,
            class_logits.clone(),
            box_regression.clone(),
            image_size,
        );
        stage("postprocess");
        Boxes {
            levels,
            proposals,
            box_features,
            class_logits,
            box_regression,
            boxes,
            scores,
            labels,
        }
    }

    /// The mask head's RoI features of `boxes` (resized-image coordinates) from the pyramid.
    fn mask_features(
        &self,
        cfg: &MaskRcnnConfig,
        levels: &[Tensor<4>],
        boxes: &[Box4],
        image_size: [usize; 2],
    ) -> Tensor<4> {
        roi_align::multi_scale_roi_align(
            &levels[..levels.len() - 1],
            boxes,
            image_size,
            cfg.mask_output_size,
            cfg.mask_sampling_ratio as i32,
        )
    }

    /// The mask probabilities (`m x m` each, row-major, one after another) of `boxes` in the
    /// channel of each one's own class (none for no boxes).
    fn own_class_masks(
        &self,
        cfg: &MaskRcnnConfig,
        levels: &[Tensor<4>],
        boxes: &[Box4],
        labels: &[usize],
        image_size: [usize; 2],
    ) -> Vec<f32> {
        let n = boxes.len();
        if n == 0 {
            return Vec::new();
        }
        let m = 2 * cfg.mask_output_size;
        let k = cfg.num_classes();
        let logits = self
            .roi_heads
            .mask_logits(self.mask_features(cfg, levels, boxes, image_size))
            .reshape([n * k, m * m]);
        let rows: Vec<i64> = labels
            .iter()
            .enumerate()
            .map(|(i, &l)| (i * k + l) as i64)
            .collect();
        let chosen = logits.select(
            0,
            Tensor::<1, Int>::from_data(TensorData::new(rows, [n]), &self.device()),
        );
        host(sigmoid(chosen))
    }

    /// Detects the objects of an image: boxes, labels, scores and mask probabilities in the
    /// original image's pixels. With `test_flip` the image is also seen mirrored: both passes'
    /// detections (the mirrored one's boxes mirrored back) go through one class-wise NMS, and each
    /// kept box's mask is the mean of its masks from the two pyramids (detectron2's
    /// `GeneralizedRCNNWithTTA` with a flip).
    pub fn detect(&self, cfg: &MaskRcnnConfig, img: &transform::Chw) -> Vec<Detection> {
        let prepare = |img: &transform::Chw| {
            transform::prepare(
                img,
                cfg.image_mean,
                cfg.image_std,
                cfg.min_size,
                cfg.max_size,
                32,
            )
        };
        let (data, padded, size) = prepare(img);
        let m = 2 * cfg.mask_output_size;
        let a = self.boxes_timed(cfg, data, padded, size, &mut |_| {});
        let (boxes, scores, labels, probs) = if cfg.test_flip {
            let (data, _, _) = prepare(&img.flipped());
            let b = self.boxes_timed(cfg, data, padded, size, &mut |_| {});
            let width = size[1] as f32;
            let both: Vec<Box4> = (a.boxes.iter().copied())
                .chain(b.boxes.iter().map(|&x| flip_box(x, width)))
                .collect();
            let (boxes, scores, labels) = roi_heads::final_nms(
                cfg,
                &both,
                &[a.scores, b.scores].concat(),
                &[a.labels, b.labels].concat(),
            );
            let mut probs = self.own_class_masks(cfg, &a.levels, &boxes, &labels, size);
            let mirrored: Vec<Box4> = boxes.iter().map(|&x| flip_box(x, width)).collect();
            let other = self.own_class_masks(cfg, &b.levels, &mirrored, &labels, size);
            mean_with_mirrored(&mut probs, &other, m);
            (boxes, scores, labels, probs)
        } else {
            let probs = self.own_class_masks(cfg, &a.levels, &a.boxes, &a.labels, size);
            (a.boxes, a.scores, a.labels, probs)
        };
        let original = [img.height, img.width];
        (0..boxes.len())
            .map(|i| {
                let bbox = transform::resize_box(boxes[i], size, original);
                Detection {
                    label: labels[i],
                    score: scores[i],
                    bbox,
                    mask: transform::paste_mask(
                        &probs[i * m * m..(i + 1) * m * m],
                        m,
                        bbox,
                        img.height,
                        img.width,
                    ),
                }
            })
            .collect()
    }
}

/// `masks[i] = (masks[i] + mirror(mirrored[i])) / 2` for `m x m` masks stored one after another,
/// where `mirrored` holds masks of the mirror image (each row reversed back).
fn mean_with_mirrored(masks: &mut [f32], mirrored: &[f32], m: usize) {
    for (row, back) in masks.chunks_mut(m).zip(mirrored.chunks(m)) {
        for (v, w) in row.iter_mut().zip(back.iter().rev()) {
            *v = 0.5 * (*v + w);
        }
    }
}

/// A box of an image `width` wide, mirrored left to right.
fn flip_box(b: Box4, width: f32) -> Box4 {
    [width - b[2], b[1], width - b[0], b[3]]
}

/// The stages before the mask head, for one image.
struct Boxes {
    levels: Vec<Tensor<4>>,
    proposals: Vec<Box4>,
    box_features: Tensor<4>,
    class_logits: Tensor<2>,
    box_regression: Tensor<2>,
    /// Detections in the resized image.
    boxes: Vec<Box4>,
    scores: Vec<f32>,
    labels: Vec<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirrored_masks_and_boxes_come_back_the_right_way_round() {
        // Two 2 x 2 masks; the second pass's are mirror images, so each row is reversed back.
        let mut masks = vec![1.0, 0.0, 0.0, 0.0, 0.2, 0.4, 0.6, 0.8];
        let mirrored = vec![0.0, 1.0, 0.0, 0.0, 0.4, 0.2, 0.8, 0.6];
        mean_with_mirrored(&mut masks, &mirrored, 2);
        assert_eq!(masks, vec![1.0, 0.0, 0.0, 0.0, 0.2, 0.4, 0.6, 0.8]);
        let mut masks = vec![1.0, 0.0, 0.0, 0.0];
        mean_with_mirrored(&mut masks, &[1.0, 0.0, 0.0, 0.0], 2);
        assert_eq!(masks, vec![0.5, 0.5, 0.0, 0.0]);
        // A box 10..30 of a 100-pixel-wide image is 70..90 in its mirror image.
        assert_eq!(
            flip_box([10.0, 5.0, 30.0, 8.0], 100.0),
            [70.0, 5.0, 90.0, 8.0]
        );
        let img = transform::Chw {
            data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            height: 2,
            width: 3,
        };
        assert_eq!(img.flipped().data, vec![3.0, 2.0, 1.0, 6.0, 5.0, 4.0]);
    }
}

//! torchvision's `RoIHeads` of Mask R-CNN: the box head (`TwoMLPHead`) and its predictor
//! (`FastRCNNPredictor`), `postprocess_detections`, and the mask head (`MaskRCNNHeads`) with its
//! predictor (`MaskRCNNPredictor`).

use burn::module::Module;
use burn::nn::Linear;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::tensor::Tensor;
use burn::tensor::activation::{relu, softmax};
use wayfinder_ops::HostMap;
use wayfinder_ops::conv::deconv::host_deconv_module;
use wayfinder_ops::conv::{Epilogue, host_conv_module};
use wayfinder_ops::dispatch::{
    conv_transpose2d, conv2d, deconv_tiles_output, host_conv_padding, is_host_inference,
};
use wayfinder_ops::host::to_vec;

use super::MaskRcnnConfig;
use super::boxes::{Box4, batched_nms, big_enough, clip, decode};

/// torchvision's `TwoMLPHead`.
#[derive(Module, Debug)]
pub struct TwoMlpHead {
    pub fc6: Linear,
    pub fc7: Linear,
}

/// torchvision's `FastRCNNPredictor`.
#[derive(Module, Debug)]
pub struct FastRcnnPredictor {
    pub cls_score: Linear,
    pub bbox_pred: Linear,
}

/// torchvision's `MaskRCNNPredictor`.
#[derive(Module, Debug)]
pub struct MaskRcnnPredictor {
    pub conv5_mask: ConvTranspose2d,
    pub mask_fcn_logits: Conv2d,
}

#[derive(Module, Debug)]
pub struct RoiHeads {
    pub box_head: TwoMlpHead,
    pub box_predictor: FastRcnnPredictor,
    /// `MaskRCNNHeads`: 3x3 convolutions with ReLU (torchvision: `mask_head.i.0`).
    pub mask_head: Vec<Conv2d>,
    pub mask_predictor: MaskRcnnPredictor,
}

impl RoiHeads {
    /// The mask head's logits for RoI features `[R, C, 14, 14]`: `[R, classes, 28, 28]`.
    pub fn mask_logits(&self, x: Tensor<4>) -> Tensor<4> {
        let p = &self.mask_predictor;
        let convs = || self.mask_head.iter().chain([&p.mask_fcn_logits]);
        if is_host_inference(&x.device())
            && convs().all(|c| host_conv_padding(c).is_some())
            && deconv_tiles_output(&p.conv5_mask)
        {
            // Inference on flex: the whole head on the host, each ReLU in its layer's last pass.
            let device = x.device();
            let mut h = HostMap::from_tensor(x);
            for c in &self.mask_head {
                h = host_conv_module(c, &h, Epilogue::RELU);
            }
            let h = host_deconv_module(&p.conv5_mask, &h, true);
            let y = host_conv_module(&p.mask_fcn_logits, &h, Epilogue::default());
            return y.into_tensor(&device);
        }
        let mut h = x;
        for conv in &self.mask_head {
            h = relu(conv2d(conv, h));
        }
        conv2d(&p.mask_fcn_logits, relu(conv_transpose2d(&p.conv5_mask, h)))
    }

    /// The box head's class logits and box regression for RoI features.
    pub fn box_outputs(&self, x: Tensor<4>) -> (Tensor<2>, Tensor<2>) {
        let [r, c, h, w] = x.dims();
        let x = x.reshape([r, c * h * w]);
        let b = &self.box_head;
        let x = relu(b.fc7.forward(relu(b.fc6.forward(x))));
        let p = &self.box_predictor;
        (p.cls_score.forward(x.clone()), p.bbox_pred.forward(x))
    }

    /// torchvision's `postprocess_detections` for one image.
    pub fn postprocess(
        &self,
        cfg: &MaskRcnnConfig,
        proposals: &[Box4],
        class_logits: Tensor<2>,
        box_regression: Tensor<2>,
        image_size: [usize; 2],
    ) -> (Vec<Box4>, Vec<f32>, Vec<usize>) {
        let k = cfg.num_classes();
        let scores = to_vec(softmax(class_logits, 1));
        let reg = to_vec(box_regression);
        let (h, w) = (image_size[0] as f32, image_size[1] as f32);
        let (mut boxes, mut s, mut labels) = (Vec::new(), Vec::new(), Vec::new());
        for (i, p) in proposals.iter().enumerate() {
            for c in 1..k {
                let score = scores[i * k + c];
                if score <= cfg.box_score_thresh {
                    continue;
                }
                let d = &reg[(i * k + c) * 4..(i * k + c) * 4 + 4];
                let b = clip(
                    decode([d[0], d[1], d[2], d[3]], *p, cfg.bbox_reg_weights),
                    h,
                    w,
                );
                if !big_enough(&b, 1e-2) {
                    continue;
                }
                boxes.push(b);
                s.push(score);
                labels.push(c);
            }
        }
        final_nms(cfg, &boxes, &s, &labels)
    }
}

/// The detections kept of candidate `boxes` with their `scores` and `labels`: class-wise NMS at
/// `box_nms_thresh`, the best `box_detections_per_img`, by score.
pub fn final_nms(
    cfg: &MaskRcnnConfig,
    boxes: &[Box4],
    scores: &[f32],
    labels: &[usize],
) -> (Vec<Box4>, Vec<f32>, Vec<usize>) {
    let mut keep = batched_nms(boxes, scores, labels, cfg.box_nms_thresh);
    keep.truncate(cfg.box_detections_per_img);
    (
        keep.iter().map(|&i| boxes[i]).collect(),
        keep.iter().map(|&i| scores[i]).collect(),
        keep.iter().map(|&i| labels[i]).collect(),
    )
}

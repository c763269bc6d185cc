//! The region proposal network as torchvision builds it: the anchor generator (one size per level,
//! three aspect ratios), the shared 3x3 head with its objectness and box-delta convolutions, and the
//! proposal filter (top-n per level, decode, clip, small boxes, NMS per level, top-n overall).

use burn::module::Module;
use burn::nn::Initializer;
use burn::nn::conv::Conv2d;

use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use wayfinder_ops::dispatch::conv2d;
use wayfinder_ops::host::data_to_vec;

use super::backbone::conv_init;
use super::boxes::{Box4, batched_nms, big_enough, clip, decode};

/// torchvision's `AnchorGenerator.generate_anchors` for one level: `[-w, -h, w, h] / 2`, rounded
/// half to even, ratio-major (`h / w = ratio`).
pub fn cell_anchors(sizes: &[f32], ratios: &[f32]) -> Vec<Box4> {
    let mut out = Vec::new();
    for &r in ratios {
        let h_ratio = r.sqrt();
        let w_ratio = 1.0 / h_ratio;
        for &s in sizes {
            let (ws, hs) = (w_ratio * s, h_ratio * s);
            out.push([-ws / 2.0, -hs / 2.0, ws / 2.0, hs / 2.0].map(f32::round_ties_even));
        }
    }
    out
}

/// The anchors of every level of a padded image, as torchvision's `AnchorGenerator` with one size
/// per level: a cell of `aspect_ratios` at `anchor_sizes[l]` tiled over level `l`'s grid.
pub fn level_anchors(
    anchor_sizes: &[f32],
    aspect_ratios: &[f32],
    image_size: [usize; 2],
    feature_sizes: &[[usize; 2]],
) -> Vec<Vec<Box4>> {
    let cells: Vec<Vec<Box4>> = anchor_sizes
        .iter()
        .map(|&s| cell_anchors(&[s], aspect_ratios))
        .collect();
    grid_anchors(image_size, feature_sizes, &cells)
}

/// The anchors of every level, in the order of the flattened head outputs: per level, per location
/// (rows, then columns), per cell anchor. Strides are the padded image size over the feature size
/// (integer division), as torchvision takes them.
pub fn grid_anchors(
    image_size: [usize; 2],
    feature_sizes: &[[usize; 2]],
    cells: &[Vec<Box4>],
) -> Vec<Vec<Box4>> {
    feature_sizes
        .iter()
        .zip(cells)
        .map(|(&[fh, fw], cell)| {
            let (sy, sx) = (image_size[0] / fh, image_size[1] / fw);
            let mut level = Vec::with_capacity(fh * fw * cell.len());
            for y in 0..fh {
                for x in 0..fw {
                    let (ox, oy) = ((x * sx) as f32, (y * sy) as f32);
                    for a in cell {
                        level.push([ox + a[0], oy + a[1], ox + a[2], oy + a[3]]);
                    }
                }
            }
            level
        })
        .collect()
}

/// torchvision's RPN head initialisation: `normal_(std=0.01)`, bias 0.
const RPN_INIT: Initializer = Initializer::Normal {
    mean: 0.0,
    std: 0.01,
};

/// torchvision's `RPNHead`.
#[derive(Module, Debug)]
pub struct RpnHead {
    /// The shared 3x3 convolution (torchvision: `conv.0.0`).
    pub conv: Conv2d,
    pub cls_logits: Conv2d,
    pub bbox_pred: Conv2d,
}

impl RpnHead {
    pub fn new(channels: usize, anchors: usize, device: &Device) -> Self {
        Self {
            conv: conv_init([channels, channels], 3, 1, 1, true, RPN_INIT, device),
            cls_logits: conv_init([channels, anchors], 1, 1, 0, true, RPN_INIT, device),
            bbox_pred: conv_init([channels, anchors * 4], 1, 1, 0, true, RPN_INIT, device),
        }
    }

    /// Objectness `[N, A, H, W]` and deltas `[N, 4A, H, W]` per level.
    pub fn forward(&self, levels: &[Tensor<4>]) -> Vec<(Tensor<4>, Tensor<4>)> {
        levels
            .iter()
            .map(|x| {
                let t = relu(conv2d(&self.conv, x.clone()));
                (
                    conv2d(&self.cls_logits, t.clone()),
                    conv2d(&self.bbox_pred, t),
                )
            })
            .collect()
    }
}

/// A level's head outputs for image 0 flattened as torchvision's `concat_box_prediction_layers`:
/// objectness `[H * W * A]` and deltas `[H * W * A][4]`.
pub fn flatten_level(objectness: Tensor<4>, deltas: Tensor<4>) -> (Vec<f32>, Vec<[f32; 4]>) {
    let [_, a, h, w] = objectness.dims();
    let o = objectness.narrow(0, 0, 1).permute([0, 2, 3, 1]).into_data();
    let o = data_to_vec(o);
    let d = deltas
        .narrow(0, 0, 1)
        .reshape([1, a, 4, h, w])
        .permute([0, 3, 4, 1, 2])
        .into_data();
    let d = data_to_vec(d);
    let d = d
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    (o, d)
}

/// The proposal filter's settings (torchvision's `RegionProposalNetwork` test-time values).
#[derive(Clone, Debug)]
pub struct ProposalSettings {
    pub pre_nms_top_n: usize,
    pub post_nms_top_n: usize,
    pub nms_thresh: f32,
    pub score_thresh: f32,
    pub min_size: f32,
}

/// Proposals for one image from every level's flattened outputs and anchors: the `pre_nms_top_n`
/// most object-like anchors per level, decoded, clipped to the (unpadded) image, small ones dropped,
/// NMS within each level, the best `post_nms_top_n` kept. Returns the boxes and their objectness
/// probabilities, best first.
pub fn proposals(
    objectness: &[Vec<f32>],
    deltas: &[Vec<[f32; 4]>],
    anchors: &[Vec<Box4>],
    image_size: [usize; 2],
    s: &ProposalSettings,
) -> (Vec<Box4>, Vec<f32>) {
    let (mut boxes, mut scores, mut levels) = (Vec::new(), Vec::new(), Vec::new());
    let (h, w) = (image_size[0] as f32, image_size[1] as f32);
    for (lvl, ((o, d), a)) in objectness.iter().zip(deltas).zip(anchors).enumerate() {
        let mut order: Vec<usize> = (0..o.len()).collect();
        order.sort_by(|&x, &y| o[y].total_cmp(&o[x]));
        order.truncate(s.pre_nms_top_n.min(o.len()));
        for i in order {
            let b = clip(decode(d[i], a[i], [1.0; 4]), h, w);
            let p = 1.0 / (1.0 + (-o[i]).exp());
            if big_enough(&b, s.min_size) && p >= s.score_thresh {
                boxes.push(b);
                scores.push(p);
                levels.push(lvl);
            }
        }
    }
    let mut keep = batched_nms(&boxes, &scores, &levels, s.nms_thresh);
    keep.truncate(s.post_nms_top_n);
    (
        keep.iter().map(|&i| boxes[i]).collect(),
        keep.iter().map(|&i| scores[i]).collect(),
    )
}

/// torchvision's `RegionProposalNetwork`'s learned part: its head.
#[derive(Module, Debug)]
pub struct Rpn {
    pub head: RpnHead,
}

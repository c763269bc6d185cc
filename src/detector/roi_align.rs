//! `MultiScaleRoIAlign`'s level assignment (torchvision's `LevelMapper`): which pyramid level each
//! box is pooled from, at which scale; the pooling itself is [`wayfinder_ops::roi_align`].

use burn::tensor::Tensor;
use wayfinder_ops::roi_align::{reorder, roi_align};

use super::boxes::Box4;

/// `MultiScaleRoIAlign`'s scale of a feature map: the power of two nearest to feature size over
/// image size.
pub fn infer_scale(feature: usize, image: usize) -> f32 {
    let approx = feature as f32 / image as f32;
    2f32.powf(approx.log2().round())
}

/// torchvision's `LevelMapper` (canonical size 224 at level 4, eps 1e-6): the index (from 0) of the
/// level a box is pooled from, between `k_min` and `k_max`.
pub fn level_of(b: &Box4, k_min: i32, k_max: i32) -> usize {
    let s = super::boxes::area(b).sqrt();
    let lvl = (4.0 + (s / 224.0).log2() + 1e-6f32).floor() as i32;
    (lvl.clamp(k_min, k_max) - k_min) as usize
}

/// `MultiScaleRoIAlign`: each box pooled from its level (`levels` are the pyramid maps pooled
/// from, finest first; `image_size` the unpadded image), results in the boxes' order.
pub fn multi_scale_roi_align(
    levels: &[Tensor<4>],
    boxes: &[Box4],
    image_size: [usize; 2],
    out: usize,
    sampling: i32,
) -> Tensor<4> {
    let scales: Vec<f32> = levels
        .iter()
        .map(|f| infer_scale(f.dims()[2], image_size[0]))
        .collect();
    let k_min = -scales[0].log2().round() as i32;
    let k_max = -scales[scales.len() - 1].log2().round() as i32;
    let assigned: Vec<usize> = boxes.iter().map(|b| level_of(b, k_min, k_max)).collect();
    let mut parts = Vec::new();
    let mut order = Vec::new();
    for (l, level) in levels.iter().enumerate() {
        let idx: Vec<usize> = (0..boxes.len()).filter(|&i| assigned[i] == l).collect();
        if idx.is_empty() {
            continue;
        }
        let b: Vec<Box4> = idx.iter().map(|&i| boxes[i]).collect();
        parts.push(roi_align(level.clone(), &b, scales[l], out, sampling));
        order.extend(idx);
    }
    let device = levels[0].device();
    let c = levels[0].dims()[1];
    if parts.is_empty() {
        return Tensor::zeros([0, c, out, out], &device);
    }
    reorder(Tensor::cat(parts, 0), &order)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// torchvision's `LevelMapper` on hand-computed sizes: a 224-pixel box is level 4, 112 level
    /// 3, 448 level 5, clamped to the pyramid's 2..5.
    #[test]
    fn boxes_go_to_torchvisions_levels() {
        let side = |s: f32| [0.0, 0.0, s, s];
        assert_eq!(level_of(&side(224.0), 2, 5), 2);
        assert_eq!(level_of(&side(112.0), 2, 5), 1);
        assert_eq!(level_of(&side(448.0), 2, 5), 3);
        assert_eq!(level_of(&side(10.0), 2, 5), 0);
        assert_eq!(level_of(&side(5000.0), 2, 5), 3);
        assert_eq!(infer_scale(200, 800), 0.25);
        assert_eq!(infer_scale(13, 800), 1.0 / 64.0);
    }
}

//! Box operations, once, as torchvision computes them (float32, `[x1, y1, x2, y2]`): the box coder,
//! clipping, small-box removal, IoU, NMS and per-class (batched) NMS.

/// A box `[x1, y1, x2, y2]`.
pub type Box4 = [f32; 4];

/// torchvision's `BoxCoder.decode_single`: `deltas` relative to `reference` with `weights`
/// (`(1, 1, 1, 1)` for the RPN, `(10, 10, 5, 5)` for the box head) and the width/height clip
/// `log(1000 / 16)`.
pub fn decode(delta: [f32; 4], reference: Box4, weights: [f32; 4]) -> Box4 {
    let clip = (1000.0f32 / 16.0).ln();
    let w = reference[2] - reference[0];
    let h = reference[3] - reference[1];
    let cx = reference[0] + 0.5 * w;
    let cy = reference[1] + 0.5 * h;
    let dx = delta[0] / weights[0];
    let dy = delta[1] / weights[1];
    let dw = (delta[2] / weights[2]).min(clip);
    let dh = (delta[3] / weights[3]).min(clip);
    let pcx = dx * w + cx;
    let pcy = dy * h + cy;
    let pw = dw.exp() * w;
    let ph = dh.exp() * h;
    [
        pcx - 0.5 * pw,
        pcy - 0.5 * ph,
        pcx + 0.5 * pw,
        pcy + 0.5 * ph,
    ]
}

/// torchvision's `BoxCoder.encode_single`: the deltas that take `reference` to `target`.
pub fn encode(target: Box4, reference: Box4, weights: [f32; 4]) -> [f32; 4] {
    let (rw, rh) = (reference[2] - reference[0], reference[3] - reference[1]);
    let (rx, ry) = (reference[0] + 0.5 * rw, reference[1] + 0.5 * rh);
    let (tw, th) = (target[2] - target[0], target[3] - target[1]);
    let (tx, ty) = (target[0] + 0.5 * tw, target[1] + 0.5 * th);
    [
        weights[0] * (tx - rx) / rw,
        weights[1] * (ty - ry) / rh,
        weights[2] * (tw / rw).ln(),
        weights[3] * (th / rh).ln(),
    ]
}

/// Clamps x into `[0, width]` and y into `[0, height]`.
pub fn clip(b: Box4, height: f32, width: f32) -> Box4 {
    [
        b[0].clamp(0.0, width),
        b[1].clamp(0.0, height),
        b[2].clamp(0.0, width),
        b[3].clamp(0.0, height),
    ]
}

/// Whether both sides are at least `min_size` (torchvision's `remove_small_boxes` keeps these).
pub fn big_enough(b: &Box4, min_size: f32) -> bool {
    b[2] - b[0] >= min_size && b[3] - b[1] >= min_size
}

pub fn area(b: &Box4) -> f32 {
    (b[2] - b[0]) * (b[3] - b[1])
}

/// Intersection over union (torchvision's `box_iou`).
pub fn iou(a: &Box4, b: &Box4) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    inter / (area(a) + area(b) - inter)
}

/// torchvision's `nms`: the kept indices, highest score first (a stable sort, so ties keep their
/// order); a box is dropped when its IoU with a kept one is above `threshold`.
pub fn nms(boxes: &[Box4], scores: &[f32], threshold: f32) -> Vec<usize> {
    let mut order: Vec<usize> = (0..boxes.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let areas: Vec<f32> = boxes.iter().map(area).collect();
    let mut suppressed = vec![false; boxes.len()];
    let mut keep = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        if suppressed[i] {
            continue;
        }
        keep.push(i);
        let bi = &boxes[i];
        for &j in &order[k + 1..] {
            if suppressed[j] {
                continue;
            }
            let bj = &boxes[j];
            let w = (bi[2].min(bj[2]) - bi[0].max(bj[0])).max(0.0);
            let h = (bi[3].min(bj[3]) - bi[1].max(bj[1])).max(0.0);
            let inter = w * h;
            if inter / (areas[i] + areas[j] - inter) > threshold {
                suppressed[j] = true;
            }
        }
    }
    keep
}

/// torchvision's `batched_nms`: NMS within each group (`groups[i]`, e.g. the class or the pyramid
/// level), the kept indices sorted by score. Like torchvision, small inputs (at most 4000
/// coordinates) use the coordinate trick (each group's boxes offset past the others') and larger ones
/// run NMS group by group.
pub fn batched_nms(boxes: &[Box4], scores: &[f32], groups: &[usize], threshold: f32) -> Vec<usize> {
    if boxes.is_empty() {
        return Vec::new();
    }
    if boxes.len() * 4 <= 4000 {
        let max = boxes
            .iter()
            .flat_map(|b| b.iter().copied())
            .fold(f32::NEG_INFINITY, f32::max);
        let shifted: Vec<Box4> = boxes
            .iter()
            .zip(groups)
            .map(|(b, &g)| {
                let o = g as f32 * (max + 1.0);
                [b[0] + o, b[1] + o, b[2] + o, b[3] + o]
            })
            .collect();
        return nms(&shifted, scores, threshold);
    }
    let mut kept = Vec::new();
    let mut ids: Vec<usize> = groups.to_vec();
    ids.sort_unstable();
    ids.dedup();
    for g in ids {
        let members: Vec<usize> = (0..boxes.len()).filter(|&i| groups[i] == g).collect();
        let b: Vec<Box4> = members.iter().map(|&i| boxes[i]).collect();
        let s: Vec<f32> = members.iter().map(|&i| scores[i]).collect();
        kept.extend(nms(&b, &s, threshold).into_iter().map(|k| members[k]));
    }
    kept.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nms_by_hand() {
        // Two overlapping boxes (IoU 81/119 = 0.68) and a distant one.
        let boxes = [
            [0.0, 0.0, 10.0, 10.0],
            [1.0, 1.0, 11.0, 11.0],
            [20.0, 20.0, 30.0, 30.0],
        ];
        let scores = [0.9, 0.95, 0.5];
        assert!((iou(&boxes[0], &boxes[1]) - 81.0 / 119.0).abs() < 1e-6);
        assert_eq!(nms(&boxes, &scores, 0.5), [1, 2]);
        assert_eq!(nms(&boxes, &scores, 0.7), [1, 0, 2]);
        // In different groups nothing suppresses anything.
        assert_eq!(batched_nms(&boxes, &scores, &[0, 1, 0], 0.5), [1, 0, 2]);
    }

    #[test]
    fn decode_inverts_encode() {
        let r = [10.0, 20.0, 50.0, 40.0];
        let t = [12.0, 18.0, 60.0, 45.0];
        let w = [10.0, 10.0, 5.0, 5.0];
        let d = decode(encode(t, r, w), r, w);
        for k in 0..4 {
            assert!((d[k] - t[k]).abs() < 1e-4, "{d:?}");
        }
        assert_eq!(decode([0.0; 4], r, w), r);
    }
}

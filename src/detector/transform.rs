//! torchvision's `GeneralizedRCNNTransform` on the host: normalise with the ImageNet mean and
//! standard deviation, resize (bilinear, `align_corners=False`) so the short side is `min_size`
//! unless the long side would pass `max_size`, and pad the batch to a multiple of 32; and the way
//! back: boxes scaled to the original size and masks pasted into it (`paste_masks_in_image`).

use super::boxes::Box4;

/// An image as planes: `[3][h * w]`, values in `[0, 1]`.
#[derive(Clone, Debug)]
pub struct Chw {
    pub data: Vec<f32>,
    pub height: usize,
    pub width: usize,
}

impl Chw {
    pub fn from_rgb(img: &image::RgbImage) -> Self {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let mut data = vec![0f32; 3 * w * h];
        for (i, p) in img.pixels().enumerate() {
            for c in 0..3 {
                data[c * w * h + i] = p.0[c] as f32 / 255.0;
            }
        }
        Self {
            data,
            height: h,
            width: w,
        }
    }

    /// The image mirrored left to right.
    pub fn flipped(&self) -> Self {
        let w = self.width;
        let mut data = self.data.clone();
        for row in data.chunks_mut(w) {
            row.reverse();
        }
        Self { data, ..*self }
    }
}

/// torchvision's `_resize_image_and_masks` output size: the scale factor in double precision, the
/// size floored.
pub fn resized_size(height: usize, width: usize, min_size: f64, max_size: f64) -> [usize; 2] {
    let (lo, hi) = (height.min(width) as f64, height.max(width) as f64);
    let scale = (min_size / lo).min(max_size / hi);
    [
        (height as f64 * scale).floor() as usize,
        (width as f64 * scale).floor() as usize,
    ]
}

/// PyTorch's bilinear `interpolate` (`align_corners=False`) of one plane.
pub fn resize_plane(src: &[f32], h: usize, w: usize, oh: usize, ow: usize) -> Vec<f32> {
    let (sh, sw) = (h as f32 / oh as f32, w as f32 / ow as f32);
    let index = |dst: usize, scale: f32, size: usize| {
        let s = (scale * (dst as f32 + 0.5) - 0.5).max(0.0);
        let i0 = (s as usize).min(size - 1);
        let i1 = if i0 < size - 1 { i0 + 1 } else { i0 };
        let l1 = s - i0 as f32;
        (i0, i1, 1.0 - l1, l1)
    };
    let cols: Vec<(usize, usize, f32, f32)> = (0..ow).map(|x| index(x, sw, w)).collect();
    let mut out = vec![0f32; oh * ow];
    for y in 0..oh {
        let (y0, y1, ly0, ly1) = index(y, sh, h);
        for (x, &(x0, x1, lx0, lx1)) in cols.iter().enumerate() {
            let top = lx0 * src[y0 * w + x0] + lx1 * src[y0 * w + x1];
            let bottom = lx0 * src[y1 * w + x0] + lx1 * src[y1 * w + x1];
            out[y * ow + x] = ly0 * top + ly1 * bottom;
        }
    }
    out
}

/// The model input of one image: normalised, resized and zero-padded to a multiple of `divisible`.
/// Returns the padded `[3][ph * pw]` data, the padded size and the resized (unpadded) size.
pub fn prepare(
    img: &Chw,
    mean: [f32; 3],
    std: [f32; 3],
    min_size: f64,
    max_size: f64,
    divisible: usize,
) -> (Vec<f32>, [usize; 2], [usize; 2]) {
    let (h, w) = (img.height, img.width);
    let [rh, rw] = resized_size(h, w, min_size, max_size);
    let ph = rh.div_ceil(divisible) * divisible;
    let pw = rw.div_ceil(divisible) * divisible;
    let mut out = vec![0f32; 3 * ph * pw];
    for c in 0..3 {
        let plane: Vec<f32> = img.data[c * h * w..(c + 1) * h * w]
            .iter()
            .map(|v| (v - mean[c]) / std[c])
            .collect();
        let resized = resize_plane(&plane, h, w, rh, rw);
        for y in 0..rh {
            out[c * ph * pw + y * pw..c * ph * pw + y * pw + rw]
                .copy_from_slice(&resized[y * rw..(y + 1) * rw]);
        }
    }
    (out, [ph, pw], [rh, rw])
}

/// Boxes from the resized image back to the original (torchvision's `resize_boxes`).
pub fn resize_box(b: Box4, resized: [usize; 2], original: [usize; 2]) -> Box4 {
    let ry = original[0] as f32 / resized[0] as f32;
    let rx = original[1] as f32 / resized[1] as f32;
    [b[0] * rx, b[1] * ry, b[2] * rx, b[3] * ry]
}

/// torchvision's `paste_masks_in_image` for one `m x m` mask probability map and its box (original
/// image coordinates): the map padded by one pixel, the box grown to match and truncated to
/// integers, the map resized bilinearly to the box and placed into an `h x w` image.
pub fn paste_mask(mask: &[f32], m: usize, b: Box4, h: usize, w: usize) -> Vec<f32> {
    let padded_m = m + 2;
    let mut padded = vec![0f32; padded_m * padded_m];
    for y in 0..m {
        padded[(y + 1) * padded_m + 1..(y + 1) * padded_m + 1 + m]
            .copy_from_slice(&mask[y * m..(y + 1) * m]);
    }
    let scale = padded_m as f32 / m as f32;
    let w_half = (b[2] - b[0]) * 0.5 * scale;
    let h_half = (b[3] - b[1]) * 0.5 * scale;
    let x_c = (b[2] + b[0]) * 0.5;
    let y_c = (b[3] + b[1]) * 0.5;
    // `.to(torch.int64)` truncates toward zero.
    let bx = [x_c - w_half, y_c - h_half, x_c + w_half, y_c + h_half].map(|v| v as i64);
    let bw = (bx[2] - bx[0] + 1).max(1) as usize;
    let bh = (bx[3] - bx[1] + 1).max(1) as usize;
    let resized = resize_plane(&padded, padded_m, padded_m, bh, bw);
    let mut out = vec![0f32; h * w];
    let x0 = bx[0].max(0);
    let x1 = (bx[2] + 1).min(w as i64);
    let y0 = bx[1].max(0);
    let y1 = (bx[3] + 1).min(h as i64);
    for y in y0..y1 {
        for x in x0..x1 {
            let (sy, sx) = ((y - bx[1]) as usize, (x - bx[0]) as usize);
            if sy < bh && sx < bw {
                out[y as usize * w + x as usize] = resized[sy * bw + sx];
            }
        }
    }
    out
}

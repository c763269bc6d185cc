//! Float image planes and the filters SIFT needs, in OpenCV's exact conventions: grayscale by
//! `cvtColor`'s fixed-point weights, 2x upsampling as `resize(INTER_LINEAR_EXACT)`, 2x downsampling as
//! `resize(INTER_NEAREST)`, and separable Gaussian blur with `getGaussianKernel`'s kernel size
//! (`round(8 sigma + 1) | 1`) and reflect-101 borders.

use std::mem::MaybeUninit;

use rayon::prelude::*;

/// A single-channel f32 image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Plane {
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    #[inline]
    pub fn row(&self, y: usize) -> &[f32] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// OpenCV's `COLOR_RGB2GRAY` on 8-bit pixels: `(4899 R + 9617 G + 1868 B + 8192) >> 14`, i.e.
    /// `0.299 R + 0.587 G + 0.114 B` rounded.
    pub fn from_rgb(image: &image::RgbImage) -> Self {
        let data = image
            .pixels()
            .map(|p| {
                let [r, g, b] = p.0;
                ((4899 * r as u32 + 9617 * g as u32 + 1868 * b as u32 + 8192) >> 14) as f32
            })
            .collect();
        Self {
            width: image.width() as usize,
            height: image.height() as usize,
            data,
        }
    }

    /// A grayscale 8-bit image as floats.
    pub fn from_gray(image: &image::GrayImage) -> Self {
        Self {
            width: image.width() as usize,
            height: image.height() as usize,
            data: image.as_raw().iter().map(|&v| v as f32).collect(),
        }
    }

    /// Twice the size by bilinear interpolation with pixel centres aligned (`INTER_LINEAR_EXACT`):
    /// even outputs weigh their two sources 1/4 and 3/4, odd outputs 3/4 and 1/4, borders replicated.
    pub fn upsample2(&self) -> Plane {
        let (w, h) = (self.width, self.height);
        // Horizontal pass into a (2w x h) buffer, then vertical into (2w x 2h).
        let mut horiz = vec![0.0f32; 2 * w * h];
        for y in 0..h {
            let src = self.row(y);
            let dst = &mut horiz[y * 2 * w..(y + 1) * 2 * w];
            for x in 0..w {
                let left = src[x.saturating_sub(1)];
                let right = src[(x + 1).min(w - 1)];
                dst[2 * x] = 0.25 * left + 0.75 * src[x];
                dst[2 * x + 1] = 0.75 * src[x] + 0.25 * right;
            }
        }
        let w2 = 2 * w;
        let mut out = Plane::new(w2, 2 * h);
        for y in 0..h {
            let up = &horiz[y.saturating_sub(1) * w2..][..w2];
            let mid = &horiz[y * w2..][..w2];
            let down = &horiz[(y + 1).min(h - 1) * w2..][..w2];
            let (even, odd) = out.data[2 * y * w2..(2 * y + 2) * w2].split_at_mut(w2);
            for x in 0..w2 {
                even[x] = 0.25 * up[x] + 0.75 * mid[x];
                odd[x] = 0.75 * mid[x] + 0.25 * down[x];
            }
        }
        out
    }

    /// Every second pixel (`INTER_NEAREST` to half size, rounding down).
    pub fn downsample2(&self) -> Plane {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut out = Plane::new(w, h);
        for y in 0..h {
            let src = self.row(2 * y);
            for x in 0..w {
                out.data[y * w + x] = src[2 * x];
            }
        }
        out
    }
}

/// OpenCV's Gaussian kernel for a float image: `2 round(4 sigma) + 1`-ish taps (`round(8 sigma + 1) | 1`),
/// normalised to sum 1.
pub fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let size = (((sigma as f64) * 8.0 + 1.0).round() as usize) | 1;
    let half = (size / 2) as f64;
    let s2 = -0.5 / (sigma as f64 * sigma as f64);
    let k: Vec<f64> = (0..size)
        .map(|i| ((i as f64 - half).powi(2) * s2).exp())
        .collect();
    let sum: f64 = k.iter().sum();
    k.iter().map(|v| (v / sum) as f32).collect()
}

/// Reflect-101 index (`gfedcb|abcdefgh|gfedcba`).
#[inline]
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * n - 2 - i };
    }
    i as usize
}

/// A `width x height` plane whose rows are written, in parallel bands of `rows_per_task`, by
/// `fill(first_row, band)`, which must write every element of its band.
fn plane_from_rows(
    width: usize,
    height: usize,
    rows_per_task: usize,
    fill: impl Fn(usize, &mut [MaybeUninit<f32>]) + Sync,
) -> Plane {
    let n = width * height;
    let mut data: Vec<f32> = Vec::with_capacity(n);
    data.spare_capacity_mut()[..n]
        .par_chunks_mut(rows_per_task * width)
        .enumerate()
        .for_each(|(i, band)| fill(i * rows_per_task, band));
    // SAFETY: the `n` elements were all initialised by `fill`, which writes every element of each
    // band (the blur passes below write each output once), and `n` is within the capacity.
    unsafe { data.set_len(n) };
    Plane {
        width,
        height,
        data,
    }
}

/// Separable Gaussian blur with reflect-101 borders, rows shared among threads.
pub fn gaussian_blur(src: &Plane, sigma: f32) -> Plane {
    let (k, rows_per_task, tmp) = horizontal_pass(src, sigma);
    plane_from_rows(src.width, src.height, rows_per_task, |y0, dst| {
        blur_rows_vertical(&tmp, &k, y0, dst, None)
    })
}

/// The kernel of `sigma`, the rows per parallel band and the blur's horizontal pass over `src`.
fn horizontal_pass(src: &Plane, sigma: f32) -> (Vec<f32>, usize, Plane) {
    let k = gaussian_kernel(sigma);
    let rows_per_task = (src.height / (4 * rayon::current_num_threads())).max(16);
    let tmp = plane_from_rows(src.width, src.height, rows_per_task, |y0, out| {
        blur_rows_horizontal(src, &k, y0, out)
    });
    (k, rows_per_task, tmp)
}

/// The blur of `src` and its difference from `src` (`blurred - src`, the next DoG layer), written
/// in the same pass.
pub fn gaussian_blur_and_difference(src: &Plane, sigma: f32) -> (Plane, Plane) {
    let (k, rows_per_task, tmp) = horizontal_pass(src, sigma);
    let (w, h) = (src.width, src.height);
    let n = w * h;
    let (mut blurred, mut diff): (Vec<f32>, Vec<f32>) =
        (Vec::with_capacity(n), Vec::with_capacity(n));
    blurred.spare_capacity_mut()[..n]
        .par_chunks_mut(rows_per_task * w)
        .zip(diff.spare_capacity_mut()[..n].par_chunks_mut(rows_per_task * w))
        .enumerate()
        .for_each(|(i, (dst, diff))| {
            blur_rows_vertical(&tmp, &k, i * rows_per_task, dst, Some((src, diff)))
        });
    // SAFETY: the vertical pass writes every element of both bands (see `plane_from_rows`).
    unsafe {
        blurred.set_len(n);
        diff.set_len(n);
    }
    let plane = |data| Plane {
        width: w,
        height: h,
        data,
    };
    (plane(blurred), plane(diff))
}

/// Outputs computed together, in registers: the passes sum each output's taps in the same order
/// as one tap at a time over the row would, so blocking changes no bit.
const LANES: usize = 32;

wayfinder_ops::simd::multiversion!(
    /// The horizontal pass into `out`, the rows of `src` from `y0` on. The kernel is symmetric:
    /// `k[r] c + sum_i k[r + i] (c[-i] + c[+i])`, summed as OpenCV's symmetric row filter does.
    fn blur_rows_horizontal(src: &Plane, k: &[f32], y0: usize, out: &mut [MaybeUninit<f32>]) => blur_rows_horizontal_body
);

#[inline(always)]
fn blur_rows_horizontal_body(src: &Plane, k: &[f32], y0: usize, out: &mut [MaybeUninit<f32>]) {
    let w = src.width;
    let r = k.len() / 2;
    let (centre, side) = (k[r], &k[r + 1..]);
    // A block's inputs: its LANES outputs and r more either side, borders reflected.
    let mut edge = vec![0.0f32; LANES + 2 * r];
    for (dy, out) in out.chunks_mut(w).enumerate() {
        let row = src.row(y0 + dy);
        for x0 in (0..w).step_by(LANES) {
            let n = LANES.min(w - x0);
            let win: &[f32] = if x0 >= r && x0 + LANES + r <= w {
                &row[x0 - r..x0 + LANES + r]
            } else {
                for (t, e) in edge.iter_mut().enumerate() {
                    *e = row[reflect101((x0 + t) as isize - r as isize, w)];
                }
                &edge
            };
            let mut acc = [0.0f32; LANES];
            for (a, &c) in acc.iter_mut().zip(&win[r..r + LANES]) {
                *a = centre * c;
            }
            for (i, &kv) in side.iter().enumerate() {
                let left = &win[r - i - 1..r - i - 1 + LANES];
                let right = &win[r + i + 1..r + i + 1 + LANES];
                for ((a, &l), &rt) in acc.iter_mut().zip(left).zip(right) {
                    *a += kv * (l + rt);
                }
            }
            for (o, a) in out[x0..x0 + n].iter_mut().zip(acc) {
                o.write(a);
            }
        }
    }
}

wayfinder_ops::simd::multiversion!(
    /// The vertical pass into `dst`, output rows from `y0` on, summed like the horizontal one.
    /// With `diff = Some((src, out))`, also writes `blurred - src` into `out`.
    fn blur_rows_vertical(tmp: &Plane, k: &[f32], y0: usize, dst: &mut [MaybeUninit<f32>], diff: Option<(&Plane, &mut [MaybeUninit<f32>])>) => blur_rows_vertical_body
);

#[inline(always)]
fn blur_rows_vertical_body(
    tmp: &Plane,
    k: &[f32],
    y0: usize,
    dst: &mut [MaybeUninit<f32>],
    mut diff: Option<(&Plane, &mut [MaybeUninit<f32>])>,
) {
    let (w, h) = (tmp.width, tmp.height);
    let r = k.len() / 2;
    let (centre, side) = (k[r], &k[r + 1..]);
    let mut pairs: Vec<(&[f32], &[f32])> = Vec::with_capacity(r);
    for (dy, dst) in dst.chunks_exact_mut(w).enumerate() {
        let y = y0 + dy;
        let diff_row = diff
            .as_mut()
            .map(|(src, out)| (src.row(y), &mut out[dy * w..(dy + 1) * w]));
        let mid = tmp.row(y);
        pairs.clear();
        pairs.extend((1..=r as isize).map(|d| {
            (
                tmp.row(reflect101(y as isize - d, h)),
                tmp.row(reflect101(y as isize + d, h)),
            )
        }));
        let full = w / LANES * LANES;
        for x0 in (0..full).step_by(LANES) {
            let mut acc = [0.0f32; LANES];
            for (a, &c) in acc.iter_mut().zip(&mid[x0..x0 + LANES]) {
                *a = centre * c;
            }
            for (&kv, &(up, down)) in side.iter().zip(&pairs) {
                let (up, down) = (&up[x0..x0 + LANES], &down[x0..x0 + LANES]);
                for ((a, &u), &d) in acc.iter_mut().zip(up).zip(down) {
                    *a += kv * (u + d);
                }
            }
            for (o, a) in dst[x0..x0 + LANES].iter_mut().zip(acc) {
                o.write(a);
            }
        }
        for (x, o) in dst.iter_mut().enumerate().skip(full) {
            let mut acc = centre * mid[x];
            for (&kv, &(up, down)) in side.iter().zip(&pairs) {
                acc += kv * (up[x] + down[x]);
            }
            o.write(acc);
        }
        if let Some((src, out)) = diff_row {
            // SAFETY: every element of `dst` was written just above.
            let blurred = unsafe { &*(dst as *const [MaybeUninit<f32>] as *const [f32]) };
            for ((o, &b), &s) in out.iter_mut().zip(blurred).zip(src) {
                o.write(b - s);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_size_and_sum() {
        // sigma 1.6: round(13.8) | 1 = 15 taps, symmetric, summing to 1.
        let k = gaussian_kernel(1.6);
        assert_eq!(k.len(), 15);
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((k[0] - k[14]).abs() < 1e-9 && k[7] > k[6]);
    }

    #[test]
    fn upsample_weights_by_hand() {
        // Row [0, 4]: outputs [0, 1, 3, 4] (replicated borders, 1/4 - 3/4 weights).
        let p = Plane {
            width: 2,
            height: 1,
            data: vec![0.0, 4.0],
        };
        let u = p.upsample2();
        assert_eq!((u.width, u.height), (4, 2));
        assert_eq!(u.row(0), &[0.0, 1.0, 3.0, 4.0]);
        assert_eq!(u.row(1), &[0.0, 1.0, 3.0, 4.0]);
    }

    #[test]
    fn blocked_blur_equals_the_tap_by_tap_sum_bit_for_bit() {
        // Widths below, at and above the 32-output blocks, a kernel wider than some images.
        for (w, h, sigma) in [
            (75usize, 41usize, 1.9f32),
            (32, 9, 1.2),
            (7, 40, 3.1),
            (1, 5, 0.8),
        ] {
            let src = Plane {
                width: w,
                height: h,
                data: (0..w * h)
                    .map(|i| ((i * 7919) % 255) as f32 * 0.37)
                    .collect(),
            };
            let k = gaussian_kernel(sigma);
            let r = k.len() / 2;
            // Each pass: centre tap, then k[r + i] (a + b) for i = 1, 2, ... in order.
            let pass = |p: &Plane, horizontal: bool| {
                let mut out = Plane::new(w, h);
                for y in 0..h {
                    for x in 0..w {
                        let at = |d: isize| {
                            if horizontal {
                                p.at(reflect101(x as isize + d, w), y)
                            } else {
                                p.at(x, reflect101(y as isize + d, h))
                            }
                        };
                        let mut acc = k[r] * at(0);
                        for i in 1..=r {
                            acc += k[r + i] * (at(-(i as isize)) + at(i as isize));
                        }
                        out.data[y * w + x] = acc;
                    }
                }
                out
            };
            let want = pass(&pass(&src, true), false);
            let got = gaussian_blur(&src, sigma);
            assert!(
                got.data
                    .iter()
                    .zip(&want.data)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w}x{h} sigma {sigma}"
            );
        }
    }

    #[test]
    fn the_blur_with_its_difference_is_the_blur_and_the_difference() {
        for (w, h) in [(70usize, 37usize), (5, 3)] {
            let src = Plane {
                width: w,
                height: h,
                data: (0..w * h).map(|i| ((i * 613) % 97) as f32 * 1.3).collect(),
            };
            let (blurred, diff) = gaussian_blur_and_difference(&src, 1.7);
            assert_eq!(blurred, gaussian_blur(&src, 1.7));
            let want: Vec<f32> = blurred
                .data
                .iter()
                .zip(&src.data)
                .map(|(b, s)| b - s)
                .collect();
            assert_eq!((diff.width, diff.height), (w, h));
            assert_eq!(diff.data, want);
        }
    }

    #[test]
    fn blur_keeps_constants_and_spreads_a_spike() {
        let c = Plane {
            width: 9,
            height: 7,
            data: vec![5.0; 63],
        };
        let b = gaussian_blur(&c, 1.2);
        assert!(b.data.iter().all(|v| (v - 5.0).abs() < 1e-5));
        let mut s = Plane::new(21, 21);
        s.data[10 * 21 + 10] = 1.0;
        let b = gaussian_blur(&s, 1.0);
        let k = gaussian_kernel(1.0);
        // The spike becomes the outer product of the kernel with itself.
        assert!((b.at(10, 10) - k[4] * k[4]).abs() < 1e-7);
        assert!((b.at(12, 9) - k[6] * k[3]).abs() < 1e-7);
        assert!((b.data.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn rgb_to_gray_as_opencv() {
        let img = image::RgbImage::from_fn(3, 1, |x, _| match x {
            0 => image::Rgb([255, 0, 0]),
            1 => image::Rgb([0, 255, 0]),
            _ => image::Rgb([10, 200, 30]),
        });
        let g = Plane::from_rgb(&img);
        // (4899 * 255 + 8192) >> 14 = 76; (9617 * 255 + 8192) >> 14 = 150; 10/200/30 -> 124.
        assert_eq!(g.data, vec![76.0, 150.0, 124.0]);
    }
}

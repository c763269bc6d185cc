//! The SIFT descriptor: a 4x4 grid of 8-bin gradient-orientation histograms over a window rotated
//! to the keypoint's orientation, each sample spread by trilinear interpolation, weighted by a
//! Gaussian of half the window, normalised, clipped at 0.2, renormalised and quantised to u8 as
//! OpenCV does (`calcSIFTDescriptor`, scale factor 512).

use rayon::prelude::*;

use super::{Descriptor, Keypoint, Plane, ScaleSpace, SiftParams};
use wayfinder_ops::simd;

/// Descriptors of `keypoints` (in input pixels, OpenCV's packed octaves) from the scale space.
pub fn describe(
    space: &ScaleSpace,
    keypoints: &[Keypoint],
    params: &SiftParams,
) -> Vec<Descriptor> {
    keypoints
        .par_iter()
        .map_init(Scratch::default, |scratch, kp| {
            let (octave, layer, scale) = kp.unpack_octave();
            let img = &space.gauss[(octave - space.first_octave) as usize][layer];
            let mut angle = 360.0 - kp.angle;
            if (angle - 360.0).abs() < f32::EPSILON {
                angle = 0.0;
            }
            descriptor(
                img,
                kp.x * scale,
                kp.y * scale,
                angle,
                kp.size * scale * 0.5,
                params,
                scratch,
            )
        })
        .collect()
}

/// A thread's buffers, reused from one descriptor to the next.
#[derive(Default)]
pub struct Scratch {
    samples: Vec<f32>,
    hist: Vec<f32>,
    raw: Vec<f32>,
}

/// The columns `j` in `[lo, hi]` whose rotated coordinates `(j cos - i sin + half, j sin + i cos +
/// half)` both lie strictly inside `(-1, d)`, computed as the sample loop computes them: for a
/// fixed row each coordinate is a monotone function of `j` (so is its float rounding), so the
/// columns inside form one run, found from the real-number bounds widened by one and then trimmed
/// with the exact test. `None` when the row has none.
fn inside_run(
    i: isize,
    (lo, hi): (isize, isize),
    cos_t: f32,
    sin_t: f32,
    half: f32,
    d: f32,
) -> Option<(isize, isize)> {
    let inside = |j: isize| {
        let c_rot = j as f32 * cos_t - i as f32 * sin_t;
        let r_rot = j as f32 * sin_t + i as f32 * cos_t;
        let (rbin, cbin) = (r_rot + half, c_rot + half);
        rbin > -1.0 && rbin < d && cbin > -1.0 && cbin < d
    };
    // j * a + b in (-1 - half, d - half): the real interval of j, widened by one either side.
    let (mut a_lo, mut a_hi) = (lo as f64, hi as f64);
    for (a, b) in [
        (cos_t as f64, -(i as f64) * sin_t as f64),
        (sin_t as f64, i as f64 * cos_t as f64),
    ] {
        let (l, h) = ((-1.0 - half as f64 - b), (d as f64 - half as f64 - b));
        if a.abs() < 1e-6 {
            // The coordinate (nearly) does not depend on j: its rounding could then outweigh the
            // slope, so no bound is taken from it and trimming the ends finds the run exactly.
            continue;
        }
        let (t0, t1) = if a > 0.0 {
            (l / a, h / a)
        } else {
            (h / a, l / a)
        };
        a_lo = a_lo.max(t0.floor() - 1.0);
        a_hi = a_hi.min(t1.ceil() + 1.0);
    }
    let (mut j0, mut j1) = (a_lo as isize, a_hi as isize);
    while j0 <= j1 && !inside(j0) {
        j0 += 1;
    }
    while j1 >= j0 && !inside(j1) {
        j1 -= 1;
    }
    (j0 <= j1).then_some((j0, j1))
}

wayfinder_ops::simd::multiversion!(
    /// One descriptor at `(x, y)` of `img`, orientation `ori` (degrees), scale `scl`.
    pub fn descriptor(img: &Plane, x: f32, y: f32, ori: f32, scl: f32, params: &SiftParams, scratch: &mut Scratch) -> Descriptor => descriptor_body
);

#[inline(always)]
fn descriptor_body(
    img: &Plane,
    x: f32,
    y: f32,
    ori: f32,
    scl: f32,
    params: &SiftParams,
    scratch: &mut Scratch,
) -> Descriptor {
    let d = params.n_hist;
    let n = params.n_ori;
    let (px, py) = (x.round() as isize, y.round() as isize);
    let (sin_t, cos_t) = (ori * std::f32::consts::PI / 180.0).sin_cos();
    let bins_per_deg = n as f32 / 360.0;
    let exp_scale = -1.0 / (d as f32 * d as f32 * 0.5);
    let hist_width = params.lambda_descr * scl;
    let diag = ((img.width * img.width + img.height * img.height) as f32).sqrt();
    let radius = ((hist_width * std::f32::consts::SQRT_2 * (d as f32 + 1.0) * 0.5).round())
        .min(diag) as isize;
    let (cos_t, sin_t) = (cos_t / hist_width, sin_t / hist_width);
    let (w, h) = (img.width as isize, img.height as isize);
    let half = d as f32 / 2.0 - 0.5;

    // Gather the samples inside the rotated window (gradients, bins, Gaussian exponents), row by
    // row over the run of columns inside it, in the order of a scan of the whole square.
    let cap = ((2 * radius + 1) * (2 * radius + 1)) as usize;
    scratch.samples.resize(5 * cap, 0.0);
    let (gx, rest) = scratch.samples.split_at_mut(cap);
    let (gy, rest) = rest.split_at_mut(cap);
    let (ex, rest) = rest.split_at_mut(cap);
    let (rb, cb) = rest.split_at_mut(cap);
    let mut len = 0;
    // Columns with 0 < c < w - 1.
    let cols = ((1 - px).max(-radius), (w - 2 - px).min(radius));
    for i in -radius..=radius {
        let r = py + i;
        if r <= 0 || r >= h - 1 {
            continue;
        }
        let Some((j0, j1)) = inside_run(i, cols, cos_t, sin_t, half, d as f32) else {
            continue;
        };
        let n = (j1 - j0 + 1) as usize;
        let c0 = (px + j0) as usize;
        let (up, mid, down) = (
            &img.row(r as usize - 1)[c0..c0 + n],
            &img.row(r as usize)[c0 - 1..c0 + n + 1],
            &img.row(r as usize + 1)[c0..c0 + n],
        );
        let fi = i as f32;
        let run = len..len + n;
        for (k, ((((gx, gy), ex), rb), cb)) in gx[run.clone()]
            .iter_mut()
            .zip(&mut gy[run.clone()])
            .zip(&mut ex[run.clone()])
            .zip(&mut rb[run.clone()])
            .zip(&mut cb[run])
            .enumerate()
        {
            let fj = (j0 as i32 + k as i32) as f32;
            let c_rot = fj * cos_t - fi * sin_t;
            let r_rot = fj * sin_t + fi * cos_t;
            *gx = mid[k + 2] - mid[k];
            *gy = up[k] - down[k];
            *ex = (c_rot * c_rot + r_rot * r_rot) * exp_scale;
            *rb = r_rot + half;
            *cb = c_rot + half;
        }
        len += n;
    }
    // Weights, magnitudes and orientation bins, vectorised: ex becomes the weighted magnitude and
    // gx the orientation bin.
    simd::weigh_gradients(
        &mut gx[..len],
        &gy[..len],
        &mut ex[..len],
        ori,
        bins_per_deg,
    );
    let (mag, ob, rb, cb) = (&ex[..len], &gx[..len], &rb[..len], &cb[..len]);

    let stride_o = n + 2;
    let stride_c = (d + 2) * stride_o;
    let hist = &mut scratch.hist;
    hist.clear();
    hist.resize((d + 2) * (d + 2) * (n + 2), 0.0);
    for k in 0..len {
        let (rbin, cbin, obin, mag) = (rb[k], cb[k], ob[k], mag[k]);
        let (r0, c0, o0) = (rbin.floor(), cbin.floor(), obin.floor());
        let (fr, fc, fo) = (rbin - r0, cbin - c0, obin - o0);
        let mut o0 = o0 as isize;
        if o0 < 0 {
            o0 += n as isize;
        }
        if o0 >= n as isize {
            o0 -= n as isize;
        }
        // Trilinear spreading over the 8 neighbouring bins.
        let v_r1 = mag * fr;
        let v_r0 = mag - v_r1;
        let v_rc11 = v_r1 * fc;
        let v_rc10 = v_r1 - v_rc11;
        let v_rc01 = v_r0 * fc;
        let v_rc00 = v_r0 - v_rc01;
        let v_rco111 = v_rc11 * fo;
        let v_rco110 = v_rc11 - v_rco111;
        let v_rco101 = v_rc10 * fo;
        let v_rco100 = v_rc10 - v_rco101;
        let v_rco011 = v_rc01 * fo;
        let v_rco010 = v_rc01 - v_rco011;
        let v_rco001 = v_rc00 * fo;
        let v_rco000 = v_rc00 - v_rco001;
        let idx = ((r0 as isize + 1) as usize * (d + 2) + (c0 as isize + 1) as usize) * stride_o
            + o0 as usize;
        hist[idx] += v_rco000;
        hist[idx + 1] += v_rco001;
        hist[idx + stride_o] += v_rco010;
        hist[idx + stride_o + 1] += v_rco011;
        hist[idx + stride_c] += v_rco100;
        hist[idx + stride_c + 1] += v_rco101;
        hist[idx + stride_c + stride_o] += v_rco110;
        hist[idx + stride_c + stride_o + 1] += v_rco111;
    }
    // Wrap the orientation bins and copy the inner cells out.
    let raw = &mut scratch.raw;
    raw.clear();
    raw.resize(d * d * n, 0.0);
    for i in 0..d {
        for j in 0..d {
            let idx = ((i + 1) * (d + 2) + (j + 1)) * stride_o;
            hist[idx] += hist[idx + n];
            hist[idx + 1] += hist[idx + n + 1];
            raw[(i * d + j) * n..(i * d + j + 1) * n].copy_from_slice(&hist[idx..idx + n]);
        }
    }
    quantise(raw, params.descr_clip)
}

/// Normalise, clip at `clip` of the norm, renormalise to 512 and saturate to u8.
fn quantise(raw: &mut [f32], clip: f32) -> Descriptor {
    let norm: f32 = raw.iter().map(|v| v * v).sum::<f32>().sqrt();
    let thr = norm * clip;
    let mut norm2 = 0.0f32;
    for v in raw.iter_mut() {
        *v = v.min(thr);
        norm2 += *v * *v;
    }
    let factor = 512.0 / norm2.sqrt().max(f32::EPSILON);
    let mut out = [0u8; 128];
    for (o, v) in out.iter_mut().zip(raw.iter()) {
        *o = (v * factor).round_ties_even().clamp(0.0, 255.0) as u8;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_inside_the_window_is_what_a_scan_of_the_square_finds() {
        let (d, half) = (4.0f32, 1.5f32);
        let mut rows = 0;
        for deg in (0..360).step_by(7).chain([0, 90, 180, 270]) {
            for hist_width in [1.7f32, 3.9, 6.2] {
                let (s, c) = (deg as f32).to_radians().sin_cos();
                let (cos_t, sin_t) = (c / hist_width, s / hist_width);
                let radius = (hist_width * std::f32::consts::SQRT_2 * 2.5).round() as isize;
                for cols in [(-radius, radius), (-radius + 3, radius - 5), (2, 1)] {
                    for i in -radius..=radius {
                        let scan: Vec<isize> = (cols.0..=cols.1)
                            .filter(|&j| {
                                let c_rot = j as f32 * cos_t - i as f32 * sin_t;
                                let r_rot = j as f32 * sin_t + i as f32 * cos_t;
                                let (rb, cb) = (r_rot + half, c_rot + half);
                                rb > -1.0 && rb < d && cb > -1.0 && cb < d
                            })
                            .collect();
                        let run = inside_run(i, cols, cos_t, sin_t, half, d);
                        let want = (!scan.is_empty()).then(|| (scan[0], *scan.last().unwrap()));
                        assert_eq!(run, want, "{deg} deg, width {hist_width}, row {i}");
                        if let Some((a, b)) = run {
                            assert_eq!((b - a + 1) as usize, scan.len(), "one run");
                            rows += 1;
                        }
                    }
                }
            }
        }
        assert!(rows > 1000);
    }
}

//! The SIFT descriptor: a 4x4 grid of 8-bin gradient-orientation histograms over a window rotated
//! to the keypoint's orientation, each sample spread by trilinear interpolation, weighted by a
//! Gaussian of half the window, normalised, clipped at 0.2, renormalised and quantised to u8 as
//! OpenCV does (`calcSIFTDescriptor`, scale factor 512).

use rayon::prelude::*;

use super::{Descriptor, Keypoint, Plane, ScaleSpace, SiftParams, simd};

/// Descriptors of `keypoints` (in input pixels, OpenCV's packed octaves) from the scale space.
pub fn describe(
    space: &ScaleSpace,
    keypoints: &[Keypoint],
    params: &SiftParams,
) -> Vec<Descriptor> {
    keypoints
        .par_iter()
        .map(|kp| {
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
            )
        })
        .collect()
}

super::simd::multiversion!(
    /// One descriptor at `(x, y)` of `img`, orientation `ori` (degrees), scale `scl`.
    pub fn descriptor(img: &Plane, x: f32, y: f32, ori: f32, scl: f32, params: &SiftParams) -> Descriptor => descriptor_body
);

#[inline(always)]
fn descriptor_body(
    img: &Plane,
    x: f32,
    y: f32,
    ori: f32,
    scl: f32,
    params: &SiftParams,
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

    // Gather the samples inside the rotated window (gradients, bins, Gaussian exponents).
    let cap = ((2 * radius + 1) * (2 * radius + 1)) as usize;
    let mut buf = vec![0.0f32; 5 * cap];
    let (gx, rest) = buf.split_at_mut(cap);
    let (gy, rest) = rest.split_at_mut(cap);
    let (ex, rest) = rest.split_at_mut(cap);
    let (rb, cb) = rest.split_at_mut(cap);
    let mut len = 0;
    for i in -radius..=radius {
        let r = py + i;
        if r <= 0 || r >= h - 1 {
            continue;
        }
        let (up, mid, down) = (
            img.row(r as usize - 1),
            img.row(r as usize),
            img.row(r as usize + 1),
        );
        for j in -radius..=radius {
            let c = px + j;
            if c <= 0 || c >= w - 1 {
                continue;
            }
            let c_rot = j as f32 * cos_t - i as f32 * sin_t;
            let r_rot = j as f32 * sin_t + i as f32 * cos_t;
            let rbin = r_rot + half;
            let cbin = c_rot + half;
            if rbin <= -1.0 || rbin >= d as f32 || cbin <= -1.0 || cbin >= d as f32 {
                continue;
            }
            let cu = c as usize;
            gx[len] = mid[cu + 1] - mid[cu - 1];
            gy[len] = up[cu] - down[cu];
            ex[len] = (c_rot * c_rot + r_rot * r_rot) * exp_scale;
            rb[len] = rbin;
            cb[len] = cbin;
            len += 1;
        }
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
    let mut hist = vec![0.0f32; (d + 2) * (d + 2) * (n + 2)];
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
    let mut raw = vec![0.0f32; d * d * n];
    for i in 0..d {
        for j in 0..d {
            let idx = ((i + 1) * (d + 2) + (j + 1)) * stride_o;
            hist[idx] += hist[idx + n];
            hist[idx + 1] += hist[idx + n + 1];
            raw[(i * d + j) * n..(i * d + j + 1) * n].copy_from_slice(&hist[idx..idx + n]);
        }
    }
    quantise(&mut raw, params.descr_clip)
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

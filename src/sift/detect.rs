//! Keypoint detection: 3x3x3 extrema of the difference of Gaussians, sub-pixel and sub-scale
//! refinement by the quadratic (Taylor) fit, the contrast and edge tests, and the orientation
//! histogram with every peak above `t_ori` of the highest (after OpenCV's `findScaleSpaceExtrema`,
//! `adjustLocalExtrema` and `calcOrientationHist`).

use rayon::prelude::*;

use super::{Keypoint, Plane, ScaleSpace, SiftParams};
use wayfinder_ops::simd;

/// A discrete extremum: octave, layer (1..=n_spo), row and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Candidate {
    pub octave: usize,
    pub layer: usize,
    pub row: usize,
    pub col: usize,
}

/// A refined extremum, its continuous position in its octave and its packed OpenCV fields.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    pub octave: usize,
    pub layer: usize,
    pub row: usize,
    pub col: usize,
    pub keypoint: Keypoint,
}

/// The DoG value threshold for candidates: `floor(0.5 c_dog / n_spo * 255)`.
fn prefilter_threshold(params: &SiftParams) -> f32 {
    (0.5 * params.c_dog / params.n_spo as f32 * 255.0).floor()
}

/// Every pixel of layers 1..=n_spo that is at least as large (or small) as its 26 neighbours and
/// beyond the prefilter threshold, in (octave, layer, row, column) order.
///
/// "At least as large as all 26 neighbours" is "equal to the maximum of the 3x3x3 cube around it",
/// and that maximum is the largest of three 3x3 maxima. Row by row, the 3x3 maxima and minima of
/// every DoG layer are computed into small row buffers (a vertical then a horizontal 3-tap pass,
/// in cache) and the centre layers' pixels compared with them: a few vector operations per pixel
/// instead of 26 comparisons, and no image-sized buffers. Rows are shared among threads.
pub fn extrema(space: &ScaleSpace, params: &SiftParams) -> Vec<Candidate> {
    let threshold = prefilter_threshold(params);
    let b = params.border;
    let n_spo = params.n_spo;
    let mut out: Vec<Candidate> = Vec::new();
    for (o, dogs) in space.dog.iter().enumerate() {
        let (w, h) = (dogs[0].width, dogs[0].height);
        if w <= 2 * b || h <= 2 * b {
            continue;
        }
        let rows_per_task = ((h - 2 * b) / (4 * rayon::current_num_threads())).max(8);
        let starts: Vec<usize> = (b..h - b).step_by(rows_per_task).collect();
        let found: Vec<Vec<Candidate>> = starts
            .par_iter()
            .map(|&r0| {
                let r1 = (r0 + rows_per_task).min(h - b);
                let mut rows = CubeRows::new(dogs.len(), w);
                let mut flags = vec![0u8; w];
                let mut found = Vec::new();
                for r in r0..r1 {
                    for (l, dog) in dogs.iter().enumerate() {
                        rows.compute(l, dog, r);
                    }
                    for (layer, dog) in dogs.iter().enumerate().take(n_spo + 1).skip(1) {
                        flag_row(dog, &rows, layer, r, threshold, &mut flags);
                        for (c, &f) in flags.iter().enumerate().take(w - b).skip(b) {
                            if f != 0 {
                                found.push(Candidate {
                                    octave: o,
                                    layer,
                                    row: r,
                                    col: c,
                                });
                            }
                        }
                    }
                }
                found
            })
            .collect();
        let start = out.len();
        out.extend(found.into_iter().flatten());
        out[start..].sort_unstable_by_key(|c| (c.layer, c.row, c.col));
    }
    out
}

/// One row of the 3x3 maxima and minima of every DoG layer of an octave.
struct CubeRows {
    width: usize,
    /// Layer `l`'s maxima at `[2 l w..(2 l + 1) w]`, its minima right after.
    data: Vec<f32>,
    /// The vertical 3-maxima and minima of the row being computed.
    vertical: Vec<f32>,
}

impl CubeRows {
    fn new(layers: usize, width: usize) -> Self {
        Self {
            width,
            data: vec![0.0; 2 * layers * width],
            vertical: vec![0.0; 2 * width],
        }
    }

    /// Computes layer `l`'s row `r` of 3x3 maxima and minima from its DoG plane.
    fn compute(&mut self, l: usize, dog: &Plane, r: usize) {
        let w = self.width;
        let (mx, mn) = self.data[2 * l * w..(2 * l + 2) * w].split_at_mut(w);
        let (vx, vn) = self.vertical.split_at_mut(w);
        max_min_row(dog, r, vx, vn, mx, mn);
    }

    fn max(&self, l: usize) -> &[f32] {
        &self.data[2 * l * self.width..(2 * l + 1) * self.width]
    }

    fn min(&self, l: usize) -> &[f32] {
        &self.data[(2 * l + 1) * self.width..(2 * l + 2) * self.width]
    }
}

wayfinder_ops::simd::multiversion!(
    /// The 3x3 maximum and minimum around every interior pixel of row `r` (0 < r < height - 1) into
    /// `mx` and `mn` (their first and last entries are left alone), through the vertical 3-maxima
    /// and minima in `vx` and `vn`.
    fn max_min_row(p: &Plane, r: usize, vx: &mut [f32], vn: &mut [f32], mx: &mut [f32], mn: &mut [f32]) => max_min_row_body
);

#[inline(always)]
fn max_min_row_body(
    p: &Plane,
    r: usize,
    vx: &mut [f32],
    vn: &mut [f32],
    mx: &mut [f32],
    mn: &mut [f32],
) {
    let w = p.width;
    let (a, m, c) = (p.row(r - 1), p.row(r), p.row(r + 1));
    for ((((x, n), &a), &m), &c) in vx.iter_mut().zip(vn.iter_mut()).zip(a).zip(m).zip(c) {
        *x = a.max(m).max(c);
        *n = a.min(m).min(c);
    }
    let inner = 1..w - 1;
    for (((o, &a), &m), &c) in mx[inner.clone()]
        .iter_mut()
        .zip(&vx[..w - 2])
        .zip(&vx[1..w - 1])
        .zip(&vx[2..])
    {
        *o = a.max(m).max(c);
    }
    for (((o, &a), &m), &c) in mn[inner]
        .iter_mut()
        .zip(&vn[..w - 2])
        .zip(&vn[1..w - 1])
        .zip(&vn[2..])
    {
        *o = a.min(m).min(c);
    }
}

wayfinder_ops::simd::multiversion!(
    /// Flags (`flags[c] != 0`) the pixels of row `r` of `cur` (DoG layer `layer`) beyond
    /// `threshold` that equal the maximum (or minimum) of their 3x3x3 cube.
    fn flag_row(cur: &Plane, rows: &CubeRows, layer: usize, r: usize, threshold: f32, flags: &mut [u8]) => flag_row_body
);

#[inline(always)]
fn flag_row_body(
    cur: &Plane,
    rows: &CubeRows,
    layer: usize,
    r: usize,
    threshold: f32,
    flags: &mut [u8],
) {
    let v = cur.row(r);
    let (x0, x1, x2) = (rows.max(layer - 1), rows.max(layer), rows.max(layer + 1));
    let (n0, n1, n2) = (rows.min(layer - 1), rows.min(layer), rows.min(layer + 1));
    for (c, f) in flags.iter_mut().enumerate().take(v.len()) {
        let mx = x0[c].max(x1[c]).max(x2[c]);
        let mn = n0[c].min(n1[c]).min(n2[c]);
        let is_max = v[c] > threshold && v[c] >= mx;
        let is_min = v[c] < -threshold && v[c] <= mn;
        *f = (is_max | is_min) as u8;
    }
}

/// Solves the 3x3 system `h x = b` by Gaussian elimination with partial pivoting; `None` if singular.
fn solve3(h: [[f32; 3]; 3], b: [f32; 3]) -> Option<[f32; 3]> {
    let mut m = [[0.0f64; 4]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = h[i][j] as f64;
        }
        m[i][3] = b[i] as f64;
    }
    for col in 0..3 {
        let pivot = (col..3).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        if m[pivot][col].abs() < 1e-12 {
            return None;
        }
        m.swap(col, pivot);
        for row in col + 1..3 {
            let f = m[row][col] / m[col][col];
            let pivot_row = m[col];
            for (k, v) in m[row].iter_mut().enumerate().skip(col) {
                *v -= f * pivot_row[k];
            }
        }
    }
    let mut x = [0.0f64; 3];
    for i in (0..3).rev() {
        let mut s = m[i][3];
        for k in i + 1..3 {
            s -= m[i][k] * x[k];
        }
        x[i] = s / m[i][i];
    }
    Some([x[0] as f32, x[1] as f32, x[2] as f32])
}

/// The gradient `(dx, dy, ds)` and Hessian of the DoG at `(r, c)` of `layer`, by central differences
/// on values scaled to `[0, 1]` (OpenCV's `adjustLocalExtrema`).
fn derivatives(dogs: &[Plane], layer: usize, r: isize, c: isize) -> ([f32; 3], [[f32; 3]; 3]) {
    let img_scale = 1.0 / 255.0;
    let (deriv, second, cross) = (img_scale * 0.5, img_scale, img_scale * 0.25);
    let (img, prev, next) = (&dogs[layer], &dogs[layer - 1], &dogs[layer + 1]);
    let w = img.width as isize;
    let at = |p: &Plane, r: isize, c: isize| p.data[(r * w + c) as usize];
    let d = [
        (at(img, r, c + 1) - at(img, r, c - 1)) * deriv,
        (at(img, r + 1, c) - at(img, r - 1, c)) * deriv,
        (at(next, r, c) - at(prev, r, c)) * deriv,
    ];
    let v2 = at(img, r, c) * 2.0;
    let dxx = (at(img, r, c + 1) + at(img, r, c - 1) - v2) * second;
    let dyy = (at(img, r + 1, c) + at(img, r - 1, c) - v2) * second;
    let dss = (at(next, r, c) + at(prev, r, c) - v2) * second;
    let dxy = (at(img, r + 1, c + 1) - at(img, r + 1, c - 1) - at(img, r - 1, c + 1)
        + at(img, r - 1, c - 1))
        * cross;
    let dxs =
        (at(next, r, c + 1) - at(next, r, c - 1) - at(prev, r, c + 1) + at(prev, r, c - 1)) * cross;
    let dys =
        (at(next, r + 1, c) - at(next, r - 1, c) - at(prev, r + 1, c) + at(prev, r - 1, c)) * cross;
    (d, [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]])
}

/// Refines each candidate by the quadratic fit (up to `max_interp_steps` moves), then applies the
/// contrast test (`|D(x)| n_spo >= c_dog`) and the edge test (`tr^2 r < (r + 1)^2 det`).
pub fn refine(space: &ScaleSpace, candidates: &[Candidate], params: &SiftParams) -> Vec<Refined> {
    candidates
        .par_iter()
        .filter_map(|c| refine_one(space, *c, params))
        .collect()
}

fn refine_one(space: &ScaleSpace, cand: Candidate, params: &SiftParams) -> Option<Refined> {
    let img_scale = 1.0 / 255.0;
    let dogs = &space.dog[cand.octave];
    let (w, h) = (dogs[0].width as isize, dogs[0].height as isize);
    let b = params.border as isize;
    let (mut r, mut c, mut layer) = (cand.row as isize, cand.col as isize, cand.layer as isize);
    let (mut xr, mut xc, mut xi) = (0.0f32, 0.0f32, 0.0f32);
    let mut converged = false;
    for _ in 0..params.max_interp_steps {
        let (d, hm) = derivatives(dogs, layer as usize, r, c);
        let x = solve3(hm, d)?;
        xi = -x[2];
        xr = -x[1];
        xc = -x[0];
        if xi.abs() < 0.5 && xr.abs() < 0.5 && xc.abs() < 0.5 {
            converged = true;
            break;
        }
        let big = (i32::MAX / 3) as f32;
        if xi.abs() > big || xr.abs() > big || xc.abs() > big {
            return None;
        }
        c += xc.round() as isize;
        r += xr.round() as isize;
        layer += xi.round() as isize;
        if layer < 1 || layer > params.n_spo as isize || c < b || c >= w - b || r < b || r >= h - b
        {
            return None;
        }
    }
    if !converged {
        return None;
    }
    let (d, hm) = derivatives(dogs, layer as usize, r, c);
    let t = d[0] * xc + d[1] * xr + d[2] * xi;
    let value = dogs[layer as usize].data[(r * w + c) as usize];
    let contrast = value * img_scale + t * 0.5;
    if contrast.abs() * (params.n_spo as f32) < params.c_dog {
        return None;
    }
    // Edge test on the 2x2 spatial Hessian.
    let (dxx, dyy, dxy) = (hm[0][0], hm[1][1], hm[0][1]);
    let tr = dxx + dyy;
    let det = dxx * dyy - dxy * dxy;
    let e = params.c_edge;
    if det <= 0.0 || tr * tr * e >= (e + 1.0) * (e + 1.0) * det {
        return None;
    }
    let octave_scale = (1u32 << cand.octave) as f32;
    // Positions and sizes in the first octave's pixels (converted to input pixels in `orientations`).
    let packed =
        cand.octave as i32 + ((layer as i32) << 8) + ((((xi + 0.5) * 255.0).round() as i32) << 16);
    let keypoint = Keypoint {
        x: (c as f32 + xc) * octave_scale,
        y: (r as f32 + xr) * octave_scale,
        size: params.sigma_min
            * 2f32.powf((layer as f32 + xi) / params.n_spo as f32)
            * octave_scale
            * 2.0,
        angle: -1.0,
        response: contrast.abs(),
        octave: packed,
    };
    Some(Refined {
        octave: cand.octave,
        layer: layer as usize,
        row: r as usize,
        col: c as usize,
        keypoint,
    })
}

wayfinder_ops::simd::multiversion!(
    /// The smoothed `n`-bin gradient-orientation histogram of a disc around `(col, row)` of `img`.
    pub fn orientation_histogram(img: &Plane, col: usize, row: usize, radius: isize, sigma: f32, n: usize) -> Vec<f32> => orientation_histogram_body
);

#[inline(always)]
fn orientation_histogram_body(
    img: &Plane,
    col: usize,
    row: usize,
    radius: isize,
    sigma: f32,
    n: usize,
) -> Vec<f32> {
    let expf_scale = -1.0 / (2.0 * sigma * sigma);
    let (w, h) = (img.width as isize, img.height as isize);
    let cap = ((2 * radius + 1) * (2 * radius + 1)) as usize;
    let (mut gx, mut gy, mut ex) = (
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
    );
    for i in -radius..=radius {
        let y = row as isize + i;
        if y <= 0 || y >= h - 1 {
            continue;
        }
        let (up, mid, down) = (
            img.row(y as usize - 1),
            img.row(y as usize),
            img.row(y as usize + 1),
        );
        // The columns 0 < x < w - 1 of the window, as one run.
        let (j0, j1) = (
            (1 - col as isize).max(-radius),
            (w - 2 - col as isize).min(radius),
        );
        if j0 > j1 {
            continue;
        }
        let (x0, x1) = ((col as isize + j0) as usize, (col as isize + j1) as usize);
        gx.extend(
            mid[x0 + 1..=x1 + 1]
                .iter()
                .zip(&mid[x0 - 1..=x1 - 1])
                .map(|(a, b)| a - b),
        );
        gy.extend(up[x0..=x1].iter().zip(&down[x0..=x1]).map(|(a, b)| a - b));
        ex.extend((j0..=j1).map(|j| ((i * i + j * j) as f32) * expf_scale));
    }
    // ex becomes the weighted magnitude and gx the orientation in degrees.
    simd::weigh_gradients(&mut gx, &gy, &mut ex, 0.0, 1.0);
    let mut raw = vec![0.0f32; n];
    for (&wt, &o) in ex.iter().zip(&gx) {
        let mut bin = ((n as f32 / 360.0) * o).round_ties_even() as isize;
        if bin >= n as isize {
            bin -= n as isize;
        }
        if bin < 0 {
            bin += n as isize;
        }
        raw[bin as usize] += wt;
    }
    // Circular smoothing with the (1, 4, 6, 4, 1) / 16 kernel.
    (0..n)
        .map(|i| {
            let at = |k: isize| raw[(i as isize + k).rem_euclid(n as isize) as usize];
            (at(-2) + at(2)) * (1.0 / 16.0) + (at(-1) + at(1)) * (4.0 / 16.0) + at(0) * (6.0 / 16.0)
        })
        .collect()
}

/// Assigns orientations: one keypoint per histogram peak above `t_ori` of the highest, its angle
/// interpolated by a parabola; positions and sizes converted to input pixels.
pub fn orientations(space: &ScaleSpace, refined: &[Refined], params: &SiftParams) -> Vec<Keypoint> {
    let n = params.n_bins;
    let to_input = 2f32.powi(space.first_octave);
    refined
        .par_iter()
        .flat_map_iter(|r| {
            let kp = r.keypoint;
            let octave_scale = (1u32 << r.octave) as f32;
            let scl_octv = kp.size * 0.5 / octave_scale;
            let img = &space.gauss[r.octave][r.layer];
            let radius = (3.0 * params.lambda_ori * scl_octv).round() as isize;
            let hist =
                orientation_histogram(img, r.col, r.row, radius, params.lambda_ori * scl_octv, n);
            let max = hist.iter().cloned().fold(0.0f32, f32::max);
            let threshold = max * params.t_ori;
            let mut out = Vec::new();
            for j in 0..n {
                let l = if j > 0 { j - 1 } else { n - 1 };
                let rr = if j < n - 1 { j + 1 } else { 0 };
                if hist[j] > hist[l] && hist[j] > hist[rr] && hist[j] >= threshold {
                    let mut bin = j as f32
                        + 0.5 * (hist[l] - hist[rr]) / (hist[l] - 2.0 * hist[j] + hist[rr]);
                    if bin < 0.0 {
                        bin += n as f32;
                    } else if bin >= n as f32 {
                        bin -= n as f32;
                    }
                    let mut angle = 360.0 - (360.0 / n as f32) * bin;
                    if (angle - 360.0).abs() < f32::EPSILON {
                        angle = 0.0;
                    }
                    let octave =
                        (kp.octave & !255) | ((r.octave as i32 + space.first_octave) & 255);
                    out.push(Keypoint {
                        x: kp.x * to_input,
                        y: kp.y * to_input,
                        size: kp.size * to_input,
                        angle,
                        octave,
                        ..kp
                    });
                }
            }
            out.into_iter()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrema_are_the_pixels_beyond_the_threshold_at_least_as_large_or_small_as_all_26() {
        // Two octaves of 5 DoG layers of pseudo-random values with plateaus (ties count).
        let params = SiftParams::default();
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) % 9) as f32 - 4.0
        };
        let dog: Vec<Vec<Plane>> = [(70usize, 45usize), (35, 22)]
            .iter()
            .map(|&(w, h)| {
                (0..params.n_spo + 2)
                    .map(|_| Plane {
                        width: w,
                        height: h,
                        data: (0..w * h).map(|_| next()).collect(),
                    })
                    .collect()
            })
            .collect();
        let space = ScaleSpace {
            gauss: Vec::new(),
            dog,
            first_octave: -1,
        };
        let threshold = prefilter_threshold(&params);
        let b = params.border;
        let mut want = Vec::new();
        for (o, dogs) in space.dog.iter().enumerate() {
            let (w, h) = (dogs[0].width, dogs[0].height);
            for layer in 1..=params.n_spo {
                for row in b..h - b {
                    for col in b..w - b {
                        let v = dogs[layer].at(col, row);
                        let cube = (layer - 1..=layer + 1).flat_map(|l| {
                            (row - 1..=row + 1)
                                .flat_map(move |r| (col - 1..=col + 1).map(move |c| (l, r, c)))
                        });
                        let (mut ge, mut le) = (true, true);
                        for (l, r, c) in cube {
                            let n = dogs[l].at(c, r);
                            ge &= v >= n;
                            le &= v <= n;
                        }
                        if (v > threshold && ge) || (v < -threshold && le) {
                            want.push(Candidate {
                                octave: o,
                                layer,
                                row,
                                col,
                            });
                        }
                    }
                }
            }
        }
        assert!(want.len() > 20, "{} extrema", want.len());
        assert_eq!(extrema(&space, &params), want);
    }
}

//! 3 x 3, stride-1 convolutions by Winograd's minimal filtering F(m x m, 3 x 3) (Lavin and Gray,
//! "Fast Algorithms for Convolutional Neural Networks", 2016), for inference on the host.
//!
//! Every `m x m` block of output is `A^T [(G g G^T) * (B^T d B)] A` for the `(m + 2) x (m + 2)`
//! input patch `d` under it and the 3 x 3 kernel `g`: the sum over input channels of the
//! element-wise products is `(m + 2)^2` matrix products (one per element of the transformed tile)
//! of the transformed weights `[o, c]` by the transformed patches `[c, tiles]`. [`F2`] (m = 2: 16
//! products for 4 outputs, 2.25 times fewer multiplications than the direct convolution's
//! product) only adds and halves, so it stays within a few float32 roundings of the direct sum;
//! [`F4`] (m = 4: 36 products for 16 outputs, 4 times fewer) multiplies by up to 8 and divides by
//! 24, and its sums are some ten times further off (over 256 channels: 7e-6 of the largest output
//! against F2's 6e-7; the demo detector's box and mask AP on its 632 test views are the same to
//! the three decimals printed). These
//! convolutions are most of Mask R-CNN's arithmetic (ResNet's middle convolutions, the FPN
//! outputs, the RPN head, the mask head's four layers).

use rayon::prelude::*;

use crate::matmul::{Mat, matmul_to_ptr};

/// One minimal filtering algorithm F(M x M, 3 x 3): `M x M` outputs from an `R x R` patch
/// (`R = M + 2`) through `R * R` element-wise products.
pub trait Variant {
    /// The outputs per tile side.
    const M: usize;
    /// The patch side.
    const R: usize = Self::M + 2;
    /// `R * R` values, row-major (patches, their transforms and the products).
    type Tile: Copy + AsRef<[f32]> + AsMut<[f32]>;
    /// `M * M` outputs, row-major.
    type Block: AsRef<[f32]>;
    const ZERO: Self::Tile;
    /// `G g G^T` of a 3 x 3 kernel (row-major).
    fn weights(g: &[f32]) -> Self::Tile;
    /// `B^T d B` of a patch.
    fn patch(d: &Self::Tile) -> Self::Tile;
    /// `A^T m A` of the products.
    fn output(m: &Self::Tile) -> Self::Block;
}

/// F(2 x 2, 3 x 3).
pub struct F2;

/// F(4 x 4, 3 x 3) with the points 0, 1, -1, 2, -2 and infinity.
pub struct F4;

/// `G g G^T` of the 3 x 3 kernel `g` (row-major) for the `S`-row `G` applied by `f` to one
/// column or row: columns first, then rows; `SS = S * S` values, row-major.
#[inline(always)]
fn kernel_transform<const S: usize, const SS: usize>(
    g: &[f32],
    f: impl Fn([f32; 3]) -> [f32; S],
) -> [f32; SS] {
    let mut t = [[0f32; 3]; S];
    for j in 0..3 {
        let col = f([g[j], g[3 + j], g[6 + j]]);
        for a in 0..S {
            t[a][j] = col[a];
        }
    }
    let mut out = [0f32; SS];
    for (a, row) in t.iter().enumerate() {
        out[a * S..(a + 1) * S].copy_from_slice(&f(*row));
    }
    out
}

/// G of F2, on one column or row of a kernel.
#[inline(always)]
fn g2([g0, g1, g2]: [f32; 3]) -> [f32; 4] {
    [g0, 0.5 * (g0 + g1 + g2), 0.5 * (g0 - g1 + g2), g2]
}

/// G of F4.
#[inline(always)]
fn g4([g0, g1, g2]: [f32; 3]) -> [f32; 6] {
    [
        g0 / 4.0,
        -(g0 + g1 + g2) / 6.0,
        -(g0 - g1 + g2) / 6.0,
        g0 / 24.0 + g1 / 12.0 + g2 / 6.0,
        g0 / 24.0 - g1 / 12.0 + g2 / 6.0,
        g2,
    ]
}

impl Variant for F2 {
    const M: usize = 2;
    type Tile = [f32; 16];
    type Block = [f32; 4];
    const ZERO: [f32; 16] = [0.0; 16];

    fn weights(g: &[f32]) -> [f32; 16] {
        kernel_transform::<4, 16>(g, g2)
    }

    // The patch and output transforms are written out: as closures applied to columns and rows
    // (as `kernel_transform` does) they measured 10-15% slower end to end.
    #[inline(always)]
    fn patch(d: &[f32; 16]) -> [f32; 16] {
        let mut t = [[0f32; 4]; 4];
        for j in 0..4 {
            let (d0, d1, d2, d3) = (d[j], d[4 + j], d[8 + j], d[12 + j]);
            t[0][j] = d0 - d2;
            t[1][j] = d1 + d2;
            t[2][j] = d2 - d1;
            t[3][j] = d1 - d3;
        }
        let mut v = [0f32; 16];
        for (a, r) in t.iter().enumerate() {
            v[a * 4] = r[0] - r[2];
            v[a * 4 + 1] = r[1] + r[2];
            v[a * 4 + 2] = r[2] - r[1];
            v[a * 4 + 3] = r[1] - r[3];
        }
        v
    }

    #[inline(always)]
    fn output(m: &[f32; 16]) -> [f32; 4] {
        let mut s = [[0f32; 4]; 2];
        for j in 0..4 {
            s[0][j] = m[j] + m[4 + j] + m[8 + j];
            s[1][j] = m[4 + j] - m[8 + j] - m[12 + j];
        }
        [
            s[0][0] + s[0][1] + s[0][2],
            s[0][1] - s[0][2] - s[0][3],
            s[1][0] + s[1][1] + s[1][2],
            s[1][1] - s[1][2] - s[1][3],
        ]
    }
}

impl Variant for F4 {
    const M: usize = 4;
    type Tile = [f32; 36];
    type Block = [f32; 16];
    const ZERO: [f32; 36] = [0.0; 36];

    fn weights(g: &[f32]) -> [f32; 36] {
        kernel_transform::<6, 36>(g, g4)
    }

    #[inline(always)]
    fn patch(d: &[f32; 36]) -> [f32; 36] {
        let mut t = [[0f32; 6]; 6];
        for j in 0..6 {
            let [d0, d1, d2, d3, d4, d5] = std::array::from_fn(|i| d[i * 6 + j]);
            t[0][j] = 4.0 * d0 - 5.0 * d2 + d4;
            t[1][j] = -4.0 * (d1 + d2) + d3 + d4;
            t[2][j] = 4.0 * (d1 - d2) - d3 + d4;
            t[3][j] = 2.0 * (d3 - d1) - d2 + d4;
            t[4][j] = 2.0 * (d1 - d3) - d2 + d4;
            t[5][j] = 4.0 * d1 - 5.0 * d3 + d5;
        }
        let mut v = [0f32; 36];
        for (a, &[d0, d1, d2, d3, d4, d5]) in t.iter().enumerate() {
            v[a * 6] = 4.0 * d0 - 5.0 * d2 + d4;
            v[a * 6 + 1] = -4.0 * (d1 + d2) + d3 + d4;
            v[a * 6 + 2] = 4.0 * (d1 - d2) - d3 + d4;
            v[a * 6 + 3] = 2.0 * (d3 - d1) - d2 + d4;
            v[a * 6 + 4] = 2.0 * (d1 - d3) - d2 + d4;
            v[a * 6 + 5] = 4.0 * d1 - 5.0 * d3 + d5;
        }
        v
    }

    #[inline(always)]
    fn output(m: &[f32; 36]) -> [f32; 16] {
        let mut t = [[0f32; 6]; 4];
        for j in 0..6 {
            let [m0, m1, m2, m3, m4, m5] = std::array::from_fn(|i| m[i * 6 + j]);
            let (s12, d12, s34, d34) = (m1 + m2, m1 - m2, m3 + m4, m3 - m4);
            t[0][j] = m0 + s12 + s34;
            t[1][j] = d12 + 2.0 * d34;
            t[2][j] = s12 + 4.0 * s34;
            t[3][j] = d12 + 8.0 * d34 + m5;
        }
        let mut y = [0f32; 16];
        for (a, &[m0, m1, m2, m3, m4, m5]) in t.iter().enumerate() {
            let (s12, d12, s34, d34) = (m1 + m2, m1 - m2, m3 + m4, m3 - m4);
            y[a * 4] = m0 + s12 + s34;
            y[a * 4 + 1] = d12 + 2.0 * d34;
            y[a * 4 + 2] = s12 + 4.0 * s34;
            y[a * 4 + 3] = d12 + 8.0 * d34 + m5;
        }
        y
    }
}

/// Output tiles per pass: the transformed patches of a pass (`c * t * tiles` floats for a tile
/// of `t` elements) are about 8 MiB, and so are the products.
fn tiles_per_pass(t: usize, c: usize, o: usize) -> usize {
    ((1usize << 21) / (t * c.max(o).max(1)))
        .clamp(64, 2048)
        .div_ceil(32)
        * 32
}

/// Which Winograd variant, if any, is the faster way for `n` images of `c` channels and
/// `ho x wo` outputs. Each needs at least 256 tiles, or its products are too thin and the
/// weights' transform dominates. With AVX-512 products, [`F2`] for many small images only (the
/// mask head's RoIs, where the direct path's im2col copies short rows and its product has to be
/// reordered image by image; on large maps the direct path measured as fast or faster). With
/// AVX2 (half the multiplications a cycle), [`F4`] wherever it has the tiles, else [`F2`] for
/// small images or from 256 channels (the per-shape measurements behind the rule are in
/// docs/RESULTS.md, 2026-12-17). The ways round differently,
/// so an RoI's mask logits can differ in the last bits with the number of detections beside it.
pub fn plan(n: usize, c: usize, ho: usize, wo: usize) -> Option<Plan> {
    let tiles = |m: usize| n * ho.div_ceil(m) * wo.div_ceil(m);
    let small = ho * wo <= 1024;
    if wide_products() {
        return (small && tiles(2) >= 256).then_some(Plan::F2);
    }
    if tiles(4) >= 256 {
        Some(Plan::F4)
    } else {
        (tiles(2) >= 256 && (small || c >= 256)).then_some(Plan::F2)
    }
}

/// A Winograd variant (see [`plan`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plan {
    F2,
    F4,
}

/// Whether this CPU's products run on 16-lane vectors (AVX-512).
fn wide_products() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `G g G^T` of each `[o, c]` kernel of `w` (`[o, c, 3, 3]`), as `[o, t, c]` for tiles of `t`
/// elements: element `k` of the transform of kernel (oc, ci) at `(oc * t + k) * c + ci`.
fn transform_weights<V: Variant>(w: &[f32], o: usize, c: usize) -> Vec<f32> {
    let t = V::R * V::R;
    let mut u = vec![0f32; o * t * c];
    u.par_chunks_mut(t * c)
        .zip(w.par_chunks(9 * c))
        .for_each(|(u, w)| {
            for (ci, g) in w.chunks_exact(9).enumerate() {
                for (k, &v) in V::weights(g).as_ref().iter().enumerate() {
                    u[k * c + ci] = v;
                }
            }
        });
    u
}

/// A pointer that threads write through at disjoint places.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: every use writes a part of the buffer no other thread touches (see the call sites).
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// The pointer (a method, so that closures capture the whole `Send` wrapper).
    #[inline(always)]
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// The convolution of `x` (`[n, c, h, w]`, row-major) with `w` (`[o, c, 3, 3]`), stride 1,
/// padding `[top, left, bottom, right]`, plus `bias`: `[n, o, ho, wo]`, row-major, by `plan`.
pub fn conv3x3(
    plan: Plan,
    x: &[f32],
    dims: [usize; 4],
    weight: &[f32],
    o: usize,
    bias: Option<&[f32]>,
    pad: [usize; 4],
) -> Vec<f32> {
    let u = transform(plan, weight, o, dims[1]);
    conv3x3_transformed(plan, x, dims, &u, o, bias, pad)
}

/// The weights `[o, c, 3, 3]` transformed for `plan` (what [`conv3x3_transformed`] takes), to be
/// kept where the same weights serve many convolutions (inference).
pub fn transform(plan: Plan, weight: &[f32], o: usize, c: usize) -> Vec<f32> {
    assert_eq!(
        weight.len(),
        o * c * 9,
        "winograd: weights of {o} x {c} x 3 x 3"
    );
    match plan {
        Plan::F2 => transform_weights::<F2>(weight, o, c),
        Plan::F4 => transform_weights::<F4>(weight, o, c),
    }
}

/// [`conv3x3`] with the weights already transformed for `plan` ([`transform`]).
pub fn conv3x3_transformed(
    plan: Plan,
    x: &[f32],
    dims: [usize; 4],
    u: &[f32],
    o: usize,
    bias: Option<&[f32]>,
    pad: [usize; 4],
) -> Vec<f32> {
    match plan {
        Plan::F2 => conv3x3_by::<F2>(x, dims, u, o, bias, pad),
        Plan::F4 => conv3x3_by::<F4>(x, dims, u, o, bias, pad),
    }
}

/// [`conv3x3_transformed`] by the variant `V`, `u` being [`transform_weights`] for `V`.
fn conv3x3_by<V: Variant>(
    x: &[f32],
    [n, c, h, w]: [usize; 4],
    u: &[f32],
    o: usize,
    bias: Option<&[f32]>,
    [top, left, bottom, right]: [usize; 4],
) -> Vec<f32> {
    assert_eq!(x.len(), n * c * h * w);
    assert_eq!(
        u.len(),
        o * c * V::R * V::R,
        "winograd: transformed weights"
    );
    let (ho, wo) = (
        (h + top + bottom).saturating_sub(2),
        (w + left + right).saturating_sub(2),
    );
    let mut out = vec![0f32; n * o * ho * wo];
    if out.is_empty() || c == 0 {
        if let Some(bias) = bias {
            out.chunks_mut((ho * wo).max(1))
                .enumerate()
                .for_each(|(p, plane)| plane.fill(bias[p % o]));
        }
        return out;
    }
    let (m_side, r_side, t) = (V::M, V::R, V::R * V::R);
    let (th, tw) = (ho.div_ceil(m_side), wo.div_ceil(m_side));
    let per_image = th * tw;
    let total = n * per_image;
    let tn = tiles_per_pass(t, c, o).min(total);
    // Transformed patches [c, t, tn] and products [o, t, tn] of one pass.
    let mut v = vec![0f32; c * t * tn];
    let mut m = vec![0f32; o * t * tn];
    let out_ptr = Shared(out.as_mut_ptr());
    for t0 in (0..total).step_by(tn) {
        let tc = tn.min(total - t0);
        v.par_chunks_mut(t * tn).enumerate().for_each(|(ci, rows)| {
            for tl in 0..tc {
                let tile_index = t0 + tl;
                let (b, r) = (tile_index / per_image, tile_index % per_image);
                let (y0, x0) = (
                    (m_side * (r / tw)) as isize - top as isize,
                    (m_side * (r % tw)) as isize - left as isize,
                );
                let plane = &x[(b * c + ci) * h * w..][..h * w];
                let mut d = V::ZERO;
                let dm = d.as_mut();
                if y0 >= 0 && x0 >= 0 && y0 as usize + r_side <= h && x0 as usize + r_side <= w {
                    for i in 0..r_side {
                        let s = (y0 as usize + i) * w + x0 as usize;
                        dm[i * r_side..(i + 1) * r_side].copy_from_slice(&plane[s..s + r_side]);
                    }
                } else {
                    for i in 0..r_side {
                        let yy = y0 + i as isize;
                        if yy < 0 || yy >= h as isize {
                            continue;
                        }
                        for j in 0..r_side {
                            let xx = x0 + j as isize;
                            if xx >= 0 && xx < w as isize {
                                dm[i * r_side + j] = plane[yy as usize * w + xx as usize];
                            }
                        }
                    }
                }
                for (k, &value) in V::patch(&d).as_ref().iter().enumerate() {
                    rows[k * tn + tl] = value;
                }
            }
        });
        let m_ptr = Shared(m.as_mut_ptr());
        (0..t).into_par_iter().for_each(|k| {
            let lhs = Mat::rows(&u[k * c..], o, c, t * c);
            let rhs = Mat::rows(&v[k * tn..], c, tc, t * tn);
            // SAFETY: product k writes columns k * tn .. k * tn + tc of every row of `m` (rows
            // t * tn apart), which no other product touches.
            unsafe { matmul_to_ptr(m_ptr.get().add(k * tn), t * tn, lhs, rhs, false, false) }
        });
        m.par_chunks(t * tn).enumerate().for_each(|(oc, rows)| {
            let add = bias.map_or(0.0, |b| b[oc]);
            for tl in 0..tc {
                let tile_index = t0 + tl;
                let (b, r) = (tile_index / per_image, tile_index % per_image);
                let (y0, x0) = (m_side * (r / tw), m_side * (r % tw));
                let mut tile = V::ZERO;
                for (k, e) in tile.as_mut().iter_mut().enumerate() {
                    *e = rows[k * tn + tl];
                }
                let y = V::output(&tile);
                let y = y.as_ref();
                let base = (b * o + oc) * ho * wo;
                for i in 0..m_side.min(ho - y0) {
                    for j in 0..m_side.min(wo - x0) {
                        // SAFETY: plane (b, oc) belongs to this output channel's thread alone.
                        unsafe {
                            *out_ptr.get().add(base + (y0 + i) * wo + x0 + j) =
                                y[i * m_side + j] + add
                        };
                    }
                }
            }
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The direct correlation, in f64.
    fn direct(
        x: &[f32],
        [n, c, h, w]: [usize; 4],
        weight: &[f32],
        o: usize,
        [top, left, bottom, right]: [usize; 4],
    ) -> Vec<f64> {
        let (ho, wo) = (h + top + bottom - 2, w + left + right - 2);
        let mut out = vec![0f64; n * o * ho * wo];
        for b in 0..n {
            for oc in 0..o {
                for y in 0..ho {
                    for xx in 0..wo {
                        let mut s = 0f64;
                        for ci in 0..c {
                            for i in 0..3 {
                                for j in 0..3 {
                                    let (iy, ix) = (y + i, xx + j);
                                    if iy < top || ix < left || iy - top >= h || ix - left >= w {
                                        continue;
                                    }
                                    let xv = x[((b * c + ci) * h + iy - top) * w + ix - left];
                                    s += xv as f64 * weight[(oc * c + ci) * 9 + i * 3 + j] as f64;
                                }
                            }
                        }
                        out[((b * o + oc) * ho + y) * wo + xx] = s;
                    }
                }
            }
        }
        out
    }

    /// Small hand-checkable case: a 4 x 4 ramp and the kernel with a single 1 at (1, 2) shift the
    /// input; an all-ones kernel sums each 3 x 3 window.
    #[test]
    fn shifts_and_sums_a_ramp() {
        let x: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let mut shift = vec![0f32; 9];
        shift[5] = 1.0;
        // F2 exactly (it only adds and halves); F4 within its roundings of 1/6 and 1/24.
        for (plan, tol) in [(Plan::F2, 0.0), (Plan::F4, 1e-6)] {
            let conv = |x: &[f32], d, w: &[f32], o, b, p| conv3x3(plan, x, d, w, o, b, p);
            let close = |y: Vec<f32>, want: [f32; 4]| {
                for (a, b) in y.iter().zip(want) {
                    assert!((a - b).abs() <= tol * b.abs(), "{y:?} vs {want:?}");
                }
                assert_eq!(y.len(), 4);
            };
            close(
                conv(&x, [1, 1, 4, 4], &shift, 1, None, [0; 4]),
                [6.0, 7.0, 10.0, 11.0],
            );
            let y = conv(&x, [1, 1, 4, 4], &[1.0; 9], 1, Some(&[0.5]), [0; 4]);
            // Window sums of rows 0-2 / 1-3 and columns 0-2 / 1-3: 45, 54, 81, 90.
            close(y, [45.5, 54.5, 81.5, 90.5]);
        }
    }

    /// Equal to the direct sum for odd and even sizes, asymmetric padding, several images and
    /// passes that cross images.
    #[test]
    fn matches_the_direct_convolution() {
        let mut state = 12345u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        // (n, c, o, h, w, padding, bias)
        let cases = [
            (1, 3, 2, 5, 7, [1, 1, 1, 1], true),
            (2, 5, 4, 6, 6, [0, 0, 0, 0], true),
            (3, 2, 3, 7, 4, [2, 0, 1, 1], true),
            (1, 1, 1, 3, 3, [0; 4], true),
            // A single pixel, and patches wholly in the padding.
            (1, 2, 3, 1, 1, [1, 1, 1, 1], true),
            (2, 3, 2, 4, 5, [3, 3, 3, 3], true),
            // 3 images of 25 x 30 tiles: passes of 2048 tiles cross image boundaries.
            (3, 8, 6, 50, 60, [1, 1, 1, 1], true),
            (3, 8, 6, 50, 61, [1, 0, 1, 1], false),
            // As many channels as the detector's (errors grow with the sum's length).
            (1, 256, 4, 20, 20, [1, 1, 1, 1], false),
        ];
        for (n, c, o, h, w, pad, with_bias) in cases {
            let x: Vec<f32> = (0..n * c * h * w).map(|_| next()).collect();
            let wt: Vec<f32> = (0..o * c * 9).map(|_| next()).collect();
            let bias: Vec<f32> = (0..o)
                .map(|_| if with_bias { next() } else { 0.0 })
                .collect();
            let reference = direct(&x, [n, c, h, w], &wt, o, pad);
            let (ho, wo) = (h + pad[0] + pad[2] - 2, w + pad[1] + pad[3] - 2);
            let b = with_bias.then_some(&bias[..]);
            for (name, ours, tol) in [
                (
                    "F2",
                    conv3x3(Plan::F2, &x, [n, c, h, w], &wt, o, b, pad),
                    2e-6,
                ),
                (
                    "F4",
                    conv3x3(Plan::F4, &x, [n, c, h, w], &wt, o, b, pad),
                    2e-5,
                ),
            ] {
                assert_eq!(ours.len(), reference.len());
                // Errors in units of the largest output (at least 1).
                let scale = reference.iter().fold(1f64, |m, r| m.max(r.abs()));
                for (i, (a, r)) in ours.iter().zip(&reference).enumerate() {
                    let r = r + bias[i / (ho * wo) % o] as f64;
                    assert!(
                        (*a as f64 - r).abs() < tol * scale,
                        "{name} case {n} {c} {o} {h} {w}: {i}: {a} vs {r}"
                    );
                }
            }
        }
    }
}

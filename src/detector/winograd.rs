//! 3 x 3, stride-1 convolutions by Winograd's minimal filtering F(2 x 2, 3 x 3) (Lavin and Gray,
//! "Fast Algorithms for Convolutional Neural Networks", 2016), for inference on the host.
//!
//! Every 2 x 2 block of output is `A^T [(G g G^T) * (B^T d B)] A` for the 4 x 4 input patch `d`
//! under it and the 3 x 3 kernel `g`: the sum over input channels of the element-wise products is
//! 16 matrix products (one per element of the 4 x 4 transformed tile) of the transformed weights
//! `[o, c]` by the transformed patches `[c, tiles]`, 2.25 times fewer multiplications than the
//! direct convolution's product. These convolutions are most of Mask R-CNN's arithmetic (ResNet's
//! middle convolutions, the FPN outputs, the RPN head, the mask head's four layers). The transforms
//! only add and halve, so the result stays within a few float32 roundings of the direct one.

use rayon::prelude::*;

/// The 16 elements of a transformed tile.
const T: usize = 16;

/// Output tiles per pass: the transformed patches of a pass (`c * 16 * tiles` floats) are about
/// 8 MiB, and so are the products.
fn tiles_per_pass(c: usize, o: usize) -> usize {
    ((1usize << 17) / c.max(o).max(1))
        .clamp(64, 2048)
        .div_ceil(32)
        * 32
}

/// Whether [`conv3x3`] is the faster way for `n` images of `c` channels and `ho x wo` outputs (at
/// least 256 output tiles, or the weights' transform dominates). Always for many small images
/// (the mask head's RoIs), where the direct path's im2col copies short rows and its product has
/// to be reordered image by image. On the backbone's large maps it depends on the product's
/// speed against the transforms' memory passes, which cost the same per channel however many
/// there are: with AVX-512 products the direct path measured as fast or faster; with AVX2 (half
/// the multiplications a cycle) the 2.25 times fewer multiplications win from 256 channels on.
/// Measured on a 2-core AVX2 EPYC, 2 threads, ResNet-101 FPN at 480 x 640 (Winograd against
/// direct, ms): 256 channels at 120 x 160 (FPN output, RPN head) 177 / 293, at 60 x 80 47 / 71,
/// at 30 x 40 16.3 / 20.3, the mask head's 100 RoIs 186 / 325; 128 channels at 60 x 80 22.6 /
/// 21.8; 64 at 120 x 160 33.5 / 28.7. The two ways round differently, so an RoI's mask logits
/// can differ in the last bits with the number of detections beside it.
pub fn worth_it(n: usize, c: usize, ho: usize, wo: usize) -> bool {
    n * ho.div_ceil(2) * wo.div_ceil(2) >= 256
        && (ho * wo <= 1024 || (c >= 256 && !wide_products()))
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

/// `G g G^T` of each `[o, c]` kernel of `w` (`[o, c, 3, 3]`), as `[o, 16, c]`: element `k` of
/// the 4 x 4 transform of kernel (oc, ci) at `(oc * 16 + k) * c + ci`.
fn transform_weights(w: &[f32], o: usize, c: usize) -> Vec<f32> {
    let mut u = vec![0f32; o * T * c];
    u.par_chunks_mut(T * c)
        .zip(w.par_chunks(9 * c))
        .for_each(|(u, w)| {
            for (ci, g) in w.chunks_exact(9).enumerate() {
                // G g: rows g0, (g0 + g1 + g2) / 2, (g0 - g1 + g2) / 2, g2 (three columns each).
                let mut gg = [[0f32; 3]; 4];
                for j in 0..3 {
                    let (g0, g1, g2) = (g[j], g[3 + j], g[6 + j]);
                    gg[0][j] = g0;
                    gg[1][j] = 0.5 * (g0 + g1 + g2);
                    gg[2][j] = 0.5 * (g0 - g1 + g2);
                    gg[3][j] = g2;
                }
                // (G g) G^T, row by row.
                for (a, &[v0, v1, v2]) in gg.iter().enumerate() {
                    let t = [v0, 0.5 * (v0 + v1 + v2), 0.5 * (v0 - v1 + v2), v2];
                    for (b, v) in t.into_iter().enumerate() {
                        u[(a * 4 + b) * c + ci] = v;
                    }
                }
            }
        });
    u
}

/// `B^T d B` of a 4 x 4 patch (rows of `d`).
#[inline(always)]
fn transform_patch(d: &[[f32; 4]; 4]) -> [f32; T] {
    let mut t = [[0f32; 4]; 4];
    for j in 0..4 {
        t[0][j] = d[0][j] - d[2][j];
        t[1][j] = d[1][j] + d[2][j];
        t[2][j] = d[2][j] - d[1][j];
        t[3][j] = d[1][j] - d[3][j];
    }
    let mut v = [0f32; T];
    for (a, r) in t.iter().enumerate() {
        v[a * 4] = r[0] - r[2];
        v[a * 4 + 1] = r[1] + r[2];
        v[a * 4 + 2] = r[2] - r[1];
        v[a * 4 + 3] = r[1] - r[3];
    }
    v
}

/// `A^T m A` of a transformed 4 x 4 product: the 2 x 2 output block, row by row.
#[inline(always)]
fn transform_output(m: &[f32; T]) -> [f32; 4] {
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

/// A pointer that threads write through at disjoint places.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: every use writes a part of the buffer no other thread touches (see the call sites).
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// The pointer (a method, so that closures capture the whole `Send` wrapper).
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// The convolution of `x` (`[n, c, h, w]`, row-major) with `w` (`[o, c, 3, 3]`), stride 1,
/// padding `[top, left, bottom, right]`, plus `bias`: `[n, o, ho, wo]`, row-major.
pub fn conv3x3(
    x: &[f32],
    [n, c, h, w]: [usize; 4],
    weight: &[f32],
    o: usize,
    bias: Option<&[f32]>,
    [top, left, bottom, right]: [usize; 4],
) -> Vec<f32> {
    assert_eq!(x.len(), n * c * h * w);
    assert_eq!(weight.len(), o * c * 9);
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
    let u = transform_weights(weight, o, c);
    let (th, tw) = (ho.div_ceil(2), wo.div_ceil(2));
    let per_image = th * tw;
    let total = n * per_image;
    let tn = tiles_per_pass(c, o).min(total);
    // Transformed patches [c, 16, tn] and products [o, 16, tn] of one pass.
    let mut v = vec![0f32; c * T * tn];
    let mut m = vec![0f32; o * T * tn];
    let out_ptr = Shared(out.as_mut_ptr());
    for t0 in (0..total).step_by(tn) {
        let tc = tn.min(total - t0);
        v.par_chunks_mut(T * tn).enumerate().for_each(|(ci, rows)| {
            for tl in 0..tc {
                let t = t0 + tl;
                let (b, r) = (t / per_image, t % per_image);
                let (y0, x0) = (
                    (2 * (r / tw)) as isize - top as isize,
                    (2 * (r % tw)) as isize - left as isize,
                );
                let plane = &x[(b * c + ci) * h * w..][..h * w];
                let mut d = [[0f32; 4]; 4];
                if y0 >= 0 && x0 >= 0 && y0 as usize + 4 <= h && x0 as usize + 4 <= w {
                    for (i, row) in d.iter_mut().enumerate() {
                        let s = (y0 as usize + i) * w + x0 as usize;
                        row.copy_from_slice(&plane[s..s + 4]);
                    }
                } else {
                    for (i, row) in d.iter_mut().enumerate() {
                        let yy = y0 + i as isize;
                        if yy < 0 || yy >= h as isize {
                            continue;
                        }
                        for (j, e) in row.iter_mut().enumerate() {
                            let xx = x0 + j as isize;
                            if xx >= 0 && xx < w as isize {
                                *e = plane[yy as usize * w + xx as usize];
                            }
                        }
                    }
                }
                for (k, value) in transform_patch(&d).into_iter().enumerate() {
                    rows[k * tn + tl] = value;
                }
            }
        });
        let m_ptr = Shared(m.as_mut_ptr());
        (0..T).into_par_iter().for_each(|k| {
            // SAFETY: product k writes columns k * tn .. k * tn + tc of every row of `m`,
            // which no other product touches; the operands' strides stay inside `u` and `v`.
            unsafe {
                gemm::gemm(
                    o,
                    tc,
                    c,
                    m_ptr.get().add(k * tn),
                    1,
                    (T * tn) as isize,
                    false,
                    u.as_ptr().add(k * c),
                    1,
                    (T * c) as isize,
                    v.as_ptr().add(k * tn),
                    1,
                    (T * tn) as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                )
            }
        });
        m.par_chunks(T * tn).enumerate().for_each(|(oc, rows)| {
            let add = bias.map_or(0.0, |b| b[oc]);
            for tl in 0..tc {
                let t = t0 + tl;
                let (b, r) = (t / per_image, t % per_image);
                let (y0, x0) = (2 * (r / tw), 2 * (r % tw));
                let mut tile = [0f32; T];
                for (k, e) in tile.iter_mut().enumerate() {
                    *e = rows[k * tn + tl];
                }
                let y = transform_output(&tile);
                let base = (b * o + oc) * ho * wo;
                for i in 0..2.min(ho - y0) {
                    for j in 0..2.min(wo - x0) {
                        // SAFETY: plane (b, oc) belongs to this output channel's thread alone.
                        unsafe {
                            *out_ptr.get().add(base + (y0 + i) * wo + x0 + j) = y[i * 2 + j] + add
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
        let y = conv3x3(&x, [1, 1, 4, 4], &shift, 1, None, [0; 4]);
        assert_eq!(y, vec![6.0, 7.0, 10.0, 11.0]);
        let y = conv3x3(&x, [1, 1, 4, 4], &[1.0; 9], 1, Some(&[0.5]), [0; 4]);
        // Window sums of rows 0-2 / 1-3 and columns 0-2 / 1-3: 45, 54, 81, 90.
        assert_eq!(y, vec![45.5, 54.5, 81.5, 90.5]);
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
        ];
        for (n, c, o, h, w, pad, with_bias) in cases {
            let x: Vec<f32> = (0..n * c * h * w).map(|_| next()).collect();
            let wt: Vec<f32> = (0..o * c * 9).map(|_| next()).collect();
            let bias: Vec<f32> = (0..o)
                .map(|_| if with_bias { next() } else { 0.0 })
                .collect();
            let ours = conv3x3(
                &x,
                [n, c, h, w],
                &wt,
                o,
                with_bias.then_some(&bias[..]),
                pad,
            );
            let reference = direct(&x, [n, c, h, w], &wt, o, pad);
            let (ho, wo) = (h + pad[0] + pad[2] - 2, w + pad[1] + pad[3] - 2);
            assert_eq!(ours.len(), reference.len());
            for (i, (a, r)) in ours.iter().zip(&reference).enumerate() {
                let r = r + bias[i / (ho * wo) % o] as f64;
                assert!(
                    (*a as f64 - r).abs() < 1e-5,
                    "case {n} {c} {o} {h} {w}: {i}: {a} vs {r}"
                );
            }
        }
    }
}

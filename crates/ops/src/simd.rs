//! SIMD helpers: branch-free math that vectorises (exp, OpenCV's fastAtan2) and the runtime dispatch that builds
//! the hot loops a second time for AVX2 + FMA, as OpenCV dispatches its own SIMD paths. Both builds
//! compute the same IEEE operations (no fused multiply-adds are introduced), so results do not depend
//! on the CPU.

// Cephes' expf: ln 2 split in two, and the polynomial of (exp(r) - 1 - r - r^2 / 2) / r^3.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
const EXP_P: [f32; 5] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
];
// fastAtan2's polynomial (odd powers 1, 3, 5, 7), in degrees.
const DEG: f32 = 180.0 / std::f32::consts::PI;
const ATAN_P: [f32; 4] = [
    0.999_787_8 * DEG,
    -0.325_808_4 * DEG,
    0.155_578_65 * DEG,
    -0.044_326_556 * DEG,
];

/// `exp(x)` for `f32`, Cephes' `expf` scheme: `2^n * p(r)` with `r = x - n ln 2`; within 2 ulp.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = (x * std::f32::consts::LOG2_E + 0.5).floor();
    let r = x - n * LN2_HI - n * LN2_LO;
    let r2 = r * r;
    let poly = (((EXP_P[0] * r + EXP_P[1]) * r + EXP_P[2]) * r + EXP_P[3]) * r + EXP_P[4];
    let p = poly * r2 * r + 0.5 * r2 + r + 1.0;
    // SAFETY: n is finite and within [-126, 127] after the clamp, so the cast is exact.
    let ni: i32 = unsafe { n.to_int_unchecked() };
    f32::from_bits(((ni + 127) << 23) as u32) * p
}

/// OpenCV's `fastAtan2`: degrees in `[0, 360)`, from a 7th-order odd polynomial in
/// `min(|x|, |y|) / max(|x|, |y|)`, accurate to about 0.01 degrees; branch-free.
#[inline(always)]
pub fn atan2_deg(y: f32, x: f32) -> f32 {
    let [p1, p3, p5, p7] = ATAN_P;
    let eps = f64::EPSILON as f32;
    let (ax, ay) = (x.abs(), y.abs());
    let x_major = ax >= ay;
    let c = if x_major {
        ay / (ax + eps)
    } else {
        ax / (ay + eps)
    };
    let c2 = c * c;
    let poly = (((p7 * c2 + p5) * c2 + p3) * c2 + p1) * c;
    let a = if x_major { poly } else { 90.0 - poly };
    let a = if x < 0.0 { 180.0 - a } else { a };
    if y < 0.0 { 360.0 - a } else { a }
}

/// In place over samples: `e <- |(gx, gy)| exp(e)` (the weighted magnitude) and
/// `gx <- (atan2(gy, gx) - offset) * scale` (the orientation, in bins). Eight lanes at a time with
/// AVX2 where the CPU has it, performing exactly the scalar operations (no fused multiply-adds).
pub fn weigh_gradients(gx: &mut [f32], gy: &[f32], e: &mut [f32], offset: f32, scale: f32) {
    let n = gx.len().min(gy.len()).min(e.len());
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2; the kernel touches indices below n / 8 * 8 only.
        unsafe { weigh_avx2(&mut gx[..n], &gy[..n], &mut e[..n], offset, scale) };
        done = n / 8 * 8;
    }
    for k in done..n {
        let (dx, dy) = (gx[k], gy[k]);
        e[k] = (dx * dx + dy * dy).sqrt() * exp(e[k]);
        gx[k] = (atan2_deg(dy, dx) - offset) * scale;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn weigh_avx2(gx: &mut [f32], gy: &[f32], e: &mut [f32], offset: f32, scale: f32) {
    use std::arch::x86_64::*;
    let set = |v: f32| _mm256_set1_ps(v);
    let sign = set(-0.0);
    for k in (0..gx.len() / 8 * 8).step_by(8) {
        // SAFETY: k + 8 <= len for all three slices.
        let (dx, dy, x) = unsafe {
            (
                _mm256_loadu_ps(gx.as_ptr().add(k)),
                _mm256_loadu_ps(gy.as_ptr().add(k)),
                _mm256_loadu_ps(e.as_ptr().add(k)),
            )
        };
        // exp(x), as `exp` above.
        let x = _mm256_min_ps(_mm256_max_ps(x, set(-87.0)), set(88.0));
        let nf = _mm256_floor_ps(_mm256_add_ps(
            _mm256_mul_ps(x, set(std::f32::consts::LOG2_E)),
            set(0.5),
        ));
        let r = _mm256_sub_ps(
            _mm256_sub_ps(x, _mm256_mul_ps(nf, set(0.693_359_4))),
            _mm256_mul_ps(nf, set(-2.121_944_4e-4)),
        );
        let r2 = _mm256_mul_ps(r, r);
        let mut p = _mm256_add_ps(_mm256_mul_ps(set(EXP_P[0]), r), set(EXP_P[1]));
        for &c in &EXP_P[2..] {
            p = _mm256_add_ps(_mm256_mul_ps(p, r), set(c));
        }
        p = _mm256_add_ps(
            _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_mul_ps(_mm256_mul_ps(p, r2), r),
                    _mm256_mul_ps(set(0.5), r2),
                ),
                r,
            ),
            set(1.0),
        );
        let pow2 = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(
            _mm256_cvttps_epi32(nf),
            _mm256_set1_epi32(127),
        )));
        let w = _mm256_mul_ps(pow2, p);
        let mag = _mm256_sqrt_ps(_mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)));
        // atan2 in degrees, as `atan2_deg` above.
        let (ax, ay) = (_mm256_andnot_ps(sign, dx), _mm256_andnot_ps(sign, dy));
        let x_major = _mm256_cmp_ps::<_CMP_GE_OQ>(ax, ay);
        let eps = set(f64::EPSILON as f32);
        let c = _mm256_blendv_ps(
            _mm256_div_ps(ax, _mm256_add_ps(ay, eps)),
            _mm256_div_ps(ay, _mm256_add_ps(ax, eps)),
            x_major,
        );
        let c2 = _mm256_mul_ps(c, c);
        let mut q = _mm256_add_ps(_mm256_mul_ps(set(ATAN_P[3]), c2), set(ATAN_P[2]));
        q = _mm256_add_ps(_mm256_mul_ps(q, c2), set(ATAN_P[1]));
        q = _mm256_add_ps(_mm256_mul_ps(q, c2), set(ATAN_P[0]));
        q = _mm256_mul_ps(q, c);
        let a = _mm256_blendv_ps(_mm256_sub_ps(set(90.0), q), q, x_major);
        let a = _mm256_blendv_ps(
            a,
            _mm256_sub_ps(set(180.0), a),
            _mm256_cmp_ps::<_CMP_LT_OQ>(dx, set(0.0)),
        );
        let a = _mm256_blendv_ps(
            a,
            _mm256_sub_ps(set(360.0), a),
            _mm256_cmp_ps::<_CMP_LT_OQ>(dy, set(0.0)),
        );
        let bins = _mm256_mul_ps(_mm256_sub_ps(a, set(offset)), set(scale));
        // SAFETY: as for the loads.
        unsafe {
            _mm256_storeu_ps(e.as_mut_ptr().add(k), _mm256_mul_ps(mag, w));
            _mm256_storeu_ps(gx.as_mut_ptr().add(k), bins);
        }
    }
}

/// Defines `$name` that runs `$body` compiled for AVX2 + FMA where the CPU has them, else the
/// baseline build. The body is an `#[inline(always)]` function so each build vectorises it.
#[doc(hidden)]
#[macro_export]
macro_rules! __multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:path) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU supports the features the clone was compiled for.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}
pub use __multiversion as multiversion;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_within_two_ulp() {
        let mut x = -30.0f32;
        while x < 5.0 {
            let (ours, libm) = (exp(x), x.exp());
            let ulp = (ours.to_bits() as i64 - libm.to_bits() as i64).abs();
            assert!(ulp <= 2, "exp({x}) = {ours} vs {libm}");
            x += 0.0137;
        }
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn vector_kernel_equals_the_scalar_one() {
        let n = 203;
        let gx: Vec<f32> = (0..n)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.7)
            .collect();
        let gy: Vec<f32> = (0..n)
            .map(|i| ((i * 53 % 89) as f32 - 44.0) * 1.3)
            .collect();
        let e: Vec<f32> = (0..n).map(|i| -(i as f32) * 0.05).collect();
        let (mut ox, mut oe) = (gx.clone(), e.clone());
        weigh_gradients(&mut ox, &gy, &mut oe, 17.0, 8.0 / 360.0);
        for k in 0..n {
            let m = (gx[k] * gx[k] + gy[k] * gy[k]).sqrt() * exp(e[k]);
            let o = (atan2_deg(gy[k], gx[k]) - 17.0) * (8.0 / 360.0);
            assert_eq!((oe[k], ox[k]), (m, o), "sample {k}");
        }
    }

    #[test]
    fn atan2_quadrants_and_accuracy() {
        for k in 0..3600 {
            let a = (k as f32 * 0.1).to_radians();
            let (y, x) = (a.sin() * 3.0, a.cos() * 3.0);
            let ours = atan2_deg(y, x);
            let exact = y.atan2(x).to_degrees().rem_euclid(360.0);
            let d = (ours - exact).abs();
            assert!(d.min(360.0 - d) < 0.02, "{k}: {ours} vs {exact}");
        }
    }
}

//! The `gemm` 0.19 API with wayfinder's own f32 kernel.
//!
//! Burn's `flex` backend computes every matrix product and convolution through `gemm::gemm`. The
//! `gemm` crate's f32 kernels reach about half of what the cores can do (on AVX-512: 45-85 GFLOP/s
//! a core where MKL reaches 110; on an AVX2 EPYC: 22 where MKL reaches 44), and these products are
//! most of the time of the instruction generator's training and of Mask R-CNN. The root
//! `Cargo.toml` patches this crate in for `gemm`: f32 products on a CPU with AVX-512, or AVX2 and
//! FMA, go to [`sgemm`]'s kernels, every other case (other types, tiny products, older CPUs) to
//! the original crates' (`gemm-f32`, `gemm-f64`, `gemm-f16`, `gemm-c32`, `gemm-c64`), so nothing
//! else changes.

#![cfg_attr(not(feature = "std"), no_std)]

mod sgemm;

use core::any::TypeId;

pub use gemm_common::Parallelism;
pub use gemm_common::gemm::{
    DEFAULT_LHS_PACKING_THRESHOLD_MULTI_THREAD, DEFAULT_LHS_PACKING_THRESHOLD_SINGLE_THREAD,
    DEFAULT_RHS_PACKING_THRESHOLD, DEFAULT_THREADING_THRESHOLD,
    get_lhs_packing_threshold_multi_thread, get_lhs_packing_threshold_single_thread,
    get_rhs_packing_threshold, get_threading_threshold, set_lhs_packing_threshold_multi_thread,
    set_lhs_packing_threshold_single_thread, set_rhs_packing_threshold, set_threading_threshold,
};
pub use gemm_common::{DEFAULT_WASM_SIMD128, get_wasm_simd128, set_wasm_simd128};

#[allow(non_camel_case_types)]
pub type c32 = num_complex::Complex32;
#[allow(non_camel_case_types)]
pub type c64 = num_complex::Complex64;
#[cfg(feature = "f16")]
#[allow(non_camel_case_types)]
pub type f16 = gemm_f16::f16;

/// `dst := alpha * dst + beta * lhs * rhs` (`dst := beta * lhs * rhs` without `read_dst`, when
/// `dst` is never read), for `m x k` `lhs` and `k x n` `rhs`; each matrix is given by a pointer and
/// its column and row strides in elements. `conj_*` conjugate complex operands.
///
/// # Safety
/// Every element the strides address must be valid (`dst` for writes, and for reads with
/// `read_dst`); `dst` must not overlap `lhs` or `rhs`.
///
/// # Panics
/// If `T` is not `f32`, `f64`, `f16`, `c32` or `c64`.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm<T: 'static>(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut T,
    dst_cs: isize,
    dst_rs: isize,
    read_dst: bool,
    lhs: *const T,
    lhs_cs: isize,
    lhs_rs: isize,
    rhs: *const T,
    rhs_cs: isize,
    rhs_rs: isize,
    alpha: T,
    beta: T,
    conj_dst: bool,
    conj_lhs: bool,
    conj_rhs: bool,
    parallelism: Parallelism,
) {
    // SAFETY: the caller's contract.
    unsafe {
        dispatch(
            m,
            n,
            k,
            dst,
            dst_cs,
            dst_rs,
            read_dst,
            lhs,
            lhs_cs,
            lhs_rs,
            rhs,
            rhs_cs,
            rhs_rs,
            alpha,
            beta,
            conj_dst,
            conj_lhs,
            conj_rhs,
            parallelism,
            true,
        )
    }
}

/// [`gemm`] always with the original crates' kernels (the `gemm` crate's behaviour), to compare
/// against in tests and benchmarks.
///
/// # Safety
/// As [`gemm`].
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_original<T: 'static>(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut T,
    dst_cs: isize,
    dst_rs: isize,
    read_dst: bool,
    lhs: *const T,
    lhs_cs: isize,
    lhs_rs: isize,
    rhs: *const T,
    rhs_cs: isize,
    rhs_rs: isize,
    alpha: T,
    beta: T,
    conj_dst: bool,
    conj_lhs: bool,
    conj_rhs: bool,
    parallelism: Parallelism,
) {
    // SAFETY: the caller's contract.
    unsafe {
        dispatch(
            m,
            n,
            k,
            dst,
            dst_cs,
            dst_rs,
            read_dst,
            lhs,
            lhs_cs,
            lhs_rs,
            rhs,
            rhs_cs,
            rhs_rs,
            alpha,
            beta,
            conj_dst,
            conj_lhs,
            conj_rhs,
            parallelism,
            false,
        )
    }
}

/// Our f32 kernel where `own` and it takes the product, else the original crates'.
#[allow(clippy::too_many_arguments)]
unsafe fn dispatch<T: 'static>(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut T,
    dst_cs: isize,
    dst_rs: isize,
    read_dst: bool,
    lhs: *const T,
    lhs_cs: isize,
    lhs_rs: isize,
    rhs: *const T,
    rhs_cs: isize,
    rhs_rs: isize,
    alpha: T,
    beta: T,
    conj_dst: bool,
    conj_lhs: bool,
    conj_rhs: bool,
    parallelism: Parallelism,
    own: bool,
) {
    if own && TypeId::of::<T>() == TypeId::of::<f32>() {
        let (dst, lhs, rhs) = (dst as *mut f32, lhs as *const f32, rhs as *const f32);
        // SAFETY: T is f32.
        let (alpha, beta) = unsafe {
            (
                *(&alpha as *const T as *const f32),
                *(&beta as *const T as *const f32),
            )
        };
        let problem = sgemm::Problem {
            m,
            n,
            k,
            dst: sgemm::MatMut {
                ptr: dst,
                rs: dst_rs,
                cs: dst_cs,
            },
            read_dst,
            lhs: sgemm::Mat {
                ptr: lhs,
                rs: lhs_rs,
                cs: lhs_cs,
            },
            rhs: sgemm::Mat {
                ptr: rhs,
                rs: rhs_rs,
                cs: rhs_cs,
            },
            alpha,
            beta,
        };
        if sgemm::handles(&problem) {
            // SAFETY: the caller's contract.
            unsafe { sgemm::sgemm(&problem, threads(parallelism)) };
            return;
        }
    }
    // The original kernels prefer a column-major destination and positive strides: flip the
    // product (dst^T = rhs^T lhs^T) and walk negative strides from their other end.
    let (mut m, mut n) = (m, n);
    let (mut dst, mut dst_cs, mut dst_rs) = (dst, dst_cs, dst_rs);
    let (mut lhs, mut lhs_cs, mut lhs_rs) = (lhs, lhs_cs, lhs_rs);
    let (mut rhs, mut rhs_cs, mut rhs_rs) = (rhs, rhs_cs, rhs_rs);
    let (mut conj_lhs, mut conj_rhs) = (conj_lhs, conj_rhs);
    if dst_cs.abs() < dst_rs.abs() {
        core::mem::swap(&mut m, &mut n);
        core::mem::swap(&mut dst_cs, &mut dst_rs);
        core::mem::swap(&mut lhs, &mut rhs);
        core::mem::swap(&mut conj_lhs, &mut conj_rhs);
        (lhs_cs, lhs_rs, rhs_cs, rhs_rs) = (rhs_rs, rhs_cs, lhs_rs, lhs_cs);
    }
    if dst_rs < 0 && m > 0 {
        dst = dst.wrapping_offset((m - 1) as isize * dst_rs);
        lhs = lhs.wrapping_offset((m - 1) as isize * lhs_rs);
        (dst_rs, lhs_rs) = (-dst_rs, -lhs_rs);
    }
    if dst_cs < 0 && n > 0 {
        dst = dst.wrapping_offset((n - 1) as isize * dst_cs);
        rhs = rhs.wrapping_offset((n - 1) as isize * rhs_cs);
        (dst_cs, rhs_cs) = (-dst_cs, -rhs_cs);
    }
    if lhs_cs < 0 && k > 0 {
        lhs = lhs.wrapping_offset((k - 1) as isize * lhs_cs);
        rhs = rhs.wrapping_offset((k - 1) as isize * rhs_rs);
        (lhs_cs, rhs_rs) = (-lhs_cs, -rhs_rs);
    }
    /// The original crate's kernel for type `$t`.
    macro_rules! original {
        ($t:ty, $get:path, $conj:expr) => {
            if TypeId::of::<T>() == TypeId::of::<$t>() {
                let (cd, cl, cr) = $conj;
                // SAFETY: T is $t; the rest is the caller's contract.
                unsafe {
                    $get()(
                        m,
                        n,
                        k,
                        dst as *mut $t,
                        dst_cs,
                        dst_rs,
                        read_dst,
                        lhs as *const $t,
                        lhs_cs,
                        lhs_rs,
                        rhs as *const $t,
                        rhs_cs,
                        rhs_rs,
                        *(&alpha as *const T as *const $t),
                        *(&beta as *const T as *const $t),
                        cd,
                        cl,
                        cr,
                        parallelism,
                    )
                };
                return;
            }
        };
    }
    original!(f32, gemm_f32::gemm::f32::get_gemm_fn, (false, false, false));
    original!(f64, gemm_f64::gemm::f64::get_gemm_fn, (false, false, false));
    #[cfg(feature = "f16")]
    original!(f16, gemm_f16::gemm::f16::get_gemm_fn, (false, false, false));
    original!(
        c32,
        gemm_c32::gemm::f32::get_gemm_fn,
        (conj_dst, conj_lhs, conj_rhs)
    );
    original!(
        c64,
        gemm_c64::gemm::f64::get_gemm_fn,
        (conj_dst, conj_lhs, conj_rhs)
    );
    panic!("gemm: unsupported element type");
}

/// How many threads a product may use.
fn threads(parallelism: Parallelism) -> usize {
    match parallelism {
        Parallelism::None => 1,
        #[cfg(feature = "rayon")]
        Parallelism::Rayon(0) => rayon::current_num_threads(),
        #[cfg(feature = "rayon")]
        Parallelism::Rayon(n) => n.min(rayon::current_num_threads()).max(1),
        #[allow(unreachable_patterns)]
        _ => 1,
    }
}

/// Whether f32 products take this crate's own kernel on this CPU (AVX-512, or AVX2 and FMA), for tests and
/// benchmarks.
pub fn own_f32_kernel() -> bool {
    sgemm::available()
}

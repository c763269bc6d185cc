//! f32 matrix products on AVX-512 or AVX2 with FMA, blocked as in BLIS (Goto's layering): panels
//! of the right operand (`KC x NC`) and blocks of the left one (`MC x KC`) are packed into
//! contiguous buffers, and a register-tile kernel runs over them: 14 x 32 on AVX-512 (28
//! accumulators, two loads and fourteen broadcasts per step of k), 6 x 16 on AVX2 (12 of the 16
//! registers). Threads split the destination into column or row bands, never the sum over k, so
//! every element is summed in the same order whatever the thread count: the same inputs give the
//! same bits on 1 or 2 threads.

/// Depth of a packed panel: a `KC x NR` panel of the right operand (32 KiB on AVX-512, 16 on
/// AVX2) stays in L1.
const KC: usize = 256;

/// A read-only strided matrix.
#[derive(Clone, Copy, Debug)]
pub struct Mat {
    pub ptr: *const f32,
    pub rs: isize,
    pub cs: isize,
}

/// A writable strided matrix.
#[derive(Clone, Copy, Debug)]
pub struct MatMut {
    pub ptr: *mut f32,
    pub rs: isize,
    pub cs: isize,
}

// SAFETY: the views are only used within one `sgemm` call, whose threads write disjoint parts of
// the destination and only read the operands.
unsafe impl Send for Mat {}
unsafe impl Sync for Mat {}
unsafe impl Send for MatMut {}
unsafe impl Sync for MatMut {}

/// `dst := alpha * dst + beta * lhs * rhs` (`beta * lhs * rhs` without `read_dst`).
#[derive(Clone, Copy, Debug)]
pub struct Problem {
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub dst: MatMut,
    pub read_dst: bool,
    pub lhs: Mat,
    pub rhs: Mat,
    pub alpha: f32,
    pub beta: f32,
}

impl Problem {
    /// The same product transposed: `dst^T = rhs^T lhs^T`.
    fn transposed(&self) -> Self {
        Self {
            m: self.n,
            n: self.m,
            dst: MatMut {
                ptr: self.dst.ptr,
                rs: self.dst.cs,
                cs: self.dst.rs,
            },
            lhs: Mat {
                ptr: self.rhs.ptr,
                rs: self.rhs.cs,
                cs: self.rhs.rs,
            },
            rhs: Mat {
                ptr: self.lhs.ptr,
                rs: self.lhs.cs,
                cs: self.lhs.rs,
            },
            ..*self
        }
    }
}

/// The instruction sets the kernel is built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
}

/// The kernel this CPU runs (AVX-512F, else AVX2 with FMA; checked once), if any.
pub fn isa() -> Option<Isa> {
    #[cfg(all(target_arch = "x86_64", feature = "std"))]
    {
        static ISA: std::sync::OnceLock<Option<Isa>> = std::sync::OnceLock::new();
        *ISA.get_or_init(|| {
            if std::is_x86_feature_detected!("avx512f") {
                Some(Isa::Avx512)
            } else if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            {
                Some(Isa::Avx2)
            } else {
                None
            }
        })
    }
    #[cfg(not(all(target_arch = "x86_64", feature = "std")))]
    {
        None
    }
}

/// Whether this CPU runs the kernel.
pub fn available() -> bool {
    isa().is_some()
}

/// Whether [`sgemm`] takes this product: big enough for packing to pay, with both sides at
/// least a tile's half (thin products are the original kernels' strength).
pub fn handles(p: &Problem) -> bool {
    available()
        && p.k > 0
        && p.m.min(p.n) >= 8
        && p.m.max(p.n) >= 16
        && p.m * p.n * p.k >= 32 * 32 * 32
}

/// Runs `p` on up to `threads` threads.
///
/// # Safety
/// [`handles`] is true for `p`, and `p` addresses valid, non-overlapping memory.
pub unsafe fn sgemm(p: &Problem, threads: usize) {
    #[cfg(all(target_arch = "x86_64", feature = "std"))]
    {
        // The kernel writes rows of the destination: make its columns the unit-stride side.
        let p = if p.dst.cs != 1 && p.dst.rs == 1 {
            p.transposed()
        } else {
            *p
        };
        // Fewer threads for products too small to share (about 40 microseconds of work a thread).
        let threads = threads.min((p.m * p.n * p.k / (1 << 21)).max(1));
        // SAFETY: the caller's contract; the instruction set was checked by `handles`.
        match isa() {
            Some(Isa::Avx512) => unsafe { x86::run::<x86::Avx512>(&p, threads) },
            Some(Isa::Avx2) => unsafe { x86::run::<x86::Avx2>(&p, threads) },
            None => unreachable!("sgemm on a CPU without AVX2"),
        }
    }
    #[cfg(not(all(target_arch = "x86_64", feature = "std")))]
    {
        let _ = (p, threads);
        unreachable!("sgemm without AVX2");
    }
}

#[cfg(all(target_arch = "x86_64", feature = "std"))]
mod x86 {
    use super::{KC, Mat, MatMut, Problem};
    use std::cell::RefCell;

    /// How a tile meets the destination.
    #[derive(Clone, Copy)]
    pub enum Mode {
        /// `dst = beta * acc` (the first panel of k, `dst` not read).
        Store,
        /// `dst = alpha * dst + beta * acc` (the first panel of k, `dst` read).
        Scale(f32),
        /// `dst += beta * acc` (later panels of k).
        Add,
    }

    /// One instruction set's register tile, block sizes, packing and kernel.
    pub trait Kernel {
        /// The destination's rows per register tile.
        const MR: usize;
        /// The destination's columns per register tile.
        const NR: usize;
        /// Rows of a packed block of the left operand (`MC x KC`, in L2).
        const MC: usize;
        /// Columns of a packed panel of the right operand (`KC x NC`, 2 MiB).
        const NC: usize;

        /// Packs `lhs[i0..i0+mc, p0..p0+kc]` as panels of `MR` rows, each `kc` steps of `MR`
        /// values (rows past `mc` are zeros).
        ///
        /// # Safety
        /// The block lies inside `a`; `out` holds `mc.div_ceil(MR) * MR * kc` values; the CPU
        /// has the instruction set.
        unsafe fn pack_a(a: Mat, i0: usize, mc: usize, p0: usize, kc: usize, out: &mut [f32]);

        /// Packs `rhs[p0..p0+kc, j0..j0+nc]` as panels of `NR` columns, each `kc` steps of `NR`
        /// values (columns past `nc` are zeros).
        ///
        /// # Safety
        /// As [`Self::pack_a`], for `b`.
        unsafe fn pack_b(b: Mat, p0: usize, kc: usize, j0: usize, nc: usize, out: &mut [f32]);

        /// `mr x nr` of the `MR x NR` tile `sum_p a[p] b[p]^T` meet `dst` (unit column stride,
        /// row stride `rs`) as `mode` says.
        ///
        /// # Safety
        /// `a` and `b` hold `kc` packed steps; the `mr x nr` block of `dst` is valid (and
        /// initialised unless `mode` is `Store`); the CPU has the instruction set.
        #[allow(clippy::too_many_arguments)]
        unsafe fn kernel(
            kc: usize,
            a: *const f32,
            b: *const f32,
            dst: *mut f32,
            rs: isize,
            mr: usize,
            nr: usize,
            mode: Mode,
            beta: f32,
        );
    }

    /// The largest register tile, for products into a strided destination.
    const TILE: usize = 14 * 32;

    pub struct Avx512;

    impl Kernel for Avx512 {
        const MR: usize = avx512::MR;
        const NR: usize = avx512::NR;
        const MC: usize = avx512::MR * 24;
        const NC: usize = avx512::NR * 64;

        unsafe fn pack_a(a: Mat, i0: usize, mc: usize, p0: usize, kc: usize, out: &mut [f32]) {
            // SAFETY: the caller's contract.
            unsafe { avx512::pack_a(a, i0, mc, p0, kc, out) }
        }

        unsafe fn pack_b(b: Mat, p0: usize, kc: usize, j0: usize, nc: usize, out: &mut [f32]) {
            // SAFETY: the caller's contract.
            unsafe { avx512::pack_b(b, p0, kc, j0, nc, out) }
        }

        unsafe fn kernel(
            kc: usize,
            a: *const f32,
            b: *const f32,
            dst: *mut f32,
            rs: isize,
            mr: usize,
            nr: usize,
            mode: Mode,
            beta: f32,
        ) {
            // SAFETY: the caller's contract.
            unsafe { avx512::kernel(kc, a, b, dst, rs, mr, nr, mode, beta) }
        }
    }

    pub struct Avx2;

    impl Kernel for Avx2 {
        const MR: usize = avx2::MR;
        const NR: usize = avx2::NR;
        const MC: usize = avx2::MR * 48;
        const NC: usize = avx2::NR * 128;

        unsafe fn pack_a(a: Mat, i0: usize, mc: usize, p0: usize, kc: usize, out: &mut [f32]) {
            // SAFETY: the caller's contract.
            unsafe { pack_rows::<{ avx2::MR }>(a, i0, mc, p0, kc, out) }
        }

        unsafe fn pack_b(b: Mat, p0: usize, kc: usize, j0: usize, nc: usize, out: &mut [f32]) {
            // The right operand's columns are the left one's rows of its transpose.
            let bt = Mat {
                ptr: b.ptr,
                rs: b.cs,
                cs: b.rs,
            };
            // SAFETY: the caller's contract.
            unsafe { pack_rows::<{ avx2::NR }>(bt, j0, nc, p0, kc, out) }
        }

        unsafe fn kernel(
            kc: usize,
            a: *const f32,
            b: *const f32,
            dst: *mut f32,
            rs: isize,
            mr: usize,
            nr: usize,
            mode: Mode,
            beta: f32,
        ) {
            // SAFETY: the caller's contract.
            unsafe { avx2::kernel(kc, a, b, dst, rs, mr, nr, mode, beta) }
        }
    }

    /// Packs `a[i0..i0+mc, p0..p0+kc]` as panels of `R` rows, each `kc` steps of `R` values
    /// (rows past `mc` are zeros), in plain loops along whichever side is contiguous (rows
    /// contiguous: [`pack_contiguous_rows`]).
    ///
    /// # Safety
    /// The block lies inside `a`; `out` holds `mc.div_ceil(R) * R * kc` values.
    unsafe fn pack_rows<const R: usize>(
        a: Mat,
        i0: usize,
        mc: usize,
        p0: usize,
        kc: usize,
        out: &mut [f32],
    ) {
        if a.rs != 1 && a.cs == 1 {
            // SAFETY: the caller's contract (every caller runs on a CPU with AVX2).
            unsafe { pack_contiguous_rows::<R>(a, i0, mc, p0, kc, out) };
            return;
        }
        let full = if a.rs == 1 { mc / R } else { 0 };
        // Contiguous whole panels: a few steps of every panel at a time, so that the source is
        // read as a few sequential streams (one panel after another would read one line from
        // each of `kc` places and leave the prefetcher behind).
        const STEPS: usize = 8;
        for s0 in (0..kc).step_by(STEPS) {
            for q in 0..full {
                for p in s0..(s0 + STEPS).min(kc) {
                    let (i, p_src) = ((i0 + q * R) as isize, (p0 + p) as isize);
                    // SAFETY: `R` consecutive values of one column inside the block, copied as
                    // one fixed-size array (vector moves, not a call to `memcpy`).
                    unsafe {
                        let src = &*a.ptr.offset(i + p_src * a.cs).cast::<[f32; R]>();
                        out[(q * kc + p) * R..(q * kc + p + 1) * R].copy_from_slice(src);
                    }
                }
            }
        }
        for q in full..mc.div_ceil(R) {
            let panel = &mut out[q * R * kc..(q + 1) * R * kc];
            let rows = (mc - q * R).min(R);
            let at = |i: usize, p: usize| {
                let (i, p) = ((i0 + q * R + i) as isize, (p0 + p) as isize);
                // SAFETY: inside the block (i < rows, p < kc).
                unsafe { a.ptr.offset(i * a.rs + p * a.cs) }
            };
            if a.rs == 1 {
                for (p, step) in panel.chunks_exact_mut(R).enumerate() {
                    // SAFETY: `rows` consecutive values of one column.
                    let src = unsafe { std::slice::from_raw_parts(at(0, p), rows) };
                    step[..rows].copy_from_slice(src);
                    step[rows..].fill(0.0);
                }
            } else {
                for i in 0..R {
                    if i < rows {
                        for p in 0..kc {
                            // SAFETY: inside the block.
                            panel[p * R + i] = unsafe { *at(i, p) };
                        }
                    } else {
                        for p in 0..kc {
                            panel[p * R + i] = 0.0;
                        }
                    }
                }
            }
        }
    }

    /// [`pack_rows`] for a block whose rows are contiguous (`a.cs == 1`): eight steps of up to
    /// eight rows at a time are read as eight vectors and transposed in registers, so that each
    /// step's `R` values are written as whole vectors (element by element, the stores of a step
    /// were `R` apart and the loop ran at a value a cycle). Partial panels and the last `kc % 8`
    /// steps are copied one value at a time.
    ///
    /// # Safety
    /// As [`pack_rows`]; the CPU has AVX2.
    #[target_feature(enable = "avx2")]
    unsafe fn pack_contiguous_rows<const R: usize>(
        a: Mat,
        i0: usize,
        mc: usize,
        p0: usize,
        kc: usize,
        out: &mut [f32],
    ) {
        use std::arch::x86_64::*;
        assert!(out.len() >= mc.div_ceil(R) * R * kc);
        let (full, whole) = (mc / R, kc / 8 * 8);
        let row = |i: usize| {
            // SAFETY: row i of the block (i < mc) starts inside `a`.
            unsafe { a.ptr.offset((i0 + i) as isize * a.rs + p0 as isize) }
        };
        let lanes = |n: usize| {
            _mm256_cmpgt_epi32(
                _mm256_set1_epi32(n as i32),
                _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
            )
        };
        for q in 0..full {
            let panel = out[q * R * kc..].as_mut_ptr();
            for g in (0..R).step_by(8) {
                let rows = (R - g).min(8);
                let mask = lanes(rows);
                let src: [*const f32; 8] =
                    std::array::from_fn(|r| row(q * R + g + r.min(rows - 1)));
                for p in (0..whole).step_by(8) {
                    // SAFETY: eight values of each of the panel's rows g..g+rows (the missing
                    // ones repeat the last, and are masked off); the stores write lanes g..g+rows
                    // of steps p..p+8 of this panel.
                    unsafe {
                        let r: [__m256; 8] =
                            std::array::from_fn(|r| _mm256_loadu_ps(src[r].add(p)));
                        for (s, v) in transpose8(r).into_iter().enumerate() {
                            let at = panel.add((p + s) * R + g);
                            if rows == 8 {
                                _mm256_storeu_ps(at, v);
                            } else {
                                _mm256_maskstore_ps(at, mask, v);
                            }
                        }
                    }
                }
            }
        }
        // The rest one value at a time: the last steps of whole panels, then the partial panel
        // (rows past `mc` zeros).
        for q in 0..mc.div_ceil(R) {
            let (rows, steps) = if q < full {
                (R, whole)
            } else {
                (mc - q * R, 0)
            };
            for p in steps..kc {
                for i in 0..R {
                    out[(q * kc + p) * R + i] = if i < rows {
                        // SAFETY: inside the block.
                        unsafe { *row(q * R + i).add(p) }
                    } else {
                        0.0
                    };
                }
            }
        }
    }

    /// The transpose of the 8 x 8 matrix whose rows are `r`: element `j` of result `i` is
    /// element `i` of `r[j]`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn transpose8(r: [std::arch::x86_64::__m256; 8]) -> [std::arch::x86_64::__m256; 8] {
        use std::arch::x86_64::*;
        let lo = |x, y| _mm256_unpacklo_ps(x, y);
        let hi = |x, y| _mm256_unpackhi_ps(x, y);
        let t = [
            lo(r[0], r[1]),
            hi(r[0], r[1]),
            lo(r[2], r[3]),
            hi(r[2], r[3]),
            lo(r[4], r[5]),
            hi(r[4], r[5]),
            lo(r[6], r[7]),
            hi(r[6], r[7]),
        ];
        // Columns 0 and 4, 1 and 5, 2 and 6, 3 and 7 of rows 0-3 (then 4-7), one per 128-bit lane.
        let u = [
            _mm256_shuffle_ps::<0x44>(t[0], t[2]),
            _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
            _mm256_shuffle_ps::<0x44>(t[1], t[3]),
            _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
            _mm256_shuffle_ps::<0x44>(t[4], t[6]),
            _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
            _mm256_shuffle_ps::<0x44>(t[5], t[7]),
            _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
        ];
        [
            _mm256_permute2f128_ps::<0x20>(u[0], u[4]),
            _mm256_permute2f128_ps::<0x20>(u[1], u[5]),
            _mm256_permute2f128_ps::<0x20>(u[2], u[6]),
            _mm256_permute2f128_ps::<0x20>(u[3], u[7]),
            _mm256_permute2f128_ps::<0x31>(u[0], u[4]),
            _mm256_permute2f128_ps::<0x31>(u[1], u[5]),
            _mm256_permute2f128_ps::<0x31>(u[2], u[6]),
            _mm256_permute2f128_ps::<0x31>(u[3], u[7]),
        ]
    }

    thread_local! {
        /// Each thread's packing buffers, kept between calls.
        static BUFFERS: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
    }

    /// Splits the destination into `threads` bands of whole tiles (columns when there are more
    /// column tiles than row tiles) and computes each band on its own thread.
    ///
    /// # Safety
    /// As [`super::sgemm`]; the CPU has `K`'s instruction set.
    pub unsafe fn run<K: Kernel>(p: &Problem, threads: usize) {
        let (row_tiles, col_tiles) = (p.m.div_ceil(K::MR), p.n.div_ceil(K::NR));
        let by_columns = col_tiles >= row_tiles;
        let tiles = if by_columns { col_tiles } else { row_tiles };
        let bands = threads.min(tiles).max(1);
        let band = |t: usize| {
            let (t0, t1) = (tiles * t / bands, tiles * (t + 1) / bands);
            if by_columns {
                (0..p.m, t0 * K::NR..(t1 * K::NR).min(p.n))
            } else {
                (t0 * K::MR..(t1 * K::MR).min(p.m), 0..p.n)
            }
        };
        #[cfg(feature = "rayon")]
        if bands > 1 {
            use rayon::prelude::*;
            (0..bands).into_par_iter().for_each(|t| {
                let (rows, cols) = band(t);
                // SAFETY: bands are disjoint parts of the destination.
                unsafe { block::<K>(p, rows, cols) };
            });
            return;
        }
        for t in 0..bands {
            let (rows, cols) = band(t);
            // SAFETY: as above.
            unsafe { block::<K>(p, rows, cols) };
        }
    }

    /// Computes `dst[rows, cols]` on this thread.
    ///
    /// # Safety
    /// As [`run`].
    unsafe fn block<K: Kernel>(
        p: &Problem,
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
    ) {
        let (mr_max, nr_max) = (K::MR, K::NR);
        assert!(mr_max * nr_max <= TILE);
        BUFFERS.with(|buffers| {
            let mut buffers = buffers.borrow_mut();
            let (apack, bpack) = &mut *buffers;
            let kc_max = p.k.min(KC);
            let a_len = rows.len().min(K::MC).div_ceil(mr_max) * mr_max * kc_max;
            let b_len = cols.len().min(K::NC).div_ceil(nr_max) * nr_max * kc_max;
            // 16 values of slack, so each buffer can start on a cache line (64 bytes): every
            // vector load of a packed panel then reads one line, never two.
            if apack.len() < a_len + 16 {
                apack.resize(a_len + 16, 0.0);
            }
            if bpack.len() < b_len + 16 {
                bpack.resize(b_len + 16, 0.0);
            }
            let aligned = |v: &Vec<f32>| v.as_ptr().align_offset(64).min(16);
            let (a_skip, b_skip) = (aligned(apack), aligned(bpack));
            let apack = &mut apack[a_skip..];
            let bpack = &mut bpack[b_skip..];
            let mut tile = [0f32; TILE];
            for jc in cols.clone().step_by(K::NC) {
                let nc = (cols.end - jc).min(K::NC);
                for pc in (0..p.k).step_by(KC) {
                    let kc = (p.k - pc).min(KC);
                    let mode = match (pc, p.read_dst) {
                        (0, false) => Mode::Store,
                        (0, true) => Mode::Scale(p.alpha),
                        _ => Mode::Add,
                    };
                    // SAFETY: the ranges lie inside the operands.
                    unsafe { K::pack_b(p.rhs, pc, kc, jc, nc, bpack) };
                    for ic in rows.clone().step_by(K::MC) {
                        let mc = (rows.end - ic).min(K::MC);
                        // SAFETY: as above.
                        unsafe { K::pack_a(p.lhs, ic, mc, pc, kc, apack) };
                        for jr in (0..nc).step_by(nr_max) {
                            let nr = (nc - jr).min(nr_max);
                            let b = bpack[jr * kc..].as_ptr();
                            for ir in (0..mc).step_by(mr_max) {
                                let mr = (mc - ir).min(mr_max);
                                let a = apack[ir * kc..].as_ptr();
                                let (i, j) = ((ic + ir) as isize, (jc + jr) as isize);
                                // SAFETY: the tile lies inside the destination; the packed
                                // panels hold kc steps.
                                unsafe {
                                    let dst = p.dst.ptr.offset(i * p.dst.rs + j * p.dst.cs);
                                    if p.dst.cs == 1 {
                                        K::kernel(kc, a, b, dst, p.dst.rs, mr, nr, mode, p.beta);
                                    } else {
                                        let t = tile.as_mut_ptr();
                                        let full = (mr_max, nr_max);
                                        let rs = nr_max as isize;
                                        K::kernel(
                                            kc,
                                            a,
                                            b,
                                            t,
                                            rs,
                                            full.0,
                                            full.1,
                                            Mode::Store,
                                            1.0,
                                        );
                                        let out = MatMut { ptr: dst, ..p.dst };
                                        write_strided(&tile, nr_max, out, mr, nr, mode, p.beta);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        });
    }

    mod avx512 {
        use super::{Mat, Mode};
        use std::arch::x86_64::*;

        /// The destination's rows per register tile.
        pub const MR: usize = 14;
        /// The destination's columns per register tile (two 16-lane vectors).
        pub const NR: usize = 32;

        /// Packs `lhs[i0..i0+mc, p0..p0+kc]` as panels of `MR` rows, each `kc` steps of `MR` values
        /// (rows past `mc` are zeros).
        ///
        /// # Safety
        /// The block lies inside `a`; `out` holds `mc.div_ceil(MR) * MR * kc` values.
        #[target_feature(enable = "avx512f")]
        pub unsafe fn pack_a(a: Mat, i0: usize, mc: usize, p0: usize, kc: usize, out: &mut [f32]) {
            for q in 0..mc.div_ceil(MR) {
                let panel = &mut out[q * MR * kc..(q + 1) * MR * kc];
                let rows = (mc - q * MR).min(MR);
                let at = |i: usize, p: usize| {
                    let (i, p) = ((i0 + q * MR + i) as isize, (p0 + p) as isize);
                    // SAFETY: inside the block.
                    unsafe { a.ptr.offset(i * a.rs + p * a.cs) }
                };
                if a.rs == 1 && rows == MR {
                    for p in 0..kc {
                        // SAFETY: MR consecutive values of one column.
                        let src = unsafe { std::slice::from_raw_parts(at(0, p), MR) };
                        panel[p * MR..(p + 1) * MR].copy_from_slice(src);
                    }
                } else if a.cs == 1 && rows == MR {
                    // Rows are contiguous: transpose 16 steps of the 14 rows at a time.
                    let whole = kc / 16 * 16;
                    for p in (0..whole).step_by(16) {
                        // SAFETY: 16 consecutive values of each row; the stores write MR lanes of
                        // rows p..p+16 of the panel.
                        unsafe {
                            let mut r = [_mm512_setzero_ps(); 16];
                            for (i, r) in r.iter_mut().enumerate().take(MR) {
                                *r = _mm512_loadu_ps(at(i, p));
                            }
                            let t = transpose16(r);
                            for (pp, t) in t.iter().enumerate() {
                                let out = panel.as_mut_ptr().add((p + pp) * MR);
                                _mm512_mask_storeu_ps(out, (1 << MR) - 1, *t);
                            }
                        }
                    }
                    for i in 0..MR {
                        for p in whole..kc {
                            // SAFETY: inside the block.
                            panel[p * MR + i] = unsafe { *at(i, p) };
                        }
                    }
                } else {
                    for i in 0..MR {
                        if i < rows {
                            for p in 0..kc {
                                // SAFETY: inside the block.
                                panel[p * MR + i] = unsafe { *at(i, p) };
                            }
                        } else {
                            for p in 0..kc {
                                panel[p * MR + i] = 0.0;
                            }
                        }
                    }
                }
            }
        }

        /// Packs `rhs[p0..p0+kc, j0..j0+nc]` as panels of `NR` columns, each `kc` steps of `NR`
        /// values (columns past `nc` are zeros).
        ///
        /// # Safety
        /// The block lies inside `b`; `out` holds `nc.div_ceil(NR) * NR * kc` values.
        #[target_feature(enable = "avx512f")]
        pub unsafe fn pack_b(b: Mat, p0: usize, kc: usize, j0: usize, nc: usize, out: &mut [f32]) {
            if b.cs == 1 {
                // Rows are contiguous: the columns are the rows of the transpose, packed a few
                // steps of every panel at a time (see `pack_rows`).
                let bt = Mat {
                    ptr: b.ptr,
                    rs: b.cs,
                    cs: b.rs,
                };
                // SAFETY: the caller's contract.
                unsafe { super::pack_rows::<NR>(bt, j0, nc, p0, kc, out) };
                return;
            }
            for q in 0..nc.div_ceil(NR) {
                let panel = &mut out[q * NR * kc..(q + 1) * NR * kc];
                let cols = (nc - q * NR).min(NR);
                let at = |p: usize, j: usize| {
                    let (p, j) = ((p0 + p) as isize, (j0 + q * NR + j) as isize);
                    // SAFETY: inside the block.
                    unsafe { b.ptr.offset(p * b.rs + j * b.cs) }
                };
                if b.rs == 1 && cols == NR {
                    // Columns are contiguous: transpose 16 steps of 16 columns at a time.
                    let whole = kc / 16 * 16;
                    for p in (0..whole).step_by(16) {
                        for h in 0..NR / 16 {
                            // SAFETY: 16 consecutive values of each column; the stores write one
                            // half of rows p..p+16 of the panel.
                            unsafe {
                                let mut r = [_mm512_setzero_ps(); 16];
                                for (j, r) in r.iter_mut().enumerate() {
                                    *r = _mm512_loadu_ps(at(p, 16 * h + j));
                                }
                                let t = transpose16(r);
                                for (pp, t) in t.iter().enumerate() {
                                    let out = panel.as_mut_ptr().add((p + pp) * NR + 16 * h);
                                    _mm512_storeu_ps(out, *t);
                                }
                            }
                        }
                    }
                    for j in 0..NR {
                        for p in whole..kc {
                            // SAFETY: inside the block.
                            panel[p * NR + j] = unsafe { *at(p, j) };
                        }
                    }
                } else {
                    for j in 0..NR {
                        if j < cols {
                            for p in 0..kc {
                                // SAFETY: inside the block.
                                panel[p * NR + j] = unsafe { *at(p, j) };
                            }
                        } else {
                            for p in 0..kc {
                                panel[p * NR + j] = 0.0;
                            }
                        }
                    }
                }
            }
        }

        /// The transpose of a 16 x 16 block held as 16 rows: interleave 32-bit pairs, then 64-bit
        /// pairs (each 128-bit lane then holds four rows of one column), then gather the lanes.
        #[inline]
        #[target_feature(enable = "avx512f")]
        fn transpose16(r: [__m512; 16]) -> [__m512; 16] {
            let mut t = [_mm512_setzero_ps(); 16];
            for i in 0..8 {
                t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
                t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
            }
            // u[4g + j]: lane L holds column 4L + j of rows 4g..4g+4.
            let mut u = [_mm512_setzero_ps(); 16];
            for g in 0..4 {
                let q = |x: __m512| _mm512_castps_pd(x);
                let (a, b, c, d) = (
                    q(t[4 * g]),
                    q(t[4 * g + 1]),
                    q(t[4 * g + 2]),
                    q(t[4 * g + 3]),
                );
                u[4 * g] = _mm512_castpd_ps(_mm512_unpacklo_pd(a, c));
                u[4 * g + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(a, c));
                u[4 * g + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(b, d));
                u[4 * g + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(b, d));
            }
            let mut v = [_mm512_setzero_ps(); 16];
            for j in 0..4 {
                v[j] = _mm512_shuffle_f32x4::<0x88>(u[j], u[4 + j]);
                v[4 + j] = _mm512_shuffle_f32x4::<0xdd>(u[j], u[4 + j]);
                v[8 + j] = _mm512_shuffle_f32x4::<0x88>(u[8 + j], u[12 + j]);
                v[12 + j] = _mm512_shuffle_f32x4::<0xdd>(u[8 + j], u[12 + j]);
            }
            let mut out = [_mm512_setzero_ps(); 16];
            for j in 0..4 {
                out[j] = _mm512_shuffle_f32x4::<0x88>(v[j], v[8 + j]);
                out[8 + j] = _mm512_shuffle_f32x4::<0xdd>(v[j], v[8 + j]);
                out[4 + j] = _mm512_shuffle_f32x4::<0x88>(v[4 + j], v[12 + j]);
                out[12 + j] = _mm512_shuffle_f32x4::<0xdd>(v[4 + j], v[12 + j]);
            }
            out
        }

        /// `mr x nr` of the `MR x NR` tile `sum_p a[p] b[p]^T` meet `dst` (unit column stride, row
        /// stride `rs`) as `mode` says.
        ///
        /// # Safety
        /// `a` and `b` hold `kc` packed steps; the `mr x nr` block of `dst` is valid (and initialised
        /// unless `mode` is `Store`); the CPU has AVX-512F.
        #[target_feature(enable = "avx512f")]
        #[allow(clippy::too_many_arguments)]
        pub unsafe fn kernel(
            kc: usize,
            a: *const f32,
            b: *const f32,
            dst: *mut f32,
            rs: isize,
            mr: usize,
            nr: usize,
            mode: Mode,
            beta: f32,
        ) {
            let mut acc = [[_mm512_setzero_ps(); 2]; MR];
            for p in 0..kc {
                // SAFETY: p < kc steps in both panels.
                unsafe {
                    let b0 = _mm512_loadu_ps(b.add(p * NR));
                    let b1 = _mm512_loadu_ps(b.add(p * NR + 16));
                    let a = a.add(p * MR);
                    for (i, acc) in acc.iter_mut().enumerate() {
                        let ai = _mm512_set1_ps(*a.add(i));
                        acc[0] = _mm512_fmadd_ps(ai, b0, acc[0]);
                        acc[1] = _mm512_fmadd_ps(ai, b1, acc[1]);
                    }
                }
            }
            let lanes = |n: usize| -> __mmask16 {
                if n >= 16 {
                    0xffff
                } else {
                    ((1u32 << n) - 1) as __mmask16
                }
            };
            let masks = [lanes(nr), lanes(nr.saturating_sub(16))];
            let vbeta = _mm512_set1_ps(beta);
            for (i, acc) in acc.iter().enumerate().take(mr) {
                for (h, (&v, &mask)) in acc.iter().zip(&masks).enumerate() {
                    // SAFETY: lanes past nr are masked off.
                    unsafe {
                        let out = dst.offset(i as isize * rs).add(16 * h);
                        let v = _mm512_mul_ps(v, vbeta);
                        let v = match mode {
                            Mode::Store => v,
                            Mode::Scale(alpha) => {
                                let old = _mm512_maskz_loadu_ps(mask, out);
                                _mm512_fmadd_ps(old, _mm512_set1_ps(alpha), v)
                            }
                            Mode::Add => _mm512_add_ps(_mm512_maskz_loadu_ps(mask, out), v),
                        };
                        _mm512_mask_storeu_ps(out, mask, v);
                    }
                }
            }
        }
    }

    mod avx2 {
        use super::Mode;
        use std::arch::x86_64::*;

        /// The destination's rows per register tile.
        pub const MR: usize = 6;
        /// The destination's columns per register tile (two 8-lane vectors).
        pub const NR: usize = 16;

        /// `mr x nr` of the `MR x NR` tile `sum_p a[p] b[p]^T` meet `dst` (unit column stride,
        /// row stride `rs`) as `mode` says; lanes past `nr` go through a scalar tail computing
        /// the same roundings.
        ///
        /// # Safety
        /// `a` and `b` hold `kc` packed steps; the `mr x nr` block of `dst` is valid (and
        /// initialised unless `mode` is `Store`); the CPU has AVX2 and FMA.
        #[target_feature(enable = "avx2,fma")]
        #[allow(clippy::too_many_arguments)]
        pub unsafe fn kernel(
            kc: usize,
            a: *const f32,
            b: *const f32,
            dst: *mut f32,
            rs: isize,
            mr: usize,
            nr: usize,
            mode: Mode,
            beta: f32,
        ) {
            // Ask for the destination's lines now, so that they have arrived when the sums are
            // written (with short panels of k, waiting for them would cost as much as the sums).
            for i in 0..mr {
                // SAFETY: only addresses inside the block are formed (a prefetch reads nothing).
                unsafe {
                    let row = dst.offset(i as isize * rs);
                    _mm_prefetch::<_MM_HINT_T0>(row.cast());
                    _mm_prefetch::<_MM_HINT_T0>(row.add(nr - 1).cast());
                }
            }
            let mut acc = [[_mm256_setzero_ps(); 2]; MR];
            for p in 0..kc {
                // SAFETY: p < kc steps in both panels.
                unsafe {
                    let b0 = _mm256_loadu_ps(b.add(p * NR));
                    let b1 = _mm256_loadu_ps(b.add(p * NR + 8));
                    let a = a.add(p * MR);
                    for (i, acc) in acc.iter_mut().enumerate() {
                        let ai = _mm256_broadcast_ss(&*a.add(i));
                        acc[0] = _mm256_fmadd_ps(ai, b0, acc[0]);
                        acc[1] = _mm256_fmadd_ps(ai, b1, acc[1]);
                    }
                }
            }
            let vbeta = _mm256_set1_ps(beta);
            for (i, acc) in acc.iter().enumerate().take(mr) {
                for (h, &v) in acc.iter().enumerate() {
                    let lanes = nr.saturating_sub(8 * h).min(8);
                    if lanes == 0 {
                        continue;
                    }
                    let v = _mm256_mul_ps(v, vbeta);
                    // SAFETY: `lanes` values from `out` lie inside the block.
                    unsafe {
                        let out = dst.offset(i as isize * rs).add(8 * h);
                        if lanes == 8 {
                            let v = match mode {
                                Mode::Store => v,
                                Mode::Scale(alpha) => {
                                    _mm256_fmadd_ps(_mm256_loadu_ps(out), _mm256_set1_ps(alpha), v)
                                }
                                Mode::Add => _mm256_add_ps(_mm256_loadu_ps(out), v),
                            };
                            _mm256_storeu_ps(out, v);
                        } else {
                            let mut t = [0f32; 8];
                            _mm256_storeu_ps(t.as_mut_ptr(), v);
                            for (j, &v) in t.iter().enumerate().take(lanes) {
                                let o = out.add(j);
                                *o = match mode {
                                    Mode::Store => v,
                                    Mode::Scale(alpha) => (*o).mul_add(alpha, v),
                                    Mode::Add => *o + v,
                                };
                            }
                        }
                    }
                }
            }
        }
    }

    /// Writes `mr x nr` of a computed tile into a destination of any strides.
    ///
    /// # Safety
    /// The block of `dst` is valid (and initialised unless `mode` is `Store`).
    unsafe fn write_strided(
        tile: &[f32],
        nr_stride: usize,
        dst: MatMut,
        mr: usize,
        nr: usize,
        mode: Mode,
        beta: f32,
    ) {
        for i in 0..mr {
            for j in 0..nr {
                // SAFETY: inside the block.
                unsafe {
                    let out = dst.ptr.offset(i as isize * dst.rs + j as isize * dst.cs);
                    let v = beta * tile[i * nr_stride + j];
                    *out = match mode {
                        Mode::Store => v,
                        Mode::Scale(alpha) => alpha * *out + v,
                        Mode::Add => *out + v,
                    };
                }
            }
        }
    }
}

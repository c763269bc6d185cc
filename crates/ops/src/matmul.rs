//! The one entry to `crates/gemm`'s f32 product for the host kernels (convolutions, their
//! gradients, Winograd, the GRU): strided views in, a row-major destination out, every bound checked.

/// A `rows x cols` matrix read from `data`: element `(i, j)` at `data[i * rs + j * cs]`, so a
/// row-major matrix is `(rs, cs) = (cols, 1)` and its transpose `(1, cols)`.
#[derive(Clone, Copy, Debug)]
pub struct Mat<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> Mat<'a> {
    /// Row-major, rows `rs` apart (`rs >= cols`).
    pub fn rows(data: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs,
            cs: 1,
        }
    }

    /// The transpose of a row-major `cols x rows` matrix whose rows are `rs` apart.
    pub fn transposed(data: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs: 1,
            cs: rs,
        }
    }

    /// Panics unless every element lies inside `data`.
    fn check(&self, what: &str) {
        if self.rows > 0 && self.cols > 0 {
            let last = (self.rows - 1) * self.rs + (self.cols - 1) * self.cs;
            assert!(
                last < self.data.len(),
                "matmul: {what} of {} x {} (strides {}, {}) outside its {} values",
                self.rows,
                self.cols,
                self.rs,
                self.cs,
                self.data.len()
            );
        }
    }
}

/// `dst = lhs rhs` (or `dst += lhs rhs` when `accumulate`) for a row-major `dst` whose rows are
/// `dst_rs` apart, on all threads (`parallel`) or this one.
///
/// # Panics
/// When the inner sizes differ or an operand's or the destination's elements fall outside their
/// slices.
pub fn matmul(
    dst: &mut [f32],
    dst_rs: usize,
    lhs: Mat,
    rhs: Mat,
    accumulate: bool,
    parallel: bool,
) {
    let (m, n) = (lhs.rows, rhs.cols);
    assert!(
        m == 0 || n == 0 || (dst_rs >= n && (m - 1) * dst_rs + n <= dst.len()),
        "matmul: destination of {m} x {n} (rows {dst_rs} apart) outside its {} values",
        dst.len()
    );
    // SAFETY: the destination's rows lie inside `dst` (checked above), which is borrowed
    // mutably, so nothing else reads or writes them.
    unsafe { matmul_to_ptr(dst.as_mut_ptr(), dst_rs, lhs, rhs, accumulate, parallel) }
}

/// [`matmul`] into a destination given by pointer, for products that write disjoint columns of
/// one buffer from several threads (Winograd's per-position products).
///
/// # Safety
/// `dst` must be valid for reads and writes of `lhs.rows` rows, `dst_rs >= rhs.cols` apart, of
/// `rhs.cols` values each, and no other thread may touch those values during the call.
///
/// # Panics
/// When the inner sizes differ or an operand's elements fall outside its slice.
pub unsafe fn matmul_to_ptr(
    dst: *mut f32,
    dst_rs: usize,
    lhs: Mat,
    rhs: Mat,
    accumulate: bool,
    parallel: bool,
) {
    assert_eq!(lhs.cols, rhs.rows, "matmul: inner sizes");
    let (m, n, k) = (lhs.rows, rhs.cols, lhs.cols);
    lhs.check("left operand");
    rhs.check("right operand");
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        dst_rs >= n,
        "matmul: destination rows {dst_rs} apart for {n} columns"
    );
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                // SAFETY: row i of the destination is valid for writes (the caller's promise).
                unsafe { std::slice::from_raw_parts_mut(dst.add(i * dst_rs), n).fill(0.0) };
            }
        }
        return;
    }
    let parallelism = if parallel {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the checks above bound every operand element the sizes and strides address; the
    // caller promises the destination's rows and that nothing else touches them.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        )
    }
}

/// `a [m, k] x b [k, n] (+ bias [n] on every row)`, all row-major, on all threads.
///
/// # Panics
/// Unless `a` has `m k` values, `b` `k n` and `bias` (if any) `n`.
pub fn product(
    a: &[f32],
    (m, k): (usize, usize),
    b: &[f32],
    n: usize,
    bias: Option<&[f32]>,
) -> Vec<f32> {
    assert!(
        a.len() == m * k && b.len() == k * n,
        "product: {} and {} values for [{m}, {k}] x [{k}, {n}]",
        a.len(),
        b.len()
    );
    let mut out = vec![0f32; m * n];
    if let Some(bias) = bias {
        for row in out.chunks_exact_mut(n.max(1)) {
            row.copy_from_slice(bias);
        }
    }
    matmul(
        &mut out,
        n,
        Mat::rows(a, m, k, k),
        Mat::rows(b, k, n, n),
        bias.is_some(),
        true,
    );
    out
}

/// Which f32 kernel [`best_seconds`] times.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `crates/gemm`'s own kernel where the CPU has one (what every product here runs).
    Ours,
    /// The original `gemm` crate's kernel.
    GemmCrate,
}

/// The fastest of `repeat` timings (after one warm-up) of an `m x n x k` product, its left and/or
/// right operand stored transposed, on all threads (`parallel`) or one: seconds.
pub fn best_seconds(
    [m, n, k]: [usize; 3],
    (lhs_transposed, rhs_transposed): (bool, bool),
    kernel: Kernel,
    parallel: bool,
    repeat: usize,
) -> f64 {
    let a: Vec<f32> = (0..m * k).map(|i| (i % 17) as f32 / 17.0 - 0.5).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 13) as f32 / 13.0 - 0.5).collect();
    let mut c = vec![0f32; m * n];
    let (a_cs, a_rs) = if lhs_transposed {
        (m as isize, 1)
    } else {
        (1, k as isize)
    };
    let (b_cs, b_rs) = if rhs_transposed {
        (k as isize, 1)
    } else {
        (1, n as isize)
    };
    let parallelism = if parallel {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    let f = match kernel {
        Kernel::Ours => gemm::gemm::<f32>,
        Kernel::GemmCrate => gemm::gemm_original::<f32>,
    };
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) + 1 {
        let t = std::time::Instant::now();
        // SAFETY: the buffers hold the shapes the strides describe.
        unsafe {
            f(
                m,
                n,
                k,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                a_cs,
                a_rs,
                b.as_ptr(),
                b_cs,
                b_rs,
                0.0,
                1.0,
                false,
                false,
                false,
                parallelism,
            );
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed: `[[1, 2], [3, 4]] [[5, 6], [7, 8]] = [[19, 22], [43, 50]]`, the transpose
    /// views, a strided destination and accumulation.
    #[test]
    fn small_products_by_hand() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [5.0, 6.0, 7.0, 8.0];
        let mut d = [0f32; 4];
        matmul(
            &mut d,
            2,
            Mat::rows(&a, 2, 2, 2),
            Mat::rows(&b, 2, 2, 2),
            false,
            true,
        );
        assert_eq!(d, [19.0, 22.0, 43.0, 50.0]);
        // a^T b = [[1, 3], [2, 4]] [[5, 6], [7, 8]] = [[26, 30], [38, 44]], rows 3 apart.
        let mut d = [-1f32; 5];
        let at = Mat::transposed(&a, 2, 2, 2);
        matmul(&mut d, 3, at, Mat::rows(&b, 2, 2, 2), false, false);
        assert_eq!(d, [26.0, 30.0, -1.0, 38.0, 44.0]);
        // Accumulating a b^T = [[17, 23], [39, 53]] onto it.
        let bt = Mat::transposed(&b, 2, 2, 2);
        matmul(&mut d, 3, Mat::rows(&a, 2, 2, 2), bt, true, true);
        assert_eq!(d, [43.0, 53.0, -1.0, 77.0, 97.0]);
        // An empty inner size clears (or keeps) the destination.
        let mut d = [7f32; 4];
        let e: [f32; 0] = [];
        matmul(
            &mut d,
            2,
            Mat::rows(&e, 2, 0, 0),
            Mat::rows(&e, 0, 2, 2),
            false,
            true,
        );
        assert_eq!(d, [0.0; 4]);
    }

    #[test]
    #[should_panic(expected = "outside")]
    fn a_view_past_its_data_panics() {
        let a = [1.0; 3];
        let mut d = [0f32; 4];
        matmul(
            &mut d,
            2,
            Mat::rows(&a, 2, 2, 2),
            Mat::rows(&a, 2, 2, 2),
            false,
            true,
        );
    }
}

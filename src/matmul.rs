//! One checked entry to `crates/gemm`'s f32 product for the host paths (convolutions, their
//! gradients, the greedy decoder): strided views in, a row-major destination out.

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
pub fn matmul(
    dst: &mut [f32],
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
        dst_rs >= n && (m - 1) * dst_rs + n <= dst.len(),
        "matmul: destination of {m} x {n} (rows {dst_rs} apart) outside its {} values",
        dst.len()
    );
    if k == 0 {
        if !accumulate {
            dst.chunks_mut(dst_rs)
                .take(m)
                .for_each(|row| row[..n].fill(0.0));
        }
        return;
    }
    let parallelism = if parallel {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the asserts above bound every element the sizes and strides address; `dst` is
    // borrowed mutably, so it overlaps neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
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

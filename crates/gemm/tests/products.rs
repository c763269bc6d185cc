//! Every product against a plain f64 triple loop: shapes around the tile and block edges, operands
//! and destinations in row-major, column-major and gapped layouts, `alpha`/`beta` with and without
//! reading the destination, and 1 against 2 threads (bit for bit).

use gemm::{Parallelism, gemm};

/// A small deterministic generator (values in [-1, 1)).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// A matrix stored with the given strides inside a buffer with room for them.
struct Stored {
    data: Vec<f32>,
    rs: isize,
    cs: isize,
}

#[derive(Clone, Copy, Debug)]
enum Layout {
    RowMajor,
    ColMajor,
    /// Row-major with a gap of 3 after each row, columns 2 apart.
    Gapped,
}

fn store(rows: usize, cols: usize, layout: Layout, rng: &mut Lcg, fill: f32) -> Stored {
    let (rs, cs, len) = match layout {
        Layout::RowMajor => (cols as isize, 1, rows * cols),
        Layout::ColMajor => (1, rows as isize, rows * cols),
        Layout::Gapped => ((2 * cols + 3) as isize, 2, rows * (2 * cols + 3)),
    };
    let mut data = vec![fill; len.max(1)];
    for i in 0..rows {
        for j in 0..cols {
            data[i * rs as usize + j * cs as usize] = rng.next();
        }
    }
    Stored { data, rs, cs }
}

fn get(s: &Stored, i: usize, j: usize) -> f32 {
    s.data[i * s.rs as usize + j * s.cs as usize]
}

#[allow(clippy::too_many_arguments)]
fn product(
    m: usize,
    n: usize,
    k: usize,
    a: &Stored,
    b: &Stored,
    dst: &mut Stored,
    read_dst: bool,
    alpha: f32,
    beta: f32,
    parallelism: Parallelism,
) {
    unsafe {
        gemm(
            m,
            n,
            k,
            dst.data.as_mut_ptr(),
            dst.cs,
            dst.rs,
            read_dst,
            a.data.as_ptr(),
            a.cs,
            a.rs,
            b.data.as_ptr(),
            b.cs,
            b.rs,
            alpha,
            beta,
            false,
            false,
            false,
            parallelism,
        )
    }
}

#[allow(clippy::too_many_arguments)]
fn check(
    m: usize,
    n: usize,
    k: usize,
    la: Layout,
    lb: Layout,
    lc: Layout,
    read_dst: bool,
    seed: u64,
) {
    let mut rng = Lcg(seed);
    let a = store(m, k, la, &mut rng, 0.0);
    let b = store(k, n, lb, &mut rng, 0.0);
    // An unread destination starts as NaN: nothing of it may leak into the result.
    let start = store(m, n, lc, &mut rng, f32::NAN);
    let start = if read_dst {
        start
    } else {
        Stored {
            data: vec![f32::NAN; start.data.len()],
            ..start
        }
    };
    let (alpha, beta) = if read_dst { (0.5, -1.5) } else { (0.0, 1.0) };
    let mut one = Stored {
        data: start.data.clone(),
        ..start
    };
    let mut two = Stored {
        data: start.data.clone(),
        ..start
    };
    product(
        m,
        n,
        k,
        &a,
        &b,
        &mut one,
        read_dst,
        alpha,
        beta,
        Parallelism::None,
    );
    product(
        m,
        n,
        k,
        &a,
        &b,
        &mut two,
        read_dst,
        alpha,
        beta,
        Parallelism::Rayon(2),
    );
    let what = format!("{m}x{n}x{k} {la:?} {lb:?} {lc:?} read_dst={read_dst}");
    for i in 0..m {
        for j in 0..n {
            let mut sum = 0f64;
            let mut scale = 0f64;
            for p in 0..k {
                let t = get(&a, i, p) as f64 * get(&b, p, j) as f64;
                sum += t;
                scale += t.abs();
            }
            let mut want = beta as f64 * sum;
            if read_dst {
                want += alpha as f64 * get(&start, i, j) as f64;
            }
            let got = get(&one, i, j) as f64;
            let tol = 1e-5 * (1.0 + scale * beta.abs() as f64);
            assert!(
                (got - want).abs() <= tol,
                "{what}: [{i},{j}] = {got}, expected {want}"
            );
            assert_eq!(
                got.to_bits(),
                (get(&two, i, j) as f64).to_bits(),
                "{what}: [{i},{j}] differs between 1 and 2 threads"
            );
        }
    }
    // Nothing outside the matrix is touched.
    for (idx, (&x, &s)) in one.data.iter().zip(&start.data).enumerate() {
        let inside =
            (0..m).any(|i| (0..n).any(|j| i * one.rs as usize + j * one.cs as usize == idx));
        if !inside {
            assert_eq!(
                x.to_bits(),
                s.to_bits(),
                "{what}: wrote outside the matrix at {idx}"
            );
        }
    }
}

#[test]
fn shapes_around_tiles_and_blocks() {
    use Layout::*;
    let mut seed = 1;
    for &(m, n, k) in &[
        (8, 16, 256),
        // Around the AVX2 tile (6 x 16) and block (192 rows).
        (6, 16, 256),
        (7, 17, 300),
        (193, 20, 70),
        (13, 31, 40),
        (14, 32, 64),
        (15, 33, 257),
        (29, 65, 100),
        (64, 100, 513),
        (337, 40, 30),
        (40, 2049, 33),
        (100, 100, 100),
    ] {
        for read_dst in [false, true] {
            check(m, n, k, RowMajor, RowMajor, RowMajor, read_dst, seed);
            seed += 1;
        }
    }
}

#[test]
fn every_layout() {
    use Layout::*;
    let mut seed = 100;
    for la in [RowMajor, ColMajor, Gapped] {
        for lb in [RowMajor, ColMajor, Gapped] {
            for lc in [RowMajor, ColMajor, Gapped] {
                check(45, 70, 300, la, lb, lc, seed % 2 == 0, seed);
                seed += 1;
            }
        }
    }
}

#[test]
fn small_and_empty_products_take_the_original_kernels() {
    use Layout::*;
    // Thin, tiny and k = 0 products (these go to gemm-f32) give the same answers.
    for &(m, n, k) in &[(1, 3000, 512), (64, 1, 512), (3, 3, 3), (20, 20, 0)] {
        check(m, n, k, RowMajor, RowMajor, RowMajor, false, 7);
        check(m, n, k, ColMajor, RowMajor, RowMajor, true, 8);
    }
}

#[test]
fn the_own_kernel_runs_where_the_cpu_has_avx512_or_avx2() {
    #[cfg(target_arch = "x86_64")]
    assert_eq!(
        gemm::own_f32_kernel(),
        std::is_x86_feature_detected!("avx512f")
            || (std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"))
    );
}

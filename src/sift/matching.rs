//! Brute-force matching: for each query descriptor its two nearest train descriptors by L2 distance
//! (as OpenCV's `BFMatcher(NORM_L2).knnMatch(k = 2)`), and Lowe's ratio test (thesis Algorithm 2:
//! ratio 0.7, more than 20 good matches means two images are similar).

use rayon::prelude::*;
use serde::Serialize;

use super::Descriptor;

/// A query descriptor's nearest train descriptor, with the distances to the first and second nearest.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Match {
    pub query: usize,
    pub train: usize,
    pub distance: f32,
    pub second_distance: f32,
}

/// Squared L2 distance of two descriptors, in integers (exact).
#[inline]
pub fn distance2(a: &Descriptor, b: &Descriptor) -> u32 {
    let mut acc = 0u32;
    for k in 0..128 {
        let d = a[k] as i32 - b[k] as i32;
        acc += (d * d) as u32;
    }
    acc
}

/// The two nearest train descriptors of every query (queries with fewer than two trains get none).
///
/// Distances are computed as `|q|^2 + |t|^2 - 2 q.t` in f32: the train descriptors are stored in
/// blocks of eight, dimension by dimension, so one multiply-add serves eight trains, four queries
/// at a time. Every product and partial sum is an integer below 2^24, so the f32 sums are exact and
/// equal the integer [`distance2`].
pub fn knn2(query: &[Descriptor], train: &[Descriptor]) -> Vec<Match> {
    if train.len() < 2 {
        return Vec::new();
    }
    let blocks = TrainBlocks::new(train);
    let mut out: Vec<Match> = Vec::with_capacity(query.len());
    let parts: Vec<Vec<Match>> = query
        .par_chunks(QUERY_BLOCK)
        .enumerate()
        .map(|(block, qs)| {
            let qf: Vec<[f32; 128]> = qs
                .iter()
                .map(|d| std::array::from_fn(|k| d[k] as f32))
                .collect();
            nearest_two(&qf, &blocks)
                .into_iter()
                .enumerate()
                .map(|(i, (best, best_i, second))| Match {
                    query: block * QUERY_BLOCK + i,
                    train: best_i,
                    distance: best.max(0.0).sqrt(),
                    second_distance: second.max(0.0).sqrt(),
                })
                .collect()
        })
        .collect();
    parts.into_iter().for_each(|v| out.extend(v));
    out
}

/// Queries handed to one task.
const QUERY_BLOCK: usize = 64;

/// Train descriptors in blocks of 8, stored dimension-major (`data[block][k][lane]`), with their
/// squared norms (+inf for the padding lanes of the last block).
struct TrainBlocks {
    data: Vec<[[f32; 8]; 128]>,
    norms: Vec<[f32; 8]>,
}

impl TrainBlocks {
    fn new(train: &[Descriptor]) -> Self {
        let n_blocks = train.len().div_ceil(8);
        let mut data = vec![[[0.0f32; 8]; 128]; n_blocks];
        let mut norms = vec![[f32::INFINITY; 8]; n_blocks];
        for (i, t) in train.iter().enumerate() {
            let (b, l) = (i / 8, i % 8);
            for k in 0..128 {
                data[b][k][l] = t[k] as f32;
            }
            norms[b][l] = t.iter().map(|&v| (v as f32) * (v as f32)).sum();
        }
        Self { data, norms }
    }
}

/// For each query: (nearest squared distance, its train index, second nearest squared distance).
fn nearest_two(queries: &[[f32; 128]], blocks: &TrainBlocks) -> Vec<(f32, usize, f32)> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA.
        return unsafe { nearest_two_avx2(queries, blocks) };
    }
    nearest_two_portable(queries, blocks)
}

/// Up to four queries padded to four, their squared norms, and their (empty) two nearest.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn group_start(group: &[[f32; 128]]) -> ([[f32; 128]; 4], [f32; 4], [(f32, usize, f32); 4]) {
    let mut q = [[0.0f32; 128]; 4];
    q[..group.len()].copy_from_slice(group);
    let qn: [f32; 4] = std::array::from_fn(|g| q[g].iter().map(|v| v * v).sum());
    (q, qn, [(f32::MAX, 0usize, f32::MAX); 4])
}

/// Updates a query's two nearest with the eight distances `d` of train block `bi`.
#[inline(always)]
fn update(b: &mut (f32, usize, f32), d: &[f32; 8], bi: usize) {
    for (l, &v) in d.iter().enumerate() {
        if v < b.0 {
            b.2 = b.0;
            b.0 = v;
            b.1 = bi * 8 + l;
        } else if v < b.2 {
            b.2 = v;
        }
    }
}

/// The AVX2 kernel: per block, 4 accumulators of 8 trains, a broadcast multiply-add per dimension.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn nearest_two_avx2(queries: &[[f32; 128]], blocks: &TrainBlocks) -> Vec<(f32, usize, f32)> {
    use std::arch::x86_64::*;
    let mut result = Vec::with_capacity(queries.len());
    for group in queries.chunks(4) {
        let (q, qn, mut best) = group_start(group);
        for (bi, (block, tn)) in blocks.data.iter().zip(&blocks.norms).enumerate() {
            let mut acc = [_mm256_setzero_ps(); 4];
            for (k, row) in block.iter().enumerate() {
                // SAFETY: row holds 8 floats.
                let tv = unsafe { _mm256_loadu_ps(row.as_ptr()) };
                for g in 0..4 {
                    acc[g] = _mm256_fmadd_ps(_mm256_set1_ps(q[g][k]), tv, acc[g]);
                }
            }
            // SAFETY: tn holds 8 floats.
            let tnv = unsafe { _mm256_loadu_ps(tn.as_ptr()) };
            for g in 0..group.len() {
                let d = _mm256_fnmadd_ps(
                    _mm256_set1_ps(2.0),
                    acc[g],
                    _mm256_add_ps(_mm256_set1_ps(qn[g]), tnv),
                );
                let below = _mm256_cmp_ps::<_CMP_LT_OQ>(d, _mm256_set1_ps(best[g].2));
                if _mm256_movemask_ps(below) == 0 {
                    continue;
                }
                let mut lanes = [0.0f32; 8];
                // SAFETY: lanes holds 8 floats.
                unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), d) };
                update(&mut best[g], &lanes, bi);
            }
        }
        result.extend_from_slice(&best[..group.len()]);
    }
    result
}

fn nearest_two_portable(queries: &[[f32; 128]], blocks: &TrainBlocks) -> Vec<(f32, usize, f32)> {
    let mut result = Vec::with_capacity(queries.len());
    for group in queries.chunks(4) {
        let (q, qn, mut best) = group_start(group);
        for (bi, (block, tn)) in blocks.data.iter().zip(&blocks.norms).enumerate() {
            let mut acc = [[0.0f32; 8]; 4];
            for k in 0..128 {
                let tv = &block[k];
                for g in 0..4 {
                    let qk = q[g][k];
                    for l in 0..8 {
                        acc[g][l] += qk * tv[l];
                    }
                }
            }
            for g in 0..4 {
                let mut d = [0.0f32; 8];
                for l in 0..8 {
                    d[l] = qn[g] + tn[l] - 2.0 * acc[g][l];
                }
                update(&mut best[g], &d, bi);
            }
        }
        result.extend_from_slice(&best[..group.len()]);
    }
    result
}

/// The matches that pass Lowe's ratio test: nearest distance below `ratio` times the second's.
pub fn ratio_matches(query: &[Descriptor], train: &[Descriptor], ratio: f32) -> Vec<Match> {
    knn2(query, train)
        .into_iter()
        .filter(|m| m.distance < ratio * m.second_distance)
        .collect()
}

/// Thesis Algorithm 2: two images are similar when more than `min_matches` matches pass the ratio test.
pub fn similar(query: &[Descriptor], train: &[Descriptor], ratio: f32, min_matches: usize) -> bool {
    ratio_matches(query, train, ratio).len() > min_matches
}

#[cfg(test)]
mod tests {
    use super::*;

    fn desc(v: &[(usize, u8)]) -> Descriptor {
        let mut d = [0u8; 128];
        for &(i, x) in v {
            d[i] = x;
        }
        d
    }

    #[test]
    fn two_nearest_and_ratio_by_hand() {
        // Query q = e0 * 10. Trains: e0 * 10 (distance 0), e0 * 13 (3), e1 * 10 (sqrt 200).
        let q = [desc(&[(0, 10)])];
        let train = [desc(&[(1, 10)]), desc(&[(0, 13)]), desc(&[(0, 10)])];
        let m = knn2(&q, &train);
        assert_eq!(m.len(), 1);
        assert_eq!(
            (m[0].train, m[0].distance, m[0].second_distance),
            (2, 0.0, 3.0)
        );
        assert_eq!(ratio_matches(&q, &train, 0.7).len(), 1);
        // Without the exact copy: 3 against sqrt(200) = 14.1: 3 < 0.7 * 14.1, kept.
        let m = ratio_matches(&q, &train[..2], 0.7);
        assert_eq!((m.len(), m[0].train), (1, 1));
        // Two equally near trains fail the test.
        let tie = [desc(&[(0, 13)]), desc(&[(0, 7)])];
        assert!(ratio_matches(&q, &tie, 0.7).is_empty());
        assert_eq!(distance2(&tie[0], &tie[1]), 36);
    }

    #[test]
    fn portable_and_avx2_kernels_agree() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let q: Vec<[f32; 128]> = (0..9)
            .map(|_| std::array::from_fn(|_| rng.random::<u8>() as f32))
            .collect();
        let t: Vec<Descriptor> = (0..21)
            .map(|_| std::array::from_fn(|_| rng.random()))
            .collect();
        let blocks = TrainBlocks::new(&t);
        assert_eq!(nearest_two(&q, &blocks), nearest_two_portable(&q, &blocks));
    }

    #[test]
    fn blocked_distances_equal_the_integer_ones() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut random = |n: usize| -> Vec<Descriptor> {
            (0..n)
                .map(|_| std::array::from_fn(|_| rng.random()))
                .collect()
        };
        let (q, t) = (random(70), random(33));
        for m in knn2(&q, &t) {
            let mut d: Vec<(u32, usize)> = t
                .iter()
                .enumerate()
                .map(|(i, x)| (distance2(&q[m.query], x), i))
                .collect();
            d.sort();
            assert_eq!(m.distance, (d[0].0 as f32).sqrt());
            assert_eq!(m.second_distance, (d[1].0 as f32).sqrt());
            assert_eq!(distance2(&q[m.query], &t[m.train]), d[0].0);
        }
    }
}

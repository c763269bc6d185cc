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
pub fn knn2(query: &[Descriptor], train: &[Descriptor]) -> Vec<Match> {
    if train.len() < 2 {
        return Vec::new();
    }
    query
        .par_iter()
        .enumerate()
        .map(|(qi, q)| {
            let (mut best, mut best_i, mut second) = (u32::MAX, 0usize, u32::MAX);
            for (ti, t) in train.iter().enumerate() {
                let d = distance2(q, t);
                if d < best {
                    second = best;
                    best = d;
                    best_i = ti;
                } else if d < second {
                    second = d;
                }
            }
            Match {
                query: qi,
                train: best_i,
                distance: (best as f32).sqrt(),
                second_distance: (second as f32).sqrt(),
            }
        })
        .collect()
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
}

//! Summary statistics of samples (timings, distances, scores): order statistics, the mean, and the
//! median time of a repeated closure. An empty sample gives NaN.

use std::time::Instant;

/// The value of rank `n * p / 100` (integer division, at most `n - 1`) in the sample sorted by
/// [`f64::total_cmp`]: the upper median for `p = 50`, the largest value for `p = 100`. NaN for an
/// empty sample.
pub fn percentile(values: &[f64], p: usize) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let rank = (values.len() * p / 100).min(values.len() - 1);
    let mut v = values.to_vec();
    *v.select_nth_unstable_by(rank, f64::total_cmp).1
}

/// The median: of an even count, the upper of the two middle values (`percentile(values, 50)`).
pub fn median(values: &[f64]) -> f64 {
    percentile(values, 50)
}

/// The arithmetic mean (NaN for an empty sample).
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// The median of `repeat` (at least one) timings of `f`, in milliseconds, after one untimed
/// warm-up call. Results pass through [`std::hint::black_box`] so the work is not optimised away.
pub fn median_ms<T>(repeat: usize, mut f: impl FnMut() -> T) -> f64 {
    std::hint::black_box(f());
    let times: Vec<f64> = (0..repeat.max(1))
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(f());
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(&times)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_statistics_by_hand() {
        // Sorted: 1, 2, 3, 4, 10. Rank 5 * 50 / 100 = 2: 3; rank 5 * 90 / 100 = 4: 10.
        let odd = [4.0, 1.0, 10.0, 3.0, 2.0];
        assert_eq!(median(&odd), 3.0);
        assert_eq!(percentile(&odd, 90), 10.0);
        assert_eq!(percentile(&odd, 0), 1.0);
        assert_eq!(percentile(&odd, 100), 10.0);
        // Even count: sorted 1, 2, 5, 7, rank 2 is the upper middle value.
        assert_eq!(median(&[7.0, 1.0, 5.0, 2.0]), 5.0);
        // 10 values 0..9: rank 10 * 90 / 100 = 9.
        let ten: Vec<f64> = (0..10).rev().map(f64::from).collect();
        assert_eq!(percentile(&ten, 90), 9.0);
        assert_eq!(median(&[2.5]), 2.5);
        assert!(median(&[]).is_nan());
        // NaN sorts last.
        assert_eq!(median(&[f64::NAN, 1.0, 2.0]), 2.0);
    }

    #[test]
    fn mean_by_hand() {
        assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
        assert!(mean(&[]).is_nan());
    }

    #[test]
    fn a_timed_closure_runs_once_more_than_timed() {
        let mut calls = 0;
        let ms = median_ms(3, || calls += 1);
        assert_eq!(calls, 4);
        assert!(ms >= 0.0);
        calls = 0;
        median_ms(0, || calls += 1);
        assert_eq!(calls, 2);
    }
}

//! Corpus BLEU exactly as nltk's `corpus_bleu` computes it (default smoothing): clipped n-gram
//! counts summed over the corpus, the brevity penalty against each hypothesis's closest reference
//! length (the shorter one on ties), and a zero n-gram precision contributing `log(f64::MIN_POSITIVE)`.

use std::collections::HashMap;

fn ngrams(tokens: &[String], n: usize) -> HashMap<&[String], usize> {
    let mut counts = HashMap::new();
    if tokens.len() >= n {
        for w in tokens.windows(n) {
            *counts.entry(w).or_insert(0) += 1;
        }
    }
    counts
}

/// Corpus BLEU of `hypotheses` against their `references` with n-gram `weights` (`[1.0]` for BLEU-1,
/// `[0.25; 4]` for BLEU-4).
pub fn corpus_bleu(
    hypotheses: &[Vec<String>],
    references: &[Vec<Vec<String>>],
    weights: &[f64],
) -> f64 {
    let max_n = weights.len();
    let mut numerators = vec![0usize; max_n + 1];
    let mut denominators = vec![0usize; max_n + 1];
    let (mut hyp_len, mut ref_len) = (0usize, 0usize);
    for (hyp, refs) in hypotheses.iter().zip(references) {
        for n in 1..=max_n {
            let counts = ngrams(hyp, n);
            let mut max_ref: HashMap<&[String], usize> = HashMap::new();
            for r in refs {
                for (g, c) in ngrams(r, n) {
                    let e = max_ref.entry(g).or_insert(0);
                    *e = (*e).max(c);
                }
            }
            numerators[n] += counts
                .iter()
                .map(|(g, &c)| c.min(max_ref.get(g).copied().unwrap_or(0)))
                .sum::<usize>();
            denominators[n] += counts.values().sum::<usize>().max(1);
        }
        hyp_len += hyp.len();
        ref_len += refs
            .iter()
            .map(|r| r.len())
            .min_by_key(|&l| (l.abs_diff(hyp.len()), l))
            .unwrap_or(0);
    }
    if numerators[1] == 0 {
        return 0.0;
    }
    let bp = if hyp_len > ref_len {
        1.0
    } else if hyp_len == 0 {
        0.0
    } else {
        (1.0 - ref_len as f64 / hyp_len as f64).exp()
    };
    let log_sum: f64 = weights
        .iter()
        .enumerate()
        .map(|(i, w)| {
            let (num, den) = (numerators[i + 1], denominators[i + 1]);
            let p = if num == 0 {
                f64::MIN_POSITIVE
            } else {
                num as f64 / den as f64
            };
            w * p.ln()
        })
        .sum();
    bp * log_sum.exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(s: &str) -> Vec<String> {
        s.split_whitespace().map(String::from).collect()
    }

    #[test]
    fn hand_computed_unigram_bleu() {
        // "the the the" against "the cat": clipped unigram matches 1 of 3; brevity: hyp 3 > ref 2.
        let b = corpus_bleu(&[t("the the the")], &[vec![t("the cat")]], &[1.0]);
        assert!((b - 1.0 / 3.0).abs() < 1e-12);
        // A short perfect hypothesis pays the brevity penalty exp(1 - 4 / 2).
        let b = corpus_bleu(&[t("go left")], &[vec![t("go left now please")]], &[1.0]);
        assert!((b - (-1.0f64).exp()).abs() < 1e-12);
        assert_eq!(corpus_bleu(&[t("x")], &[vec![t("y")]], &[1.0]), 0.0);
    }
}

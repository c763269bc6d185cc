//! Corpus BLEU exactly as nltk's `corpus_bleu` computes it (default smoothing): clipped n-gram
//! counts summed over the corpus, the brevity penalty against each hypothesis's closest reference
//! length (the shorter one on ties), and a zero n-gram precision contributing `log(f64::MIN_POSITIVE)`.

use std::collections::HashMap;
use std::hash::Hash;

fn ngrams<T: Eq + Hash>(tokens: &[T], n: usize) -> HashMap<&[T], usize> {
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

/// Sentence BLEU-4 of `hyp` against one reference `reference`, smoothed as Lin and Och (2004):
/// one added to the matches and to the count of every n-gram order above 1, so a sentence without
/// a matching 4-gram still scores; the brevity penalty as in [`corpus_bleu`]. Minimum-Bayes-risk
/// decoding ranks a beam's hypotheses by it.
pub fn sentence_bleu<T: Eq + Hash>(hyp: &[T], reference: &[T]) -> f64 {
    if hyp.is_empty() {
        return 0.0;
    }
    let mut log_sum = 0.0;
    for n in 1..=4 {
        let counts = ngrams(hyp, n);
        let refs = ngrams(reference, n);
        let matches: usize = counts
            .iter()
            .map(|(g, &c)| c.min(refs.get(g).copied().unwrap_or(0)))
            .sum();
        let total: usize = counts.values().sum();
        let add = usize::from(n > 1);
        if matches + add == 0 {
            return 0.0;
        }
        log_sum += 0.25 * ((matches + add) as f64 / (total + add) as f64).ln();
    }
    let bp = if hyp.len() > reference.len() {
        1.0
    } else {
        (1.0 - reference.len() as f64 / hyp.len() as f64).exp()
    };
    bp * log_sum.exp()
}

/// Minimum-Bayes-risk choice among `candidates` (words, total log-probability): the one of the
/// highest expected [`sentence_bleu`] against all of them, each weighted by its probability
/// renormalised over the candidates. Ties go to the earlier candidate; `None` when there are none.
pub fn mbr_choice<T: Eq + Hash>(candidates: &[(Vec<T>, f64)]) -> Option<usize> {
    let top = candidates
        .iter()
        .map(|c| c.1)
        .fold(f64::NEG_INFINITY, f64::max);
    let weights: Vec<f64> = candidates.iter().map(|c| (c.1 - top).exp()).collect();
    let sum: f64 = weights.iter().sum();
    let gain = |i: usize| -> f64 {
        candidates
            .iter()
            .zip(&weights)
            .map(|((words, _), w)| w / sum * sentence_bleu(&candidates[i].0, words))
            .sum()
    };
    let gains: Vec<f64> = (0..candidates.len()).map(gain).collect();
    (0..candidates.len()).reduce(|best, i| if gains[i] > gains[best] { i } else { best })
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

    /// Smoothed sentence BLEU by hand: "go left at the door" against "go left at the stairs":
    /// matches 4/5, (3+1)/(4+1), (2+1)/(3+1), (1+1)/(2+1); same length, no brevity penalty.
    #[test]
    fn hand_computed_smoothed_sentence_bleu() {
        let b = sentence_bleu(&t("go left at the door"), &t("go left at the stairs"));
        let want = (0.8f64 * 0.8 * 0.75 * (2.0 / 3.0)).powf(0.25);
        assert!((b - want).abs() < 1e-12, "{b} vs {want}");
        assert!((sentence_bleu(&t("a b c d"), &t("a b c d")) - 1.0).abs() < 1e-12);
        // Shorter than the reference: exp(1 - 6 / 3) times (1 * 3/3 * 2/2 * 1/1)^(1/4).
        let b = sentence_bleu(&t("a b c"), &t("a b c d e f"));
        assert!((b - (-1.0f64).exp()).abs() < 1e-12);
        assert_eq!(sentence_bleu(&t("x y"), &t("a b")), 0.0);
    }

    /// MBR picks the consensus: two near-identical hypotheses outweigh a likelier outlier.
    #[test]
    fn mbr_prefers_the_hypothesis_the_others_agree_with() {
        let c = vec![
            (t("turn right and stop"), -1.0),
            (t("walk past the table and stop at the door"), -1.2),
            (t("walk past the table and wait at the door"), -1.3),
        ];
        assert_eq!(mbr_choice(&c), Some(1));
        // With the outlier far likelier, it wins.
        let c = vec![
            (c[0].0.clone(), 0.0),
            (c[1].0.clone(), -9.0),
            (c[2].0.clone(), -9.0),
        ];
        assert_eq!(mbr_choice(&c), Some(0));
        assert_eq!(mbr_choice::<String>(&[]), None);
    }
}

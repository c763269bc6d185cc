//! A learned linear reranker of the beam (`decode.reranker`): each finished hypothesis scores a
//! weighted sum of a few dense features (its length-normalised log-probabilities under the
//! ensemble and the reranking model, its length, its share of words copied from the source) and
//! of the words and word pairs it contains, and the highest score is written. The weights are fitted
//! by `scripts/train/train_nmt_reranker.py` on the beams of R2R training instructions against
//! sentence BLEU with the path's other instructions (what another annotator would write).

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How many dense features [`features`] computes.
pub const DENSE: usize = 6;

/// The reranker's weights (`reranker.json` in a model folder).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reranker {
    /// The weights of [`features`], in its order.
    pub dense: [f64; DENSE],
    /// The weight of each word (`"left"`) and word pair (`"turn left"`) a hypothesis contains,
    /// counted once however often it occurs.
    pub ngrams: HashMap<String, f64>,
}

/// The dense features of a hypothesis of `words` (without `<EOS>`) for a source of
/// `source` words: its total log-probability under the ensemble and under the reranking model,
/// each over its length with `<EOS>`; its length over 30; its length over the source's over 5;
/// the share of its words that occur in the source; the square of its length over 30.
pub fn features(words: &[&str], source: &[&str], log_prob: f64, rescore: f64) -> [f64; DENSE] {
    let n = words.len() as f64;
    let with_end = n + 1.0;
    let seen: HashSet<&str> = source.iter().copied().collect();
    let copied = words.iter().filter(|w| seen.contains(*w)).count() as f64;
    [
        log_prob / with_end,
        rescore / with_end,
        n / 30.0,
        n / source.len().max(1) as f64 / 5.0,
        copied / n.max(1.0),
        (n / 30.0).powi(2),
    ]
}

impl Reranker {
    /// Reads a reranker file; an error names the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let r: Reranker = serde_json::from_str(&text)
            .map_err(|e| Error::format(path, format!("not a reranker: {e}")))?;
        if r.dense
            .iter()
            .chain(r.ngrams.values())
            .any(|w| !w.is_finite())
        {
            return Err(Error::format(path, "a weight is not a finite number"));
        }
        Ok(r)
    }

    /// The score of a hypothesis ([`features`]' arguments).
    pub fn score(&self, words: &[&str], source: &[&str], log_prob: f64, rescore: f64) -> f64 {
        let dense = features(words, source, log_prob, rescore);
        // In a fixed order, so that the sum (and a near tie) is the same in every process.
        let mut grams: BTreeSet<String> = words.iter().map(|w| w.to_string()).collect();
        grams.extend(words.windows(2).map(|p| format!("{} {}", p[0], p[1])));
        let sparse: f64 = grams.iter().filter_map(|g| self.ngrams.get(g)).sum();
        dense
            .iter()
            .zip(&self.dense)
            .map(|(x, w)| x * w)
            .sum::<f64>()
            + sparse
    }

    /// The index of the highest-scoring hypothesis (the last of equals; none of none).
    pub fn choose(&self, hyps: &[(Vec<&str>, f64, f64)], source: &[&str]) -> Option<usize> {
        let scores: Vec<f64> = hyps
            .iter()
            .map(|(w, lp, rs)| self.score(w, source, *lp, *rs))
            .collect();
        super::model::best_of(&scores)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_and_scores_by_hand() {
        let words = ["walk", "past", "the", "table", "the"];
        let source = ["table", "left", "the"];
        let f = features(&words, &source, -3.0, -6.0);
        // 5 words (6 with <EOS>), 3 of them in the source ("the" twice, "table").
        let want = [
            -0.5,
            -1.0,
            5.0 / 30.0,
            5.0 / 3.0 / 5.0,
            0.6,
            (5.0f64 / 30.0).powi(2),
        ];
        for (a, b) in f.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{f:?}");
        }
        // Each word and pair counts once: "the" twice adds its weight once.
        let r = Reranker {
            dense: [1.0, 0.5, 0.0, 0.0, 2.0, 0.0],
            ngrams: [("the", 0.25), ("the table", 1.0), ("left", 9.0)]
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
        };
        let s = r.score(&words, &source, -3.0, -6.0);
        assert!((s - (-0.5 - 0.5 + 1.2 + 0.25 + 1.0)).abs() < 1e-12, "{s}");
        // The choice: the pair "the table" outweighs a better log-probability; ties go last.
        let hyps = vec![
            (vec!["walk", "the", "table"], -1.0, -1.0),
            (vec!["walk", "a", "table"], -0.5, -0.5),
        ];
        assert_eq!(r.choose(&hyps, &source), Some(0));
        let flat = Reranker {
            dense: [0.0; DENSE],
            ngrams: HashMap::new(),
        };
        assert_eq!(flat.choose(&hyps, &source), Some(1));
        assert_eq!(flat.choose(&[], &source), None);
    }

    /// `tests/fixtures/reranker_reference.json` (`scripts/fixtures/make_reranker_fixture.py`):
    /// the training script's features, scores and choice, case by case.
    #[test]
    fn features_scores_and_choice_match_the_training_script() {
        #[derive(Deserialize)]
        struct Case {
            source: Vec<String>,
            hypotheses: Vec<Hyp>,
            chosen: usize,
        }
        #[derive(Deserialize)]
        struct Hyp {
            words: Vec<String>,
            log_prob: f64,
            rescore: f64,
            features: Vec<f64>,
            score: f64,
        }
        #[derive(Deserialize)]
        struct Fixture {
            weights: Reranker,
            cases: Vec<Case>,
        }
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/reranker_reference.json"
        );
        let f: Fixture = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        assert_eq!(f.cases.len(), 3);
        assert_eq!(f.cases[2].chosen, 1, "a tie goes to the last");
        for case in &f.cases {
            let source: Vec<&str> = case.source.iter().map(String::as_str).collect();
            let hyps: Vec<(Vec<&str>, f64, f64)> = case
                .hypotheses
                .iter()
                .map(|h| {
                    (
                        h.words.iter().map(String::as_str).collect(),
                        h.log_prob,
                        h.rescore,
                    )
                })
                .collect();
            for ((w, lp, rs), h) in hyps.iter().zip(&case.hypotheses) {
                let got = features(w, &source, *lp, *rs);
                for (a, b) in got.iter().zip(&h.features) {
                    assert!(
                        (a - b).abs() < 1e-12,
                        "{w:?}: {got:?} against {:?}",
                        h.features
                    );
                }
                let s = f.weights.score(w, &source, *lp, *rs);
                assert!(
                    (s - h.score).abs() < 1e-12,
                    "{w:?}: {s} against {}",
                    h.score
                );
            }
            assert_eq!(f.weights.choose(&hyps, &source), Some(case.chosen));
        }
    }

    #[test]
    fn a_bad_reranker_file_names_itself() {
        let dir = std::env::temp_dir().join(format!("wf-rerank-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("reranker.json");
        std::fs::write(&bad, r#"{"dense": [1, 2], "ngrams": {}}"#).unwrap();
        let e = Reranker::load(&bad).unwrap_err().to_string();
        assert!(e.contains("reranker.json"), "{e}");
        std::fs::write(
            &bad,
            r#"{"dense": [0, 0, 0, 0, 0, 1], "ngrams": {}, "bias": 1}"#,
        )
        .unwrap();
        let e = Reranker::load(&bad).unwrap_err().to_string();
        assert!(e.contains("reranker.json") && e.contains("bias"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

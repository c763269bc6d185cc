//! A learned linear reranker of the beam (`decode.reranker`): each finished hypothesis scores a
//! weighted sum of a few dense features (its length-normalised log-probabilities under the
//! ensemble and the reranking model, its length, its share of words copied from the source, which
//! beams found it, how much it agrees with each beam's other hypotheses) and of the words and word
//! pairs it contains, and the highest score is written. The weights are fitted by
//! `scripts/train/train_nmt_reranker.py`: the words' on the beams of R2R training instructions,
//! the dense ones on val_seen's, against sentence BLEU with the path's other instructions (what
//! another annotator would write).

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How many dense features [`features`] computes.
pub const DENSE: usize = 10;

/// The dense weights of a reranker file written before the beams' features (the first six of
/// [`features`], the same then): the rest weigh 0.
pub const DENSE_BEFORE_BEAMS: usize = 6;

/// The reranker's weights (`reranker.json` in a model folder).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(try_from = "RerankerFile")]
pub struct Reranker {
    /// The weights of [`features`], in its order.
    pub dense: [f64; DENSE],
    /// The weight of each word (`"left"`) and word pair (`"turn left"`) a hypothesis contains,
    /// counted once however often it occurs.
    pub ngrams: HashMap<String, f64>,
}

/// A reranker file as written: [`DENSE`] dense weights, or [`DENSE_BEFORE_BEAMS`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RerankerFile {
    dense: Vec<f64>,
    ngrams: HashMap<String, f64>,
}

impl TryFrom<RerankerFile> for Reranker {
    type Error = String;

    fn try_from(f: RerankerFile) -> std::result::Result<Self, String> {
        let n = f.dense.len();
        if n != DENSE && n != DENSE_BEFORE_BEAMS {
            return Err(format!(
                "{n} dense weights, not {DENSE} (or {DENSE_BEFORE_BEAMS})"
            ));
        }
        let mut dense = [0.0; DENSE];
        dense[..n].copy_from_slice(&f.dense);
        Ok(Self {
            dense,
            ngrams: f.ngrams,
        })
    }
}

/// A hypothesis to choose among: its words (without `<EOS>`), its total log-probability under the
/// ensemble and under the reranking model, and which searches found it (the ensemble's beam, the
/// reranking model's own beam, `decode.rescore_beam`).
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate<'a> {
    pub words: Vec<&'a str>,
    pub log_prob: f64,
    pub rescore: f64,
    pub in_beam: bool,
    pub in_rescore_beam: bool,
}

/// The dense features of each of `pool`'s hypotheses for a source of `source` words:
/// 0-1. its total log-probability under the ensemble and under the reranking model, each over its
///    length with `<EOS>`;
/// 2. its length over 30; 3. its length over the source's over 5;
/// 4. the share of its words that occur in the source; 5. the square of its length over 30;
/// 6-7. whether the ensemble's beam found it, and whether the reranking model's own beam did;
/// 8-9. its mean [`sentence_bleu`](super::bleu::sentence_bleu) against the other hypotheses
///    the ensemble's beam found, and against those the reranking model's beam found (0 where
///    there are none): how much the searches agree with it.
pub fn features(pool: &[Candidate], source: &[&str]) -> Vec<[f64; DENSE]> {
    let seen: HashSet<&str> = source.iter().copied().collect();
    let agreement = |i: usize, found: fn(&Candidate) -> bool| -> f64 {
        let others: Vec<f64> = (0..pool.len())
            .filter(|&j| j != i && found(&pool[j]))
            .map(|j| super::bleu::sentence_bleu(&pool[i].words, &pool[j].words))
            .collect();
        if others.is_empty() {
            0.0
        } else {
            others.iter().sum::<f64>() / others.len() as f64
        }
    };
    pool.iter()
        .enumerate()
        .map(|(i, c)| {
            let n = c.words.len() as f64;
            let with_end = n + 1.0;
            let copied = c.words.iter().filter(|w| seen.contains(*w)).count() as f64;
            [
                c.log_prob / with_end,
                c.rescore / with_end,
                n / 30.0,
                n / source.len().max(1) as f64 / 5.0,
                copied / n.max(1.0),
                (n / 30.0).powi(2),
                f64::from(u8::from(c.in_beam)),
                f64::from(u8::from(c.in_rescore_beam)),
                agreement(i, |c| c.in_beam),
                agreement(i, |c| c.in_rescore_beam),
            ]
        })
        .collect()
}

impl Reranker {
    /// Reads a reranker file; an error names the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let r: Reranker = serde_json::from_str(&text).map_err(|e| {
            Error::format(
                path,
                format!("not a reranker ({DENSE} dense weights, or {DENSE_BEFORE_BEAMS} of an earlier file, and the n-grams'): {e}"),
            )
        })?;
        if r.dense
            .iter()
            .chain(r.ngrams.values())
            .any(|w| !w.is_finite())
        {
            return Err(Error::format(path, "a weight is not a finite number"));
        }
        Ok(r)
    }

    /// The score of each of `pool`'s hypotheses ([`features`]' arguments).
    pub fn scores(&self, pool: &[Candidate], source: &[&str]) -> Vec<f64> {
        features(pool, source)
            .iter()
            .zip(pool)
            .map(|(dense, c)| {
                // In a fixed order, so that the sum (and a near tie) is the same in every process.
                let mut grams: BTreeSet<String> = c.words.iter().map(|w| w.to_string()).collect();
                grams.extend(c.words.windows(2).map(|p| format!("{} {}", p[0], p[1])));
                let sparse: f64 = grams.iter().filter_map(|g| self.ngrams.get(g)).sum();
                dense
                    .iter()
                    .zip(&self.dense)
                    .map(|(x, w)| x * w)
                    .sum::<f64>()
                    + sparse
            })
            .collect()
    }

    /// The index of the highest-scoring hypothesis (the last of equals; none of none).
    pub fn choose(&self, pool: &[Candidate], source: &[&str]) -> Option<usize> {
        super::model::best_of(&self.scores(pool, source))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate<'a>(words: &[&'a str], lp: f64, rs: f64, beams: (bool, bool)) -> Candidate<'a> {
        Candidate {
            words: words.to_vec(),
            log_prob: lp,
            rescore: rs,
            in_beam: beams.0,
            in_rescore_beam: beams.1,
        }
    }

    #[test]
    fn features_and_scores_by_hand() {
        let source = ["table", "left", "the"];
        let pool = [
            candidate(
                &["walk", "past", "the", "table", "the"],
                -3.0,
                -6.0,
                (true, false),
            ),
            candidate(&["walk", "past", "the", "door"], -2.0, -1.0, (true, true)),
            candidate(&["walk", "left"], -1.0, -0.5, (false, true)),
        ];
        let f = features(&pool, &source);
        let bleu = super::super::bleu::sentence_bleu::<&str>;
        let (a, b, c) = (&pool[0].words, &pool[1].words, &pool[2].words);
        // 5 words (6 with <EOS>), 3 of them in the source ("the" twice, "table"); found by the
        // ensemble's beam alone, whose only other hypothesis is the second; the reranking model's
        // beam found the second and the third.
        let want = [
            -0.5,
            -1.0,
            5.0 / 30.0,
            5.0 / 3.0 / 5.0,
            0.6,
            (5.0f64 / 30.0).powi(2),
            1.0,
            0.0,
            bleu(a, b),
            (bleu(a, b) + bleu(a, c)) / 2.0,
        ];
        for (x, y) in f[0].iter().zip(want) {
            assert!((x - y).abs() < 1e-12, "{:?}", f[0]);
        }
        // In both beams: each agreement leaves itself out.
        assert_eq!(f[1][6..8], [1.0, 1.0]);
        assert!((f[1][8] - bleu(b, a)).abs() < 1e-12);
        assert!((f[1][9] - bleu(b, c)).abs() < 1e-12);
        // The ensemble's beam alone found the other two; the reranking model's beam had no other.
        assert!((f[2][8] - (bleu(c, a) + bleu(c, b)) / 2.0).abs() < 1e-12);
        assert!((f[2][9] - bleu(c, b)).abs() < 1e-12);
        assert!(f[1][9] > 0.0 && f[0][8] > 0.0, "{f:?}");
        // Each word and pair counts once: "the" twice adds its weight once.
        let mut dense = [0.0; DENSE];
        dense[..5].copy_from_slice(&[1.0, 0.5, 0.0, 0.0, 2.0]);
        dense[7] = 3.0;
        let r = Reranker {
            dense,
            ngrams: [("the", 0.25), ("the table", 1.0), ("left", 9.0)]
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
        };
        let s = r.scores(&pool, &source);
        assert!(
            (s[0] - (-0.5 - 0.5 + 1.2 + 0.25 + 1.0)).abs() < 1e-12,
            "{s:?}"
        );
        // The third: -1/3 - 0.5/3/2 + 2 * 1/2 ("left" copied) + 3 (its beam) + 9 ("left").
        let third = -1.0 / 3.0 - 0.5 / 3.0 / 2.0 + 1.0 + 3.0 + 9.0;
        assert!((s[2] - third).abs() < 1e-12, "{s:?}");
        assert_eq!(r.choose(&pool, &source), Some(2));
        // The choice: the pair "the table" outweighs a better log-probability; ties go last.
        let pair = [
            candidate(&["walk", "the", "table"], -1.0, -1.0, (true, false)),
            candidate(&["walk", "a", "table"], -0.5, -0.5, (true, false)),
        ];
        assert_eq!(r.choose(&pair, &source), Some(0));
        let flat = Reranker {
            dense: [0.0; DENSE],
            ngrams: HashMap::new(),
        };
        assert_eq!(flat.choose(&pair, &source), Some(1));
        assert_eq!(flat.choose(&[], &source), None);
    }

    /// `tests/fixtures/reranker_reference.json` (`scripts/fixtures/make_reranker_fixture.py`):
    /// the training script's features, scores and choice, case by case, and its choice among the
    /// hypotheses that name only the source's objects (`decode.faithful`: its `among`, against
    /// [`best_allowed`](crate::nmt::translate::best_allowed)).
    #[test]
    fn features_scores_and_choice_match_the_training_script() {
        #[derive(Deserialize)]
        struct Case {
            source: Vec<String>,
            hypotheses: Vec<Hyp>,
            chosen: usize,
            chosen_faithful: usize,
        }
        #[derive(Deserialize)]
        struct Hyp {
            words: Vec<String>,
            log_prob: f64,
            rescore: f64,
            in_beam: bool,
            in_rescore_beam: bool,
            names_only: bool,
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
        assert_eq!(f.cases.len(), 4);
        assert_eq!(f.cases[2].chosen, 1, "a tie goes to the last");
        assert_ne!(
            f.cases[0].chosen, f.cases[0].chosen_faithful,
            "the first case's best names an object the source lacks"
        );
        for case in &f.cases {
            let source: Vec<&str> = case.source.iter().map(String::as_str).collect();
            let pool: Vec<Candidate> = case
                .hypotheses
                .iter()
                .map(|h| Candidate {
                    words: h.words.iter().map(String::as_str).collect(),
                    log_prob: h.log_prob,
                    rescore: h.rescore,
                    in_beam: h.in_beam,
                    in_rescore_beam: h.in_rescore_beam,
                })
                .collect();
            let got = features(&pool, &source);
            let scores = f.weights.scores(&pool, &source);
            for ((g, s), h) in got.iter().zip(&scores).zip(&case.hypotheses) {
                assert_eq!(h.features.len(), DENSE);
                for (a, b) in g.iter().zip(&h.features) {
                    assert!(
                        (a - b).abs() < 1e-12,
                        "{:?}: {g:?} against {:?}",
                        h.words,
                        h.features
                    );
                }
                assert!(
                    (s - h.score).abs() < 1e-12,
                    "{:?}: {s} against {}",
                    h.words,
                    h.score
                );
            }
            assert_eq!(f.weights.choose(&pool, &source), Some(case.chosen));
            // The fixture's `names_only` is what the decoding reads of each hypothesis.
            let named = crate::classes::named_classes(&case.source);
            for h in &case.hypotheses {
                let n = crate::nmt::translate::named_against(&h.words, &named);
                assert_eq!(h.names_only, n.only, "{:?}", h.words);
            }
            let names_only: Vec<bool> = case.hypotheses.iter().map(|h| h.names_only).collect();
            assert_eq!(
                crate::nmt::translate::best_allowed(&scores, &names_only),
                Some(case.chosen_faithful),
                "{:?}",
                case.source
            );
        }
    }

    #[test]
    fn a_bad_reranker_file_names_itself() {
        let dir = std::env::temp_dir().join(format!("wf-rerank-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("reranker.json");
        // Six dense weights: a reranker of an earlier release, before the beams' features,
        // whose other four weigh nothing.
        std::fs::write(&bad, r#"{"dense": [0, 0, 0, 0, 0, 1], "ngrams": {"a": 2}}"#).unwrap();
        let old = Reranker::load(&bad).unwrap();
        assert_eq!(
            old.dense,
            [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(old.ngrams.get("a"), Some(&2.0));
        std::fs::write(&bad, r#"{"dense": [0, 0, 0, 0, 1], "ngrams": {}}"#).unwrap();
        let e = Reranker::load(&bad).unwrap_err().to_string();
        assert!(
            e.contains("reranker.json") && e.contains("5 dense weights, not 10"),
            "{e}"
        );
        std::fs::write(
            &bad,
            r#"{"dense": [0, 0, 0, 0, 0, 1, 0, 0, 0, 0], "ngrams": {}, "bias": 1}"#,
        )
        .unwrap();
        let e = Reranker::load(&bad).unwrap_err().to_string();
        assert!(e.contains("reranker.json") && e.contains("bias"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! Writing instructions with a trained encoder-decoder: a model folder (a `train-nmt` run or a
//! shipped model: `config.json`, `vocab.json`, `model.safetensors`) loaded as a [`Translator`],
//! keyword phrases to ids, and greedy or beam decoding as the configuration says.

use std::path::Path;

use burn::tensor::Device;

use super::data::{ordered_batches, source_ids};
use super::model::{
    BeamSearch, ModelConfig, Padded, Seq2Seq, beam_score, best_of, ensemble_hypotheses,
};
use super::rerank::{Candidate, Reranker};
use super::train::NmtConfig;
use super::vocab::Vocab;
use crate::error::{Error, Result};
use crate::run_dir;

/// A trained model ready to write instructions.
pub struct Translator {
    pub config: NmtConfig,
    pub vocab: Vocab,
    pub model: Seq2Seq,
    /// The ensemble's further members (`decode.ensemble`), decoded together with `model`.
    pub members: Vec<Seq2Seq>,
    /// The model that reranks the beam's hypotheses (`decode.rescore`).
    pub rescorer: Option<Seq2Seq>,
    /// The learned reranker that chooses among them (`decode.reranker`, with `decode.rescore`).
    pub reranker: Option<Reranker>,
}

impl Translator {
    /// Loads a run folder (or a shipped model folder): `config.json`, `vocab.json` and
    /// `model.safetensors`, and the weights of the ensemble's further members the configuration
    /// names (`decode.ensemble`, files in the folder). A relative folder missing from the working
    /// folder is looked for in the checkout, as every shipped default is ([`crate::shipped`]).
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let dir = &crate::shipped::resolve_shipped(dir);
        let config = NmtConfig::load(&dir.join("config.json"))?;
        let vocab = read_vocab(dir)?;
        let load = |name: &str| load_model(&config.model, vocab.len(), &dir.join(name), device);
        let model = load("model.safetensors")?;
        let members = config
            .decode
            .ensemble
            .iter()
            .map(|name| load(name))
            .collect::<Result<_>>()?;
        let rescorer = config.decode.rescore.as_deref().map(load).transpose()?;
        if config.decode.rescore_beam > 0 && rescorer.is_none() {
            return Err(Error::format(
                dir.join("config.json"),
                "decode.rescore_beam needs decode.rescore (the model whose own beam it is)",
            ));
        }
        let reranker = match (&config.decode.reranker, &rescorer) {
            (None, _) => None,
            (Some(name), Some(_)) => Some(Reranker::load(&dir.join(name))?),
            (Some(_), None) => {
                return Err(Error::format(
                    dir.join("config.json"),
                    "decode.reranker needs decode.rescore (its features include the reranking model's log-probability)",
                ));
            }
        };
        Ok(Self {
            config,
            vocab,
            model,
            members,
            rescorer,
            reranker,
        })
    }

    /// The ids of a keyword phrase; an error when none of its words is known.
    pub fn phrase_ids(&self, words: &[String]) -> Result<Vec<usize>> {
        let ids = source_ids(&self.vocab, words, self.config.train.max_source_len);
        if ids.iter().all(|&i| i == super::vocab::UNK) {
            return Err(Error::Invalid(format!(
                "the phrase `{}` has no word the instruction model knows",
                words.join(" ")
            )));
        }
        Ok(ids)
    }

    /// Whether [`Self::translate`] decodes greedily: a beam of at most 1, no ensemble and no
    /// reranking (either always runs the beam search, of width 1 at least).
    pub fn greedy(&self) -> bool {
        self.config.decode.beam <= 1 && self.members.is_empty() && self.rescorer.is_none()
    }

    /// Writes instructions for tokenised phrases with the configured decoding.
    pub fn translate(&self, phrases: &[Vec<usize>]) -> Vec<Vec<String>> {
        self.decode(phrases)
            .into_iter()
            .map(|d| self.words(&d.hypotheses[d.chosen].words))
            .collect()
    }

    /// The words of `ids`.
    pub fn words(&self, ids: &[usize]) -> Vec<String> {
        ids.iter().map(|&i| self.vocab.words[i].clone()).collect()
    }

    /// Decodes tokenised phrases with the configured decoding, keeping what it chose among: greedy
    /// decoding's one hypothesis (unscored), or the beam's finished hypotheses (joined by those of
    /// the reranking model's own beam, `decode.rescore_beam`) with their log-probabilities under
    /// the ensemble and, with `decode.rescore`, under the reranking model. Under
    /// `decode.faithful` the choice is among those that name no object class the source does not
    /// name, where any does.
    pub fn decode(&self, phrases: &[Vec<usize>]) -> Vec<Decoded> {
        let d = &self.config.decode;
        if self.greedy() {
            // Batches in order, so their outputs follow one another in the phrases' order.
            return ordered_batches(phrases.len(), 64)
                .into_iter()
                .flat_map(|b| {
                    self.model.greedy(
                        &Padded::new(b.iter().map(|&i| phrases[i].clone()).collect()),
                        d.max_len,
                    )
                })
                .zip(phrases)
                .map(|(words, p)| {
                    let named = self.judge(p, [&words])[0];
                    Decoded::unscored(words, named)
                })
                .collect();
        }
        let end = self.vocab.get(".");
        let models: Vec<&Seq2Seq> = std::iter::once(&self.model).chain(&self.members).collect();
        let search = BeamSearch {
            width: d.beam,
            max_len: d.max_len,
            end_after: end,
            length_alpha: d.length_alpha,
        };
        phrases
            .iter()
            .map(|p| {
                let mut hyps = ensemble_hypotheses(&models, p, &search);
                let from_beam = hyps.len();
                let mut in_rescore_beam = vec![false; from_beam];
                // The reranking model's scores, and its own beam joined; none under minimum Bayes
                // risk, which chooses in place of the reranking.
                let others = match &self.rescorer {
                    Some(r) if !d.mbr => {
                        let mut others = rescore(r, p, &hyps, &search);
                        if d.rescore_beam > 0 {
                            let own = BeamSearch {
                                width: d.rescore_beam,
                                ..search
                            };
                            let joined = self.join_rescore_beam(r, &models, p, &own, &mut hyps);
                            for (k, rs) in joined {
                                match rs {
                                    // Found by both searches.
                                    None => in_rescore_beam[k] = true,
                                    Some(rs) => {
                                        others.push(rs);
                                        in_rescore_beam.push(true);
                                    }
                                }
                            }
                        }
                        Some(others)
                    }
                    _ => None,
                };
                let named = self.judge(p, hyps.iter().map(|h| &h.0));
                let chosen = if d.mbr {
                    self.mbr(&hyps, &named)
                } else {
                    let scores = match (&others, &self.reranker) {
                        (Some(others), Some(learned)) => self.learned_scores(
                            learned,
                            p,
                            &hyps,
                            others,
                            from_beam,
                            &in_rescore_beam,
                        ),
                        (Some(others), None) => {
                            rerank_scores(&hyps, others, d.length_alpha, d.rescore_weight)
                        }
                        (None, _) => beam_scores(&hyps, d.length_alpha),
                    };
                    self.best(&scores, &named)
                };
                let hypotheses: Vec<Hypothesis> = hyps
                    .into_iter()
                    .enumerate()
                    .map(|(k, (words, lp))| Hypothesis {
                        words,
                        log_prob: Some(lp),
                        rescore: others.as_ref().map(|o| o[k]),
                        in_beam: k < from_beam,
                        in_rescore_beam: in_rescore_beam[k],
                        names_only: named[k].only,
                        keywords: named[k].keywords,
                    })
                    .collect();
                match chosen {
                    Some(chosen) => Decoded { hypotheses, chosen },
                    // A search that finished nothing writes nothing.
                    None => Decoded::unscored(
                        Vec::new(),
                        Named {
                            only: true,
                            keywords: 0,
                        },
                    ),
                }
            })
            .collect()
    }

    /// The index of the best of `scores` (one per hypothesis, `named` what each names of the
    /// source's object classes) with `decode.coverage_bonus` for each of the source's it names,
    /// among those that name no other under `decode.faithful` (none of none).
    fn best(&self, scores: &[f64], named: &[Named]) -> Option<usize> {
        let d = &self.config.decode;
        let mut scores = scores.to_vec();
        if d.coverage_bonus != 0.0 {
            for (s, n) in scores.iter_mut().zip(named) {
                *s += d.coverage_bonus * n.keywords as f64;
            }
        }
        match d.faithful {
            true => best_allowed(&scores, &named.iter().map(|n| n.only).collect::<Vec<_>>()),
            false => best_of(&scores),
        }
    }

    /// Minimum Bayes risk's choice ([`super::bleu::mbr_choice`]), among the hypotheses that name
    /// no object class the source does not name (`named`) under `decode.faithful`, where any does.
    fn mbr(&self, hyps: &[(Vec<usize>, f64)], named: &[Named]) -> Option<usize> {
        let keep: Vec<usize> = (0..hyps.len()).filter(|&k| named[k].only).collect();
        if !self.config.decode.faithful || keep.is_empty() {
            return super::bleu::mbr_choice(hyps);
        }
        let kept: Vec<(Vec<usize>, f64)> = keep.iter().map(|&k| hyps[k].clone()).collect();
        super::bleu::mbr_choice(&kept).map(|k| keep[k])
    }

    /// What each hypothesis names of the source's object classes ([`named_against`]).
    fn judge<'a>(
        &self,
        source: &[usize],
        hyps: impl IntoIterator<Item = &'a Vec<usize>>,
    ) -> Vec<Named> {
        let named = crate::classes::named_classes(&self.words(source));
        hyps.into_iter()
            .map(|w| named_against(&self.words(w), &named))
            .collect()
    }

    /// The reranking model's own beam (`decode.rescore_beam`) joined to the ensemble's `hyps`:
    /// each of its hypotheses the ensemble's beam did not find is appended to `hyps` with its
    /// log-probability under the ensemble (the mean of the members' teacher-forced ones, as the
    /// ensemble's beam averages them at each step). Per hypothesis of the reranking model's beam,
    /// its index in `hyps` and, for an appended one, its log-probability under the reranking model
    /// (`None` for one the ensemble's beam had found).
    fn join_rescore_beam(
        &self,
        rescorer: &Seq2Seq,
        models: &[&Seq2Seq],
        source: &[usize],
        search: &BeamSearch,
        hyps: &mut Vec<(Vec<usize>, f64)>,
    ) -> Vec<(usize, Option<f64>)> {
        let mut joined = Vec::new();
        let mut new: Vec<(Vec<usize>, f64)> = Vec::new();
        for (words, rs) in ensemble_hypotheses(&[rescorer], source, search) {
            match hyps.iter().position(|h| h.0 == words) {
                Some(k) => joined.push((k, None)),
                None if new.iter().any(|h| h.0 == words) => {}
                None => new.push((words, rs)),
            }
        }
        let words: Vec<Vec<usize>> = new.iter().map(|h| h.0.clone()).collect();
        let mut ensemble = vec![0.0; words.len()];
        for m in models {
            for (e, lp) in
                ensemble
                    .iter_mut()
                    .zip(m.sequence_log_probs(source, &words, search.max_len))
            {
                *e += lp / models.len() as f64;
            }
        }
        for ((words, rs), lp) in new.into_iter().zip(ensemble) {
            joined.push((hyps.len(), Some(rs)));
            hyps.push((words, lp));
        }
        joined
    }

    /// Each hypothesis's score by `learned`, on the words of the source's ids and of each
    /// hypothesis: the first `from_beam` of `hyps` found by the ensemble's beam, the rest by the
    /// reranking model's alone; `in_rescore_beam` per hypothesis.
    fn learned_scores(
        &self,
        learned: &Reranker,
        source: &[usize],
        hyps: &[(Vec<usize>, f64)],
        others: &[f64],
        from_beam: usize,
        in_rescore_beam: &[bool],
    ) -> Vec<f64> {
        let word = |&i: &usize| self.vocab.words[i].as_str();
        let source: Vec<&str> = source.iter().map(word).collect();
        let pool: Vec<Candidate> = hyps
            .iter()
            .zip(others)
            .enumerate()
            .map(|(k, ((w, lp), rs))| Candidate {
                words: w.iter().map(word).collect(),
                log_prob: *lp,
                rescore: *rs,
                in_beam: k < from_beam,
                in_rescore_beam: in_rescore_beam[k],
            })
            .collect();
        learned.scores(&pool, &source)
    }
}

/// One phrase decoded ([`Translator::decode`]): the hypotheses chosen among and which was chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoded {
    pub hypotheses: Vec<Hypothesis>,
    pub chosen: usize,
}

impl Decoded {
    /// One unscored hypothesis, chosen: greedy decoding's.
    fn unscored(words: Vec<usize>, named: Named) -> Self {
        Decoded {
            hypotheses: vec![Hypothesis {
                words,
                log_prob: None,
                rescore: None,
                in_beam: true,
                in_rescore_beam: false,
                names_only: named.only,
                keywords: named.keywords,
            }],
            chosen: 0,
        }
    }
}

/// A hypothesis of [`Translator::decode`]: its words (without the final `<EOS>`), its total
/// log-probability under the ensemble (`None` for greedy decoding's) and under the reranking model.
#[derive(Clone, Debug, PartialEq)]
pub struct Hypothesis {
    pub words: Vec<usize>,
    pub log_prob: Option<f64>,
    pub rescore: Option<f64>,
    /// Found by the ensemble's search (greedy decoding's or the beam's).
    pub in_beam: bool,
    /// Found by the reranking model's own beam (`decode.rescore_beam`).
    pub in_rescore_beam: bool,
    /// Names no object class the source does not name (`decode.faithful` chooses among these).
    pub names_only: bool,
    /// How many of the source's object classes it names (`decode.coverage_bonus` counts these).
    pub keywords: usize,
}

/// Each hypothesis's [`beam_score`].
fn beam_scores(hyps: &[(Vec<usize>, f64)], length_alpha: f64) -> Vec<f64> {
    hyps.iter()
        .map(|(w, lp)| beam_score(w, *lp, length_alpha))
        .collect()
}

/// What a sentence names of its source's object classes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Named {
    /// It names no class beyond the source's.
    pub only: bool,
    /// How many of the source's it names.
    pub keywords: usize,
}

/// What a sentence names of `named` (the source's classes, sorted), both read by
/// [`crate::classes::named_classes`].
pub fn named_against(sentence: &[String], named: &[u32]) -> Named {
    let found = crate::classes::named_classes(sentence);
    let keywords = found
        .iter()
        .filter(|c| named.binary_search(c).is_ok())
        .count();
    Named {
        only: keywords == found.len(),
        keywords,
    }
}

/// The index of the best of `scores` among those `allowed`, or of all of them where none is
/// (none of none).
pub fn best_allowed(scores: &[f64], allowed: &[bool]) -> Option<usize> {
    if !allowed.contains(&true) {
        return best_of(scores);
    }
    // The last of equals, as `best_of` takes it.
    (0..scores.len())
        .filter(|&k| allowed[k])
        .max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
}

/// Each hypothesis's total log-probability under `rescorer`, teacher-forced
/// ([`Seq2Seq::sequence_log_probs`]).
fn rescore(
    rescorer: &Seq2Seq,
    source: &[usize],
    hyps: &[(Vec<usize>, f64)],
    search: &BeamSearch,
) -> Vec<f64> {
    let words: Vec<Vec<usize>> = hyps.iter().map(|(w, _)| w.clone()).collect();
    rescorer.sequence_log_probs(source, &words, search.max_len)
}

/// Each hypothesis's [`beam_score`] plus `weight` times its [`beam_score`] under `others` (the
/// reranking model's log-probabilities).
fn rerank_scores(
    hyps: &[(Vec<usize>, f64)],
    others: &[f64],
    length_alpha: f64,
    weight: f64,
) -> Vec<f64> {
    hyps.iter()
        .zip(others)
        .map(|((w, lp), o)| {
            beam_score(w, *lp, length_alpha) + weight * beam_score(w, *o, length_alpha)
        })
        .collect()
}

/// The words of the hypothesis (of `hyps`, a search's of at most `search.max_len` words for
/// `source`) whose length-normalised log-probability ([`beam_score`]) plus `weight` times the same
/// under `rescorer` is highest (none of none).
pub fn rerank(
    rescorer: &Seq2Seq,
    source: &[usize],
    hyps: Vec<(Vec<usize>, f64)>,
    search: &BeamSearch,
    weight: f64,
) -> Vec<usize> {
    let others = rescore(rescorer, source, &hyps, search);
    match best_of(&rerank_scores(&hyps, &others, search.length_alpha, weight)) {
        Some(k) => hyps.into_iter().nth(k).map(|h| h.0).unwrap_or_default(),
        None => Vec::new(),
    }
}

/// A model of `config` with the parameters of `path`: a model folder's `model.safetensors` or a
/// checkpoint's `model.bpk`; a missing or misshapen tensor is an error naming it.
pub fn load_model(
    config: &ModelConfig,
    vocab: usize,
    path: &Path,
    device: &Device,
) -> Result<Seq2Seq> {
    let mut model = config.init(vocab, device)?;
    run_dir::load_weights(&mut model, path, "model weights")?;
    Ok(model)
}

/// The vocabulary of a model folder (`vocab.json`).
pub(crate) fn read_vocab(dir: &Path) -> Result<Vocab> {
    let path = dir.join("vocab.json");
    if !path.exists() {
        return Err(Error::Missing {
            path,
            what: "the model's vocabulary (vocab.json)".into(),
        });
    }
    let words: Vec<String> = crate::io::read_json(&path)?;
    if words.len() < 3 || words[..3] != super::vocab::SPECIALS {
        return Err(Error::format(
            &path,
            "a vocabulary starts with <PAD>, <UNK>, <EOS>",
        ));
    }
    Ok(Vocab::from_words(words))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names_only(sentence: &[String], named: &[u32]) -> bool {
        named_against(sentence, named).only
    }

    fn keywords_named(sentence: &[String], named: &[u32]) -> usize {
        named_against(sentence, named).keywords
    }

    #[test]
    fn only_hypotheses_naming_the_sources_objects_are_chosen_where_any_is() {
        let words = |s: &str| -> Vec<String> { s.split_whitespace().map(String::from).collect() };
        let named = crate::classes::named_classes(&words("door ahead plant left dining table"));
        assert!(names_only(
            &words("enter the door and stop at the plant"),
            &named
        ));
        // The dining table is named, a table of its own is not.
        assert!(names_only(&words("stop at the dining table"), &named));
        assert!(!names_only(&words("stop at the table"), &named));
        assert!(!names_only(
            &words("enter the door and stop at the sink"),
            &named
        ));
        // Words that name no class (rooms) are not checked; stairs are a class.
        assert!(names_only(
            &words("walk into the hallway and turn left"),
            &named
        ));
        assert!(!names_only(&words("walk up the stairs"), &named));
        // The door and the plant of the three; the sink is not the source's.
        assert_eq!(
            keywords_named(&words("pass the door and the plant to the sink"), &named),
            2
        );
        assert_eq!(keywords_named(&words("turn left"), &named), 0);
        assert_eq!(
            best_allowed(&[3.0, 2.0, 1.0], &[false, true, true]),
            Some(1)
        );
        assert_eq!(
            best_allowed(&[3.0, 2.0, 1.0], &[false, false, true]),
            Some(2)
        );
        // None allowed: the best of all.
        assert_eq!(best_allowed(&[1.0, 3.0], &[false, false]), Some(1));
        assert_eq!(best_allowed(&[], &[]), None);
        // Ties go to the last, as `best_of`'s; a disallowed one never wins, even against -inf.
        assert_eq!(
            best_allowed(&[2.0, 5.0, 2.0, 1.0], &[true, false, true, true]),
            Some(2)
        );
        assert_eq!(
            best_allowed(&[f64::NEG_INFINITY, f64::NEG_INFINITY], &[true, false]),
            Some(0)
        );
    }
}

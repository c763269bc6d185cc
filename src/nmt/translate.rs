//! Writing instructions with a trained encoder-decoder: a model folder (a `train-nmt` run or a
//! shipped model: `config.json`, `vocab.json`, `model.safetensors`) loaded as a [`Translator`],
//! keyword phrases to ids, and greedy or beam decoding as the configuration says.

use std::path::Path;

use burn::tensor::Device;

use super::data::{ordered_batches, source_ids};
use super::model::{
    BeamSearch, ModelConfig, Padded, Seq2Seq, beam_score, best_of, ensemble_hypotheses,
};
use super::rerank::Reranker;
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
    /// decoding's one hypothesis (unscored), or the beam's finished hypotheses with their
    /// log-probabilities under the ensemble and, with `decode.rescore`, under the reranking model.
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
                .map(Decoded::unscored)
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
                let hyps = ensemble_hypotheses(&models, p, &search);
                // Minimum Bayes risk, when asked, chooses in place of the reranking.
                let (chosen, others) = if d.mbr {
                    (super::bleu::mbr_choice(&hyps), None)
                } else if let Some(r) = &self.rescorer {
                    let others = rescore(r, p, &hyps, &search);
                    let chosen = match &self.reranker {
                        Some(learned) => self.learned_choice(learned, p, &hyps, &others),
                        None => rerank_choice(&hyps, &others, d.length_alpha, d.rescore_weight),
                    };
                    (chosen, Some(others))
                } else {
                    (best_index(&hyps, d.length_alpha), None)
                };
                let hypotheses: Vec<Hypothesis> = hyps
                    .into_iter()
                    .enumerate()
                    .map(|(k, (words, lp))| Hypothesis {
                        words,
                        log_prob: Some(lp),
                        rescore: others.as_ref().map(|o| o[k]),
                    })
                    .collect();
                match chosen {
                    Some(chosen) => Decoded { hypotheses, chosen },
                    // A search that finished nothing writes nothing.
                    None => Decoded::unscored(Vec::new()),
                }
            })
            .collect()
    }

    /// The hypothesis `learned` scores highest, on the words of the source's ids and of each
    /// hypothesis (none of none).
    fn learned_choice(
        &self,
        learned: &Reranker,
        source: &[usize],
        hyps: &[(Vec<usize>, f64)],
        others: &[f64],
    ) -> Option<usize> {
        let word = |&i: &usize| self.vocab.words[i].as_str();
        let source: Vec<&str> = source.iter().map(word).collect();
        let scored: Vec<(Vec<&str>, f64, f64)> = hyps
            .iter()
            .zip(others)
            .map(|((w, lp), rs)| (w.iter().map(word).collect(), *lp, *rs))
            .collect();
        learned.choose(&scored, &source)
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
    fn unscored(words: Vec<usize>) -> Self {
        Decoded {
            hypotheses: vec![Hypothesis {
                words,
                log_prob: None,
                rescore: None,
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
}

/// The index of the hypothesis of the best [`beam_score`] (none of none).
fn best_index(hyps: &[(Vec<usize>, f64)], length_alpha: f64) -> Option<usize> {
    let scores: Vec<f64> = hyps
        .iter()
        .map(|(w, lp)| beam_score(w, *lp, length_alpha))
        .collect();
    best_of(&scores)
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

/// The index of the hypothesis whose [`beam_score`] plus `weight` times its [`beam_score`] under
/// `others` (the reranking model's log-probabilities) is highest (none of none).
fn rerank_choice(
    hyps: &[(Vec<usize>, f64)],
    others: &[f64],
    length_alpha: f64,
    weight: f64,
) -> Option<usize> {
    let scores: Vec<f64> = hyps
        .iter()
        .zip(others)
        .map(|((w, lp), o)| {
            beam_score(w, *lp, length_alpha) + weight * beam_score(w, *o, length_alpha)
        })
        .collect();
    best_of(&scores)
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
    match rerank_choice(&hyps, &others, search.length_alpha, weight) {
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

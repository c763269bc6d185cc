//! The encoder-decoder (thesis section 4.4.2, Figure FC4.2): an embedding and a GRU encoder read the
//! keyword phrase, and a GRU decoder, started from the encoder's final state, writes the instruction.
//! `configs/nmt_thesis.json` is that plain model; `configs/nmt_attention.json` adds a bidirectional
//! encoder (each direction half the hidden size, their final states concatenated start the decoder),
//! Luong's "general" attention over the encoder outputs, dropout and label smoothing.
//!
//! Decoding never emits `<PAD>` or `<UNK>`; `<EOS>` doubles as the decoder's start symbol.

use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, Embedding, EmbeddingConfig, Linear, LinearConfig};
use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use wayfinder_ops::cross_entropy::{Targets, linear_cross_entropy};

use super::gru::Gru;
use super::vocab::{EOS, PAD, UNK};
use crate::error::{Error, Result};

/// The architecture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Word embedding size (source and target have their own tables).
    pub embedding: usize,
    /// Decoder state size; a bidirectional encoder gives each direction half of it.
    pub hidden: usize,
    pub bidirectional: bool,
    pub attention: bool,
    /// Dropout on the embeddings and before the output layer (0 for none).
    #[serde(default)]
    pub dropout: f64,
}

/// The encoder-decoder.
#[derive(Module, Debug)]
pub struct Seq2Seq {
    pub source_embedding: Embedding,
    pub target_embedding: Embedding,
    pub encoder: Gru,
    pub encoder_reverse: Option<Gru>,
    pub decoder: Gru,
    /// Attention's `W_a` (score = decoder state · W_a encoder output).
    pub attention_in: Option<Linear>,
    /// Attention's `W_c` (combined = tanh(W_c [context; state])).
    pub attention_out: Option<Linear>,
    pub output: Linear,
    pub dropout: Dropout,
}

/// A padded batch of token ids, batch-major, with its lengths.
#[derive(Clone, Debug)]
pub struct Padded {
    pub ids: Vec<Vec<usize>>,
    pub max_len: usize,
}

impl Padded {
    pub fn new(ids: Vec<Vec<usize>>) -> Self {
        let max_len = ids.iter().map(|s| s.len()).max().unwrap_or(0);
        Self { ids, max_len }
    }

    pub fn batch(&self) -> usize {
        self.ids.len()
    }

    /// The ids of every step, batch-major (`[batch * max_len]`), `<PAD>` past each sequence's
    /// end, each sequence shifted right by `shift` steps behind `<EOS>`s (the decoder's inputs:
    /// step t reads token t - 1).
    fn steps(&self, shift: usize) -> Vec<i64> {
        let s = self.max_len;
        self.ids
            .iter()
            .flat_map(|seq| {
                (0..s).map(move |t| match t.checked_sub(shift) {
                    None => EOS as i64,
                    Some(k) => seq.get(k).copied().unwrap_or(PAD) as i64,
                })
            })
            .collect()
    }
}

/// What the encoder gives the decoder.
pub struct Encoded {
    /// `[batch, source_len, hidden]`.
    pub outputs: Tensor<3>,
    /// The decoder's initial state `[batch, hidden]`.
    pub state: Tensor<2>,
    /// `[batch, 1, source_len]`: 0 on real tokens, a large negative number on padding.
    pub mask_bias: Tensor<3>,
    /// `W_a` applied to the outputs, `[batch, source_len, hidden]` (attention models only).
    pub keys: Option<Tensor<3>>,
}

fn ids_tensor(ids: Vec<i64>, device: &Device) -> Tensor<2, Int> {
    let n = ids.len();
    Tensor::from_data(TensorData::new(ids, [n, 1]), device)
}

impl ModelConfig {
    pub fn check(&self) -> Result<()> {
        if self.embedding == 0 || self.hidden == 0 {
            return Err(Error::Invalid(
                "model: embedding and hidden must be positive".into(),
            ));
        }
        if self.bidirectional && !self.hidden.is_multiple_of(2) {
            return Err(Error::Invalid(format!(
                "model: a bidirectional encoder needs an even hidden size, got {}",
                self.hidden
            )));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(Error::Invalid(format!(
                "model: dropout {} is not in [0, 1)",
                self.dropout
            )));
        }
        Ok(())
    }

    /// A freshly initialised model for a vocabulary of `vocab` words.
    pub fn init(&self, vocab: usize, device: &Device) -> Result<Seq2Seq> {
        self.check()?;
        let (e, h) = (self.embedding, self.hidden);
        let enc_h = if self.bidirectional { h / 2 } else { h };
        let linear =
            |a: usize, b: usize, bias: bool| LinearConfig::new(a, b).with_bias(bias).init(device);
        Ok(Seq2Seq {
            source_embedding: EmbeddingConfig::new(vocab, e).init(device),
            target_embedding: EmbeddingConfig::new(vocab, e).init(device),
            encoder: Gru::new(e, enc_h, device),
            encoder_reverse: self.bidirectional.then(|| Gru::new(e, enc_h, device)),
            decoder: Gru::new(e, h, device),
            attention_in: self.attention.then(|| linear(h, h, false)),
            attention_out: self.attention.then(|| linear(2 * h, h, false)),
            output: linear(h, vocab, true),
            dropout: DropoutConfig::new(self.dropout).init(),
        })
    }
}

impl Seq2Seq {
    pub fn vocab_size(&self) -> usize {
        self.output.weight.dims()[1]
    }

    fn device(&self) -> Device {
        self.output.weight.device()
    }

    fn embed(&self, table: &Embedding, ids: Vec<i64>) -> Tensor<2> {
        let device = self.device();
        let b = ids.len();
        let x = table.forward(ids_tensor(ids, &device));
        let e = x.dims()[2];
        self.dropout.forward(x.reshape([b, e]))
    }

    /// The embeddings `[batch, steps, embedding]` of `ids` (`[batch * steps]`, batch-major),
    /// dropout applied (keyed, with `keys`, at `site`).
    fn embed_steps(
        &self,
        table: &Embedding,
        ids: Vec<i64>,
        [b, s]: [usize; 2],
        keys: Option<&[u64]>,
        site: u64,
    ) -> Tensor<3> {
        let ids = Tensor::<2, Int>::from_data(TensorData::new(ids, [b, s]), &self.device());
        self.drop(table.forward(ids), keys, site)
    }

    /// Dropout of `x` (`[batch, steps, features]`) while training: with `keys` (one per row),
    /// row i's mask is a function of `keys[i]`, `site`, the step and the feature alone
    /// ([`keyed_mask`]), so the rows of a batch split over processes draw the masks that one
    /// process would; without, Burn's dropout from the device's generator.
    fn drop(&self, x: Tensor<3>, keys: Option<&[u64]>, site: u64) -> Tensor<3> {
        let p = self.dropout.prob;
        match keys {
            Some(keys) if p > 0.0 && x.device().is_autodiff() => {
                let (dims, device) = (x.dims(), x.device());
                let mask = keyed_mask(keys, site, dims, p);
                x * Tensor::<3>::from_data(TensorData::new(mask, dims), &device)
            }
            _ => self.dropout.forward(x),
        }
    }

    /// Encodes a padded batch of sources (every source has at least one token).
    pub fn encode(&self, source: &Padded) -> Encoded {
        self.encode_keyed(source, None)
    }

    fn encode_keyed(&self, source: &Padded, keys: Option<&[u64]>) -> Encoded {
        let device = self.device();
        let (b, s) = (source.batch(), source.max_len);
        let ids = source.steps(0);
        let keep: Vec<bool> = (0..b * s)
            .map(|k| k % s < source.ids[k / s].len())
            .collect();
        let inputs = self.embed_steps(&self.source_embedding, ids, [b, s], keys, 1);
        let (fwd, fwd_last) = self
            .encoder
            .forward(inputs.clone(), Some(&keep), None, false);
        let (outputs, state) = match &self.encoder_reverse {
            Some(rev) => {
                let (bwd, bwd_last) = rev.forward(inputs, Some(&keep), None, true);
                (
                    Tensor::cat(vec![fwd, bwd], 2),
                    Tensor::cat(vec![fwd_last, bwd_last], 1),
                )
            }
            None => (fwd, fwd_last),
        };
        let mask: Vec<f32> = source
            .ids
            .iter()
            .flat_map(|ids| (0..s).map(move |t| if t < ids.len() { 0.0 } else { -1e9 }))
            .collect();
        let mask_bias = Tensor::from_data(TensorData::new(mask, [b, 1, s]), &device);
        let keys = self
            .attention_in
            .as_ref()
            .map(|w| w.forward(outputs.clone()));
        Encoded {
            outputs,
            state,
            mask_bias,
            keys,
        }
    }

    /// The pre-output features of decoder states `states` (`[batch, steps, hidden]`): the states
    /// themselves, or attention's combined vectors.
    fn features(&self, enc: &Encoded, states: Tensor<3>) -> Tensor<3> {
        match (&enc.keys, &self.attention_out) {
            (Some(keys), Some(w_c)) => {
                let scores =
                    states.clone().matmul(keys.clone().swap_dims(1, 2)) + enc.mask_bias.clone();
                let weights = softmax(scores, 2);
                let context = weights.matmul(enc.outputs.clone());
                w_c.forward(Tensor::cat(vec![context, states], 2)).tanh()
            }
            _ => states,
        }
    }

    /// The output layer's logits, `[batch, steps, vocab]`.
    fn logits(&self, enc: &Encoded, states: Tensor<3>) -> Tensor<3> {
        let f = self.dropout.forward(self.features(enc, states));
        self.output.forward(f)
    }

    /// The output layer's inputs under teacher forcing for `target`, dropout applied: `[batch,
    /// target_len, hidden]`.
    fn teacher_forced(&self, source: &Padded, target: &Padded, keys: Option<&[u64]>) -> Tensor<3> {
        let enc = self.encode_keyed(source, keys);
        let (b, t) = (target.batch(), target.max_len);
        let inputs = self.embed_steps(&self.target_embedding, target.steps(1), [b, t], keys, 2);
        let (states, _) = self
            .decoder
            .forward(inputs, None, Some(enc.state.clone()), false);
        self.drop(self.features(&enc, states), keys, 3)
    }

    /// Teacher-forced logits for `target` (each target ends with `<EOS>`): step t reads target t-1
    /// (`<EOS>` at step 0). `[batch, target_len, vocab]`.
    pub fn forward(&self, source: &Padded, target: &Padded) -> Tensor<3> {
        self.output
            .forward(self.teacher_forced(source, target, None))
    }

    /// Mean token negative log-likelihood of `target` (padding masked) with label smoothing `eps`
    /// (the loss that is optimised), and the sum of the plain NLL with the token count (for
    /// perplexity). On `flex` the output layer and the loss are one host operation
    /// ([`wayfinder_ops::cross_entropy`]); elsewhere Burn's `log_softmax` and `gather`. Dropout
    /// from the device's generator ([`Self::loss_keyed`] for keyed masks).
    pub fn loss(
        &self,
        source: &Padded,
        target: &Padded,
        eps: f64,
    ) -> (Tensor<1>, Tensor<1>, usize) {
        self.loss_keyed(source, target, eps, None)
    }

    /// [`Self::loss`] with dropout masks keyed by row (`keys`, one per example; see
    /// [`Self::drop`]): what training uses.
    pub fn loss_keyed(
        &self,
        source: &Padded,
        target: &Padded,
        eps: f64,
        keys: Option<&[u64]>,
    ) -> (Tensor<1>, Tensor<1>, usize) {
        let device = self.device();
        let (b, t) = (target.batch(), target.max_len);
        let mut targets = Vec::with_capacity(b * t);
        let mut keep = Vec::with_capacity(b * t);
        for seq in &target.ids {
            for step in 0..t {
                targets.push(seq.get(step).copied().unwrap_or(PAD));
                keep.push(step < seq.len());
            }
        }
        let tokens = keep.iter().filter(|&&k| k).count();
        let features = self.teacher_forced(source, target, keys);
        if wayfinder_ops::dispatch::is_host(&device) {
            // The output layer and its loss as one host operation (one [rows, vocab] buffer).
            let [_, _, f] = features.dims();
            let bias = match &self.output.bias {
                Some(bias) => bias.val(),
                None => Tensor::zeros([self.vocab_size()], &device),
            };
            let targets = Targets {
                ids: targets.iter().map(|&w| w as u32).collect(),
                keep,
                smoothing: eps,
            };
            let out = linear_cross_entropy(
                features.reshape([b * t, f]),
                self.output.weight.val(),
                bias,
                targets,
            );
            return (out.clone().narrow(0, 0, 1), out.narrow(0, 1, 1), tokens);
        }
        let logits = self.output.forward(features);
        let v = logits.dims()[2];
        let logp = log_softmax(logits.reshape([b * t, v]), 1);
        let targets: Vec<i64> = targets.into_iter().map(|w| w as i64).collect();
        let mask: Vec<f32> = keep.into_iter().map(|k| f32::from(u8::from(k))).collect();
        let targets = Tensor::<2, Int>::from_data(TensorData::new(targets, [b * t, 1]), &device);
        let mask = Tensor::<1>::from_data(TensorData::new(mask, [b * t]), &device);
        let nll = logp.clone().gather(1, targets).reshape([b * t]).neg() * mask.clone();
        let nll_sum = nll.sum();
        let n = tokens.max(1) as f64;
        let loss = if eps > 0.0 {
            let smooth = (logp.mean_dim(1).reshape([b * t]).neg() * mask).sum();
            nll_sum.clone().mul_scalar((1.0 - eps) / n) + smooth.mul_scalar(eps / n)
        } else {
            nll_sum.clone().div_scalar(n)
        };
        (loss, nll_sum, tokens)
    }

    /// One decoder step for a batch: `(log-probabilities [batch, vocab], new state)`.
    fn decode_step(&self, enc: &Encoded, ids: Vec<i64>, h: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let (logits, h) = self.decode_logits(enc, ids, h);
        (log_softmax(logits, 1), h)
    }

    /// One decoder step's logits, `<pad>` and `<unk>` banned, and the new state: greedy decoding
    /// needs only their argmax, the same as the log-probabilities'.
    pub(crate) fn decode_logits(
        &self,
        enc: &Encoded,
        ids: Vec<i64>,
        h: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        let x = self.embed(&self.target_embedding, ids);
        let h = self.decoder.step(self.decoder.project_input(x), h);
        let [b, hd] = h.dims();
        let logits = self.logits(enc, h.clone().reshape([b, 1, hd]));
        let v = logits.dims()[2];
        (banned(logits.reshape([b, v])), h)
    }

    /// Greedy decoding of a batch, at most `max_len` words each (without the final `<EOS>`).
    /// On `flex` (inference) the decoder runs on the host ([`super::host`]).
    pub fn greedy(&self, source: &Padded, max_len: usize) -> Vec<Vec<usize>> {
        if wayfinder_ops::dispatch::is_host_inference(&self.device()) {
            return super::host::greedy(self, source, max_len);
        }
        self.greedy_tensors(&self.encode(source), max_len)
    }

    /// [`Self::greedy`] as Burn tensor operations.
    pub(crate) fn greedy_tensors(&self, enc: &Encoded, max_len: usize) -> Vec<Vec<usize>> {
        let mut h = enc.state.clone();
        greedy_words(enc.state.dims()[0], max_len, |last| {
            let ids = last.iter().map(|&w| w as i64).collect();
            let (logits, next) = self.decode_logits(enc, ids, h.clone());
            h = next;
            let best = logits.argmax(1).into_data();
            let best: Vec<i64> = best.try_into_vec_as::<i64>().unwrap_or_default();
            best.into_iter().map(|w| w as usize).collect()
        })
    }

    /// Beam search for one source: the hypothesis of the best [`beam_score`] ([`BeamSearch`]).
    pub fn beam(&self, source: &[usize], search: &BeamSearch) -> Vec<usize> {
        best_hypothesis(self.beam_hypotheses(source, search), search.length_alpha)
    }

    /// The log-probability of each of `targets` (words, without the final `<EOS>`) as this model
    /// writes it for `source`: teacher-forced, `<pad>` and `<unk>` banned, the final `<EOS>`
    /// counted where the target is shorter than `max_len` (one cut at the length limit never
    /// wrote it), as [`ensemble_hypotheses`] scores a hypothesis. What reranking a beam's
    /// hypotheses by another model reads (`decode.rescore`).
    pub fn sequence_log_probs(
        &self,
        source: &[usize],
        targets: &[Vec<usize>],
        max_len: usize,
    ) -> Vec<f64> {
        if targets.is_empty() {
            return Vec::new();
        }
        let sources = Padded::new(vec![source.to_vec(); targets.len()]);
        let ended = Padded::new(
            targets
                .iter()
                .map(|t| t.iter().copied().chain([EOS]).collect())
                .collect(),
        );
        let logits = self.forward(&sources, &ended);
        let [b, t, v] = logits.dims();
        let logp: Vec<f32> = log_softmax(banned(logits.reshape([b * t, v])), 1)
            .into_data()
            .try_into_vec_as::<f32>()
            .expect("log-probabilities as f32");
        ended
            .ids
            .iter()
            .enumerate()
            .map(|(i, seq)| {
                let counted = if targets[i].len() < max_len {
                    seq.len()
                } else {
                    targets[i].len()
                };
                seq[..counted]
                    .iter()
                    .enumerate()
                    .map(|(k, &w)| logp[(i * t + k) * v + w] as f64)
                    .sum()
            })
            .collect()
    }

    /// The finished hypotheses of [`Self::beam`]'s search (words, total log-probability counting
    /// the final `<EOS>`), in the order they finished: what minimum-Bayes-risk decoding chooses
    /// among ([`super::bleu::mbr_choice`]).
    pub fn beam_hypotheses(&self, source: &[usize], search: &BeamSearch) -> Vec<(Vec<usize>, f64)> {
        ensemble_hypotheses(&[self], source, search)
    }
}

/// How a beam search runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamSearch {
    /// Hypotheses kept at each step (at least 1).
    pub width: usize,
    /// Longest instruction, in words.
    pub max_len: usize,
    /// A hypothesis ends (`<EOS>`) only right after this word: every R2R instruction ends with a
    /// full stop, and without it the mean log-probability favours stopping early after a dangling
    /// "and".
    pub end_after: Option<usize>,
    /// The length normalisation of [`beam_score`] (1: the mean log-probability per word).
    pub length_alpha: f64,
}

/// [`Seq2Seq::beam_hypotheses`] of an ensemble: models of one vocabulary, each encoding the
/// source and keeping its own decoder states, whose log-probabilities are averaged at each step
/// (one model: that model's search).
///
/// # Panics
/// Unless there is a model and all have the vocabulary of the first.
pub fn ensemble_hypotheses(
    models: &[&Seq2Seq],
    source: &[usize],
    search: &BeamSearch,
) -> Vec<(Vec<usize>, f64)> {
    let &BeamSearch {
        width,
        max_len,
        end_after,
        length_alpha,
    } = search;
    let first = models.first().expect("an ensemble of no model");
    let width = width.max(1);
    let v = first.vocab_size();
    assert!(
        models.iter().all(|m| m.vocab_size() == v),
        "an ensemble of models of different vocabularies"
    );
    let encs: Vec<Encoded> = models
        .iter()
        .map(|m| m.encode(&Padded::new(vec![source.to_vec()])))
        .collect();
    // (words, total log-probability) of the live beams; their states are the rows of each
    // model's `h`.
    let mut live: Vec<(Vec<usize>, f64)> = vec![(Vec::new(), 0.0)];
    let mut hs: Vec<Tensor<2>> = encs.iter().map(|e| e.state.clone()).collect();
    let mut finished: Vec<(Vec<usize>, f64)> = Vec::new();
    let score = |w: &[usize], lp: f64| beam_score(w, lp, length_alpha);
    for _ in 0..=max_len {
        // Every live hypothesis has as many words as steps taken: at `max_len` they are all
        // finished, cut where greedy decoding cuts.
        if live.first().is_some_and(|(w, _)| w.len() >= max_len) {
            finished.append(&mut live);
            break;
        }
        let k = live.len();
        let last: Vec<i64> = live
            .iter()
            .map(|(w, _)| *w.last().unwrap_or(&EOS) as i64)
            .collect();
        let (logps, nexts): (Vec<Tensor<2>>, Vec<Tensor<2>>) = models
            .iter()
            .zip(&encs)
            .zip(hs)
            .map(|((m, enc), h)| m.decode_step(&repeat_encoded(enc, k), last.clone(), h))
            .unzip();
        let mut logp = logps
            .into_iter()
            .reduce(|a, b| a + b)
            .expect("an ensemble of no model");
        if models.len() > 1 {
            logp = logp.div_scalar(models.len() as f32);
        }
        let logp: Vec<f32> = logp
            .into_data()
            .try_into_vec_as::<f32>()
            .unwrap_or_default();
        let mut candidates: Vec<(usize, usize, f64)> = Vec::with_capacity(k * width);
        for (bi, (words, total)) in live.iter().enumerate() {
            let row = &logp[bi * v..(bi + 1) * v];
            // `<EOS>` is no candidate where the hypothesis may not end yet.
            let may_end = end_after.is_none_or(|t| words.last() == Some(&t));
            let score = |w: usize| {
                if w == EOS && !may_end {
                    f32::NEG_INFINITY
                } else {
                    row[w]
                }
            };
            let mut order: Vec<usize> = (0..v).collect();
            order.select_nth_unstable_by(width.min(v) - 1, |&a, &b| score(b).total_cmp(&score(a)));
            for &w in &order[..width.min(v)] {
                if w != EOS || may_end {
                    candidates.push((bi, w, total + row[w] as f64));
                }
            }
        }
        candidates.sort_by(|a, b| b.2.total_cmp(&a.2));
        let mut next_live = Vec::new();
        let mut rows = Vec::new();
        for (bi, w, total) in candidates {
            let words = &live[bi].0;
            if w == EOS {
                finished.push((words.clone(), total));
            } else if next_live.len() < width {
                let mut ws = words.clone();
                ws.push(w);
                next_live.push((ws, total));
                rows.push(bi as i64);
            }
            if next_live.len() == width {
                break;
            }
        }
        let best_finished = finished
            .iter()
            .map(|(w, lp)| score(w, *lp))
            .fold(f64::NEG_INFINITY, f64::max);
        let best_live = next_live
            .iter()
            .map(|(w, lp)| score(w, *lp))
            .fold(f64::NEG_INFINITY, f64::max);
        let stop = next_live.is_empty() || (finished.len() >= width && best_finished >= best_live);
        // The hypotheses still alive are this step's, not the last step's shorter ones.
        live = next_live;
        if stop {
            break;
        }
        let device = first.device();
        let n = rows.len();
        let index = Tensor::<1, Int>::from_data(TensorData::new(rows, [n]), &device);
        hs = nexts
            .into_iter()
            .map(|next| next.select(0, index.clone()))
            .collect();
    }
    if finished.is_empty() {
        finished = live;
    }
    finished
}

/// The words of the hypothesis of the best [`beam_score`] (none of none).
pub fn best_hypothesis(hyps: Vec<(Vec<usize>, f64)>, length_alpha: f64) -> Vec<usize> {
    let scores: Vec<f64> = hyps
        .iter()
        .map(|(w, lp)| beam_score(w, *lp, length_alpha))
        .collect();
    match best_of(&scores) {
        Some(k) => hyps.into_iter().nth(k).map(|h| h.0).unwrap_or_default(),
        None => Vec::new(),
    }
}

/// The index of the highest of `scores`, the last of equals (none of none): how every choice
/// among a beam's hypotheses is made.
pub fn best_of(scores: &[f64]) -> Option<usize> {
    (0..scores.len()).max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
}

/// A beam hypothesis's score: its log-probability over its length (the final `<EOS>` counted) to
/// the power `length_alpha`: 1 is the mean log-probability per word, 0 the plain sum (which
/// favours short instructions), above 1 favours longer ones.
pub fn beam_score(words: &[usize], log_prob: f64, length_alpha: f64) -> f64 {
    log_prob / ((words.len() + 1) as f64).powf(length_alpha)
}

/// `<PAD>` and `<UNK>` are never written.
fn banned(logits: Tensor<2>) -> Tensor<2> {
    let v = logits.dims()[1];
    let device = logits.device();
    let mut bias = vec![0.0f32; v];
    bias[PAD] = -1e9;
    bias[UNK] = -1e9;
    let bias = Tensor::<2>::from_data(TensorData::new(bias, [1, v]), &device);
    logits + bias
}

/// Greedy decoding's words for `b` sequences, at most `max_len` each (without the final `<EOS>`):
/// `step` maps the last words (`<EOS>` first) to the next ones.
pub(crate) fn greedy_words(
    b: usize,
    max_len: usize,
    mut step: impl FnMut(&[usize]) -> Vec<usize>,
) -> Vec<Vec<usize>> {
    let mut last = vec![EOS; b];
    let mut out: Vec<Vec<usize>> = vec![Vec::new(); b];
    let mut done = vec![false; b];
    for _ in 0..max_len {
        last = step(&last);
        for ((&w, out), done) in last.iter().zip(&mut out).zip(&mut done) {
            if *done {
                continue;
            }
            if w == EOS {
                *done = true;
            } else {
                out.push(w);
            }
        }
        if done.iter().all(|&d| d) {
            break;
        }
    }
    out
}

/// The encoding of one source repeated for `k` beams.
fn repeat_encoded(enc: &Encoded, k: usize) -> Encoded {
    Encoded {
        outputs: enc.outputs.clone().repeat_dim(0, k),
        state: enc.state.clone(),
        mask_bias: enc.mask_bias.clone().repeat_dim(0, k),
        keys: enc.keys.as_ref().map(|x| x.clone().repeat_dim(0, k)),
    }
}

/// A named float tensor in PyTorch's layout (row-major, PyTorch's shape).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TorchTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Seq2Seq {
    /// Builds the model of `config` from the state dict of its PyTorch twin
    /// (`scripts/reference/nmt_torch.py`: `src`, `tgt`, `enc`, `dec`, `w_a`, `w_c`, `out`); a
    /// missing tensor or a wrong shape is an error naming the key.
    pub fn from_torch(
        config: &ModelConfig,
        vocab: usize,
        tensors: &std::collections::BTreeMap<String, TorchTensor>,
        device: &Device,
    ) -> Result<Self> {
        use burn::module::Param;
        let mut model = config.init(vocab, device)?;
        let get = |key: &str, shape: &[usize]| -> Result<Vec<f32>> {
            let t = tensors
                .get(key)
                .ok_or_else(|| Error::Invalid(format!("missing weight `{key}`")))?;
            if t.shape != shape || t.data.len() != shape.iter().product::<usize>() {
                return Err(Error::Invalid(format!(
                    "weight `{key}` has shape {:?}, expected {shape:?}",
                    t.shape
                )));
            }
            Ok(t.data.clone())
        };
        let matrix =
            |key: &str, rows: usize, cols: usize, transpose: bool| -> Result<Param<Tensor<2>>> {
                let t = Tensor::<2>::from_data(
                    TensorData::new(get(key, &[rows, cols])?, [rows, cols]),
                    device,
                );
                Ok(Param::from_tensor(if transpose {
                    t.transpose()
                } else {
                    t
                }))
            };
        let (e, h) = (config.embedding, config.hidden);
        let enc_h = model.encoder.d_hidden;
        model.source_embedding.weight = matrix("src.weight", vocab, e, false)?;
        model.target_embedding.weight = matrix("tgt.weight", vocab, e, false)?;
        let gru = |prefix: &str, suffix: &str, d_in: usize, d_h: usize| -> Result<Gru> {
            let w = super::gru::TorchGruWeights {
                weight_ih: get(&format!("{prefix}.weight_ih_l0{suffix}"), &[3 * d_h, d_in])?,
                weight_hh: get(&format!("{prefix}.weight_hh_l0{suffix}"), &[3 * d_h, d_h])?,
                bias_ih: get(&format!("{prefix}.bias_ih_l0{suffix}"), &[3 * d_h])?,
                bias_hh: get(&format!("{prefix}.bias_hh_l0{suffix}"), &[3 * d_h])?,
            };
            Gru::from_torch(&w, d_in, d_h, prefix, device)
        };
        model.encoder = gru("enc", "", e, enc_h)?;
        if config.bidirectional {
            model.encoder_reverse = Some(gru("enc", "_reverse", e, enc_h)?);
        }
        model.decoder = gru("dec", "", e, h)?;
        if let (Some(a), Some(c)) = (&mut model.attention_in, &mut model.attention_out) {
            a.weight = matrix("w_a.weight", h, h, true)?;
            c.weight = matrix("w_c.weight", h, 2 * h, true)?;
        }
        model.output.weight = matrix("out.weight", vocab, h, true)?;
        let bias = get("out.bias", &[vocab])?;
        model.output.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(bias, [vocab]),
            device,
        )));
        Ok(model)
    }
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Inverted dropout's multipliers for `[rows, steps, features]` (`0` or `1 / (1 - p)`): element
/// (i, t, f) is dropped when a uniform number made from `mix64(keys[i], site, t, f)` falls under
/// `p`, whatever the batch's other rows or its padded length.
pub fn keyed_mask(keys: &[u64], site: u64, [b, s, f]: [usize; 3], p: f64) -> Vec<f32> {
    use rayon::prelude::*;
    assert_eq!(keys.len(), b, "one dropout key per row");
    let scale = (1.0 / (1.0 - p)) as f32;
    let threshold = (p * (1u64 << 24) as f64) as u64;
    let mut mask = vec![0f32; b * s * f];
    mask.par_chunks_mut(s * f)
        .zip(keys)
        .for_each(|(row, &key)| {
            let row_key = mix64(key ^ mix64(site));
            for (t, step) in row.chunks_mut(f).enumerate() {
                let step_key = mix64(row_key ^ (t as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93));
                for (j, m) in step.iter_mut().enumerate() {
                    let u = mix64(step_key ^ j as u64) >> 40;
                    *m = if u < threshold { 0.0 } else { scale };
                }
            }
        });
    mask
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row's mask depends on its key alone (not on the batch's other rows or padded length),
    /// drops about `p` of the elements and scales the rest by `1 / (1 - p)`.
    #[test]
    fn keyed_dropout_masks_follow_the_row_key_alone() {
        let (p, f) = (0.3, 64);
        let both = keyed_mask(&[11, 22], 3, [2, 5, f], p);
        let alone = keyed_mask(&[22], 3, [1, 4, f], p);
        assert_eq!(
            &both[5 * f..5 * f + 4 * f],
            &alone[..],
            "row 22's first 4 steps"
        );
        assert_ne!(
            keyed_mask(&[22], 4, [1, 4, f], p),
            alone,
            "another site draws anew"
        );
        let big = keyed_mask(&[1, 2, 3, 4], 1, [4, 50, 256], p);
        let dropped = big.iter().filter(|&&m| m == 0.0).count() as f64 / big.len() as f64;
        assert!((dropped - p).abs() < 0.01, "{dropped}");
        let scale = (1.0 / (1.0 - p)) as f32;
        assert!(big.iter().all(|&m| m == 0.0 || m == scale));
    }
}

//! `train-nmt`: the encoder-decoder trained on R2R (thesis Appendix B: Adam, lr 1e-3, betas
//! 0.9/0.999, eps 1e-8, no weight decay, batch 64, perplexity loss), with a checkpoint per epoch,
//! resume, `metrics.csv` and a PNG of the curves, and the scores of a split (loss, BLEU). A run
//! folder ([`RunDir`]) holds `config.json`, `vocab.json`, `checkpoint-NNN/` (model, optimiser,
//! state) per epoch and `model.safetensors`, the checkpoint of the best validation BLEU-4 (the
//! model [`super::translate::Translator`] reads).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{GradientsParams, grad_clipping::GradientClippingConfig};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use wayfinder_ops::adam::HostAdam;

use super::bleu::corpus_bleu;
use super::data::{Example, epoch_batches, ordered_batches, source_ids, target_ids};
use super::model::mix64;
use super::model::{ModelConfig, Padded, Seq2Seq};
use super::r2r::read_split;
use super::tagger::Tagger;
use super::translate::{load_model, read_vocab};
use super::vocab::Vocab;
use crate::error::{Error, Result};
use crate::parallel::{self, Ranks};
use crate::plot::{Chart, Panel};
use crate::progress::Progress;
use crate::run_dir::{self, MetricsRow, RunDir};

/// How the model is trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub batch_size: usize,
    pub epochs: usize,
    pub lr: f64,
    /// With a value, the learning rate falls from `lr` to this along a half cosine over the
    /// run's steps (all `epochs`); without, it stays `lr`.
    #[serde(default)]
    pub lr_min: Option<f64>,
    pub beta_1: f32,
    pub beta_2: f32,
    pub epsilon: f32,
    /// Per-parameter gradient norm clipping (none when absent).
    #[serde(default)]
    pub grad_clip: Option<f32>,
    #[serde(default)]
    pub label_smoothing: f64,
    /// Train words seen fewer times are `<UNK>` (R2R: 5).
    pub min_count: usize,
    pub max_source_len: usize,
    /// Target tokens kept, `<EOS>` included.
    pub max_target_len: usize,
    pub seed: u64,
    /// Also train each source on its path's other instructions (the keywords of one annotator's
    /// instruction, the words of another's): a path's three instructions make nine pairs.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub cross_targets: bool,
}

/// How instructions are written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecodeConfig {
    /// 1 for greedy decoding.
    pub beam: usize,
    /// Longest instruction, in words.
    pub max_len: usize,
    /// With a beam: choose among its finished hypotheses by minimum Bayes risk (the highest
    /// expected sentence BLEU against the others) instead of the best mean log-probability.
    #[serde(default)]
    pub mbr: bool,
    /// The beam's length normalisation: a hypothesis scores its log-probability over its length
    /// to this power ([`super::model::beam_score`]; 1, the mean per word, by default).
    #[serde(default = "one")]
    pub length_alpha: f64,
    /// An ensemble's further members: weight files in the model folder (models of the same
    /// configuration and vocabulary) whose log-probabilities the beam averages with the model's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ensemble: Vec<String>,
    /// With a beam, a weight file in the model folder (a model of the same configuration and
    /// vocabulary) that reranks the beam's finished hypotheses: each scores its length-normalised
    /// log-probability ([`super::model::beam_score`]) plus `rescore_weight` times the other
    /// model's ([`super::model::Seq2Seq::sequence_log_probs`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rescore: Option<String>,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rescore_weight: f64,
    /// With `rescore`, the width of a beam the reranking model searches on its own (0: none): its
    /// finished hypotheses the ensemble's beam did not find join those chosen among, each with its
    /// log-probability under the ensemble (teacher-forced, the mean of the members').
    #[serde(default, skip_serializing_if = "is_zero_usize")]
    pub rescore_beam: usize,
    /// Chooses only among the hypotheses that name no object class the source does not name
    /// ([`super::translate::named_against`]), where any does: a guide's instruction then names only
    /// the objects of its keywords (minimum Bayes risk too chooses among them). Greedy decoding
    /// has one hypothesis and nothing to choose.
    #[serde(default, skip_serializing_if = "is_false")]
    pub faithful: bool,
    /// Added to a hypothesis's score (the beam's, the weighted sum's or the learned reranker's) for
    /// each object class of the source it names ([`super::translate::named_against`]): a choice
    /// that names more of the keywords (not under `mbr`; 0 by default).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub coverage_bonus: f64,
    /// With `rescore`, a file in the model folder of a learned linear reranker
    /// ([`super::rerank::Reranker`]) that chooses among the beam's finished hypotheses (and
    /// those of `rescore_beam`) in place of the log-probabilities' sum.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reranker: Option<String>,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_false(v: &bool) -> bool {
    !*v
}

fn is_zero_usize(v: &usize) -> bool {
    *v == 0
}

fn one() -> f64 {
    1.0
}

/// A full configuration (`configs/nmt_*.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NmtConfig {
    pub model: ModelConfig,
    pub train: TrainConfig,
    pub decode: DecodeConfig,
}

impl NmtConfig {
    pub fn load(path: &Path) -> Result<Self> {
        let config: NmtConfig = crate::io::read_json(path)?;
        config
            .model
            .check()
            .map_err(|e| Error::format(path, e.to_string()))?;
        let t = &config.train;
        if t.batch_size == 0
            || t.max_source_len == 0
            || t.max_target_len < 2
            || t.lr.is_nan()
            || t.lr <= 0.0
        {
            return Err(Error::format(
                path,
                "train: batch_size, max_source_len must be positive, max_target_len at least 2, lr > 0",
            ));
        }
        if t.lr_min.is_some_and(|m| !(0.0..=t.lr).contains(&m)) {
            return Err(Error::format(path, "train.lr_min must be in [0, lr]"));
        }
        if !(0.0..1.0).contains(&t.label_smoothing) {
            return Err(Error::format(
                path,
                "train.label_smoothing must be in [0, 1)",
            ));
        }
        Ok(config)
    }
}

impl TrainConfig {
    /// The learning rate of step `step` (from 0) of a run of `total` steps: `lr`, or with
    /// `lr_min` the half cosine `lr_min + (lr - lr_min) (1 + cos(pi step / total)) / 2`.
    pub fn learning_rate(&self, step: usize, total: usize) -> f64 {
        match self.lr_min {
            None => self.lr,
            Some(min) => {
                let x = step.min(total) as f64 / total.max(1) as f64;
                min + (self.lr - min) * 0.5 * (1.0 + (std::f64::consts::PI * x).cos())
            }
        }
    }
}

/// One row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_perplexity: f64,
    pub val_bleu1: f64,
    pub val_bleu4: f64,
    pub seconds: f64,
}

/// What a checkpoint's `state.json` holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct RunState {
    epoch: usize,
    metrics: Vec<EpochMetrics>,
    best_bleu4: f64,
}

/// The examples, vocabulary and id sequences of one split.
pub struct Prepared {
    pub examples: Vec<Example>,
    pub sources: Vec<Vec<usize>>,
    pub targets: Vec<Vec<usize>>,
}

pub fn prepare(examples: Vec<Example>, vocab: &Vocab, t: &TrainConfig) -> Prepared {
    let sources = examples
        .iter()
        .map(|e| source_ids(vocab, &e.source, t.max_source_len))
        .collect();
    let targets = examples
        .iter()
        .map(|e| target_ids(vocab, &e.target, t.max_target_len))
        .collect();
    Prepared {
        examples,
        sources,
        targets,
    }
}

fn pick(v: &[Vec<usize>], idx: &[usize]) -> Padded {
    Padded::new(idx.iter().map(|&i| v[i].clone()).collect())
}

/// Teacher-forced mean token NLL of a split (no dropout).
pub fn evaluate_loss(model: &Seq2Seq, data: &Prepared, batch: usize) -> f64 {
    let (sum, n) = loss_sum(model, data, batch);
    sum / n.max(1) as f64
}

/// The teacher-forced NLL summed over a split's tokens, and their count.
pub fn loss_sum(model: &Seq2Seq, data: &Prepared, batch: usize) -> (f64, usize) {
    let (mut sum, mut n) = (0.0, 0usize);
    for b in ordered_batches(data.sources.len(), batch) {
        let (_, nll, tokens) = model.loss(&pick(&data.sources, &b), &pick(&data.targets, &b), 0.0);
        sum += nll.into_scalar::<f64>();
        n += tokens;
    }
    (sum, n)
}

impl Prepared {
    /// The examples `range` of the split.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Prepared {
        Prepared {
            examples: self.examples[range.clone()].to_vec(),
            sources: self.sources[range.clone()].to_vec(),
            targets: self.targets[range].to_vec(),
        }
    }
}

/// The validation loss and, on the root, the greedy instructions of the whole split, each rank
/// scoring its part ([`Ranks::part`]): the same numbers as one process.
fn validate(
    ranks: &Ranks,
    model: &Seq2Seq,
    vocab: &Vocab,
    data: &Prepared,
    max_len: usize,
) -> Result<(f64, Option<Vec<Vec<String>>>)> {
    let mine = data.slice(ranks.part(data.sources.len()));
    let (sum, n) = loss_sum(model, &mine, 128);
    let mut totals = [sum, n as f64];
    ranks.all_reduce_sum(&mut totals)?;
    let predictions = decode_all(model, vocab, &mine, max_len);
    let bytes = serde_json::to_vec(&predictions)
        .map_err(|e| Error::Invalid(format!("train-nmt: validation results: {e}")))?;
    let gathered = ranks
        .gather(&bytes)?
        .map(|parts| {
            parts
                .iter()
                .map(|p| serde_json::from_slice::<Vec<Vec<String>>>(p))
                .collect::<std::result::Result<Vec<_>, _>>()
                .map(|v| v.concat())
        })
        .transpose()
        .map_err(|e| Error::Invalid(format!("train-nmt: a rank's validation results: {e}")))?;
    Ok((totals[0] / totals[1].max(1.0), gathered))
}

/// Corpus BLEU-1 and BLEU-4 of `predictions` (one per example) against the instructions of each
/// example's path: all of them (the thesis's setting) or, with `leave_own_out`, all but the one the
/// source was made from.
pub fn bleu_scores(
    predictions: &[Vec<String>],
    examples: &[Example],
    references: &std::collections::HashMap<u64, Vec<Vec<String>>>,
    leave_own_out: bool,
) -> (f64, f64) {
    let refs: Vec<Vec<Vec<String>>> = examples
        .iter()
        .map(|e| {
            references[&e.path_id]
                .iter()
                .enumerate()
                .filter(|(i, _)| !leave_own_out || *i != e.instr_idx)
                .map(|(_, r)| r.clone())
                .collect()
        })
        .collect();
    (
        corpus_bleu(predictions, &refs, &[1.0]),
        corpus_bleu(predictions, &refs, &[0.25; 4]),
    )
}

/// Every path's tokenised instructions.
pub fn path_references(
    entries: &[super::r2r::R2rEntry],
) -> std::collections::HashMap<u64, Vec<Vec<String>>> {
    entries
        .iter()
        .map(|e| {
            (
                e.path_id,
                e.instructions
                    .iter()
                    .map(|s| super::r2r::tokenize(s))
                    .collect(),
            )
        })
        .collect()
}

/// Greedy decoding of every source of a split.
pub fn decode_all(
    model: &Seq2Seq,
    vocab: &Vocab,
    data: &Prepared,
    max_len: usize,
) -> Vec<Vec<String>> {
    ordered_batches(data.sources.len(), 64)
        .into_iter()
        .flat_map(|b| model.greedy(&pick(&data.sources, &b), max_len))
        .map(|s| s.into_iter().map(|i| vocab.words[i].clone()).collect())
        .collect()
}

/// Where the training reads and writes.
pub struct TrainPaths {
    pub config: PathBuf,
    pub r2r: PathBuf,
    pub tagger: PathBuf,
    pub out: PathBuf,
}

impl MetricsRow for EpochMetrics {
    const HEADER: &'static str =
        "epoch,train_loss,val_loss,val_perplexity,val_bleu1,val_bleu4,seconds";

    fn csv(&self) -> String {
        format!(
            "{},{:.6},{:.6},{:.4},{:.6},{:.6},{:.1}",
            self.epoch,
            self.train_loss,
            self.val_loss,
            self.val_perplexity,
            self.val_bleu1,
            self.val_bleu4,
            self.seconds
        )
    }

    fn chart(rows: &[Self]) -> Chart {
        let epochs = run_dir::column(rows, |r| r.epoch as f64);
        let series = |f: fn(&Self) -> f64| run_dir::column(rows, f);
        Chart {
            title: "NMT TRAINING".into(),
            x_label: "EPOCH".into(),
            panels: vec![
                Panel {
                    y_label: "LOSS (NLL)".into(),
                    series: vec![
                        ("TRAIN".into(), epochs.clone(), series(|r| r.train_loss)),
                        ("VAL".into(), epochs.clone(), series(|r| r.val_loss)),
                    ],
                },
                Panel {
                    y_label: "VAL BLEU".into(),
                    series: vec![
                        ("BLEU-1".into(), epochs.clone(), series(|r| r.val_bleu1)),
                        ("BLEU-4".into(), epochs, series(|r| r.val_bleu4)),
                    ],
                },
            ],
        }
    }
}

/// Trains (or, with `resume`, continues) a run; returns the metrics of every epoch. Reports a bar
/// per epoch, the data's size, a resume and each epoch's scores as `info`, and a line every 25
/// batches as `detail`.
///
/// Over several MPI `ranks` the run is data-parallel: each batch is split over the ranks, each
/// computes its part's gradients (its loss weighted by its share of the batch's tokens) and one
/// all-reduce sums them, so every rank takes the step one process would take; dropout masks are
/// keyed by the example's place in the batch, so they are the same too. Validation is split the
/// same way; the root writes the run folder.
pub fn train(
    paths: &TrainPaths,
    device: &Device,
    resume: bool,
    stop_after: Option<usize>,
    progress: &dyn Progress,
    ranks: &Ranks,
) -> Result<Vec<EpochMetrics>> {
    let config = NmtConfig::load(&paths.config)?;
    let t = config.train.clone();
    // The root writes the folder; the other ranks only read it.
    let run = RunDir::for_rank(&paths.out, 3, ranks.is_root())?;
    let run_config = paths.out.join("config.json");
    if resume && run_config.exists() && NmtConfig::load(&run_config)? != config {
        return Err(Error::format(
            &run_config,
            format!(
                "differs from {}: resume with the run's own configuration",
                paths.config.display()
            ),
        ));
    }
    let previous = run.resume_point(resume)?;

    let tagger = Tagger::load(&paths.tagger)?;
    let train_entries = read_split(&paths.r2r.join("R2R_train.json"))?;
    let val_entries = read_split(&paths.r2r.join("R2R_val_seen.json"))?;
    let mut train_ex = super::data::examples(&train_entries, &tagger);
    if t.cross_targets {
        train_ex = super::data::cross_targets(train_ex);
    }
    let val_ex = super::data::examples(&val_entries, &tagger);
    let vocab = if resume && paths.out.join("vocab.json").exists() {
        read_vocab(&paths.out)?
    } else {
        let tokens: Vec<Vec<String>> = train_entries
            .iter()
            .flat_map(|e| e.instructions.iter().map(|s| super::r2r::tokenize(s)))
            .collect();
        Vocab::build(tokens.iter().map(|s| s.as_slice()), t.min_count)
    };
    if ranks.is_root() {
        crate::io::write_json(&run_config, &config)?;
        crate::io::write_json(&paths.out.join("vocab.json"), &vocab.words)?;
    }
    let train_data = prepare(train_ex, &vocab, &t);
    let val_data = prepare(val_ex, &vocab, &t);
    let val_refs = path_references(&val_entries);
    progress.info(&format!(
        "train-nmt: {} train and {} val_seen pairs, vocabulary {} words",
        train_data.sources.len(),
        val_data.sources.len(),
        vocab.len()
    ));

    let train_device = device.clone().autodiff();
    train_device.seed(t.seed);
    let mut optim = HostAdam::new(t.beta_1, t.beta_2, t.epsilon)
        .init(t.grad_clip.map(GradientClippingConfig::Norm));
    let mut model = config.model.init(vocab.len(), &train_device)?;
    parallel::initialise_in_order(&model);
    let mut state = RunState {
        epoch: 0,
        metrics: Vec::new(),
        best_bleu4: f64::NEG_INFINITY,
    };
    if let Some(checkpoint) = &previous {
        model = load_model(
            &config.model,
            vocab.len(),
            &checkpoint.model_path(),
            &train_device,
        )?;
        optim = checkpoint.load_optimizer(optim)?;
        state = checkpoint.state()?;
        progress.info(&format!(
            "train-nmt: resuming after epoch {}",
            checkpoint.number
        ));
    }

    if ranks.size() > 1 {
        progress.info(&format!(
            "train-nmt: data-parallel over {} ranks, {} examples per rank and batch",
            ranks.size(),
            t.batch_size / ranks.size()
        ));
    }
    parallel::check_replicas(ranks, &model, "the start")?;

    let lengths: Vec<usize> = train_data.targets.iter().map(|s| s.len()).collect();
    let first = state.epoch;
    let last = run_dir::stop_at(state.epoch, t.epochs, stop_after);
    for epoch in state.epoch + 1..=last {
        let start = std::time::Instant::now();
        train_device.seed(t.seed.wrapping_add(epoch as u64));
        let batches = epoch_batches(&lengths, t.batch_size, t.seed, epoch);
        progress.start_detailed(&format!("epoch {epoch}"), batches.len() as u64);
        let (mut loss_sum, mut tokens_sum) = (0.0, 0usize);
        for (step, b) in batches.iter().enumerate() {
            let global_step = (epoch - 1) * batches.len() + step;
            let range = ranks.part(b.len());
            let mine = &b[range.clone()];
            // Dropout keys: the run's seed, the step and the example's place in the batch.
            let step_key = mix64(t.seed ^ mix64(global_step as u64));
            let keys: Vec<u64> = range.map(|k| mix64(step_key ^ k as u64)).collect();
            let (grads, nll, tokens) = if mine.is_empty() {
                (GradientsParams::new(), 0.0, 0)
            } else {
                let (loss, nll, tokens) = model.loss_keyed(
                    &pick(&train_data.sources, mine),
                    &pick(&train_data.targets, mine),
                    t.label_smoothing,
                    Some(&keys),
                );
                // The part's mean loss weighted by its share of the batch's tokens: the ranks'
                // gradients sum to the batch's.
                let loss = if ranks.is_mpi() {
                    let batch_tokens: usize = b.iter().map(|&i| train_data.targets[i].len()).sum();
                    loss.mul_scalar(tokens as f64 / batch_tokens.max(1) as f64)
                } else {
                    loss
                };
                let grads = GradientsParams::from_grads(loss.backward(), &model);
                (grads, nll.into_scalar::<f64>(), tokens)
            };
            let mut sums = [nll, tokens as f64];
            let grads = parallel::sum_gradients(ranks, &model, grads, &mut sums)?;
            let (nll, tokens) = (sums[0], sums[1] as usize);
            if !nll.is_finite() {
                progress.finish();
                return Err(Error::Invalid(format!(
                    "train-nmt: the loss became {nll} at epoch {epoch}, step {step}: lower the learning rate or set grad_clip"
                )));
            }
            loss_sum += nll;
            tokens_sum += tokens;
            let total = t.epochs * batches.len();
            let lr = t.learning_rate((epoch - 1) * batches.len() + step, total);
            model = optim.step(lr, model, grads);
            run_dir::kill_point("step");
            progress.advance(1);
            let mean = loss_sum / tokens_sum.max(1) as f64;
            progress.status(&format!("loss {mean:.3}"));
            if (step + 1) % 25 == 0 {
                progress.detail(&format!(
                    "epoch {epoch} step {}/{}: loss {mean:.4}, {:.0} s",
                    step + 1,
                    batches.len(),
                    start.elapsed().as_secs_f64()
                ));
            }
        }
        progress.finish();
        let valid = model.valid();
        let (val_loss, predictions) =
            validate(ranks, &valid, &vocab, &val_data, config.decode.max_len)?;
        parallel::check_replicas(ranks, &model, &format!("epoch {epoch}"))?;
        let Some(predictions) = predictions else {
            // Not the root: the root scores and writes the epoch.
            state.epoch = epoch;
            continue;
        };
        let (b1, b4) = bleu_scores(&predictions, &val_data.examples, &val_refs, false);
        let row = EpochMetrics {
            epoch,
            train_loss: loss_sum / tokens_sum.max(1) as f64,
            val_loss,
            val_perplexity: val_loss.exp(),
            val_bleu1: b1,
            val_bleu4: b4,
            seconds: start.elapsed().as_secs_f64(),
        };
        progress.info(&format!(
            "epoch {epoch}: train loss {:.4}, val loss {:.4} (perplexity {:.2}), val_seen BLEU-1 {:.4}, BLEU-4 {:.4}, {:.0} s",
            row.train_loss, row.val_loss, row.val_perplexity, b1, b4, row.seconds
        ));
        state.epoch = epoch;
        state.metrics.push(row);
        let improved = b4 > state.best_bleu4;
        if improved {
            state.best_bleu4 = b4;
        }
        let mut outputs = crate::io::StagedFiles::default();
        if improved {
            run_dir::stage_weights(&mut outputs, &model, &paths.out.join("model.safetensors"))?;
        }
        run.stage_metrics(&mut outputs, &state.metrics)?;
        run.save_checkpoint(epoch, &model, &optim, &state, outputs)?;
        run.prune()?;
    }
    // Resumed where the schedule ends: no epoch wrote metrics.csv and curves.png, so write them
    // again from the checkpoint's epochs (a finished run's curves redrawn by this build). The
    // model stays the best epoch's.
    if first >= last && ranks.is_root() {
        let mut outputs = crate::io::StagedFiles::default();
        run.stage_metrics(&mut outputs, &state.metrics)?;
        outputs.commit()?;
    }
    parallel::report_reduce(ranks, progress, "train-nmt");
    Ok(state.metrics)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(lr_min: Option<f64>) -> TrainConfig {
        TrainConfig {
            batch_size: 64,
            epochs: 10,
            lr: 1e-3,
            lr_min,
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-8,
            grad_clip: None,
            label_smoothing: 0.0,
            min_count: 5,
            max_source_len: 50,
            max_target_len: 80,
            seed: 0,
            cross_targets: false,
        }
    }

    /// The half cosine from `lr` to `lr_min`, by hand: cos(pi / 4) = 0.70711 a quarter of the way.
    #[test]
    fn the_learning_rate_falls_along_a_half_cosine_to_lr_min() {
        let c = config(Some(1e-5));
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(c.learning_rate(0, 100), 1e-3));
        assert!(close(
            c.learning_rate(25, 100),
            1e-5 + 9.9e-4 * 0.853_553_39
        ));
        assert!(close(c.learning_rate(50, 100), 5.05e-4));
        assert!(close(c.learning_rate(100, 100), 1e-5));
        assert!(close(c.learning_rate(130, 100), 1e-5));
        let flat = config(None);
        assert!((0..100).all(|s| flat.learning_rate(s, 100) == 1e-3));
    }
}

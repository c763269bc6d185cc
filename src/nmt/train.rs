//! `train-nmt`: the encoder-decoder trained on R2R (thesis Appendix B: Adam, lr 1e-3, betas
//! 0.9/0.999, eps 1e-8, no weight decay, batch 64, perplexity loss), with a checkpoint per epoch,
//! resume, `metrics.csv` and a PNG of the curves. A run folder holds `config.json`, `vocab.json`,
//! `checkpoint-NNN/` (model, optimiser, state) per epoch and `model.safetensors`, the checkpoint of
//! the best validation BLEU-4 (the model `translate` and `eval-nmt` read).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, grad_clipping::GradientClippingConfig};
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::bleu::corpus_bleu;
use super::data::{Example, epoch_batches, ordered_batches, source_ids, target_ids};
use super::model::{ModelConfig, Padded, Seq2Seq};
use super::r2r::read_split;
use super::tagger::Tagger;
use super::vocab::Vocab;
use crate::error::{Error, IoContext, Result};

/// How the model is trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub batch_size: usize,
    pub epochs: usize,
    pub lr: f64,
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
}

/// How instructions are written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecodeConfig {
    /// 1 for greedy decoding.
    pub beam: usize,
    /// Longest instruction, in words.
    pub max_len: usize,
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
        if !(0.0..1.0).contains(&t.label_smoothing) {
            return Err(Error::format(
                path,
                "train.label_smoothing must be in [0, 1)",
            ));
        }
        Ok(config)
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

/// A trained model ready to write instructions.
pub struct Translator {
    pub config: NmtConfig,
    pub vocab: Vocab,
    pub model: Seq2Seq,
}

fn store_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::format(path, e.to_string())
}

/// Saves the model's parameters as safetensors (atomically).
pub fn save_model(model: &Seq2Seq, path: &Path) -> Result<()> {
    let tmp = path.with_extension("safetensors.tmp");
    let mut store = SafetensorsStore::from_file(&tmp);
    model
        .save_into(&mut store)
        .map_err(|e| store_error(&tmp, e))?;
    std::fs::rename(&tmp, path).at(path)
}

/// Saves a training checkpoint's model as burnpack, which keeps the parameter ids that the
/// optimiser's state is keyed by (atomically).
fn save_checkpoint_model(model: &Seq2Seq, path: &Path) -> Result<()> {
    let tmp = path.with_extension("bpk.tmp");
    let mut store = BurnpackStore::from_file(&tmp);
    model
        .save_into(&mut store)
        .map_err(|e| store_error(&tmp, e))?;
    std::fs::rename(&tmp, path).at(path)
}

/// Loads parameters saved by [`save_model`] (`.safetensors`) or a checkpoint (`.bpk`) into a model
/// of `config`; a missing or misshapen tensor is an error naming it.
pub fn load_model(
    config: &ModelConfig,
    vocab: usize,
    path: &Path,
    device: &Device,
) -> Result<Seq2Seq> {
    if !path.exists() {
        return Err(Error::Missing {
            path: path.to_path_buf(),
            what: "model weights".into(),
        });
    }
    let mut model = config.init(vocab, device)?;
    let result = if path.extension().is_some_and(|e| e == "bpk") {
        let mut store = BurnpackStore::from_file(path);
        model
            .load_from(&mut store)
            .map_err(|e| store_error(path, e))?
    } else {
        let mut store = SafetensorsStore::from_file(path);
        model
            .load_from(&mut store)
            .map_err(|e| store_error(path, e))?
    };
    if !result.errors.is_empty() || !result.missing.is_empty() {
        return Err(Error::format(
            path,
            format!(
                "weights do not fit the configuration: errors {:?}, missing {:?}",
                result.errors, result.missing
            ),
        ));
    }
    Ok(model)
}

fn read_vocab(dir: &Path) -> Result<Vocab> {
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

impl Translator {
    /// Loads a run folder (or a shipped model folder): `config.json`, `vocab.json` and
    /// `model.safetensors`.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let config = NmtConfig::load(&dir.join("config.json"))?;
        let vocab = read_vocab(dir)?;
        let model = load_model(
            &config.model,
            vocab.len(),
            &dir.join("model.safetensors"),
            device,
        )?;
        Ok(Self {
            config,
            vocab,
            model,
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

    /// Writes instructions for tokenised phrases with the configured decoding.
    pub fn translate(&self, phrases: &[Vec<usize>]) -> Vec<Vec<String>> {
        let d = &self.config.decode;
        let ids: Vec<Vec<usize>> = if d.beam <= 1 {
            ordered_batches(phrases.len(), 64)
                .into_iter()
                .flat_map(|b| {
                    self.model.greedy(
                        &Padded::new(b.iter().map(|&i| phrases[i].clone()).collect()),
                        d.max_len,
                    )
                })
                .collect()
        } else {
            phrases
                .iter()
                .map(|p| self.model.beam(p, d.beam, d.max_len, self.vocab.get(".")))
                .collect()
        };
        ids.into_iter()
            .map(|s| s.into_iter().map(|i| self.vocab.words[i].clone()).collect())
            .collect()
    }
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
    let (mut sum, mut n) = (0.0, 0usize);
    for b in ordered_batches(data.sources.len(), batch) {
        let (_, nll, tokens) = model.loss(&pick(&data.sources, &b), &pick(&data.targets, &b), 0.0);
        sum += nll.into_scalar::<f64>();
        n += tokens;
    }
    sum / n.max(1) as f64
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

fn checkpoint_dir(out: &Path, epoch: usize) -> PathBuf {
    out.join(format!("checkpoint-{epoch:03}"))
}

/// The newest complete checkpoint of a run.
fn latest_checkpoint(out: &Path) -> Result<Option<(usize, PathBuf)>> {
    if !out.exists() {
        return Ok(None);
    }
    let mut best = None;
    for entry in std::fs::read_dir(out).at(out)? {
        let entry = entry.at(out)?;
        let name = entry.file_name().to_string_lossy().to_string();
        if let Some(n) = name
            .strip_prefix("checkpoint-")
            .and_then(|s| s.parse::<usize>().ok())
            && entry.path().join("state.json").exists()
            && best.as_ref().is_none_or(|(b, _)| n > *b)
        {
            best = Some((n, entry.path()));
        }
    }
    Ok(best)
}

fn write_metrics(out: &Path, rows: &[EpochMetrics]) -> Result<()> {
    let mut csv =
        String::from("epoch,train_loss,val_loss,val_perplexity,val_bleu1,val_bleu4,seconds\n");
    for r in rows {
        csv.push_str(&format!(
            "{},{:.6},{:.6},{:.4},{:.6},{:.6},{:.1}\n",
            r.epoch,
            r.train_loss,
            r.val_loss,
            r.val_perplexity,
            r.val_bleu1,
            r.val_bleu4,
            r.seconds
        ));
    }
    crate::io::write_atomic(&out.join("metrics.csv"), csv.as_bytes())?;
    let epochs: Vec<f64> = rows.iter().map(|r| r.epoch as f64).collect();
    let series = |f: fn(&EpochMetrics) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    let chart = crate::plot::Chart {
        title: "NMT TRAINING".into(),
        x_label: "EPOCH".into(),
        panels: vec![
            crate::plot::Panel {
                y_label: "LOSS (NLL)".into(),
                series: vec![
                    ("TRAIN".into(), epochs.clone(), series(|r| r.train_loss)),
                    ("VAL".into(), epochs.clone(), series(|r| r.val_loss)),
                ],
            },
            crate::plot::Panel {
                y_label: "VAL BLEU".into(),
                series: vec![
                    ("BLEU-1".into(), epochs.clone(), series(|r| r.val_bleu1)),
                    ("BLEU-4".into(), epochs, series(|r| r.val_bleu4)),
                ],
            },
        ],
    };
    crate::io::write_image(&out.join("curves.png"), &chart.render())
}

/// Trains (or, with `resume`, continues) a run; returns the metrics of every epoch.
pub fn train(
    paths: &TrainPaths,
    device: &Device,
    resume: bool,
    stop_after: Option<usize>,
) -> Result<Vec<EpochMetrics>> {
    let config = NmtConfig::load(&paths.config)?;
    let t = config.train.clone();
    std::fs::create_dir_all(&paths.out).at(&paths.out)?;
    let run_config = paths.out.join("config.json");
    let previous = latest_checkpoint(&paths.out)?;
    if resume {
        if run_config.exists() && NmtConfig::load(&run_config)? != config {
            return Err(Error::format(
                &run_config,
                format!(
                    "differs from {}: resume with the run's own configuration",
                    paths.config.display()
                ),
            ));
        }
    } else if previous.is_some() {
        return Err(Error::Invalid(format!(
            "{} already holds checkpoints: pass --resume to continue it, or choose another --out",
            paths.out.display()
        )));
    }

    let tagger = Tagger::load(&paths.tagger)?;
    let train_entries = read_split(&paths.r2r.join("R2R_train.json"))?;
    let val_entries = read_split(&paths.r2r.join("R2R_val_seen.json"))?;
    let train_ex = super::data::examples(&train_entries, &tagger);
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
    crate::io::write_json(&run_config, &config)?;
    crate::io::write_json(&paths.out.join("vocab.json"), &vocab.words)?;
    let train_data = prepare(train_ex, &vocab, &t);
    let val_data = prepare(val_ex, &vocab, &t);
    let val_refs = path_references(&val_entries);
    eprintln!(
        "train-nmt: {} train and {} val_seen pairs, vocabulary {} words",
        train_data.sources.len(),
        val_data.sources.len(),
        vocab.len()
    );

    let train_device = device.clone().autodiff();
    train_device.seed(t.seed);
    let mut adam = AdamConfig::new()
        .with_beta_1(t.beta_1)
        .with_beta_2(t.beta_2)
        .with_epsilon(t.epsilon);
    if let Some(c) = t.grad_clip {
        adam = adam.with_grad_clipping(Some(GradientClippingConfig::Norm(c)));
    }
    let mut optim = adam.init();
    let mut model = config.model.init(vocab.len(), &train_device)?;
    let mut state = RunState {
        epoch: 0,
        metrics: Vec::new(),
        best_bleu4: f64::NEG_INFINITY,
    };
    if let (true, Some((epoch, dir))) = (resume, &previous) {
        model = load_model(
            &config.model,
            vocab.len(),
            &dir.join("model.bpk"),
            &train_device,
        )?;
        let opt_path = dir.join("optimizer.bpk");
        optim = optim
            .load(&opt_path)
            .map_err(|e| store_error(&opt_path, format!("{e:?}")))?;
        state = crate::io::read_json(&dir.join("state.json"))?;
        eprintln!("train-nmt: resuming after epoch {epoch}");
    }

    let lengths: Vec<usize> = train_data.targets.iter().map(|s| s.len()).collect();
    // Without a terminal (a log file), progress goes out as lines.
    let log_lines = !std::io::IsTerminal::is_terminal(&std::io::stderr());
    let last = t.epochs.min(
        state
            .epoch
            .saturating_add(stop_after.unwrap_or(usize::MAX).max(1)),
    );
    for epoch in state.epoch + 1..=last {
        let start = std::time::Instant::now();
        train_device.seed(t.seed.wrapping_add(epoch as u64));
        let batches = epoch_batches(&lengths, t.batch_size, t.seed, epoch);
        let bar = crate::cli::progress(batches.len() as u64, &format!("epoch {epoch}"));
        let (mut loss_sum, mut tokens_sum) = (0.0, 0usize);
        for (step, b) in batches.iter().enumerate() {
            let (loss, nll, tokens) = model.loss(
                &pick(&train_data.sources, b),
                &pick(&train_data.targets, b),
                t.label_smoothing,
            );
            let nll = nll.into_scalar::<f64>();
            if !nll.is_finite() {
                bar.abandon();
                return Err(Error::Invalid(format!(
                    "train-nmt: the loss became {nll} at epoch {epoch}, step {step}: lower the learning rate or set grad_clip"
                )));
            }
            loss_sum += nll;
            tokens_sum += tokens;
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(t.lr, model, grads);
            bar.inc(1);
            let mean = loss_sum / tokens_sum.max(1) as f64;
            bar.set_message(format!("epoch {epoch} {mean:.3}"));
            if log_lines && (step + 1) % 25 == 0 {
                eprintln!(
                    "epoch {epoch} step {}/{}: loss {mean:.4}, {:.0} s",
                    step + 1,
                    batches.len(),
                    start.elapsed().as_secs_f64()
                );
            }
        }
        bar.finish();
        let valid = model.valid();
        let val_loss = evaluate_loss(&valid, &val_data, 128);
        let predictions = decode_all(&valid, &vocab, &val_data, config.decode.max_len);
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
        eprintln!(
            "epoch {epoch}: train loss {:.4}, val loss {:.4} (perplexity {:.2}), val_seen BLEU-1 {:.4}, BLEU-4 {:.4}, {:.0} s",
            row.train_loss, row.val_loss, row.val_perplexity, b1, b4, row.seconds
        );
        state.epoch = epoch;
        state.metrics.push(row);
        let improved = b4 > state.best_bleu4;
        if improved {
            state.best_bleu4 = b4;
        }
        let staged = crate::io::StagedDir::new(&checkpoint_dir(&paths.out, epoch))?;
        save_checkpoint_model(&model, &staged.path().join("model.bpk"))?;
        let opt_path = staged.path().join("optimizer.bpk");
        optim
            .save(&opt_path)
            .map_err(|e| store_error(&opt_path, format!("{e:?}")))?;
        crate::io::write_json(&staged.path().join("state.json"), &state)?;
        staged.commit()?;
        if improved {
            save_model(&model, &paths.out.join("model.safetensors"))?;
        }
        write_metrics(&paths.out, &state.metrics)?;
        // Keep the newest two checkpoints.
        if epoch > 2 {
            let old = checkpoint_dir(&paths.out, epoch - 2);
            if old.exists() {
                std::fs::remove_dir_all(&old).at(&old)?;
            }
        }
    }
    Ok(state.metrics)
}

//! The instruction generator's commands: `train-nmt`, `translate`, `eval-nmt` and `bench nmt`.

use std::path::PathBuf;

use clap::Args;

use crate::device::DeviceChoice;
use crate::error::Result;
use crate::nmt::model::ModelConfig;
use crate::parallel::Ranks;

#[derive(Debug, Args)]
pub struct BenchNmtArgs {
    /// Model configuration (its `model` part is used); default: the plain encoder-decoder.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    #[arg(long, default_value_t = 15)]
    pub source_len: usize,
    #[arg(long, default_value_t = 30)]
    pub target_len: usize,
    #[arg(long, default_value_t = 3000)]
    pub vocab: usize,
    #[arg(long, default_value_t = 256)]
    pub embedding: usize,
    #[arg(long, default_value_t = 512)]
    pub hidden: usize,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
}

pub fn bench(args: &BenchNmtArgs, device: DeviceChoice) -> Result<()> {
    use crate::nmt::bench::{BenchShape, run};
    let config = match &args.config {
        Some(path) => crate::nmt::train::NmtConfig::load(path)?.model,
        None => ModelConfig {
            embedding: args.embedding,
            hidden: args.hidden,
            bidirectional: false,
            attention: false,
            dropout: 0.0,
        },
    };
    let shape = BenchShape {
        batch: args.batch,
        source_len: args.source_len,
        target_len: args.target_len,
        vocab: args.vocab,
    };
    let times = run(&config, &shape, args.repeat, &device.device()?)?;
    let tensor_ops = times
        .train_step_tensor_ops
        .map(|t| format!("; Burn's tensor operations: {:.1} ms", t * 1e3))
        .unwrap_or_default();
    println!(
        "nmt ({}, batch {}, {} -> {} tokens, vocab {}, emb {}, hidden {}, {} threads): training step {:.1} ms (optimiser {:.1} ms{tensor_ops}), greedy decode {:.1} ms",
        device.name(),
        shape.batch,
        shape.source_len,
        shape.target_len,
        shape.vocab,
        config.embedding,
        config.hidden,
        rayon::current_num_threads(),
        times.train_step * 1e3,
        times.optimiser * 1e3,
        times.greedy * 1e3
    );
    Ok(())
}

#[derive(Debug, Args)]
pub struct TrainNmtArgs {
    /// Configuration (configs/nmt_thesis.json or configs/nmt_attention.json).
    #[arg(long)]
    pub config: PathBuf,
    /// The R2R folder (R2R_train.json, R2R_val_seen.json).
    #[arg(long)]
    pub r2r: PathBuf,
    /// The part-of-speech tagger that makes the keyword sources.
    #[arg(long, default_value = "models/tagger.json")]
    pub tagger: PathBuf,
    /// Run folder (checkpoints, metrics.csv, curves.png, model.safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the run in --out from its newest checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many epochs in this invocation (the run can be resumed later).
    #[arg(long)]
    pub stop_after: Option<usize>,
}

#[derive(Debug, Args)]
pub struct TranslateArgs {
    /// A model folder (a train-nmt run, or models/nmt).
    #[arg(long, default_value = "models/nmt")]
    pub model: PathBuf,
    /// Beam width (default: the model's configuration).
    #[arg(long)]
    pub beam: Option<usize>,
    /// Choose among the beam's hypotheses by minimum Bayes risk (expected sentence BLEU), as the
    /// configuration's `decode.mbr` does.
    #[arg(long)]
    pub mbr: bool,
    /// The beam's length normalisation (default: the configuration's `decode.length_alpha`).
    #[arg(long)]
    pub length_alpha: Option<f64>,
    /// The keyword phrase(s), e.g. "bedroom left door ahead".
    #[arg(required = true)]
    pub phrase: Vec<String>,
}

#[derive(Debug, Args)]
pub struct EvalNmtArgs {
    /// A model folder (a train-nmt run, or models/nmt).
    #[arg(long, default_value = "models/nmt")]
    pub model: PathBuf,
    /// The R2R folder.
    #[arg(long)]
    pub r2r: PathBuf,
    /// The split to score.
    #[arg(long, default_value = "val_unseen")]
    pub split: String,
    /// The part-of-speech tagger that makes the keyword sources.
    #[arg(long, default_value = "models/tagger.json")]
    pub tagger: PathBuf,
    /// Beam width (default: the model's configuration).
    #[arg(long)]
    pub beam: Option<usize>,
    /// Choose among the beam's hypotheses by minimum Bayes risk (expected sentence BLEU), as the
    /// configuration's `decode.mbr` does.
    #[arg(long)]
    pub mbr: bool,
    /// The beam's length normalisation (default: the configuration's `decode.length_alpha`).
    #[arg(long)]
    pub length_alpha: Option<f64>,
    /// The weight of the reranking model (default: the configuration's `decode.rescore_weight`;
    /// only with `decode.rescore`).
    #[arg(long)]
    pub rescore_weight: Option<f64>,
    /// Choose by the log-probabilities' sum (`decode.rescore_weight`) even where the configuration
    /// names a learned reranker (`decode.reranker`).
    #[arg(long)]
    pub no_reranker: bool,
    /// The width of the reranking model's own beam, whose hypotheses join the ensemble's (default:
    /// the configuration's `decode.rescore_beam`; 0 for none; only with `decode.rescore`).
    #[arg(long)]
    pub rescore_beam: Option<usize>,
    /// Choose among every hypothesis, also where the configuration's `decode.faithful` keeps
    /// only those naming no object the source does not name.
    #[arg(long)]
    pub unfaithful: bool,
    /// Score only the first N instructions.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Output JSON: one record per instruction.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the scores as JSON.
    #[arg(long)]
    pub json: bool,
    /// Output JSON: per instruction, every hypothesis the decoding chose among, with its total
    /// log-probability under the ensemble and the reranking model, which one it chose, and the
    /// path's instructions tokenised as BLEU reads them (`scripts/reference/nbest_rerank.py`).
    #[arg(long)]
    pub nbest: Option<PathBuf>,
    /// Shard K of N of a job array (e.g. `$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`): this
    /// process decodes its part of the split and the last shard to finish scores them all (needs
    /// --out). Under mpirun the ranks split the work by themselves.
    #[arg(long)]
    pub shard: Option<super::Shard>,
}

pub fn train(args: &TrainNmtArgs, device: DeviceChoice, ranks: &Ranks) -> Result<()> {
    use crate::nmt::train::{TrainPaths, train};
    let paths = TrainPaths {
        config: args.config.clone(),
        r2r: args.r2r.clone(),
        tagger: args.tagger.clone(),
        out: args.out.clone(),
    };
    let progress = super::progress::for_rank(ranks);
    let metrics = train(
        &paths,
        &device.device()?,
        args.resume,
        args.stop_after,
        progress.as_ref(),
        ranks,
    )?;
    if let Some(last) = metrics.last().filter(|_| ranks.is_root()) {
        println!(
            "train-nmt: epoch {} of {}: val_seen BLEU-1 {:.4}, BLEU-4 {:.4}; curves in {}",
            last.epoch,
            crate::nmt::train::NmtConfig::load(&args.config)?
                .train
                .epochs,
            last.val_bleu1,
            last.val_bleu4,
            args.out.join("curves.png").display()
        );
    }
    Ok(())
}

pub fn translate(args: &TranslateArgs, device: DeviceChoice) -> Result<()> {
    let mut t = crate::nmt::translate::Translator::load(&args.model, &device.device()?)?;
    if let Some(b) = args.beam {
        t.config.decode.beam = b;
    }
    if args.mbr {
        t.config.decode.mbr = true;
    }
    if let Some(a) = args.length_alpha {
        t.config.decode.length_alpha = a;
    }
    let phrases: Vec<Vec<usize>> = args
        .phrase
        .iter()
        .map(|p| t.phrase_ids(&crate::nmt::r2r::tokenize(p)))
        .collect::<Result<_>>()?;
    for words in t.translate(&phrases) {
        println!("{}", crate::nmt::detokenize(&words));
    }
    Ok(())
}

#[derive(serde::Serialize)]
struct Prediction<'a> {
    path_id: u64,
    instr_idx: usize,
    source: String,
    prediction: String,
    references: &'a [String],
}

/// One process's share of `eval-nmt`: its instructions, in order, and its token NLL.
#[derive(serde::Serialize, serde::Deserialize)]
struct Part {
    predictions: Vec<Vec<String>>,
    nll_sum: f64,
    tokens: usize,
    /// With `--nbest`: what each instruction's decoding chose among.
    #[serde(default)]
    nbest: Vec<Nbest>,
}

/// One instruction's hypotheses (`eval-nmt --nbest`).
#[derive(serde::Serialize, serde::Deserialize)]
struct Nbest {
    chosen: usize,
    hypotheses: Vec<NbestHypothesis>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct NbestHypothesis {
    words: Vec<String>,
    log_prob: Option<f64>,
    rescore: Option<f64>,
    /// Found by the ensemble's search, and by the reranking model's own beam.
    in_beam: bool,
    in_rescore_beam: bool,
    /// Names no object class the source does not name (`decode.faithful` chooses among these).
    names_only: bool,
    /// How many of the source's object classes it names (`decode.coverage_bonus` counts these).
    keywords: usize,
}

#[derive(serde::Serialize)]
struct NbestRecord<'a> {
    path_id: u64,
    instr_idx: usize,
    source: String,
    /// The path's instructions, tokenised (`instr_idx` is the one the source was made from).
    references: &'a [Vec<String>],
    #[serde(flatten)]
    nbest: &'a Nbest,
}

pub fn eval(args: &EvalNmtArgs, device: DeviceChoice, ranks: &Ranks) -> Result<()> {
    use crate::nmt::train::{bleu_scores, loss_sum, path_references, prepare};
    let mut shard = None;
    let ranks = super::Shard::or_job(args.shard, ranks, args.out.as_deref(), &mut shard)?;
    use crate::nmt::translate::Translator;
    let mut t = Translator::load(&args.model, &device.device()?)?;
    if let Some(b) = args.beam {
        t.config.decode.beam = b;
    }
    if args.mbr {
        t.config.decode.mbr = true;
    }
    if let Some(a) = args.length_alpha {
        t.config.decode.length_alpha = a;
    }
    if args.no_reranker {
        t.reranker = None;
        t.config.decode.reranker = None;
    }
    if let Some(w) = args.rescore_weight {
        if t.reranker.is_some() {
            return Err(crate::Error::Invalid(format!(
                "--rescore-weight {w}: the learned reranker of {} chooses in its place (add --no-reranker)",
                args.model.display()
            )));
        }
        if t.rescorer.is_none() || !w.is_finite() {
            return Err(crate::Error::Invalid(format!(
                "--rescore-weight {w}: needs a finite weight and a model whose config names decode.rescore ({})",
                args.model.display()
            )));
        }
        t.config.decode.rescore_weight = w;
    }
    if let Some(k) = args.rescore_beam {
        if t.rescorer.is_none() {
            return Err(crate::Error::Invalid(format!(
                "--rescore-beam {k}: needs a model whose config names decode.rescore ({})",
                args.model.display()
            )));
        }
        t.config.decode.rescore_beam = k;
    }
    if args.unfaithful {
        t.config.decode.faithful = false;
    }
    if let Some(path) = &args.nbest {
        // Checked before the decoding, which takes minutes.
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
        if parent.is_some_and(|p| !p.is_dir()) {
            return Err(crate::Error::Invalid(format!(
                "--nbest {}: its folder does not exist",
                path.display()
            )));
        }
    }
    let split = args.r2r.join(format!("R2R_{}.json", args.split));
    let entries = crate::nmt::r2r::read_split(&split)?;
    let tagger = crate::nmt::tagger::Tagger::load(&args.tagger)?;
    let mut examples = crate::nmt::data::examples(&entries, &tagger);
    if let Some(n) = args.limit {
        examples.truncate(n);
    }
    let data = prepare(examples, &t.vocab, &t.config.train);
    // This process's part of the split (all of it alone); the merging process scores them all.
    let mine = data.slice(ranks.part(data.sources.len()));
    let bars = super::progress::for_rank(ranks);
    bars.start("decoding", mine.sources.len() as u64);
    let mut part = Part {
        predictions: Vec::with_capacity(mine.sources.len()),
        nll_sum: 0.0,
        tokens: 0,
        nbest: Vec::new(),
    };
    for chunk in mine.sources.chunks(64) {
        for d in t.decode(chunk) {
            part.predictions
                .push(t.words(&d.hypotheses[d.chosen].words));
            if args.nbest.is_some() {
                part.nbest.push(Nbest {
                    chosen: d.chosen,
                    hypotheses: d
                        .hypotheses
                        .iter()
                        .map(|h| NbestHypothesis {
                            words: t.words(&h.words),
                            log_prob: h.log_prob,
                            rescore: h.rescore,
                            in_beam: h.in_beam,
                            in_rescore_beam: h.in_rescore_beam,
                            names_only: h.names_only,
                            keywords: h.keywords,
                        })
                        .collect(),
                });
            }
        }
        bars.advance(chunk.len() as u64);
    }
    bars.finish();
    (part.nll_sum, part.tokens) = loss_sum(&t.model, &mine, 128);
    let bytes = serde_json::to_vec(&part).expect("serialisable");
    let parts_dir = super::parts_dir(args.out.as_deref());
    let Some(parts) = crate::parallel::collect_parts(ranks, &bytes, &parts_dir)? else {
        super::shard_done("eval-nmt", ranks);
        return Ok(());
    };
    let (mut predictions, mut nll_sum, mut tokens, mut nbest) = (Vec::new(), 0.0, 0, Vec::new());
    for (k, p) in parts.iter().enumerate() {
        let p: Part = serde_json::from_slice(p).map_err(|e| {
            crate::Error::format(&parts_dir, format!("part {k} of {}: {e}", parts.len()))
        })?;
        predictions.extend(p.predictions);
        nbest.extend(p.nbest);
        nll_sum += p.nll_sum;
        tokens += p.tokens;
    }
    let refs = path_references(&entries);
    let (b1, b4) = bleu_scores(&predictions, &data.examples, &refs, false);
    let (l1, l4) = bleu_scores(&predictions, &data.examples, &refs, true);
    let nll = nll_sum / tokens.max(1) as f64;
    if let Some(out) = &args.out {
        let texts: std::collections::HashMap<u64, &[String]> = entries
            .iter()
            .map(|e| (e.path_id, e.instructions.as_slice()))
            .collect();
        let records: Vec<Prediction> = data
            .examples
            .iter()
            .zip(&predictions)
            .map(|(e, p)| Prediction {
                path_id: e.path_id,
                instr_idx: e.instr_idx,
                source: e.source.join(" "),
                prediction: crate::nmt::detokenize(p),
                references: texts[&e.path_id],
            })
            .collect();
        crate::io::write_json(out, &records)?;
    }
    if let Some(path) = &args.nbest {
        if nbest.len() != predictions.len() {
            return Err(crate::Error::Invalid(format!(
                "--nbest {}: {} of {} instructions were decoded without --nbest (every shard needs it)",
                path.display(),
                predictions.len() - nbest.len().min(predictions.len()),
                predictions.len()
            )));
        }
        let records: Vec<NbestRecord> = data
            .examples
            .iter()
            .zip(&nbest)
            .map(|(e, n)| NbestRecord {
                path_id: e.path_id,
                instr_idx: e.instr_idx,
                source: e.source.join(" "),
                references: &refs[&e.path_id],
                nbest: n,
            })
            .collect();
        crate::io::write_json(path, &records)?;
    }
    let d = &t.config.decode;
    let alpha = if d.length_alpha == 1.0 {
        String::new()
    } else {
        format!(", length alpha {}", d.length_alpha)
    };
    let mut decoding = match (t.greedy(), d.mbr) {
        (true, _) => "greedy".to_string(),
        (false, false) => format!("beam {}{alpha}", d.beam.max(1)),
        (false, true) => format!("beam {}{alpha}, MBR", d.beam.max(1)),
    };
    if !t.members.is_empty() {
        decoding += &format!(", an ensemble of {}", t.members.len() + 1);
    }
    if let Some(r) = d.rescore.as_ref().filter(|_| !d.mbr && !t.greedy()) {
        if d.rescore_beam > 0 {
            decoding += &format!(" joined by the beam of {} of {r}", d.rescore_beam);
        }
        match &d.reranker {
            Some(learned) => decoding += &format!(", rescored by {r}, chosen by {learned}"),
            None => decoding += &format!(", reranked by {r} at weight {}", d.rescore_weight),
        }
    }
    if d.faithful && !t.greedy() {
        decoding += ", among those naming only the source's objects";
    }
    if d.coverage_bonus != 0.0 && !d.mbr && !t.greedy() {
        decoding += &format!(", {} for each of its objects named", d.coverage_bonus);
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "split": args.split, "instructions": predictions.len(), "decoding": decoding,
                "bleu1": b1, "bleu4": b4, "leave_own_out_bleu1": l1, "leave_own_out_bleu4": l4,
                "nll": nll, "perplexity": nll.exp(),
            })
        );
    } else {
        println!(
            "{} ({} instructions, {decoding}): BLEU-1 {b1:.4}, BLEU-4 {b4:.4} against all of each path's instructions; leave-own-out BLEU-1 {l1:.4}, BLEU-4 {l4:.4}; perplexity {:.2}",
            args.split,
            predictions.len(),
            nll.exp()
        );
    }
    Ok(())
}

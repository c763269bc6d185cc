//! The GRU and the encoder-decoder against PyTorch (`scripts/fixtures/make_nmt_fixture.py`), and
//! the `train-nmt` / `translate` / `eval-nmt` commands on a tiny R2R excerpt.

use std::collections::BTreeMap;

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use serde::Deserialize;
use wayfinder::classes::named_classes;
use wayfinder::nmt::gru::{Gru, TorchGruWeights};
use wayfinder::nmt::model::{
    BeamSearch, ModelConfig, Padded, Seq2Seq, TorchTensor, beam_score, best_hypothesis, best_of,
    ensemble_hypotheses,
};
use wayfinder::nmt::rerank::{Candidate, Reranker};
use wayfinder::nmt::translate::{Translator, best_allowed, named_against, rerank};
use wayfinder_ops::dispatch::with_tensor_ops;

use crate::common::{fixture, wayfinder};

#[derive(Deserialize)]
struct GruCase {
    input_size: usize,
    hidden_size: usize,
    lengths: Vec<usize>,
    input: TorchTensor,
    weights: BTreeMap<String, TorchTensor>,
    output: TorchTensor,
    h_n: TorchTensor,
    r: TorchTensor,
    s: TorchTensor,
    grad_input: TorchTensor,
    grads: BTreeMap<String, TorchTensor>,
}

#[derive(Deserialize)]
struct ModelCase {
    name: String,
    config: ModelConfig,
    vocab: usize,
    weights: BTreeMap<String, TorchTensor>,
    sources: Vec<Vec<usize>>,
    targets: Vec<Vec<usize>>,
    logits: TorchTensor,
    nll: f64,
    #[serde(rename = "smoothed_0.1")]
    smoothed: f64,
    grads: BTreeMap<String, TorchTensor>,
    greedy_max_len: usize,
    greedy: Vec<Vec<usize>>,
}

#[derive(Deserialize)]
struct Fixture {
    gru: GruCase,
    models: Vec<ModelCase>,
}

fn reference() -> Fixture {
    serde_json::from_str(&std::fs::read_to_string(fixture("nmt_reference.json")).unwrap()).unwrap()
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().unwrap()
}

/// Largest |a - b| relative to max(1, |b|).
fn assert_close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= tol * b.abs().max(1.0),
            "{what}[{i}]: {a} vs PyTorch {b}"
        );
    }
}

/// `[rows, cols]` row-major transposed.
fn transposed(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; v.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = v[r * cols + c];
        }
    }
    out
}

fn gru_weights(case: &GruCase, suffix: &str) -> TorchGruWeights {
    let w = |k: &str| case.weights[&format!("{k}{suffix}")].data.clone();
    TorchGruWeights {
        weight_ih: w("weight_ih_l0"),
        weight_hh: w("weight_hh_l0"),
        bias_ih: w("bias_ih_l0"),
        bias_hh: w("bias_hh_l0"),
    }
}

/// On `flex`, the host pass with its own backward; under `with_tensor_ops`, Burn's tensor form.
#[test]
fn gru_matches_pytorch_packed_sequences_and_gradients() {
    gru_against_pytorch();
    with_tensor_ops(gru_against_pytorch);
}

fn gru_against_pytorch() {
    let case = reference().gru;
    let device = Device::flex().autodiff();
    let (d_in, h) = (case.input_size, case.hidden_size);
    let (b, t) = (case.input.shape[0], case.input.shape[1]);
    let fwd = Gru::from_torch(&gru_weights(&case, ""), d_in, h, "gru", &device).unwrap();
    let rev = Gru::from_torch(&gru_weights(&case, "_reverse"), d_in, h, "gru", &device).unwrap();
    let x = Tensor::<3>::from_data(
        TensorData::new(case.input.data.clone(), [b, t, d_in]),
        &device,
    )
    .require_grad();
    let keep: Vec<bool> = (0..b * t).map(|k| k % t < case.lengths[k / t]).collect();
    let (out_f, h_f) = fwd.forward(x.clone(), Some(&keep), None, false);
    let (out_r, h_r) = rev.forward(x.clone(), Some(&keep), None, true);
    // PyTorch's padded output: [b, t, 2h] with zeros past each length.
    let mask: Vec<f32> = keep.iter().map(|&k| f32::from(u8::from(k))).collect();
    let mask = Tensor::<3>::from_data(TensorData::new(mask, [b, t, 1]), &device);
    let out = Tensor::cat(vec![out_f, out_r], 2) * mask;
    assert_close(&values(out.clone()), &case.output.data, 1e-5, "outputs");
    let h_n = Tensor::stack::<3>(vec![h_f, h_r], 0);
    assert_close(&values(h_n.clone()), &case.h_n.data, 1e-5, "h_n");

    let r = Tensor::<3>::from_data(TensorData::new(case.r.data.clone(), [b, t, 2 * h]), &device);
    let s = Tensor::<3>::from_data(TensorData::new(case.s.data.clone(), [2, b, h]), &device);
    let loss = (out * r).sum() + (h_n * s).sum();
    let grads = loss.backward();
    assert_close(
        &values(x.grad(&grads).unwrap()),
        &case.grad_input.data,
        1e-4,
        "d input",
    );
    for (gru, suffix) in [(&fwd, ""), (&rev, "_reverse")] {
        let g = |k: &str| &case.grads[&format!("{k}{suffix}")].data;
        let w_ih = values(gru.weight_ih.val().grad(&grads).unwrap());
        assert_close(
            &transposed(&w_ih, d_in, 3 * h),
            g("weight_ih_l0"),
            1e-4,
            "d weight_ih",
        );
        let w_hh = values(gru.weight_hh.val().grad(&grads).unwrap());
        assert_close(
            &transposed(&w_hh, h, 3 * h),
            g("weight_hh_l0"),
            1e-4,
            "d weight_hh",
        );
        let b_ih = values(gru.bias_ih.val().grad(&grads).unwrap());
        assert_close(&b_ih, g("bias_ih_l0"), 1e-4, "d bias_ih");
        let b_hh = values(gru.bias_hh.val().grad(&grads).unwrap());
        assert_close(&b_hh, g("bias_hh_l0"), 1e-4, "d bias_hh");
    }
}

#[test]
fn gru_equals_burns_own_gru() {
    let case = reference().gru;
    let device = Device::flex();
    let (d_in, h) = (case.input_size, case.hidden_size);
    let (b, t) = (case.input.shape[0], case.input.shape[1]);
    let ours = Gru::from_torch(&gru_weights(&case, ""), d_in, h, "gru", &device).unwrap();
    let x = Tensor::<3>::from_data(
        TensorData::new(case.input.data.clone(), [b, t, d_in]),
        &device,
    );
    let (out, _) = ours.forward(x.clone(), None, None, false);
    let burn_out = ours.to_burn().forward(x, None);
    assert_close(&values(out), &values(burn_out), 1e-5, "burn's Gru");
}

#[test]
fn gru_weights_of_the_wrong_shape_are_named() {
    let case = reference().gru;
    let err = Gru::from_torch(&gru_weights(&case, ""), 5, 3, "enc", &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("enc.weight_ih") && err.contains("expected 45"),
        "{err}"
    );
}

fn load(case: &ModelCase, device: &Device) -> Seq2Seq {
    Seq2Seq::from_torch(&case.config, case.vocab, &case.weights, device).unwrap()
}

/// On `flex`, the host GRU pass and fused output loss; under `with_tensor_ops`, Burn's tensor forms.
#[test]
fn encoder_decoders_match_pytorch_logits_losses_and_gradients() {
    models_against_pytorch();
    with_tensor_ops(models_against_pytorch);
}

fn models_against_pytorch() {
    for case in reference().models {
        let device = Device::flex().autodiff();
        let model = load(&case, &device);
        let (src, tgt) = (
            Padded::new(case.sources.clone()),
            Padded::new(case.targets.clone()),
        );
        let logits = model.forward(&src, &tgt);
        assert_eq!(logits.dims().to_vec(), case.logits.shape, "{}", case.name);
        assert_close(
            &values(logits),
            &case.logits.data,
            1e-4,
            &format!("{} logits", case.name),
        );
        let (smoothed, _, _) = model.loss(&src, &tgt, 0.1);
        let smoothed = smoothed.into_scalar::<f64>();
        assert!(
            (smoothed - case.smoothed).abs() < 1e-4,
            "{}: {smoothed} vs {}",
            case.name,
            case.smoothed
        );
        let (loss, nll_sum, tokens) = model.loss(&src, &tgt, 0.0);
        assert_eq!(tokens, case.targets.iter().map(|t| t.len()).sum::<usize>());
        let nll = loss.clone().into_scalar::<f64>();
        assert!(
            (nll - case.nll).abs() < 1e-5,
            "{}: {nll} vs {}",
            case.name,
            case.nll
        );
        assert!((nll_sum.into_scalar::<f64>() / tokens as f64 - nll).abs() < 1e-5);
        let grads = loss.backward();
        let enc_h = model.encoder.d_hidden;
        let e = case.config.embedding;
        let h = case.config.hidden;
        for (key, want) in &case.grads {
            let got = match key.as_str() {
                "src.weight" => values(model.source_embedding.weight.val().grad(&grads).unwrap()),
                "enc.weight_ih_l0" => transposed(
                    &values(model.encoder.weight_ih.val().grad(&grads).unwrap()),
                    e,
                    3 * enc_h,
                ),
                "enc.weight_hh_l0" => transposed(
                    &values(model.encoder.weight_hh.val().grad(&grads).unwrap()),
                    enc_h,
                    3 * enc_h,
                ),
                "enc.weight_ih_l0_reverse" => {
                    let rev = model.encoder_reverse.as_ref().unwrap();
                    transposed(
                        &values(rev.weight_ih.val().grad(&grads).unwrap()),
                        e,
                        3 * enc_h,
                    )
                }
                "dec.weight_hh_l0" => transposed(
                    &values(model.decoder.weight_hh.val().grad(&grads).unwrap()),
                    h,
                    3 * h,
                ),
                "dec.bias_ih_l0" => values(model.decoder.bias_ih.val().grad(&grads).unwrap()),
                "out.weight" => transposed(
                    &values(model.output.weight.val().grad(&grads).unwrap()),
                    h,
                    case.vocab,
                ),
                "out.bias" => values(
                    model
                        .output
                        .bias
                        .as_ref()
                        .unwrap()
                        .val()
                        .grad(&grads)
                        .unwrap(),
                ),
                "w_a.weight" => transposed(
                    &values(
                        model
                            .attention_in
                            .as_ref()
                            .unwrap()
                            .weight
                            .val()
                            .grad(&grads)
                            .unwrap(),
                    ),
                    h,
                    h,
                ),
                "w_c.weight" => transposed(
                    &values(
                        model
                            .attention_out
                            .as_ref()
                            .unwrap()
                            .weight
                            .val()
                            .grad(&grads)
                            .unwrap(),
                    ),
                    2 * h,
                    h,
                ),
                other => panic!("no accessor for {other}"),
            };
            assert_close(&got, &want.data, 1e-4, &format!("{} d {key}", case.name));
        }
        let valid = model.valid();
        assert_eq!(
            valid.greedy(&src, case.greedy_max_len),
            case.greedy,
            "{} greedy",
            case.name
        );
    }
}

/// A beam search of `width` with the mean log-probability per word.
fn search(width: usize, max_len: usize, end_after: Option<usize>) -> BeamSearch {
    BeamSearch {
        width,
        max_len,
        end_after,
        length_alpha: 1.0,
    }
}

#[test]
fn beam_of_width_one_is_greedy_and_beams_return_finished_hypotheses() {
    for case in reference().models {
        let model = load(&case, &Device::flex());
        for (source, greedy) in case.sources.iter().zip(&case.greedy) {
            let beam1 = model.beam(source, &search(1, case.greedy_max_len, None));
            assert_eq!(&beam1, greedy, "{}", case.name);
            let beam4 = model.beam(source, &search(4, case.greedy_max_len, None));
            assert!(beam4.len() <= case.greedy_max_len);
            assert!(!beam4.iter().any(|&w| w < 2), "no <PAD>/<UNK>/<EOS> inside");
            // With an end word, what comes back is a finished hypothesis: it ends with that word
            // (then <EOS>) or runs to the length limit, never a beam cut short mid-search.
            for end in [greedy.last().copied().unwrap_or(2), 2, 3] {
                for width in [1, 4] {
                    let ended = model.beam(source, &search(width, case.greedy_max_len, Some(end)));
                    assert!(
                        ended.last() == Some(&end) || ended.len() == case.greedy_max_len,
                        "{} width {width}: {ended:?} ends neither with {end} nor at {}",
                        case.name,
                        case.greedy_max_len
                    );
                }
            }
        }
    }
}

/// An ensemble's beam averages its members' log-probabilities: with itself a model is alone (the
/// same hypotheses and totals); two models at width 1 take, at each step, the word of the best
/// mean log-probability of the two (teacher-forced along the words found, `<PAD>` and `<UNK>`
/// never written), and the total is the sum of those means.
#[test]
fn an_ensemble_averages_its_members_log_probabilities() {
    let cases = reference().models;
    let device = Device::flex();
    let (a, b) = (load(&cases[0], &device), load(&cases[1], &device));
    let (max_len, v) = (cases[0].greedy_max_len, cases[0].vocab);
    assert_eq!(v, cases[1].vocab);
    for source in &cases[0].sources {
        let alone = a.beam_hypotheses(source, &search(3, max_len, None));
        let twice = ensemble_hypotheses(&[&a, &a], source, &search(3, max_len, None));
        assert_eq!(alone.len(), twice.len());
        for ((w1, s1), (w2, s2)) in alone.iter().zip(&twice) {
            assert_eq!(w1, w2);
            assert!((s1 - s2).abs() < 1e-4, "alone {s1}, with itself {s2}");
        }

        let found = ensemble_hypotheses(&[&a, &b], source, &search(1, max_len, None));
        let (words, total) = &found[0];
        let mut target = words.clone();
        if words.len() < max_len {
            target.push(2); // it ended: <EOS> is counted
        }
        let (src, tgt) = (
            Padded::new(vec![source.clone()]),
            Padded::new(vec![target.clone()]),
        );
        // Log-probabilities over the words that may be written (ids 2.., <EOS> included).
        let log_probs = |m: &Seq2Seq| {
            let logits = values(m.forward(&src, &tgt));
            logits
                .chunks_exact(v)
                .map(|row| {
                    let top = row[2..].iter().fold(f32::NEG_INFINITY, |x, &y| x.max(y)) as f64;
                    let sum: f64 = row[2..].iter().map(|&x| (x as f64 - top).exp()).sum();
                    let norm = top + sum.ln();
                    row.iter().map(|&x| x as f64 - norm).collect::<Vec<f64>>()
                })
                .collect::<Vec<_>>()
        };
        let (la, lb) = (log_probs(&a), log_probs(&b));
        let mut want = 0.0;
        for (t, &w) in target.iter().enumerate() {
            let mean = |j: usize| (la[t][j] + lb[t][j]) / 2.0;
            let best = (2..v).max_by(|&x, &y| mean(x).total_cmp(&mean(y))).unwrap();
            assert_eq!(w, best, "step {t} of {target:?}");
            want += mean(w);
        }
        assert!((total - want).abs() < 1e-3, "total {total} against {want}");
    }
}

/// Teacher-forced, a hypothesis scores what the beam search summed for it (`<PAD>` and `<UNK>`
/// banned, the final `<EOS>` counted where it ended before the length limit). Reranking by another
/// model at weight 0 keeps the beam's choice; at a weight that outweighs the beam's own scores it
/// takes the hypothesis the other model scores best.
#[test]
fn a_hypothesis_scores_alike_teacher_forced_and_reranking_weighs_the_other_model() {
    let cases = reference().models;
    let device = Device::flex();
    let (a, b) = (load(&cases[0], &device), load(&cases[1], &device));
    let (mut moved, mut ended, mut cut) = (0, 0, 0);
    for max_len in [cases[0].greedy_max_len, 3 * cases[0].greedy_max_len] {
        let s = search(4, max_len, None);
        for source in &cases[0].sources {
            let hyps = a.beam_hypotheses(source, &s);
            let words: Vec<Vec<usize>> = hyps.iter().map(|(w, _)| w.clone()).collect();
            for ((w, total), forced) in hyps
                .iter()
                .zip(a.sequence_log_probs(source, &words, max_len))
            {
                assert!(
                    (total - forced).abs() < 1e-3,
                    "{w:?}: beam {total}, teacher-forced {forced}"
                );
                ended += usize::from(w.len() < max_len);
                cut += usize::from(w.len() == max_len);
            }
            let kept = best_hypothesis(hyps.clone(), 1.0);
            assert_eq!(rerank(&b, source, hyps.clone(), &s, 0.0), kept);
            let other = b.sequence_log_probs(source, &words, max_len);
            let score = |i: usize| beam_score(&words[i], other[i], 1.0);
            let by_other = (0..words.len())
                .max_by(|&i, &j| score(i).total_cmp(&score(j)))
                .map(|i| words[i].clone())
                .unwrap_or_default();
            assert_eq!(rerank(&b, source, hyps, &s, 1e6), by_other);
            moved += usize::from(by_other != kept);
        }
    }
    // Both kinds of hypothesis were scored, and the weight changed a choice.
    assert!(
        ended > 0 && cut > 0 && moved > 0,
        "{ended} ended, {cut} cut, {moved} moved"
    );
}

#[test]
fn missing_or_misshapen_torch_weights_are_named() {
    let case = reference().models.remove(1);
    let mut weights = case.weights.clone();
    weights.remove("w_c.weight");
    let err = Seq2Seq::from_torch(&case.config, case.vocab, &weights, &Device::flex())
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("missing weight `w_c.weight`"), "{err}");
    let err = Seq2Seq::from_torch(&case.config, case.vocab + 1, &case.weights, &Device::flex())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("src.weight") && err.contains("expected [12, 4]"),
        "{err}"
    );
}

/// A tiny R2R folder (train = val_seen = the excerpt's three val_seen paths) and a tiny config.
pub fn tiny_r2r(dir: &std::path::Path, epochs: usize) -> (std::path::PathBuf, std::path::PathBuf) {
    let ex: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("r2r_excerpt.json")).unwrap())
            .unwrap();
    let entries: Vec<serde_json::Value> = ex["entries"].as_array().unwrap()[..3].to_vec();
    let r2r = dir.join("r2r");
    std::fs::create_dir_all(&r2r).unwrap();
    for split in ["train", "val_seen", "val_unseen"] {
        std::fs::write(
            r2r.join(format!("R2R_{split}.json")),
            serde_json::to_vec(&entries).unwrap(),
        )
        .unwrap();
    }
    let config = serde_json::json!({
        "model": {"embedding": 8, "hidden": 12, "bidirectional": true, "attention": true, "dropout": 0.1},
        "train": {"batch_size": 4, "epochs": epochs, "lr": 0.01, "beta_1": 0.9, "beta_2": 0.999,
                  "epsilon": 1e-8, "grad_clip": 5.0, "label_smoothing": 0.1, "min_count": 1,
                  "max_source_len": 20, "max_target_len": 30, "seed": 7},
        "decode": {"beam": 2, "max_len": 12}
    });
    let path = dir.join(format!("tiny_{epochs}.json"));
    std::fs::write(&path, serde_json::to_vec(&config).unwrap()).unwrap();
    (r2r, path)
}

/// `train-nmt`'s arguments: `config` on the R2R folder `r2r` with the shipped tagger, into `out`.
pub fn train_nmt_args(
    config: &std::path::Path,
    r2r: &std::path::Path,
    out: &std::path::Path,
) -> Vec<String> {
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    [
        "train-nmt".to_string(),
        "--config".into(),
        s(config),
        "--r2r".into(),
        s(r2r),
        "--tagger".into(),
        tagger(),
        "--out".into(),
        s(out),
    ]
    .to_vec()
}

/// Trains with [`train_nmt_args`] and `extra`, asserting success; returns stdout.
pub fn train_nmt(
    config: &std::path::Path,
    r2r: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> String {
    let mut a = train_nmt_args(config, r2r, out);
    a.extend(extra.iter().map(|x| x.to_string()));
    run_ok(&crate::common::strs(&a))
}

pub fn tagger() -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models/tagger.json")
        .to_string_lossy()
        .to_string()
}

pub fn run_ok(args: &[&str]) -> String {
    let out = wayfinder(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn train_nmt_resumes_to_the_same_curve_and_the_model_translates() {
    let dir = tempfile::tempdir().unwrap();
    let (r2r, config) = tiny_r2r(dir.path(), 3);
    let whole = dir.path().join("whole");
    let parts = dir.path().join("parts");
    let train = |out: &std::path::Path, extra: &[&str]| train_nmt(&config, &r2r, out, extra);
    train(&whole, &[]);
    // The same run in two invocations: two epochs, then the rest after a resume.
    train(&parts, &["--stop-after", "2"]);
    assert_eq!(
        std::fs::read_to_string(parts.join("metrics.csv"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    let again = train_nmt_args(&config, &r2r, &parts);
    let again = wayfinder(&crate::common::strs(&again));
    assert!(
        !again.status.success(),
        "a second run into a used folder needs --resume"
    );
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    train(&parts, &["--resume"]);
    let columns = |p: &std::path::Path| -> Vec<String> {
        // Everything but the wall-clock seconds.
        std::fs::read_to_string(p.join("metrics.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    let (a, b) = (columns(&whole), columns(&parts));
    assert_eq!(a.len(), 4, "header and three epochs");
    assert_eq!(a, b, "same seed, same curve, resumed or not");
    assert!(image::open(whole.join("curves.png")).is_ok());
    // Resumed when finished, a run trains no more and draws its curves again.
    std::fs::remove_file(parts.join("curves.png")).unwrap();
    std::fs::remove_file(parts.join("metrics.csv")).unwrap();
    train(&parts, &["--resume"]);
    assert_eq!(columns(&parts), a, "the finished run's epochs, no more");
    assert!(image::open(parts.join("curves.png")).is_ok());
    for f in [
        "config.json",
        "vocab.json",
        "model.safetensors",
        "checkpoint-003/state.json",
    ] {
        assert!(whole.join(f).exists(), "{f}");
    }
    let losses: Vec<f64> = a[1..]
        .iter()
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(
        losses[2] < losses[0],
        "training lowers the loss: {losses:?}"
    );

    let (model, r2r, tagger) = (whole.to_str().unwrap(), r2r.to_str().unwrap(), tagger());
    let sentence = run_ok(&[
        "translate",
        "--model",
        model,
        "bedroom",
        "to the left of the stairs",
    ]);
    assert_eq!(sentence.lines().count(), 2, "{sentence}");
    // `eval-nmt` of a model on the excerpt's val_seen, with further arguments.
    let eval_args = |model: &str, extra: &[&str]| -> Vec<String> {
        [
            "eval-nmt", "--model", model, "--r2r", r2r, "--split", "val_seen", "--tagger", &tagger,
        ]
        .iter()
        .chain(extra)
        .map(|a| a.to_string())
        .collect()
    };
    let eval = |model: &str, extra: &[&str]| -> serde_json::Value {
        let args = eval_args(model, extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        serde_json::from_str(&run_ok(&args)).unwrap()
    };
    let preds = dir.path().join("preds.json");
    let s = eval(model, &["--out", preds.to_str().unwrap(), "--json"]);
    assert_eq!(s["instructions"], 9);
    for k in ["bleu1", "bleu4", "leave_own_out_bleu1", "perplexity"] {
        assert!(s[k].as_f64().unwrap().is_finite(), "{k}: {s}");
    }
    assert!(s["leave_own_out_bleu1"].as_f64() <= s["bleu1"].as_f64());
    let records: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&preds).unwrap()).unwrap();
    assert_eq!(records.len(), 9);
    for k in ["path_id", "instr_idx", "source", "prediction", "references"] {
        assert!(records[0].get(k).is_some(), "{k}");
    }
    // Minimum-Bayes-risk decoding over a beam of 3, from the command line.
    let m = eval(model, &["--beam", "3", "--mbr", "--json"]);
    assert_eq!(m["decoding"], "beam 3, MBR", "{m}");
    let mbr_scores = m.clone();
    assert!(m["bleu4"].as_f64().unwrap().is_finite(), "{m}");
    let sentence = run_ok(&[
        "translate",
        "--model",
        model,
        "--beam",
        "3",
        "--mbr",
        "bedroom",
    ]);
    assert_eq!(sentence.lines().count(), 1, "{sentence}");
    // Reranked by a model the configuration names (the same configuration trained from another
    // seed), the weight from the command line; on a model without one, `--rescore-weight` is an
    // error naming it.
    let other_config = dir.path().join("seed1.json");
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&config).unwrap()).unwrap();
    c["train"]["seed"] = 1.into();
    std::fs::write(&other_config, c.to_string()).unwrap();
    let other = dir.path().join("seed1");
    train_nmt(&other_config, dir.path().join("r2r").as_path(), &other, &[]);
    let reranked = dir.path().join("reranked");
    std::fs::create_dir(&reranked).unwrap();
    for f in ["vocab.json", "model.safetensors"] {
        std::fs::copy(whole.join(f), reranked.join(f)).unwrap();
    }
    std::fs::copy(
        other.join("model.safetensors"),
        reranked.join("other.safetensors"),
    )
    .unwrap();
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("config.json")).unwrap()).unwrap();
    c["decode"]["beam"] = 3.into();
    c["decode"]["rescore"] = "other.safetensors".into();
    c["decode"]["rescore_weight"] = 1.0.into();
    std::fs::write(reranked.join("config.json"), c.to_string()).unwrap();
    let reranked_path = reranked.to_str().unwrap();
    let r = eval(reranked_path, &["--rescore-weight", "0.5", "--json"]);
    assert_eq!(
        r["decoding"], "beam 3, reranked by other.safetensors at weight 0.5",
        "{r}"
    );
    assert!(r["bleu4"].as_f64().unwrap().is_finite(), "{r}");
    // `--nbest` keeps what each decoding chose among: the chosen hypothesis is the best by the
    // ensemble's mean log-probability plus the weight times the reranking model's, and the
    // scores are the same with and without it.
    let nbest = |model: &str, extra: &[&str]| -> (serde_json::Value, Vec<serde_json::Value>) {
        let path = dir.path().join("nbest.json");
        let mut args = vec!["--nbest", path.to_str().unwrap(), "--json"];
        args.extend_from_slice(extra);
        let s = eval(model, &args);
        let records = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        (s, records)
    };
    let (s, records) = nbest(reranked_path, &["--rescore-weight", "0.5"]);
    assert_eq!(s["bleu4"], r["bleu4"], "{s}");
    assert_eq!(records.len(), 9);
    let mean = |h: &serde_json::Value, key: &str| {
        h[key].as_f64().unwrap() / (h["words"].as_array().unwrap().len() + 1) as f64
    };
    let (mut several, mut moved) = (false, false);
    for rec in &records {
        let hyps = rec["hypotheses"].as_array().unwrap();
        assert!(!hyps.is_empty(), "{rec}");
        several |= hyps.len() > 1;
        let alone = (0..hyps.len())
            .max_by(|&a, &b| mean(&hyps[a], "log_prob").total_cmp(&mean(&hyps[b], "log_prob")))
            .unwrap();
        assert_eq!(rec["references"].as_array().unwrap().len(), 3, "{rec}");
        let score = |h: &serde_json::Value| mean(h, "log_prob") + 0.5 * mean(h, "rescore");
        let best = (0..hyps.len())
            .max_by(|&a, &b| score(&hyps[a]).total_cmp(&score(&hyps[b])))
            .unwrap();
        assert_eq!(rec["chosen"].as_u64(), Some(best as u64), "{rec}");
        moved |= best != alone;
    }
    assert!(
        several && moved,
        "the reranking changes some choice among several"
    );
    // A missing folder for the file is an error before any decoding.
    let err = crate::common::fails(&eval_args(
        reranked_path,
        &["--nbest", "/nonexistent-dir/nbest.json"],
    ));
    assert!(
        err.contains("--nbest") && err.contains("nonexistent-dir"),
        "{err}"
    );
    // Without a reranking model, the beam's best by its own score, and no reranking scores;
    // greedy decoding keeps its one hypothesis, unscored.
    let (_, records) = nbest(model, &["--beam", "3"]);
    for rec in &records {
        let hyps = rec["hypotheses"].as_array().unwrap();
        assert!(hyps.iter().all(|h| h["rescore"].is_null()), "{rec}");
        let best = (0..hyps.len())
            .max_by(|&a, &b| mean(&hyps[a], "log_prob").total_cmp(&mean(&hyps[b], "log_prob")))
            .unwrap();
        assert_eq!(rec["chosen"].as_u64(), Some(best as u64), "{rec}");
    }
    let (_, records) = nbest(model, &["--beam", "1"]);
    for rec in &records {
        let hyps = rec["hypotheses"].as_array().unwrap();
        assert_eq!(hyps.len(), 1, "{rec}");
        assert!(hyps[0]["log_prob"].is_null() && rec["chosen"] == 0, "{rec}");
    }
    // Asked for, minimum Bayes risk chooses instead.
    let m = eval(reranked_path, &["--mbr", "--json"]);
    assert_eq!(m["decoding"], "beam 3, MBR", "{m}");
    assert_eq!(m["bleu4"], mbr_scores["bleu4"], "{m}");
    let err = crate::common::fails(&eval_args(model, &["--rescore-weight", "1"]));
    assert!(
        err.contains("--rescore-weight") && err.contains("decode.rescore"),
        "{err}"
    );
    // A learned reranker (`decode.reranker`) chooses in place of the weighted sum: on every
    // record, the hypothesis it scores highest from the file's words, source and scores. One
    // with a large weight on a word that a hypothesis the ensemble did not prefer contains moves
    // that choice.
    let mut with_reranker = |reranker: &Reranker| {
        std::fs::write(
            reranked.join("reranker.json"),
            serde_json::to_string(reranker).unwrap(),
        )
        .unwrap();
        c["decode"]["reranker"] = "reranker.json".into();
        std::fs::write(reranked.join("config.json"), c.to_string()).unwrap();
        let (s, records) = nbest(reranked_path, &[]);
        let mut moved = false;
        for rec in &records {
            let hyps = rec["hypotheses"].as_array().unwrap();
            let best = learned_choice(reranker, rec);
            assert_eq!(rec["chosen"].as_u64(), Some(best as u64), "{rec}");
            let alone = (0..hyps.len())
                .max_by(|&a, &b| mean(&hyps[a], "log_prob").total_cmp(&mean(&hyps[b], "log_prob")))
                .unwrap();
            moved |= best != alone;
        }
        (s, records, moved)
    };
    let mut only_lp = Reranker {
        dense: [0.0; wayfinder::nmt::rerank::DENSE],
        ngrams: Default::default(),
    };
    only_lp.dense[0] = 1.0;
    // (`with_reranker` checks every record's choice; this one is the ensemble's own.)
    let (s, records, _) = with_reranker(&only_lp);
    assert_eq!(
        s["decoding"], "beam 3, rescored by other.safetensors, chosen by reranker.json",
        "{s}"
    );
    // A word of some hypothesis the ensemble did not prefer.
    let word = records
        .iter()
        .find_map(|rec| {
            let hyps = rec["hypotheses"].as_array().unwrap();
            let chosen = rec["chosen"].as_u64().unwrap() as usize;
            let own: Vec<&serde_json::Value> =
                hyps[chosen]["words"].as_array().unwrap().iter().collect();
            hyps.iter()
                .flat_map(|h| h["words"].as_array().unwrap())
                .find(|w| !own.contains(w))
                .map(|w| w.as_str().unwrap().to_string())
        })
        .expect("some hypothesis has a word the chosen one lacks");
    let mut pulled = only_lp.clone();
    pulled.ngrams.insert(word.clone(), 100.0);
    let (_, _, moved) = with_reranker(&pulled);
    assert!(moved, "a weight of 100 on `{word}` moves a choice");
    // The reranking model's own beam (`--rescore-beam`, `decode.rescore_beam`) joins the
    // ensemble's: its hypotheses come after the ensemble's, each once, marked by the beams that
    // found them; one the ensemble's beam did not find scores the same pair of log-probabilities
    // as in the beam of the two models' roles swapped (beam totals against teacher-forced ones);
    // a reranker weighing that beam alone chooses from it.
    let mut from_own = only_lp.clone();
    from_own.dense[7] = 100.0;
    with_reranker(&from_own);
    let (joined, records) = nbest(reranked_path, &["--rescore-beam", "3"]);
    assert_eq!(
        joined["decoding"],
        "beam 3 joined by the beam of 3 of other.safetensors, rescored by other.safetensors, chosen by reranker.json",
        "{joined}"
    );
    let swapped = dir.path().join("swapped");
    std::fs::create_dir(&swapped).unwrap();
    std::fs::copy(whole.join("vocab.json"), swapped.join("vocab.json")).unwrap();
    std::fs::copy(
        other.join("model.safetensors"),
        swapped.join("model.safetensors"),
    )
    .unwrap();
    std::fs::copy(
        whole.join("model.safetensors"),
        swapped.join("other.safetensors"),
    )
    .unwrap();
    let mut sc = c.clone();
    sc["decode"].as_object_mut().unwrap().remove("reranker");
    std::fs::write(swapped.join("config.json"), sc.to_string()).unwrap();
    let (_, swapped_records) = nbest(swapped.to_str().unwrap(), &[]);
    let mut only_own = 0;
    for (rec, other_rec) in records.iter().zip(&swapped_records) {
        let hyps = rec["hypotheses"].as_array().unwrap();
        let texts: Vec<&serde_json::Value> = hyps.iter().map(|h| &h["words"]).collect();
        for (i, t) in texts.iter().enumerate() {
            assert!(!texts[..i].contains(t), "each hypothesis once: {rec}");
        }
        check_named(rec);
        let first_own = hyps.iter().position(|h| h["in_beam"] == false);
        if let Some(k) = first_own {
            assert!(hyps[k..].iter().all(|h| h["in_beam"] == false), "{rec}");
        }
        for h in hyps.iter().filter(|h| h["in_beam"] == false) {
            only_own += 1;
            assert_eq!(h["in_rescore_beam"], true, "{rec}");
            let twin = other_rec["hypotheses"]
                .as_array()
                .unwrap()
                .iter()
                .find(|o| o["words"] == h["words"])
                .expect("found by the swapped beam too");
            for (a, b) in [("log_prob", "rescore"), ("rescore", "log_prob")] {
                let (x, y) = (h[a].as_f64().unwrap(), twin[b].as_f64().unwrap());
                assert!((x - y).abs() < 1e-3, "{a} {x} against {y}: {rec}");
            }
        }
        let chosen = &hyps[rec["chosen"].as_u64().unwrap() as usize];
        assert_eq!(chosen["in_rescore_beam"], true, "{rec}");
        assert_eq!(
            rec["chosen"].as_u64(),
            Some(learned_choice(&from_own, rec) as u64)
        );
    }
    assert!(only_own > 0, "the reranking model's beam adds hypotheses");
    let (_, records) = nbest(reranked_path, &["--rescore-beam", "0"]);
    assert!(records.iter().all(|r| {
        r["hypotheses"]
            .as_array()
            .unwrap()
            .iter()
            .all(|h| h["in_beam"] == true && h["in_rescore_beam"] == false)
    }));
    let err = crate::common::fails(&eval_args(model, &["--rescore-beam", "3"]));
    assert!(
        err.contains("--rescore-beam") && err.contains("decode.rescore"),
        "{err}"
    );
    let mut no_model = sc.clone();
    no_model["decode"]
        .as_object_mut()
        .unwrap()
        .remove("rescore");
    no_model["decode"]["rescore_beam"] = 3.into();
    std::fs::write(swapped.join("config.json"), no_model.to_string()).unwrap();
    let err = crate::common::fails(&eval_args(swapped.to_str().unwrap(), &[]));
    assert!(
        err.contains("config.json") && err.contains("decode.rescore_beam"),
        "{err}"
    );
    // `decode.faithful` chooses the reranker's best among the hypotheses marked `names_only`
    // (all of them here: the tiny models name no class), says so, and `--unfaithful` drops it.
    let mut fc = c.clone();
    fc["decode"]["faithful"] = true.into();
    std::fs::write(reranked.join("config.json"), fc.to_string()).unwrap();
    let (f, records) = nbest(reranked_path, &[]);
    assert!(
        f["decoding"]
            .as_str()
            .unwrap()
            .ends_with(", among those naming only the source's objects"),
        "{f}"
    );
    for rec in &records {
        let allowed: Vec<bool> = rec["hypotheses"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["names_only"].as_bool().unwrap())
            .collect();
        assert_eq!(
            rec["chosen"].as_u64().map(|k| k as usize),
            best_allowed(&learned_scores(&from_own, rec), &allowed),
            "{rec}"
        );
    }
    let (u, _) = nbest(reranked_path, &["--unfaithful"]);
    assert!(
        !u["decoding"]
            .as_str()
            .unwrap()
            .contains("among those naming"),
        "{u}"
    );
    std::fs::write(reranked.join("config.json"), c.to_string()).unwrap();
    // `--no-reranker` chooses by the weighted sum again; `--rescore-weight` alone is an error.
    let again = eval(
        reranked_path,
        &["--no-reranker", "--rescore-weight", "0.5", "--json"],
    );
    assert_eq!(again["bleu4"], r["bleu4"], "{again}");
    let err = crate::common::fails(&eval_args(reranked_path, &["--rescore-weight", "0.5"]));
    assert!(
        err.contains("--rescore-weight") && err.contains("--no-reranker"),
        "{err}"
    );
    // A reranker without a reranking model, or a broken file, is an error naming the file.
    let mut bare = c.clone();
    bare["decode"].as_object_mut().unwrap().remove("rescore");
    std::fs::write(reranked.join("config.json"), bare.to_string()).unwrap();
    let err = crate::common::fails(&eval_args(reranked_path, &[]));
    assert!(
        err.contains("config.json") && err.contains("decode.rescore"),
        "{err}"
    );
    std::fs::write(reranked.join("config.json"), c.to_string()).unwrap();
    std::fs::write(reranked.join("reranker.json"), "{\"dense\": [1]}").unwrap();
    let err = crate::common::fails(&eval_args(reranked_path, &[]));
    assert!(err.contains("reranker.json"), "{err}");
}

/// The hypothesis `reranker` chooses among an `eval-nmt --nbest` record's.
fn learned_choice(reranker: &Reranker, rec: &serde_json::Value) -> usize {
    best_of(&learned_scores(reranker, rec)).unwrap()
}

/// The scores `reranker` gives an `eval-nmt --nbest` record's hypotheses.
fn learned_scores(reranker: &Reranker, rec: &serde_json::Value) -> Vec<f64> {
    let hyps = rec["hypotheses"].as_array().unwrap();
    let source: Vec<&str> = rec["source"].as_str().unwrap().split(' ').collect();
    let pool: Vec<Candidate> = hyps
        .iter()
        .map(|h| Candidate {
            words: h["words"]
                .as_array()
                .unwrap()
                .iter()
                .map(|w| w.as_str().unwrap())
                .collect(),
            log_prob: h["log_prob"].as_f64().unwrap(),
            rescore: h["rescore"].as_f64().unwrap(),
            in_beam: h["in_beam"].as_bool().unwrap(),
            in_rescore_beam: h["in_rescore_beam"].as_bool().unwrap(),
        })
        .collect();
    reranker.scores(&pool, &source)
}

#[test]
fn bad_nmt_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (r2r, config) = tiny_r2r(dir.path(), 1);
    let run = dir.path().join("run");
    train_nmt(&config, &r2r, &run, &[]);
    let model = run.to_str().unwrap();
    // A phrase of unknown words only.
    let out = wayfinder(&["translate", "--model", model, "zzzz qqqq"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no word the instruction model knows"));
    // A model folder without its vocabulary.
    std::fs::remove_file(run.join("vocab.json")).unwrap();
    let out = wayfinder(&["translate", "--model", model, "bedroom"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("vocab.json"));
    // A configuration with an unknown key.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, br#"{"model": {"embedding": 8, "hidden": 12, "bidirectional": false, "attention": false, "dropuot": 0.1}}"#).unwrap();
    let out = wayfinder(&[
        "train-nmt",
        "--config",
        bad.to_str().unwrap(),
        "--r2r",
        r2r.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.json") && err.contains("dropuot"), "{err}");
}

/// `eval-nmt --nbest` with the shipped model on three R2R instructions: each hypothesis's
/// `names_only` and `keywords` are what `named_against` reads of its words against the source's
/// classes, and some hypotheses name the source's objects (the count the coverage bonus and
/// `scripts/train/choose_coverage_bonus.py` read).
#[test]
fn the_nbest_dump_counts_the_sources_objects_each_hypothesis_names() {
    let dir = tempfile::tempdir().unwrap();
    let (r2r, _) = tiny_r2r(dir.path(), 1);
    let nbest = dir.path().join("nbest.json");
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/nmt");
    run_ok(&[
        "eval-nmt",
        "--model",
        model.to_str().unwrap(),
        "--r2r",
        r2r.to_str().unwrap(),
        "--split",
        "val_seen",
        "--limit",
        "3",
        "--nbest",
        nbest.to_str().unwrap(),
    ]);
    let records: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&nbest).unwrap()).unwrap();
    assert_eq!(records.len(), 3);
    let naming: usize = records.iter().map(check_named).sum();
    assert!(naming > 0, "some hypothesis names a keyword's object");
}

/// Checks each hypothesis of an `eval-nmt --nbest` record: `names_only` (it names no class its
/// source does not name) and `keywords` (how many of the source's it names) are what
/// `named_against` reads of its words. Returns how many name at least one of the source's.
fn check_named(rec: &serde_json::Value) -> usize {
    let source: Vec<&str> = rec["source"].as_str().unwrap().split(' ').collect();
    let named = named_classes(&source);
    let mut naming = 0;
    for h in rec["hypotheses"].as_array().unwrap() {
        let words: Vec<String> = h["words"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w.as_str().unwrap().to_string())
            .collect();
        let n = named_against(&words, &named);
        assert_eq!(h["names_only"], n.only, "{rec}");
        assert_eq!(h["keywords"], n.keywords, "{rec}");
        naming += (n.keywords > 0) as usize;
    }
    naming
}

/// The shipped model's own decoding (`models/nmt`, `decode.faithful`) names only the objects of its
/// keywords: for phrases where its choice among every hypothesis names another (the guide's "door
/// ahead" and "plant ahead", from `eval-guide` on mapping_5_1.sh's houses: a sink, a table), the
/// faithful choice is the best of the pool by the learned reranker among those that name none.
#[test]
fn the_shipped_decoding_names_only_the_keywords_objects() {
    let device = wayfinder::device::DeviceChoice::default().device().unwrap();
    let mut t = Translator::load(std::path::Path::new("models/nmt"), &device).unwrap();
    assert!(
        t.config.decode.faithful,
        "models/nmt/config.json keeps decode.faithful"
    );
    assert!(t.config.decode.coverage_bonus > 0.0, "and a coverage bonus");
    let phrases: Vec<Vec<String>> = ["door ahead", "plant ahead"]
        .iter()
        .map(|p| p.split(' ').map(String::from).collect())
        .collect();
    let ids: Vec<Vec<usize>> = phrases.iter().map(|p| t.phrase_ids(p).unwrap()).collect();
    let reranker = Reranker::load(std::path::Path::new("models/nmt/reranker.json")).unwrap();
    let faithful = t.decode(&ids);
    t.config.decode.faithful = false;
    let every = t.decode(&ids);
    for ((phrase, f), e) in phrases.iter().zip(&faithful).zip(&every) {
        let named = named_classes(phrase);
        let words =
            |d: &wayfinder::nmt::translate::Decoded, k: usize| t.words(&d.hypotheses[k].words);
        // The same pool either way; only the choice differs.
        assert_eq!(f.hypotheses.len(), e.hypotheses.len());
        let unfaithful = words(e, e.chosen);
        assert!(
            !named_against(&unfaithful, &named).only,
            "{phrase:?}: {unfaithful:?}"
        );
        let chosen = words(f, f.chosen);
        assert!(
            named_against(&chosen, &named).only,
            "{phrase:?}: {chosen:?}"
        );
        let texts: Vec<Vec<String>> = (0..f.hypotheses.len()).map(|k| words(f, k)).collect();
        // What each hypothesis names, as `--nbest` writes it.
        for (h, w) in f.hypotheses.iter().zip(&texts) {
            let n = named_against(w, &named);
            assert_eq!((h.names_only, h.keywords), (n.only, n.keywords), "{w:?}");
        }
        assert!(
            f.hypotheses.iter().any(|h| h.keywords > 0),
            "{phrase:?}: some hypothesis names its object"
        );
        let pool: Vec<Candidate> = f
            .hypotheses
            .iter()
            .zip(&texts)
            .map(|(h, w)| Candidate {
                words: w.iter().map(String::as_str).collect(),
                log_prob: h.log_prob.unwrap(),
                rescore: h.rescore.unwrap(),
                in_beam: h.in_beam,
                in_rescore_beam: h.in_rescore_beam,
            })
            .collect();
        let source = t.words(&t.phrase_ids(phrase).unwrap());
        let source: Vec<&str> = source.iter().map(String::as_str).collect();
        // The configuration's bonus for each of the source's objects named.
        let scores: Vec<f64> = reranker
            .scores(&pool, &source)
            .iter()
            .zip(&texts)
            .map(|(s, w)| {
                s + t.config.decode.coverage_bonus * named_against(w, &named).keywords as f64
            })
            .collect();
        let allowed: Vec<bool> = texts
            .iter()
            .map(|w| named_against(w, &named).only)
            .collect();
        assert_eq!(
            Some(f.chosen),
            best_allowed(&scores, &allowed),
            "{phrase:?}"
        );
        assert_eq!(Some(e.chosen), best_of(&scores), "{phrase:?}");
    }
}

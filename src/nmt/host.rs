//! Greedy decoding on the host for inference on `flex`: the encoder (all steps' input projections
//! as one product, masked GRU steps both ways, the attention keys) and the decoder's step
//! (embedding, GRU, attention, output layer, argmax) as plain loops and `crates/gemm` products
//! over `Vec<f32>`, with [`wayfinder_ops::gru`]'s vectorised GRU step, instead of the two dozen
//! tensor operations Burn needs per step. Same arithmetic as [`Seq2Seq::greedy`]'s tensor path (tested equal),
//! rounded in a different order.

use wayfinder_ops::gru::HostGru;
use wayfinder_ops::host::to_vec as host_vec;
use wayfinder_ops::matmul::product as matmul;

use super::gru::Gru;
use super::model::{Padded, Seq2Seq, greedy_words};
use super::vocab::{PAD, UNK};

/// A GRU's weights copied to the host.
fn host_gru(g: &Gru) -> HostGru {
    HostGru {
        hidden: g.d_hidden,
        w_ih: host_vec(g.weight_ih.val()),
        b_ih: host_vec(g.bias_ih.val()),
        w_hh: host_vec(g.weight_hh.val()),
        b_hh: host_vec(g.bias_hh.val()),
    }
}

/// The decoder's weights and the encoding of a batch, on the host.
struct Decoder {
    e: usize,
    h: usize,
    vocab: usize,
    embedding: Vec<f32>,
    gru: HostGru,
    /// Attention over the encoding and the combining layer `[2h, h]` (context first).
    attention: Option<(Attention, Vec<f32>)>,
    w_out: Vec<f32>,
    b_out: Vec<f32>,
}

/// What attention reads of a batch's encoding: the outputs `[b, s, h]`, keys `[b, s, h]` and the
/// padding bias `[b, s]`.
struct Attention {
    outputs: Vec<f32>,
    keys: Vec<f32>,
    mask: Vec<f32>,
    s: usize,
}

/// The encoding of a batch on the host: the decoder's first state `[b, h]` and, with attention,
/// what it reads.
struct HostEncoded {
    state: Vec<f32>,
    attention: Option<Attention>,
}

/// [`Seq2Seq::encode`] on the host.
fn encode(model: &Seq2Seq, source: &Padded) -> HostEncoded {
    let (b, s) = (source.batch(), source.max_len);
    let [_, e] = model.source_embedding.weight.dims();
    let table = host_vec(model.source_embedding.weight.val());
    // Inputs time-major, [s, b, e]; padding reads <pad>'s row and is masked.
    let mut x = Vec::with_capacity(s * b * e);
    for t in 0..s {
        for ids in &source.ids {
            let id = ids.get(t).copied().unwrap_or(PAD);
            x.extend_from_slice(&table[id * e..(id + 1) * e]);
        }
    }
    let keep: Vec<Vec<bool>> = (0..s)
        .map(|t| source.ids.iter().map(|ids| t < ids.len()).collect())
        .collect();
    // One direction: every step's state [s, b, hd] and the last one [b, hd].
    let run = |g: &Gru, reverse: bool| {
        let g = host_gru(g);
        let hd = g.hidden;
        let gi = g.project(&x, s * b, e);
        let mut state = vec![0f32; b * hd];
        let mut steps = vec![0f32; s * b * hd];
        let order: Vec<usize> = if reverse {
            (0..s).rev().collect()
        } else {
            (0..s).collect()
        };
        for t in order {
            g.step(&gi[t * b * 3 * hd..], 3 * hd, &mut state, Some(&keep[t]));
            steps[t * b * hd..(t + 1) * b * hd].copy_from_slice(&state);
        }
        (steps, state, hd)
    };
    let (fwd, fwd_last, hf) = run(&model.encoder, false);
    let bwd = model.encoder_reverse.as_ref().map(|g| run(g, true));
    let h = hf + bwd.as_ref().map_or(0, |r| r.2);
    let mut state = vec![0f32; b * h];
    for i in 0..b {
        state[i * h..i * h + hf].copy_from_slice(&fwd_last[i * hf..(i + 1) * hf]);
        if let Some((_, last, hb)) = &bwd {
            state[i * h + hf..(i + 1) * h].copy_from_slice(&last[i * hb..(i + 1) * hb]);
        }
    }
    let attention = model.attention_in.as_ref().map(|w_in| {
        // Outputs [b, s, h]: the forward and backward states side by side.
        let mut outputs = vec![0f32; b * s * h];
        for i in 0..b {
            for t in 0..s {
                let o = &mut outputs[(i * s + t) * h..][..h];
                o[..hf].copy_from_slice(&fwd[(t * b + i) * hf..][..hf]);
                if let Some((steps, _, hb)) = &bwd {
                    o[hf..].copy_from_slice(&steps[(t * b + i) * hb..][..*hb]);
                }
            }
        }
        let keys = matmul(&outputs, (b * s, h), &host_vec(w_in.weight.val()), h, None);
        let mask = source
            .ids
            .iter()
            .flat_map(|ids| (0..s).map(move |t| if t < ids.len() { 0.0 } else { -1e9 }))
            .collect();
        Attention {
            outputs,
            keys,
            mask,
            s,
        }
    });
    HostEncoded { state, attention }
}

impl Decoder {
    fn new(model: &Seq2Seq, attention: Option<Attention>) -> Self {
        let [vocab, e] = model.target_embedding.weight.dims();
        let attention = attention
            .zip(model.attention_out.as_ref())
            .map(|(a, w_c)| (a, host_vec(w_c.weight.val())));
        Self {
            e,
            h: model.decoder.d_hidden,
            vocab,
            embedding: host_vec(model.target_embedding.weight.val()),
            gru: host_gru(&model.decoder),
            attention,
            w_out: host_vec(model.output.weight.val()),
            b_out: model
                .output
                .bias
                .as_ref()
                .map_or_else(|| vec![0.0; vocab], |b| host_vec(b.val())),
        }
    }

    /// One step for `ids` from the states `state` (`[b, h]`, updated): the logits `[b, vocab]`,
    /// `<pad>` and `<unk>` banned.
    fn step(&self, ids: &[usize], state: &mut [f32]) -> Vec<f32> {
        let (b, e, h) = (ids.len(), self.e, self.h);
        let x: Vec<f32> = ids
            .iter()
            .flat_map(|&id| &self.embedding[id * e..(id + 1) * e])
            .copied()
            .collect();
        let gi = self.gru.project(&x, b, e);
        self.gru.step(&gi, 3 * h, state, None);
        let features = match &self.attention {
            None => state.to_vec(),
            Some((att, w_c)) => {
                let (outputs, keys, mask, s) = (&att.outputs, &att.keys, &att.mask, att.s);
                // [context, state] per row, then tanh(. W_c).
                let mut cat = vec![0f32; b * 2 * h];
                let mut w = vec![0f32; s];
                for i in 0..b {
                    let q = &state[i * h..(i + 1) * h];
                    for (t, wt) in w.iter_mut().enumerate() {
                        let k = &keys[(i * s + t) * h..][..h];
                        *wt = q.iter().zip(k).map(|(a, b)| a * b).sum::<f32>() + mask[i * s + t];
                    }
                    let max = w.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    w.iter_mut().for_each(|v| *v = (*v - max).exp());
                    let sum: f32 = w.iter().sum();
                    let row = &mut cat[i * 2 * h..(i + 1) * 2 * h];
                    for (t, wt) in w.iter().enumerate() {
                        let o = &outputs[(i * s + t) * h..][..h];
                        for (c, v) in row[..h].iter_mut().zip(o) {
                            *c += wt / sum * v;
                        }
                    }
                    row[h..].copy_from_slice(q);
                }
                let mut f = matmul(&cat, (b, 2 * h), w_c, h, None);
                f.iter_mut().for_each(|v| *v = v.tanh());
                f
            }
        };
        let mut logits = matmul(
            &features,
            (b, h),
            &self.w_out,
            self.vocab,
            Some(&self.b_out),
        );
        for row in logits.chunks_exact_mut(self.vocab) {
            row[PAD] -= 1e9;
            row[UNK] -= 1e9;
        }
        logits
    }
}

/// The first index of each row's maximum (as Burn's `argmax`).
fn argmax_rows(logits: &[f32], vocab: usize) -> Vec<usize> {
    logits
        .chunks_exact(vocab)
        .map(|row| {
            let mut best = 0;
            for (i, &v) in row.iter().enumerate() {
                if v > row[best] {
                    best = i;
                }
            }
            best
        })
        .collect()
}

/// Greedy decoding of `source` on the host, at most `max_len` words each (without the final
/// `<EOS>`).
pub fn greedy(model: &Seq2Seq, source: &Padded, max_len: usize) -> Vec<Vec<usize>> {
    let (decoder, mut state) = prepare(model, source);
    greedy_words(source.batch(), max_len, |last| {
        argmax_rows(&decoder.step(last, &mut state), decoder.vocab)
    })
}

/// The encoding of `source` and the decoder, with its first state.
fn prepare(model: &Seq2Seq, source: &Padded) -> (Decoder, Vec<f32>) {
    let HostEncoded { state, attention } = encode(model, source);
    (Decoder::new(model, attention), state)
}

/// The first step's logits on the host, for tests.
#[cfg(test)]
fn first_logits(model: &Seq2Seq, source: &Padded) -> burn::tensor::Tensor<2> {
    use burn::tensor::{Tensor, TensorData};
    let (decoder, mut state) = prepare(model, source);
    let b = source.batch();
    let logits = decoder.step(&vec![super::vocab::EOS; b], &mut state);
    let device = model.output.weight.device();
    Tensor::from_data(TensorData::new(logits, [b, decoder.vocab]), &device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nmt::model::{ModelConfig, Padded};
    use crate::nmt::vocab::EOS;
    use burn::tensor::Device;

    /// The host decoder gives the tensor path's first-step logits and greedy words, for the plain
    /// model and for the bidirectional one with attention, on sources of different lengths.
    #[test]
    fn host_greedy_equals_the_tensor_path() {
        let device = Device::flex();
        device.seed(11);
        let sources = Padded::new(vec![
            vec![5, 6, 7, 8],
            vec![9, 10],
            vec![11, 12, 13, 14, 15, 16],
        ]);
        for (bidirectional, attention) in [(false, false), (true, true)] {
            let config = ModelConfig {
                embedding: 12,
                hidden: 16,
                bidirectional,
                attention,
                dropout: 0.0,
            };
            let model = config.init(40, &device).unwrap();
            let enc = model.encode(&sources);
            let b = sources.batch();
            let (reference, _) = model.decode_logits(&enc, vec![EOS as i64; b], enc.state.clone());
            let ours = first_logits(&model, &sources);
            let d = (ours - reference).abs().max().into_scalar::<f32>();
            assert!(d < 1e-4, "attention {attention}: logits differ by {d}");
            let words = greedy(&model, &sources, 12);
            assert_eq!(
                words,
                model.greedy_tensors(&enc, 12),
                "attention {attention}"
            );
            assert!(words.iter().any(|w| !w.is_empty()));
        }
    }
}

#!/usr/bin/env python3
"""Writes tests/fixtures/nmt_reference.json: PyTorch outputs and gradients that our GRU and
encoder-decoder must reproduce (src/nmt/gru.rs, src/nmt/model.rs).

    pip install torch
    python3 scripts/make_nmt_fixture.py

Contents, all float32, fixed seed:
- "gru": an nn.GRU (input 4, hidden 3, bidirectional) on a padded batch of 3 sequences with lengths
  5, 3, 1 (packed), its per-direction outputs at the real steps and final states, and the gradients of
  sum(outputs * R) + sum(h_n * S) with respect to the input and every weight.
- "models": the plain and the attention encoder-decoder (vocab 11, embedding 4, hidden 6) with their
  weights under the PyTorch module's names, a padded batch, the mean token NLL (padding ignored),
  the label-smoothed loss (0.1), the gradients of the NLL for a few weights, and greedy decodes.
"""
import json
import os

import torch
import torch.nn.functional as F
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from nmt_torch import PAD, Seq2Seq

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "nmt_reference.json")


def flat(t):
    return [round(float(v), 8) for v in t.detach().reshape(-1).tolist()]


def tensor(t):
    return {"shape": list(t.shape), "data": flat(t)}


def gru_case():
    torch.manual_seed(0)
    gru = torch.nn.GRU(4, 3, batch_first=True, bidirectional=True)
    lengths = [5, 3, 1]
    x = torch.randn(3, 5, 4)
    for b, n in enumerate(lengths):
        x[b, n:] = 0
    x.requires_grad_(True)
    packed = pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
    out, h_n = gru(packed)
    out, _ = pad_packed_sequence(out, batch_first=True, total_length=5)
    r = torch.randn(out.shape)
    s = torch.randn(h_n.shape)
    (out * r).sum().add((h_n * s).sum()).backward()
    weights = {n: tensor(p) for n, p in gru.named_parameters()}
    grads = {n: tensor(p.grad) for n, p in gru.named_parameters()}
    return {
        "input_size": 4,
        "hidden_size": 3,
        "lengths": lengths,
        "input": tensor(x),
        "weights": weights,
        "output": tensor(out),
        "h_n": tensor(h_n),
        "r": tensor(r),
        "s": tensor(s),
        "grad_input": tensor(x.grad),
        "grads": grads,
    }


def model_case(name, bidirectional, attention, seed):
    torch.manual_seed(seed)
    vocab, emb, hidden = 11, 4, 6
    model = Seq2Seq(vocab, emb, hidden, bidirectional, attention)
    sources = [[3, 4, 5, 6], [7, 8], [9, 10, 3]]
    targets = [[5, 6, 7, 2], [8, 9, 10, 4, 3, 2], [2]]
    s_len = max(map(len, sources))
    t_len = max(map(len, targets))
    src = torch.tensor([s + [PAD] * (s_len - len(s)) for s in sources])
    tgt = torch.tensor([t + [PAD] * (t_len - len(t)) for t in targets])
    lengths = [len(s) for s in sources]
    logits = model(src, tgt, lengths)
    nll = F.cross_entropy(logits.reshape(-1, vocab), tgt.reshape(-1), ignore_index=PAD)
    smoothed = F.cross_entropy(
        logits.reshape(-1, vocab), tgt.reshape(-1), ignore_index=PAD, label_smoothing=0.1
    )
    nll.backward()
    params = dict(model.named_parameters())
    grad_names = ["src.weight", "enc.weight_ih_l0", "enc.weight_hh_l0", "dec.weight_hh_l0",
                  "dec.bias_ih_l0", "out.weight", "out.bias"]
    if bidirectional:
        grad_names.append("enc.weight_ih_l0_reverse")
    if attention:
        grad_names += ["w_a.weight", "w_c.weight"]
    greedy = model.greedy(src, 7, lengths)
    decodes = []
    for row in greedy.tolist():
        words = []
        for w in row:
            if w == 2:
                break
            words.append(w)
        decodes.append(words)
    return {
        "name": name,
        "config": {"embedding": emb, "hidden": hidden, "bidirectional": bidirectional,
                   "attention": attention, "dropout": 0.0},
        "vocab": vocab,
        "weights": {n: tensor(p) for n, p in params.items()},
        "sources": sources,
        "targets": targets,
        "logits": tensor(logits),
        "nll": float(nll.detach()),
        "smoothed_0.1": float(smoothed.detach()),
        "grads": {n: tensor(params[n].grad) for n in grad_names},
        "greedy_max_len": 7,
        "greedy": decodes,
    }


def main():
    torch.set_num_threads(1)
    fixture = {
        "source": "scripts/make_nmt_fixture.py, torch " + torch.__version__,
        "gru": gru_case(),
        "models": [
            model_case("plain", False, False, 1),
            model_case("attention", True, True, 2),
        ],
    }
    with open(OUT, "w") as f:
        json.dump(fixture, f, separators=(",", ":"))
    print(f"wrote {OUT} ({os.path.getsize(OUT)} bytes)")


if __name__ == "__main__":
    main()

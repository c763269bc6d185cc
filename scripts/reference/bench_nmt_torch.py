#!/usr/bin/env python3
"""Times the PyTorch twin of `wayfinder bench nmt`: one training step (forward, backward, Adam) and
greedy decoding of a batch of the plain GRU encoder-decoder (or, with --attention, the
bidirectional-encoder attention model), same shape and thread count.

    pip install torch
    python3 scripts/reference/bench_nmt_torch.py --threads 2
"""
import argparse
import statistics
import time

import torch
import torch.nn.functional as F

from nmt_torch import EOS, PAD, Seq2Seq


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--source-len", type=int, default=15)
    p.add_argument("--target-len", type=int, default=30)
    p.add_argument("--vocab", type=int, default=3000)
    p.add_argument("--embedding", type=int, default=256)
    p.add_argument("--hidden", type=int, default=512)
    p.add_argument("--attention", action="store_true")
    p.add_argument("--repeat", type=int, default=5)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = Seq2Seq(a.vocab, a.embedding, a.hidden, a.attention, a.attention)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, betas=(0.9, 0.999), eps=1e-8)
    src = torch.randint(3, a.vocab, (a.batch, a.source_len))
    tgt = torch.randint(3, a.vocab, (a.batch, a.target_len))
    tgt[:, -1] = EOS
    steps, decodes = [], []
    # Greedy decoding of the model as initialised, so every row runs to the length limit (as
    # `wayfinder bench nmt`): a trained model may end every row early.
    for i in range(a.repeat + 1):
        t = time.perf_counter()
        model.greedy(src, a.target_len)
        if i:
            decodes.append(time.perf_counter() - t)
    for i in range(a.repeat + 1):
        t = time.perf_counter()
        logits = model(src, tgt)
        loss = F.cross_entropy(logits.reshape(-1, a.vocab), tgt.reshape(-1), ignore_index=PAD)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:
            steps.append(time.perf_counter() - t)
    print(
        f"pytorch {torch.__version__} ({a.threads} threads, batch {a.batch}, {a.source_len} -> "
        f"{a.target_len} tokens, vocab {a.vocab}, emb {a.embedding}, hidden {a.hidden}"
        f"{', attention' if a.attention else ''}): training step "
        f"{statistics.median(steps) * 1e3:.1f} ms, greedy decode {statistics.median(decodes) * 1e3:.1f} ms"
    )


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Fits the shipped instruction model's learned reranker (`decode.reranker`, issue 28).

Reads the beams `eval-nmt --nbest` wrote for R2R training instructions (the ensemble's finished
hypotheses, each with its total log-probability under the ensemble and under the reranking
model) and fits a linear score over each hypothesis's features, as `src/nmt/rerank.rs` computes
them: six dense ones (both log-probabilities over the length with `<EOS>`, the length over 30,
the length over the source's over 5, the share of words copied from the source, the squared
length over 30) and, for each word and word pair that at least MIN_COUNT training hypotheses
contain, whether the hypothesis contains it. The fit is ridge regression, within each
instruction's beam (features and targets centred per beam), of a mixture of two sentence BLEU-4s
(add-one smoothing): against the path's other instructions (weight ALPHA) and against all of
them (1 - ALPHA). The dense weights are regularised a hundred times less than the word weights.
The source is cut to the model's `train.max_source_len` words, read from NMT_CONFIG
(models/nmt/config.json by default), as the model reads it.

ALPHA and the ridge weight LAMBDA are chosen on val_seen from a grid: the highest leave-own-out
BLEU-4 whose BLEU-4 against all references stays within 0.01 of the weighted sum's choice
(`decode.rescore_weight`, 2). The table prints every grid point on val_seen and, for the record,
val_unseen; val_unseen decides nothing.

    wayfinder eval-nmt --r2r R2R --split train --limit 12000 --nbest train.json
    wayfinder eval-nmt --r2r R2R --split val_seen --no-reranker --nbest seen.json
    wayfinder eval-nmt --r2r R2R --split val_unseen --no-reranker --nbest unseen.json
    scripts/train/train_nmt_reranker.py train.json seen.json unseen.json models/nmt/reranker.json
"""
import collections
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "reference"))
import nbest_rerank as nr  # noqa: E402

MIN_COUNT = 30
ALPHAS = (0.5, 0.7, 0.85, 1.0)
LAMBDAS = (10.0, 100.0, 1000.0, 3000.0, 10000.0)
RESCORE_WEIGHT = 2.0
# The source as the model reads it: its first train.max_source_len words (`nmt::data::source_ids`).
CONFIG = os.environ.get("NMT_CONFIG", os.path.join(os.path.dirname(__file__), "..", "..", "models", "nmt", "config.json"))
MAX_SOURCE_LEN = json.load(open(CONFIG))["train"]["max_source_len"] if os.path.exists(CONFIG) else 50
DENSE = 6


def load(path):
    rows = []
    for rec in json.load(open(path)):
        refs = rec["references"]
        others = [r for i, r in enumerate(refs) if i != rec["instr_idx"]]
        hyps = rec["hypotheses"]
        if not hyps or not others or any(h["log_prob"] is None or h["rescore"] is None for h in hyps):
            sys.exit(f"{path}: every record needs its beam's hypotheses with both log-probabilities "
                     "(eval-nmt --nbest with a model that names decode.rescore)")
        rows.append({
            "hyps": [h["words"] for h in hyps],
            "lp": [h["log_prob"] for h in hyps],
            "rs": [h["rescore"] for h in hyps],
            "source": rec["source"].split(" ")[:MAX_SOURCE_LEN],
            "refs": refs,
            "others": others,
        })
    return rows


def grams(words):
    return set(words) | {f"{a} {b}" for a, b in zip(words, words[1:])}


def dense(words, source, lp, rs):
    """`rerank::features`."""
    n = len(words)
    seen = set(source)
    return [lp / (n + 1), rs / (n + 1), n / 30, n / max(len(source), 1) / 5,
            sum(w in seen for w in words) / max(n, 1), (n / 30) ** 2]


def matrices(rows, vocab):
    """Per beam: the features on the beam's own support (the dense ones, then the words and pairs
    any of its hypotheses contains), their columns in the full matrix, and both targets."""
    for r in rows:
        sets = [[vocab[g] for g in grams(h) if g in vocab] for h in r["hyps"]]
        support = sorted({j for s in sets for j in s})
        where = {j: k for k, j in enumerate(support)}
        x = np.zeros((len(r["hyps"]), DENSE + len(support)))
        for i, h in enumerate(r["hyps"]):
            x[i, :DENSE] = dense(h, r["source"], r["lp"][i], r["rs"][i])
            for j in sets[i]:
                x[i, DENSE + where[j]] = 1.0
        r["x"] = x
        r["columns"] = np.concatenate([np.arange(DENSE), DENSE + np.array(support, dtype=int)])
        r["others_bleu"] = np.array([nr.sentence_bleu4(h, r["others"]) for h in r["hyps"]])
        r["all_bleu"] = np.array([nr.sentence_bleu4(h, r["refs"]) for h in r["hyps"]])


def normal_equations(rows, dim):
    """Per target, the centred X'X and X'y summed over the beams (X'X shared), each beam's block
    added on its support."""
    a = np.zeros((dim, dim))
    b = {"others": np.zeros(dim), "all": np.zeros(dim)}
    for r in rows:
        x = r["x"] - r["x"].mean(0)
        cols = r["columns"]
        a[np.ix_(cols, cols)] += x.T @ x
        for key in b:
            y = r[f"{key}_bleu"]
            b[key][cols] += x.T @ (y - y.mean())
    return a, b


def fit(a, b, alpha, lam):
    reg = np.full(a.shape[0], lam)
    reg[:DENSE] = lam / 100
    return np.linalg.solve(a + np.diag(reg), alpha * b["others"] + (1 - alpha) * b["all"])


def by_weights(w):
    # The last of equals, as Rust's `max_by` takes it.
    def choose(r):
        scores = r["x"] @ w[r["columns"]]
        return max(reversed(range(len(scores))), key=lambda i: float(scores[i]))
    return choose


def weighted_sum(r):
    score = [(lp + RESCORE_WEIGHT * rs) / (len(h) + 1) for h, lp, rs in zip(r["hyps"], r["lp"], r["rs"])]
    return max(reversed(range(len(score))), key=lambda i: score[i])


def main():
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    train, seen, unseen = (load(p) for p in sys.argv[1:4])
    counts = collections.Counter(g for r in train for h in r["hyps"] for g in grams(h))
    vocab = {g: j for j, (g, c) in enumerate(sorted(counts.items(), key=lambda gc: (-gc[1], gc[0])))
             if c >= MIN_COUNT}
    for rows in (train, seen, unseen):
        matrices(rows, vocab)
    a, b = normal_equations(train, DENSE + len(vocab))
    print(f"{len(train)} training beams, {len(vocab)} words and pairs in at least {MIN_COUNT} hypotheses")
    base = nr.score(seen, weighted_sum)
    fmt = lambda s: f"{s[0]:.4f} / {s[1]:.4f} | {s[2]:.4f} / {s[3]:.4f}"  # noqa: E731
    print("| choice | val_seen BLEU-1 / BLEU-4 | leave-own-out | val_unseen BLEU-1 / BLEU-4 | leave-own-out |")
    print("|---|---|---|---|---|")
    print(f"| weighted sum (rescore weight {RESCORE_WEIGHT:g}) | {fmt(base)} | {fmt(nr.score(unseen, weighted_sum))} |")
    best = None
    for alpha in ALPHAS:
        for lam in LAMBDAS:
            w = fit(a, b, alpha, lam)
            s = nr.score(seen, by_weights(w))
            print(f"| alpha {alpha:g}, lambda {lam:g} | {fmt(s)} | {fmt(nr.score(unseen, by_weights(w)))} |",
                  flush=True)
            if s[1] >= base[1] - 0.01 and (best is None or s[3] > best[0][3]):
                best = (s, alpha, lam, w)
    if best is None:
        sys.exit("no grid point keeps val_seen BLEU-4 within 0.01 of the weighted sum's")
    _, alpha, lam, w = best
    print(f"chosen on val_seen: alpha {alpha:g}, lambda {lam:g}")
    names = sorted(vocab, key=vocab.get)
    out = {"dense": [float(v) for v in w[:DENSE]],
           "ngrams": {g: float(w[DENSE + vocab[g]]) for g in names}}
    tmp = sys.argv[4] + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=0, sort_keys=True, allow_nan=False)
    os.replace(tmp, sys.argv[4])
    print(f"reranker -> {sys.argv[4]}")


if __name__ == "__main__":
    main()

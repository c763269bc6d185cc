#!/usr/bin/env python3
"""Fits the shipped instruction model's learned reranker (`decode.reranker`, issue 28).

Reads what `eval-nmt --nbest` chose among: per instruction, the finished hypotheses of the
ensemble's beam and, with `decode.rescore_beam`, of the reranking model's own beam, each with its
total log-probability under the ensemble and under the reranking model and which beams found it.
The reranker is a linear score over each hypothesis's features, as `src/nmt/rerank.rs` computes
them: ten dense ones (both log-probabilities over the length with `<EOS>`, the length over 30, the
length over the source's over 5, the share of words copied from the source, the squared length
over 30, whether each beam found it, its mean sentence BLEU against each beam's other
hypotheses) and, for each word and word pair that at least MIN_COUNT training hypotheses contain,
whether the hypothesis contains it. It is fitted in two stages, each by ridge regression within
each instruction's pool of hypotheses (features and targets centred per pool) of a mixture of two
sentence BLEU-4s (add-one smoothing): against the path's other instructions (weight alpha) and
against all of them (1 - alpha).

1. The words' weights, on the ensemble's beams of R2R training instructions (beams without the
   reranking model's own: that model was trained on those instructions' other annotators, so its
   hypotheses there would be too good), with the six features that need no second beam, at alpha
   0.85 and lambda 100 (chosen on val_seen by the fourteenth session,
   results/nmt/reranker_2026-12-25.md; the dense weights regularised a hundred times less).
2. The ten dense weights and one scale of the words' summed weights, on val_seen's pools of both
   beams (1,021 instructions), and a length bonus beta added to the length's weight (corpus BLEU's
   brevity penalty falls on the whole split, where sentence BLEU sees one sentence at a time).
   Each weight is regularised by lambda times its feature's within-pool variance.
   alpha, lambda and beta are chosen by five-fold cross-validation on val_seen: the grid point
   whose smallest relative margin over the issue's goals (BLEU-1 0.86, BLEU-4 0.55, leave-own-out
   0.62 / 0.20) is largest. The chosen point is then fitted on all of val_seen.

With `decode.faithful` in NMT_CONFIG (or FAITHFUL=1; FAITHFUL=0 turns it off), stage 2 fits and
chooses among each pool's hypotheses as the decoding chooses: among those that name no object
class the source does not name (`names_only` in the dumps), where any does (stage 1 fits on the
training beams whole). STAGE1_FROM=reranker.json takes the words' weights from an earlier fit's
file (its `ngrams`: stage 1's times stage 2's scale, which stage 2 fits again, so the scale does not
matter) in place of stage 1, which then reads no training beams (pass - for train.json).

The table prints every grid point's cross-validated val_seen scores and, for the record, the
val_unseen scores of its weights fitted on all of val_seen; val_unseen decides nothing. The source
is cut to the model's `train.max_source_len` words, read from NMT_CONFIG (models/nmt/config.json
by default), as the model reads it.

    wayfinder eval-nmt --r2r R2R --split train --limit 12000 --rescore-beam 0 --no-reranker --nbest train.json
    wayfinder eval-nmt --r2r R2R --split val_seen --no-reranker --nbest seen.json
    wayfinder eval-nmt --r2r R2R --split val_unseen --no-reranker --nbest unseen.json
    scripts/train/train_nmt_reranker.py train.json seen.json unseen.json models/nmt/reranker.json
"""
import collections
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "reference"))
import nbest_rerank as nr  # noqa: E402

MIN_COUNT = 30
STAGE1_ALPHA, STAGE1_LAMBDA = 0.85, 100.0
ALPHAS = (0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9)
LAMBDAS = (1.0, 10.0, 100.0)
BETAS = (0.0, 0.02, 0.04, 0.06, 0.08)
FOLDS = 5
GOALS = (0.86, 0.55, 0.62, 0.20)
# The source as the model reads it: its first train.max_source_len words (`nmt::data::source_ids`).
CONFIG = os.environ.get("NMT_CONFIG", os.path.join(os.path.dirname(__file__), "..", "..", "models", "nmt", "config.json"))
MAX_SOURCE_LEN = json.load(open(CONFIG))["train"]["max_source_len"] if os.path.exists(CONFIG) else 50
FAITHFUL = json.load(open(CONFIG))["decode"].get("faithful", False) if os.path.exists(CONFIG) else False
FAITHFUL = {"0": False, "1": True}.get(os.environ.get("FAITHFUL", ""), FAITHFUL)
DENSE1 = 6
DENSE = 10


def load(path, ensemble_only=False):
    rows = []
    for rec in json.load(open(path)):
        refs = rec["references"]
        others = [r for i, r in enumerate(refs) if i != rec["instr_idx"]]
        hyps = rec["hypotheses"]
        if not hyps or not others or any(h["log_prob"] is None or h["rescore"] is None for h in hyps):
            sys.exit(f"{path}: every record needs its hypotheses with both log-probabilities "
                     "(eval-nmt --nbest with a model that names decode.rescore)")
        # Dumps older than decode.rescore_beam hold the ensemble's beam alone.
        hyps = [dict(h, in_beam=h.get("in_beam", True), in_rescore_beam=h.get("in_rescore_beam", False))
                for h in hyps]
        if ensemble_only:
            hyps = [h for h in hyps if h["in_beam"]]
        if FAITHFUL and not ensemble_only and any("names_only" not in h for h in hyps):
            sys.exit(f"{path}: FAITHFUL needs each hypothesis's names_only (an eval-nmt --nbest of this "
                     "release); FAITHFUL=0 fits without it")
        rows.append({
            "hyps": [h["words"] for h in hyps],
            "lp": [h["log_prob"] for h in hyps],
            "rs": [h["rescore"] for h in hyps],
            "in_beam": [h["in_beam"] for h in hyps],
            "in_rescore_beam": [h["in_rescore_beam"] for h in hyps],
            "names_only": [h.get("names_only") for h in hyps],
            "keywords": [h.get("keywords") for h in hyps],
            "source": rec["source"].split(" ")[:MAX_SOURCE_LEN],
            "refs": refs,
            "others": others,
        })
    return rows


def grams(words):
    return set(words) | {f"{a} {b}" for a, b in zip(words, words[1:])}


def sentence_bleu(hyp, ref):
    """`nmt::bleu::sentence_bleu`: BLEU-4 against one reference, one added to the matches and
    count of every order above 1, the brevity penalty against the reference's length."""
    if not hyp:
        return 0.0
    log_sum = 0.0
    for n in range(1, 5):
        counts = nr.ngrams(hyp, n)
        refs = nr.ngrams(ref, n)
        matches = sum(min(c, refs[g]) for g, c in counts.items())
        total = sum(counts.values())
        add = 1 if n > 1 else 0
        if matches + add == 0:
            return 0.0
        log_sum += 0.25 * math.log((matches + add) / (total + add))
    bp = 1.0 if len(hyp) > len(ref) else math.exp(1 - len(ref) / len(hyp))
    return bp * math.exp(log_sum)


def dense(r, agreements=True):
    """`rerank::features` of each hypothesis of a pool (the first six alone without
    `agreements`)."""
    seen = set(r["source"])
    out = []
    for i, words in enumerate(r["hyps"]):
        n = len(words)

        def agreement(found):
            others = [sentence_bleu(words, r["hyps"][j]) for j in range(len(r["hyps"])) if j != i and found[j]]
            return sum(others) / len(others) if others else 0.0

        f = [r["lp"][i] / (n + 1), r["rs"][i] / (n + 1), n / 30, n / max(len(r["source"]), 1) / 5,
             sum(w in seen for w in words) / max(n, 1), (n / 30) ** 2]
        if agreements:
            f += [float(r["in_beam"][i]), float(r["in_rescore_beam"][i]),
                  agreement(r["in_beam"]), agreement(r["in_rescore_beam"])]
        out.append(f)
    return out


def targets(rows):
    for r in rows:
        r["others_bleu"] = np.array([nr.sentence_bleu4(h, r["others"]) for h in r["hyps"]])
        r["all_bleu"] = np.array([nr.sentence_bleu4(h, r["refs"]) for h in r["hyps"]])
        r["stats_all"] = [nr.bleu_stats(h, r["refs"]) for h in r["hyps"]]
        r["stats_others"] = [nr.bleu_stats(h, r["others"]) for h in r["hyps"]]


def stage1(train, vocab):
    """The words' weights (and six dense ones, which stage 2 replaces)."""
    dim = DENSE1 + len(vocab)
    a = np.zeros((dim, dim))
    b = np.zeros(dim)
    for r in train:
        sets = [[vocab[g] for g in grams(h) if g in vocab] for h in r["hyps"]]
        support = sorted({j for s in sets for j in s})
        where = {j: k for k, j in enumerate(support)}
        x = np.zeros((len(r["hyps"]), DENSE1 + len(support)))
        x[:, :DENSE1] = np.array(dense(r, agreements=False))
        for i, s in enumerate(sets):
            for j in s:
                x[i, DENSE1 + where[j]] = 1.0
        cols = np.concatenate([np.arange(DENSE1), DENSE1 + np.array(support, dtype=int)])
        x = x - x.mean(0)
        y = STAGE1_ALPHA * r["others_bleu"] + (1 - STAGE1_ALPHA) * r["all_bleu"]
        a[np.ix_(cols, cols)] += x.T @ x
        b[cols] += x.T @ (y - y.mean())
    reg = np.full(dim, STAGE1_LAMBDA)
    reg[:DENSE1] = STAGE1_LAMBDA / 100
    return np.linalg.solve(a + np.diag(reg), b)[DENSE1:]


def stage2_features(rows, vocab, words):
    """Per pool: the ten dense features and the words' summed stage-1 weights."""
    for r in rows:
        sparse = [sum(words[vocab[g]] for g in grams(h) if g in vocab) for h in r["hyps"]]
        r["x"] = np.hstack([np.array(dense(r)), np.array(sparse)[:, None]])


def among(r):
    """The indices of the hypotheses the decoding chooses among."""
    allowed = [i for i, a in enumerate(r["names_only"]) if a]
    return allowed if FAITHFUL and allowed else list(range(len(r["hyps"])))


def fit2(rows, alpha, lam):
    d = DENSE + 1
    a = np.zeros((d, d))
    b = np.zeros(d)
    for r in rows:
        k = among(r)
        x = r["x"][k] - r["x"][k].mean(0)
        y = alpha * r["others_bleu"][k] + (1 - alpha) * r["all_bleu"][k]
        a += x.T @ x
        b += x.T @ (y - y.mean())
    return np.linalg.solve(a + lam * np.diag(np.diag(a)) / len(rows) + 1e-9 * np.eye(d), b)


def choose(rows, w, beta):
    # The last of equals, as Rust's `max_by` takes it.
    out = []
    for r in rows:
        s = r["x"] @ w + beta * r["x"][:, 2]
        out.append(max(reversed(among(r)), key=lambda i: float(s[i])))
    return out


def score(rows, chosen):
    b1, b4 = nr.corpus_bleu([r["stats_all"][c] for r, c in zip(rows, chosen)])
    l1, l4 = nr.corpus_bleu([r["stats_others"][c] for r, c in zip(rows, chosen)])
    return b1, b4, l1, l4


def margin(s):
    return min((x - g) / g for x, g in zip(s, GOALS))


def cross_validated(rows, alpha, lam):
    """Per beta, the scores of each fold's choices by weights fitted on the other folds."""
    chosen = {beta: [None] * len(rows) for beta in BETAS}
    for f in range(FOLDS):
        test = [i for i in range(len(rows)) if i % FOLDS == f]
        w = fit2([r for i, r in enumerate(rows) if i % FOLDS != f], alpha, lam)
        for beta in BETAS:
            for i, c in zip(test, choose([rows[i] for i in test], w, beta)):
                chosen[beta][i] = c
    return {beta: score(rows, c) for beta, c in chosen.items()}


def main():
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    stage1_from = os.environ.get("STAGE1_FROM")
    train = [] if stage1_from else load(sys.argv[1], ensemble_only=True)
    seen, unseen = load(sys.argv[2]), load(sys.argv[3])
    if not any(any(r["in_rescore_beam"]) for r in seen):
        sys.exit(f"{sys.argv[2]}: no hypothesis of the reranking model's own beam "
                 "(eval-nmt with decode.rescore_beam)")
    for rows in (train, seen, unseen):
        targets(rows)
    if stage1_from:
        earlier = json.load(open(stage1_from))["ngrams"]
        vocab = {g: j for j, g in enumerate(sorted(earlier))}
        words = np.array([earlier[g] for g in sorted(earlier)])
        print(f"stage 1: the {len(vocab)} words and pairs of {stage1_from}", flush=True)
    else:
        counts = collections.Counter(g for r in train for h in r["hyps"] for g in grams(h))
        vocab = {g: j for j, (g, c) in enumerate(sorted(counts.items(), key=lambda gc: (-gc[1], gc[0])))
                 if c >= MIN_COUNT}
        words = stage1(train, vocab)
        print(f"stage 1: {len(train)} training beams, {len(vocab)} words and pairs in at least {MIN_COUNT} hypotheses",
              flush=True)
    for rows in (seen, unseen):
        stage2_features(rows, vocab, words)
    pool = np.mean([len(r["hyps"]) for r in seen])
    print(f"stage 2: {len(seen)} val_seen pools of {pool:.1f} hypotheses on average"
          + (", chosen among those naming only the source's objects" if FAITHFUL else ""))
    fmt = lambda s: f"{s[0]:.4f} / {s[1]:.4f} | {s[2]:.4f} / {s[3]:.4f}"  # noqa: E731
    print("| alpha, lambda, beta | val_seen (5-fold) BLEU-1 / BLEU-4 | leave-own-out | smallest margin "
          "| val_unseen BLEU-1 / BLEU-4 | leave-own-out |")
    print("|---|---|---|---|---|---|")
    best = None
    for alpha in ALPHAS:
        for lam in LAMBDAS:
            cv = cross_validated(seen, alpha, lam)
            w = fit2(seen, alpha, lam)
            for beta in BETAS:
                s = cv[beta]
                u = score(unseen, choose(unseen, w, beta))
                print(f"| {alpha:g}, {lam:g}, {beta:g} | {fmt(s)} | {margin(s):+.4f} | {fmt(u)} |", flush=True)
                if best is None or margin(s) > margin(best[0]):
                    best = (s, alpha, lam, beta, w)
    s, alpha, lam, beta, w = best
    print(f"chosen on val_seen: alpha {alpha:g}, lambda {lam:g}, beta {beta:g} (smallest margin {margin(s):+.4f})")
    out_dense = [float(v) for v in w[:DENSE]]
    out_dense[2] += beta
    names = sorted(vocab, key=vocab.get)
    out = {"dense": out_dense, "ngrams": {g: float(w[DENSE] * words[vocab[g]]) for g in names}}
    tmp = sys.argv[4] + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=0, sort_keys=True, allow_nan=False)
    os.replace(tmp, sys.argv[4])
    print(f"reranker -> {sys.argv[4]}")


if __name__ == "__main__":
    main()

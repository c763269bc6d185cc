#!/usr/bin/env python3
"""How far choosing among the beam's hypotheses can move `eval-nmt`'s BLEU (issue 28).

Reads what the shipped decoding chose among (`eval-nmt --nbest`: per instruction the ensemble's
finished hypotheses, each with its total log-probability under the ensemble and under the
reranking model) for val_seen and val_unseen, and scores other ways of choosing on both, by
corpus BLEU as `eval-nmt` computes it (nltk's, default smoothing; the first row reproduces
`eval-nmt`'s own line):

- the decoding's own choice, and the reranking model's weight varied (each model's log-probability
  over the hypothesis's length with `<EOS>`: a `decode.length_alpha` of 1, the shipped one);
- a bonus for common phrasing: the mean log(1 + count) in R2R's training instructions of the
  hypothesis's 3-grams, with a weight chosen on val_seen (the highest leave-own-out BLEU-4 whose
  BLEU-4 against all references stays within 0.01 of the decoding's own);
- oracles, which read the references: the hypothesis of the highest sentence BLEU-4 (add-one
  smoothing) against the other annotators' instructions, and against all of them.

    target/release/wayfinder eval-nmt --r2r ../shared/data/r2r --split val_seen --nbest nbest_seen.json
    target/release/wayfinder eval-nmt --r2r ../shared/data/r2r --split val_unseen --nbest nbest_unseen.json
    python3 scripts/reference/nbest_rerank.py nbest_seen.json nbest_unseen.json ../shared/data/r2r/R2R_train.json
"""
import collections
import json
import math
import re
import string
import sys


def tokenize(sentence):
    """R2R's `Tokenizer.split_sentence` (as `nmt::r2r::tokenize`)."""
    tokens = []
    for piece in re.findall(r"\w+|\W+", sentence.strip()):
        p = piece.strip().lower()
        if not p:
            continue
        if all(c in string.punctuation for c in p) and set(p) != {"."}:
            tokens.extend(p)
        else:
            tokens.append(p)
    return tokens


def ngrams(tokens, n):
    return collections.Counter(tuple(tokens[i:i + n]) for i in range(len(tokens) - n + 1))


def bleu_stats(hyp, refs):
    """Clipped n-gram matches and counts (n = 1..4), the hypothesis's length and the closest
    reference length (the shorter on ties), as nltk's corpus_bleu sums them."""
    stats = []
    for n in range(1, 5):
        counts = ngrams(hyp, n)
        most = collections.Counter()
        for r in refs:
            for g, c in ngrams(r, n).items():
                most[g] = max(most[g], c)
        stats.append((sum(min(c, most[g]) for g, c in counts.items()), max(sum(counts.values()), 1)))
    closest = min((len(r) for r in refs), key=lambda l: (abs(l - len(hyp)), l), default=0)
    return stats, len(hyp), closest


def corpus_bleu(all_stats):
    """BLEU-1 and BLEU-4 of summed statistics (a zero precision counts as log of the smallest
    double, as nltk's does)."""
    matches, counts, hyp_len, ref_len = [0] * 4, [0] * 4, 0, 0
    for stats, h, r in all_stats:
        for n in range(4):
            matches[n] += stats[n][0]
            counts[n] += stats[n][1]
        hyp_len += h
        ref_len += r
    if matches[0] == 0:
        return 0.0, 0.0
    bp = 1.0 if hyp_len > ref_len else math.exp(1 - ref_len / hyp_len)
    logs = [math.log(m / c) if m else math.log(sys.float_info.min) for m, c in zip(matches, counts)]
    return bp * matches[0] / counts[0], bp * math.exp(sum(logs) / 4)


def sentence_bleu4(hyp, refs):
    """Sentence BLEU-4 with one added to every order's matches and counts (the oracles' ranking;
    `eval-nmt --mbr` smooths only orders above 1)."""
    stats, h, r = bleu_stats(hyp, refs)
    bp = 1.0 if h > r else math.exp(1 - r / max(h, 1))
    return bp * math.exp(sum(math.log((m + 1) / (c + 1)) for m, c in stats) / 4)


def load(path):
    rows = []
    for rec in json.load(open(path)):
        refs = rec["references"]
        rows.append({
            "hyps": [h["words"] for h in rec["hypotheses"]],
            "lp": [h["log_prob"] for h in rec["hypotheses"]],
            "rescore": [h["rescore"] for h in rec["hypotheses"]],
            "chosen": rec["chosen"],
            "refs": refs,
            "others": [r for i, r in enumerate(refs) if i != rec["instr_idx"]],
        })
    return rows


def score(rows, choose):
    picked = [r["hyps"][choose(r)] for r in rows]
    b1, b4 = corpus_bleu([bleu_stats(h, r["refs"]) for h, r in zip(picked, rows)])
    l1, l4 = corpus_bleu([bleu_stats(h, r["others"]) for h, r in zip(picked, rows)])
    return b1, b4, l1, l4


def by(key):
    """The index of the highest key, the last of equals (as Rust's `max_by` takes it)."""
    return lambda r: max(reversed(range(len(r["hyps"]))), key=lambda i: key(r, i))


def main():
    seen, unseen = load(sys.argv[1]), load(sys.argv[2])
    trigrams = collections.Counter()
    for e in json.load(open(sys.argv[3])):
        for text in e["instructions"]:
            trigrams.update(ngrams(tokenize(text), 3))
    for rows in (seen, unseen):
        for r in rows:
            r["common"] = []
            for h in r["hyps"]:
                g = [tuple(h[i:i + 3]) for i in range(len(h) - 2)]
                r["common"].append(sum(math.log(1 + trigrams[x]) for x in g) / max(len(g), 1))
    if any(x is None for r in seen + unseen for x in r["rescore"] + r["lp"]):
        sys.exit("every hypothesis needs both log-probabilities: a beam decoding with decode.rescore, "
                 "without --mbr, where every beam finished a hypothesis")

    def mean(r, i, key):
        return r[key][i] / (len(r["hyps"][i]) + 1)

    def rule(w, m):
        return by(lambda r, i: mean(r, i, "lp") + w * mean(r, i, "rescore") + m * r["common"][i])

    rows_out = [("the decoding's own choice (eval-nmt)", lambda r: r["chosen"])]
    for w in (0, 1, 2, 4, 1e6):
        rows_out.append((f"reranking weight {w:g}", rule(w, 0.0)))
    own = score(seen, lambda r: r["chosen"])
    grid = [(w, m) for w in (0, 1, 2, 4) for m in (0.1, 0.3, 0.5, 1.0)]
    kept = [(score(seen, rule(w, m)), w, m) for w, m in grid]
    kept = [k for k in kept if k[0][1] >= own[1] - 0.01]
    (_, w, m) = max(kept, key=lambda k: k[0][3])
    rows_out.append((f"common 3-grams: weight {w:g}, bonus {m:g} (chosen on val_seen)", rule(w, m)))
    rows_out.append(("oracle: best sentence BLEU-4 against the others",
                     by(lambda r, i: sentence_bleu4(r["hyps"][i], r["others"]))))
    rows_out.append(("oracle: best sentence BLEU-4 against all",
                     by(lambda r, i: sentence_bleu4(r["hyps"][i], r["refs"]))))
    print("| choice | val_seen BLEU-1 / BLEU-4 | leave-own-out | val_unseen BLEU-1 / BLEU-4 | leave-own-out |")
    print("|---|---|---|---|---|")
    for name, choose in rows_out:
        s, u = score(seen, choose), score(unseen, choose)
        print(f"| {name} | {s[0]:.4f} / {s[1]:.4f} | {s[2]:.4f} / {s[3]:.4f} | "
              f"{u[0]:.4f} / {u[1]:.4f} | {u[2]:.4f} / {u[3]:.4f} |")


if __name__ == "__main__":
    main()

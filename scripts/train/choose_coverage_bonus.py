#!/usr/bin/env python3
"""Chooses the shipped instruction model's `decode.coverage_bonus` on val_seen (issue 28).

The bonus is added to the learned reranker's score of a hypothesis for each object class of the
source it names, so that the choice names more of the guide's keywords. Reads `eval-nmt --nbest`
dumps of val_seen and val_unseen (`decode.rescore_beam`, with `names_only` and `keywords`) and the fitted
reranker, scores every bonus of GRID with the reranker's choice (among the hypotheses that name no
class the source does not name, as `decode.faithful` chooses), and prints a table of both splits:
val_seen decides, by the largest smallest relative margin over the goals, as
train_nmt_reranker.py chooses; val_unseen is printed for the record. The last line is the chosen
bonus alone.

Each hypothesis's count of the source's classes it names is the dump's `keywords`, as the
decoding counts them (`nmt::translate::named_against`); a dump without it is an error.

    scripts/train/choose_coverage_bonus.py seen.json unseen.json models/nmt/reranker.json
"""
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
import train_nmt_reranker as t  # noqa: E402

GRID = (0.0, 0.005, 0.01, 0.02, 0.04, 0.08)


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    t.FAITHFUL = True
    rr = json.load(open(sys.argv[3]))
    grams = sorted(rr["ngrams"])
    vocab = {g: j for j, g in enumerate(grams)}
    words = np.array([rr["ngrams"][g] for g in grams])
    w = np.array(rr["dense"] + [1.0])
    splits = []
    for path in sys.argv[1:3]:
        rows = t.load(path)
        t.targets(rows)
        t.stage2_features(rows, vocab, words)
        for r in rows:
            if any(k is None for k in r["keywords"]):
                sys.exit(f"{path}: every hypothesis needs its keywords (an eval-nmt --nbest of this "
                         "release)")
            r["covered"] = np.array(r["keywords"], dtype=float)
            r["score"] = r["x"] @ w
        splits.append(rows)

    def chosen(rows, bonus):
        out = []
        for r in rows:
            s = r["score"] + bonus * r["covered"]
            out.append(max(reversed(t.among(r)), key=lambda i: float(s[i])))
        return out

    fmt = lambda s: f"{s[0]:.4f} / {s[1]:.4f} | {s[2]:.4f} / {s[3]:.4f}"  # noqa: E731
    print("| bonus | val_seen BLEU-1 / BLEU-4 | leave-own-out | smallest margin | val_unseen BLEU-1 / BLEU-4 | leave-own-out |")
    print("|---|---|---|---|---|---|")
    best = None
    for bonus in GRID:
        s, u = (t.score(rows, chosen(rows, bonus)) for rows in splits)
        print(f"| {bonus:g} | {fmt(s)} | {t.margin(s):+.4f} | {fmt(u)} |", flush=True)
        if best is None or t.margin(s) > best[0]:
            best = (t.margin(s), bonus)
    print(f"chosen on val_seen: {best[1]:g} (smallest margin {best[0]:+.4f})")
    print(f"{best[1]:g}")


if __name__ == "__main__":
    main()

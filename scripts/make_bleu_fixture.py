#!/usr/bin/env python3
"""Reference corpus BLEU from nltk for tests/fixtures/bleu_reference.json.

    pip install nltk
    python3 scripts/make_bleu_fixture.py > tests/fixtures/bleu_reference.json

Cases are small corpora of tokenised hypotheses, each with several references (as R2R paths have
three instructions), scored with nltk.translate.bleu_score.corpus_bleu (default smoothing) for
BLEU-1 (weights (1,)) and BLEU-4 (weights (0.25,) * 4).
"""
import json
import random
import warnings

from nltk.translate.bleu_score import corpus_bleu

warnings.filterwarnings("ignore")
words = "walk turn left right go past the table chair door stop at bedroom kitchen stairs down up into and".split()
rng = random.Random(5)


def sentence(lo, hi):
    return [rng.choice(words) for _ in range(rng.randint(lo, hi))]


cases = []
for k in range(6):
    hyps, refs = [], []
    for _ in range(rng.randint(1, 8)):
        base = sentence(3, 14)
        hyps.append(base if k % 2 else sentence(2, 12))
        refs.append([base[: rng.randint(1, len(base))] + sentence(0, 4) for _ in range(3)])
    cases.append({
        "hypotheses": hyps,
        "references": refs,
        "bleu1": corpus_bleu(refs, hyps, weights=(1.0,)),
        "bleu4": corpus_bleu(refs, hyps, weights=(0.25, 0.25, 0.25, 0.25)),
    })
print(json.dumps(cases))

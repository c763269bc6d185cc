#!/usr/bin/env python3
"""How people score under `eval-nmt`'s leave-own-out BLEU: every R2R instruction of a split taken as
the hypothesis against its path's other instructions, corpus BLEU-1 and BLEU-4 as nltk computes
them (what `eval-nmt` reports, tested equal), with R2R's tokeniser (as `nmt::r2r::tokenize`).

    pip install nltk
    python3 scripts/reference/r2r_human_bleu.py ../shared/data/r2r/R2R_val_unseen.json
"""
import json
import re
import sys
import warnings

from nltk.translate.bleu_score import corpus_bleu

warnings.filterwarnings("ignore")


def tokenize(sentence):
    """R2R's `Tokenizer.split_sentence`: runs of word and non-word characters, stripped and
    lower-cased, a punctuation-only piece split into characters unless it is only dots."""
    tokens = []
    for piece in re.findall(r"\w+|\W+", sentence.strip()):
        p = piece.strip().lower()
        if not p:
            continue
        if all(not c.isalnum() and c != "_" for c in p) and set(p) != {"."}:
            tokens.extend(p)
        else:
            tokens.append(p)
    return tokens


def main():
    entries = json.load(open(sys.argv[1]))
    hyps, refs = [], []
    for e in entries:
        texts = [tokenize(s) for s in e["instructions"]]
        for i, own in enumerate(texts):
            others = texts[:i] + texts[i + 1 :]
            if others:
                hyps.append(own)
                refs.append(others)
    b1 = corpus_bleu(refs, hyps, weights=(1,))
    b4 = corpus_bleu(refs, hyps)
    print(f"{sys.argv[1]}: {len(hyps)} instructions against their paths' other instructions: "
          f"BLEU-1 {b1:.4f}, BLEU-4 {b4:.4f}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""An R2R excerpt with reference tokens for tests/fixtures/r2r_excerpt.json.

    python3 scripts/make_r2r_fixture.py ../shared/data/r2r > tests/fixtures/r2r_excerpt.json

The excerpt is the first 3 entries of R2R_val_seen.json (Anderson et al. 2018, Matterport3D terms
of use) and the first entry of R2R_test.json; the tokens come from R2R's own Tokenizer
(Matterport3DSimulator tasks/R2R/utils.py, re-typed below), and `train_vocab_size` is the size of
R2R's vocabulary of the train split (words seen at least 5 times plus 3 specials).
"""
import collections
import json
import os
import re
import string
import sys

SPLIT = re.compile(r"(\W+)")


def split_sentence(sentence):
    toks = []
    for word in [s.strip().lower() for s in SPLIT.split(sentence.strip()) if len(s.strip()) > 0]:
        if all(c in string.punctuation for c in word) and not all(c in "." for c in word):
            toks += list(word)
        else:
            toks.append(word)
    return toks


root = sys.argv[1]
val = json.load(open(os.path.join(root, "R2R_val_seen.json")))[:3]
test = json.load(open(os.path.join(root, "R2R_test.json")))[:1]
train = json.load(open(os.path.join(root, "R2R_train.json")))
count = collections.Counter()
for e in train:
    for ins in e["instructions"]:
        count.update(split_sentence(ins))
vocab = 3 + sum(1 for _, n in count.items() if n >= 5)
print(json.dumps({
    "entries": val + test,
    "tokens": [[split_sentence(i) for i in e["instructions"]] for e in val + test],
    "train_vocab_size": vocab,
}))

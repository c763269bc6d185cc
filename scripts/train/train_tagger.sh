#!/usr/bin/env bash
# Trains the shipped part-of-speech tagger models/tagger.json on UD English EWT (about 3 s) and prints
# its accuracy on EWT dev and test.
#   scripts/train/train_tagger.sh [EWT_DIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo run --release --quiet -- train-tagger --ewt "${1:-../shared/data/ud-ewt}" --out models/tagger.json --iterations 8 --seed 0

#!/usr/bin/env bash
# Trains the shipped instruction model (configs/nmt_attention.json: bidirectional GRU encoder, Luong
# attention, dropout 0.3, label smoothing 0.1; 12 epochs, about 60-70 minutes on 2 cores) on R2R
# train, selects the epoch of the best val_seen BLEU-4, and copies it to models/nmt/.
#   scripts/train_nmt.sh [R2R_DIR] [RUN_DIR]
# A killed run continues where its last epoch ended: run the script again.
set -euo pipefail
cd "$(dirname "$0")/.."
r2r="${1:-../shared/data/r2r}"
run="${2:-runs/nmt_attention}"
bin="${BIN:-target/debug/wayfinder}"
[ -x "$bin" ] || cargo build --quiet
resume=()
[ -d "$run" ] && ls "$run"/checkpoint-* >/dev/null 2>&1 && resume=(--resume)
"$bin" train-nmt --config configs/nmt_attention.json --r2r "$r2r" --out "$run" "${resume[@]}"
mkdir -p models/nmt
cp "$run/config.json" "$run/vocab.json" "$run/model.safetensors" "$run/metrics.csv" "$run/curves.png" models/nmt/
"$bin" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen --beam 1
"$bin" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen

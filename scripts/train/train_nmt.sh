#!/usr/bin/env bash
# Trains the shipped instruction model (configs/nmt_attention.json: bidirectional GRU encoder, Luong
# attention, dropout 0.3, label smoothing 0.1; 3 epochs; a 12-epoch run we measured peaked at epoch 9
# on val_seen BLEU-4, 0.549 against 0.541 at epoch 6) on R2R train, selects the epoch of the best
# val_seen BLEU-4, copies it to models/nmt/ and scores it on val_unseen, greedy and with the beam.
#   scripts/train/train_nmt.sh [R2R_DIR] [RUN_DIR]
# A killed run continues where its last epoch ended: run the script again.
set -euo pipefail
cd "$(dirname "$0")/../.."
r2r="${1:-../shared/data/r2r}"
run="${2:-runs/nmt_attention}"
bin="${BIN:-target/release/wayfinder}"
# THREADS=1 leaves the other core to a second training run.
threads=(); [ -n "${THREADS:-}" ] && threads=(--threads "$THREADS")
[ -x "$bin" ] || cargo build --release --quiet
resume=()
[ -d "$run" ] && ls "$run"/checkpoint-* >/dev/null 2>&1 && resume=(--resume)
"$bin" "${threads[@]}" train-nmt --config configs/nmt_attention.json --r2r "$r2r" --out "$run" "${resume[@]}"
mkdir -p models/nmt
cp "$run/config.json" "$run/vocab.json" "$run/model.safetensors" "$run/metrics.csv" "$run/curves.png" models/nmt/
"$bin" "${threads[@]}" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen --beam 1
"$bin" "${threads[@]}" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen

#!/usr/bin/env bash
# Trains the shipped instruction model: configs/nmt_attention_cosine.json (bidirectional GRU
# encoder, Luong attention, dropout 0.3, label smoothing 0.1; 10 epochs, the learning rate along a
# half cosine from 1e-3 to 1e-5; beam 10) twice, with seeds 0 and 1, side by side on one thread each,
# and ships the two as an ensemble (models/nmt: model.safetensors from seed 0, member-2.safetensors
# from seed 1, decode.ensemble naming it). Each run keeps the epoch of its best val_seen BLEU-4
# (greedy). About 25 minutes on 2 cores (an AMD EPYC, 2026-12-23). Then scores the ensemble on
# val_unseen with its own decoding.
#   scripts/train/train_nmt.sh [R2R_DIR] [RUN_DIR_PREFIX]
# A killed run continues where its last epoch ended: run the script again.
set -euo pipefail
cd "$(dirname "$0")/../.."
r2r="${1:-../shared/data/r2r}"
prefix="${2:-runs/nmt_attention_cosine}"
bin="${BIN:-target/release/wayfinder}"
[ -x "$bin" ] || cargo build --release --quiet

config=configs/nmt_attention_cosine.json
train() { # seed run
  local seed="$1" run="$2" cfg="$2.config.json"
  mkdir -p "$(dirname "$run")"
  python3 - "$config" "$seed" "$cfg" <<'EOF'
import json, sys
c = json.load(open(sys.argv[1]))
c["train"]["seed"] = int(sys.argv[2])
json.dump(c, open(sys.argv[3], "w"), indent=2)
EOF
  local resume=()
  [ -d "$run" ] && ls "$run"/checkpoint-* >/dev/null 2>&1 && resume=(--resume)
  "$bin" --threads 1 train-nmt --config "$cfg" --r2r "$r2r" --out "$run" "${resume[@]}"
}
train 0 "$prefix" &
first=$!
train 1 "$prefix-seed1" &
second=$!
wait "$first"
wait "$second"

mkdir -p models/nmt
cp "$prefix/config.json" "$prefix/vocab.json" "$prefix/model.safetensors" "$prefix/metrics.csv" "$prefix/curves.png" models/nmt/
cp "$prefix-seed1/model.safetensors" models/nmt/member-2.safetensors
cp "$prefix-seed1/metrics.csv" models/nmt/metrics-member-2.csv
cmp -s "$prefix/vocab.json" "$prefix-seed1/vocab.json" || { echo "the two runs' vocabularies differ" >&2; exit 1; }
python3 - models/nmt/config.json <<'EOF'
import json, sys
c = json.load(open(sys.argv[1]))
c["decode"]["ensemble"] = ["member-2.safetensors"]
json.dump(c, open(sys.argv[1], "w"), indent=2)
EOF
"$bin" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen

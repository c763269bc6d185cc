#!/usr/bin/env bash
# Trains the shipped instruction model: configs/nmt_attention_cosine.json (bidirectional GRU
# encoder, Luong attention, dropout 0.3, label smoothing 0.1; 10 epochs, the learning rate along a
# half cosine from 1e-3 to 1e-5; beam 10) twice, with seeds 0 and 1, side by side on one thread each,
# and ships the two as an ensemble (models/nmt: model.safetensors from seed 0, member-2.safetensors
# from seed 1, decode.ensemble naming it). Then the model that reranks the ensemble's beam
# (configs/nmt_attention_cross.json: each source also trained on its path's other two
# instructions, 4 epochs of the tripled pairs, seed 0; rescore-cross.safetensors, decode.rescore
# naming it at decode.rescore_weight 2.0). Each run keeps the epoch of its best val_seen BLEU-4
# (greedy). About 25 minutes on 2 cores for the two (an AMD EPYC, 2026-12-23), then about 25 on one
# thread for the third (2026-12-24). Then the reranking model's own beam of 10 joins the
# ensemble's (decode.rescore_beam), and the learned reranker chooses among both
# (decode.reranker, reranker.json): the ensemble's beams of the first 12,000 R2R training
# instructions (33 minutes on 2 cores) and both beams of val_seen and val_unseen (`eval-nmt
# --nbest`, about 6 and 13 minutes), fitted by scripts/train/train_nmt_reranker.py (its words'
# weights on the training beams, the rest on val_seen; about 10 minutes); it chooses only among the
# hypotheses that name no object class the source does not name (decode.faithful), where any does.
# A bonus for each of the source's object classes a hypothesis names (decode.coverage_bonus) is
# chosen on val_seen by scripts/train/choose_coverage_bonus.py (a minute).
# Then scores the shipped model on val_unseen with its own decoding. End to end from nothing it
# takes about two hours on 2 cores (results/nmt/train_nmt_end_to_end_2026-12-25.txt).
#   scripts/train/train_nmt.sh [R2R_DIR] [RUN_DIR_PREFIX]
# A killed run continues where its last epoch ended: run the script again.
set -euo pipefail
cd "$(dirname "$0")/../.."
r2r="${1:-../shared/data/r2r}"
prefix="${2:-runs/nmt_attention_cosine}"
bin="${BIN:-target/release/wayfinder}"
[ -x "$bin" ] || cargo build --release --quiet

# json_set IN OUT SECTION.KEY VALUE: IN with SECTION.KEY set to VALUE (JSON), written to OUT.
json_set() {
  python3 - "$@" <<'EOF'
import json, sys
src, dst, key, value = sys.argv[1:]
c = json.load(open(src))
section, name = key.split(".")
c[section][name] = json.loads(value)
with open(dst, "w") as f:
    json.dump(c, f, indent=2)
    f.write("\n")
EOF
}

config=configs/nmt_attention_cosine.json
train() { # seed run [config]
  local seed="$1" run="$2" cfg="$2.config.json" base="${3:-$config}"
  mkdir -p "$(dirname "$run")"
  json_set "$base" "$cfg" train.seed "$seed"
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
train 0 "$prefix-cross" configs/nmt_attention_cross.json

for other in "$prefix-seed1" "$prefix-cross"; do
  cmp -s "$prefix/vocab.json" "$other/vocab.json" || { echo "the vocabularies of $prefix and $other differ" >&2; exit 1; }
done
mkdir -p models/nmt
cp "$prefix/config.json" "$prefix/vocab.json" "$prefix/model.safetensors" "$prefix/metrics.csv" "$prefix/curves.png" models/nmt/
cp "$prefix-seed1/model.safetensors" models/nmt/member-2.safetensors
cp "$prefix-seed1/metrics.csv" models/nmt/metrics-member-2.csv
cp "$prefix-cross/model.safetensors" models/nmt/rescore-cross.safetensors
cp "$prefix-cross/metrics.csv" models/nmt/metrics-rescore-cross.csv
json_set models/nmt/config.json models/nmt/config.json decode.ensemble '["member-2.safetensors"]'
json_set models/nmt/config.json models/nmt/config.json decode.rescore '"rescore-cross.safetensors"'
json_set models/nmt/config.json models/nmt/config.json decode.rescore_weight 2.0
beams="$prefix-beams"
mkdir -p "$beams"
# Beams of other weights (a model retrained) or of another decoding are made again.
sums="$(cd models/nmt && sha256sum model.safetensors member-2.safetensors rescore-cross.safetensors) rescore_beam 10 names_only keywords"
if [ "$(cat "$beams/models.sha256" 2>/dev/null)" != "$sums" ]; then
  rm -f "$beams"/*.json
  echo "$sums" > "$beams/models.sha256"
fi
json_set models/nmt/config.json models/nmt/config.json decode.rescore_beam 10
# The training beams are the ensemble's alone (the reranking model was trained on those
# instructions' other annotators); val_seen's and val_unseen's are joined by its own beam of 10.
for split in train val_seen val_unseen; do
  extra=()
  [ "$split" = train ] && extra=(--limit 12000 --rescore-beam 0)
  [ -s "$beams/$split.json" ] || "$bin" eval-nmt --model models/nmt --r2r "$r2r" --split "$split" \
    "${extra[@]}" --no-reranker --nbest "$beams/$split.json"
done
# The guide's instructions name only their keywords' objects: the reranker is fitted to choose
# among those that do (decode.faithful, read by the script).
json_set models/nmt/config.json models/nmt/config.json decode.faithful true
python3 scripts/train/train_nmt_reranker.py "$beams/train.json" "$beams/val_seen.json" \
  "$beams/val_unseen.json" models/nmt/reranker.json
json_set models/nmt/config.json models/nmt/config.json decode.reranker '"reranker.json"'
# A bonus for each of the source's objects a choice names, chosen on val_seen (its table into the
# log, its last line the choice).
table=$(python3 scripts/train/choose_coverage_bonus.py "$beams/val_seen.json" "$beams/val_unseen.json" \
  models/nmt/reranker.json)
printf '%s\n' "$table" >&2
bonus=$(tail -1 <<<"$table")
json_set models/nmt/config.json models/nmt/config.json decode.coverage_bonus "$bonus"
"$bin" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen

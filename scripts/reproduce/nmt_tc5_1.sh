#!/usr/bin/env bash
# Table TC5.1 (thesis section 5.2): the thesis's plain GRU encoder-decoder (configs/nmt_thesis.json,
# Appendix B's settings) trained on R2R, with train loss, validation loss and unigram BLEU per epoch,
# beside our attention model (configs/nmt_attention.json, the shipped models/nmt).
#   BIN=target/release/wayfinder STOP_AFTER=10 scripts/reproduce/nmt_tc5_1.sh [R2R_DIR]
# The thesis model's 72 epochs take about 6 hours on 2 cores: the script trains at most STOP_AFTER
# more epochs per call (all by default) and resumes where the last call stopped.
# Writes results/nmt/{thesis_metrics.csv, thesis_curves.png, attention_metrics.csv, table.md,
# val_unseen_{thesis,attention}.json}.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
r2r="${1:-../shared/data/r2r}"
out=results/nmt
run="${RUN:-runs/nmt_thesis}"
mkdir -p "$out"
args=(train-nmt --config configs/nmt_thesis.json --r2r "$r2r" --out "$run")
ls "$run"/checkpoint-* >/dev/null 2>&1 && args+=(--resume)
[ -n "${STOP_AFTER:-}" ] && args+=(--stop-after "$STOP_AFTER")
"$bin" "${args[@]}"
cp "$run/metrics.csv" "$out/thesis_metrics.csv"
cp "$run/curves.png" "$out/thesis_curves.png"
cp models/nmt/metrics.csv "$out/attention_metrics.csv"
"$bin" eval-nmt --model "$run" --r2r "$r2r" --split val_unseen --json --out "$out/val_unseen_thesis.json" > "$out/thesis_val_unseen.scores.json"
"$bin" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen --json --out "$out/val_unseen_attention.json" > "$out/attention_val_unseen.scores.json"
"$bin" eval-nmt --model models/nmt --r2r "$r2r" --split val_unseen --beam 1 --json > "$out/attention_greedy_val_unseen.scores.json"
python3 - "$out" <<'PY'
import csv, json, os, sys
out = sys.argv[1]
thesis = {21: (4.3181, 18.5284, 0.3871), 53: (1.2978, 163.5220, 0.3830), 72: (1.1461, 163.5220, 0.3691)}
rows = list(csv.DictReader(open(os.path.join(out, "thesis_metrics.csv"))))
lines = ["| epoch | thesis train loss | thesis val loss | thesis accuracy (BLEU-1) | ours: train loss | val loss | val_seen BLEU-1 | val_seen BLEU-4 |",
         "|---|---|---|---|---|---|---|---|"]
by_epoch = {int(r["epoch"]): r for r in rows}
for e in sorted(set(by_epoch) | set(thesis)):
    t = thesis.get(e, ("", "", ""))
    r = by_epoch.get(e)
    ours = [f'{float(r["train_loss"]):.4f}', f'{float(r["val_loss"]):.4f}', f'{float(r["val_bleu1"]):.4f}', f'{float(r["val_bleu4"]):.4f}'] if r else ["not run yet"] + [""] * 3
    if e in thesis or e == max(by_epoch, default=0) or e % 5 == 0 or e == 1:
        lines.append(f"| {e} | {t[0]} | {t[1]} | {t[2]} | " + " | ".join(ours) + " |")
def scores(name):
    return json.load(open(os.path.join(out, name)))
lines += ["", "val_unseen (held out), corpus BLEU (nltk) against all of each path's instructions / leave-own-out:", "",
          "| model | decoding | BLEU-1 | BLEU-4 | leave-own-out BLEU-1 | leave-own-out BLEU-4 | perplexity |", "|---|---|---|---|---|---|---|"]
for label, f in [("thesis config, last epoch", "thesis_val_unseen.scores.json"), ("ours (attention)", "attention_greedy_val_unseen.scores.json"), ("ours (attention)", "attention_val_unseen.scores.json")]:
    s = scores(f)
    lines.append(f'| {label} (epoch {len(rows) if "thesis" in f else "best"}) | {s["decoding"]} | {s["bleu1"]:.3f} | {s["bleu4"]:.3f} | {s["leave_own_out_bleu1"]:.3f} | {s["leave_own_out_bleu4"]:.3f} | {s["perplexity"]:.2f} |')
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY

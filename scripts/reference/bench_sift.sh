#!/usr/bin/env bash
# SIFT speed, wayfinder beside OpenCV, one after the other on the same machine, 1 and 2 threads,
# ROUNDS times interleaved (each line a median of 15 runs); the summary keeps each side's fastest
# round, which is the least disturbed by anything else on the machine.
#   pip install opencv-python-headless numpy; cargo build --release
#   ROUNDS=3 scripts/reference/bench_sift.sh [BIN]
set -euo pipefail
bin="${1:-target/release/wayfinder}"
rounds="${ROUNDS:-3}"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
python3 "$(dirname "$0")/make_bench_images.py" "$dir"
for r in $(seq "$rounds"); do
  for t in 1 2; do
    "$bin" --threads "$t" bench sift "$dir/bench_a.png" "$dir/bench_b.png" --repeat 15 2>/dev/null
    python3 "$(dirname "$0")/bench_sift_opencv.py" "$dir/bench_a.png" "$dir/bench_b.png" --threads "$t" --repeat 15
  done
done | tee "$dir/lines.txt"
echo "fastest of $rounds rounds:"
awk '{
  key = $1 " " $2; if ($1 == "opencv") key = $1 " " $3
  for (i = 1; i <= NF; i++) {
    if ($i ~ /^detect\+describe_ms=/) { split($i, a, "="); d = a[2] }
    if ($i ~ /^match_ms=/) { split($i, a, "="); m = a[2] }
  }
  if (!(key in bd) || d < bd[key]) bd[key] = d
  if (!(key in bm) || m < bm[key]) bm[key] = m
} END { for (k in bd) printf "  %s detect+describe %s ms, match %s ms\n", k, bd[k], bm[k] }' "$dir/lines.txt" | sort

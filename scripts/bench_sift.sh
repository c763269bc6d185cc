#!/usr/bin/env bash
# SIFT speed, wayfinder beside OpenCV, one after the other on the same machine, 1 and 2 threads.
#   pip install opencv-python-headless numpy; cargo build --release
#   scripts/bench_sift.sh [BIN]
set -euo pipefail
bin="${1:-target/release/wayfinder}"
dir="$(mktemp -d)"
python3 "$(dirname "$0")/make_bench_images.py" "$dir"
for t in 1 2; do
  "$bin" --threads "$t" bench sift "$dir/bench_a.png" "$dir/bench_b.png" --repeat 15
  python3 "$(dirname "$0")/bench_sift_opencv.py" "$dir/bench_a.png" "$dir/bench_b.png" --threads "$t" --repeat 15
done
rm -rf "$dir"

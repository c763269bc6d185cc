#!/usr/bin/env bash
# Our SIFT against OpenCV: keypoint and descriptor agreement and matching accuracy on the committed
# fixtures (the tests in tests/it/sift.rs, printing their measures), then speed side by side.
#   pip install opencv-python-headless numpy
#   BIN=target/release/wayfinder scripts/reproduce/sift.sh
# Writes results/sift/sift.txt.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
out=results/sift
mkdir -p "$out"
{
  cargo test --release --quiet --test it sift -- --nocapture
  scripts/reference/bench_sift.sh "$bin"
} 2>&1 | tee "$out/sift.txt"

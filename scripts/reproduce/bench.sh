#!/usr/bin/env bash
# Every speed figure of the README's speed table, each beside its reference measured right after
# it on the same machine with the same thread count. Run it on a quiet machine (no training beside it:
# two processes sharing 2 cores make 2-thread PyTorch 5-6x slower).
#   pip install torch torchvision opencv-python-headless numpy
#   BIN=target/release/wayfinder THREADS=2 scripts/reproduce/bench.sh
# Writes results/bench/bench.txt.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${BIN:-target/release/wayfinder}"
threads="${THREADS:-2}"
out=results/bench
mkdir -p "$out"
{
  echo "# $(date -u +%F), $(nproc) cores, $threads threads, $bin"
  scripts/reference/bench_sift.sh "$bin"
  "$bin" --threads "$threads" bench gemm
  python3 scripts/reference/bench_gemm_torch.py --threads "$threads"
  "$bin" --threads "$threads" bench nmt --repeat 5
  python3 scripts/reference/bench_nmt_torch.py --threads "$threads" --repeat 5
  "$bin" --threads "$threads" bench detector --size 480x640 --repeat 3
  python3 scripts/reference/bench_maskrcnn_torch.py --threads "$threads" --size 480x640 --repeat 3
  "$bin" --threads "$threads" bench detector --size 480x640 --repeat 2 --train
  python3 scripts/reference/bench_maskrcnn_torch.py --threads "$threads" --size 480x640 --repeat 2 --train
} 2>&1 | tee "$out/bench.txt"

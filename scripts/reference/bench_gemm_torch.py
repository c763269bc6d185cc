#!/usr/bin/env python3
"""PyTorch's (MKL's) f32 matrix products for the shapes of `wayfinder bench gemm`, on one thread
and on --threads, best of --repeat (GFLOP/s). pip install torch"""
import argparse
import time

import torch

SHAPES = "1024x1024x1024,64x1536x512,64x1536x512u,512x1536x64t,1920x3000x512,1920x512x3000u,512x3000x1920t,256x19200x576u,256x196x2304u"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--shapes", default=SHAPES)
    args = ap.parse_args()
    print(f"torch {torch.__version__} f32 products, GFLOP/s (best of {args.repeat})")
    for spec in args.shapes.split(","):
        dims = spec.rstrip("tu")
        flags = spec[len(dims):]
        m, n, k = (int(v) for v in dims.split("x"))
        a = torch.rand(k, m).t() if "t" in flags else torch.rand(m, k)
        b = torch.rand(n, k).t() if "u" in flags else torch.rand(k, n)
        line = f"{spec:>18}:"
        for threads in (1, args.threads):
            torch.set_num_threads(threads)
            best = float("inf")
            for _ in range(args.repeat + 1):
                t = time.perf_counter()
                torch.mm(a, b)
                best = min(best, time.perf_counter() - t)
            line += f" {threads}T torch {2 * m * n * k / best / 1e9:.1f},"
        print(line.rstrip(","))


if __name__ == "__main__":
    main()

#!/usr/bin/python3
"""PyTorch twin of bench/bench_encoder.cpp: the same TransformerEncoderLayer (d=256,
8 heads, feed-forward 1024, dropout 0.1, post-norm, ReLU, batch_first), the same loss
sum(y * R), the same timing rules (two warm-up steps, median of the timed steps).

Run with Debian's /usr/bin/python3 and python3-torch (1.13). Debian's torch calls the
system BLAS through libblas.so.3; for its best speed that must be OpenBLAS's OpenMP build
(libopenblas0-openmp, selected by update-alternatives) with OPENBLAS_CORETYPE=SkylakeX so
the AVX-512 kernels are used (DESIGN.md section 9). The first line printed says which BLAS
library and kernels were actually loaded.

Usage: torch_twin.py [--threads 1,2] [--batch 256] [--steps 20] [--frames 2000]
                     [--mode train,frame]
"""
import argparse
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_fmodel import blas_info  # noqa: E402  (the same BLAS report as every bench script)


def percentile(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--mode", default="train,frame")
    a = ap.parse_args()
    B, T, E = a.batch, 29, 256

    torch.manual_seed(1)
    layer = torch.nn.TransformerEncoderLayer(d_model=E, nhead=8, dim_feedforward=1024, dropout=0.1,
                                             batch_first=True)
    for nt in [int(t) for t in a.threads.split(",")]:
        torch.set_num_threads(nt)
        print("== %d thread%s; torch %s, get_num_threads %d; BLAS: %s"
              % (nt, "s" if nt > 1 else "", torch.__version__, torch.get_num_threads(), blas_info()),
              flush=True)
        if "train" in a.mode:
            layer.train()
            g = torch.Generator().manual_seed(2)
            x = torch.randn(B, T, E, generator=g, requires_grad=True)
            R = torch.randn(B, T, E, generator=g)
            dt, cpu = [], 0.0
            for s in range(a.steps + 2):
                layer.zero_grad(set_to_none=True)
                x.grad = None
                t0, c0 = time.perf_counter(), time.process_time()
                y = layer(x)
                loss = (y * R).sum()
                loss.backward()
                if s >= 2:
                    dt.append(time.perf_counter() - t0)
                    cpu += time.process_time() - c0
            med = statistics.median(dt)
            # CPU over wall x threads: well below 100% means the cores were shared.
            print("train fwd+bwd B=%d T=%d: median %.2f ms/step (min %.2f, max %.2f) -> %.1f samples/s  [cpu %.0f%%]"
                  % (B, T, med * 1e3, min(dt) * 1e3, max(dt) * 1e3, B / med, 100 * cpu / (sum(dt) * nt)))
            print("RESULT torch train threads=%d samples_per_s=%.3f ms_per_step=%.3f cpu_ms_per_step=%.3f"
                  % (nt, B / med, med * 1e3, cpu / len(dt) * 1e3), flush=True)
        if "frame" in a.mode:
            layer.eval()
            x = torch.randn(1, T, E, generator=torch.Generator().manual_seed(4))
            dt = []
            with torch.no_grad():
                for f in range(a.frames + 50):
                    t0 = time.perf_counter()
                    layer(x)
                    if f >= 50:
                        dt.append(time.perf_counter() - t0)
            print("frame fwd B=1 T=%d: median %.1f us, p99 %.1f us"
                  % (T, percentile(dt, 0.5) * 1e6, percentile(dt, 0.99) * 1e6))
            print("RESULT torch frame threads=%d median_us=%.2f p99_us=%.2f"
                  % (nt, percentile(dt, 0.5) * 1e6, percentile(dt, 0.99) * 1e6), flush=True)


if __name__ == "__main__":
    main()

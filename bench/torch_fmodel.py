#!/usr/bin/python3
"""PyTorch twin of bench/bench_train_step.cpp: one full training step of the F-Model at the
paper configuration (tools/fmodel_twin.py with NetOptions(): d=256, 8 heads, 3 layers,
ff 1024, dropout 0.1, latent 256, decoders 128 / k=29) -- forward in training mode, the 16
terms of Eq. 1 with the paper's weights, backward, one Adam step (lr 1e-4) -- in float32
at B=256, T=29 on a fixed synthetic batch, timed the same way (warm-up steps, then the
median step time).

Run with Debian's /usr/bin/python3 and python3-torch (1.13). Debian's torch calls the
system BLAS through libblas.so.3; for its best speed that is OpenBLAS's OpenMP build
(libopenblas0-openmp, selected by update-alternatives) with OPENBLAS_CORETYPE=SkylakeX for
the AVX-512 kernels (DESIGN.md section 9). The first line of each thread count says which
BLAS library and kernels were loaded.

Usage: torch_fmodel.py --bench [--threads 1,2] [--batch 256] [--steps 3] [--warmup 1]
       torch_fmodel.py           (prints the paper config's parameter counts)
"""
import argparse
import ctypes
import os
import resource
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tools"))
import fmodel_twin as twin  # noqa: E402


def blas_info():
    """Names the BLAS library mapped into this process and, for OpenBLAS, its kernels."""
    libs = set()
    with open("/proc/self/maps") as f:
        for line in f:
            path = line.split()[-1]
            if "blas" in path and ".so" in path:
                libs.add(path)
    info = ", ".join(sorted(libs)) or "no BLAS library mapped"
    for path in sorted(libs):
        try:
            lib = ctypes.CDLL(path)
            lib.openblas_get_corename.restype = ctypes.c_char_p
            lib.openblas_get_config.restype = ctypes.c_char_p
            info += " | %s, core %s" % (lib.openblas_get_config().decode(), lib.openblas_get_corename().decode())
            break
        except (OSError, AttributeError):
            continue
    return info


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def main():
    ap = argparse.ArgumentParser(description="PyTorch twin of bench_train_step")
    ap.add_argument("--bench", action="store_true", help="time training steps (else print parameter counts)")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    a = ap.parse_args()

    torch.manual_seed(1)
    o = twin.NetOptions()
    model = twin.FModel(o)
    n_params = sum(p.numel() for p in model.parameters())
    if not a.bench:
        for name, sub in model.named_children():
            print("%-6s %12s" % (name, format(sum(p.numel() for p in sub.parameters()), ",")))
        print("total  %12s" % format(n_params, ","))
        return 0
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    g = torch.Generator().manual_seed(2)
    inp, noise, targets = twin.random_batch(o, a.batch, g, torch.float32, prev_drop=0.9, flip_p=0.1)
    print("F-Model paper config: %d parameters, B=%d T=%d, float32; malloc env: %s"
          % (n_params, a.batch, o.frames,
             " ".join("%s=%s" % (k, v) for k, v in sorted(os.environ.items()) if k.startswith(("MALLOC_", "GLIBC_")))
             or "none"), flush=True)
    for nt in [int(t) for t in a.threads.split(",")]:
        torch.set_num_threads(nt)
        print("== %d thread%s; torch %s, get_num_threads %d; BLAS: %s"
              % (nt, "s" if nt > 1 else "", torch.__version__, torch.get_num_threads(), blas_info()), flush=True)
        dt, cpu = [], 0.0
        for s in range(a.warmup + a.steps):
            t0, c0 = time.perf_counter(), time.process_time()
            opt.zero_grad(set_to_none=True)
            out = model(inp, noise)
            _, total = twin.fmodel_loss(out, targets)
            total.backward()
            opt.step()
            sec, csec = time.perf_counter() - t0, time.process_time() - c0
            print("  step %d%s: %.3f s, loss %.6f" % (s, " (warm-up)" if s < a.warmup else "", sec, total.item()),
                  flush=True)
            if s >= a.warmup:
                dt.append(sec)
                cpu += csec
        med = statistics.median(dt)
        # CPU time over wall time x threads: well below 100 % means the cores were shared.
        share = 100 * cpu / (sum(dt) * nt)
        print("train step B=%d: median %.1f ms/step (min %.1f, max %.1f) -> %.2f samples/s, peak RSS %.0f MB [cpu %.0f%%]"
              % (a.batch, med * 1e3, min(dt) * 1e3, max(dt) * 1e3, a.batch / med, peak_rss_mb(), share))
        print("RESULT torch train_step threads=%d samples_per_s=%.3f ms_per_step=%.1f peak_rss_mb=%.0f cpu_pct=%.0f"
              % (nt, a.batch / med, med * 1e3, peak_rss_mb(), share), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

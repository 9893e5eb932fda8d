#!/usr/bin/python3
"""PyTorch twin of bench/bench_latency.cpp: the F-Model's per-frame forward at batch 1, in
eval mode under torch.inference_mode(), z = 0, for the paper configuration and the quick
one (configs/quick.toml's model section, read from the file). The model is tools/fmodel_twin.py's FModel (the
parity engineer's independent twin); its training forward needs a ground-truth lower body
for the CVAE encoder, so the inference path (UC -> condition -> L decoder per stream, the
R_traj pose rotated into R_proj, B-Model) is composed here from its modules, as our
FModel::forward does at inference.

Only the network is timed (no features, no reconstruction): PyTorch's best case against
our whole push().

Run with Debian's /usr/bin/python3 and python3-torch, OpenBLAS's OpenMP build and
OPENBLAS_CORETYPE=SkylakeX (AVX-512 kernels; DESIGN.md section 9). The first line of each
configuration names the BLAS library and kernels loaded.

Usage: torch_latency.py [--configs paper,quick] [--threads 1,2] [--frames 3000] [--warmup 200]
"""
import argparse
import os
import statistics
import sys
import time
import tomllib

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tools"))
sys.path.insert(0, HERE)
import fmodel_twin as twin  # noqa: E402
from torch_fmodel import blas_info  # noqa: E402

NET_KEYS = ("dim", "heads", "layers", "ff", "dropout", "latent", "dec_hidden", "dec_kernel")


def quick_model():
    """configs/quick.toml's model section: the twin's NetOptions, and whether model.blend is "residual"."""
    with open(os.path.join(HERE, "..", "configs", "quick.toml"), "rb") as f:
        m = tomllib.load(f).get("model", {})
    return twin.NetOptions(**{k: m[k] for k in NET_KEYS if k in m}), m.get("blend", "paper") == "residual"


def stream(net, x, prev_lower, latent):
    upper, contact = net.uc(x)
    cond = torch.cat([upper, prev_lower, contact], dim=2)
    z = x.new_zeros(x.size(0), latent)
    return torch.cat([upper, net.l.decode(z, cond), contact], dim=2)


def forward(model, xp, xt, lp, lt, R, residual):
    xp = (xp - model.mean_proj) / model.std_proj
    xt = (xt - model.mean_traj) / model.std_traj
    p_proj = stream(model.proj, xp, lp, model.o.latent)
    p_traj = twin.rotate_pose(stream(model.traj, xt, lt, model.o.latent), R)
    full, contact = model.blend(xp, p_proj, p_traj)
    if residual:  # model.blend = "residual": plus the mean of the streams' full bodies
        full = full + 0.5 * (p_proj[..., :207] + p_traj[..., :207])
    return full, contact


def percentile(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))]


def main():
    ap = argparse.ArgumentParser(description="PyTorch twin of bench_latency")
    ap.add_argument("--configs", default="paper,quick")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--warmup", type=int, default=200)
    a = ap.parse_args()
    for cname in a.configs.split(","):
        o, residual = (twin.NetOptions(), False) if cname == "paper" else quick_model()
        torch.manual_seed(1)
        model = twin.FModel(o).eval()
        n_params = sum(p.numel() for p in model.parameters())
        g = torch.Generator().manual_seed(2)
        T = o.frames
        xp, xt = torch.randn(1, T, 81, generator=g), torch.randn(1, T, 81, generator=g)
        lp, lt = 0.3 * torch.randn(1, T, 72, generator=g), 0.3 * torch.randn(1, T, 72, generator=g)
        R = twin.yaw(torch.tensor([0.7])).float()
        for nt in [int(t) for t in a.threads.split(",")]:
            torch.set_num_threads(nt)
            dt, cpu = [], 0.0
            with torch.inference_mode():
                for i in range(a.warmup + a.frames):
                    t0, c0 = time.perf_counter(), time.process_time()
                    full, contact = forward(model, xp, xt, lp, lt, R, residual)
                    sec, csec = time.perf_counter() - t0, time.process_time() - c0
                    if i >= a.warmup:
                        dt.append(sec)
                        cpu += csec
            med, p99, mx = statistics.median(dt), percentile(dt, 0.99), max(dt)
            share = 100 * cpu / (sum(dt) * nt)
            print("%-5s d=%-3d %d params, threads %d: median %.3f ms, p99 %.3f ms, max %.3f ms over %d forwards "
                  "[cpu %.0f%%] (torch %s; %s)" % (cname, o.dim, n_params, nt, med * 1e3, p99 * 1e3, mx * 1e3,
                                                    a.frames, share, torch.__version__, blas_info()), flush=True)
            print("RESULT torch latency config=%s threads=%d median_ms=%.3f p99_ms=%.3f max_ms=%.3f cpu_pct=%.0f"
                  % (cname, nt, med * 1e3, p99 * 1e3, mx * 1e3, share), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

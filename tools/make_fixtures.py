#!/usr/bin/python3
"""Writes the PyTorch parity fixtures in tests/fixtures/ (committed; CI does not need torch).

Run with Debian's python3-torch (1.13) and python3-h5py:
    /usr/bin/python3 tools/make_fixtures.py

Each fixture file holds, in float64:
  params/<dotted name with / for .>   the module's parameters and buffers before the call
  inputs/<name>                       inputs (x, and key_mask as 0/1 where used)
  proj                                a fixed random tensor R; the loss is sum(output * R)
  output                              the module's output
  grads/<param path>                  d loss / d parameter for every parameter
  grad_inputs/<name>                  d loss / d input
  after/<buffer path>                 buffers after the call (BatchNorm running stats)
Attributes: torch_version, module, and the module's options.
"""
import os
import sys

import h5py
import torch

torch.manual_seed(20240613)
torch.set_default_dtype(torch.float64)
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures")


def slash(name):
    return name.replace(".", "/")


def write(path, module, inputs, forward, attrs, train=True):
    module.train(train)
    params = {n: p.detach().clone() for n, p in module.named_parameters()}
    buffers = {n: b.detach().clone() for n, b in module.named_buffers()}
    for t in inputs.values():
        if t.dtype == torch.float64:
            t.requires_grad_(True)
    out = forward(module, inputs)
    proj = torch.randn_like(out)
    loss = (out * proj).sum()
    loss.backward()
    with h5py.File(os.path.join(OUT, path), "w") as f:
        f.attrs["torch_version"] = str(torch.__version__)
        for k, v in attrs.items():
            f.attrs[k] = v
        for n, p in params.items():
            f["params/" + slash(n)] = p.numpy()
        for n, b in buffers.items():
            f["params/" + slash(n)] = b.double().numpy()
        for n, t in inputs.items():
            f["inputs/" + n] = t.detach().double().numpy()
            if t.grad is not None:
                f["grad_inputs/" + n] = t.grad.numpy()
        f["proj"] = proj.detach().numpy()
        f["output"] = out.detach().numpy()
        for n, p in module.named_parameters():
            f["grads/" + slash(n)] = p.grad.numpy()
        for n, b in module.named_buffers():
            f["after/" + slash(n)] = b.detach().double().numpy()
    print("wrote", path)


def main():
    os.makedirs(OUT, exist_ok=True)
    B, T, E, H, FF = 3, 7, 16, 4, 24

    # Multi-head attention, with and without a key padding mask.
    for masked in (False, True):
        mha = torch.nn.MultiheadAttention(E, H, dropout=0.0, batch_first=True)
        x = torch.randn(B, T, E)
        mask = torch.zeros(B, T)
        if masked:
            mask[0, -2:] = 1
            mask[2, 0] = 1
        write("mha_masked.h5" if masked else "mha.h5", mha, {"x": x, "key_mask": mask},
              lambda m, i: m(i["x"], i["x"], i["x"], key_padding_mask=i["key_mask"].bool(),
                             need_weights=False)[0],
              {"module": "MultiheadAttention", "dim": E, "heads": H})

    # Transformer encoder layers: post-norm (PyTorch default) and pre-norm, ReLU.
    for norm_first in (False, True):
        layer = torch.nn.TransformerEncoderLayer(E, H, dim_feedforward=FF, dropout=0.0,
                                                 batch_first=True, norm_first=norm_first)
        x = torch.randn(B, T, E)
        mask = torch.zeros(B, T)
        mask[1, -3:] = 1
        write("encoder_layer_prenorm.h5" if norm_first else "encoder_layer.h5", layer,
              {"x": x, "key_mask": mask},
              lambda m, i: m(i["x"], src_key_padding_mask=i["key_mask"].bool()),
              {"module": "TransformerEncoderLayer", "dim": E, "heads": H, "ff": FF,
               "norm_first": int(norm_first)})

    # Conv1d: the paper's k=29/pad 14 decoder shape (small channels) and a k=1 head,
    # plus an odd case with padding smaller than the kernel's half-width.
    for name, cin, cout, k, pad, t in (("conv1d_k29.h5", 5, 6, 29, 14, 29),
                                       ("conv1d_k1.h5", 6, 2, 1, 0, 9),
                                       ("conv1d_k4.h5", 3, 4, 4, 1, 10)):
        conv = torch.nn.Conv1d(cin, cout, k, padding=pad)
        x = torch.randn(2, cin, t)
        write(name, conv, {"x": x}, lambda m, i: m(i["x"]),
              {"module": "Conv1d", "in": cin, "out": cout, "kernel": k, "padding": pad})

    # BatchNorm1d in training (batch stats, running-stat update) and eval, on (B, C, T).
    bn = torch.nn.BatchNorm1d(6)
    with torch.no_grad():
        bn.weight.uniform_(0.5, 1.5)
        bn.bias.uniform_(-0.5, 0.5)
        bn.running_mean.uniform_(-0.3, 0.3)
        bn.running_var.uniform_(0.5, 2.0)
    write("batchnorm_train.h5", bn, {"x": torch.randn(4, 6, 5) * 2 + 1}, lambda m, i: m(i["x"]),
          {"module": "BatchNorm1d", "channels": 6}, train=True)
    bn.zero_grad()
    write("batchnorm_eval.h5", bn, {"x": torch.randn(4, 6, 5)}, lambda m, i: m(i["x"]),
          {"module": "BatchNorm1d", "channels": 6}, train=False)

    ln = torch.nn.LayerNorm(E)
    with torch.no_grad():
        ln.weight.uniform_(0.5, 1.5)
        ln.bias.uniform_(-0.5, 0.5)
    write("layernorm.h5", ln, {"x": torch.randn(B, T, E) * 3 + 1}, lambda m, i: m(i["x"]),
          {"module": "LayerNorm", "dim": E})

    # Adam and AdamW: 5 steps on a small quadratic-ish problem, parameters after each step.
    for name, cls, kw in (("adam.h5", torch.optim.Adam, dict(lr=1e-2, weight_decay=0.01)),
                          ("adamw.h5", torch.optim.AdamW, dict(lr=1e-2, weight_decay=0.1))):
        lin = torch.nn.Linear(4, 3)
        x = torch.randn(8, 4)
        y = torch.randn(8, 3)
        opt = cls(lin.parameters(), betas=(0.9, 0.999), eps=1e-8, **kw)
        with h5py.File(os.path.join(OUT, name), "w") as f:
            f.attrs["torch_version"] = str(torch.__version__)
            f.attrs["lr"] = kw["lr"]
            f.attrs["weight_decay"] = kw["weight_decay"]
            f.attrs["decoupled"] = int(cls is torch.optim.AdamW)
            f["inputs/x"] = x.numpy()
            f["inputs/y"] = y.numpy()
            for n, p in lin.named_parameters():
                f["params/" + n] = p.detach().numpy()
            for step in range(5):
                opt.zero_grad()
                loss = ((lin(x) - y) ** 2).mean()
                loss.backward()
                opt.step()
                f["loss/%d" % step] = loss.detach().numpy()
                for n, p in lin.named_parameters():
                    f["steps/%d/%s" % (step, n)] = p.detach().numpy()
        print("wrote", name)


if __name__ == "__main__":
    sys.exit(main())

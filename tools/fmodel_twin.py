#!/usr/bin/python3
"""PyTorch twin of our F-Model (src/model/networks.h) and the loss of Eq. 1 (src/model/loss.h).

It is an independent reference built from PyTorch's own modules (TransformerEncoderLayer,
Conv1d, BatchNorm1d, Linear, F.l1_loss / mse_loss / binary_cross_entropy / normalize), not a
transliteration of our C++ ops. What it shares with ours is only the documented architecture:
the parameter names and shapes (so our strict read_state loads its state dict), the token
orders, the sinusoidal table, the conditioning of §3.5 and the loss terms of §3.8.

    /usr/bin/python3 tools/fmodel_twin.py            # writes tests/fixtures/fmodel_tiny.h5
    /usr/bin/python3 tools/fmodel_twin.py --out X.h5 # somewhere else
    /usr/bin/python3 tools/fmodel_twin.py --paper    # builds the paper config, prints counts
    /usr/bin/python3 tools/fmodel_twin.py --eval     # writes tests/fixtures/fmodel_eval_{paper,shipped}.h5
    build/test_runtime "[.tracker_windows]"          # then: the Tracker's windows ->
    /usr/bin/python3 tools/fmodel_twin.py --tracker build/test_tmp/tracker_windows_shipped.h5
                                                     # writes tests/fixtures/tracker_eval_shipped.h5

bench/torch_fmodel.py imports this module for the training-step benchmark.

fmodel_tiny.h5 layout (the training path at a tiny size; float64; CI does not need torch,
the files are committed):
  params/<dotted name with / for .>    every parameter and buffer before the call
  inputs/{proj,traj}/{x,prev_lower,gt_lower,gt_upper,gt_contact}, inputs/traj_to_proj
  noise/{proj,traj}/{eps,prev_keep,flip}   (attribute prev_drop on the root)
  targets/{upper_proj,lower_proj,upper_traj,lower_traj,contact,offsets}
  outputs/{proj,traj}/{upper,lower,contact,mu,logvar}, outputs/full, outputs/contact
  loss/<term> (16 terms), loss/total (the fixture's weights, attributes w_*),
  loss/total_paper (the paper's weights 1, 0.1, 1e-3, 1e-5, 1e-3)
  grads/<param path>                   d loss/total / d parameter, for every parameter
  grad_inputs/{proj,traj}/x            d loss/total / d raw input features
  after/<buffer path>                  buffers after the call (BatchNorm running stats)
Root attributes: the NetOptions (frames, dim, heads, layers, ff, dropout, latent,
dec_hidden, dec_kernel, norm_first), batch, torch_version.

fmodel_eval_<config>.h5 (--eval; tests/model/test_fmodel_eval_parity.cpp): the inference
path of configs/<config>.toml (paper, shipped) in eval mode (BatchNorm on its running
statistics, no dropout, z = 0, use_contacts as the config) for the B-Model forms paper,
residual and weights. No weights are stored: both sides compute every parameter and buffer
from the seed and the tensor's name (formula_values here, tests/support/formula_weights.h
there), so the paper model's 23 M parameters cost nothing.
  inputs/{proj,traj}/{x,prev_lower}, inputs/traj_to_proj   float32 (raw x: the model normalises)
  streams/{proj,traj}/{upper,lower,contact}               float32, the P-Models over the window
  last/{paper,residual,weights}/{full,contact}            float64, the blended last frame (B, 207), (B, 2)
  weights/names, weights/sums                             each formula tensor's sum (paper form)
Root attributes: config, config_blend, use_contacts, seed, batch, frames, the [model] keys,
forms, torch_version.

tracker_eval_shipped.h5 (--tracker; tests/runtime/test_tracker_twin_parity.cpp): frames (the
clip pushed to diva::Tracker, per frame time and per device p, q, a), inputs/<NetworkWindow
input> (float32, as the Tracker built them at the pushes listed in attribute pushes) and
outputs/<form>/{full, contact} (the newest frame; forms paper, residual, weights),
outputs/{lower_proj, lower_traj} (the window): the twin on those inputs with the formula
weights of attribute seed, float64.
"""
import argparse
import dataclasses
import math
import os
import sys

import torch
import torch.nn.functional as F
from torch import nn

# Per-frame widths (networks.h).
INPUT, UPPER, LOWER, FULL, CONTACT = 81, 135, 72, 207, 2
COND = UPPER + LOWER + CONTACT  # 209
SEGMENTS = 23
# Parent of each segment in the skeleton.h order (shoulders on T8, legs on the pelvis).
PARENTS = [-1, 0, 1, 2, 3, 4, 5, 4, 7, 8, 9, 4, 11, 12, 13, 0, 15, 16, 17, 0, 19, 20, 21]
LEFT_FOOT, RIGHT_FOOT = 21, 17
PAPER_WEIGHTS = dict(pose=1.0, vel=0.1, contact=1e-3, consist=1e-5, kl=1e-3)


@dataclasses.dataclass
class NetOptions:
    """The same fields and defaults (the paper's, DESIGN.md section 5) as our NetOptions."""
    frames: int = 29
    dim: int = 256
    heads: int = 8
    layers: int = 3
    ff: int = 1024
    dropout: float = 0.1
    latent: int = 256
    dec_hidden: int = 128
    dec_kernel: int = 29
    norm_first: bool = False


def tiny_options():
    return NetOptions(frames=5, dim=8, heads=2, layers=1, ff=12, dropout=0.0, latent=4,
                      dec_hidden=4, dec_kernel=3)


class PositionalEncoding(nn.Module):
    """Adds the PyTorch-tutorial sinusoidal table; not part of the state dict (ours neither)."""

    def __init__(self, d, max_len):
        super().__init__()
        t = torch.arange(max_len, dtype=torch.float64).unsqueeze(1)
        div = torch.exp(torch.arange(0, d, 2, dtype=torch.float64) * (-math.log(10000.0) / d))
        pe = torch.zeros(max_len, d, dtype=torch.float64)
        pe[:, 0::2] = torch.sin(t * div)
        pe[:, 1::2] = torch.cos(t * div)[:, : d // 2]
        # Built in float64 and rounded to the input's dtype, like our table.
        self.register_buffer("table", pe, persistent=False)

    def forward(self, x):
        return x + self.table[: x.size(1)].to(x.dtype)


def encoder(o):
    layer = nn.TransformerEncoderLayer(o.dim, o.heads, dim_feedforward=o.ff, dropout=o.dropout,
                                       batch_first=True, norm_first=o.norm_first)
    # Our pre-norm stack ends in a LayerNorm ("norm"); the post-norm one has none.
    return nn.TransformerEncoder(layer, o.layers, norm=nn.LayerNorm(o.dim) if o.norm_first else None)


class ConvDecoder(nn.Module):
    """(B, T, d) -> Conv1d(d -> hidden, k, pad k/2) -> BatchNorm -> tanh -> Conv1d(-> out, 1)."""

    def __init__(self, d, hidden, out, kernel):
        super().__init__()
        self.conv1 = nn.Conv1d(d, hidden, kernel, padding=kernel // 2)
        self.bn = nn.BatchNorm1d(hidden)
        self.conv2 = nn.Conv1d(hidden, out, 1)

    def forward(self, h):
        return self.conv2(torch.tanh(self.bn(self.conv1(h.transpose(1, 2))))).transpose(1, 2)


class UCModel(nn.Module):
    def __init__(self, o):
        super().__init__()
        self.embed = nn.Linear(INPUT, o.dim)
        self.pos = PositionalEncoding(o.dim, o.frames)
        self.encoder = encoder(o)
        self.upper_dec = ConvDecoder(o.dim, o.dec_hidden, UPPER, o.dec_kernel)
        self.contact_dec = ConvDecoder(o.dim, o.dec_hidden, CONTACT, o.dec_kernel)

    def forward(self, x):
        h = self.encoder(self.pos(self.embed(x)))
        return self.upper_dec(h), torch.sigmoid(self.contact_dec(h))


class LModel(nn.Module):
    """CVAE. Encoder tokens [mu query, logvar query, lower (T), condition (T)]; decoder tokens
    [T positional-only queries, condition (T), z (1)], the first T outputs -> lower body."""

    def __init__(self, o):
        super().__init__()
        self.o = o
        self.enc_lower = nn.Linear(LOWER, o.dim)
        self.enc_cond = nn.Linear(COND, o.dim)
        self.mu_query = nn.Parameter(torch.randn(1, 1, o.dim))
        self.logvar_query = nn.Parameter(torch.randn(1, 1, o.dim))
        self.encoder = encoder(o)
        self.enc_mu = nn.Linear(o.dim, o.latent)
        self.enc_logvar = nn.Linear(o.dim, o.latent)
        self.dec_cond = nn.Linear(COND, o.dim)
        self.dec_z = nn.Linear(o.latent, o.dim)
        self.decoder = encoder(o)
        self.dec_out = nn.Linear(o.dim, LOWER)
        self.pos = PositionalEncoding(o.dim, o.frames)

    def encode(self, lower, cond):
        B = lower.size(0)
        tokens = torch.cat([self.mu_query.expand(B, 1, -1), self.logvar_query.expand(B, 1, -1),
                            self.pos(self.enc_lower(lower)), self.pos(self.enc_cond(cond))], dim=1)
        h = self.encoder(tokens)
        return self.enc_mu(h[:, 0]), self.enc_logvar(h[:, 1])

    def decode(self, z, cond):
        B, T = cond.size(0), self.o.frames
        queries = self.pos(cond.new_zeros(B, T, self.o.dim))
        tokens = torch.cat([queries, self.pos(self.dec_cond(cond)), self.dec_z(z).unsqueeze(1)], dim=1)
        return self.dec_out(self.decoder(tokens)[:, :T])


class PModel(nn.Module):
    def __init__(self, o):
        super().__init__()
        self.uc = UCModel(o)
        self.l = LModel(o)

    def forward(self, x, prev_lower, gt_lower, gt_upper, gt_contact, noise, upper_source="predicted",
                contact_source="ground_truth", use_contacts=True):
        """Training path (gt_lower given). noise: eps, prev_keep, prev_drop, flip (any may be None
        except eps). Returns upper, lower, contact, mu, logvar."""
        upper, contact = self.uc(x)
        c_upper = gt_upper if upper_source == "ground_truth" else upper
        c_contact = contact
        if contact_source == "ground_truth":
            c_contact = gt_contact
            if noise.get("flip") is not None:
                f = noise["flip"]
                c_contact = c_contact + f - 2 * c_contact * f  # flip 0/1 labels (§3.5)
        if not use_contacts:
            c_contact = c_contact * 0
        c_prev = prev_lower
        if noise.get("prev_keep") is not None:
            # A given keep mask with nn.Dropout's 1 / (1 - p) scaling of the kept entries.
            c_prev = prev_lower * noise["prev_keep"] / (1.0 - noise["prev_drop"])
        cond = torch.cat([c_upper, c_prev, c_contact], dim=2)
        mu, logvar = self.l.encode(gt_lower, cond)
        z = mu + torch.exp(0.5 * logvar) * noise["eps"]
        return dict(upper=upper, lower=self.l.decode(z, cond), contact=contact, mu=mu, logvar=logvar)

    def infer(self, x, prev_lower, use_contacts=True):
        """Inference (eval mode, z = 0): the condition is the predicted upper body, the fed-back
        lower body and the predicted contacts (zero without use_contacts); the CVAE encoder
        is not used. Returns upper, lower, contact."""
        upper, contact = self.uc(x)
        c_contact = contact if use_contacts else contact * 0
        cond = torch.cat([upper, prev_lower, c_contact], dim=2)
        z = x.new_zeros(x.size(0), self.l.o.latent)
        return dict(upper=upper, lower=self.l.decode(z, cond), contact=contact)


class BModel(nn.Module):
    """The B-Model in one of the three forms of networks.h (BlendForm).
    paper:    3T tokens [x, R_proj pose, R_traj pose in R_proj]; the decoders read the first T.
    residual: the same network, plus the mean of the two streams' full bodies on its full body.
    weights:  T tokens Linear(x | R_proj pose | R_traj pose, 499 -> d) -> encoder -> one conv
              decoder of 25 logits per frame; w = sigmoid: each segment's 9 values and each
              foot's contact are w * R_proj + (1 - w) * R_traj."""

    def __init__(self, o, form="paper"):
        super().__init__()
        assert form in ("paper", "residual", "weights"), form
        self.form = form
        if form == "weights":
            self.embed = nn.Linear(INPUT + 2 * COND, o.dim)
        else:
            self.embed_x = nn.Linear(INPUT, o.dim)
            self.embed_proj = nn.Linear(COND, o.dim)
            self.embed_traj = nn.Linear(COND, o.dim)
        self.pos = PositionalEncoding(o.dim, o.frames)
        self.encoder = encoder(o)
        if form == "weights":
            self.weight_dec = ConvDecoder(o.dim, o.dec_hidden, SEGMENTS + CONTACT, o.dec_kernel)
        else:
            self.full_dec = ConvDecoder(o.dim, o.dec_hidden, FULL, o.dec_kernel)
            self.contact_dec = ConvDecoder(o.dim, o.dec_hidden, CONTACT, o.dec_kernel)

    def forward(self, x, p_proj, p_traj):
        B, T = x.shape[:2]
        if self.form == "weights":
            w = torch.sigmoid(self.weight_dec(self.encoder(self.pos(self.embed(torch.cat([x, p_proj, p_traj], dim=2))))))
            ws = w[..., :SEGMENTS].unsqueeze(3)
            seg = lambda p: p[..., :FULL].reshape(B, T, SEGMENTS, 9)
            full = (ws * seg(p_proj) + (1 - ws) * seg(p_traj)).reshape(B, T, FULL)
            wc = w[..., SEGMENTS:]
            return full, wc * p_proj[..., FULL:] + (1 - wc) * p_traj[..., FULL:]
        tokens = torch.cat([self.pos(self.embed_x(x)), self.pos(self.embed_proj(p_proj)),
                            self.pos(self.embed_traj(p_traj))], dim=1)
        h = self.encoder(tokens)[:, :T]
        full = self.full_dec(h)
        if self.form == "residual":
            full = full + 0.5 * (p_proj[..., :FULL] + p_traj[..., :FULL])
        return full, torch.sigmoid(self.contact_dec(h))


def rotate_vectors(pose207, R):
    """(B, T, 207) = 23 segments x (p, c0, c1) three-vectors -> each v becomes R v."""
    B, T, _ = pose207.shape
    v = pose207.reshape(B, T, 3 * SEGMENTS, 3)
    return torch.einsum("bij,btkj->btki", R, v).reshape(B, T, FULL)


def rotate_pose(pose, R):
    """(B, T, 209) pose re-expressed through R (B, 3, 3); contacts unchanged."""
    return torch.cat([rotate_vectors(pose[..., :FULL], R), pose[..., FULL:]], dim=2)


def pose_of(p):
    return torch.cat([p["upper"], p["lower"], p["contact"]], dim=2)


class FModel(nn.Module):
    def __init__(self, o, blend="paper"):
        super().__init__()
        self.o = o
        self.proj = PModel(o)
        self.traj = PModel(o)
        self.blend = BModel(o, blend)
        # Each stream's input normalisation statistics, saved with the weights.
        for s in ("proj", "traj"):
            self.register_buffer("mean_" + s, torch.zeros(INPUT))
            self.register_buffer("std_" + s, torch.ones(INPUT))

    def forward(self, inp, noise):
        """inp: {proj: {x, prev_lower, gt_lower, gt_upper, gt_contact}, traj: {...}, traj_to_proj};
        noise: {proj: {...}, traj: {...}}. Raw x is normalised here with its stream's statistics;
        the B-Model reads the normalised R_proj features."""
        xs = {s: (inp[s]["x"] - getattr(self, "mean_" + s)) / getattr(self, "std_" + s) for s in ("proj", "traj")}
        out = {}
        for s, net in (("proj", self.proj), ("traj", self.traj)):
            i = inp[s]
            out[s] = net(xs[s], i["prev_lower"], i["gt_lower"], i["gt_upper"], i["gt_contact"], noise[s])
        traj_in_proj = rotate_pose(pose_of(out["traj"]), inp["traj_to_proj"])
        out["full"], out["contact"] = self.blend(xs["proj"], pose_of(out["proj"]), traj_in_proj)
        return out

    def infer(self, inp, use_contacts=True):
        """The inference path (call in eval mode): inp {proj: {x, prev_lower}, traj: {...},
        traj_to_proj}, raw x; z = 0. Returns {proj, traj: {upper, lower, contact}, full, contact}."""
        xs = {s: (inp[s]["x"] - getattr(self, "mean_" + s)) / getattr(self, "std_" + s) for s in ("proj", "traj")}
        out = {s: net.infer(xs[s], inp[s]["prev_lower"], use_contacts)
               for s, net in (("proj", self.proj), ("traj", self.traj))}
        traj_in_proj = rotate_pose(pose_of(out["traj"]), inp["traj_to_proj"])
        out["full"], out["contact"] = self.blend(xs["proj"], pose_of(out["proj"]), traj_in_proj)
        return out


def rot6d_to_matrix(x):
    """(..., 6) first two columns -> (..., 3, 3) by Gram-Schmidt (columns b1, b2, b1 x b2)."""
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)


def fk_positions(full, offsets):
    """full (B, T, 207), offsets (B, 23, 3) -> (B, T, 23, 3): the pelvis at the predicted pelvis
    position, then p_j = p_parent + G_parent offset_j walking the tree (a plain recursion,
    unlike our one ancestor-matrix product)."""
    B, T, _ = full.shape
    per = full.reshape(B, T, SEGMENTS, 9)
    rot = rot6d_to_matrix(per[..., 3:9])
    pos = [full[..., 0:3]]
    for j in range(1, SEGMENTS):
        p = PARENTS[j]
        pos.append(pos[p] + torch.einsum("btij,bj->bti", rot[:, :, p], offsets[:, j]))
    return torch.stack(pos, dim=2)


def velocity(x):
    return x[:, 1:] - x[:, :-1]


def kl_normal(mu, logvar):
    """Batch mean of each sample's summed KL(N(mu, exp(logvar)) || N(0, I))."""
    return -0.5 * torch.sum(1 + logvar - mu ** 2 - logvar.exp()) / mu.size(0)


TERMS = ["upper_proj", "lower_proj", "upper_traj", "lower_traj", "full",
         "vel_upper_proj", "vel_lower_proj", "vel_upper_traj", "vel_lower_traj", "vel_full",
         "contact_proj", "contact_traj", "contact_blend", "consist", "kl_proj", "kl_traj"]


def term_weight(name, w):
    if name.startswith("vel_"):
        return w["vel"]
    if name.startswith("contact_"):
        return w["contact"]
    if name == "consist":
        return w["consist"]
    if name.startswith("kl_"):
        return w["kl"]
    return w["pose"]


def fmodel_loss(out, t, w=PAPER_WEIGHTS):
    """The 16 unweighted terms (dict, TERMS order) and their weighted sum (Eq. 1)."""
    full_gt = torch.cat([t["upper_proj"], t["lower_proj"]], dim=2)
    P, Q = out["proj"], out["traj"]
    L = {}
    L["upper_proj"] = F.l1_loss(P["upper"], t["upper_proj"])
    L["lower_proj"] = F.l1_loss(P["lower"], t["lower_proj"])
    L["upper_traj"] = F.l1_loss(Q["upper"], t["upper_traj"])
    L["lower_traj"] = F.l1_loss(Q["lower"], t["lower_traj"])
    L["full"] = F.l1_loss(out["full"], full_gt)
    L["vel_upper_proj"] = F.mse_loss(velocity(P["upper"]), velocity(t["upper_proj"]))
    L["vel_lower_proj"] = F.mse_loss(velocity(P["lower"]), velocity(t["lower_proj"]))
    L["vel_upper_traj"] = F.mse_loss(velocity(Q["upper"]), velocity(t["upper_traj"]))
    L["vel_lower_traj"] = F.mse_loss(velocity(Q["lower"]), velocity(t["lower_traj"]))
    L["vel_full"] = F.mse_loss(velocity(out["full"]), velocity(full_gt))
    L["contact_proj"] = F.binary_cross_entropy(P["contact"], t["contact"])
    L["contact_traj"] = F.binary_cross_entropy(Q["contact"], t["contact"])
    L["contact_blend"] = F.binary_cross_entropy(out["contact"], t["contact"])
    # Foot velocity from FK of the blended pose, weighted by the blended contact of the later
    # frame; contact channel 0 is the left foot, 1 the right.
    feet = fk_positions(out["full"], t["offsets"])[:, :, [LEFT_FOOT, RIGHT_FOOT]]  # (B, T, 2, 3)
    L["consist"] = torch.mean((velocity(feet) * out["contact"][:, 1:].unsqueeze(3)) ** 2)
    L["kl_proj"] = kl_normal(P["mu"], P["logvar"])
    L["kl_traj"] = kl_normal(Q["mu"], Q["logvar"])
    total = sum(term_weight(n, w) * L[n] for n in TERMS)
    return L, total


# ---------------------------------------------------------------------------------------
# Random data shaped like a training batch (shared by the fixture and the benchmark).

def random_rotations(shape, g, dtype):
    """Uniform-ish random rotations (shape..., 3, 3) from QR of Gaussian matrices, det +1."""
    q, r = torch.linalg.qr(torch.randn(*shape, 3, 3, generator=g, dtype=torch.float64))
    q = q * torch.sign(torch.diagonal(r, dim1=-2, dim2=-1)).unsqueeze(-2)
    q[..., :, 2] *= torch.sign(torch.det(q)).unsqueeze(-1)
    return q.to(dtype)


def random_full_pose(B, T, g, dtype):
    """(B, T, 207): per segment a position and the 6D (first two columns) of a random rotation."""
    R = random_rotations((B, T, SEGMENTS), g, dtype)
    p = 0.3 * torch.randn(B, T, SEGMENTS, 3, generator=g, dtype=dtype)
    six = torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)
    return torch.cat([p, six], dim=-1).reshape(B, T, FULL)


def yaw(angle):
    c, s = torch.cos(angle), torch.sin(angle)
    z, o = torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).reshape(*angle.shape, 3, 3)


def random_batch(o, B, g, dtype, prev_drop=0.9, flip_p=0.1):
    """Inputs, noise and targets of one training batch. The R_traj targets are the R_proj ones
    re-expressed through the inverse of traj_to_proj, so both streams see one motion."""
    T = o.frames
    randn = lambda *s, scale=1.0: scale * torch.randn(*s, generator=g, dtype=dtype)
    bern = lambda p, *s: (torch.rand(*s, generator=g, dtype=dtype) < p).to(dtype)
    R = yaw(torch.rand(B, generator=g, dtype=torch.float64) * 2 * math.pi).to(dtype)
    full_proj = random_full_pose(B, T, g, dtype)
    full_traj = rotate_vectors(full_proj, R.transpose(1, 2))
    contact = bern(0.5, B, T, 2)
    offsets = randn(B, SEGMENTS, 3, scale=0.2)
    offsets[:, 0] = 0
    t = dict(upper_proj=full_proj[..., :UPPER], lower_proj=full_proj[..., UPPER:],
             upper_traj=full_traj[..., :UPPER], lower_traj=full_traj[..., UPPER:],
             contact=contact, offsets=offsets)
    inp, noise = {"traj_to_proj": R}, {}
    for s in ("proj", "traj"):
        inp[s] = dict(x=randn(B, T, INPUT, scale=1.5) + 0.2, prev_lower=randn(B, T, LOWER, scale=0.3),
                      gt_lower=t["lower_" + s], gt_upper=t["upper_" + s], gt_contact=contact)
        noise[s] = dict(eps=randn(B, o.latent), prev_keep=bern(1.0 - prev_drop, B, T, LOWER),
                        prev_drop=prev_drop, flip=bern(flip_p, B, T, 2))
    return inp, noise, t


def perturb(model, g):
    """Moves every parameter and buffer away from its special initial value (LayerNorm and
    BatchNorm affine 1 / 0, zero attention biases, fresh running stats) so each is tested."""
    with torch.no_grad():
        for name, p in model.named_parameters():
            leaf = name.rsplit(".", 1)[-1]
            is_norm = ".norm" in name or ".bn." in name
            if is_norm and leaf == "weight":
                p.copy_(0.5 + torch.rand(p.shape, generator=g, dtype=p.dtype))
            elif (is_norm and leaf == "bias") or leaf == "in_proj_bias" or name.endswith("out_proj.bias"):
                p.copy_(0.4 * torch.rand(p.shape, generator=g, dtype=p.dtype) - 0.2)
            elif leaf.endswith("_query"):
                p.copy_(torch.randn(p.shape, generator=g, dtype=p.dtype))
        for name, b in model.named_buffers():
            if name.endswith("running_mean"):
                b.copy_(0.6 * torch.rand(b.shape, generator=g, dtype=b.dtype) - 0.3)
            elif name.endswith("running_var"):
                b.copy_(0.5 + 1.5 * torch.rand(b.shape, generator=g, dtype=b.dtype))
            elif name.endswith("num_batches_tracked"):
                b.fill_(3)
        for s in ("proj", "traj"):
            getattr(model, "mean_" + s).copy_(0.2 + 0.1 * torch.randn(INPUT, generator=g, dtype=torch.float64))
            getattr(model, "std_" + s).copy_(0.5 + torch.rand(INPUT, generator=g, dtype=torch.float64))


def write_fixture(path, seed=20240614):
    import h5py
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    o = tiny_options()
    B = 3
    model = FModel(o).double()
    perturb(model, g)
    model.train()
    state = {n: v.detach().clone() for n, v in model.state_dict().items()}
    inp, noise, t = random_batch(o, B, g, torch.float64, prev_drop=0.9, flip_p=0.2)
    for s in ("proj", "traj"):
        inp[s]["x"].requires_grad_(True)
    # The fixture's weights make every group of terms move the gradient visibly (at the
    # paper's 1e-5 the consistency term would be below the tolerance); the paper total is
    # recorded too.
    w = dict(pose=1.0, vel=0.5, contact=0.3, consist=2.0, kl=0.2)
    out = model(inp, noise)
    L, total = fmodel_loss(out, t, w)
    total_paper = sum(term_weight(n, PAPER_WEIGHTS) * L[n] for n in TERMS)
    total.backward()

    slash = lambda n: n.replace(".", "/")
    arr = lambda x: x.detach().double().numpy()
    # The newest object-header format and deflate keep the file small (about 0.6 MB; the
    # raw float64 values are 0.6 MB and barely compress, the headers shrink by half).
    with h5py.File(path, "w", libver="latest") as f:
        def put(name, value):
            if value.ndim:
                f.create_dataset(name, data=value, compression="gzip", shuffle=True)
            else:
                f[name] = value
        f.attrs["torch_version"] = str(torch.__version__)
        for k, v in dataclasses.asdict(o).items():
            f.attrs[k] = float(v) if isinstance(v, float) else int(v)
        f.attrs["batch"] = B
        f.attrs["prev_drop"] = noise["proj"]["prev_drop"]
        for k, v in w.items():
            f.attrs["w_" + k] = v
        for n, v in state.items():
            put("params/" + slash(n), arr(v))
        put("inputs/traj_to_proj", arr(inp["traj_to_proj"]))
        for s in ("proj", "traj"):
            for k in ("x", "prev_lower", "gt_lower", "gt_upper", "gt_contact"):
                put("inputs/%s/%s" % (s, k), arr(inp[s][k]))
            for k in ("eps", "prev_keep", "flip"):
                put("noise/%s/%s" % (s, k), arr(noise[s][k]))
            for k in ("upper", "lower", "contact", "mu", "logvar"):
                put("outputs/%s/%s" % (s, k), arr(out[s][k]))
            put("grad_inputs/%s/x" % s, arr(inp[s]["x"].grad))
        put("outputs/full", arr(out["full"]))
        put("outputs/contact", arr(out["contact"]))
        for k, v in t.items():
            put("targets/" + k, arr(v))
        for n in TERMS:
            put("loss/" + n, arr(L[n]))
        put("loss/total", arr(total))
        put("loss/total_paper", arr(total_paper))
        for n, p in model.named_parameters():
            put("grads/" + slash(n), arr(p.grad))
        for n, b in model.named_buffers():
            if n in state:  # persistent buffers only (the positional tables are not state)
                put("after/" + slash(n), arr(b))
    print("wrote %s (%d parameters, total loss %.6f)" % (path, sum(p.numel() for p in model.parameters()),
                                                         total.item()))


# ---------------------------------------------------------------------------------------
# The inference path at the paper's and the shipped size (tests/model/test_fmodel_eval_parity.cpp).
# The weights are not stored: both sides compute them from a seed and each tensor's name
# (formula_values; tests/support/formula_weights.h is the C++ side).

GOLDEN = 0x9E3779B97F4A7C15
MASK64 = (1 << 64) - 1


def fnv1a64(text):
    h = 0xCBF29CE484222325
    for b in text.encode("utf-8"):
        h = ((h ^ b) * 0x100000001B3) & MASK64
    return h


def formula_uniform(seed, name, n):
    """n values r_i in (-1, 1): splitmix64 of fnv1a64("<seed>/<name>") + (i + 1) * golden,
    the top 24 bits u, r = (u + 0.5) / 2^23 - 1 (exact in float64)."""
    import numpy as np
    z = np.arange(1, n + 1, dtype=np.uint64) * np.uint64(GOLDEN) + np.uint64(fnv1a64("%d/%s" % (seed, name)))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return ((z >> np.uint64(40)).astype(np.float64) + 0.5) / 8388608.0 - 1.0


def formula_values(seed, name, shape):
    """A parameter's or buffer's values (row-major, float32) from its state-dict name:
      running_var 0.5 + 0.25 r, running_mean 0.25 r (non-trivial BatchNorm statistics),
      mean_proj / mean_traj 0.5 r, std_proj / std_traj 1 + 0.5 r (input normalisation),
      other 1-D *weight (LayerNorm, BatchNorm) 1 + 0.25 r, other 1-D tensors (biases) 0.125 r,
      everything else r / sqrt(fan_in), fan_in = numel / shape[0].
    Every constant is dyadic, so the float64 value is exact and only its rounding to
    float32 remains: the same on both sides. None for num_batches_tracked (left 0)."""
    import numpy as np
    leaf = name.rsplit(".", 1)[-1]
    if leaf == "num_batches_tracked":
        return None
    n = int(np.prod(shape)) if len(shape) else 1
    r = formula_uniform(seed, name, n)
    if leaf == "running_var":
        v = 0.5 + 0.25 * r
    elif leaf == "running_mean":
        v = 0.25 * r
    elif name in ("mean_proj", "mean_traj"):
        v = 0.5 * r
    elif name in ("std_proj", "std_traj"):
        v = 1.0 + 0.5 * r
    elif len(shape) == 1 and leaf.endswith("weight"):
        v = 1.0 + 0.25 * r
    elif len(shape) == 1:
        v = 0.125 * r
    else:
        v = r / math.sqrt(n // shape[0])
    return v.astype(np.float32).reshape(shape)


def fill_formula(model, seed):
    """Every parameter and persistent buffer of the model from formula_values."""
    with torch.no_grad():
        for name, t in model.state_dict().items():
            v = formula_values(seed, name, tuple(t.shape))
            if v is None:
                t.zero_()
            else:
                t.copy_(torch.from_numpy(v).to(t.dtype))


NET_KEYS = ("dim", "heads", "layers", "ff", "dropout", "latent", "dec_hidden", "dec_kernel", "norm_first")


def config_options(path):
    """NetOptions and (blend, use_contacts) from a config file's [model] and [cvae] sections
    (missing keys: our defaults, which are NetOptions'; blend "paper", use_contacts true)."""
    import tomllib
    with open(path, "rb") as f:
        cfg = tomllib.load(f)
    m = cfg.get("model", {})
    o = NetOptions(**{k: m[k] for k in NET_KEYS if k in m})
    return o, m.get("blend", "paper"), bool(cfg.get("cvae", {}).get("use_contacts", True))


EVAL_FORMS = ("paper", "residual", "weights")
EVAL_FIXTURES = dict(paper=dict(batch=2, seed=1701), shipped=dict(batch=3, seed=1702))


def write_eval_fixture(config, path, batch, seed):
    """The inference path of configs/<config>.toml in eval mode: formula weights (seed), z = 0,
    use_contacts as the config, BatchNorm on its running statistics, for each B-Model form.
    Stores inputs and outputs only (layout in the module docstring)."""
    import h5py
    import numpy as np
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    o, config_blend, use_contacts = config_options(os.path.join(root, "configs", config + ".toml"))
    g = torch.Generator().manual_seed(seed)
    B, T = batch, o.frames
    models = {}
    for form in EVAL_FORMS:
        m = FModel(o, form)
        fill_formula(m, seed)
        models[form] = m.double().eval()
    ref = models["paper"]
    # Raw features around the model's own statistics (so normalisation is exercised, not
    # the identity), yaw rotations R_traj -> R_proj, fed-back lower bodies; all float32
    # values, so both dtypes of ours read the same inputs.
    f32 = lambda t: t.to(torch.float32).to(torch.float64)
    inp = {"traj_to_proj": f32(yaw(torch.rand(B, generator=g, dtype=torch.float64) * 2 * math.pi))}
    for s in ("proj", "traj"):
        mean, std = getattr(ref, "mean_" + s), getattr(ref, "std_" + s)
        x = mean + std * torch.randn(B, T, INPUT, generator=g, dtype=torch.float64)
        inp[s] = dict(x=f32(x), prev_lower=f32(0.3 * torch.randn(B, T, LOWER, generator=g, dtype=torch.float64)))
    with torch.no_grad():
        outs = {form: m.infer(inp, use_contacts) for form, m in models.items()}
    for form in EVAL_FORMS[1:]:  # one set of P-Model weights: the streams agree across forms
        for s in ("proj", "traj"):
            for k in ("upper", "lower", "contact"):
                assert torch.equal(outs[form][s][k], outs["paper"][s][k]), (form, s, k)
    arr32 = lambda t: t.detach().to(torch.float32).numpy()
    arr64 = lambda t: t.detach().to(torch.float64).numpy()
    names = [n for n in ref.state_dict() if not n.endswith("num_batches_tracked")]
    with h5py.File(path, "w", libver="latest") as f:
        put = lambda name, v: f.create_dataset(name, data=v, compression="gzip", shuffle=True)
        fixed = lambda text: np.bytes_(text.encode())  # fixed-length strings (our reader takes only those)
        f.attrs["torch_version"] = fixed(str(torch.__version__))
        f.attrs["config"] = fixed(config)
        f.attrs["config_blend"] = fixed(config_blend)
        f.attrs["use_contacts"] = int(use_contacts)
        f.attrs["seed"] = seed
        f.attrs["batch"] = B
        f.attrs["frames"] = T
        for k in NET_KEYS:
            v = getattr(o, k)
            f.attrs[k] = float(v) if isinstance(v, float) else int(v)
        f.attrs["forms"] = fixed(",".join(EVAL_FORMS))
        put("inputs/traj_to_proj", arr32(inp["traj_to_proj"]))
        for s in ("proj", "traj"):
            for k in ("x", "prev_lower"):
                put("inputs/%s/%s" % (s, k), arr32(inp[s][k]))
            for k in ("upper", "lower", "contact"):
                put("streams/%s/%s" % (s, k), arr32(outs["paper"][s][k]))
        for form in EVAL_FORMS:
            put("last/%s/full" % form, arr64(outs[form]["full"][:, -1]))
            put("last/%s/contact" % form, arr64(outs[form]["contact"][:, -1]))
        # A checksum of each formula tensor (the paper form's state; sums in float64), so a
        # formula mismatch is reported by name before any output is compared.
        sd = ref.state_dict()
        f.create_dataset("weights/names", data=np.array([n.encode() for n in names]))
        put("weights/sums", np.array([sd[n].to(torch.float64).sum().item() for n in names]))
    print("wrote %s (%s, %d parameters, batch %d, forms %s)" % (
        path, config, sum(p.numel() for p in ref.parameters()), B, ", ".join(EVAL_FORMS)))


def write_tracker_fixture(windows_path, path):
    """The twin on diva::Tracker's network windows (tests/runtime/test_tracker_twin_parity.cpp
    writes them): the shipped config's F-Model in each B-Model form with the formula weights
    of the file's seed, eval mode, z = 0. Copies the frames and inputs, adds
    outputs/<form>/{full, contact} (the newest frame) and outputs/{lower_proj, lower_traj}
    (the window; one set of P-Model weights for all forms), float64."""
    import h5py
    import numpy as np
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    o, _, use_contacts = config_options(os.path.join(root, "configs", "shipped.toml"))
    with h5py.File(windows_path, "r") as src:
        seed = int(src.attrs["seed"])
        pushes = np.asarray(src.attrs["pushes"], dtype=np.int64)
        frames = src["frames"][()]
        inputs = {k: src["inputs/" + k][()] for k in src["inputs"]}
    t = lambda k: torch.from_numpy(inputs[k].astype(np.float64))
    inp = {"traj_to_proj": t("traj_to_proj"),
           "proj": dict(x=t("x_proj"), prev_lower=t("prev_lower_proj")),
           "traj": dict(x=t("x_traj"), prev_lower=t("prev_lower_traj"))}
    outputs = {}
    for form in EVAL_FORMS:
        m = FModel(o, form)
        fill_formula(m, seed)
        m = m.double().eval()
        with torch.no_grad():
            out = m.infer(inp, use_contacts)
        outputs[form + "/full"], outputs[form + "/contact"] = out["full"][:, -1], out["contact"][:, -1]
        for s in ("proj", "traj"):
            if "lower_" + s in outputs:
                assert torch.equal(outputs["lower_" + s], out[s]["lower"])
            outputs["lower_" + s] = out[s]["lower"]
    with h5py.File(path, "w", libver="latest") as f:
        put = lambda name, v: f.create_dataset(name, data=v, compression="gzip", shuffle=True)
        f.attrs["torch_version"] = np.bytes_(str(torch.__version__).encode())
        f.attrs["seed"] = seed
        f.attrs["pushes"] = pushes
        put("frames", frames)
        for k, v in inputs.items():
            put("inputs/" + k, v)
        for k, v in outputs.items():
            put("outputs/" + k, v.numpy())
    print("wrote %s (%d windows of the shipped config's Tracker, forms %s)" % (path, len(pushes), ", ".join(EVAL_FORMS)))

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests",
                                                   "fixtures", "fmodel_tiny.h5"))
    ap.add_argument("--paper", action="store_true", help="build the paper config and print parameter counts")
    ap.add_argument("--eval", action="store_true",
                    help="write the inference-path fixtures tests/fixtures/fmodel_eval_{paper,shipped}.h5")
    ap.add_argument("--tracker", metavar="WINDOWS_H5",
                    help="the twin on diva::Tracker's windows (build/test_runtime \"[.tracker_windows]\" writes "
                         "build/test_tmp/tracker_windows_shipped.h5): writes tests/fixtures/tracker_eval_shipped.h5")
    a = ap.parse_args()
    if a.tracker:
        fixtures = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures")
        write_tracker_fixture(a.tracker, os.path.normpath(os.path.join(fixtures, "tracker_eval_shipped.h5")))
        return 0
    if a.eval:
        fixtures = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures")
        for config, kw in EVAL_FIXTURES.items():
            write_eval_fixture(config, os.path.normpath(os.path.join(fixtures, "fmodel_eval_%s.h5" % config)), **kw)
        return 0
    if a.paper:
        m = FModel(NetOptions())
        for name, sub in m.named_children():
            print("%-6s %12s" % (name, format(sum(p.numel() for p in sub.parameters()), ",")))
        print("total  %12s" % format(sum(p.numel() for p in m.parameters()), ","))
        return 0
    write_fixture(os.path.normpath(a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

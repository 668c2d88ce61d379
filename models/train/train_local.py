#!/usr/bin/env python3
"""Train and export egopose's local pose model (ARCHITECTURE.md, Contracts; models/train/README.md).

    train   --data DIR --run RUN --steps N --seed S [--batch 8] [--lr 2e-3]
            trains on the simulated dataset written by `egopose render dataset` (docs/dataset.md),
            logs progress, checkpoints RUN/ckpt.pkl every --ckpt-every steps and resumes from it
            (same seed and data -> the same numbers: batches and augmentation are drawn from
            numpy generators keyed by (seed, step)).
    export  --data DIR --run RUN --out models/local [--goldens tests/data/local]
            writes pose_f32.onnx (built node by node from the trained weights, opset 18),
            pose_int8.onnx (onnxruntime static QOperator quantization of every Conv, Relu fused:
            QLinearConv, standard ops only; u8 activations, s8 symmetric weights per tensor, see
            WEIGHT_TYPES), parity goldens from onnxruntime, and RUN/export.json
            (hashes, shapes, quantization parameters, validation numbers) for the manifest.
    requant --data DIR --run RUN [--weights s8|u8] [--f32 models/local/pose_f32.onnx]
            re-quantizes the shipped f32 model alone (weights, graph and bytes of the f32 file
            unchanged) into pose_int8.onnx with that weight layout, rewrites the int8 goldens,
            scores both precisions on the test split and writes RUN/requant.json for
            `update_manifest.py --local-int8 RUN`.
    init    --out DIR   exports an untrained model with the final graph (for bring-up only).
    derive  --arch sep1|sep2|sep3 --data DIR --run RUN [--init models/local/pose_f32.onnx]
            a depthwise-separable start fitted to a v1 model layer by layer (`derive`; SEP_MULT
            below): RUN/ckpt.pkl for `train --init RUN --arch sepM`.
    fit-vis --data DIR [DIR ...] --run RUN [--init models/local/pose_f32.onnx]
            the visibility head alone, on a frozen network (`fit_vis`): every other weight of
            --init kept bit for bit; RUN/ckpt.pkl for `export`.
    vis-goldens [--models models/local] [--goldens tests/data/local]
            (re)writes only golden_{f32,int8}_visibility.npy (`export` writes them too).
    int8-goldens [--model models/local/pose_int8.onnx] [--goldens tests/data/local]
            (re)writes only the per-layer int8 goldens (`export` writes them too): onnxruntime's
            uint8 input and output of every QLinearConv on golden frame 1, GOLDENS/int8_layers/,
            listed in golden.json (models/train/int8_parity.py reads them).

Splits (by clip, never by frame): the clips listed in models/train/split.toml (the motion
priors' held-out clips) are the TEST split; the dataset's own `val` shards are validation; the
rest is training. `egopose local eval` applies the same rule.

Network v1, the shipped one (ReLU, no normalisation layers, dense convs, 0.151 GMAC at
256 x 256; layer table LAYERS below; the other archs of `train --arch` change layer shapes, not
the graph's topology or contract): a stride-2 encoder 256 -> 8 (channels 16, 32, 48, 96, 128) and a decoder of
1x1 lateral conv, nearest x2 upsampling, skip addition and a 3x3 conv back to 64 x 64, then
    heads  1x1 16->15 heatmaps (64^2, linear), 1x1 16->15 depth maps (metres, + 0.8)
    depth  depth_j = sum_p softmax(BETA * heatmap_j)_p * depthmap_j,p   (in the graph)
Targets: unit-peak Gaussians (sigma 1.5 cells) at (px + 0.5)/4 - 0.5; zero where the joint does
not project. Loss: per-sample sum of (1 + 9 target) x squared heatmap error / 15 + 10 * mean |depth error| (m),
the depth read out at the TRUE location (normalised target Gaussian) so the depth maps learn
around the joint; at inference the graph reads them at the predicted heatmap.
"""
import argparse
import functools
import hashlib
import json
import os
import pickle
import sys
import time

import numpy as np

J, S, W = 15, 256, 64
SIGMA = 1.5
BETA = 30.0
DEPTH_OFFSET = 0.8
FG_WEIGHT = 9.0
RECIPE = "models/train/train_local.py"
JOINTS = ["neck", "r_shoulder", "r_elbow", "r_wrist", "l_shoulder", "l_elbow", "l_wrist",
          "r_hip", "r_knee", "r_ankle", "r_toe", "l_hip", "l_knee", "l_ankle", "l_toe"]


def log(*a):
    print(time.strftime("%H:%M:%S"), *a, flush=True)


# ---------------------------------------------------------------- architecture
# Each layer: (name, cin, cout, k, stride, output side). Dense convs only: XLA's CPU backward
# of depthwise convs costs more than a dense 3x3 conv of 9x the MACs, and the training budget
# (two CPU cores, about an hour) is the binding constraint.
LAYERS = [
    ("stem0", 1, 16, 3, 2, 128),
    ("stem1", 16, 32, 3, 2, 64),
    ("down32", 32, 48, 3, 2, 32),
    ("e32", 48, 48, 3, 1, 32),
    ("down16", 48, 96, 3, 2, 16),
    ("down8", 96, 128, 3, 2, 8),
    ("e8", 128, 128, 3, 1, 8),
    ("lat8", 128, 96, 1, 1, 8),
    ("d16", 96, 96, 3, 1, 16),
    ("lat16", 96, 48, 1, 1, 16),
    ("d32", 48, 48, 3, 1, 32),
    ("lat32", 48, 32, 1, 1, 32),
    ("d64", 32, 16, 3, 1, 64),
    ("head_hm", 16, J, 1, 1, 64),
    ("head_depth", 16, J, 1, 1, 64),
]


# Optional third head (`train --vis-weight`, issue 18 item 5): a 1x1 16->15 map of visibility
# logits, read out like the depth at the predicted heatmap, sigmoid: P(joint visible).
VIS_LAYER = ("head_vis", 16, J, 1, 1, 64)


# Narrower high-resolution ends (issue 18 item 4). At 64 x 64, tract's im2col + GEMM runs at
# 16-25 GMAC/s against 40-50 at 16-32 px (examples/tract_profile.rs), so the first candidates
# thin that stage. The contract (1 x 1 x 256 x 256 in, 15 heatmaps at 64 x 64, 15 depths) and the
# graph's topology are unchanged; only stem1, down32, lat32 and d64 change shape.
#   narrow64: the 64 x 64 stage holds 16 channels instead of 32 (stem1 16 -> 16, lat32 48 -> 16,
#             d64 16 -> 16, still 3x3);
#   lean64:   narrow64 with d64 a 1x1 conv: the heatmaps are then a pointwise function of the
#             nearest-upsampled 32 x 32 features and the stem's skip.
# Timed with weights derived from the shipped model (scripts/runtime_bench.py --models, 3 rounds,
# the Xeon of stop 31), f32, tract / onnxruntime: v1 5.35 / 2.44 ms, narrow64 4.83 / 2.21 ms,
# lean64 4.21-4.24 / 1.99-2.04 ms. A bilinear last upsampling (to give lean64's 1x1 end sub-cell
# detail) costs tract 0.77 ms, more than the 3x3 it would replace. Fine-tuned from the shipped
# model (models/train/README.md, "Narrower high-resolution ends"), both lose on validation:
# PA-MPJPE +3.6-3.7 mm (narrow64) and +7.6-7.8 mm (lean64, 1.5 px more median 2D error) against
# the v1 controls, in both seeds. Kept as options so those runs can be reproduced.
NARROW64 = {"stem1": (16, 16, 3), "down32": (16, 48, 3), "lat32": (48, 16, 1), "d64": (16, 16, 3)}
LEAN64 = dict(NARROW64, d64=(16, 16, 1))


def _reshape(changes):
    return [(n, *changes[n], s, side) if n in changes else (n, ci, co, k, s, side)
            for n, ci, co, k, s, side in LAYERS]


ARCHS = {"v1": LAYERS, "narrow64": _reshape(NARROW64), "lean64": _reshape(LEAN64)}

# Depthwise-separable 3x3s (issue 18 items 3 and 4). tract runs a dense 3x3 as a lazy im2col
# packing plus a GEMM, and the packing alone was 28 % of its f32 run (README, Speed); a 1x1 conv
# on NCHW needs no packing (the activations are already the GEMM's operand) and a depthwise conv
# is a direct loop. sepM replaces each dense 3x3 of SEP_LAYERS (every one but stem0, whose single
# input channel tract already runs as a direct convolution) by a depthwise 3x3 with M filters per
# input channel (ONNX Conv group = cin, weights [cin*M, 1, 3, 3], no bias) and then a 1x1 over
# the cin*M results (with the layer's bias), with no nonlinearity between: together a 3x3 conv
# whose (cout x 9) slice of each input channel has rank at most M. to_arch derives one from a v1
# model exactly that way, by the best rank-M approximation of each slice (an SVD), and M = 9
# would be the same function (`derive` then fits the 1x1s to the v1 net's outputs). Same contract,
# same topology, same names up to the _dw/_pw split. tract runs only M = 1 as its depthwise op:
# sep2 and sep3 take it longer than v1 does (models/train/README.md, "Depthwise-separable 3x3s").
SEP_LAYERS = ("stem1", "down32", "e32", "down16", "down8", "e8", "d16", "d32", "d64")
SEP_MULT = {"sep1": 1, "sep2": 2, "sep3": 3}
ARCH_NAMES = sorted(ARCHS) + sorted(SEP_MULT)
SIDE = {n + sfx: side for n, _, _, _, _, side in LAYERS + [VIS_LAYER] for sfx in ("", "_dw", "_pw")}
CIN = {n: ci for n, ci, _, _, _, _ in LAYERS}
STRIDE = {n: s for n, _, _, _, s, _ in LAYERS + [VIS_LAYER]}


def param_shapes(arch):
    """{parameter name: shape} of arch `arch` (without the visibility head), in layer order."""
    m = SEP_MULT.get(arch)
    out = {}
    for n, ci, co, k, _, _ in ARCHS["v1" if m else arch]:
        if m and n in SEP_LAYERS:
            out[n + "_dw.w"] = (ci * m, 1, k, k)
            out[n + "_pw.w"] = (co, ci * m, 1, 1)
        else:
            out[n + ".w"] = (co, ci, k, k)
        out[n + ".b"] = (co,)
    return out


def macs(p):
    """Multiply-accumulates per frame of the network whose parameters are `p` (any arch, with or
    without the visibility head): each conv's weight count times its output pixels."""
    return int(sum(SIDE[k[:-2]] ** 2 * np.asarray(v).size for k, v in p.items() if k.endswith(".w")))


def arch_of(p):
    """The name in ARCHS whose layer shapes `p` has, or None."""
    for name in ARCH_NAMES:
        if all(np.shape(p.get(k)) == v for k, v in param_shapes(name).items() if k.endswith(".w")):
            return name
    return None


def to_arch(p, arch):
    """Parameters of another arch, derived from `p` (a v1 model), for a fine-tuning start.
    v1 -> narrow64 or lean64 keeps, of stem1's 32 output channels, the 16 whose outgoing weights
    (into down32 and d64) have the largest norm, with the same 16 of lat32 (they add into the same
    skip); lean64 keeps d64's centre tap. Not the same function, which the fine-tune then
    recovers."""
    src = arch_of(p)
    if src == arch:
        return p
    if src == "v1" and arch in SEP_MULT:
        q = to_sep(p, SEP_MULT[arch])[0]
        assert arch_of(q) == arch
        return q
    if src != "v1" or arch not in ("narrow64", "lean64"):
        sys.exit(f"no derivation from arch {src} to {arch}")
    p = {k: np.asarray(v) for k, v in p.items()}
    out_norm = (p["down32.w"] ** 2).sum(axis=(0, 2, 3)) + (p["d64.w"] ** 2).sum(axis=(0, 2, 3))
    keep = np.sort(np.argsort(-out_norm)[:16])
    q = dict(p)
    q["stem1.w"], q["stem1.b"] = p["stem1.w"][keep], p["stem1.b"][keep]
    q["lat32.w"], q["lat32.b"] = p["lat32.w"][keep], p["lat32.b"][keep]
    q["down32.w"] = p["down32.w"][:, keep]
    q["d64.w"] = p["d64.w"][:, keep]
    if arch == "lean64":
        q["d64.w"] = q["d64.w"][:, :, 1:2, 1:2]
    assert arch_of(q) == arch
    return q


FIT_ORDER = ["stem1", "down32", "e32", "down16", "down8", "e8", "lat8", "d16", "lat16", "d32",
             "lat32", "d64", "head_hm", "head_depth"]


def derive(args):
    """A sepM start for `train --init`, fitted to a v1 model layer by layer on training frames.
    The SVD of to_sep alone leaves 39-90 % of each layer's weights out (rank 1-3 of 9) and the
    derived net's heatmaps nowhere (models/train/README.md, "Depthwise-separable"), so each layer
    after stem0, in data-flow order, gets its last linear map (the 1x1 of a sepM layer, a 1x1
    lateral, a head) and bias solved by ridge least squares: inputs, the derived net's own
    activations there (so the fit absorbs the errors of the layers before it); targets, the v1
    net's pre-ReLU outputs on the same frames. The depthwise filters stay the SVD's. Deterministic
    (no random draw: every --stride-th training frame, in shard order). Writes RUN/ckpt.pkl with
    the parameters, which `train --init RUN` starts from."""
    import jax.numpy as jnp

    t0 = time.time()
    p = params_from_onnx(args.init)
    if arch_of(p) != "v1" or args.arch not in SEP_MULT:
        sys.exit(f"derive: from a v1 model to one of {sorted(SEP_MULT)} (got {arch_of(p)} -> {args.arch})")
    q, werr = to_sep(p, SEP_MULT[args.arch])
    x, _, _, _ = load_split(args.data, "train", stride=args.stride)
    x = x[:args.frames, None].astype(np.float32) / 255.0
    log(f"derive {args.arch} from {args.init} on {len(x)} training frames (every {args.stride}th); "
        "weight error of the SVD: " + ", ".join(f"{k} {v:.2f}" for k, v in werr.items()))

    def io(params, name):
        ins, outs = [], []
        for i in range(0, len(x), 16):
            rec = {}
            feats = trunk(params, jnp.asarray(x[i:i + 16]), rec)
            if name.startswith("head"):
                rec[name] = (feats, _conv(params, name, feats))
            ins.append(np.asarray(rec[name][0]))
            outs.append(np.asarray(rec[name][1]))
        return np.concatenate(ins), np.concatenate(outs)

    fit = {}
    for name in FIT_ORDER:
        xin, y0 = io(q, name)
        _, y = io(p, name)
        z = np.asarray(_depthwise(q[name + "_dw.w"], xin, STRIDE[name])) if name + "_dw.w" in q else xin
        z = z.reshape(-1, z.shape[-1]).astype(np.float64)
        y = y.reshape(-1, y.shape[-1]).astype(np.float64)
        a = np.concatenate([z, np.ones((len(z), 1))], axis=1)
        g = a.T @ a
        g += args.ridge * np.trace(g) / len(g) * np.eye(len(g))
        sol = np.linalg.solve(g, a.T @ y)  # [cin(*M) + 1, cout]
        wkey = name + ("_pw.w" if name + "_pw.w" in q else ".w")
        q[wkey] = sol[:-1].T.reshape(q[wkey].shape).astype(np.float32)
        q[name + ".b"] = sol[-1].astype(np.float32)
        before = float(np.sqrt(((y0.reshape(y.shape) - y) ** 2).mean() / (y ** 2).mean()))
        after = float(np.sqrt(((a @ sol - y) ** 2).mean() / (y ** 2).mean()))
        fit[name] = dict(before=before, after=after)
        log(f"  {name}: relative output error {before:.3f} -> {after:.3f}")
    os.makedirs(args.run, exist_ok=True)
    command = onnx_provenance(args.init) + "; python " + " ".join([RECIPE] + sys.argv[1:])
    with open(os.path.join(args.run, "ckpt.pkl"), "wb") as f:
        # (the fields `export` reads too, so a derived start can be exported and timed as it is)
        pickle.dump({"cfg": dict(derive=args.arch, init=os.path.abspath(args.init),
                                 data=os.path.abspath(args.data), seed=0, batch=0, n_train=len(x)),
                     "step": f"derived ({args.arch}, layer-wise fit)", "params": q, "history": [],
                     "train_seconds": time.time() - t0, "command": command,
                     "svd_weight_error": werr, "fit": fit}, f)
    log(f"wrote {args.run}/ckpt.pkl")


def init_vis(p, seed):
    """Adds the visibility head to params `p` (a model trained without it): small weights, and
    a bias at the prior log-odds of a visible joint (about 60 % of the training joints)."""
    rng = np.random.default_rng([seed, 8])
    n, ci, co, k, _, _ = VIS_LAYER
    p = dict(p)
    p[n + ".w"] = (rng.standard_normal((co, ci, k, k)) * np.sqrt(2.0 / ci) * 0.3).astype(np.float32)
    p[n + ".b"] = np.full((co,), np.log(0.6 / 0.4), np.float32)
    return p


def to_sep(p, m):
    """A sepM model from the v1 model `p`: each SEP_LAYERS conv's (cout x 9) slice per input
    channel replaced by its best rank-m approximation, U_r s_r V_r^T, split as the 1x1's column
    U_r sqrt(s_r) and the depthwise filter sqrt(s_r) V_r (balanced, so neither factor starts at
    another scale). Returns the params and {layer: relative Frobenius error of the weights}."""
    q = {k: np.asarray(v) for k, v in p.items()}
    err = {}
    for n in SEP_LAYERS:
        w = q.pop(n + ".w").astype(np.float64)
        co, ci, k, _ = w.shape
        dw = np.zeros((ci * m, 1, k, k))
        pw = np.zeros((co, ci * m, 1, 1))
        approx = np.zeros_like(w)
        for c in range(ci):
            u, sv, vt = np.linalg.svd(w[:, c].reshape(co, k * k), full_matrices=False)
            g = np.sqrt(sv[:m])
            pw[:, c * m:(c + 1) * m, 0, 0] = u[:, :m] * g
            dw[c * m:(c + 1) * m, 0] = (vt[:m] * g[:, None]).reshape(m, k, k)
            approx[:, c] = ((u[:, :m] * sv[:m]) @ vt[:m]).reshape(co, k, k)
        q[n + "_dw.w"], q[n + "_pw.w"] = dw.astype(np.float32), pw.astype(np.float32)
        err[n] = float(np.linalg.norm(approx - w) / np.linalg.norm(w))
    return q, err


def init_params(seed, arch="v1"):
    rng = np.random.default_rng([seed, 7])
    p = {}
    for name, shape in param_shapes(arch).items():
        n, kind = name.rsplit(".", 1)
        if kind == "b":
            p[name] = np.zeros(shape, np.float32)
            continue
        co, ci, k, _ = shape
        # dense and 1x1 layers feed a ReLU (He); a depthwise filter feeds its 1x1 directly, so it
        # keeps the input's variance
        std = np.sqrt(1.0 / (k * k)) if n.endswith("_dw") else np.sqrt(2.0 / (k * k * ci))
        if n.startswith("head"):
            std *= 0.3
        p[name] = (rng.standard_normal(shape) * std).astype(np.float32)  # OIHW
    return p


def forward(p, x):
    """x: [B,1,S,S] in [0,1] (NCHW, as the ONNX input). Returns heatmaps [B,J,W,W], depth [B,J],
    depth maps [B,J,W,W]. Computed in NHWC (XLA's fast CPU layout); weights are stored OIHW."""
    return forward_all(p, x)[:3]


def _conv(p, n, x, stride=1):
    """Layer `n` of params `p` on NHWC `x` ('same' padding), plus its bias."""
    import jax

    if n + "_dw.w" in p:
        return _sep_conv(p, n, x, stride)
    w = jax.numpy.transpose(p[n + ".w"], (2, 3, 1, 0))  # OIHW -> HWIO
    k = w.shape[0]
    y = jax.lax.conv_general_dilated(x, w, (stride, stride), [(k // 2, k // 2)] * 2,
                                     dimension_numbers=("NHWC", "HWIO", "NHWC"))
    return y + p[n + ".b"]


def _sep_conv(p, n, x, stride):
    """A sepM layer: the depthwise 3x3 as 9 shifted multiply-adds over the input repeated M
    times per channel (channel c*M + r is filter r of input channel c, as ONNX's group = cin
    orders them), then the 1x1 as a matmul, plus the bias. Not XLA's grouped conv, whose CPU
    backward costs more than a dense 3x3 of 9x the MACs (see LAYERS); these are elementwise."""
    import jax.numpy as jnp

    y = _depthwise(p[n + "_dw.w"], x, stride)
    return jnp.einsum("bhwc,oc->bhwo", y, p[n + "_pw.w"][:, :, 0, 0]) + p[n + ".b"]


def _depthwise(dw, x, stride):
    """The depthwise half of a sepM layer: weights [cin*M, 1, k, k] on NHWC `x`, 'same' padding."""
    import jax.numpy as jnp

    m = dw.shape[0] // x.shape[-1]
    if m > 1:
        x = jnp.repeat(x, m, axis=-1)
    k = dw.shape[-1]
    h = (x.shape[1] - 1) // stride + 1
    wd = (x.shape[2] - 1) // stride + 1
    xp = jnp.pad(x, ((0, 0), (k // 2, k // 2), (k // 2, k // 2), (0, 0)))
    y = 0.0
    for i in range(k):
        for j in range(k):
            y = y + xp[:, i:i + stride * (h - 1) + 1:stride, j:j + stride * (wd - 1) + 1:stride] * dw[:, 0, i, j]
    return y


def trunk(p, x, record=None):
    """The encoder-decoder up to the heads: x [B,1,S,S] (NCHW) -> features [B,W,W,16] (NHWC),
    the input of every head. With a dict `record`, each layer's input and output before its
    ReLU (NHWC) go into record[name] (derive's layer-wise fit)."""
    import jax
    import jax.numpy as jnp

    relu = jax.nn.relu

    def conv(n, x, stride=1):
        y = _conv(p, n, x, stride)
        if record is not None:
            record[n] = (x, y)
        return y

    def up(x):
        return jnp.repeat(jnp.repeat(x, 2, axis=1), 2, axis=2)

    x = jnp.transpose(x, (0, 2, 3, 1))
    x = relu(conv("stem0", x, 2))
    s64 = relu(conv("stem1", x, 2))
    x = relu(conv("down32", s64, 2))
    s32 = relu(conv("e32", x))
    s16 = relu(conv("down16", s32, 2))
    x = relu(conv("down8", s16, 2))
    x = relu(conv("e8", x))
    x = relu(conv("d16", up(relu(conv("lat8", x))) + s16))
    x = relu(conv("d32", up(relu(conv("lat16", x))) + s32))
    return relu(conv("d64", up(relu(conv("lat32", x))) + s64))


def readout_weights(p, feats):
    """Heatmaps [B,J,W,W] and their read-out weights softmax(BETA * heatmap) [B,J,W*W]."""
    import jax
    import jax.numpy as jnp

    hm = jnp.transpose(_conv(p, "head_hm", feats), (0, 3, 1, 2))
    B = hm.shape[0]
    return hm, jax.nn.softmax(BETA * hm.reshape(B, J, W * W), axis=-1)


def forward_all(p, x):
    """forward's three outputs, then the visibility logit [B,J] read out at the predicted heatmap
    (None without a visibility head). The read-out weights are held constant for its gradient
    (stop_gradient), so the visibility loss never moves the heatmaps directly."""
    import jax
    import jax.numpy as jnp

    feats = trunk(p, x)
    hm, wts = readout_weights(p, feats)
    B = hm.shape[0]
    dmap = jnp.transpose(_conv(p, "head_depth", feats), (0, 3, 1, 2)) + DEPTH_OFFSET
    depth = (wts * dmap.reshape(B, J, W * W)).sum(-1)
    vis = None
    if "head_vis.w" in p:
        vmap = jnp.transpose(_conv(p, "head_vis", feats), (0, 3, 1, 2))
        vis = (jax.lax.stop_gradient(wts) * vmap.reshape(B, J, W * W)).sum(-1)
    return hm, depth, dmap, vis


def pooled_features(p, x):
    """Per joint, the features read out at the predicted heatmap: [B,J,16],
    sum_p softmax(BETA * heatmap_j)_p * features_p (the visibility head is linear in them:
    its logit is w_j . pooled_j + b_j, which is what `fit-vis` fits), and each heatmap's peak
    [B,J] (the raw confidence, to compare with)."""
    import jax.numpy as jnp

    feats = trunk(p, x)
    hm, wts = readout_weights(p, feats)
    B = feats.shape[0]
    pooled = jnp.einsum("bjp,bpc->bjc", wts, feats.reshape(B, W * W, feats.shape[-1]))
    return pooled, hm.max(axis=(2, 3))


# ---------------------------------------------------------------- data
def split_toml_clips(path="models/train/split.toml"):
    names = set()
    for line in open(path):
        line = line.strip()
        if line.startswith("clip = "):
            names.add(os.path.basename(json.loads(line.split("=", 1)[1].strip())))
    return names


def split_of(shard, test_names):
    if shard["clip"] in test_names:
        return "test"
    return "val" if shard["split"] == "val" else "train"


def split_dirs(data, split):
    """(shard directory, shard entry) of every shard of `split`, in the index's order."""
    index = json.load(open(os.path.join(data, "dataset.json")))
    test_names = split_toml_clips()
    return [(os.path.join(data, s["dir"]), s) for s in index["shards"]
            if split_of(s, test_names) == split]


def load_visibility(data, split, stride=1):
    """visibility.npy of `split`, in load_split's frame order (docs/dataset.md: 0 visible,
    1 hidden by the body, 2 outside the image, 3 hidden by a room object)."""
    return np.concatenate([np.load(os.path.join(d, "visibility.npy"))[::stride]
                           for d, _ in split_dirs(data, split)])


def load_tilt(data, split, stride=1):
    """tilt_deg.npy of `split` (the body's tilt from upright, degrees; written by
    models/train/tilt_labels.py), in load_split's frame order."""
    parts = []
    for d, s in split_dirs(data, split):
        f = os.path.join(d, "tilt_deg.npy")
        if not os.path.exists(f):
            sys.exit(f"{f}: no tilt labels (run python3 models/train/tilt_labels.py --data {data})")
        parts.append(np.load(f)[::stride])
    return np.concatenate(parts)


def load_split(data, split, stride=1):
    imgs, uvs, depths, clips = [], [], [], []
    for d, s in split_dirs(data, split):
        imgs.append(np.load(os.path.join(d, "images.npy"))[::stride])
        uvs.append(np.load(os.path.join(d, "joints_px.npy"))[::stride])
        depths.append(np.load(os.path.join(d, "depth_m.npy"))[::stride])
        clips += [s["clip"]] * len(imgs[-1])
    if not imgs:
        sys.exit(f"{data}: no {split} shard")
    return np.concatenate(imgs), np.concatenate(uvs), np.concatenate(depths), clips


def targets(uv, amp=None):
    """uv [B,J,2] crop px (NaN = not projected) -> heatmaps [B,J,W,W] f32; with amp [B,J],
    each Gaussian's peak is amp instead of 1 (`train --hidden-peak`)."""
    h = (uv + 0.5) / 4.0 - 0.5
    g = np.arange(W, dtype=np.float32)
    dx = g[None, None, :] - h[..., 0:1]
    dy = g[None, None, :] - h[..., 1:2]
    gx = np.exp(-dx * dx / (2 * SIGMA**2))
    gy = np.exp(-dy * dy / (2 * SIGMA**2))
    t = gy[..., :, None] * gx[..., None, :]
    if amp is not None:
        t = t * amp[..., None, None]
    return np.nan_to_num(t, nan=0.0).astype(np.float32)


# Mo2Cap2 order with left and right exchanged (neck stays; shoulder..wrist, hip..toe swap)
MIRROR = [0, 4, 5, 6, 1, 2, 3, 11, 12, 13, 14, 7, 8, 9, 10]


def mirror_half(img_u8, uv, depth, rng, *per_joint):
    """Mirrors each sample with probability 1/2: the image left-right about the crop centre, u
    to S - u, left and right joints exchanged. Valid because the crop is centred on the
    fisheye's distortion centre and the projection is radial (the calibration's affine part is
    within 0.04 % of identity), so a mirrored view is the view of the mirrored body; depths are
    distances from the camera centre and do not change."""
    flip = rng.random(img_u8.shape[0]) < 0.5
    img, uv, depth = img_u8.copy(), uv.copy(), depth.copy()
    # the distortion centre is at crop coordinate S/2 and pixel i samples coordinate i
    # (camera::CropMap), so column i comes from column S - i; column 0 would come from column S,
    # outside the crop (and the image circle): black
    m = np.zeros_like(img[flip])
    m[:, :, 1:] = img[flip][:, :, :0:-1]
    img[flip] = m
    m = uv[flip][:, MIRROR]
    m[..., 0] = S - m[..., 0]
    uv[flip] = m
    depth[flip] = depth[flip][:, MIRROR]
    # further [B, J] arrays (target peaks, visibility labels) follow their joints; None passes
    out = []
    for a in per_joint:
        if a is not None:
            a = a.copy()
            a[flip] = a[flip][:, MIRROR]
        out.append(a)
    return (img, uv, depth, *out)


def roll_half(img_u8, uv, rng, max_deg):
    """Rolls each sample with probability 1/2 by an angle uniform in +-max_deg about the crop
    centre: the view of a head tilted about the camera's optical axis (the projection is radial
    about the distortion centre, as for `mirror_half`). Bilinear resampling; the image circle
    maps onto itself; uv rotates with it, depths do not change."""
    img, uv = img_u8.copy(), uv.copy()
    c = S / 2.0
    g = np.arange(S, dtype=np.float32) - c
    gx, gy = np.meshgrid(g, g)
    for b in np.nonzero(rng.random(img.shape[0]) < 0.5)[0]:
        th = np.deg2rad(rng.uniform(-max_deg, max_deg))
        co, si = np.cos(th), np.sin(th)
        # output pixel p samples the source at c + R(-th) (p - c)
        sx = co * gx + si * gy + c
        sy = -si * gx + co * gy + c
        x0, y0 = np.floor(sx).astype(int), np.floor(sy).astype(int)
        fx, fy = sx - x0, sy - y0
        src = np.pad(img_u8[b].astype(np.float32), 1)  # zeros outside: black, like the circle's rim

        def at(yy, xx):
            return src[np.clip(yy, -1, S) + 1, np.clip(xx, -1, S) + 1]

        v = ((1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x0 + 1))
             + fy * ((1 - fx) * at(y0 + 1, x0) + fx * at(y0 + 1, x0 + 1)))
        img[b] = np.clip(np.rint(v), 0, 255).astype(np.uint8)
        du, dv = uv[b, :, 0] - c, uv[b, :, 1] - c
        uv[b, :, 0] = co * du - si * dv + c
        uv[b, :, 1] = si * du + co * dv + c
    return img, uv


def augment(img_u8, rng):
    """Photometric only (the geometry is the calibration's): gain, gamma, sensor noise."""
    x = img_u8.astype(np.float32) / 255.0
    B = x.shape[0]
    gain = rng.uniform(0.6, 1.4, (B, 1, 1))
    gamma = np.exp(rng.uniform(np.log(0.7), np.log(1.4), (B, 1, 1)))
    noise = rng.uniform(0.0, 0.03, (B, 1, 1))
    mask = (img_u8 > 0)
    x = np.clip(gain * x**gamma + noise * rng.standard_normal(x.shape), 0.0, 1.0) * mask
    return x[:, None].astype(np.float32)


# ---------------------------------------------------------------- evaluation (numpy side)
def decode_argmax(hm):
    """hm [B,J,W,W] -> crop px [B,J,2] (argmax + quadratic subpixel), peak value [B,J]."""
    B = hm.shape[0]
    flat = hm.reshape(B, J, -1)
    i = flat.argmax(-1)
    r, c = i // W, i % W
    peak = np.take_along_axis(flat, i[..., None], -1)[..., 0]

    def off(a, b, m):
        den = a - 2 * m + b
        return np.where(np.abs(den) > 1e-9, np.clip(0.5 * (a - b) / den, -0.5, 0.5), 0.0)

    bi, ji = np.meshgrid(np.arange(B), np.arange(J), indexing="ij")
    cl, cr = np.clip(c - 1, 0, W - 1), np.clip(c + 1, 0, W - 1)
    ru, rd = np.clip(r - 1, 0, W - 1), np.clip(r + 1, 0, W - 1)
    dx = off(hm[bi, ji, r, cl], hm[bi, ji, r, cr], peak)
    dy = off(hm[bi, ji, ru, c], hm[bi, ji, rd, c], peak)
    hx, hy = c + dx, r + dy
    return np.stack([(hx + 0.5) * 4 - 0.5, (hy + 0.5) * 4 - 0.5], -1), peak


def auroc(s, y):
    """P(score of a positive > score of a negative), ties counting one half; y in {0, 1}."""
    o = np.argsort(s, kind="stable")
    r = np.empty(len(s))
    r[o] = np.arange(1, len(s) + 1)
    _, inv, cnt = np.unique(s, return_inverse=True, return_counts=True)
    r = (np.bincount(inv, weights=r) / cnt)[inv]  # average ranks of ties
    n1 = y.sum()
    n0 = len(y) - n1
    return float((r[y == 1].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def auroc_visible(score, codes):
    """AUROC of `score` [N,J] separating visible joints (code 0) from joints hidden by the body or
    a room object (codes 1, 3); joints outside the image are left out."""
    s, c = score.ravel(), codes.ravel()
    keep = (c == 0) | (c == 1) | (c == 3)
    if (c[keep] == 0).all() or (c[keep] != 0).all():
        return float("nan")
    return auroc(s[keep], (c[keep] == 0).astype(float))


def pck_2d(pred_px, uv, thr_px=10.0):
    ok = np.isfinite(uv[..., 0])
    err = np.linalg.norm(pred_px - np.nan_to_num(uv), axis=-1)
    return float(((err < thr_px) & ok).sum() / ok.sum()), float(np.median(err[ok]))


# ---------------------------------------------------------------- train
def train(args):
    import jax
    import jax.numpy as jnp
    import optax

    os.makedirs(args.run, exist_ok=True)
    log(f"loading {args.data}")
    x, uv, dep, _ = load_split(args.data, "train")
    xv, uvv, depv, _ = load_split(args.data, "val", stride=4)
    n = x.shape[0]
    vis_on = args.vis_weight > 0
    shapes = init_params(0, args.arch)
    n_macs = macs(init_vis(shapes, 0) if vis_on else shapes)
    log(f"{n} train frames, {xv.shape[0]} val frames (every 4th); arch {args.arch}, "
        f"{n_macs / 1e9:.3f} GMAC/frame")
    amp_all = None
    if args.hidden_peak != 1.0:
        # issue 18 item 5: a hidden joint's target peak is lower, so the peak (the confidence
        # before calibration) says "hidden" while the argmax still says where
        hidden = np.isin(load_visibility(args.data, "train"), (1, 3))
        amp_all = np.where(hidden, np.float32(args.hidden_peak), np.float32(1.0))
        log(f"hidden joints ({hidden.mean() * 100:.1f} % of the train joints) peak at {args.hidden_peak}")
    vis_all = visv = None
    if vis_on:
        # issue 18 item 5: the visibility head's target is 1 for a visible joint (code 0), 0 for
        # one hidden by the body or a room object or outside the image (codes 1, 3, 2)
        vis_all = (load_visibility(args.data, "train") == 0).astype(np.float32)
        visv = load_visibility(args.data, "val", stride=4)
        log(f"visibility head, loss weight {args.vis_weight}: {vis_all.mean() * 100:.1f} % of the "
            f"train joints visible")
    draw_p = None
    if args.tilt_oversample != 1.0:
        # issue 18 item 1: frames with the body past tilt_past deg from upright (90: cartwheels,
        # handstands, lying) are drawn tilt_oversample times as often as the others
        tilt = load_tilt(args.data, "train")
        far = tilt >= args.tilt_past
        w = np.where(far, args.tilt_oversample, 1.0)
        draw_p = w / w.sum()
        log(f"{far.mean() * 100:.1f} % of the train frames past {args.tilt_past} deg, drawn "
            f"{args.tilt_oversample}x as often: {draw_p[far].sum() * 100:.1f} % of draws")
    sched = optax.warmup_cosine_decay_schedule(0.0, args.lr, min(300, args.steps // 20), args.steps,
                                               args.lr * 0.02)
    opt = optax.adam(sched)
    cfg = dict(data=os.path.abspath(args.data), steps=args.steps, seed=args.seed, batch=args.batch,
               lr=args.lr, n_train=int(n), macs=n_macs, depth_weight=args.depth_weight,
               init=args.init and os.path.abspath(args.init), mirror=args.mirror)
    if args.arch != "v1":  # (absent for v1, so runs saved before the option still resume)
        cfg["arch"] = args.arch
    if args.roll:  # (absent when off, so runs saved before the option still resume)
        cfg["roll"] = args.roll
    if args.hidden_peak != 1.0:  # (likewise)
        cfg["hidden_peak"] = args.hidden_peak
    if vis_on:  # (likewise)
        cfg["vis_weight"] = args.vis_weight
    if args.tilt_oversample != 1.0:  # (likewise)
        cfg["tilt_oversample"] = args.tilt_oversample
        if args.tilt_past != 90.0:  # (likewise)
            cfg["tilt_past"] = args.tilt_past
    ckpt = os.path.join(args.run, "ckpt.pkl")
    base, base_command = None, ""
    if args.init and args.init.endswith(".onnx"):
        # a shipped f32 model: its initializers are the trained parameters, written verbatim by
        # build_onnx (same names, OIHW), so this starts from exactly the run that exported it
        base = dict(params=params_from_onnx(args.init), step=f"sha256 {sha256(args.init)}",
                    command="")
        base_command = onnx_provenance(args.init) + "; "
    elif args.init:
        base = pickle.load(open(os.path.join(args.init, "ckpt.pkl"), "rb"))
        base_command = base["command"] + "; "
    if os.path.exists(ckpt):
        st = pickle.load(open(ckpt, "rb"))
        if st["cfg"] != cfg:
            sys.exit(f"{ckpt}: saved with another configuration {st['cfg']}, asked {cfg}")
        params = jax.tree_util.tree_map(jnp.asarray, st["params"])
        ostate = jax.tree_util.tree_map(jnp.asarray, st["opt"])
        step0, secs0, hist = st["step"], st["train_seconds"], st["history"]
        log(f"resumed {ckpt} at step {step0}")
    else:
        if args.init:
            # stage 2: start from another run's weights (fresh optimizer and schedule)
            init_p = base["params"]
            if arch_of(init_p) != args.arch:
                init_p = to_arch(init_p, args.arch)
                log(f"{args.init} ({arch_of(base['params'])}) derived to arch {args.arch} (to_arch)")
            if vis_on and "head_vis.w" not in init_p:
                init_p = init_vis(init_p, args.seed)
                log("visibility head added, initialised at the prior")
            params = jax.tree_util.tree_map(jnp.asarray, init_p)
            log(f"initialised from {args.init} (step {base['step']})")

        else:
            init_p = init_params(args.seed, args.arch)
            params = jax.tree_util.tree_map(jnp.asarray, init_vis(init_p, args.seed) if vis_on else init_p)
        ostate = opt.init(params)
        step0, secs0, hist = 0, 0.0, []

    command = base_command + "python " + " ".join([RECIPE] + sys.argv[1:])

    def loss_fn(p, xb, tb, db, vb):
        hm, _, dmap, vis = forward_all(p, xb)
        # foreground-weighted squared error: without the weight the net sits for thousands of
        # steps at the all-zero output (the background is 99.5 % of the cells)
        lh = ((1.0 + FG_WEIGHT * tb) * (hm - tb) ** 2).sum((2, 3)).mean()
        wsum = tb.sum((2, 3))
        wn = tb / jnp.maximum(wsum, 1e-6)[..., None, None]
        d_at_true = (wn * dmap).sum((2, 3))
        valid = (wsum > 1e-3)
        ld = (jnp.abs(d_at_true - db) * valid).sum() / jnp.maximum(valid.sum(), 1)
        lv = 0.0
        if vis is not None:
            lv = optax.sigmoid_binary_cross_entropy(vis, vb).mean()
        return lh + args.depth_weight * ld + args.vis_weight * lv, (lh, ld, lv)

    @jax.jit
    def step(p, s, xb, tb, db, vb):
        (l, aux), g = jax.value_and_grad(loss_fn, has_aux=True)(p, xb, tb, db, vb)
        u, s = opt.update(g, s, p)
        return optax.apply_updates(p, u), s, l, aux

    @jax.jit
    def predict(p, xb):
        hm, d, _, vis = forward_all(p, xb)
        return hm, d, (jnp.zeros_like(d) if vis is None else jax.nn.sigmoid(vis))

    def evaluate(p):
        pxs, ds, vs = [], [], []
        for i in range(0, len(xv), 32):
            hm, d, v = predict(p, xv[i:i + 32, None].astype(np.float32) / 255.0)
            pxs.append(decode_argmax(np.asarray(hm))[0])
            ds.append(np.asarray(d))
            vs.append(np.asarray(v))
        px, d = np.concatenate(pxs), np.concatenate(ds)
        pck, med = pck_2d(px, uvv)
        auc = auroc_visible(np.concatenate(vs), visv) if vis_on else None
        return pck, med, float(np.abs(d - depv).mean() * 1000), auc

    t0 = time.time()
    acc = [0.0, 0.0, 0.0, 0.0]
    for it in range(step0, args.steps):
        rng = np.random.default_rng([args.seed, it])
        # (the uniform draw stays as it was, so runs without the option are unchanged)
        idx = rng.integers(0, n, args.batch) if draw_p is None else rng.choice(n, args.batch, p=draw_p)
        xb, uvb, db = x[idx], uv[idx], dep[idx]
        ab = None if amp_all is None else amp_all[idx]
        vb = np.ones((args.batch, J), np.float32) if vis_all is None else vis_all[idx]
        if args.mirror:
            xb, uvb, db, ab, vb = mirror_half(xb, uvb, db, rng, ab, vb)
        if args.roll:
            xb, uvb = roll_half(xb, uvb, rng, args.roll)
        xb = augment(xb, rng)
        params, ostate, l, (lh, ld, lv) = step(params, ostate, xb, targets(uvb, ab), db, vb)
        acc[0] += float(l); acc[1] += float(lh); acc[2] += float(ld); acc[3] += float(lv)
        done = it + 1
        if done % args.log_every == 0:
            m = args.log_every
            el = time.time() - t0
            rate = (done - step0) * args.batch / el
            eta = (args.steps - done) * args.batch / rate
            log(f"step {done}/{args.steps} loss {acc[0] / m:.3f} heatmap {acc[1] / m:.3f} "
                f"depth {acc[2] / m * 1000:.1f} mm" + (f" visibility {acc[3] / m:.3f}" if vis_on else "")
                + f" | {rate:.1f} img/s, eta {eta / 60:.1f} min")
            acc = [0.0, 0.0, 0.0, 0.0]
        last = done == args.steps
        if done % args.ckpt_every == 0 or last:
            pck, med, dmae, auc = evaluate(params)
            hist.append(dict(step=done, val_pck10=pck, val_median_px=med, val_depth_mae_mm=dmae))
            if auc is not None:
                hist[-1]["val_vis_auroc"] = auc
            log(f"  val: PCK@10px {pck * 100:.1f} %, median 2D error {med:.2f} px, depth MAE {dmae:.1f} mm"
                + (f", visibility AUROC {auc:.3f}" if auc is not None else ""))
            with open(ckpt + ".tmp", "wb") as f:
                pickle.dump({"cfg": cfg, "step": done, "history": hist,
                             "params": jax.tree_util.tree_map(np.asarray, params),
                             "opt": jax.tree_util.tree_map(np.asarray, ostate),
                             "command": command,
                             "train_seconds": secs0 + time.time() - t0}, f)
            os.replace(ckpt + ".tmp", ckpt)
            secs0, t0, step0 = secs0 + time.time() - t0, time.time(), done
    log("done")


def fit_vis(args):
    """The visibility head on a frozen network (issue 18 item 5): every other weight of --init is
    kept bit for bit, so its heatmaps and depths, and everything measured on them, stay as they
    are. With the rest frozen the head's logit is linear in the pooled features
    (`pooled_features`), so training it is 15 logistic regressions of 17 parameters each
    (16 weights and a bias per joint), solved exactly by Newton's method (IRLS) in float64 with
    an L2 penalty of --l2 on the weights: deterministic, no seed, no learning rate. Targets as
    `train --vis-weight`: 1 for a visible joint (code 0), 0 for one hidden by the body or a room
    object or outside the image. Writes RUN/ckpt.pkl (the params with `head_vis`), which `export`
    reads like a trained run's."""
    import jax

    t0 = time.time()
    os.makedirs(args.run, exist_ok=True)
    p = params_from_onnx(args.init)
    f = jax.jit(lambda x: pooled_features(p, x))

    def features(data, split, stride):
        shards = split_dirs(data, split)
        if not shards:
            sys.exit(f"{data}: no {split} shard")
        fs, pk, cs = [], [], []
        for i, (d, _) in enumerate(shards):
            imgs = np.load(os.path.join(d, "images.npy"))[::stride]
            cs.append(np.load(os.path.join(d, "visibility.npy"))[::stride])
            for k in range(0, len(imgs), 64):
                a, b = f(imgs[k:k + 64][:, None].astype(np.float32) / 255.0)
                fs.append(np.asarray(a)); pk.append(np.asarray(b))
            if (i + 1) % 25 == 0 or i + 1 == len(shards):
                log(f"{data} {split}: {i + 1}/{len(shards)} shards, {sum(len(c) for c in cs)} frames "
                    f"({time.time() - t0:.0f} s)")
        return np.concatenate(fs).astype(np.float64), np.concatenate(pk), np.concatenate(cs)

    parts = [features(d, "train", args.stride) for d in args.data]
    F = np.concatenate([q[0] for q in parts])
    y = np.concatenate([q[2] for q in parts]) == 0
    n, _, c = F.shape
    log(f"{n} train frames; {y.mean() * 100:.1f} % of the joints visible")
    w = np.zeros((J, c)); b = np.zeros(J)
    for j in range(J):
        X = np.concatenate([F[:, j], np.ones((n, 1))], axis=1)
        t = y[:, j].astype(np.float64)
        beta = np.zeros(c + 1)
        beta[-1] = np.log((t.mean() + 1e-3) / (1 - t.mean() + 1e-3))
        reg = np.full(c + 1, args.l2); reg[-1] = 0.0
        def objective(beta):
            z = X @ beta
            return float(np.mean(np.logaddexp(0, z) - t * z) + 0.5 * (reg * beta * beta).sum())

        for it in range(100):
            z = X @ beta
            s = 1.0 / (1.0 + np.exp(-z))
            g = X.T @ (s - t) / n + reg * beta
            H = (X * (s * (1 - s))[:, None]).T @ X / n + np.diag(reg)
            step = np.linalg.solve(H, g)
            # damped Newton: halve the step until the objective does not rise (a joint that is
            # nearly always visible, the neck, is close to separable and a full step overshoots)
            o0, k = objective(beta), 1.0
            while objective(beta - k * step) > o0 and k > 1e-6:
                k *= 0.5
            beta -= k * step
            if np.abs(k * step).max() < 1e-9:
                break
        z = X @ beta
        loss = float(np.mean(np.logaddexp(0, z) - t * z))
        log(f"  {JOINTS[j]:10s}: {it + 1} Newton steps, cross-entropy {loss:.4f} "
            f"(prior {float(-(t.mean() * np.log(t.mean()) + (1 - t.mean()) * np.log(1 - t.mean()))):.4f})")
        w[j], b[j] = beta[:-1], beta[-1]
    head = {"head_vis.w": w.astype(np.float32).reshape(J, c, 1, 1), "head_vis.b": b.astype(np.float32)}
    hist = []
    for d in args.data:
        Fv, pv, cv = features(d, "val", args.val_stride)
        pvis = 1.0 / (1.0 + np.exp(-(np.einsum("njc,jc->nj", Fv, w) + b)))
        r = dict(data=os.path.abspath(d), val_frames=int(len(cv)),
                 auroc_body_head=auroc_visible(np.where(cv == 3, np.nan, pvis), np.where(cv == 3, 2, cv)),
                 auroc_body_peak=auroc_visible(np.where(cv == 3, np.nan, pv), np.where(cv == 3, 2, cv)),
                 mean_p_visible={str(k): float(pvis[cv == k].mean()) for k in range(4) if (cv == k).any()})
        if (cv == 3).any():
            r["auroc_room_head"] = auroc_visible(np.where(cv == 1, np.nan, pvis), np.where(cv == 1, 2, cv))
            r["auroc_room_peak"] = auroc_visible(np.where(cv == 1, np.nan, pv), np.where(cv == 1, 2, cv))
        hist.append(r)
        log(f"{d} val ({len(cv)} frames): " + json.dumps({k: v for k, v in r.items() if k != "data"}))
    base = manifest_entry(args.init)
    sets = []
    for d in args.data:
        ix = json.load(open(os.path.join(d, "dataset.json")))
        sets.append(f"{os.path.basename(os.path.normpath(d))} (seed {ix['seed']}, "
                    f"{ix['frames_per_clip']} frames per clip, {ix['variants']} variants"
                    + (f", desks in {ix['desks']['fraction']:.0%} of the frames" if ix.get("desks") else "") + ")")
    cfg = dict(data=os.path.abspath(args.data[0]), all_data=[os.path.abspath(d) for d in args.data],
               init=os.path.abspath(args.init), stride=args.stride, l2=args.l2, seed=0, batch=0,
               n_train=int(n), macs=macs(init_vis(p, 0)), fit="frozen network, visibility head by IRLS",
               head_fit=dict(sets=sets, frames=int(n), stride=args.stride,
                             network_data=base and base.get("data"), network_seed=base and base.get("seed")))
    command = (onnx_provenance(args.init) + "; python " + " ".join([RECIPE] + sys.argv[1:]))
    with open(os.path.join(args.run, "ckpt.pkl.tmp"), "wb") as fh:
        pickle.dump({"cfg": cfg, "step": 0, "history": hist, "params": {**p, **head}, "opt": None,
                     "command": command, "train_seconds": time.time() - t0}, fh)
    os.replace(os.path.join(args.run, "ckpt.pkl.tmp"), os.path.join(args.run, "ckpt.pkl"))
    log(f"wrote {args.run}/ckpt.pkl ({time.time() - t0:.0f} s)")


def manifest_entry(path, manifest="models/manifest.toml"):
    """The manifest entry of the file with `path`'s sha256, or None."""
    import tomllib

    h = sha256(path)
    try:
        arts = tomllib.load(open(manifest, "rb")).get("artifact", [])
    except OSError:
        arts = []
    return next((a for a in arts if a.get("sha256") == h), None)


def onnx_provenance(path, manifest="models/manifest.toml"):
    """How an f32 ONNX given to --init was made: its manifest entry's `how` (found by sha256,
    so it is the recipe of exactly these weights), or a note naming the file and hash."""
    h = sha256(path)
    a = manifest_entry(path, manifest)
    if a is not None:
        return f"{a['how']} (-> {a['path']}, sha256 {h})"
    return f"(weights of {path}, sha256 {h}, not in {manifest})"


def params_from_onnx(path):
    """The parameters of a model written by build_onnx, read back from its initializers."""
    import onnx
    from onnx import numpy_helper

    inits = {t.name: numpy_helper.to_array(t) for t in onnx.load(path).graph.initializer}
    arch = arch_of(inits)
    if arch is None:
        shapes = {n: np.shape(inits.get(n + ".w")) for n, *_ in LAYERS}
        sys.exit(f"{path}: its conv weights {shapes} match no arch of {ARCH_NAMES}: not this network")
    p = {}
    for k, v in init_params(0, arch).items():
        if inits[k].shape != v.shape or inits[k].dtype != np.float32:
            sys.exit(f"{path}: no float32 initializer {k} of shape {v.shape}: not this network")
        p[k] = inits[k]
    return p


# ---------------------------------------------------------------- export
def build_onnx(p):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    inits, nodes = [], []

    def init(name, arr):
        inits.append(numpy_helper.from_array(np.asarray(arr), name))
        return name

    def conv(n, x, stride=1):
        if n + "_dw.w" in p:  # a sepM layer: depthwise (group = cin), then 1x1 with the bias
            dw = np.asarray(p[n + "_dw.w"])
            k = dw.shape[-1]
            nodes.append(helper.make_node("Conv", [x, init(n + "_dw.w", dw)], [n + "_dw_out"],
                                          name=n + "_dw", kernel_shape=[k, k],
                                          strides=[stride, stride], pads=[k // 2] * 4,
                                          group=CIN[n]))
            pw = np.asarray(p[n + "_pw.w"])
            nodes.append(helper.make_node("Conv", [n + "_dw_out", init(n + "_pw.w", pw),
                                                   init(n + ".b", p[n + ".b"])],
                                          [n + "_out"], name=n, kernel_shape=[1, 1]))
            return n + "_out"
        w = np.asarray(p[n + ".w"])
        k = w.shape[-1]
        out = n + "_out"
        nodes.append(helper.make_node("Conv", [x, init(n + ".w", w), init(n + ".b", p[n + ".b"])],
                                      [out], name=n, kernel_shape=[k, k], strides=[stride, stride],
                                      pads=[k // 2] * 4))
        return out

    def op(kind, ins, name, **kw):
        nodes.append(helper.make_node(kind, ins, [name], name=name, **kw))
        return name

    def relu(x):
        return op("Relu", [x], x + "_relu")

    scales = init("up_scales", np.array([1, 1, 2, 2], np.float32))

    def up(x):
        return op("Resize", [x, "", scales], x + "_up", mode="nearest",
                  coordinate_transformation_mode="asymmetric", nearest_mode="floor")

    def add(a, b, name):
        return op("Add", [a, b], name)

    x = relu(conv("stem0", "image", 2))
    s64 = relu(conv("stem1", x, 2))
    x = relu(conv("down32", s64, 2))
    s32 = relu(conv("e32", x))
    s16 = relu(conv("down16", s32, 2))
    x = relu(conv("down8", s16, 2))
    x = relu(conv("e8", x))
    x = relu(conv("d16", add(up(relu(conv("lat8", x))), s16, "skip16")))
    x = relu(conv("d32", add(up(relu(conv("lat16", x))), s32, "skip32")))
    x = relu(conv("d64", add(up(relu(conv("lat32", x))), s64, "skip64")))
    hm_raw = conv("head_hm", x)
    nodes.append(helper.make_node("Identity", [hm_raw], ["heatmaps"], name="heatmaps_out"))
    dmap = op("Add", [conv("head_depth", x), init("depth_offset", np.array(DEPTH_OFFSET, np.float32))],
              "depth_map")
    flat_shape = init("flat_shape", np.array([1, J, W * W], np.int64))
    hm_flat = op("Reshape", [hm_raw, flat_shape], "hm_flat")
    logits = op("Mul", [hm_flat, init("beta", np.array(BETA, np.float32))], "hm_logits")
    wts = op("Softmax", [logits], "hm_softmax", axis=-1)
    d_flat = op("Reshape", [dmap, flat_shape], "depth_flat")
    prod = op("Mul", [wts, d_flat], "depth_weighted")
    nodes.append(helper.make_node("ReduceSum", [prod, init("axes_last", np.array([-1], np.int64))],
                                  ["depth"], name="depth_readout", keepdims=0))
    outputs = [helper.make_tensor_value_info("heatmaps", TensorProto.FLOAT, [1, J, W, W]),
               helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, J])]
    if "head_vis.w" in p:
        # a third output the device runner ignores unless it asks for it (ARCHITECTURE.md,
        # Contracts: outputs are found by name)
        v_flat = op("Reshape", [conv("head_vis", x), flat_shape], "vis_flat")
        vprod = op("Mul", [wts, v_flat], "vis_weighted")
        nodes.append(helper.make_node("ReduceSum", [vprod, "axes_last"], ["vis_logit"],
                                      name="vis_readout", keepdims=0))
        nodes.append(helper.make_node("Sigmoid", ["vis_logit"], ["visibility"], name="visibility_out"))
        outputs.append(helper.make_tensor_value_info("visibility", TensorProto.FLOAT, [1, J]))
    graph = helper.make_graph(
        nodes, "egopose_local_pose",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 1, S, S])], outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)],
                              producer_name="egopose models/train/train_local.py")
    model.ir_version = 9
    onnx.checker.check_model(model, full_check=True)
    return model


class Reader:
    """Calibration frames for static quantization (training images, no augmentation)."""

    def __init__(self, imgs):
        self.it = iter(imgs)

    def get_next(self):
        x = next(self.it, None)
        return None if x is None else {"image": x[None, None].astype(np.float32) / 255.0}

    def rewind(self):
        pass


# The int8 layout: QOperator (QLinearConv, which tract runs in integer arithmetic; QDQ models run
# in f32 inside tract), u8 activations, weights per tensor. The weights' type is the lever tract
# cares about (`egopose local time`, one core of the AVX2 build machine, shipped weights):
#   u8 weights (zero point != 0):          32.5 ms per run; tract adds a sum over every im2col
#                                          column (QSumB) and its correction to each conv;
#   s8 symmetric weights (zero point 0):   24.4 ms; those terms vanish;
#   s8 per channel:                        38.7 ms; tract subtracts per-channel terms again.
# onnxruntime on the same files: 4.50 / 3.47 / 3.51 ms. So the default is s8 per tensor. Its
# accuracy (tract, validation split, `egopose local eval --split val --precision int8`):
# PA-MPJPE 86.1 mm against f32's 86.0 (u8 weights: 86.8). onnxruntime's x86 u8 x s8 kernel
# saturates on it (a few cells of the first conv), so the int8 goldens come from the exact graph
# (layer_goldens). Reducing the weights to 7 bits (reduce_range) avoids that saturation but
# costs accuracy (validation PA-MPJPE 87.9 mm), and tract does not need it.
WEIGHT_TYPES = {"s8": "QInt8", "u8": "QUInt8"}
QUANT_LAYOUT = {
    "s8": "u8 activations, s8 symmetric weights per tensor (zero point 0)",
    "u8": "u8 activations, u8 weights per tensor",
}


def quantize(f32_path, int8_path, calib_imgs, weights="s8"):
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    quantize_static(f32_path, int8_path, Reader(calib_imgs), quant_format=QuantFormat.QOperator,
                    op_types_to_quantize=["Conv", "Relu"], per_channel=False,
                    activation_type=QuantType.QUInt8,
                    weight_type=getattr(QuantType, WEIGHT_TYPES[weights]),
                    calibrate_method=CalibrationMethod.MinMax,
                    extra_options={"WeightSymmetric": weights == "s8", "ActivationSymmetric": False})


def ops_of(path):
    import onnx

    m = onnx.load(path)
    return sorted({n.op_type for n in m.graph.node}), [o.domain for o in m.opset_import]


def output_steps(int8_path):
    """Quantization step of the dequantized heatmap and depth-map outputs."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load(int8_path)
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    prod = {o: n for n in m.graph.node for o in n.output}
    out = {}
    for name, target in (("heatmaps", "head_hm_out"), ("depth_map", "head_depth_out")):
        # DequantizeLinear(x_quantized, scale, zp) -> target (or feeding the Identity)
        for n in m.graph.node:
            if n.op_type == "DequantizeLinear" and (target in n.output or
                                                   any(target == o for o in n.output)):
                out[name] = float(inits[n.input[1]])
        if name not in out:
            node = prod.get(target)
            out[name] = None if node is None else node.op_type
    return out


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def layer_goldens(i8_path, image, goldens):
    """Per-layer int8 goldens: the exact uint8 input and output of every QLinearConv of
    `i8_path` on one frame (int8_parity.exact_graph: integer accumulators, f64 requantization),
    so a runtime can be checked layer by layer on identical inputs (end to end, a one-step
    rounding difference in one layer is amplified by the layers after it; tests/local.rs).
    The exact graph, not onnxruntime: onnxruntime's x86 u8 x s8 kernel saturates its 16-bit
    pair sums (VPMADDUBSW) where a 255 pixel meets a large weight, and was off the exact answer
    by up to 13 steps on 38 cells of the first conv of the s8 export; tract is exact there.
    onnxruntime still runs, and its disagreements with the exact graph are logged. Writes
    GOLDENS/int8_layers/<tensor>.npy and returns the layer list that golden.json carries as
    `int8_layers`."""
    import onnx
    import onnxruntime as ort
    from onnx import helper

    m = onnx.load(i8_path)
    convs = [n for n in m.graph.node if n.op_type == "QLinearConv"]
    want = sorted({t for n in convs for t in (n.input[0], n.output[0])})
    have = {o.name for o in m.graph.output}
    for t in want:
        if t not in have:
            m.graph.output.append(helper.make_empty_tensor_value_info(t))
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    # as written: no fusions, so every named tensor exists (the outputs are the same at every
    # optimisation level for this model)
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    sess = ort.InferenceSession(m.SerializeToString(), so, providers=["CPUExecutionProvider"])
    x = image[None, None].astype(np.float32) / 255.0
    ort_vals = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, {"image": x})))
    vals = exact_int8(i8_path, x)
    for t in want:
        off = int((ort_vals[t] != vals[t]).sum())
        if off:
            worst = int(np.abs(ort_vals[t].astype(np.int32) - vals[t].astype(np.int32)).max())
            log(f"int8 goldens: onnxruntime off the exact {t} on {off} cells, by up to {worst} steps")
    d = os.path.join(goldens, "int8_layers")
    os.makedirs(d, exist_ok=True)
    for t in want:
        assert vals[t].dtype == np.uint8, (t, vals[t].dtype)
        np.save(os.path.join(d, t + ".npy"), vals[t])
    return [dict(node=n.name, input=n.input[0], output=n.output[0],
                 input_shape=list(vals[n.input[0]].shape), output_shape=list(vals[n.output[0]].shape))
            for n in convs]


@functools.lru_cache(maxsize=2)
def _int8_graph(i8_path):
    """The int8 model and its initializers as arrays, loaded once per file."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load(i8_path)
    return m, {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}


def exact_int8(i8_path, x):
    """Every tensor of the int8 graph on input `x` [1, 1, S, S] (f32), computed exactly
    (models/train/int8_parity.py, exact_graph)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from int8_parity import exact_graph

    return exact_graph(*_int8_graph(i8_path), x)


def int8_goldens(i8_path, gin, goldens):
    """The per-layer int8 goldens (frame 1 of the golden frames); returns their golden.json
    entries."""
    return {"int8_layers_frame": 1, "int8_layers": layer_goldens(i8_path, gin[1], goldens)}


def calibration_frames(data):
    """The 64 calibration frames of static quantization: training frames, every 40th of each
    shard, a seeded permutation (the same frames for `export` and `requant`)."""
    tr, _, _, _ = load_split(data, "train", stride=40)
    return tr[np.random.default_rng(0).permutation(len(tr))[:64]]


def requant(args):
    """Re-quantizes the shipped f32 model (its bytes untouched) into OUT/pose_int8.onnx with the
    --weights layout; rewrites the int8 goldens on the committed golden frames, scores both
    precisions on the test split (onnxruntime) and writes RUN/requant.json for
    `update_manifest.py --local-int8 RUN`."""
    import onnxruntime as ort

    os.makedirs(args.run, exist_ok=True)
    os.makedirs(args.out, exist_ok=True)
    i8 = os.path.join(args.out, "pose_int8.onnx")
    f32_sha = sha256(args.f32)
    quantize(args.f32, i8, calibration_frames(args.data), args.weights)
    log(f"wrote {i8} ({os.path.getsize(i8)} B) from {args.f32} (sha256 {f32_sha[:12]}...), "
        f"{QUANT_LAYOUT[args.weights]}")
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    s32 = ort.InferenceSession(args.f32, so, providers=["CPUExecutionProvider"])
    s8 = ort.InferenceSession(i8, so, providers=["CPUExecutionProvider"])
    steps = output_steps(i8)
    meta_path = os.path.join(args.goldens, "golden.json")
    meta = json.load(open(meta_path))
    gin = np.load(os.path.join(args.goldens, "golden_input.npy"))
    xin = gin[:, None].astype(np.float32) / 255.0
    hms, ds = [], []
    for k in range(len(gin)):
        v = exact_int8(i8, xin[k:k + 1])
        hms.append(v["heatmaps"][0]); ds.append(v["depth"][0])
        hm, d = s8.run(["heatmaps", "depth"], {"image": xin[k:k + 1]})
        off = float(np.abs(hm[0] - hms[-1]).max()) / steps["heatmaps"]
        log(f"golden frame {k}: onnxruntime int8 vs the exact graph: heatmaps up to {off:.1f} steps, "
            f"depth {float(np.abs(d[0] - ds[-1]).max()):.2e} m")
    np.save(os.path.join(args.goldens, "golden_int8_heatmaps.npy"), np.stack(hms).astype(np.float32))
    np.save(os.path.join(args.goldens, "golden_int8_depth.npy"), np.stack(ds).astype(np.float32))
    meta.update(int8_heatmaps_step=steps["heatmaps"], int8_depth_step=steps["depth_map"],
                made_by="f32: onnxruntime " + ort.__version__ + ", " + RECIPE + " export; int8: the exact "
                        "int8 graph (int8_parity.exact_graph), " + RECIPE + " requant",
                **int8_goldens(i8, gin, args.goldens))
    json.dump(meta, open(meta_path, "w"), indent=1)
    summary = dict(f32=dict(path=args.f32, sha256=f32_sha), weights=args.weights,
                   layout=QUANT_LAYOUT[args.weights],
                   files={"pose_int8.onnx": dict(sha256=sha256(i8), bytes=os.path.getsize(i8))},
                   ops_int8=ops_of(i8)[0], int8_output_steps=steps,
                   test=evaluate_sessions(args.data, {"f32": s32, "int8": s8}, args.eval_stride),
                   command="python " + " ".join([RECIPE] + sys.argv[1:]))
    json.dump(summary, open(os.path.join(args.run, "requant.json"), "w"), indent=1)
    log(json.dumps(summary))


def export_model(p, out, data, goldens, run=None):
    import onnx
    import onnxruntime as ort

    os.makedirs(out, exist_ok=True)
    f32 = os.path.join(out, "pose_f32.onnx")
    i8 = os.path.join(out, "pose_int8.onnx")
    onnx.save(build_onnx(p), f32)
    quantize(f32, i8, calibration_frames(data))
    log(f"wrote {f32} ({os.path.getsize(f32)} B), {i8} ({os.path.getsize(i8)} B)")
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    s32 = ort.InferenceSession(f32, so, providers=["CPUExecutionProvider"])
    s8 = ort.InferenceSession(i8, so, providers=["CPUExecutionProvider"])
    # JAX vs onnxruntime on two test frames
    import jax
    xt, uvt, dt, clips = load_split(data, "test", stride=1)
    pick = [len(xt) // 3, (2 * len(xt)) // 3]
    gin = xt[pick]
    xin = gin[:, None].astype(np.float32) / 255.0
    hm_j, d_j, _ = jax.jit(forward)(p, xin)
    res = {}
    for name, sess in (("f32", s32), ("int8", s8)):
        hms, ds = [], []
        for k in range(len(gin)):
            hm, d = sess.run(["heatmaps", "depth"], {"image": xin[k:k + 1]})
            hms.append(hm[0]); ds.append(d[0])
        res[name] = (np.stack(hms).astype(np.float32), np.stack(ds).astype(np.float32))
    # The int8 goldens are the exact int8 graph's (layer_goldens says why, not onnxruntime's).
    ex = [exact_int8(i8, xin[k:k + 1]) for k in range(len(gin))]
    res["int8"] = (np.stack([v["heatmaps"][0] for v in ex]).astype(np.float32),
                   np.stack([v["depth"][0] for v in ex]).astype(np.float32))
    diff = float(np.abs(res["f32"][0] - np.asarray(hm_j)).max())
    ddiff = float(np.abs(res["f32"][1] - np.asarray(d_j)).max())
    log(f"onnxruntime f32 vs JAX: heatmaps {diff:.2e}, depth {ddiff:.2e}")
    steps = output_steps(i8)
    if goldens:
        os.makedirs(goldens, exist_ok=True)
        np.save(os.path.join(goldens, "golden_input.npy"), gin)
        for name in ("f32", "int8"):
            np.save(os.path.join(goldens, f"golden_{name}_heatmaps.npy"), res[name][0])
            np.save(os.path.join(goldens, f"golden_{name}_depth.npy"), res[name][1])
        vis_goldens(f32, i8, gin, goldens)
        json.dump({"int8_heatmaps_step": steps["heatmaps"], "int8_depth_step": steps["depth_map"],
                   "frames": [int(i) for i in pick], "clips": [clips[i] for i in pick],
                   "made_by": "f32: onnxruntime " + ort.__version__ + ", int8: the exact int8 graph "
                              "(int8_parity.exact_graph), " + RECIPE + " export",
                   **int8_goldens(i8, gin, goldens)},
                  open(os.path.join(goldens, "golden.json"), "w"), indent=1)
    summary = dict(files={os.path.basename(f): dict(sha256=sha256(f), bytes=os.path.getsize(f))
                          for f in (f32, i8)},
                   ops_f32=ops_of(f32)[0], ops_int8=ops_of(i8)[0], opset=18,
                   int8_layout=QUANT_LAYOUT["s8"],
                   int8_output_steps=steps, ort_vs_jax_heatmap_max_abs=diff,
                   ort_vs_jax_depth_max_abs=ddiff, macs=macs(p), arch=arch_of(p),
                   params=int(sum(v.size for v in p.values())))
    return summary, s32, s8


def vis_goldens(f32, i8, gin, goldens):
    """golden_{f32,int8}_visibility.npy [N, J] for a model with a visibility head (onnxruntime
    for f32, the exact int8 graph for int8, as the other goldens); removes stale ones otherwise."""
    import onnxruntime as ort

    paths = {k: os.path.join(goldens, f"golden_{k}_visibility.npy") for k in ("f32", "int8")}
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    s32 = ort.InferenceSession(f32, so, providers=["CPUExecutionProvider"])
    if "visibility" not in [o.name for o in s32.get_outputs()]:
        for p in paths.values():
            if os.path.exists(p):
                os.remove(p)
        return
    xin = gin[:, None].astype(np.float32) / 255.0
    v32 = np.stack([s32.run(["visibility"], {"image": xin[k:k + 1]})[0][0] for k in range(len(gin))])
    v8 = np.stack([exact_int8(i8, xin[k:k + 1])["visibility"][0] for k in range(len(gin))])
    np.save(paths["f32"], v32.astype(np.float32))
    np.save(paths["int8"], v8.astype(np.float32))
    log(f"visibility goldens: f32 {np.round(v32[0], 3).tolist()}, int8 - f32 up to "
        f"{float(np.abs(v8 - v32).max()):.4f}")


def evaluate_sessions(data, sessions, stride):
    """2D PCK@10px, median 2D error, depth MAE on the test split (onnxruntime)."""
    xt, uvt, dt, clips = load_split(data, "test", stride=stride)
    out = {}
    for name, sess in sessions.items():
        pxs, ds = [], []
        for k in range(len(xt)):
            hm, d = sess.run(["heatmaps", "depth"], {"image": xt[k][None, None].astype(np.float32) / 255.0})
            pxs.append(decode_argmax(hm)[0][0]); ds.append(d[0])
        px, d = np.stack(pxs), np.stack(ds)
        pck, med = pck_2d(px, uvt)
        out[name] = dict(test_frames=int(len(xt)), pck10=pck, median_px=med,
                         depth_mae_mm=float(np.abs(d - dt).mean() * 1000))
        log(f"{name}: test PCK@10px {pck * 100:.1f} %, median 2D {med:.2f} px, depth MAE "
            f"{out[name]['depth_mae_mm']:.1f} mm ({len(xt)} frames)")
    return out


def export(args):
    st = pickle.load(open(os.path.join(args.run, "ckpt.pkl"), "rb"))
    p = st["params"]
    summary, s32, s8 = export_model(p, args.out, args.data, args.goldens)
    if args.score_test:
        summary["test"] = evaluate_sessions(args.data, {"f32": s32, "int8": s8}, args.eval_stride)
    index = json.load(open(os.path.join(st["cfg"]["data"], "dataset.json")))
    train_data = {k: index[k] for k in ("seed", "frames_per_clip", "variants")}
    if "mix_limbs" in index:
        train_data["mix_limbs"] = index["mix_limbs"]
    if "head_fit" in st["cfg"]:
        summary["head_fit"] = st["cfg"]["head_fit"]
    summary.update(seed=st["cfg"]["seed"], steps=st["step"], batch=st["cfg"]["batch"],
                   train_seconds=round(st["train_seconds"]), history=st["history"],
                   n_train=st["cfg"]["n_train"], train_command=st["command"],
                   train_data=train_data,
                   export_command="python " + " ".join([RECIPE] + sys.argv[1:]))
    json.dump(summary, open(os.path.join(args.run, "export.json"), "w"), indent=1)
    log(json.dumps({k: v for k, v in summary.items() if k != "history"}))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--data", required=True)
    t.add_argument("--run", required=True)
    t.add_argument("--steps", type=int, default=6000)
    t.add_argument("--batch", type=int, default=8)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--depth-weight", type=float, default=10.0, help="loss per metre of depth error")
    t.add_argument("--arch", choices=ARCH_NAMES, default="v1",
                   help="the network's layer shapes (ARCHS); an --init of another arch is derived "
                        "to it (to_arch)")
    t.add_argument("--init", help="start from this run's weights, or from an f32 ONNX this script "
                   "exported (a further, fine-tuning stage)")
    t.add_argument("--mirror", action="store_true",
                   help="mirror half of each batch (image, u, left/right joints)")
    t.add_argument("--roll", type=float, default=0.0,
                   help="roll half of each batch by up to this many degrees about the optical axis")
    t.add_argument("--hidden-peak", type=float, default=1.0,
                   help="target heatmap peak of joints the renderer labels hidden (visibility 1 "
                        "or 3); 1 = as visible (issue 18 item 5)")
    t.add_argument("--vis-weight", type=float, default=0.0,
                   help="add the visibility head (a third output, `visibility`: P(joint visible)) "
                        "with this weight on its binary cross-entropy; 0 = no head (issue 18 item 5)")
    t.add_argument("--tilt-oversample", type=float, default=1.0,
                   help="draw training frames with the body past 90 deg from upright this many "
                        "times as often (needs tilt_deg.npy: models/train/tilt_labels.py)")
    t.add_argument("--tilt-past", type=float, default=90.0,
                   help="the tilt (deg) past which --tilt-oversample applies")
    t.add_argument("--log-every", type=int, default=50)
    t.add_argument("--ckpt-every", type=int, default=500)
    e = sub.add_parser("export")
    e.add_argument("--data", required=True)
    e.add_argument("--run", required=True)
    e.add_argument("--out", default="models/local")
    e.add_argument("--goldens", default="tests/data/local")
    e.add_argument("--eval-stride", type=int, default=2)
    e.add_argument("--no-test", dest="score_test", action="store_false",
                   help="do not score the test split (a candidate that is not final: compare "
                        "candidates on validation with `egopose local eval --split val`)")
    rq = sub.add_parser("requant")
    rq.add_argument("--data", required=True)
    rq.add_argument("--run", required=True)
    rq.add_argument("--f32", default="models/local/pose_f32.onnx")
    rq.add_argument("--out", default="models/local")
    rq.add_argument("--goldens", default="tests/data/local")
    rq.add_argument("--weights", choices=sorted(WEIGHT_TYPES), default="s8")
    rq.add_argument("--eval-stride", type=int, default=2)
    fv = sub.add_parser("fit-vis")
    fv.add_argument("--init", default="models/local/pose_f32.onnx",
                    help="the f32 model whose weights are kept (an export of this script)")
    fv.add_argument("--data", nargs="+", required=True,
                    help="rendered datasets whose train shards are fitted on (e.g. the plain set "
                         "and its --desks twin); each one's val shards are scored")
    fv.add_argument("--run", required=True)
    fv.add_argument("--stride", type=int, default=2, help="every STRIDE-th training frame")
    fv.add_argument("--val-stride", type=int, default=2)
    fv.add_argument("--l2", type=float, default=1e-4, help="L2 penalty on the head's weights")
    vg = sub.add_parser("vis-goldens")
    vg.add_argument("--models", default="models/local")
    vg.add_argument("--goldens", default="tests/data/local")
    lg = sub.add_parser("int8-goldens")
    lg.add_argument("--model", default="models/local/pose_int8.onnx")
    lg.add_argument("--goldens", default="tests/data/local")
    dv = sub.add_parser("derive")
    dv.add_argument("--init", default="models/local/pose_f32.onnx", help="the v1 f32 model to fit")
    dv.add_argument("--arch", required=True, choices=sorted(SEP_MULT))
    dv.add_argument("--data", required=True)
    dv.add_argument("--run", required=True)
    dv.add_argument("--stride", type=int, default=50, help="every STRIDE-th training frame")
    dv.add_argument("--frames", type=int, default=256, help="at most this many frames")
    dv.add_argument("--ridge", type=float, default=1e-4,
                    help="ridge penalty, relative to the mean diagonal of the normal equations")
    i = sub.add_parser("init")
    i.add_argument("--data", required=True)
    i.add_argument("--out", required=True)
    i.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    if a.cmd == "train":
        train(a)
    elif a.cmd == "export":
        export(a)
    elif a.cmd == "derive":
        derive(a)
    elif a.cmd == "fit-vis":
        fit_vis(a)
    elif a.cmd == "requant":
        requant(a)
    elif a.cmd == "vis-goldens":
        gin = np.load(os.path.join(a.goldens, "golden_input.npy"))
        vis_goldens(os.path.join(a.models, "pose_f32.onnx"), os.path.join(a.models, "pose_int8.onnx"),
                    gin, a.goldens)
    elif a.cmd == "int8-goldens":
        meta_path = os.path.join(a.goldens, "golden.json")
        meta = json.load(open(meta_path))
        gin = np.load(os.path.join(a.goldens, "golden_input.npy"))
        meta.update(int8_goldens(a.model, gin, a.goldens))
        json.dump(meta, open(meta_path, "w"), indent=1)
        log(f"wrote {len(meta['int8_layers'])} layers to {a.goldens}/int8_layers")
    else:
        summary, _, _ = export_model(init_params(a.seed), a.out, a.data, os.path.join(a.out, "golden"))
        json.dump(summary, open(os.path.join(a.out, "export.json"), "w"), indent=1)
        log(json.dumps(summary))


if __name__ == "__main__":
    main()

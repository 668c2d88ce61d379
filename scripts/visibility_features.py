#!/usr/bin/env python3
"""How well the shipped CNN's heatmaps tell a hidden joint from a visible one (issue 18, item 5).

Runs models/local/pose_f32.onnx (onnxruntime, one thread) on every second frame of the
rendered dataset's validation shards (the dataset's own `val` split, never the test clips) and
takes, per joint, features of its heatmap: the peak value, the spread (root mean square distance
of the positive mass from its centre, cells), the number of cells above half the peak, the
second peak (the highest value more than 5 cells from the first, over the first) and the
positive mass. Against the renderer's visibility codes (0 visible, 1 hidden by the body; code 2,
outside the image, is left out) it prints each feature's AUROC, pooled and per joint, and the
AUROC of a logistic model of all of them, fitted on half the clips and scored on the other half
(both ways), beside the same model of the peak alone. Each joint's own intercept is in both
models; "within joint" scores each fold's joint separately, so the joints' base rates do not
count.

Nothing is chosen on these numbers; they say whether a confidence built from the heatmap alone
could separate hidden joints, or whether the network needs a visibility target.

Usage: out/venv/bin/python scripts/visibility_features.py [--data out/local_data] [--stride 2]
(needs onnxruntime and the dataset: `egopose render dataset`, docs/dataset.md)
"""
import argparse
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "models", "train"))
from train_local import JOINTS, auroc, split_of, split_toml_clips  # noqa: E402  (the split rule)

W = 64
NAMES = ["peak", "spread", "cells above half", "second peak", "mass"]


def features(hm):
    """[15, 64, 64] heatmaps -> [15, 5] features (module doc)."""
    yy, xx = np.mgrid[0:W, 0:W]
    out = np.empty((len(hm), len(NAMES)))
    for j, h in enumerate(hm):
        pk = float(h.max())
        py, px = divmod(int(h.argmax()), W)
        hp = np.clip(h, 0, None)
        m = float(hp.sum()) + 1e-9
        cx, cy = (hp * xx).sum() / m, (hp * yy).sum() / m
        spread = np.sqrt((hp * ((xx - cx) ** 2 + (yy - cy) ** 2)).sum() / m)
        far = (xx - px) ** 2 + (yy - py) ** 2 > 25
        out[j] = [pk, spread, (h > 0.5 * pk).sum(), h[far].max() / max(pk, 1e-6), m]
    return out


def logistic(x, y, iters=800, lr=0.5, l2=1e-3):
    w = np.zeros(x.shape[1])
    for _ in range(iters):
        p = 1 / (1 + np.exp(-x @ w))
        w -= lr * (x.T @ (p - y) / len(y) + l2 * w)
    return w


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(ROOT, "out", "local_data"))
    ap.add_argument("--model", default=os.path.join(ROOT, "models", "local", "pose_f32.onnx"))
    ap.add_argument("--stride", type=int, default=2)
    a = ap.parse_args()
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    sess = ort.InferenceSession(a.model, so, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0].name
    index = json.load(open(os.path.join(a.data, "dataset.json")))
    test = split_toml_clips(os.path.join(ROOT, "models", "train", "split.toml"))
    feats, vis, clip = [], [], []
    shards = [s for s in index["shards"] if split_of(s, test) == "val"]
    for i, s in enumerate(shards):
        d = os.path.join(a.data, s["dir"])
        imgs = np.load(os.path.join(d, "images.npy"))[:: a.stride]
        v = np.load(os.path.join(d, "visibility.npy"))[:: a.stride]
        for k in range(len(imgs)):
            hm = sess.run(None, {inp: imgs[k][None, None].astype(np.float32) / 255.0})[0][0]
            feats.append(features(hm))
            vis.append(v[k])
            clip.append(s["clip"])
        print(f"[{i + 1}/{len(shards)}] {s['dir']}", file=sys.stderr, flush=True)
    f = np.concatenate(feats)
    v = np.concatenate(vis)
    c = np.repeat(clip, 15)
    j = np.tile(np.arange(15), len(feats))
    keep = v <= 1
    f, v, c, j = f[keep], v[keep], c[keep], j[keep]
    y = (v == 0).astype(float)
    print(f"validation split, frame stride {a.stride}: {len(y)} joints ({int(y.sum())} visible, "
          f"{int(len(y) - y.sum())} hidden by the body)")
    print()
    print("| feature | AUROC, pooled | AUROC per joint (min-max) |")
    print("|---|---|---|")
    for k, n in enumerate(NAMES):
        sign = 1 if auroc(f[:, k], y) >= 0.5 else -1  # larger means visible, or smaller
        pj = [auroc(sign * f[j == q, k], y[j == q]) for q in range(15)]
        print(f"| {n} ({'higher' if sign > 0 else 'lower'} = visible) | "
              f"{auroc(sign * f[:, k], y):.3f} | {min(pj):.2f}-{max(pj):.2f} |")
    x = np.column_stack([np.log(np.clip(f[:, 0], 1e-3, None)), np.log(f[:, 1] + 1e-3),
                         np.log(f[:, 2] + 1), f[:, 3], np.log(np.clip(f[:, 4], 1e-3, None))])
    onehot = np.eye(15)[j]
    clips = np.unique(c)
    np.random.default_rng(0).shuffle(clips)
    fold = np.isin(c, clips[: len(clips) // 2])
    print()
    print("| logistic model (2-fold by clip) | AUROC, pooled | AUROC within joint, mean (min-max) |")
    print("|---|---|---|")
    for label, xs in [("peak and the joint", x[:, :1]), ("all five and the joint", x)]:
        z = (xs - xs.mean(0)) / (xs.std(0) + 1e-9)
        z = np.column_stack([z, onehot])
        s = np.empty(len(y))
        within = []
        for half in (True, False):
            w = logistic(z[fold == half], y[fold == half])
            test_rows = fold != half
            s[test_rows] = z[test_rows] @ w
            within += [auroc(s[test_rows & (j == q)], y[test_rows & (j == q)]) for q in range(15)]
        print(f"| {label} | {auroc(s, y):.3f} | {np.mean(within):.3f} "
              f"({min(within):.2f}-{max(within):.2f}) |")
    print()
    print("per joint, peak:", ", ".join(f"{JOINTS[q]} {auroc(f[j == q, 0], y[j == q]):.2f}"
                                        for q in range(15)))


if __name__ == "__main__":
    main()

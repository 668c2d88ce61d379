#!/usr/bin/env python3
"""How well a local model's per-joint scores tell hidden joints from visible ones, and right
joints from wrong ones (issue 18, item 5).

Runs MODELS/pose_f32.onnx (onnxruntime, one thread) on every STRIDE-th frame of the rendered
dataset's SPLIT shards (default: the dataset's own validation shards, never the test clips) and
scores, per joint:
- `peak`: the heatmap's peak value (what the device's decoder calls the raw confidence);
- `head`: the `visibility` output, P(joint visible), of a model trained with
  `train_local.py train --vis-weight` (absent for a model without that head);
- `peak x head`: their product.
Each score's AUROC against the renderer's visibility codes (visible against hidden by the body,
visible against hidden by a room object, i.e. a desk of `render dataset --desks`; outside the
image left out), pooled and per joint (min-max), and against "right in 2D" (the decoded joint
within 10 px of the truth; joints with a truth in the image).

Nothing is chosen on these numbers on the test split; run it on validation.

--png FILE also draws them (matplotlib): the distribution of P(visible) for visible joints,
joints hidden by the body and joints behind a room object, and per joint the AUROC visible vs
hidden by the body of the head beside the peak's (docs/img/visibility_head.png is
`--models models/local --data out/local_data_desk --split test --png ...`).

Usage (from the repository root, as train_local.py: the split rule reads models/train/split.toml):
       out/venv/bin/python scripts/visibility_head.py --models DIR [--data out/local_data]
       [--split val] [--stride 2] [--png FILE]
"""
import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "models", "train"))
from train_local import JOINTS, auroc, decode_argmax, split_dirs  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", required=True, help="directory with pose_f32.onnx")
    ap.add_argument("--data", default=os.path.join(ROOT, "out", "local_data"))
    ap.add_argument("--split", default="val", choices=["train", "val", "test"])
    ap.add_argument("--stride", type=int, default=2)
    ap.add_argument("--png", help="also draw the distributions and per-joint AUROCs here")
    a = ap.parse_args()
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    sess = ort.InferenceSession(os.path.join(a.models, "pose_f32.onnx"), so,
                                providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    has_head = "visibility" in names
    want = ["heatmaps"] + (["visibility"] if has_head else [])
    peaks, heads, errs, codes = [], [], [], []
    shards = split_dirs(a.data, a.split)
    if not shards:
        sys.exit(f"{a.data}: no {a.split} shard")
    for i, (d, s) in enumerate(shards):
        imgs = np.load(os.path.join(d, "images.npy"))[:: a.stride]
        uv = np.load(os.path.join(d, "joints_px.npy"))[:: a.stride]
        codes.append(np.load(os.path.join(d, "visibility.npy"))[:: a.stride])
        for k in range(len(imgs)):
            out = sess.run(want, {"image": imgs[k][None, None].astype(np.float32) / 255.0})
            px, pk = decode_argmax(out[0])
            peaks.append(pk[0])
            heads.append(out[1][0] if has_head else np.full(15, np.nan))
            errs.append(np.linalg.norm(px[0] - uv[k], axis=-1))
        print(f"[{i + 1}/{len(shards)}] {s['dir']}", file=sys.stderr, flush=True)
    pk, hd, er = np.stack(peaks), np.stack(heads), np.stack(errs)
    c = np.concatenate(codes)
    j = np.tile(np.arange(15), (len(c), 1))
    scores = {"peak": pk}
    if has_head:
        scores["head"] = hd
        scores["peak x head"] = np.clip(pk, 0, 1) * hd
    counts = {k: int((c == k).sum()) for k in range(4)}
    print(f"{a.models}: {a.data} {a.split} shards, frame stride {a.stride}: {len(c)} frames; joints "
          f"visible {counts[0]}, hidden by the body {counts[1]}, outside {counts[2]}, "
          f"hidden by a room object {counts[3]}")
    print()
    print("| score | mean: visible / body / object | AUROC visible vs body (per joint) | "
          "AUROC visible vs object | AUROC right in 2D (10 px) |")
    print("|---|---|---|---|---|")
    inside = c != 2
    right = (er < 10.0) & inside
    for name, sc in scores.items():
        def pair(neg):
            keep = (c == 0) | (c == neg)
            if (c == neg).sum() == 0:
                return "(none)", None
            pooled = auroc(sc[keep], (c[keep] == 0).astype(float))
            pj = [auroc(sc[keep & (j == q)], (c[keep & (j == q)] == 0).astype(float))
                  for q in range(15) if ((c == neg) & (j == q)).any() and ((c == 0) & (j == q)).any()]
            return f"{pooled:.3f} ({min(pj):.2f}-{max(pj):.2f})", pj
        body, _ = pair(1)
        obj, _ = pair(3)
        means = " / ".join(f"{sc[c == k].mean():.2f}" if (c == k).any() else "-" for k in (0, 1, 3))
        r2d = auroc(sc[inside], right[inside].astype(float))
        print(f"| {name} | {means} | {body} | {obj} | {r2d:.3f} |")
    best = scores["peak x head" if has_head else "peak"]
    keep = (c == 0) | (c == 1)
    print()
    print("per joint, visible vs body, " + ("peak x head" if has_head else "peak") + ": " + ", ".join(
        f"{JOINTS[q]} {auroc(best[keep & (j == q)], (c[keep & (j == q)] == 0).astype(float)):.2f}"
        for q in range(15)))
    print(f"PCK@10 px: visible {np.mean(er[c == 0] < 10) * 100:.1f} %, hidden by the body "
          f"{np.mean(er[c == 1] < 10) * 100:.1f} %"
          + (f", hidden by a room object {np.mean(er[c == 3] < 10) * 100:.1f} %" if counts[3] else ""))
    if a.png:
        if not has_head:
            sys.exit("--png: the model has no visibility head")
        draw(a, scores, c, j)


def draw(a, scores, c, j):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (h, b) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1, 1.6]})
    bins = np.linspace(0, 1, 21)
    for code, name, col in ((0, "visible", "tab:green"), (1, "hidden by the body", "tab:orange"),
                            (3, "behind a room object (desk)", "tab:red")):
        if (c == code).any():
            h.hist(scores["head"][c == code], bins=bins, density=True, histtype="step", lw=2,
                   color=col, label=f"{name} ({(c == code).sum()})")
    h.set_xlabel("P(visible), the model's visibility head")
    h.set_ylabel("density")
    h.legend(loc="upper center", fontsize=8)
    keep = (c == 0) | (c == 1)
    x = np.arange(15)
    for k, (name, col) in enumerate((("peak", "tab:gray"), ("head", "tab:blue"))):
        v = [auroc(scores[name][keep & (j == q)], (c[keep & (j == q)] == 0).astype(float))
             for q in range(15)]
        b.bar(x + (k - 0.5) * 0.4, v, 0.4, color=col, label=f"{name} (pooled "
              f"{auroc(scores[name][keep], (c[keep] == 0).astype(float)):.3f})")
    b.axhline(0.5, color="k", lw=0.8, ls=":")
    b.set_xticks(x, JOINTS, rotation=60, fontsize=8)
    b.set_ylim(0.3, 1.0)
    b.set_ylabel("AUROC visible vs hidden by the body")
    b.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{os.path.normpath(a.models)} on {os.path.basename(os.path.normpath(a.data))}, "
                 f"{a.split} split, frame stride {a.stride}: {len(c)} frames", fontsize=10)
    fig.tight_layout()
    fig.savefig(a.png, dpi=110)
    print(f"wrote {a.png}")


if __name__ == "__main__":
    main()

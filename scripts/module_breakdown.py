#!/usr/bin/env python3
"""Where the camera module costs a local model (issue 18, item 2; docs/dataset.md, The camera
module): the same validation frames drawn with the basic sensor and through the module, the
model's 2D error on each, by the module frame's exposure time and analogue gain.

    out/venv/bin/python scripts/module_breakdown.py --models models/local \
        --basic out/local_data_p --module out/local_data_pmod [--stride 1] [--png FILE]

Both sets must come from `egopose render dataset` with the same clips, seed, frames and
variants, the second with `--sensor module` (its shards hold `exposure.npy`). Runs
MODELS/pose_f32.onnx in onnxruntime (one thread) on every STRIDE-th frame of the val shards,
decodes by argmax with a quadratic sub-pixel step (train_local.decode_argmax), and prints PCK
at 10 px and the median 2D error for the basic and the module image of each band, overall and
for the wrists and ankles. The 3D numbers come from `egopose local eval` on each set.
Validation only: nothing here looks at the test clips.
"""
import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "models", "train"))
from train_local import JOINTS, decode_argmax, split_dirs  # noqa: E402

EXPOSURE_BANDS_MS = [(0, 8), (8, 16), (16, 24), (24, 34)]
GAIN_BANDS = [(1.0, 1.0001), (1.0001, 2.0), (2.0, 4.0), (4.0, 9.0)]
ENDS = [JOINTS.index(n) for n in ("r_wrist", "l_wrist", "r_ankle", "l_ankle")]


def errors(sess, d, stride):
    imgs = np.load(os.path.join(d, "images.npy"))[::stride]
    uv = np.load(os.path.join(d, "joints_px.npy"))[::stride]
    out = []
    for k in range(len(imgs)):
        hm = sess.run(["heatmaps"], {"image": imgs[k][None, None].astype(np.float32) / 255.0})[0]
        px, _ = decode_argmax(hm)
        out.append(np.linalg.norm(px[0] - np.nan_to_num(uv[k]), axis=-1))
    ok = np.isfinite(uv[..., 0])
    return np.stack(out), ok


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", required=True)
    ap.add_argument("--basic", required=True)
    ap.add_argument("--module", required=True)
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--png")
    a = ap.parse_args()
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    sess = ort.InferenceSession(os.path.join(a.models, "pose_f32.onnx"), so,
                                providers=["CPUExecutionProvider"])
    eb, em, ok, ex = [], [], [], []
    shards = split_dirs(a.module, "val")
    if not shards:
        sys.exit(f"{a.module}: no val shard")
    for i, (d, s) in enumerate(shards):
        other = os.path.join(a.basic, s["dir"])
        if not os.path.isdir(other):
            sys.exit(f"{a.basic}: no shard {s['dir']} (render both sets from the same request)")
        e_m, k_m = errors(sess, d, a.stride)
        e_b, k_b = errors(sess, other, a.stride)
        if not (k_m == k_b).all():
            sys.exit(f"{s['dir']}: the two sets' labels differ")
        eb.append(e_b); em.append(e_m); ok.append(k_m)
        ex.append(np.load(os.path.join(d, "exposure.npy"))[:: a.stride])
        print(f"[{i + 1}/{len(shards)}] {s['dir']}", file=sys.stderr, flush=True)
    eb, em, ok, ex = (np.concatenate(v) for v in (eb, em, ok, ex))
    print(f"{a.models}: val shards of {a.basic} (basic) and {a.module} (module), stride "
          f"{a.stride}: {len(ok)} frames")

    def row(name, sel):
        def stat(e, m):
            m = m & ok
            return f"{np.mean(e[m] < 10) * 100:5.1f} % {np.median(e[m]):5.2f} px"
        ends = np.zeros_like(ok)
        ends[:, ENDS] = True
        n = int(sel.sum())
        s = sel[:, None] & np.ones_like(ok)
        print(f"| {name} | {n} | {stat(eb, s)} | {stat(em, s)} | {stat(eb, s & ends)} | "
              f"{stat(em, s & ends)} |")

    print()
    print("| frames | count | all joints: basic PCK, median | module | wrists and ankles: basic | module |")
    print("|---|---|---|---|---|---|")
    row("all", np.ones(len(ok), bool))
    for lo, hi in EXPOSURE_BANDS_MS:
        row(f"exposure {lo}-{hi} ms", (ex[:, 0] * 1e3 >= lo) & (ex[:, 0] * 1e3 < hi))
    for lo, hi in GAIN_BANDS:
        name = "gain 1" if hi < 1.001 else f"gain {lo:.0f}-{hi:.0f}"
        row(name, (ex[:, 1] >= lo) & (ex[:, 1] < hi))
    if a.png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.4))
        for k, (col, bands, unit, scale) in enumerate(
                [(0, EXPOSURE_BANDS_MS, "exposure (ms)", 1e3), (1, GAIN_BANDS, "analogue gain", 1)]):
            xs, pb, pm = [], [], []
            for lo, hi in bands:
                sel = (ex[:, col] * scale >= lo) & (ex[:, col] * scale < hi)
                m = sel[:, None] & ok
                if m.sum() == 0:
                    continue
                xs.append(f"{lo:g}-{hi:.0f}" if hi > 1.001 else "1")
                pb.append(np.mean(eb[m] < 10) * 100); pm.append(np.mean(em[m] < 10) * 100)
            x = np.arange(len(xs))
            ax[k].bar(x - 0.2, pb, 0.4, label="basic sensor")
            ax[k].bar(x + 0.2, pm, 0.4, label="camera module")
            ax[k].set_xticks(x, xs); ax[k].set_xlabel(unit); ax[k].set_ylabel("PCK@10 px (%)")
            ax[k].set_ylim(min(pb + pm) - 5, 100)
        ax[0].legend(fontsize=8)
        fig.suptitle(f"{os.path.basename(os.path.normpath(a.models))}: the same val frames, basic "
                     "sensor and camera module", fontsize=9)
        fig.tight_layout(); fig.savefig(a.png, dpi=90)
        print(f"wrote {a.png}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""A sheet of limb-mixed training frames beside the same frames as recorded (issue 18, item 1).

    out/venv/bin/python scripts/mix_sheet.py --plain out/local_data_p --mixed out/local_data_mix \
        --out docs/img/limb_mixing.png [--pairs 8] [--seed 0]

Both sets come from `egopose render dataset` with the same seed, clips and frames, the second with
`--mix-limbs F` (models/train/README.md, stage 6): a mixed frame has the recorded frame's subject,
room, sensor and camera, and one to four limbs of another clip's frame. Each pair shows the recorded
frame (left) and the mixed one (right) with the joints drawn (red: right side, blue: left, white:
neck), the mixed limbs named above. The frames are drawn from the mixed training shards by a seeded
generator, so a rerun gives the same sheet.
"""
import argparse
import json
import os

import numpy as np

LIMBS = ["right arm", "left arm", "right leg", "left leg"]
PARENTS = [0, 0, 1, 2, 0, 4, 5, 1, 7, 8, 9, 4, 11, 12, 13]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plain", required=True)
    ap.add_argument("--mixed", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = json.load(open(os.path.join(a.mixed, "dataset.json")))
    shards = [s for s in index["shards"]
              if os.path.exists(os.path.join(a.mixed, s["dir"], "mixed.npy"))]
    rng = np.random.default_rng(a.seed)
    picks = []
    while len(picks) < a.pairs:
        s = shards[rng.integers(len(shards))]
        m = np.load(os.path.join(a.mixed, s["dir"], "mixed.npy"))
        k = np.flatnonzero(m)
        if len(k):
            picks.append((s["dir"], int(k[rng.integers(len(k))])))
    cols = 4
    rows = (a.pairs + cols // 2 - 1) // (cols // 2)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 2.6, rows * 2.9))
    for n, (d, k) in enumerate(picks):
        mask = int(np.load(os.path.join(a.mixed, d, "mixed.npy"))[k])
        for side, root in enumerate((a.plain, a.mixed)):
            ax = axes.flat[2 * n + side]
            img = np.load(os.path.join(root, d, "images.npy"), mmap_mode="r")[k]
            uv = np.load(os.path.join(root, d, "joints_px.npy"), mmap_mode="r")[k]
            ax.imshow(img, cmap="gray", vmin=0, vmax=255)
            for j in range(1, 15):
                p = PARENTS[j]
                if np.isfinite(uv[[j, p]]).all():
                    c = "red" if j in (1, 2, 3, 7, 8, 9, 10) else "deepskyblue"
                    ax.plot(uv[[p, j], 0], uv[[p, j], 1], "-", color=c, lw=1.4)
            ax.plot(uv[0, 0], uv[0, 1], "o", color="white", ms=3)
            title = d.rsplit("_v", 1)[0] + (" (recorded)" if side == 0 else "")
            if side == 1:
                title = "+ " + ", ".join(LIMBS[l] for l in range(4) if mask & (1 << l))
            ax.set_title(title, fontsize=7)
            ax.set_axis_off()
    for ax in axes.flat[2 * len(picks):]:
        ax.set_axis_off()
    fig.suptitle("Limb mixing: recorded frame (left), the same frame with limbs of other clips (right)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(a.out, dpi=80)
    print(f"wrote {a.out}: {len(picks)} pairs")


if __name__ == "__main__":
    main()

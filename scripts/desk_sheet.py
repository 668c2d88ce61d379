#!/usr/bin/env python3
"""A sheet of rendered frames with a desk in front of the wearer beside the same frames without
(issue 18, item 5; docs/dataset.md, Desks).

    out/venv/bin/python scripts/desk_sheet.py --plain out/local_data_p --desks out/local_data_desk \
        --out docs/img/desks.png [--pairs 8] [--seed 0]

Both sets come from `egopose render dataset` with the same seed, clips and frames, the second with
`--desks F`: a frame with a desk has the plain frame's subject, room, sensor, camera and body, and a
desk. Each pair shows the plain frame (left) and the one with the desk (right), joints coloured by
the renderer's visibility label (green visible, yellow hidden by the body, magenta hidden by a room
object, i.e. the desk). The frames are drawn, by a seeded generator, from those with at least one
joint hidden by a room object, so a rerun gives the same sheet.

With `--pick any` the pairs are any frames of the validation shards and the right-hand set may
be any rendering of the same request, e.g. the skinned body (docs/dataset.md, The skinned body):

    out/venv/bin/python scripts/desk_sheet.py --plain out/local_data --other out/local_data_mesh \
        --pick any --names capsules,mesh --out docs/img/mesh_body.png

With `--pick long` the pairs are validation frames that the right-hand set, drawn through a
camera module (`--sensor module`, docs/dataset.md, The camera module), exposed for 15 ms or
more, where motion blur and the rolling shutter show; each title gives the exposure and gain:

    out/venv/bin/python scripts/desk_sheet.py --plain out/local_data_p --other out/local_data_pmod \
        --pick long --names basic,module --out docs/img/camera_module.png
"""
import argparse
import json
import os

import numpy as np

PARENTS = [0, 0, 1, 2, 0, 4, 5, 1, 7, 8, 9, 4, 11, 12, 13]
COLOURS = {0: "lime", 1: "yellow", 2: "red", 3: "magenta"}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plain", required=True)
    ap.add_argument("--desks", "--other", dest="desks", required=True)
    ap.add_argument("--pick", choices=["desk", "any", "long"], default="desk")
    ap.add_argument("--names", default="no desk,desk", help="titles of the left and right sets")
    ap.add_argument("--out", required=True)
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = json.load(open(os.path.join(a.desks, "dataset.json")))
    cands = []
    for s in index["shards"]:
        v = np.load(os.path.join(a.desks, s["dir"], "visibility.npy"))
        if a.pick == "desk":
            cands += [(s["dir"], int(f)) for f in np.nonzero((v == 3).any(1))[0]]
        elif s["split"] == "val" and a.pick == "any":
            cands += [(s["dir"], f) for f in range(len(v))]
        elif s["split"] == "val":
            e = np.load(os.path.join(a.desks, s["dir"], "exposure.npy"))
            cands += [(s["dir"], int(f)) for f in np.nonzero(e[:, 0] >= 0.015)[0]]
    if not cands:
        raise SystemExit(f"{a.desks}: no frame to draw ({a.pick})")
    names = a.names.split(",")
    if len(names) != 2:
        raise SystemExit(f"--names {a.names!r}: two titles, comma-separated")
    rng = np.random.default_rng(a.seed)
    picks = [cands[i] for i in sorted(rng.choice(len(cands), min(a.pairs, len(cands)), replace=False))]
    cols = 4
    rows = -(-len(picks) // (cols // 2))
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 3, rows * 3.2))
    for k, (d, f) in enumerate(picks):
        for side, root in enumerate((a.plain, a.desks)):
            ax = axes.flat[2 * k + side]
            img = np.load(os.path.join(root, d, "images.npy"), mmap_mode="r")[f]
            uv = np.load(os.path.join(root, d, "joints_px.npy"))[f]
            vis = np.load(os.path.join(root, d, "visibility.npy"))[f]
            ax.imshow(img, cmap="gray", vmin=0, vmax=255)
            for j, p in enumerate(PARENTS):
                if j and np.isfinite(uv[[j, p]]).all():
                    ax.plot(uv[[j, p], 0], uv[[j, p], 1], color="white", lw=0.6, alpha=0.6)
            for j in range(15):
                if np.isfinite(uv[j]).all():
                    ax.plot(uv[j, 0], uv[j, 1], "o", ms=3.5, color=COLOURS[int(vis[j])])
            n3, n1 = int((vis == 3).sum()), int((vis == 1).sum())
            if a.pick == "desk":
                what = f"desk, {n3} joints behind it" if side else "no desk"
            elif a.pick == "long" and side:
                e = np.load(os.path.join(root, d, "exposure.npy"))[f]
                what = f"{names[side]}, {1e3 * e[0]:.0f} ms, gain {e[1]:.1f}"
            elif a.pick == "long":
                what = names[side]
            else:
                what = f"{names[side]}, {n1} hidden by the body"
            ax.set_title(f"{d} f{f}: {what}", fontsize=7)
            ax.set_xlim(0, img.shape[1]); ax.set_ylim(img.shape[0], 0); ax.axis("off")
    for ax in axes.flat[2 * len(picks):]:
        ax.axis("off")
    title = ("desks (render dataset --desks)" if a.pick == "desk"
             else f"{names[0]} (left) and {names[1]} (right), the same frames")
    fig.suptitle(f"{title}: green visible, yellow hidden by the body, magenta hidden by a room "
                 "object", fontsize=9)
    fig.tight_layout()
    fig.savefig(a.out, dpi=80)
    print(f"wrote {a.out} ({len(picks)} pairs of {len(cands)} candidate frames)")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""How far the validation poses are from the local model's training poses, and how much limb
mixing would bring them closer (issue 18, item 1; a proxy that needs no training run).

Reads the rendered dataset's camera-frame joints (`joints_cam.npy`, variant 0 of every shard;
docs/dataset.md), neck-relative, split by the training recipe's rule (train, the dataset's val
shards; the test clips are not read). For each validation pose it prints the distance (mean per
joint, mm) to the nearest pose of:
- the training set as it is;
- each limb alone (relative to its root joint), nearest independently;
- the nearest torso (neck, shoulders, hips) with each limb's nearest shape put on it: what
  mixing limbs across training poses could reach at best;
- the training set plus N times its size of random mixes: the upper body of one pose with the
  legs of another (each leg hung from the first pose's hips), or each of the four limbs from
  its own random pose.
The mixes have no plausibility rules (feet on the floor, self-contact): they bound what random
mixing adds to coverage, not what it adds to accuracy, which needs a training run.

Usage: python3 scripts/pose_coverage.py [--data out/local_data] [--times 10] [--seed 0]
"""
import argparse
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "models", "train"))
from train_local import split_of, split_toml_clips  # noqa: E402  (the split rule)

TORSO = [0, 1, 4, 7, 11]  # neck, shoulders, hips
LIMBS = [(1, [2, 3]), (4, [5, 6]), (7, [8, 9, 10]), (11, [12, 13, 14])]  # (root, joints)
LEGS = LIMBS[2:]


def nearest(a, b, idx=False):
    """For each pose of a [N, K, 3], the mean per-joint distance to its nearest pose in b
    [M, K, 3] (or that pose's index)."""
    bf = b.reshape(len(b), -1).astype(np.float32)
    k = a.shape[1]
    dist, arg = np.empty(len(a)), np.empty(len(a), int)
    for i in range(0, len(a), 16):
        af = a[i:i + 16].reshape(-1, 1, 3 * k).astype(np.float32)
        d = np.linalg.norm((af - bf[None]).reshape(len(af), len(bf), k, 3), axis=-1).mean(-1)
        dist[i:i + 16], arg[i:i + 16] = d.min(1), d.argmin(1)
    return arg if idx else dist


def hang(base, src, limbs):
    """`base` poses with each limb of `limbs` taken from `src` (relative to its root)."""
    out = base.copy()
    for root, joints in limbs:
        out[:, joints] = out[:, [root]] + (src[:, joints] - src[:, [root]])
    return out


def summary(name, d):
    print(f"| {name} | {1000 * np.median(d):.0f} | {1000 * np.percentile(d, 90):.0f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(ROOT, "out", "local_data"))
    ap.add_argument("--times", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    index = json.load(open(os.path.join(a.data, "dataset.json")))
    test = split_toml_clips(os.path.join(ROOT, "models", "train", "split.toml"))
    poses = {"train": [], "val": []}
    for s in index["shards"]:
        sp = split_of(s, test)
        if sp in poses and s["variant"] == 0:
            j = np.load(os.path.join(a.data, s["dir"], "joints_cam.npy"))
            poses[sp].append(j - j[:, :1])
    tr, va = np.concatenate(poses["train"]), np.concatenate(poses["val"])
    print(f"{len(va)} validation poses against {len(tr)} training poses (variant 0), "
          f"neck-relative, camera frame; distance to the nearest, mean per joint")
    print()
    print("| nearest among | median mm | p90 mm |")
    print("|---|---|---|")
    summary("the training poses", nearest(va, tr))
    for (root, joints), name in zip(LIMBS, ["right arm", "left arm", "right leg", "left leg"]):
        summary(f"{name} alone, from its root",
                nearest(va[:, joints] - va[:, [root]], tr[:, joints] - tr[:, [root]]))
    best = tr[nearest(va[:, TORSO], tr[:, TORSO], idx=True)]
    for root, joints in LIMBS:
        src = tr[nearest(va[:, joints] - va[:, [root]], tr[:, joints] - tr[:, [root]], idx=True)]
        best = hang(best, src, [(root, joints)])
    summary("the nearest torso with each limb's nearest shape (the best mixing can do)",
            np.linalg.norm(best - va, axis=-1).mean(-1))
    rng = np.random.default_rng(a.seed)
    n = a.times * len(tr)
    upper = hang(tr[rng.integers(0, len(tr), n)], tr[rng.integers(0, len(tr), n)], LEGS)
    summary(f"the training poses and {a.times}x random upper/lower mixes",
            nearest(va, np.concatenate([tr, upper])))
    four = tr[rng.integers(0, len(tr), n)]
    for limb in LIMBS:
        four = hang(four, tr[rng.integers(0, len(tr), n)], [limb])
    summary(f"the training poses and {a.times}x random four-limb mixes",
            nearest(va, np.concatenate([tr, four])))


if __name__ == "__main__":
    main()

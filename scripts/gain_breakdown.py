#!/usr/bin/env python3
"""Where the method's gain is made and lost, per joint and per clip (issue 17, build item 4).

Reads the replays `scripts/report_table.py` made (run it first; nothing is replayed here): for
each clip of the role, each seed and the chosen detector, the raw and full rows' pose CSVs and
the truth. On the frames both rows score (status not invalid), each frame is aligned to the
truth by its own similarity (PA) and each joint's error kept; BA is the same after re-targeting
both skeletons to the standard bone lengths (as `egopose eval` does, src/metrics). Prints, per
joint and per clip (with its motion), raw and full PA / BA-MPJPE and the change, pooled over
the seeds. Nothing is chosen on these numbers.

Usage: python3 scripts/gain_breakdown.py [--role report] [--detector model] [--work out/report]
"""
import argparse
import os
import sys
import tomllib

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "models", "train"))
from fit_confidence import procrustes_residuals as pa_residuals  # noqa: E402  (one Umeyama)
NAMES = ["Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip",
         "RKnee", "RAnkle", "RToe", "LHip", "LKnee", "LAnkle", "LToe"]
# skeleton::PARENTS (root: the neck; hips hang from the shoulders) and MEAN3D_BONE_LENGTHS
# (bone b ends at joint b + 1), copied from src/skeleton/mod.rs.
PARENTS = [0, 0, 1, 2, 0, 4, 5, 1, 7, 8, 9, 4, 11, 12, 13]
MEAN3D_BONE_LENGTHS = [0.14676165, 0.22004117, 0.14448975, 0.14774447, 0.22472834, 0.14707755,
                       0.45498133, 0.3620985, 0.31605362, 0.15717873, 0.4584264, 0.3661588,
                       0.31777666, 0.15277181]


def read(path):
    rows = {}
    for l in open(path).read().splitlines()[1:]:
        f = l.split(",")
        k = int(f[0])
        if k in rows:
            continue  # a duplicate's extra bad_frame row
        rows[k] = (f[2], np.array([float(x) for x in f[3:48]]).reshape(15, 3))
    return rows


def retarget(p):
    """Both skeletons to mean3D's bone lengths, as metrics::retarget does."""
    out = p.copy()
    for j in range(1, 15):
        a = PARENTS[j]
        d = p[j] - p[a]
        out[j] = out[a] + d / np.linalg.norm(d) * MEAN3D_BONE_LENGTHS[j - 1]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--role", default="report", choices=["tune", "report"])
    ap.add_argument("--detector", default="model")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "report"))
    a = ap.parse_args()
    split = tomllib.load(open(os.path.join(ROOT, "models", "train", "split.toml"), "rb"))
    per_joint = {"raw": [[], []], "full": [[], []]}
    per_clip = []
    for c in split["val"]:
        if c["role"] != a.role:
            continue
        name = os.path.splitext(os.path.basename(c["clip"]))[0]
        acc = {"raw": [[], []], "full": [[], []]}
        for s in a.seeds:
            d = os.path.join(a.work, f"{name}_s{s}")
            files = {r: os.path.join(d, f"{a.detector}_{r}.csv") for r in ("raw", "full")}
            gtp = os.path.join(d, "gt.csv")
            if not all(os.path.exists(f) for f in [*files.values(), gtp]):
                continue
            gt = read(gtp)
            if len(gt) < 75:
                continue
            rows = {r: read(f) for r, f in files.items()}
            for k, (_, g) in gt.items():
                if any(k not in rows[r] or rows[r][k][0].startswith("invalid") for r in rows):
                    continue
                for r in rows:
                    p = rows[r][k][1]
                    acc[r][0].append(pa_residuals(p, g))
                    acc[r][1].append(pa_residuals(retarget(p), retarget(g)))
        if not acc["raw"][0]:
            continue
        for r in acc:
            for i in range(2):
                per_joint[r][i] += acc[r][i]
        m = {r: [1000 * np.mean(acc[r][i]) for i in range(2)] for r in acc}
        per_clip.append((c["clip"], c["reason"].split("(")[0].strip(), len(acc["raw"][0]), m))
    if not per_clip:
        sys.exit("no replays found: run scripts/report_table.py first")
    print(f"**{a.detector}, {a.role} clips, seeds {a.seeds}**: PA / BA-MPJPE mm, raw -> full "
          f"(change), on the frames both rows score (BA: both re-targeted to mean3D's bone "
          f"lengths, as `egopose eval`)")
    print()
    print("| joint | PA raw | PA full | change | BA raw | BA full | change |")
    print("|---|---|---|---|---|---|---|")
    for j, n in enumerate(NAMES):
        v = {r: [1000 * np.array(per_joint[r][i])[:, j].mean() for i in range(2)] for r in per_joint}
        cells = []
        for i in range(2):
            cells += [f"{v['raw'][i]:.1f}", f"{v['full'][i]:.1f}",
                      f"{100 * (v['full'][i] - v['raw'][i]) / v['raw'][i]:+.1f} %"]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print()
    print("| clip | motion | frames | PA raw | PA full | change | BA raw | BA full | change |")
    print("|---|---|---|---|---|---|---|---|---|")
    for clip, reason, n, m in per_clip:
        cells = []
        for i in range(2):
            cells += [f"{m['raw'][i]:.1f}", f"{m['full'][i]:.1f}",
                      f"{100 * (m['full'][i] - m['raw'][i]) / m['raw'][i]:+.1f} %"]
        print(f"| {clip} | {reason} | {n} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Issue 16's confidence check: what a record's per-joint confidence says about that joint's
error. Simulated sessions are replayed with the shipped CNN and the fused camera
(`egopose replay --jsonl`, which carries the 15 confidences); each joint of each scored record
(tracked or coasting) gets its error after the frame's Procrustes alignment (the joint's share
of PA-MPJPE: the body's shape, not the camera's placement), and the pairs are binned by
confidence. Per bin: joints, mean and median error, the fraction within 100 mm; overall, the
rank correlation of confidence and error (Spearman's, ties averaged).

Two sets, kept apart: --tune clips (training split; any choice may look at them) and --report
clips (held out; nothing is chosen on them). Deterministic from the seeds; replays are kept in
--work and reused. Progress on stderr.

Usage: python3 scripts/confidence_table.py [--work out/confidence] [--seeds 1 2 3]
(needs a release build: cargo build --release; the clips from ../shared/data)
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.path.join(ROOT, "target", "release", "egopose")
DATA = os.path.join(ROOT, "..", "shared", "data")
TUNE = ["cmu_raw/bvh11/131_02.bvh", "cmu_daz/94_04.bvh"]
REPORT = ["cmu_daz/60_05.bvh", "cmu_cc3/002_10.bvh"]
BINS = [0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0001]


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)}: {r.stdout}{r.stderr}")


def procrustes_residuals(pred, gt):
    """Per-joint distances after the similarity that best maps pred onto gt (Umeyama)."""
    mp, mg = pred.mean(0), gt.mean(0)
    p, g = pred - mp, gt - mg
    u, s, vt = np.linalg.svd(p.T @ g)
    d = np.sign(np.linalg.det(u @ vt))
    r = u @ np.diag([1, 1, d]) @ vt
    scale = (s * [1, 1, d]).sum() / (p ** 2).sum()
    return np.linalg.norm(scale * p @ r - g, axis=1)


def pairs(work, clip, seed):
    name = os.path.splitext(os.path.basename(clip))[0]
    rec = os.path.join(work, f"{name}_s{seed}.mcap")
    gt = os.path.join(work, f"{name}_s{seed}_gt.csv")
    lines = os.path.join(work, f"{name}_s{seed}.jsonl")
    if not os.path.exists(rec):
        print(f"sim {clip} seed {seed}", file=sys.stderr, flush=True)
        run([EXE, "sim", os.path.join(DATA, clip), "--seed", str(seed), "--out", rec + ".tmp"])
        os.rename(rec + ".tmp", rec)
    if not os.path.exists(lines):
        print(f"replay {clip} seed {seed}", file=sys.stderr, flush=True)
        run([EXE, "replay", rec, "--out", lines + ".csv", "--gt", gt, "--jsonl",
             lines + ".tmp", "--no-progress"])
        os.rename(lines + ".tmp", lines)
    truth = {}
    for l in open(gt).read().splitlines()[1:]:
        f = l.split(",")
        truth[int(f[0])] = np.array([float(x) for x in f[3:48]]).reshape(15, 3)
    conf, err = [], []
    for l in open(lines):
        r = json.loads(l)
        if r["status"] not in ("tracked", "coasting") or r["seq"] not in truth:
            continue
        e = procrustes_residuals(np.array(r["joints"]), truth[r["seq"]])
        conf.extend(r["confidence"])
        err.extend(e * 1000.0)
    return conf, err


def ranks(x):
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x))
    # Average the ranks of ties.
    xs = np.asarray(x)[order]
    i = 0
    while i < len(xs):
        j = i
        while j + 1 < len(xs) and xs[j + 1] == xs[i]:
            j += 1
        r[order[i:j + 1]] = (i + j) / 2
        i = j + 1
    return r


def table(title, conf, err):
    conf, err = np.array(conf), np.array(err)
    rho = np.corrcoef(ranks(conf), ranks(err))[0, 1]
    print(f"**{title}**: {len(conf)} joints, Spearman rank correlation of confidence and "
          f"error {rho:+.3f}")
    print()
    print("| confidence | joints | share | mean error mm | median mm | within 100 mm |")
    print("|---|---|---|---|---|---|")
    for lo, hi in zip(BINS, BINS[1:]):
        m = (conf >= lo) & (conf < hi)
        if not m.any():
            print(f"| [{lo:.1f}, {min(hi, 1.0):.1f}] | 0 | 0 % | - | - | - |")
            continue
        e = err[m]
        print(f"| [{lo:.1f}, {min(hi, 1.0):.1f}{']' if hi > 1 else ')'} | {m.sum()} | "
              f"{100 * m.mean():.1f} % | {e.mean():.1f} | {np.median(e):.1f} | "
              f"{100 * (e < 100).mean():.1f} % |")
    print()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "confidence"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    print(f"Shipped CNN (f32), fused camera, hop 5; seeds {a.seeds}; per-joint error after the "
          f"frame's Procrustes alignment, scored records (tracked or coasting)")
    print()
    for title, clips in [("tune clips (" + ", ".join(TUNE) + ")", TUNE),
                         ("report clips (" + ", ".join(REPORT) + ")", REPORT)]:
        conf, err = [], []
        for clip in clips:
            for s in a.seeds:
                c, e = pairs(a.work, clip, s)
                conf += c
                err += e
        table(title, conf, err)


if __name__ == "__main__":
    main()

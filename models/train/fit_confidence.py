#!/usr/bin/env python3
"""Fit the shipped CNN's confidence calibration, models/local/confidence.json (src/local/confidence.rs).

For every tune clip and seed: `egopose sim` records a session, `egopose replay --confidence raw
--jsonl` replays it with the shipped f32 CNN and the fused camera (the records then carry the
raw heatmap peaks), and each joint of each `tracked` record becomes one pair (raw peak, whether
the joint lies within 100 mm of the truth after the frame's Procrustes alignment). Per joint, an
the hit rate in ten peak bins, shrunk towards the joint's overall rate by 20 pseudo-joints and
made non-decreasing by a weighted isotonic regression (pool-adjacent-violators: confidence
never falls as the peak rises), read at the 11 knots 0, 0.1, ..., 1, is that joint's table. Deterministic from the seeds; sessions
and replays are kept in --work and reused. Progress on stderr.

The tune clips are held-out validation clips of models/train/split.toml (the CNN never trained
on them: a map fitted on training clips would be overconfident) that earlier tuning already
looked at; the report clips of scripts/confidence_table.py are the other half, never fitted on.
The table is fitted for the f32 export; the int8 export (same weights) is given the same
table, not refitted: its raw peaks are close to the f32 export's (the u8-weight export of
stage 5: median 0.010, p95 0.042, max 0.087 apart over 315 joints of the tune clip 16_38, seed 1,
`egopose replay --precision int8 --confidence raw --jsonl` against the f32 replay; the s8 one
that replaced it is closer to f32 on the test split: 0.86 px mean 2D difference against 1.20).

Usage (after cargo build --release; clips from ../shared/data):
    python3 models/train/fit_confidence.py [--work out/confidence] [--seeds 1 2 3]
It rewrites its own entry of models/manifest.toml (between the confidence markers).
"""
import argparse
import hashlib
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXE = os.path.join(ROOT, "target", "release", "egopose")
DATA = os.path.join(ROOT, "..", "shared", "data")
OUT = os.path.join(ROOT, "models", "local", "confidence.json")
# Held-out validation clips (split.toml) that earlier tuning looked at: the solver's weights
# (the even-indexed half) and the fusion's tilt prior (94_08). One per motion kind.
TUNE = ["cmu_daz/135_06.bvh", "cmu_cc3/005_11.bvh", "cmu_jump/16_38.txt", "cmu_cc3/001_08.bvh",
        "cmu_daz/94_08.bvh", "reactidle/genuine/010_genuine.bvh", "cmu_jump/49_05.txt"]
RADIUS_MM = 100.0
PRIOR = 20.0
KNOTS = np.linspace(0.0, 1.0, 11)
J = 15
NAMES = ["Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip",
         "RKnee", "RAnkle", "RToe", "LHip", "LKnee", "LAnkle", "LToe"]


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


def session(work, clip, seed, raw=True, extra=()):
    """(jsonl path, gt path) of a replay of `clip`'s simulated session `seed`, made if missing."""
    name = os.path.splitext(os.path.basename(clip))[0]
    rec = os.path.join(work, f"{name}_s{seed}.mcap")
    gt = os.path.join(work, f"{name}_s{seed}_gt.csv")
    tag = "raw" if raw else "cal"
    tag += "".join(x.strip("-") for x in extra)
    lines = os.path.join(work, f"{name}_s{seed}_{tag}.jsonl")
    if not os.path.exists(rec):
        print(f"sim {clip} seed {seed}", file=sys.stderr, flush=True)
        run([EXE, "sim", os.path.join(DATA, clip), "--seed", str(seed), "--out", rec + ".tmp"])
        os.rename(rec + ".tmp", rec)
    if not os.path.exists(lines):
        print(f"replay {clip} seed {seed} ({tag})", file=sys.stderr, flush=True)
        run([EXE, "replay", rec, "--out", lines + ".csv", "--gt", gt, "--jsonl", lines + ".tmp",
             "--confidence", "raw" if raw else "calibrated", "--no-progress", *extra])
        os.rename(lines + ".tmp", lines)
    return lines, gt


def pairs(lines, gt, statuses=("tracked",)):
    """(confidence [n, 15], error mm [n, 15]) over the records of `statuses` with a truth."""
    truth = {}
    for l in open(gt).read().splitlines()[1:]:
        f = l.split(",")
        truth[int(f[0])] = np.array([float(x) for x in f[3:48]]).reshape(J, 3)
    conf, err = [], []
    for l in open(lines):
        r = json.loads(l)
        if r["status"] not in statuses or r["seq"] not in truth:
            continue
        conf.append(r["confidence"])
        err.append(procrustes_residuals(np.array(r["joints"]), truth[r["seq"]]) * 1000.0)
    return np.array(conf).reshape(-1, J), np.array(err).reshape(-1, J)


def isotonic(y, w):
    """Pool-adjacent-violators: the non-decreasing sequence nearest `y` in weights `w`."""
    vals, wts, n = [], [], []
    for yi, wi in zip(y, w):
        vals.append(float(yi))
        wts.append(float(wi))
        n.append(1)
        while len(vals) > 1 and vals[-2] > vals[-1]:
            ww = wts[-2] + wts[-1]
            v = (vals[-2] * wts[-2] + vals[-1] * wts[-1]) / ww
            vals[-2:], wts[-2:], n[-2:] = [v], [ww], [n[-2] + n[-1]]
    return np.repeat(vals, n)


def fit_table(conf, err):
    """Per joint: the hit rate in peak bins [k/10, (k+1)/10), shrunk towards the joint's own
    rate by PRIOR pseudo-joints (a sparse bin says little), made non-decreasing by a weighted
    isotonic regression, placed at the bins' centres and read at the knots (constant beyond the
    outermost centres)."""
    table = []
    centres = (np.arange(10) + 0.5) / 10
    for j in range(J):
        m = conf[:, j] > 0
        c, hit = conf[m, j], (err[m, j] < RADIUS_MM).astype(float)
        rate = hit.mean()
        b = np.minimum((c * 10).astype(int), 9)
        n = np.bincount(b, minlength=10).astype(float)
        h = np.bincount(b, weights=hit, minlength=10)
        y = (h + PRIOR * rate) / (n + PRIOR)
        fitted = isotonic(y, n + PRIOR)
        row = np.interp(KNOTS, centres, fitted)
        table.append([round(float(v), 4) for v in row])
    return table


BEGIN = "# BEGIN confidence calibration (written by models/train/fit_confidence.py; do not edit by hand)"
END = "# END confidence calibration"


def write_manifest(text, frames, seeds):
    q = lambda v: json.dumps(str(v))
    entry = "\n".join([
        BEGIN, "", "[[artifact]]", 'name = "local_confidence"', 'path = "local/confidence.json"',
        'kind = "confidence"', f"sha256 = {q(hashlib.sha256(text.encode()).hexdigest())}",
        f"bytes = {len(text.encode())}",
        'shape = "per joint (15) x 11 knots: heatmap peak 0, 0.1, ..., 1 -> P(joint within 100 mm '
        'after Procrustes alignment); tables for pose_f32.onnx and pose_int8.onnx by SHA-256"',
        'source = "fitted by models/train/fit_confidence.py (this repository)"',
        f"data = {q(f'{frames} tracked frames of simulated sessions (seeds {seeds}) of the tune clips ' + ', '.join(TUNE) + ' (held-out validation clips of models/train/split.toml that earlier tuning looked at; the CNN never trained on them), shipped f32 CNN, fused camera')}",
        f"seed = {seeds[0]}",
        f"how = {q('cargo build --release; python3 models/train/fit_confidence.py --seeds ' + ' '.join(map(str, seeds)))}",
        'validation = "python3 scripts/confidence_table.py: reliability on the report clips (never fitted on)"',
        "", END, ""])
    path = os.path.join(ROOT, "models", "manifest.toml")
    m = open(path).read()
    if BEGIN in m:
        m = m[:m.index(BEGIN)] + entry + m[m.index(END) + len(END) + 1:]
    else:
        m = m.rstrip("\n") + "\n\n" + entry
    open(path, "w").write(m)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "confidence"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    conf, err = [], []
    for clip in TUNE:
        for s in a.seeds:
            c, e = pairs(*session(a.work, clip, s))
            conf.append(c)
            err.append(e)
    conf, err = np.concatenate(conf), np.concatenate(err)
    table = fit_table(conf, err)
    hashes = {}
    for f in ("pose_f32.onnx", "pose_int8.onnx"):
        hashes[f] = hashlib.sha256(open(os.path.join(ROOT, "models", "local", f), "rb").read()).hexdigest()
    fit = {"clips": TUNE, "seeds": a.seeds, "frames": int(conf.shape[0]),
           "records": "tracked", "radius_mm": RADIUS_MM, "alignment": "procrustes (similarity)",
           "command": "python3 models/train/fit_confidence.py --seeds " + " ".join(map(str, a.seeds))}
    doc = {
        "about": "Per-joint calibration of the shipped local CNN's heatmap peak height to the "
                 "probability that the joint lies within 100 mm of the truth after Procrustes "
                 "alignment; table[j][k] at peak k/10, linear between (src/local/confidence.rs). "
                 "Written by models/train/fit_confidence.py.",
        "radius_m": RADIUS_MM / 1000.0,
        "knots": [round(float(k), 4) for k in KNOTS],
        "models": [
            {"file": "pose_f32.onnx", "sha256": hashes["pose_f32.onnx"], "table": table,
             "fit": fit},
            {"file": "pose_int8.onnx", "sha256": hashes["pose_int8.onnx"], "table": table,
             "fit": dict(fit, note="the f32 export's table (same weights; not refitted: raw peaks "
                                   "close to f32's, see fit_confidence.py's doc)")},
        ],
    }
    text = json.dumps(doc, indent=1) + "\n"
    open(OUT, "w").write(text)
    print(f"{OUT}: {len(text.encode())} bytes, sha256 {hashlib.sha256(text.encode()).hexdigest()}; "
          f"{conf.shape[0]} tracked frames from {len(TUNE)} clips x {len(a.seeds)} seeds")
    write_manifest(text, conf.shape[0], a.seeds)
    for name, row in zip(NAMES, table):
        print(f"  {name:9} {' '.join(f'{v:.2f}' for v in row)}")


if __name__ == "__main__":
    main()

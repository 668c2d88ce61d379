#!/usr/bin/env python3
"""Issue 16's confidence check: does a record's per-joint confidence mean what it says?

The shipped CNN's confidence is calibrated (src/local/confidence.rs; the map is fitted by
models/train/fit_confidence.py on its tune clips): a joint of confidence c should lie within
100 mm of the truth after the frame's Procrustes alignment (its share of PA-MPJPE) with
probability c. Simulated sessions are replayed with the shipped f32 CNN and the fused camera
twice, `--confidence raw` (the heatmap peaks) and calibrated (the default, what the records
carry); each joint of each `tracked` record is one (confidence, error) pair.

Per set (tune clips: the map was fitted on them; report clips: held out, never fitted on):
- the reliability table of the calibrated confidence: per bin, joints, mean confidence, the
  fraction within 100 mm, mean error;
- raw against calibrated: expected calibration error (ECE: the bins' |mean confidence -
  fraction within 100 mm|, weighted by their joints), Brier score, Spearman's rank correlation
  with the error (the map is monotone per joint, not across joints, so the ranking can change);
- a check that the replay's calibrated values are the table applied to its raw ones (the Rust
  map against this script's reading of models/local/confidence.json).
And the avatar's threshold: the share of tracked records whose 15 joints are all >= 0.5 (the
proportion estimator's frames), raw and calibrated.

Writes the reliability diagram of the report clips to --png (raw and calibrated). Deterministic
from the seeds; replays are kept in --work and reused. Progress on stderr.

Usage: python3 scripts/confidence_table.py [--work out/confidence] [--seeds 1 2 3]
       [--png docs/img/confidence_reliability.png]
(needs a release build: cargo build --release; the clips from ../shared/data)
"""
import argparse
import json
import os
import struct
import sys
import zlib

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "models", "train"))
import fit_confidence as fit  # noqa: E402  (the same sessions, pairs and tune clips)

# Held-out validation clips no tuning has looked at (the odd-indexed half of split.toml but
# 94_08): a salsa, everyday arm motion, a walk on uneven terrain, a jump.
REPORT = ["cmu_daz/60_05.bvh", "cmu_cc3/002_10.bvh", "cmu_cc3/003_02.bvh", "cmu_jump/85_05.txt"]
BINS = np.linspace(0.0, 1.0, 11)


def ranks(x):
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x))
    xs = np.asarray(x)[order]
    i = 0
    while i < len(xs):
        j = i
        while j + 1 < len(xs) and xs[j + 1] == xs[i]:
            j += 1
        r[order[i:j + 1]] = (i + j) / 2
        i = j + 1
    return r


def reliability(conf, hit):
    """Per bin of width 0.1: (joints, mean confidence, fraction hit)."""
    b = np.minimum((conf * 10).astype(int), 9)
    rows = []
    for k in range(10):
        m = b == k
        rows.append((int(m.sum()), conf[m].mean() if m.any() else np.nan,
                     hit[m].mean() if m.any() else np.nan))
    return rows


def ece(conf, hit):
    n = len(conf)
    return sum(c / n * abs(p - h) for c, p, h in reliability(conf, hit) if c)


def apply_table(table, raw):
    """models/local/confidence.json's map, as src/local/confidence.rs applies it."""
    out = np.zeros_like(raw)
    for j in range(raw.shape[1]):
        c = raw[:, j]
        out[:, j] = np.where(c > 0, np.interp(np.minimum(c, 1.0), fit.KNOTS, table[j]), 0.0)
    return out


def collect(work, clips, seeds):
    raw, cal, err = [], [], []
    for clip in clips:
        for s in seeds:
            r, e = fit.pairs(*fit.session(work, clip, s, raw=True))
            c, e2 = fit.pairs(*fit.session(work, clip, s, raw=False))
            if r.shape != c.shape or (e.size and np.abs(e - e2).max() > 1e-3):
                sys.exit(f"{clip} seed {s}: the raw and calibrated replays differ in more than "
                         "their confidences")
            raw.append(r)
            cal.append(c)
            err.append(e)
    return np.concatenate(raw), np.concatenate(cal), np.concatenate(err)


def report(title, raw, cal, err, table):
    hit = (err < fit.RADIUS_MM).astype(float)
    check = np.abs(apply_table(table, raw) - cal).max()
    print(f"**{title}**: {raw.shape[0]} tracked records, {raw.size} joints; the replay's "
          f"calibrated values against the table applied to its raw ones: max difference "
          f"{check:.1e}")
    print()
    print("| | ECE | Brier | Spearman (confidence, error) | records with all 15 >= 0.5 |")
    print("|---|---|---|---|---|")
    for name, c in (("raw peak", raw), ("calibrated", cal)):
        rho = np.corrcoef(ranks(c.ravel()), ranks(err.ravel()))[0, 1]
        allok = (c >= 0.5).all(axis=1).mean()
        print(f"| {name} | {ece(c.ravel(), hit.ravel()):.3f} | "
              f"{((c.ravel() - hit.ravel()) ** 2).mean():.3f} | {rho:+.3f} | "
              f"{100 * allok:.1f} % |")
    print()
    print("| calibrated confidence | joints | mean confidence | within 100 mm | mean error mm |")
    print("|---|---|---|---|---|")
    b = np.minimum((cal.ravel() * 10).astype(int), 9)
    for k, (n, p, h) in enumerate(reliability(cal.ravel(), hit.ravel())):
        lo, hi = BINS[k], BINS[k + 1]
        if not n:
            print(f"| [{lo:.1f}, {hi:.1f}) | 0 | - | - | - |")
            continue
        e = err.ravel()[b == k]
        print(f"| [{lo:.1f}, {hi:.1f}{']' if k == 9 else ')'} | {n} | {p:.3f} | "
              f"{100 * h:.1f} % | {e.mean():.1f} |")
    print()


def png(path, curves):
    """A reliability diagram: the diagonal, and per curve its bins' (mean confidence, fraction
    within 100 mm) joined by lines, dots sized by nothing (kept plain). Pure zlib PNG."""
    w = h = 420
    m = 30
    img = np.full((h, w, 3), 255, np.uint8)

    def to_px(x, y):
        return m + x * (w - 2 * m), h - m - y * (h - 2 * m)

    def line(p, q, col, thick=1):
        (x0, y0), (x1, y1) = to_px(*p), to_px(*q)
        n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        for t in np.linspace(0, 1, n):
            x, y = int(round(x0 + (x1 - x0) * t)), int(round(y0 + (y1 - y0) * t))
            img[max(y - thick, 0):y + thick + 1, max(x - thick, 0):x + thick + 1] = col

    for g in np.linspace(0, 1, 11):
        line((g, 0), (g, 1), (235, 235, 235), 0)
        line((0, g), (1, g), (235, 235, 235), 0)
    line((0, 0), (1, 0), (0, 0, 0), 0)
    line((0, 0), (0, 1), (0, 0, 0), 0)
    line((0, 0), (1, 1), (150, 150, 150), 0)
    for pts, col in curves:
        pts = [(p, hh) for n, p, hh in pts if n]
        for a, b in zip(pts, pts[1:]):
            line(a, b, col, 1)
        for p in pts:
            line(p, p, col, 3)
    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    open(path, "wb").write(data)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "confidence"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--png", default=os.path.join(ROOT, "docs", "img", "confidence_reliability.png"))
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    doc = json.load(open(os.path.join(ROOT, "models", "local", "confidence.json")))
    table = np.array(doc["models"][0]["table"])
    print(f"Shipped CNN (f32), fused camera, hop 5; seeds {a.seeds}; a joint is a hit when it "
          f"lies within 100 mm of the truth after the frame's Procrustes alignment; `tracked` "
          f"records")
    print()
    sets = [("tune clips, fitted on (" + ", ".join(fit.TUNE) + ")", fit.TUNE),
            ("report clips, held out (" + ", ".join(REPORT) + ")", REPORT)]
    for title, clips in sets:
        raw, cal, err = collect(a.work, clips, a.seeds)
        report(title, raw, cal, err, table)
    hit = (err < fit.RADIUS_MM).astype(float).ravel()
    png(a.png, [(reliability(raw.ravel(), hit), (200, 60, 40)),
                (reliability(cal.ravel(), hit), (30, 90, 200))])
    print(f"Reliability diagram of the report clips: {os.path.relpath(a.png, ROOT)} (x: mean "
          f"confidence of a bin, y: fraction within 100 mm; red raw peaks, blue calibrated, grey "
          f"the diagonal)")


if __name__ == "__main__":
    main()

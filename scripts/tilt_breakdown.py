#!/usr/bin/env python3
"""The detectors' errors by how far the wearer's body leans from upright (issue 17, build item 1).

Reads the replays `scripts/report_table.py` made (run it first for the role; nothing is
replayed here). Per frame, the body's tilt is the angle between the truth's hip-to-neck vector
and the world's up axis (0 deg standing, 90 deg lying, 180 deg upside down: cartwheels and
handstands), and each row's error is that frame's PA-MPJPE (its own similarity alignment to the
truth, as `egopose eval`). For each role and detector it prints, per tilt bin, the frames and
the raw and full rows' PA-MPJPE, pooled over the seeds, on the frames both rows score.

It shows where the fitted detector (mode b', fitted on the tune clips) falls short of the CNN
on the report clips: the tune clips hold almost no frames with the body past 90 deg, so the
CNN's much larger errors there cannot be fitted from them. Nothing is chosen on these numbers.

Usage: python3 scripts/tilt_breakdown.py [--roles tune report] [--detectors model fitted]
       [--seeds 1 2 3] [--work out/report]
"""
import argparse
import os
import sys
import tomllib

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
sys.path.insert(0, os.path.join(ROOT, "models", "train"))
from fit_confidence import procrustes_residuals  # noqa: E402  (one Umeyama)
from gain_breakdown import read, retarget  # noqa: E402  (one pose-CSV reader, one re-target)
from report_table import det_tag  # noqa: E402  (the fitted detector's cache tag)
from tilt_labels import BINS, tilt_deg as tilt_many  # noqa: E402  (one tilt, one set of bands)


def tilt_deg(g):
    """The angle (degrees) between the hip-to-neck vector of world joints `g` and world up (+z)."""
    return float(tilt_many(g[None])[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--roles", nargs="+", default=["tune", "report"])
    ap.add_argument("--detectors", nargs="+", default=["model", "fitted"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--min-seconds", type=float, default=3.0)
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "report"))
    a = ap.parse_args()
    split = tomllib.load(open(os.path.join(ROOT, "models", "train", "split.toml"), "rb"))
    print("PA / BA-MPJPE (mm) per frame by the body's tilt from upright (truth's hip-to-neck "
          "vector against world up), raw -> full, pooled over seeds " + str(a.seeds))
    print()
    print("| role | detector | tilt | frames | share | PA raw | PA full | change | BA raw | BA full "
          "| change |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for role in a.roles:
        for det in a.detectors:
            tag = det_tag(det)
            tilt, err, ba = [], {"raw": [], "full": []}, {"raw": [], "full": []}
            for c in split["val"]:
                if c["role"] != role:
                    continue
                name = os.path.splitext(os.path.basename(c["clip"]))[0]
                for s in a.seeds:
                    d = os.path.join(a.work, f"{name}_s{s}")
                    files = {r: os.path.join(d, f"{tag}_{r}.csv") for r in err}
                    gtp = os.path.join(d, "gt.csv")
                    if not all(os.path.exists(f) for f in [*files.values(), gtp]):
                        continue
                    gt = read(gtp)
                    if len(gt) < a.min_seconds * 25:
                        continue
                    rows = {r: read(f) for r, f in files.items()}
                    for k, (_, g) in gt.items():
                        if any(k not in rows[r] or rows[r][k][0].startswith("invalid")
                               for r in rows):
                            continue
                        tilt.append(tilt_deg(g))
                        for r in rows:
                            p = rows[r][k][1]
                            err[r].append(1000 * procrustes_residuals(p, g).mean())
                            ba[r].append(1000 * procrustes_residuals(retarget(p), retarget(g)).mean())
            if not tilt:
                print(f"| {role} | {det} | no replays found: run scripts/report_table.py "
                      f"--role {role} first | | | | | | | | |")
                continue
            t = np.array(tilt)
            e = {r: np.array(v) for r, v in err.items()}
            b = {r: np.array(v) for r, v in ba.items()}
            for lo, hi in BINS + [(0, 181)]:
                m = (t >= lo) & (t < hi)
                if not m.any():
                    continue
                label = "all" if (lo, hi) == (0, 181) else f"{lo}-{min(hi, 180)} deg"
                cells = []
                for x in (e, b):
                    raw, full = x["raw"][m].mean(), x["full"][m].mean()
                    cells += [f"{raw:.1f}", f"{full:.1f}", f"{100 * (full - raw) / raw:+.1f} %"]
                print(f"| {role} | {det} | {label} | {m.sum()} | {100 * m.mean():.1f} % | "
                      + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

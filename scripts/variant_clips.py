#!/usr/bin/env python3
"""Per clip, one full-row variant of scripts/report_table.py against another, from the scores
report_table.py has already written in its --work folder (no replays are run here).

    python3 scripts/variant_clips.py [--work out/report] [--detector model] BASE VARIANT...

BASE and each VARIANT name a full row by the --full-args it was replayed with, as report_table.py
tags its files: '' for the default, e.g. '--local-w pose_robust=0.2'. For each clip (pooled over
the seeds both were scored on, frame-weighted) it prints the change of the full row's Global, PA
and BA-MPJPE, then on how many clips each metric got better: a pooled gain that comes from one
clip shows up here (the solver's module doc, "A robust pose term").
"""
import argparse
import collections
import glob
import json
import os

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
METRICS = ["global_mpjpe", "pa_mpjpe", "ba_mpjpe"]


def tag(args):
    """report_table.py's file tag for a full row replayed with these --full-args."""
    t = "_".join(args.split())
    return "" if not t else "_" + "".join(c if c.isalnum() or c in ".=" else "_" for c in t)


def full_row(path):
    r = json.load(open(path))["runs"][0]
    row = next(x for x in r["rows"] if x["name"] == "full")
    return r["frames_common"], np.array([row["metrics"][m] for m in METRICS])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "report"))
    ap.add_argument("--detector", default="model")
    ap.add_argument("base")
    ap.add_argument("variants", nargs="+")
    a = ap.parse_args()
    d = a.detector
    name = lambda args: os.path.join(f"eval2_{d}_{d}_raw_{d}_full{tag(args)}.json")
    for v in a.variants:
        acc = collections.defaultdict(lambda: np.zeros(4))
        for s in sorted(glob.glob(os.path.join(a.work, "*_s*"))):
            b, f = os.path.join(s, name(a.base)), os.path.join(s, name(v))
            if not (os.path.exists(b) and os.path.exists(f)):
                continue
            n, mb = full_row(b)
            _, mv = full_row(f)
            acc[os.path.basename(s).rsplit("_s", 1)[0]] += np.r_[(mv - mb) * n, n]
        print(f"full row '{v}' against '{a.base}', {d}: change in mm, frame-weighted over seeds")
        better = np.zeros(3, int)
        for clip, x in sorted(acc.items()):
            dx = x[:3] / x[3]
            better += dx < 0
            print(f"  {clip:16s} {int(x[3]):6d} frames  Global {dx[0]:+6.2f}  PA {dx[1]:+6.2f}  BA {dx[2]:+6.2f}")
        print(f"  better on {better[0]} / {better[1]} / {better[2]} of {len(acc)} clips (Global / PA / BA)")


if __name__ == "__main__":
    main()

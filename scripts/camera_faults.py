#!/usr/bin/env python3
"""The camera rows of docs/reliability.md's fault table: a held-out session replayed with each
camera fault injected (`egopose replay --faults SPEC --fault-seed SEED`), the shipped CNN and
the fused camera, 3 seeds (the simulation's and the faults' seed alike).

Per fault: the replay's exit code, the ledger (frames + gap frames = records), the statuses,
and Global / PA-MPJPE over the scored (tracked or coasting) frames beside the clean session's.
Frames the stream never saw (a random drop of the first or the last frame) are left out of the
truth, as the ledger leaves them out of the records.

Deterministic from the seeds; finished replays are kept in --work and reused (delete it to
start over). Progress on stderr.

Usage: python3 scripts/camera_faults.py [--clip cmu_daz/60_05.bvh] [--work out/faults]
(needs a release build: cargo build --release; the clip from ../shared/data)
"""
import argparse
import collections
import json
import os
import re
import statistics
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.path.join(ROOT, "target", "release", "egopose")
DATA = os.path.join(ROOT, "..", "shared", "data")
FAULTS = [("clean", ""),
          ("5 % of frames dropped at random", "drop~0.05"),
          ("30-frame camera outage", "drop@100+30"),
          ("3 duplicated frames", "dup@50,dup@150,dup@250"),
          ("5 frames of the wrong size", "size@120+5"),
          ("10 black + 10 white frames", "black@100+10,white@200+10"),
          ("all of these at once",
           "drop~0.05,drop@100+30,dup@50,dup@150,size@220+5,black@260+10,white@300+10")]


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    return r.returncode, r.stdout + r.stderr


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip", default="cmu_daz/60_05.bvh")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "faults"))
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    clip = os.path.splitext(os.path.basename(a.clip))[0]
    print(f"{a.clip} (a held-out clip no tuning looked at), shipped CNN, fused camera, hop 5; "
          f"seeds {a.seeds}; Global / PA-MPJPE mean over the seeds")
    print()
    print("| fault | exit codes | ledger (seed 1) | statuses (seed 1) | Global mm | PA mm |")
    print("|---|---|---|---|---|---|")
    for title, spec in FAULTS:
        codes, glob_mm, pa_mm, ledger, statuses = [], [], [], None, None
        for s in a.seeds:
            rec = os.path.join(a.work, f"{clip}_s{s}.mcap")
            gt = os.path.join(a.work, f"{clip}_s{s}_gt.csv")
            if not os.path.exists(rec):
                print(f"sim {a.clip} seed {s}", file=sys.stderr, flush=True)
                rc, out = run([EXE, "sim", os.path.join(DATA, a.clip), "--seed", str(s),
                               "--out", rec + ".tmp"])
                if rc != 0:
                    sys.exit(out)
                os.rename(rec + ".tmp", rec)
            tag = re.sub(r"[^a-z0-9]+", "_", spec) or "clean"
            pred = os.path.join(a.work, f"{clip}_s{s}_{tag}.csv")
            log = pred + ".log"
            if not os.path.exists(log):
                print(f"replay seed {s} {spec or 'clean'}", file=sys.stderr, flush=True)
                cmd = [EXE, "replay", rec, "--out", pred, "--gt", gt, "--no-progress",
                       "--fault-seed", str(s)] + (["--faults", spec] if spec else [])
                rc, out = run(cmd)
                with open(log, "w") as f:
                    f.write(f"rc {rc}\n{out}")
            text = open(log).read()
            codes.append(int(re.search(r"rc (\d+)", text)[1]))
            if ledger is None:
                m = re.search(r"ledger: (frames \d+ \+ gap frames \d+ = \d+; records \d+)", text)
                ledger = m[1]
                rows = [l.split(",", 3) for l in open(pred).read().splitlines()[1:]]
                statuses = ", ".join(f"{k} {v}" for k, v in
                                     sorted(collections.Counter(r[2] for r in rows).items()))
            frames = [int(l.split(",", 1)[0]) for l in open(pred).read().splitlines()[1:]]
            lo, hi = min(frames), max(frames)
            lines = open(gt).read().splitlines()
            cut = pred + ".gt.csv"
            with open(cut, "w") as f:
                f.write("\n".join([lines[0]] + [l for l in lines[1:]
                                                if lo <= int(l.split(",", 1)[0]) <= hi]) + "\n")
            rc, out = run([EXE, "eval", pred, cut, "--json"])
            if rc != 0:
                sys.exit(out)
            d = json.loads(out)
            glob_mm.append(d["global_mpjpe"])
            pa_mm.append(d["pa_mpjpe"])
        print(f"| {title} (`{spec or '-'}`) | {codes} | {ledger} | {statuses} | "
              f"{statistics.fmean(glob_mm):.1f} | {statistics.fmean(pa_mm):.1f} |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""docs/reliability.md's fault table: a held-out session replayed with each fault injected
(`egopose replay --faults SPEC --fault-seed SEED`), the shipped CNN and the fused camera, 3
seeds (the simulation's and the faults' seed alike).

Per fault: the replay's exit code, the ledger (frames + gap frames = records), the statuses,
Global / PA-MPJPE over the scored (tracked or coasting) frames and Global MPJPE over the
`tracked` frames alone, beside the clean session's; for the IMU and VO faults, how long after
the fault ends the first `tracked` record comes and how many status changes follow.
Frames the stream never saw (a random drop of the first or the last frame) are left out of the
truth, as the ledger leaves them out of the records.

Deterministic from the seeds; finished replays are kept in --work and reused (delete it to
start over). Progress on stderr.

Usage: python3 scripts/faults_table.py [--clip cmu_daz/60_05.bvh] [--work out/faults]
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
           "drop~0.05,drop@100+30,dup@50,dup@150,size@220+5,black@260+10,white@300+10"),
          ("1 s IMU gap", "imu-gap@6+1"),
          ("IMU saturated (±16 g, ±2000 °/s) for 0.5 s", "imu-sat@6+0.5"),
          ("IMU NaN for 0.1 s", "imu-nan@6+0.1"),
          ("gyro bias step of 0.05 rad/s", "gyro-bias@6:0.05"),
          ("VO lost for 2 s", "vo-lost@6+2"),
          ("VO reset (new origin, yaw and scale)", "vo-reset@6"),
          ("no VO at all", "vo-none")]


def fault_end_s(spec):
    """When a timed IMU or VO fault ends (s from the start), or None."""
    m = re.match(r"(imu-gap|imu-sat|imu-nan|vo-lost)@([\d.]+)\+([\d.]+)$", spec)
    if m:
        return float(m[2]) + float(m[3])
    m = re.match(r"(gyro-bias|vo-reset)@([\d.]+)", spec)
    return float(m[2]) if m else None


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
    print("| fault | exit codes | ledger (seed 1) | statuses (seed 1) | Global mm | PA mm | "
          "Global, tracked only, mm | first tracked after the fault, s | status changes after |")
    print("|---|---|---|---|---|---|---|---|---|")
    for title, spec in FAULTS:
        codes, glob_mm, pa_mm, ledger, statuses = [], [], [], None, None
        tracked_mm, back_s, changes = [], [], []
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
            # Global MPJPE over the tracked frames alone: coasting rows marked invalid.
            rows = [l.split(",") for l in open(pred).read().splitlines()[1:]]
            only = pred + ".tracked.csv"
            with open(only, "w") as f:
                f.write(open(pred).read().splitlines()[0] + "\n")
                for r in rows:
                    if r[2] == "coasting":
                        r = r[:2] + ["invalid:no_camera_pose"] + r[3:]
                    f.write(",".join(r) + "\n")
            rc, out = run([EXE, "eval", only, cut, "--json"])
            tracked_mm.append(json.loads(out)["global_mpjpe"] if rc == 0 else float("nan"))
            end = fault_end_s(spec)
            if end is not None:
                t0 = int(rows[0][1])
                after = [(int(r[1]) - t0, r[2]) for r in rows if int(r[1]) - t0 >= end * 1e9]
                first = next((t for t, st in after if st == "tracked"), None)
                back_s.append(float("nan") if first is None else first * 1e-9 - end)
                changes.append(sum(1 for x, y in zip(after, after[1:]) if x[1] != y[1]))
        back = "-" if not back_s else ", ".join(f"{b:.2f}" for b in back_s)
        chg = "-" if not changes else ", ".join(str(c) for c in changes)
        print(f"| {title} (`{spec or '-'}`) | {codes} | {ledger} | {statuses} | "
              f"{statistics.fmean(glob_mm):.1f} | {statistics.fmean(pa_mm):.1f} | "
              f"{statistics.fmean(tracked_mm):.1f} | {back} | {chg} |")


if __name__ == "__main__":
    main()

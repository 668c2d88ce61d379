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
import shlex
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
          ("no VO at all", "vo-none"),
          ("2 frame timestamps going backwards (50 ms)", "back@150+2"),
          ("camera stall: 10 frames withheld, no sequence gap", "stall@150+10"),
          ("camera clock steps 1 s forward", "tjump@150"),
          ("IMU infinite for 0.1 s", "imu-inf@6+0.1"),
          ("IMU samples out of order for 0.5 s", "imu-order@6+0.5"),
          ("IMU clock 20 ms behind the camera's from 6 s", "imu-skew@6:-20"),
          ("IMU clock steps 1 s forward", "imu-skew@6:1000"),
          ("VO at 5 Hz for 3 s", "vo-rate@6+3:5"),
          ("everything at once",
           "drop~0.05,drop@100+30,dup@50,size@220+5,black@260+10,white@300+10,back@150,"
           "imu-gap@6+1,imu-sat@9+0.5,gyro-bias@11:0.05,vo-lost@4+1,vo-reset@8")]


def fault_end_s(spec):
    """When the last timed IMU or VO fault ends (s from the start), or None."""
    ends = []
    for item in spec.split(","):
        m = re.match(r"(imu-gap|imu-sat|imu-nan|imu-inf|imu-order|vo-lost|vo-rate)"
                     r"@([\d.]+)\+([\d.]+)", item)
        if m:
            ends.append(float(m[2]) + float(m[3]))
            continue
        m = re.match(r"(gyro-bias|vo-reset|imu-skew)@([\d.]+)", item)
        if m:
            ends.append(float(m[2]))
    return max(ends) if ends else None


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    return r.returncode, r.stdout + r.stderr


def run_json(cmd):
    """A command's exit code and its standard output alone (warnings go to stderr)."""
    r = subprocess.run(cmd, capture_output=True, text=True)
    return r.returncode, r.stdout if r.returncode == 0 else r.stdout + r.stderr


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip", default="cmu_daz/60_05.bvh")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "faults"))
    ap.add_argument("--tune", action="store_true",
                    help="the clip is a tune clip (says so in the title)")
    ap.add_argument("--only", nargs="+", help="run only the faults whose spec is one of these "
                    "('-' is the clean session)")
    ap.add_argument("--replay-args", default="",
                    help="more arguments for egopose replay (tuning: '--detector noisy "
                    "--fusion-set recover_poses=5'); use a --work of its own")
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    clip = os.path.splitext(os.path.basename(a.clip))[0]
    kind = ("a tune clip (choices may look at it)" if a.tune
            else "a held-out report clip no tuning looked at")
    detector = "noisy detector" if "noisy" in a.replay_args else "shipped CNN"
    print(f"{a.clip} ({kind}), {detector}, fused camera, hop 5; "
          f"seeds {a.seeds}; Global / PA-MPJPE mean over the seeds")
    print()
    print("| fault | exit codes | ledger (seed 1) | statuses (seed 1) | Global mm | PA mm | "
          "Global, tracked only, mm | first tracked from the start, s | first tracked after "
          "the fault ends, s | tracked/not changes after |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    faults = [f for f in FAULTS if a.only is None or (f[1] or "-") in a.only]
    for title, spec in faults:
        codes, glob_mm, pa_mm, ledger, statuses = [], [], [], None, None
        tracked_mm, back_s, changes, start_s = [], [], [], []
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
                cmd += shlex.split(a.replay_args)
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
            # A stall withholds frames without a sequence gap: the records after it are the
            # truth's frames N later, renumbered.
            stalls = [(int(m[1]), int(m[2])) for m in re.finditer(r"stall@(\d+)\+(\d+)", spec)]
            truth = []
            for l in lines[1:]:
                k, rest = l.split(",", 1)
                k = int(k)
                if any(a <= k < a + n for a, n in stalls):
                    continue
                k -= sum(n for a, n in stalls if k >= a + n)
                truth.append((k, rest))
            cut = pred + ".gt.csv"
            with open(cut, "w") as f:
                f.write("\n".join([lines[0]] + [f"{k},{rest}" for k, rest in truth
                                                if lo <= k <= hi]) + "\n")
            rc, out = run_json([EXE, "eval", pred, cut, "--json"])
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
            rc, out = run_json([EXE, "eval", only, cut, "--json"])
            tracked_mm.append(json.loads(out)["global_mpjpe"] if rc == 0 else float("nan"))
            t0 = int(rows[0][1])
            first = next((int(r[1]) - t0 for r in rows if r[2] == "tracked"), None)
            start_s.append(float("nan") if first is None else first * 1e-9)
            # The clean session's figures after 6 s (where the timed faults begin) are the
            # baseline of the faulty ones': the clip's own VO losses change the status too.
            end = fault_end_s(spec) if spec else 6.0
            if end is not None:
                after = [(int(r[1]) - t0, r[2] == "tracked") for r in rows
                         if int(r[1]) - t0 >= end * 1e9]
                first = next((t for t, tr in after if tr), None)
                back_s.append(float("nan") if first is None else first * 1e-9 - end)
                changes.append(sum(1 for x, y in zip(after, after[1:]) if x[1] != y[1]))
        back = "-" if not back_s else ", ".join(f"{b:.2f}" for b in back_s)
        chg = "-" if not changes else ", ".join(str(c) for c in changes)
        start = ", ".join(f"{b:.2f}" for b in start_s)
        print(f"| {title} (`{spec or '-'}`) | {codes} | {ledger} | {statuses} | "
              f"{statistics.fmean(glob_mm):.1f} | {statistics.fmean(pa_mm):.1f} | "
              f"{statistics.fmean(tracked_mm):.1f} | {start} | {back} | {chg} |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""When to emit: the hop 1..5 / prepad table of the README's Latency section.

For each clip and seed: `egopose sim` (seeded, deterministic), then `egopose replay` with the
shipped CNN (mode a) and the fused camera once per setting, each under `taskset -c 0` (one
core), and `egopose eval --json` against the truth. Per setting it reports, as mean ± sd over
the seeds (each seed's value the mean over the clips):
- the emit wait (frame time to the tick that emits it, replay clock: median and p99 over all
  records) and the step time (median and p99 per frame on one core): the latency is their sum;
- Global / PA / BA-MPJPE (mm) and jitter (m/s^2) over the scored frames.
Then, with --live, the capture-to-send latency of `egopose run` playing one session in real
time on one core (`mcap:` sources, median / p99 / max over its records) for each setting.

Everything is re-run deterministically from the seeds; finished steps are kept in --work and
skipped on a re-run (delete the directory to start over). Progress goes to stderr.

The clips are held-out validation clips (models/train/split.toml) that no tuning step looked at
(README, "Honest numbers"): the even-indexed half of the split tuned the solver's weights and
001_08, 94_08, 135_06 the fusion, so these are from the odd-indexed half, minus those.

Usage: python3 scripts/latency_table.py [--seeds 1 2 3] [--work out/latency] [--live]
(needs a release build: cargo build --release; the clips from ../shared/data)
"""
import argparse
import json
import os
import re
import statistics
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.path.join(ROOT, "target", "release", "egopose")
DATA = os.path.join(ROOT, "..", "shared", "data")
CLIPS = ["cmu_cc3/002_10.bvh", "cmu_daz/60_05.bvh", "cmu_jump/85_05.txt", "cmu_jump/13_19.txt"]
# (name, hop, prepad)
SETTINGS = [("hop 5", 5, False), ("hop 4", 4, False), ("hop 3", 3, False),
            ("hop 2", 2, False), ("hop 1", 1, False), ("hop 5 + prepad", 5, True),
            ("hop 2 + prepad", 2, True), ("hop 1 + prepad", 1, True)]


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def run(cmd, out=None):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{r.stdout}\n{r.stderr}")
    if out:
        with open(out, "w") as f:
            f.write(r.stdout)
    return r.stdout


def replay_numbers(text):
    m = re.search(r"emit wait mean [\d.]+ ms, median ([\d.]+) ms, p99 ([\d.]+) ms", text)
    s = re.search(r"step per frame: median ([\d.]+) ms, p99 ([\d.]+) ms", text)
    if not (m and s):
        sys.exit(f"cannot read the replay's summary:\n{text}")
    return [float(m[1]), float(m[2]), float(s[1]), float(s[2])]


def one(work, clip, seed, name, hop, prepad):
    tag = os.path.splitext(os.path.basename(clip))[0] + f"_s{seed}"
    rec = os.path.join(work, tag + ".mcap")
    if not os.path.exists(rec):
        log(f"  sim {clip} seed {seed}")
        run([EXE, "sim", os.path.join(DATA, clip), "--seed", str(seed), "--out", rec + ".tmp"])
        os.rename(rec + ".tmp", rec)
    key = f"{tag}_hop{hop}{'_prepad' if prepad else ''}"
    res = os.path.join(work, key + ".json")
    if os.path.exists(res):
        with open(res) as f:
            return json.load(f)
    log(f"  replay {key}")
    pred, gt = os.path.join(work, key + ".csv"), os.path.join(work, tag + "_gt.csv")
    cmd = ["taskset", "-c", "0", EXE, "replay", rec, "--out", pred, "--gt", gt,
           "--hop", str(hop), "--no-progress", "--prepad" if prepad else "--no-prepad"]
    wait_p50, wait_p99, step_p50, step_p99 = replay_numbers(run(cmd))
    e = json.loads(run([EXE, "eval", pred, gt, "--json"]))
    r = {"wait_p50": wait_p50, "wait_p99": wait_p99, "step_p50": step_p50,
         "step_p99": step_p99, "global": e["global_mpjpe"], "pa": e["pa_mpjpe"],
         "ba": e["ba_mpjpe"], "jitter": e["jitter_pred_m_s2"]}
    with open(res + ".tmp", "w") as f:
        json.dump(r, f)
    os.rename(res + ".tmp", res)
    return r


def live(work, clip, seed, name, hop, prepad):
    tag = os.path.splitext(os.path.basename(clip))[0] + f"_s{seed}"
    rec = os.path.join(work, tag + ".mcap")
    cfg = os.path.join(work, f"live_hop{hop}_{prepad}.toml")
    with open(cfg, "w") as f:
        f.write(f'[camera]\nsource = "mcap:{rec}"\n[imu]\nsource = "mcap:{rec}"\n'
                f'[vo]\nsource = "mcap:{rec}"\n[pipeline]\nhop = {hop}\n'
                f'prepad = {"true" if prepad else "false"}\n')
    log(f"  run (real time, one core) {tag} {name}")
    out = run(["taskset", "-c", "0", EXE, "run", "--config", cfg, "--no-health", "--out",
               os.path.join(work, f"live_{tag}_hop{hop}_{prepad}.csv")])
    m = re.search(r"capture-to-send over (\d+) records: median ([\d.]+) ms, p99 ([\d.]+) ms, "
                  r"max ([\d.]+) ms", out)
    if not m:
        sys.exit(f"cannot read the run's latency line:\n{out}")
    return int(m[1]), float(m[2]), float(m[3]), float(m[4])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "latency"))
    ap.add_argument("--live", action="store_true")
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    rows = []
    for name, hop, prepad in SETTINGS:
        log(f"{name}:")
        per_seed = []
        for seed in a.seeds:
            rs = [one(a.work, c, seed, name, hop, prepad) for c in CLIPS]
            per_seed.append({k: statistics.fmean(r[k] for r in rs) for k in rs[0]})
        rows.append((name, per_seed))

    def ms(vals):
        m = statistics.fmean(vals)
        sd = statistics.stdev(vals) if len(vals) > 1 else 0.0
        return f"{m:.1f} ± {sd:.1f}"

    print(f"Mode (a), the shipped CNN, fused camera; clips {', '.join(CLIPS)}; seeds {a.seeds}; "
          "mean ± sd over seeds of the mean over clips; step times on one core (taskset -c 0)")
    print()
    print("| setting | wait p50 ms | wait p99 ms | step p50 ms | step p99 ms | Global mm | "
          "PA mm | BA mm | jitter m/s² |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, ps in rows:
        cells = [ms([p[k] for p in ps]) for k in
                 ["wait_p50", "wait_p99", "step_p50", "step_p99", "global", "pa", "ba", "jitter"]]
        print(f"| {name} | " + " | ".join(cells) + " |")
    # The live default's accuracy cost against the offline tables' hop 5, paired per clip and
    # seed (the same session replayed both ways; results cached by one()).
    print()
    cost = {k: [] for k in ["pa", "global", "ba"]}
    for seed in a.seeds:
        for c in CLIPS:
            x, y = one(a.work, c, seed, "hop 1 + prepad", 1, True), one(a.work, c, seed, "hop 5", 5, False)
            for k in cost:
                cost[k].append(x[k] - y[k])
    print("hop 1 + prepad against hop 5, paired per clip and seed (mm): " + "; ".join(
        f"{k} {statistics.fmean(v):+.2f} ({min(v):+.1f} to {max(v):+.1f})" for k, v in cost.items()))
    if a.live:
        print()
        clip, seed = CLIPS[1], a.seeds[0]
        print(f"`egopose run` in real time on one core, {clip} seed {seed} (mcap sources):")
        print()
        print("| setting | records | capture-to-send median ms | p99 ms | max ms |")
        print("|---|---|---|---|---|")
        for name, hop, prepad in SETTINGS:
            if (hop, prepad) in [(5, False), (1, False), (1, True), (2, True)]:
                n, p50, p99, mx = live(a.work, clip, seed, name, hop, prepad)
                print(f"| {name} | {n} | {p50:.1f} | {p99:.1f} | {mx:.1f} |")


if __name__ == "__main__":
    main()

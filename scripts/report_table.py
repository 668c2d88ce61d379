#!/usr/bin/env python3
"""The paper's table on the split's report clips, over seeds (issue 17): mean ± sd.

Every held-out clip of models/train/split.toml has a role: `tune` (any choice may look at it)
or `report` (the README's numbers; nothing is chosen on them). For each clip of the chosen role
that lasts at least --min-seconds (the jog and run clips of 0.8-1.3 s are too short for a
segment pipeline and its fusion to settle), each seed and each detector (noisy: mode b;
fitted: mode b', scripts/fitted_detector.py drawn from the session's truth with the session's
seed and replayed with --detections, docs/fitted_detector.md; model: the shipped CNN in tract,
mode a), `egopose sim` records a session, `egopose replay` replays it
once per row with the fused camera, and `egopose eval --gt --row ... --json` scores it (every
row on the same frames; Global MPJPE with the paper's similarity alignment per 100-frame
window, and beside it rigid-aligned, which keeps a wrong metric scale in the error). Per seed the
clips are pooled frame-weighted (each metric is a mean over frames); the table gives the mean
and the sample sd over seeds of each pooled metric and of each row's change against raw.

--sweep-smooth S...: only the raw and +Smooth rows, once per smoothing width S (frames), to
choose +Smooth's width on the tune clips like the method's weights (`--role tune`).

--wearer-bones truth|height|raw: the full row with the bone term held to the session's own
bone lengths (`egopose replay --bone-lengths`): the truth's medians (an oracle: what a wearer's
measured lengths can give), the standard body's lengths scaled to the truth's total (what a
wearer's height can give), or the raw row's (the detector's own over the whole session).
EGOPOSE_EXE names another egopose binary (default target/release/egopose).

Deterministic from the seeds; sessions and replays are kept in --work and reused. Progress on
stderr.

--sim-args='--sensor module': every session's frames drawn through a camera module (auto-exposure,
noise at the gain, motion blur, rolling shutter; docs/dataset.md); IMU, VO and truth unchanged.

Usage: python3 scripts/report_table.py [--role report] [--seeds 1 2 3] [--detectors noisy fitted model]
       [--smooth-sigma X] [--rows ...] [--full-args='...'] [--wearer-bones truth|height|raw]
       [--sim-args='...']
       [--work out/report]
(needs a release build: cargo build --release; the clips from ../shared/data)
"""
import argparse
import hashlib
import json
import os
import subprocess
import sys
import tomllib

import numpy as np

from gain_breakdown import MEAN3D_BONE_LENGTHS, PARENTS, read  # skeleton's constants, the CSV reader

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.environ.get("EGOPOSE_EXE", os.path.join(ROOT, "target", "release", "egopose"))
DATA = os.path.join(ROOT, "..", "shared", "data")
ROWS = ["raw", "smooth", "no-local", "no-global", "full"]
NAMES = {"raw": "local + VO (raw)", "smooth": "+ Gaussian smoothing", "no-local": "w/o local optim.",
         "no-global": "w/o global optim.", "full": "full method"}
METRICS = ["global_mpjpe", "pa_mpjpe", "ba_mpjpe", "global_rigid_mpjpe"]
# The smooth row's width (frames), chosen on the tune clips with --sweep-smooth (mode a, the
# CNN, seeds 1-3; docs/eval.md, "Report clips").
SMOOTH_SIGMA = 2.0


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)}: {r.stdout}{r.stderr}")
    return r.stdout


def clips_of(role):
    split = tomllib.load(open(os.path.join(ROOT, "models", "train", "split.toml"), "rb"))
    return [c["clip"] for c in split["val"] if c["role"] == role]


def session(work, clip, seed):
    name = os.path.splitext(os.path.basename(clip))[0]
    d = os.path.join(work, f"{name}_s{seed}")
    os.makedirs(d, exist_ok=True)
    rec = os.path.join(d, "session.mcap")
    # the sim arguments a session was made with, so a --work of other sessions is not reused
    made = os.path.join(d, "sim_args.txt")
    want = " ".join(SIM_ARGS)
    if os.path.exists(rec):
        have = open(made).read() if os.path.exists(made) else ""
        if have != want:
            sys.exit(f"{rec}: made with sim arguments {have!r}, asked {want!r}; use another --work")
    else:
        print(f"sim {clip} seed {seed} {want}", file=sys.stderr, flush=True)
        run([EXE, "sim", os.path.join(DATA, clip), "--seed", str(seed), "--out", rec + ".tmp"]
            + SIM_ARGS)
        with open(made, "w") as fh:
            fh.write(want)
        os.rename(rec + ".tmp", rec)
    return d, rec


# --sim-args: extra `egopose sim` arguments of every session (e.g. --sensor module).
SIM_ARGS = []


FULL_ARGS = []
# --wearer-bones: where the full row's bone term takes the wearer's lengths from (None: each
# segment's mean, the default).
WEARER = [None]


def session_bone_lengths(csv):
    """Each bone's median length (metres, skeleton::BONES order) over a pose CSV's frames that
    are not invalid: from gt.csv the wearer's true lengths; from the raw row the detector's own."""
    p = np.array([pose for status, pose in read(csv).values() if not status.startswith("invalid")])
    return [float(np.median(np.linalg.norm(p[:, j] - p[:, PARENTS[j]], axis=1)))
            for j in range(1, 15)]


def det_tag(det):
    """A detector's name in cached file names: the fitted detector's carries its parameters'
    hash, so a refit never reuses stale replays."""
    if det != "fitted":
        return det
    blob = open(os.path.join(ROOT, "models", "detector", "cnn_errors.json"), "rb").read()
    return "fitted" + hashlib.sha256(blob).hexdigest()[:8]


def truth_detections(d, rec):
    """A session's truth as a detections file (the noisy detector at noise 0: exact pixels and
    depths, a peak under 0.7 where the body hides the joint), made if missing."""
    truth = os.path.join(d, "truth_det.csv")
    if not os.path.exists(truth):
        run([EXE, "replay", rec, "--variant", "raw", "--detector", "noisy", "--noise-scale", "0",
             "--no-progress", "--out", os.path.join(d, "scratch.csv"),
             "--write-detections", truth + ".tmp"])
        os.rename(truth + ".tmp", truth)
    return truth


def fitted_detections(d, rec, seed):
    """The fitted detector's output for a session (scripts/fitted_detector.py, seeded with the
    session's seed), made if missing from the session's truth in detections form."""
    truth = truth_detections(d, rec)
    det = os.path.join(d, det_tag("fitted") + "_det.csv")
    if not os.path.exists(det):
        run([sys.executable, os.path.join(ROOT, "scripts", "fitted_detector.py"), truth,
             "--seed", str(seed), "--out", det])
    return det


def replay(d, rec, clip, seed, det, row, sigma):
    """The pose CSV of one row (made if missing); the first replay also writes gt.csv."""
    gt = os.path.join(d, "gt.csv")
    tag = f"{det_tag(det)}_{row}" + (f"_sg{sigma:g}" if row == "smooth" else "")
    extra_full = list(FULL_ARGS) if row == "full" else []
    if row == "full" and WEARER[0]:
        raw = replay(d, rec, clip, seed, det, "raw", sigma)  # also writes gt.csv
        src = raw if WEARER[0] == "raw" else gt
        lengths = session_bone_lengths(src)
        if WEARER[0] == "height":
            # The standard body's proportions scaled to the wearer's size (all bones' sum), as
            # from a height the wearer enters.
            k = sum(lengths) / sum(MEAN3D_BONE_LENGTHS)
            lengths = [k * x for x in MEAN3D_BONE_LENGTHS]
        extra_full += ["--bone-lengths", ",".join(f"{x:.4f}" for x in lengths)]
        tag_extra = f"_bones_{WEARER[0]}"
    else:
        tag_extra = ""
    if extra_full and FULL_ARGS:
        tag += "_" + "".join(c if c.isalnum() or c in ".=" else "_" for c in "_".join(FULL_ARGS))
    tag += tag_extra
    pred = os.path.join(d, tag + ".csv")
    if not os.path.exists(pred):
        print(f"replay {clip} seed {seed} {det} {tag}", file=sys.stderr, flush=True)
        extra = ["--gt", gt] if not os.path.exists(gt) else []
        if row == "smooth":
            extra += ["--smooth-sigma", str(sigma)]
        extra += extra_full
        source = (["--detections", fitted_detections(d, rec, seed)] if det == "fitted"
                  else ["--detector", det, "--seed", str(seed)])
        run([EXE, "replay", rec, "--variant", row, *source, "--no-progress", "--out",
             pred + ".tmp", *extra])
        os.rename(pred + ".tmp", pred)
    return pred


def score(work, clip, seed, det, rows, min_frames):
    """{label: [Global, PA, BA] mm}, 'frames': n} over the frames every row scores (`egopose
    eval --gt --row ... --json`), or None for a clip that is too short. `rows`: (label,
    variant, sigma)."""
    d, rec = session(work, clip, seed)
    preds = [(label, replay(d, rec, clip, seed, det, v, sg)) for label, v, sg in rows]
    gt = os.path.join(d, "gt.csv")
    if sum(1 for _ in open(gt)) - 1 < min_frames:
        return None
    key = "eval2_" + det_tag(det) + "_" + "_".join(os.path.basename(p)[:-4] for _, p in preds) + ".json"
    js = os.path.join(d, key)
    if not os.path.exists(js):
        cmd = [EXE, "eval", "--gt", gt, "--json"]
        for label, p in preds:
            cmd += ["--row", f"{label}={p}"]
        open(js, "w").write(run(cmd))
    r = json.load(open(js))["runs"][0]
    out = {row["name"]: np.array([row["metrics"][m] for m in METRICS]) for row in r["rows"]}
    out["frames"] = r["frames_common"]
    return out


def pooled(work, clips, seed, det, rows, min_frames):
    """{label: pooled [Global, PA, BA]}, frames, clips used: frame-weighted over the clips."""
    tot, n, used = {}, 0, []
    for c in clips:
        s = score(work, c, seed, det, rows, min_frames)
        if s is None:
            continue
        f = s.pop("frames")
        for k, v in s.items():
            tot[k] = tot.get(k, 0) + f * v
        n += f
        used.append(c)
    return {k: v / n for k, v in tot.items()}, n, used


def pm(x):
    x = np.asarray(x)
    return f"{x.mean():.1f} ± {x.std(ddof=1):.1f}" if len(x) > 1 else f"{x.mean():.1f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--role", default="report", choices=["tune", "report"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--detectors", nargs="+", default=["noisy", "fitted", "model"],
                    choices=["noisy", "fitted", "model"])
    ap.add_argument("--smooth-sigma", type=float, default=SMOOTH_SIGMA)
    ap.add_argument("--sweep-smooth", type=float, nargs="*")
    ap.add_argument("--min-seconds", type=float, default=3.0)
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "report"))
    ap.add_argument("--full-args", default="",
                    help="extra replay arguments of the full row, one string (e.g. "
                         "--full-args='--local-w heatmap=0.03'), for choosing the solve's "
                         "settings on the tune clips")
    ap.add_argument("--sim-args", default="",
                    help="extra `egopose sim` arguments of every session, one string (e.g. "
                         "--sim-args='--sensor module', frames through a camera module); give "
                         "such sessions their own --work")
    ap.add_argument("--rows", nargs="+", default=ROWS)
    ap.add_argument("--wearer-bones", choices=["truth", "height", "raw"],
                    help="the full row's bone term held to the session's bone lengths: the "
                         "truth's (an oracle, the most a wearer's own lengths can give), the "
                         "standard body scaled to the truth's size (what a wearer's height "
                         "gives), or the raw row's medians (the detector's own, over the "
                         "whole session)")
    a = ap.parse_args()
    FULL_ARGS.extend(a.full_args.split())
    SIM_ARGS.extend(a.sim_args.split())
    WEARER[0] = a.wearer_bones
    clips = clips_of(a.role)
    min_frames = int(a.min_seconds * 25)
    for det in a.detectors:
        if a.sweep_smooth:
            rows = [("raw", "raw", 0)] + [(f"smooth{sg:g}", "smooth", sg) for sg in a.sweep_smooth]
            per_seed = [pooled(a.work, clips, s, det, rows, min_frames) for s in a.seeds]
            print(f"**{det}**, {len(per_seed[0][2])} {a.role} clips, {per_seed[0][1]} common "
                  f"frames per seed, seeds {a.seeds}: pooled MPJPEs, mean ± sd over seeds")
            print()
            print("| row | Global mm | PA mm | BA mm |")
            print("|---|---|---|---|")
            for label, v, sg in rows:
                vals = np.array([p[0][label] for p in per_seed])
                name = "raw" if v == "raw" else f"+Smooth sigma {sg:g} frames"
                print(f"| {name} | " + " | ".join(pm(vals[:, i]) for i in range(3)) + " |")
            print()
            continue
        rows = [(r, r, a.smooth_sigma) for r in a.rows]
        per_seed = [pooled(a.work, clips, s, det, rows, min_frames) for s in a.seeds]
        n, used = per_seed[0][1], per_seed[0][2]
        title = {"noisy": "mode (b), the noisy detector", "model": "mode (a), the shipped CNN",
                 "fitted": "mode (b'), the fitted detector"}[det]
        print(f"**{title}**"
              f": {len(used)} {a.role} clips ({', '.join(used)}), {n} common frames (seed "
              f"{a.seeds[0]}), seeds {a.seeds}, fused camera; +Smooth sigma {a.smooth_sigma:g} "
              f"frames; mean ± sd over seeds")
        print()
        print("| row | Global mm | vs raw | PA mm | vs raw | BA mm | vs raw | Global, rigid mm | vs raw |")
        print("|---|---|---|---|---|---|---|---|---|")
        raw = np.array([p[0]["raw"] for p in per_seed])
        for r in a.rows:
            v = np.array([p[0][r] for p in per_seed])
            gain = 100 * (v - raw) / raw
            cells = []
            for i in range(4):
                cells += [pm(v[:, i]), "--" if r == "raw" else pm(gain[:, i]) + " %"]
            print(f"| {NAMES[r]} | " + " | ".join(cells) + " |")
        print()


if __name__ == "__main__":
    main()

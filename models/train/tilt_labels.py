#!/usr/bin/env python3
"""Per-frame body tilt labels for a rendered local-model dataset (issue 18, item 1).

The shards store the joints in the camera frame only, so how far the wearer's body leans from
upright (0 deg standing, 90 deg lying, 180 deg upside down) is not in them. This reads each
shard's clip again through `egopose mocap import` (the same import, resampling and floor the
renderer used: a shard's `frame_index.npy` indexes that clip's 25 fps frames) and writes
`tilt_deg.npy` (float32, one per shard frame) beside the shard's arrays: the angle between the
world hip-to-neck vector and world up, as `scripts/tilt_breakdown.py` measures it on sessions.
`train_local.py train --tilt-oversample` reads it. A shard that already has a label file of the
right length is kept, so a rerun only labels new shards.

Usage: python3 models/train/tilt_labels.py --data out/local_data_p [--clips-root ../shared/data]
       [--egopose target/release/egopose]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
NECK, RHIP, LHIP = 0, 7, 11  # skeleton::Joint
# Tilt bands (deg, lower bound included), as `egopose local eval` (TILT_BANDS) and
# scripts/tilt_breakdown.py report them: upright, leaning, lying, past lying, upside down.
BINS = [(0, 20), (20, 45), (45, 90), (90, 135), (135, 181)]


def tilt_deg(world):
    """(n, 15, 3) world joints (z up) -> (n,) tilt of the hip-to-neck vector from up, degrees."""
    up = world[:, NECK] - (world[:, RHIP] + world[:, LHIP]) / 2
    c = up[:, 2] / np.linalg.norm(up, axis=1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0))).astype(np.float32)


def band_counts(t):
    """Frames of tilts `t` per band of BINS."""
    return np.histogram(t, [lo for lo, _ in BINS] + [BINS[-1][1]])[0]


def import_world(egopose, path, tmp):
    """The clip's world joints at 25 fps, as `egopose mocap import` writes them."""
    out = os.path.join(tmp, "clip.csv")
    r = subprocess.run([egopose, "mocap", "import", path, "--out", out],
                       capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"tilt_labels: egopose mocap import {path} failed:\n{r.stderr}")
    rows = np.loadtxt(out, delimiter=",", skiprows=1, usecols=range(3, 48), ndmin=2)
    return rows.reshape(-1, 15, 3)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="a dataset directory (dataset.json)")
    ap.add_argument("--clips-root", default=os.path.join(ROOT, "..", "shared", "data"),
                    help="where the shards' clips are (searched recursively by file name)")
    ap.add_argument("--egopose", default=os.path.join(ROOT, "target", "release", "egopose"))
    a = ap.parse_args()
    index = json.load(open(os.path.join(a.data, "dataset.json")))
    if not os.path.isdir(a.clips_root):
        sys.exit(f"tilt_labels: --clips-root {a.clips_root} is not a directory")
    shards = index["shards"]
    wanted = {s["clip"] for s in shards}
    paths = {}
    for d, _, files in os.walk(a.clips_root):
        for f in files:
            if f in wanted:
                paths.setdefault(f, []).append(os.path.join(d, f))
    by_clip = {}
    for s in shards:
        by_clip.setdefault(s["clip"], []).append(s)
    done = kept = 0
    hist = np.zeros(len(BINS), np.int64)
    with tempfile.TemporaryDirectory() as tmp:
        for i, (clip, ss) in enumerate(sorted(by_clip.items())):
            todo = []
            for s in ss:
                d = os.path.join(a.data, s["dir"])
                lab = os.path.join(d, "tilt_deg.npy")
                if os.path.exists(lab) and len(np.load(lab)) == s["frames"]:
                    kept += 1
                    hist += band_counts(np.load(lab))
                else:
                    todo.append((s, d, lab))
            if todo:
                found = paths.get(clip, [])
                if len(found) != 1:
                    sys.exit(f"tilt_labels: clip {clip} matches {len(found)} files under "
                             f"{a.clips_root} (expected one)")
                tilt = tilt_deg(import_world(a.egopose, found[0], tmp))
                for s, d, lab in todo:
                    fi = np.load(os.path.join(d, "frame_index.npy"))
                    if fi.max() >= len(tilt):
                        sys.exit(f"tilt_labels: shard {s['dir']} indexes frame {fi.max()} of "
                                 f"{clip}, which imports to {len(tilt)} frames")
                    t = tilt[fi]
                    np.save(lab + ".tmp.npy", t)
                    os.replace(lab + ".tmp.npy", lab)
                    hist += band_counts(t)
                    done += 1
            print(f"[{i + 1}/{len(by_clip)}] {clip}", file=sys.stderr, flush=True)
    n = hist.sum()
    bands = " / ".join(f"{lo}-{min(hi, 180)}" for lo, hi in BINS)
    print(f"{done} shards labelled, {kept} kept; frames by tilt {bands} deg: "
          + " / ".join(f"{h} ({100 * h / n:.1f} %)" for h in hist))


if __name__ == "__main__":
    main()

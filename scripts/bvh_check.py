#!/usr/bin/env python3
"""An outside check of egopose's BVH output, with bvhio's parser and forward kinematics.

Reads the BVH (--bvh) and the pose CSV of the same run (--csv), then checks:
- the hierarchy: the 19 bones named as the VMC bones, Hips the root with 6 channels, one
  motion frame per CSV record, the frame time (--frame-time);
- every valid (tracked or coasting) frame, by bvhio's forward kinematics in BVH axes (egopose's
  (x, y, z) is BVH's (x, z, -y)): each limb bone and the hips-to-neck line point along the
  CSV's bone within --max-deg degrees, the hips within --max-m m of the CSV's hip centre;
- every invalid frame repeats the last valid frame's pose (the held pose).
Prints one summary line and exits non-zero on the first failed check.

Usage: python3 scripts/bvh_check.py --bvh walk.bvh --csv poses.csv [--frame-time 0.04]
(needs bvhio: pip install bvhio==1.5.4)
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from avatar_checks import BONES, LIMBS, check_bones, fail, norm, read_csv, sub  # noqa: E402

# The lines checked: the limbs, and the hips-to-neck line (joint None: the hip centre).
LINES = LIMBS + [("Hips", "Neck", None, 0)]
TOOL = "bvh_check"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bvh", required=True)
    ap.add_argument("--csv", required=True)
    ap.add_argument("--frame-time", type=float, default=0.04)
    ap.add_argument("--max-deg", type=float, default=1.0)
    ap.add_argument("--max-m", type=float, default=0.01)
    a = ap.parse_args()
    import bvhio  # here, so that blender_bvh_check.py can share this file's helpers without it

    container = bvhio.readAsBvh(a.bvh)
    if abs(container.FrameTime - a.frame_time) > 1e-9:
        fail(TOOL, f"Frame Time {container.FrameTime}, expected {a.frame_time}")
    if container.Root.Name != "Hips" or len(container.Root.Channels) != 6:
        fail(TOOL, f"root {container.Root.Name} with channels {container.Root.Channels}")
    root = bvhio.readAsHierarchy(a.bvh)
    joints = {j.Name: j for j, _, _ in root.layout()}
    if sorted(joints) != sorted(BONES):
        fail(TOOL, f"joints {sorted(joints)}")
    rows = read_csv(a.csv)
    if container.FrameCount != len(rows):
        fail(TOOL, f"{container.FrameCount} BVH frames for {len(rows)} CSV records")
    worst_deg, worst_m, valid, held, last = 0.0, 0.0, 0, 0, None
    for k, (status, pts) in enumerate(rows):
        root.loadPose(k)
        pos = {n: tuple(j.PositionWorld) for n, j in joints.items()}
        if status.startswith("invalid"):
            if last is not None:
                e = max(norm(sub(pos[n], last[n])) for n in BONES)
                if e > 1e-4:
                    fail(TOOL, f"frame {k}: an invalid record moved the avatar {e:.5f} m")
                held += 1
            continue
        last = pos
        bvh = [(x, z, -y) for (x, y, z) in pts]
        d, e = check_bones(TOOL, k, pos, bvh, LINES, a.max_deg, a.max_m)
        worst_deg, worst_m = max(worst_deg, d), max(worst_m, e)
        valid += 1
    print(f"bvh_check: OK: {len(rows)} frames; {valid} valid by bvhio's forward kinematics: worst "
          f"bone direction {worst_deg:.4f} deg, worst hip centre {worst_m * 1000:.3f} mm; "
          f"{held} invalid frames hold the last pose", flush=True)


if __name__ == "__main__":
    main()

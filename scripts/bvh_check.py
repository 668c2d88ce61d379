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
import math
import sys

BONES = ["Hips", "Spine", "Chest", "Neck", "Head",
         "LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "LeftToes",
         "RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToes",
         "LeftUpperArm", "LeftLowerArm", "LeftHand",
         "RightUpperArm", "RightLowerArm", "RightHand"]
# Mo2Cap2 joint indices: neck 0, r shoulder 1, r elbow 2, r wrist 3, l shoulder 4, l elbow 5,
# l wrist 6, r hip 7, r knee 8, r ankle 9, r toe 10, l hip 11, l knee 12, l ankle 13, l toe 14.
# Each checked line: (bone at its start, bone at its end, joint at its start, joint at its end);
# joint None is the hip centre.
LINES = [("LeftUpperArm", "LeftLowerArm", 4, 5), ("LeftLowerArm", "LeftHand", 5, 6),
         ("RightUpperArm", "RightLowerArm", 1, 2), ("RightLowerArm", "RightHand", 2, 3),
         ("LeftUpperLeg", "LeftLowerLeg", 11, 12), ("LeftLowerLeg", "LeftFoot", 12, 13),
         ("LeftFoot", "LeftToes", 13, 14), ("RightUpperLeg", "RightLowerLeg", 7, 8),
         ("RightLowerLeg", "RightFoot", 8, 9), ("RightFoot", "RightToes", 9, 10),
         ("Hips", "Neck", None, 0)]


def fail(msg):
    print(f"bvh_check: FAIL: {msg}", flush=True)
    sys.exit(1)


def sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def norm(a):
    return math.sqrt(sum(x * x for x in a))


def angle_deg(a, b):
    c = sum(x * y for x, y in zip(a, b)) / max(norm(a) * norm(b), 1e-12)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def read_csv(path):
    rows = []
    with open(path) as f:
        next(f)
        for line in f:
            c = line.strip().split(",")
            v = [float(x) for x in c[3:48]]
            rows.append((c[2], [tuple(v[3 * j:3 * j + 3]) for j in range(15)]))
    return rows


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
        fail(f"Frame Time {container.FrameTime}, expected {a.frame_time}")
    if container.Root.Name != "Hips" or len(container.Root.Channels) != 6:
        fail(f"root {container.Root.Name} with channels {container.Root.Channels}")
    root = bvhio.readAsHierarchy(a.bvh)
    joints = {j.Name: j for j, _, _ in root.layout()}
    if sorted(joints) != sorted(BONES):
        fail(f"joints {sorted(joints)}")
    rows = read_csv(a.csv)
    if container.FrameCount != len(rows):
        fail(f"{container.FrameCount} BVH frames for {len(rows)} CSV records")
    worst_deg, worst_m, valid, held, last = 0.0, 0.0, 0, 0, None
    for k, (status, pts) in enumerate(rows):
        root.loadPose(k)
        pos = {n: tuple(j.PositionWorld) for n, j in joints.items()}
        if status.startswith("invalid"):
            if last is not None:
                e = max(norm(sub(pos[n], last[n])) for n in BONES)
                if e > 1e-4:
                    fail(f"frame {k}: an invalid record moved the avatar {e:.5f} m")
                held += 1
            continue
        last = pos
        bvh = [(x, z, -y) for (x, y, z) in pts]
        hips = tuple((p + q) / 2 for p, q in zip(bvh[7], bvh[11]))
        for b0, b1, j0, j1 in LINES:
            start = hips if j0 is None else bvh[j0]
            d = angle_deg(sub(pos[b1], pos[b0]), sub(bvh[j1], start))
            worst_deg = max(worst_deg, d)
            if d > a.max_deg:
                fail(f"frame {k}: {b0} points {d:.3f} deg off the CSV's bone")
        e = norm(sub(pos["Hips"], hips))
        worst_m = max(worst_m, e)
        if e > a.max_m:
            fail(f"frame {k}: hips {e:.4f} m off the CSV's hip centre")
        valid += 1
    print(f"bvh_check: OK: {len(rows)} frames; {valid} valid by bvhio's forward kinematics: worst "
          f"bone direction {worst_deg:.4f} deg, worst hip centre {worst_m * 1000:.3f} mm; "
          f"{held} invalid frames hold the last pose", flush=True)


if __name__ == "__main__":
    main()

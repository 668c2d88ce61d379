"""What the outside checks of the avatar outputs share (scripts/vmc_check.py,
scripts/bvh_check.py, scripts/blender_bvh_check.py): small vector helpers, the pose CSV reader
and the check of one frame's bones against the CSV's joints."""
import math
import sys

BONES = ["Hips", "Spine", "Chest", "Neck", "Head",
         "LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "LeftToes",
         "RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToes",
         "LeftUpperArm", "LeftLowerArm", "LeftHand",
         "RightUpperArm", "RightLowerArm", "RightHand"]
# Mo2Cap2 joint indices: neck 0, r shoulder 1, r elbow 2, r wrist 3, l shoulder 4, l elbow 5,
# l wrist 6, r hip 7, r knee 8, r ankle 9, r toe 10, l hip 11, l knee 12, l ankle 13, l toe 14.
# Each limb bone: (bone, child bone, joint at its start, joint at its end).
LIMBS = [("LeftUpperArm", "LeftLowerArm", 4, 5), ("LeftLowerArm", "LeftHand", 5, 6),
         ("RightUpperArm", "RightLowerArm", 1, 2), ("RightLowerArm", "RightHand", 2, 3),
         ("LeftUpperLeg", "LeftLowerLeg", 11, 12), ("LeftLowerLeg", "LeftFoot", 12, 13),
         ("LeftFoot", "LeftToes", 13, 14), ("RightUpperLeg", "RightLowerLeg", 7, 8),
         ("RightLowerLeg", "RightFoot", 8, 9), ("RightFoot", "RightToes", 9, 10)]


def fail(tool, msg):
    print(f"{tool}: FAIL: {msg}", flush=True)
    sys.exit(1)


def sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def norm(a):
    return math.sqrt(sum(x * x for x in a))


def angle_deg(a, b):
    c = sum(x * y for x, y in zip(a, b)) / max(norm(a) * norm(b), 1e-12)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def read_csv(path):
    """(status, 15 joints) per row of a pose CSV."""
    rows = []
    with open(path) as f:
        next(f)
        for line in f:
            c = line.strip().split(",")
            v = [float(x) for x in c[3:48]]
            rows.append((c[2], [tuple(v[3 * j:3 * j + 3]) for j in range(15)]))
    return rows


def check_bones(tool, k, pos, pts, lines, max_deg, max_m, what="hips"):
    """Frame k: each (bone, child, joint, joint) line of `lines` (joint None: the hip centre)
    points along the CSV's bone within max_deg, and pos["Hips"] is within max_m of the hip
    centre; `pos` and `pts` in the same axes. Returns (worst degrees, hips error in m)."""
    hips = tuple((p + q) / 2 for p, q in zip(pts[7], pts[11]))
    worst = 0.0
    for b0, b1, j0, j1 in lines:
        start = hips if j0 is None else pts[j0]
        d = angle_deg(sub(pos[b1], pos[b0]), sub(pts[j1], start))
        worst = max(worst, d)
        if d > max_deg:
            fail(tool, f"frame {k}: {b0} points {d:.3f} deg off the CSV's bone")
    e = norm(sub(pos["Hips"], hips))
    if e > max_m:
        fail(tool, f"frame {k}: {what} {e:.4f} m off the CSV's hip centre")
    return worst, e

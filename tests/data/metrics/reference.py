#!/usr/bin/env python3
"""Independent reference for egopose's metrics (numpy), and the fixed inputs the Rust tests use.

Re-run from the repository root (numpy >= 1.20; deterministic, writes the same bytes each time):

    python3 tests/data/metrics/reference.py

It writes, next to itself:
  pred.csv, gt.csv   a seeded 130-frame, 15-joint sequence in the pose-CSV contract
                     (world frame, z up, metres, 25 fps), f32 values printed shortest-round-trip
  expected.json      the metrics computed here, in float64 from the f32 values of the CSVs

This is written from the definitions (paper Sec. 5.1, METHOD.md, and the docs of src/metrics),
not from the Rust code: Umeyama's similarity is taken from Umeyama (PAMI 1991), eqs. (38)-(43),
with its S matrix chosen by the sign of det(Sigma) (and by det(U) det(V) when Sigma is rank
deficient); the SVD is LAPACK's (numpy sorts singular values in decreasing order).

The special frames of the prediction (see make_sequence):
  0, 1      invalid:warming_up, all joints zero (no alignment exists; eval leaves them out)
  17        an exact similarity image of the truth (scale 1.3, rotated, translated): PA ~ 0
  33        the truth mirrored in the sagittal plane (left and right swapped in space): PA > 0
  50        coasting
  70..72    invalid:sequence_gap, repeating frame 69's pose
  90        invalid:solver_rejected, with a noisy pose of its own
"""

import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
N_FRAMES = 130
FPS = 25
T0_NS = 1_000_000_000
DT_NS = 1_000_000_000 // FPS  # 40 ms exactly
# Mo2Cap2 kinematic parents (root: neck) and the standard skeleton's bone lengths, metres
# (skeleton::PARENTS and skeleton::MEAN3D_BONE_LENGTHS, the f32 lengths of GlobalEgoMocap's
# mean3D). expected.json repeats the lengths so the Rust test can check they are the same bits.
PARENTS = [0, 0, 1, 2, 0, 4, 5, 1, 7, 8, 9, 4, 11, 12, 13]
STD_BONES = np.array(
    [0.14676165, 0.22004117, 0.14448975, 0.14774447, 0.22472834, 0.14707755, 0.45498133,
     0.36209849, 0.31605362, 0.15717873, 0.45842638, 0.3661588, 0.31777666, 0.15277181],
    dtype=np.float32,
)
FEET = [9, 10, 13, 14]  # r_ankle, r_toe, l_ankle, l_toe
ANKLES = {9, 13}
CONTACT = {"ankle_height_m": 0.10, "toe_height_m": 0.05, "max_speed_m_s": 0.2}
WINDOWS = [100, 50]


# ---------------------------------------------------------------- the fixed input sequence
def make_sequence():
    """Ground truth: stands and sways for 30 frames, then walks along +x (steps of 0.4 m, one
    foot swinging while the other is planted). Prediction: truth + noise + drift + specials."""
    rng = np.random.default_rng(20211011)
    # A standing body facing +x, right side at -y (metres, floor at z = 0).
    base = np.array([
        [0.00, 0.00, 1.50],   # neck
        [0.00, -0.18, 1.45], [0.02, -0.22, 1.18], [0.08, -0.24, 0.95],  # right arm
        [0.00, 0.18, 1.45], [0.02, 0.22, 1.18], [0.08, 0.24, 0.95],     # left arm
        [0.00, -0.09, 0.95], [0.03, -0.10, 0.52], [0.00, -0.10, 0.08], [0.14, -0.11, 0.02],
        [0.00, 0.09, 0.95], [0.03, 0.10, 0.52], [0.00, 0.10, 0.08], [0.14, 0.11, 0.02],
    ])
    right_foot, left_foot = [9, 10], [13, 14]
    step, swing = 0.4, 12
    gt = np.zeros((N_FRAMES, 15, 3))
    foot_x = {"r": 0.0, "l": 0.0}
    for i in range(N_FRAMES):
        pose = base.copy()
        offs = {"r": (0.0, 0.0), "l": (0.0, 0.0)}  # (dx, dz) of each foot
        if i >= 30:
            k, ph = divmod(i - 30, swing)
            side = "r" if k % 2 == 0 else "l"
            s = (ph + 1) / swing  # swing phase in (0, 1]
            offs[side] = (step * 0.5 * (1 - np.cos(np.pi * s)), 0.12 * np.sin(np.pi * s))
            if ph == swing - 1:
                foot_x[side] += step
                offs[side] = (0.0, 0.0)
        for side, idx in (("r", right_foot), ("l", left_foot)):
            pose[idx, 0] += foot_x[side] + offs[side][0]
            pose[idx, 2] += offs[side][1]
        pelvis_x = 0.5 * (foot_x["r"] + offs["r"][0] + foot_x["l"] + offs["l"][0])
        upper = [0, 1, 2, 3, 4, 5, 6, 7, 11]
        pose[upper, 0] += pelvis_x
        pose[[8, 12], 0] += pelvis_x * 0.5 + 0.5 * np.array(
            [foot_x["r"] + offs["r"][0], foot_x["l"] + offs["l"][0]])
        sway = 0.03 * np.sin(2 * np.pi * i / 40)
        pose[:9, 1] += sway
        pose[11, 1] += sway
        pose[[2, 3], 0] += 0.1 * np.sin(2 * np.pi * i / 24)   # arm swing
        pose[[5, 6], 0] -= 0.1 * np.sin(2 * np.pi * i / 24)
        gt[i] = pose
    gt = gt.astype(np.float32)

    # Prediction: noise (2 cm), a drifting offset and a slowly growing yaw about the neck.
    pred = np.zeros_like(gt, dtype=np.float64)
    for i in range(N_FRAMES):
        a = 0.002 * i
        rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        g = gt[i].astype(np.float64)
        pred[i] = (g - g[0]) @ rz.T * 1.05 + g[0] + np.array([0.002 * i, -0.001 * i, 0.01])
        pred[i] += rng.normal(0.0, 0.02, size=(15, 3))
    status = ["tracked"] * N_FRAMES
    pred[0:2] = 0.0
    status[0] = status[1] = "invalid:warming_up"
    # Frame 17: an exact similarity image of the truth.
    ax = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    th = 2.1
    kx = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    rot = np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx
    pred[17] = 1.3 * gt[17].astype(np.float64) @ rot.T + np.array([0.4, -1.1, 0.25])
    # Frame 33: the truth mirrored in the vertical plane y = y_neck.
    m = gt[33].astype(np.float64).copy()
    m[:, 1] = 2 * m[0, 1] - m[:, 1]
    pred[33] = m
    status[50] = "coasting"
    for i in (70, 71, 72):
        pred[i] = pred[69]
        status[i] = "invalid:sequence_gap"
    status[90] = "invalid:solver_rejected"
    return pred.astype(np.float32), gt, status


# ---------------------------------------------------------------- the metrics, from the paper
def umeyama(x, y):
    """Similarity (c, R, t) minimising sum |y_i - (c R x_i + t)|^2; x, y are (n, 3)."""
    n = x.shape[0]
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    var_x = (xc ** 2).sum() / n                       # sigma_x^2, eq. (36)
    if var_x == 0.0:
        raise ValueError("degenerate source")
    sigma = yc.T @ xc / n                             # Sigma_xy, eq. (38)
    u, d, vt = np.linalg.svd(sigma)                   # U D V^T
    s = np.eye(3)
    if np.linalg.matrix_rank(sigma) >= 3:
        if np.linalg.det(sigma) < 0:                  # eq. (39)
            s[2, 2] = -1.0
    elif np.linalg.det(u) * np.linalg.det(vt) < 0:    # eq. (43), rank m - 1
        s[2, 2] = -1.0
    r = u @ s @ vt                                    # eq. (40)
    c = np.trace(np.diag(d) @ s) / var_x              # eq. (42)
    t = my - c * r @ mx                               # eq. (41)
    return c, r, t


def aligned_error(x, y):
    """Mean |y_i - T(x_i)| after the Umeyama similarity T of x onto y."""
    c, r, t = umeyama(x, y)
    return float(np.linalg.norm(y - (c * x @ r.T + t), axis=1).mean())


def f64(a):
    return np.asarray(a, dtype=np.float64)


def mpjpe(pred, gt):
    return float(np.linalg.norm(f64(pred) - f64(gt), axis=2).mean())


def pa_per_frame(pred, gt):
    return [aligned_error(f64(p), f64(g)) for p, g in zip(pred, gt)]


def retarget(pose, lengths):
    """Root kept, every bone keeps its direction and gets the standard length."""
    pose = f64(pose)
    children = {j: [k for k in range(1, 15) if PARENTS[k] == j] for j in range(15)}
    out = np.zeros_like(pose)
    out[0] = pose[0]
    stack = [0]
    while stack:  # depth-first from the root
        j = stack.pop()
        for k in children[j]:
            d = pose[k] - pose[j]
            out[k] = out[j] + d / np.linalg.norm(d) * float(lengths[k - 1])
            stack.append(k)
    return out


def ba_mpjpe(pred, gt):
    return float(np.mean([aligned_error(retarget(p, STD_BONES), retarget(g, STD_BONES))
                          for p, g in zip(pred, gt)]))


def global_windows(pred, gt, groups):
    """Sum of joint errors and joint count over windows given as lists of frame indices."""
    total, count = 0.0, 0
    for idx in groups:
        x = f64(pred[idx]).reshape(-1, 3)
        y = f64(gt[idx]).reshape(-1, 3)
        c, r, t = umeyama(x, y)
        e = np.linalg.norm(y - (c * x @ r.T + t), axis=1)
        total += e.sum()
        count += e.size
    return total, count


def jitter_sum(poses, dt):
    if len(poses) < 3:
        return 0.0, 0
    a = np.linalg.norm(np.diff(f64(poses), n=2, axis=0), axis=2) / dt ** 2
    return float(a.sum()), int(a.size)


def foot_skate_sums(pred, gt, dt, check_margin=True):
    """(pred sum, gt sum, samples) of horizontal foot displacement over GT contact pairs."""
    p, g = f64(pred), f64(gt)
    sp = sg = 0.0
    n = 0
    vmax = CONTACT["max_speed_m_s"] * dt
    for i in range(1, len(g)):
        for f in FEET:
            h = CONTACT["ankle_height_m"] if f in ANKLES else CONTACT["toe_height_m"]
            z0, z1 = g[i - 1, f, 2], g[i, f, 2]
            step = np.linalg.norm(g[i, f] - g[i - 1, f])
            if check_margin:  # no decision may hinge on rounding
                for val, thr in ((z0, h), (z1, h), (step, vmax)):
                    assert abs(val - thr) > 1e-6, (i, f, val, thr)
            if z0 <= h and z1 <= h and step <= vmax:
                sp += np.linalg.norm(p[i, f, :2] - p[i - 1, f, :2])
                sg += np.linalg.norm(g[i, f, :2] - g[i - 1, f, :2])
                n += 1
    return sp, sg, n


def runs(frames):
    """Split sorted frame numbers into runs of consecutive numbers."""
    out, cur = [], [frames[0]]
    for f in frames[1:]:
        if f == cur[-1] + 1:
            cur.append(f)
        else:
            out.append(cur)
            cur = [f]
    out.append(cur)
    return out


# ---------------------------------------------------------------- files
def fmt32(x):
    return np.format_float_positional(np.float32(x), unique=True, trim="-")


def write_csv(path, poses, status, t_ns):
    cols = ["frame", "t_ns", "status"] + [f"j{j}_{a}" for j in range(15) for a in "xyz"]
    with open(path, "w", newline="\n") as fh:
        fh.write(",".join(cols) + "\n")
        for i, (p, s) in enumerate(zip(poses, status)):
            fh.write(",".join([str(i), str(t_ns[i]), s] + [fmt32(c) for c in p.reshape(-1)]) + "\n")


def main():
    pred, gt, status = make_sequence()
    t_ns = [T0_NS + i * DT_NS for i in range(N_FRAMES)]
    write_csv(os.path.join(HERE, "pred.csv"), pred, status, t_ns)
    write_csv(os.path.join(HERE, "gt.csv"), gt, ["tracked"] * N_FRAMES, t_ns)
    dt = (t_ns[-1] - t_ns[0]) / (N_FRAMES - 1) / 1e9

    # Core metrics on the contiguous frames 2..130 (every pose there has spread and bones).
    p, g = pred[2:], gt[2:]
    core = {
        "first_frame": 2,
        "mpjpe": mpjpe(p, g),
        "pa_per_frame": pa_per_frame(p, g),
        "ba_mpjpe": ba_mpjpe(p, g),
        "dt_s": dt,
    }
    core["pa_mpjpe"] = float(np.mean(core["pa_per_frame"]))
    for w in WINDOWS:
        groups = [list(range(k, min(k + w, len(p)))) for k in range(0, len(p), w)]
        s, c = global_windows(p, g, groups)
        core[f"global_mpjpe_w{w}"] = s / c
    s, c = jitter_sum(p, dt)
    core["jitter_pred"], core["jitter_samples"] = s / c, c
    s, c = jitter_sum(g, dt)
    core["jitter_gt"] = s / c
    sp, sg, n = foot_skate_sums(p, g, dt)
    core["foot_skate_pred"], core["foot_skate_gt"], core["foot_contact_samples"] = sp / n, sg / n, n

    # What `egopose eval` reports: frames whose status is invalid are left out; windows are
    # blocks of W frame numbers from the first frame; jitter / skate over consecutive runs.
    ev_frames = [i for i in range(N_FRAMES) if not status[i].startswith("invalid")]
    ev = np.array(ev_frames)
    counts = {}
    for s in status:
        counts[s] = counts.get(s, 0) + 1
    evals = {}
    for w in WINDOWS:
        groups = [[f for f in ev_frames if f // w == k] for k in range(N_FRAMES // w + 1)]
        groups = [gr for gr in groups if gr]
        gs, gc = global_windows(pred, gt, groups)
        js_p = js_g = 0.0
        jn = 0
        fs_p = fs_g = 0.0
        fn = 0
        for r in runs(ev_frames):
            a, c = jitter_sum(pred[r], dt)
            b, _ = jitter_sum(gt[r], dt)
            js_p, js_g, jn = js_p + a, js_g + b, jn + c
            if len(r) >= 2:
                a, b, c = foot_skate_sums(pred[r], gt[r], dt)
                fs_p, fs_g, fn = fs_p + a, fs_g + b, fn + c
        evals[f"w{w}"] = {
            "global_mpjpe": 1000 * gs / gc,
            "pa_mpjpe": 1000 * float(np.mean(pa_per_frame(pred[ev], gt[ev]))),
            "ba_mpjpe": 1000 * ba_mpjpe(pred[ev], gt[ev]),
            "mpjpe": 1000 * mpjpe(pred[ev], gt[ev]),
            "jitter_pred_m_s2": js_p / jn,
            "jitter_gt_m_s2": js_g / jn,
            "foot_skate_pred_mm": 1000 * fs_p / fn,
            "foot_skate_gt_mm": 1000 * fs_g / fn,
            "foot_contact_samples": fn,
            "frames_total": N_FRAMES,
            "frames_evaluated": len(ev_frames),
            "windows": len(groups),
            "last_window_frames": len(groups[-1]),
            "status_counts": counts,
        }
    out = {
        "generator": "tests/data/metrics/reference.py",
        "std_bone_lengths": [fmt32(x) for x in STD_BONES],
        "contact": CONTACT,
        "core": core,
        "eval": evals,
    }
    with open(os.path.join(HERE, "expected.json"), "w", newline="\n") as fh:
        json.dump(out, fh, indent=1, sort_keys=True)
        fh.write("\n")
    print(json.dumps({k: v for k, v in core.items() if k != "pa_per_frame"}, indent=1))
    print(json.dumps(evals["w100"], indent=1))
    print("PA frame 17 (similarity image):", core["pa_per_frame"][15],
          " frame 33 (mirror):", core["pa_per_frame"][31])


if __name__ == "__main__":
    main()

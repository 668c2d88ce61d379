#!/usr/bin/env python3
"""The fitted detector: detections that err like the shipped CNN, drawn from the truth (issue 17).

Mode (b)'s noisy detector (src/tools/sim/detector.rs) gives every joint its own error, takes
the heatmaps' width and peak from the truth, and makes the method look three times better than
it is with the real CNN. This detector's error model was fitted to the shipped CNN's errors on
the tune clips (models/train/fit_detector.py, models/detector/cnn_errors.json); it writes an
`egopose replay --detections` file (docs/detections.md), so the method runs on it exactly as on
any detector's output, heatmaps of the fixed width 1.5 cells included.

Input: the truth as a detections file, `egopose replay REC --detector noisy --noise-scale 0
--write-detections T.csv` (exact pixels and depths; a joint the body hides has a peak under
0.7, one outside the image circle conf 0). What the error model uses of the truth is what a
detector's image shows: where each joint is, whether the body hides it, the time.

The model, per joint j, frame t (`occ` = hidden by the body; each parameter per joint and `occ`):
- **Towards the mean pose**: the CNN's largest error is a pull towards the average pose it
  saw (slope -0.1 to -0.5 of the truth's departure from the mean, per joint and u, v, depth,
  correlation down to -0.7 at the wrists), mostly while it is lost. Every detection starts
  from `T + beta (T - mu)`, with `beta_bad` for `beta` as far as the joint is in a bad spell,
  and the errors below are added to that.
- **Errors** in the image (u, v pixels) and in relative depth (depth_err / depth):
  `e = bias + sd * z`. The 3 x 15 unit errors `z` are `L h`: `L` the Cholesky factor of their
  correlation, fitted whole (across joints, along and between limbs, and between a joint's
  u, v and depth: a breakdown of the CNN's errors showed the method's smoothing gain rests on
  it), and each latent `h = sqrt(1-w) g + sqrt(w) white` an AR(1) process `g` of correlation
  time `tau` (u/v, depth) plus white noise, `w` per joint and component, so the correlation
  holds at every frequency.
- **Bad spells**: two-state Markov chains (rate of onset, mean length in frames), one per joint
  and one per limb (a whole arm or leg lost at once); while bad, the error's sd is `bad_gain`
  (u/v, depth) times larger: wrong blobs that last, not one frame. The gain comes and goes
  smoothly, over `ramp_s` (an exponential filter of the spell's state). A joint's spells start
  more often the further it is from the mean pose: the onset rate times
  `exp(alpha * departure) / norm`, the departure in the truth's spread per joint.
- **Left/right swaps**: a two-state Markov chain per joint with a mirror partner; while swapped,
  the detection is of the mirror joint (its truth, this joint's error).
- **Peak** (the confidence): `clip(a + b * log(0.5 + |z_uv|) + sd_p * y, 0.01, 1)`, `y` its own AR(1)
  process: the peak falls where the drawn error is large, as the CNN's does, and never sees the
  truth's error.
- A joint outside the image circle has conf 0 (missing).

Deterministic: numpy's PCG64 from the seed, every draw taken for every joint and frame.

Usage: python3 scripts/fitted_detector.py TRUTH.csv --seed N --out DET.csv
       [--params models/detector/cnn_errors.json]
"""
import argparse
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARAMS = os.path.join(ROOT, "models", "detector", "cnn_errors.json")
J = 15
NAMES = ["Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip",
         "RKnee", "RAnkle", "RToe", "LHip", "LKnee", "LAnkle", "LToe"]
# Each joint's mirror partner (the neck has none).
MIRROR = [0, 4, 5, 6, 1, 2, 3, 11, 12, 13, 14, 7, 8, 9, 10]
# Limbs: the neck, right arm, left arm, right leg, left leg.
LIMB = [0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4]
NLIMB = 5
# A joint the body hides has a peak under this in the truth file (0.6 times a peak in [0.78, 1]).
OCC_PEAK = 0.7


def read_detections(path):
    """(frame, t_ns, joints (N, J, 4)) of a detections file (its optional visibility columns,
    j0_vis..j14_vis after the joints, are not used here)."""
    with open(path) as f:
        header = f.readline().strip().split(",")
    if len(header) not in (2 + 4 * J, 2 + 5 * J) or header[:2] != ["frame", "t_ns"]:
        sys.exit(f"{path}: not a detections file (docs/detections.md)")
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return (a[:, 0].astype(np.int64), a[:, 1].astype(np.int64),
            a[:, 2:2 + 4 * J].reshape(-1, J, 4))


def write_detections(path, frame, t_ns, joints):
    cols = ["frame", "t_ns"] + [f"j{j}_{c}" for j in range(J) for c in ("u", "v", "depth", "conf")]
    with open(path + ".tmp", "w") as f:
        f.write(",".join(cols) + "\n")
        for fr, t, row in zip(frame, t_ns, joints):
            vals = []
            for u, v, d, c in row:
                vals += [f"{u:.3f}", f"{v:.3f}", f"{d:.5f}", f"{c:.4f}"] if c > 0 else ["0", "0", "0", "0"]
            f.write(f"{fr},{t}," + ",".join(vals) + "\n")
    os.replace(path + ".tmp", path)


def truth_flags(truth):
    """(inside the image circle, hidden by the body), each (N, J), from a truth file."""
    conf = truth[:, :, 3]
    inside = conf > 0
    return inside, inside & (conf < OCC_PEAK)


def peak_x(r):
    """The peak model's regressor: the CNN's peak falls about linearly in the log of its error."""
    return np.log(0.5 + r)


class Ar1:
    """Unit-variance AR(1) processes of correlation time tau (seconds), shape `shape`."""

    def __init__(self, shape, tau):
        self.x = None
        self.shape = shape
        self.tau = tau

    def step(self, rng, dt_s):
        n = rng.standard_normal(self.shape)
        if self.x is None or not np.isfinite(dt_s):
            self.x = n
        else:
            rho = np.exp(-max(dt_s, 0.0) / self.tau)
            self.x = rho * self.x + np.sqrt(1.0 - rho * rho) * n
        return self.x


class Markov:
    """`n` two-state chains: onset probability per frame and mean length in frames."""

    def __init__(self, p_on, mean_len, n=J):
        self.p_on = np.asarray(p_on, float)
        self.p_off = 1.0 / np.maximum(np.asarray(mean_len, float), 1.0)
        self.state = np.zeros(n, bool)
        self.n = n

    def step(self, rng, onset_gain=1.0):
        u = rng.random(self.n)
        self.state = np.where(self.state, u >= self.p_off, u < self.p_on * onset_gain)
        return self.state


def pull_arrays(params):
    """(mu, beta, beta_bad) of the pull to the mean pose, each (J, 3); beta_bad is beta where
    the parameters have none."""
    sh = params["shrink"]
    beta = np.array(sh["beta"])
    return np.array(sh["mean"]), beta, np.array(sh.get("beta_bad", beta))


def pulled(t3, pull, spell):
    """Positions t3 (..., J, 3) drawn towards the mean pose: `T + beta (T - mu)`, with
    `beta_bad` in place of `beta` as far as the joint is in a bad spell (`spell`, (..., J) in
    [0, 1])."""
    mu, beta, beta_bad = pull
    return t3 + (beta + (beta_bad - beta) * spell[..., None]) * (t3 - mu)


def shrunk(truth, params, spell=None):
    """The truth (N, J, 4) drawn towards the mean pose ([`pulled`]; the conf column kept); no
    `spell` counts as out of spells."""
    out = truth.copy()
    out[:, :, :3] = pulled(truth[:, :, :3], pull_arrays(params),
                           np.zeros(truth.shape[:2]) if spell is None else spell)
    return out


def generate(truth_t_ns, truth, params, seed):
    """The fitted detector's joints (N, J, 4) for a truth file's rows (module doc)."""
    p = params
    rng = np.random.default_rng(seed)
    inside, occ = truth_flags(truth)
    pull = pull_arrays(p)
    mu = pull[0]
    # how far each joint is from the mean pose, in the truth's spread: spells start more often
    # the further it is
    ob = p["bad"].get("onset_by_departure")
    if ob:
        spread = np.array(ob["spread_px"])
        dep = np.hypot((truth[:, :, 0] - mu[:, 0]) / spread[:, 0],
                       (truth[:, :, 1] - mu[:, 1]) / spread[:, 1])
        onset_gain = np.minimum(np.exp(ob["alpha"] * dep) / np.array(ob["norm"]), 20.0)
    else:
        onset_gain = np.ones(truth.shape[:2])
    groups = ["uv", "uv", "depth"]
    # The 3J unit errors, joint-major (j0 u, j0 v, j0 depth, j1 u, ...): each a latent process
    # part AR(1), part white, mixed by the Cholesky factor of their fitted correlation.
    tau = np.array([p["temporal"][groups[c]]["tau_s"] for _ in range(J) for c in range(3)])
    w = np.array([p["temporal"][groups[c]]["white_joint"][j] for j in range(J) for c in range(3)])
    chol = np.array(p["correlation"]["cholesky"])
    latent = Ar1((3 * J,), tau)
    peak_ar = Ar1((J,), p["peak"]["tau_s"])
    bias = np.array(p["bias"])          # (J, 2 occ, 3)
    sd = np.array(p["sd"])              # (J, 2 occ, 3)
    pk_a = np.array(p["peak"]["a"])     # (J, 2)
    pk_b = np.array(p["peak"]["b"])
    pk_sd = np.array(p["peak"]["sd"])
    pk_w = p["peak"]["white"]
    bad = Markov(p["bad"]["p_on"], p["bad"]["mean_len"])
    limb_bad = Markov(p["bad"]["limb_p_on"], p["bad"]["limb_mean_len"], n=NLIMB)
    bad_gain = np.array(p["bad"]["gain"])   # (J, 2): u/v, depth
    swap = Markov(p["swap"]["p_on"], p["swap"]["mean_len"])
    ramp_s = max(p["bad"].get("ramp_s", 1e-9), 1e-9)
    spell = np.zeros(J)
    out = np.zeros_like(truth)
    last = None
    jj = np.arange(J)
    for i in range(len(truth)):
        dt = np.inf if last is None else (truth_t_ns[i] - last) * 1e-9
        last = truth_t_ns[i]
        h = np.sqrt(1.0 - w) * latent.step(rng, dt) + np.sqrt(w) * rng.standard_normal(3 * J)
        z = (chol @ h).reshape(J, 3)
        y = np.sqrt(1.0 - pk_w) * peak_ar.step(rng, dt) + np.sqrt(pk_w) * rng.standard_normal(J)
        is_bad = bad.step(rng, onset_gain[i]) | limb_bad.step(rng)[LIMB]
        is_swap = swap.step(rng)
        o = occ[i].astype(int)
        # A spell's gain comes and goes over `ramp_s`, as the CNN's large errors do.
        a = np.exp(-dt / ramp_s) if np.isfinite(dt) else 0.0
        spell = a * spell + (1.0 - a) * is_bad
        gain = (1.0 + (bad_gain - 1.0) * spell[:, None])[:, [0, 0, 1]]
        e = bias[jj, o] + gain * sd[jj, o] * z
        src = np.where(is_swap & inside[i][MIRROR], MIRROR, jj)
        t = pulled(truth[i, :, :3], pull, spell)[src]
        out[i, :, 0] = t[:, 0] + e[:, 0]
        out[i, :, 1] = t[:, 1] + e[:, 1]
        out[i, :, 2] = np.maximum(t[:, 2] * (1.0 + e[:, 2]), 0.05)
        zuv = np.hypot(gain[:, 0] * z[:, 0], gain[:, 0] * z[:, 1])
        conf = pk_a[jj, o] + pk_b[jj, o] * peak_x(zuv) + pk_sd[jj, o] * y
        out[i, :, 3] = np.where(inside[i], np.clip(conf, 0.01, 1.0), 0.0)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("truth")
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--params", default=PARAMS)
    a = ap.parse_args()
    params = json.load(open(a.params))
    frame, t_ns, truth = read_detections(a.truth)
    write_detections(a.out, frame, t_ns, generate(t_ns, truth, params, a.seed))


if __name__ == "__main__":
    main()

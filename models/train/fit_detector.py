#!/usr/bin/env python3
"""Fit the fitted detector's error model to the shipped CNN (issue 17): models/detector/cnn_errors.json.

For every tune clip of models/train/split.toml and seed, the clip's simulated session (kept in
--sessions, as scripts/report_table.py makes them) is replayed twice with `--write-detections`:
with the shipped f32 CNN (its decoded pixels, depths and raw peaks) and with the noisy detector
at noise scale 0 (the truth in the same form: exact pixels and depths, a peak under 0.7 where
the body hides the joint). Pairing them frame by frame gives the CNN's errors, and from them the
parameters of scripts/fitted_detector.py (its doc has the model):

0. **Towards the mean pose, while lost** (two passes): the truth's mean `mu` per joint and u,
   v, depth; a first pass of 1-6 without the pull finds the bad spells (the posterior of step
   3); the slopes of the CNN's error on the truth's departure from `mu` in and out of spells
   (`beta_bad`, `beta`) come from one regression on both; the second pass of 1-6 measures the
   errors from the truth so drawn in. Then how often spells start against the joint's
   departure from the mean pose (in the truth's spread): log-linear through eight bins.
1. **Left/right swaps**: a detection nearer its mirror joint's truth than half its distance to
   its own, where the two are at least 30 px apart. Onset rate and mean length per joint pair.
2. **Bias and spread** per joint and visibility: the median and 1.4826 MAD of the u, v pixel
   errors and the relative depth error (swaps measured from the mirror joint).
3. **Bad spells**: a two-component scale mixture of the unit 2D errors per joint (EM); the
   narrow component's width rescales the spread, the wide one's ratio is `bad_gain`; samples
   the wide one explains better are bad, whose runs give the onset rate and mean length.
4. **Time**: the autocorrelation of the good unit errors at lags 1-8 frames, fitted as
   `(1 - white) exp(-lag dt / tau)` per component group (u/v, depth).
5. **Across joints and components**: the whole 45 x 45 correlation of the unit errors (u, v,
   depth of 15 joints; clipped at 4, swaps out), made positive definite, and its Cholesky factor.
6. **Peak**: per joint and visibility, the raw peak regressed on the log of the unit 2D
   error's length (`a`, `b`, residual `sd`); the residuals' time correlation as in 4.

7. **Calibration**: eight rounds of drawing the fitted detector on the same recordings and
   moving each joint's white share (and bad spells), the correlation's same-limb and
   other-limb blocks and the peak's slope until what +Smooth's Gaussian removes of each
   joint's u/v and depth error, the mean same-limb and other-limb correlations and Spearman's
   (peak, error) match the CNN's (`calibrate`).

8. **Calibrated on the method itself**: for each ramp time (--ramps) and share of the CNN's
   per-joint smoothing gains that step 7 aims at (--smooth-scales), step 7, then the method's
   raw and +Smooth rows on the fitted detector's output and on the CNN's (the same tune clips
   and seeds, `egopose replay --detections`, `egopose eval`); the run whose largest relative
   miss of the three statistics the issue names (raw PA-MPJPE, BA/PA, +Smooth's gain) is
   smallest is kept. Without a ramp (spells that jump in and out) +Smooth gained 40 % more on
   the fitted detector than on the CNN; aiming at the CNN's own per-joint smoothing gains,
   20-27 % more (the constants' comments have the sweeps).

Nothing here reads a report clip. Writes a PNG of the CNN's statistics beside
the model's (docs/img/detector_fit.png). Deterministic from the seeds; progress on stderr.

Usage (after cargo build --release; clips from ../shared/data):
    python3 models/train/fit_detector.py [--sessions out/report] [--work out/fit] [--seeds 1 2 3]
        [--ramps 0.8] [--smooth-scales 0.8 0.9 1.0]
About 6 minutes here once the detections exist (the first run replays the CNN on 42 sessions).
It rewrites its own entry of models/manifest.toml (between the detector markers).
"""
import argparse
import hashlib
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import fitted_detector as fd  # noqa: E402
import report_table as rt  # noqa: E402
from report_table import clips_of, run  # noqa: E402
from update_manifest import replace_block  # noqa: E402

EXE = os.path.join(ROOT, "target", "release", "egopose")
OUT = os.path.join(ROOT, "models", "detector", "cnn_errors.json")
PNG = os.path.join(ROOT, "docs", "img", "detector_fit.png")
J = fd.J
LAGS = np.arange(1, 9)
SWAP_SEP_PX = 30.0
SMOOTH_SIGMA = 2.0  # +Smooth's tuned width (scripts/report_table.py)
# The bad spells' ramp times tried (s); the one chosen is in cnn_errors.json ("ramp_sweep").
# The bad spells' ramp time (s). An earlier sweep on the tune clips (3 seeds; the pull to the
# mean then on every frame) with the calibration aiming at the CNN's own per-joint smoothing
# gains put +Smooth's gain on the method 20-27 % above the CNN's for ramps of 0.3-3 s and raw
# PA-MPJPE +7.6 % to +3.5 % (falling with the ramp), 40 % above without a ramp: 0.8 s is kept.
RAMPS = [0.8]
# The share of the CNN's per-joint smoothing gain (in pixels and depth) the calibration aims at:
# the method's PA-MPJPE feels the errors after a per-frame similarity alignment, which takes
# away their slow, body-wide part, so the rest must be a little less white than the pixel
# statistic says. Chosen by the method's +Smooth gain among these (tune clips: 0.8 / 0.9 / 1.0
# gave 6.2 / 7.1 / 8.0 % against the CNN's 7.0 %).
SMOOTH_SCALES = [0.8, 0.9, 1.0]
SMOOTH_TARGET_SCALE = 1.0  # set per run from SMOOTH_SCALES


def session(sessions, clip, seed):
    """The clip's simulated session `seed` (scripts/report_table.py's), made if missing:
    (name, directory, recording)."""
    d, rec = rt.session(sessions, clip, seed)
    return os.path.splitext(os.path.basename(clip))[0], d, rec


def cnn_detections(work, name, seed, rec):
    """The shipped CNN's detections of a session (decoded pixels, depths, raw peaks), made if
    missing."""
    path = os.path.join(work, f"{name}_s{seed}_cnn.csv")
    if not os.path.exists(path):
        print(f"detections {name} seed {seed} cnn", file=sys.stderr, flush=True)
        run([EXE, "replay", rec, "--variant", "raw", "--detector", "model", "--no-progress",
             "--out", os.path.join(work, "scratch.csv"), "--write-detections", path + ".tmp"])
        os.rename(path + ".tmp", path)
    return path


def collect(sessions, work, clips, seeds):
    """[(name, seed, t_ns, cnn (N, J, 4), truth (N, J, 4))] and {(name, seed): frame numbers}."""
    out, frames = [], {}
    for clip in clips:
        for s in seeds:
            name, d, rec = session(sessions, clip, s)
            fc, _, c = fd.read_detections(cnn_detections(work, name, s, rec))
            ft, t_ns, t = fd.read_detections(rt.truth_detections(d, rec))
            if not (fc == ft).all():
                sys.exit(f"{name} seed {s}: the CNN's and the truth's frames differ")
            out.append((name, s, t_ns, c, t))
            frames[(name, s)] = ft
    return out, frames


def errors(cnn, truth):
    """Per sample: swapped, the errors (u px, v px, relative depth) from the joint detected
    (the mirror's truth where swapped), inside the image circle, hidden by the body."""
    inside, occ = fd.truth_flags(truth)
    own = np.linalg.norm(cnn[:, :, :2] - truth[:, :, :2], axis=2)
    mirror = truth[:, fd.MIRROR]
    mir = np.linalg.norm(cnn[:, :, :2] - mirror[:, :, :2], axis=2)
    sep = np.linalg.norm(truth[:, :, :2] - mirror[:, :, :2], axis=2)
    swapped = inside & inside[:, fd.MIRROR] & (sep > SWAP_SEP_PX) & (mir < 0.5 * own)
    src = np.where(swapped[:, :, None], mirror, truth)
    e = np.empty(cnn.shape[:2] + (3,))
    e[:, :, :2] = cnn[:, :, :2] - src[:, :, :2]
    e[:, :, 2] = cnn[:, :, 2] / np.maximum(src[:, :, 2], 1e-3) - 1.0
    return swapped, e, inside, occ


def runs(labels):
    """(onsets, frames in state, frames out of state) of a (N,) boolean series."""
    on = int(labels[0]) + int(np.sum(labels[1:] & ~labels[:-1]))
    return on, int(labels.sum()), int((~labels).sum())


def chain(series):
    """(p_on per frame, mean length) of a two-state chain from boolean series."""
    on = inn = out = 0
    for lab in series:
        a, b, c = runs(lab)
        on, inn, out = on + a, inn + b, out + c
    mean_len = inn / on if on else 1.0
    return (on / out if out else 0.0), max(mean_len, 1.0)


QUANTILES = np.array([0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 0.98])


def mixture(r):
    """A zero-mean 2D Gaussian scale mixture through the quantiles of the radii r (grid search:
    the tails are what the method feels, so they are matched, not the likelihood):
    (pi_bad, s_good, s_bad, posterior of bad per sample)."""
    xq = np.quantile(r, QUANTILES)
    pi = np.linspace(0.01, 0.6, 60)[:, None, None, None]
    s1 = np.geomspace(0.2, 2.0, 80)[None, :, None, None]
    k = np.geomspace(1.2, 20.0, 60)[None, None, :, None]
    x = xq[None, None, None, :]
    cdf = 1 - (1 - pi) * np.exp(-x ** 2 / (2 * s1 ** 2)) - pi * np.exp(-x ** 2 / (2 * (k * s1) ** 2))
    cost = ((cdf - QUANTILES) ** 2).sum(-1)
    i, j, m = np.unravel_index(np.argmin(cost), cost.shape)
    pi, s1, s2 = float(pi[i, 0, 0, 0]), float(s1[0, j, 0, 0]), float(s1[0, j, 0, 0] * k[0, 0, m, 0])
    l1 = (1 - pi) * r / s1 ** 2 * np.exp(-r ** 2 / (2 * s1 ** 2))
    l2 = pi * r / s2 ** 2 * np.exp(-r ** 2 / (2 * s2 ** 2))
    return pi, s1, s2, l2 / np.maximum(l1 + l2, 1e-300)


def acf(series_list, lags):
    """Autocorrelation at `lags` of unit series (NaN where not used), pooled."""
    num = np.zeros(len(lags))
    den = np.zeros(len(lags))
    for x in series_list:
        for i, k in enumerate(lags):
            if len(x) <= k:
                continue
            a, b = x[:-k], x[k:]
            ok = np.isfinite(a) & np.isfinite(b)
            num[i] += np.sum(a[ok] * b[ok])
            den[i] += np.sqrt(np.sum(a[ok] ** 2) * np.sum(b[ok] ** 2))
    return num / np.maximum(den, 1e-12)


def fit_time(rho, dt_s):
    """(white, tau_s) of `(1 - white) exp(-lag dt / tau)` through the positive lags of rho."""
    ok = rho > 0.05
    if ok.sum() < 2:
        return 1.0, dt_s
    slope, icpt = np.polyfit(LAGS[ok] * dt_s, np.log(rho[ok]), 1)
    tau = -1.0 / slope if slope < 0 else 10.0
    return float(np.clip(1.0 - np.exp(icpt), 0.0, 1.0)), float(np.clip(tau, dt_s, 10.0))


def blocks():
    """Masks of the 45 x 45 correlation's blocks: (same limb, other limb) x (u/v, depth), the
    pairs of different joints only."""
    joint = np.repeat(np.arange(J), 3)
    comp = np.tile(np.arange(3), J)
    limb = np.array(fd.LIMB)[joint]
    other = joint[:, None] != joint[None, :]
    same_limb = limb[:, None] == limb[None, :]
    uv = (comp[:, None] < 2) & (comp[None, :] < 2)
    dd = (comp[:, None] == 2) & (comp[None, :] == 2)
    return {"same_uv": other & same_limb & uv, "diff_uv": other & ~same_limb & uv,
            "same_depth": other & same_limb & dd, "diff_depth": other & ~same_limb & dd}


def scaled_cholesky(correlation):
    """The Cholesky factor of the fitted correlation with its blocks scaled (`calibrate`),
    made positive definite again."""
    R = np.array(correlation["fitted"])
    for name, m in blocks().items():
        R = np.where(m, R * correlation["scale"][name], R)
    R = np.clip(R, -0.95, 0.95)
    np.fill_diagonal(R, 1.0)
    val, vec = np.linalg.eigh((R + R.T) / 2)
    R = (vec * np.maximum(val, 1e-3)) @ vec.T
    d = np.sqrt(np.diag(R))
    return np.linalg.cholesky(R / np.outer(d, d)).tolist()


def fit_shrink(recs, post=None):
    """mu (J, 3): the truth's mean pixel and depth per joint; beta (J, 3): the slope of the CNN's
    error on the truth's departure from it (least squares with an intercept, over the samples
    inside the image circle and not swapped; trimming the large errors would bias the slope
    towards 0, as they are where the truth is far from the mean). With the bad spells'
    posterior `post` (per recording, (N, J)), the slopes out of and in spells from one
    regression on both: (mu, beta, beta_bad); without, beta_bad is None."""
    T = np.concatenate([t for *_, t in recs])
    sw = np.concatenate([errors(c, t)[0] for _, _, _, c, t in recs])
    e = np.concatenate([c[:, :, :3] - t[:, :, :3] for _, _, _, c, t in recs])
    W = None if post is None else np.concatenate(post)
    ins = T[:, :, 3] > 0
    mu = np.array([[T[ins[:, j], j, c].mean() for c in range(3)] for j in range(J)])
    beta, beta_bad = np.zeros((J, 3)), np.zeros((J, 3))
    for j in range(J):
        m = ins[:, j] & ~sw[:, j]
        for c in range(3):
            x = T[m, j, c] - mu[j, c]
            cols = [x] if W is None else [(1 - W[m, j]) * x, W[m, j] * x]
            A = np.stack(cols + [np.ones(m.sum())], axis=1)
            coef = np.linalg.lstsq(A, e[m, j, c], rcond=None)[0]
            beta[j, c] = coef[0]
            beta_bad[j, c] = coef[1] if W is not None else 0.0
    return mu, beta, (None if W is None else beta_bad)


def fit(recs):
    """Two passes: the first without the pull to the mean finds the bad spells (posterior per
    sample); the pull's slopes in and out of them come from a regression on both, and how
    often spells start from the truth's departure from the mean pose; the second pass fits
    everything else on the errors left."""
    mu, _, _ = fit_shrink(recs)
    none = {"mean": mu.tolist(), "beta": np.zeros((J, 3)).tolist(),
            "beta_bad": np.zeros((J, 3)).tolist()}
    _, post = fit_pass(recs, none, None)
    _, beta, beta_bad = fit_shrink(recs, post)
    T = np.concatenate([t for *_, t in recs])
    ins = T[:, :, 3] > 0
    shrink = {"mean": mu.tolist(), "beta": beta.tolist(), "beta_bad": beta_bad.tolist()}
    params, post = fit_pass(recs, shrink, post)
    # how often spells start, against the departure from the mean pose (unit: the truth's own
    # spread per joint): the onset rate per departure bin, log-linear in it
    spread = np.array([[T[ins[:, j], j, c].std() for c in range(2)] for j in range(J)])
    dep = np.hypot((T[:, :, 0] - mu[:, 0]) / spread[:, 0], (T[:, :, 1] - mu[:, 1]) / spread[:, 1])
    lab = np.concatenate(post) > 0.5
    prev = np.concatenate([np.vstack([np.zeros((1, J), bool), p[:-1] > 0.5]) for p in post])
    off = ins & ~prev
    onset = lab & off
    edges = np.quantile(dep[off], np.linspace(0, 1, 9))
    idx = np.clip(np.digitize(dep, edges[1:-1]), 0, 7)
    rate = np.array([onset[off & (idx == b)].mean() for b in range(8)])
    mid = np.array([np.median(dep[off & (idx == b)]) for b in range(8)])
    ok = rate > 0
    alpha = float(np.polyfit(mid[ok], np.log(rate[ok]), 1)[0])
    norm = [float(np.mean(np.exp(alpha * dep[off[:, j], j]))) for j in range(J)]
    params["bad"]["onset_by_departure"] = {
        "alpha": alpha, "norm": norm, "spread_px": spread.tolist(),
        "bins_departure": mid.tolist(), "bins_onset_rate": rate.tolist()}
    return params


def unit_errors(E, bias, sd):
    """Each recording's errors less the bias, over the spread of the joint's visibility class
    (NaN outside the image circle)."""
    out = []
    for _, e, ins, occ in E:
        jj = np.arange(J)[None, :]
        o = occ.astype(int)
        z = (e - bias[jj, o]) / sd[jj, o]
        z[~ins] = np.nan
        out.append(z)
    return out


def fit_pass(recs, shrink, post):
    """One pass of the fit on the errors left by `shrink` (with the spells' posterior `post`
    per recording, (N, J), where the pull differs in spells); returns the parameters and the
    spells' posterior."""
    recs = [(n, s, t, c, fd.shrunk(tr, {"shrink": shrink}, None if post is None else post[i]))
            for i, (n, s, t, c, tr) in enumerate(recs)]
    E = [errors(c, t) for _, _, _, c, t in recs]
    dt_s = float(np.median(np.concatenate([np.diff(r[2]) for r in recs]))) * 1e-9
    # 1. swaps
    sw_on, sw_len = np.zeros(J), np.ones(J)
    for j in range(1, J):
        pair = sorted({j, fd.MIRROR[j]})
        p, m = chain([E[i][0][:, k] for i in range(len(E)) for k in pair])
        sw_on[j], sw_len[j] = p, m
    # 2. bias and spread per joint and visibility
    bias = np.zeros((J, 2, 3))
    sd = np.ones((J, 2, 3))
    for j in range(J):
        for o in (0, 1):
            rows = np.concatenate([e[:, j][ins[:, j] & (occ[:, j] == bool(o))] for _, e, ins, occ in E])
            if len(rows) < 30:  # too few hidden samples: the visible ones', widened below
                continue
            bias[j, o] = np.median(rows, axis=0)
            sd[j, o] = 1.4826 * np.median(np.abs(rows - bias[j, o]), axis=0)
        for o in (0, 1):
            n = sum(int((ins[:, j] & (occ[:, j] == bool(o))).sum()) for _, _, ins, occ in E)
            if n < 30:
                bias[j, o] = bias[j, 1 - o]
                sd[j, o] = sd[j, 1 - o] * (1.3 if o else 1 / 1.3)
    Z = unit_errors(E, bias, sd)
    # 3. bad spells
    bad_on, bad_len, gain = np.zeros(J), np.ones(J), np.ones((J, 2))
    bad_lab, post_all = [], []
    for j in range(J):
        r = np.concatenate([np.hypot(z[:, j, 0], z[:, j, 1]) for z in Z])
        ok = np.isfinite(r)
        pi, s1, s2, post = mixture(r[ok])
        sd[j, :, :2] *= s1
        gain[j, 0] = s2 / s1
        lab = np.zeros(len(r), bool)
        lab[np.flatnonzero(ok)] = post > 0.5
        pj = np.zeros(len(r))
        pj[np.flatnonzero(ok)] = post
        post_all.append(pj)
        dz = np.concatenate([z[:, j, 2] for z in Z])
        good_d = dz[ok][post <= 0.5]
        bad_d = dz[ok][post > 0.5]
        sdd = 1.4826 * np.median(np.abs(good_d)) if len(good_d) else 1.0
        sd[j, :, 2] *= sdd
        if len(bad_d) > 10:
            gain[j, 1] = max(1.4826 * np.median(np.abs(bad_d)) / sdd, 1.0)
        bad_lab.append(lab)
    splits = np.cumsum([len(z) for z in Z])[:-1]
    per_rec = [np.split(bad_lab[j], splits) for j in range(J)]
    # Limb-wide spells: the share of the joints' spells that two joints of a limb have at once.
    # With a limb chain of stationary share q and independent joint chains, the covariance of
    # two joints' labels is q (1 - m_a)(1 - m_c) / (1 - q) for marginal shares m.
    lab = np.stack(bad_lab, axis=1)
    marg = lab.mean(0)
    limb_on, limb_len = np.zeros(fd.NLIMB), np.ones(fd.NLIMB)
    limb_q = np.zeros(fd.NLIMB)
    for limb in range(1, fd.NLIMB):
        js = [j for j in range(J) if fd.LIMB[j] == limb]
        odds = [np.mean(lab[:, a] & lab[:, c]) - marg[a] * marg[c] for a in js for c in js if a < c]
        odds = [o / ((1 - marg[a]) * (1 - marg[c])) for o, (a, c) in
                zip(odds, [(a, c) for a in js for c in js if a < c])]
        q = float(np.clip(np.mean(odds) / (1 + np.mean(odds)), 0.0, 0.9 * marg[js].min()))
        limb_q[limb] = q
        limb_len[limb] = float(np.mean([chain(per_rec[j])[1] for j in js]))
        limb_on[limb] = q / (1 - q) / limb_len[limb]
    for j in range(J):
        _, bad_len[j] = chain(per_rec[j])
        # the joint's own chain makes up the rest of its share: m = q + (1 - q) m_own
        q = limb_q[fd.LIMB[j]]
        m_own = max((marg[j] - q) / (1 - q), 0.0)
        bad_on[j] = m_own / max(1 - m_own, 1e-6) / bad_len[j]
    # unit errors again, with the narrowed spreads (Z2: all; G: bad and swapped samples out)
    Z2 = unit_errors(E, bias, sd)
    G = []
    for i, ((sw, e, ins, occ), z) in enumerate(zip(E, Z)):
        o = occ.astype(int)
        jj = np.arange(J)[None, :]
        g = (e - bias[jj, o]) / sd[jj, o]
        keep = ins & ~sw & ~np.stack([per_rec[j][i] for j in range(J)], axis=1)
        g[~keep] = np.nan
        G.append(g)
    # 4. time
    temporal = {}
    for name, comps in (("uv", [0, 1]), ("depth", [2])):
        rho = acf([g[:, j, c] for g in G for j in range(J) for c in comps], LAGS)
        white, tau = fit_time(rho, dt_s)
        temporal[name] = {"white": white, "tau_s": tau, "acf": rho.tolist(),
                          "white_joint": [white] * J}
    # 5. across joints and components: the correlation of the unit errors (clipped at 4, bad
    # spells in, swaps out), pairwise over the frames both are inside the image circle, made
    # positive definite
    X = np.concatenate([np.clip(np.where(np.isfinite(z), z, np.nan), -4, 4) for z in
                        [np.where(sw[:, :, None], np.nan, z) for (sw, _, _, _), z in zip(E, Z2)]])
    X = X.reshape(len(X), 3 * J)
    ok = np.isfinite(X)
    Xc = np.where(ok, X - np.nanmean(X, 0), 0.0)
    n = ok.T.astype(float) @ ok.astype(float)
    cov = (Xc.T @ Xc) / np.maximum(n, 1)
    sq = np.sqrt(np.diag(cov))
    R = cov / np.outer(sq, sq)
    val, vec = np.linalg.eigh((R + R.T) / 2)
    R = (vec * np.maximum(val, 1e-3)) @ vec.T
    d = np.sqrt(np.diag(R))
    R = R / np.outer(d, d)
    correlation = {"fitted": R.tolist(), "scale": {"same_uv": 1.0, "diff_uv": 1.0,
                                                   "same_depth": 1.0, "diff_depth": 1.0}}
    correlation["cholesky"] = scaled_cholesky(correlation)
    # 6. peak
    pa, pb, psd = np.zeros((J, 2)), np.zeros((J, 2)), np.zeros((J, 2))
    resid = []
    for j in range(J):
        for o in (0, 1):
            xs, ys = [], []
            for (sw, e, ins, occ), (_, _, _, c, _) in zip(E, recs):
                oo = occ.astype(int)
                g = (e[:, j] - bias[j, oo[:, j]]) / sd[j, oo[:, j]]
                m = ins[:, j] & (occ[:, j] == bool(o))
                xs.append(fd.peak_x(np.hypot(g[m, 0], g[m, 1])))
                ys.append(c[m, j, 3])
            x, y = np.concatenate(xs), np.concatenate(ys)
            if len(x) < 30:
                pa[j, o], pb[j, o], psd[j, o] = pa[j, 1 - o], pb[j, 1 - o], psd[j, 1 - o]
                continue
            b, a = np.polyfit(x, y, 1)
            pa[j, o], pb[j, o] = a, b
            psd[j, o] = np.std(y - (a + b * x))
    for (sw, e, ins, occ), (_, _, _, c, _) in zip(E, recs):
        oo = occ.astype(int)
        jj = np.arange(J)[None, :]
        g = (e - bias[jj, oo]) / sd[jj, oo]
        x = fd.peak_x(np.hypot(g[:, :, 0], g[:, :, 1]))
        r = (c[:, :, 3] - (pa[jj, oo] + pb[jj, oo] * x)) / np.maximum(psd[jj, oo], 1e-6)
        r[~ins] = np.nan
        resid += [r[:, j] for j in range(J)]
    rho_p = acf(resid, LAGS)
    pw, ptau = fit_time(rho_p, dt_s)
    post_rec = np.split(np.stack(post_all, axis=1), np.cumsum([len(z) for z in Z])[:-1])
    return {
        "shrink": shrink,
        "bias": bias.tolist(), "sd": sd.tolist(),
        "bad": {"p_on": bad_on.tolist(), "mean_len": bad_len.tolist(), "gain": gain.tolist(),
                "limb_p_on": limb_on.tolist(), "limb_mean_len": limb_len.tolist()},
        "swap": {"p_on": sw_on.tolist(), "mean_len": sw_len.tolist()},
        "temporal": temporal,
        "correlation": correlation,
        "peak": {"a": pa.tolist(), "b": pb.tolist(), "sd": psd.tolist(), "white": pw,
                 "tau_s": ptau, "acf": rho_p.tolist()},
        "frame_dt_s": dt_s,
    }, post_rec


def smooth(x, m):
    """x (N, J, C) smoothed along the frames by a Gaussian of SMOOTH_SIGMA frames over the
    samples where m (N, J) is 1 (the weights renormalised)."""
    k = np.arange(-int(3 * SMOOTH_SIGMA), int(3 * SMOOTH_SIGMA) + 1)
    w = np.exp(-k ** 2 / (2 * SMOOTH_SIGMA ** 2))
    conv = lambda a: np.apply_along_axis(lambda v: np.convolve(v, w, mode="same"), 0, a)
    xm = np.where(m[:, :, None] > 0, x, 0.0)
    return conv(xm * m[:, :, None]) / np.maximum(conv(np.repeat(m[:, :, None], x.shape[2], 2)), 1e-9)


def stats(recs):
    """The statistics the PNG and the table compare: per joint the median and p90 2D error (px)
    and median |relative depth error|, visible and hidden; swap rate per joint; the u/v and
    depth autocorrelation (lags 1-8) and same/other-limb correlations of the errors; the mean
    peak in bins of the 2D error, and Spearman's (peak, 2D error)."""
    E = [errors(c, t) for _, _, _, c, t in recs]
    s = {}
    r = np.concatenate([np.hypot(e[:, :, 0], e[:, :, 1]) for _, e, _, _ in E])
    own = np.concatenate([np.linalg.norm(c[:, :, :2] - t[:, :, :2], axis=2) for _, _, _, c, t in recs])
    d = np.concatenate([np.abs(e[:, :, 2]) for _, e, _, _ in E])
    ins = np.concatenate([x[2] for x in E])
    occ = np.concatenate([x[3] for x in E])
    sw = np.concatenate([x[0] for x in E])
    pk = np.concatenate([c[:, :, 3] for _, _, _, c, _ in recs])
    for tag, m in (("visible", ins & ~occ), ("hidden", occ)):
        s[f"med_px_{tag}"] = [float(np.median(own[m[:, j], j])) if m[:, j].sum() else np.nan for j in range(J)]
        s[f"p90_px_{tag}"] = [float(np.percentile(own[m[:, j], j], 90)) if m[:, j].sum() else np.nan for j in range(J)]
        s[f"med_depth_{tag}"] = [float(np.median(d[m[:, j], j])) if m[:, j].sum() else np.nan for j in range(J)]
    s["swap_rate"] = [float(sw[ins[:, j], j].mean()) for j in range(J)]
    s["p90_px_all"] = [float(np.percentile(own[ins[:, j], j], 90)) for j in range(J)]
    _, beta, _ = fit_shrink(recs)
    s["shrink_beta_u"], s["shrink_beta_depth"] = beta[:, 0].tolist(), beta[:, 2].tolist()
    # unit-free errors for time and joint structure: each joint's own-truth error over its sd
    def series(comp):
        out = []
        for (swp, e, i, o) in E:
            x = e[:, :, comp].copy()
            x[~i | swp] = np.nan
            x = (x - np.nanmedian(x, axis=0)) / (1.4826 * np.nanmedian(np.abs(x - np.nanmedian(x, axis=0)), axis=0) + 1e-9)
            out.append(np.clip(x, -4, 4))
        return out
    for name, comps in (("uv", [0, 1]), ("depth", [2])):
        xs = [x for c in comps for x in series(c)]
        s[f"acf_{name}"] = acf([x[:, j] for x in xs for j in range(J)], LAGS).tolist()
        same, diff = [], []
        for x in xs:
            for a in range(J):
                for b in range(a + 1, J):
                    ok = np.isfinite(x[:, a]) & np.isfinite(x[:, b])
                    if ok.sum() >= 20:
                        (same if fd.LIMB[a] == fd.LIMB[b] else diff).append(np.corrcoef(x[ok, a], x[ok, b])[0, 1])
        s[f"corr_same_{name}"], s[f"corr_diff_{name}"] = float(np.mean(same)), float(np.mean(diff))
    # per joint, lag 1, in pixels and relative depth as they are (large errors weigh most,
    # as in the method's millimetres)
    for name, comps in (("uv", [0, 1]), ("depth", [2])):
        s[f"acf1_raw_{name}"] = []
        for j in range(J):
            xs = []
            for (swp, e, i, o) in E:
                for c in comps:
                    x = e[:, j, c].copy()
                    x[~i[:, j]] = np.nan
                    xs.append(x - np.nanmedian(x) if np.isfinite(x).any() else x)
            s[f"acf1_raw_{name}"].append(float(acf(xs, LAGS[:1])[0]))
    # per joint, what Gaussian smoothing of +Smooth's width removes of the mean 2D error (px)
    # and of the mean |depth error| (m), the detections smoothed over the frames where the
    # joint is inside the image circle
    num, den = np.zeros((J, 2)), np.zeros((J, 2))
    for (_, _, _, c, t) in recs:
        m = (t[:, :, 3] > 0).astype(float)
        e = c[:, :, :3] - t[:, :, :3]
        es = smooth(e, m)
        num[:, 0] += (m * np.linalg.norm(es[:, :, :2], axis=2)).sum(0)
        den[:, 0] += (m * np.linalg.norm(e[:, :, :2], axis=2)).sum(0)
        num[:, 1] += (m * np.abs(es[:, :, 2])).sum(0)
        den[:, 1] += (m * np.abs(e[:, :, 2])).sum(0)
    g = 1.0 - num / np.maximum(den, 1e-9)
    s["smooth_gain_uv"], s["smooth_gain_depth"] = g[:, 0].tolist(), g[:, 1].tolist()
    edges = np.array([0, 5, 10, 20, 40, 80, 160, 1e9])
    rr, pp = own[ins], pk[ins]
    idx = np.digitize(rr, edges) - 1
    s["peak_by_err"] = [float(pp[idx == b].mean()) if (idx == b).any() else np.nan for b in range(len(edges) - 1)]
    s["peak_bins_px"] = edges[:-1].tolist()
    rk = lambda v: np.argsort(np.argsort(v))
    s["spearman_peak_err"] = float(np.corrcoef(rk(rr), rk(pp))[0, 1])
    s["mean_peak"] = float(pp.mean())
    return s


def generated(work, recs, frames, params, tag="fit"):
    """The fitted detector's output for each recording (seed = the session's seed), written to
    --work as a detections file too, in the recs' form."""
    out = []
    for name, s, t_ns, _, truth in recs:
        det = fd.generate(t_ns, truth, params, s)
        fd.write_detections(os.path.join(work, f"{name}_s{s}_{tag}.csv"), frames[(name, s)],
                            t_ns, det)
        out.append((name, s, t_ns, det, truth))
    return out


def calibrate(recs, params, target, rounds=8):
    """Adjusts the fitted parameters until the fitted detector's own statistics on the same
    recordings match the CNN's: per joint and component (u/v, depth), what +Smooth's Gaussian
    removes of the error (through the joint's white share; where none is left, through longer
    bad spells for u/v and smaller depth jumps for depth), and Spearman's (peak, error)
    (through the peak's slope). The fit's white shares come from the clean samples, and bad
    spells and swaps add jumps on top, so the fit alone overstates what smoothing removes.
    `target`: the CNN's `stats(recs)`."""
    for k in range(rounds):
        got = stats([(n, s, t, fd.generate(t, tr, params, s), tr) for n, s, t, _, tr in recs])
        dev = [np.abs(np.array(got[f"smooth_gain_{g}"]) - target[f"smooth_gain_{g}"]).max()
               for g in ("uv", "depth")]
        print(f"calibration round {k}: per joint smoothing gain, largest miss {100 * dev[0]:.1f} "
              f"points (u/v), {100 * dev[1]:.1f} (depth); acf lag 1 uv {got['acf_uv'][0]:.3f} (CNN "
              f"{target['acf_uv'][0]:.3f}), depth {got['acf_depth'][0]:.3f} "
              f"({target['acf_depth'][0]:.3f}); same-limb corr uv {got['corr_same_uv']:.3f} "
              f"({target['corr_same_uv']:.3f}); Spearman {got['spearman_peak_err']:.3f} "
              f"({target['spearman_peak_err']:.3f})", file=sys.stderr, flush=True)
        for g in ("uv", "depth"):
            t = params["temporal"][g]
            keep = (1 - t["white"]) * target[f"acf_{g}"][0] / got[f"acf_{g}"][0]
            t["white"] = float(np.clip(1 - keep, 0.0, 1.0))
            # per joint: the white share sets how much smoothing removes; where none is left
            # to take away, the joint's bad spells last longer (they jump in and out), or for
            # depth jump less
            want = np.array(target[f"smooth_gain_{g}"]) * SMOOTH_TARGET_SCALE
            have = np.array(got[f"smooth_gain_{g}"])
            wj = np.array(t["white_joint"]) + 2.0 * (want - have)
            for j in np.flatnonzero((wj < 0) & (have > want)):
                if g == "uv":
                    params["bad"]["mean_len"][j] = float(min(params["bad"]["mean_len"][j] * 1.3, 200.0))
                    params["bad"]["p_on"][j] = float(params["bad"]["p_on"][j] / 1.3)
                else:  # depth: the bad spells' depth jumps are smaller
                    gd = params["bad"]["gain"][j][1]
                    params["bad"]["gain"][j][1] = float(1.0 + 0.7 * (gd - 1.0))
            t["white_joint"] = np.clip(wj, 0.0, 0.95).tolist()
        # the correlation's blocks, towards the CNN's same-limb and other-limb correlations
        cor = params["correlation"]
        for g in ("uv", "depth"):
            for b in ("same", "diff"):
                k_ = f"corr_{b}_{g}"
                f = target[k_] / got[k_] if got[k_] > 1e-3 else 1.0
                cor["scale"][f"{b}_{g}"] = float(np.clip(cor["scale"][f"{b}_{g}"] * f, 0.0, 4.0))
        cor["cholesky"] = scaled_cholesky(cor)
        f = target["spearman_peak_err"] / got["spearman_peak_err"]
        params["peak"]["b"] = (np.array(params["peak"]["b"]) * f).tolist()
    params["calibration"] = {"rounds": rounds, "cnn": {k: target[k] for k in CAL_KEYS},
                             "last_round": {k: got[k] for k in CAL_KEYS}}
    return params


CAL_KEYS = ("acf_uv", "acf_depth", "acf1_raw_uv", "acf1_raw_depth", "smooth_gain_uv",
            "smooth_gain_depth", "corr_same_uv", "corr_diff_uv", "corr_same_depth",
            "corr_diff_depth", "spearman_peak_err")


def method_numbers(sessions, work, recs, tag):
    """Pooled (frame-weighted) raw PA, BA and +Smooth PA (mm) of the method's raw and smooth rows
    on detections `tag` (cnn or fit) over the recordings, scored on the same frames."""
    tot, n = np.zeros(3), 0
    for name, s, _, _, _ in recs:
        d = os.path.join(sessions, f"{name}_s{s}")
        rec, gt = os.path.join(d, "session.mcap"), os.path.join(work, f"{name}_s{s}_gt.csv")
        det = os.path.join(work, f"{name}_s{s}_{tag}.csv")
        rows = []
        for variant in ("raw", "smooth"):
            pred = os.path.join(work, f"{name}_s{s}_{tag}_{variant}.csv")
            extra = ["--gt", gt] if not os.path.exists(gt) else []
            run([EXE, "replay", rec, "--variant", variant, "--detections", det, "--smooth-sigma",
                 str(SMOOTH_SIGMA), "--no-progress", "--out", pred, *extra])
            rows += ["--row", f"{variant}={pred}"]
        r = json.loads(run([EXE, "eval", "--gt", gt, "--json", *rows]))["runs"][0]
        f = r["frames_common"]
        m = {row["name"]: row["metrics"] for row in r["rows"]}
        tot += f * np.array([m["raw"]["pa_mpjpe"], m["raw"]["ba_mpjpe"], m["smooth"]["pa_mpjpe"]])
        n += f
    pa, ba, spa = tot / n
    return {"raw_pa_mm": pa, "ba_over_pa": ba / pa, "smooth_gain": 1.0 - spa / pa, "frames": n}


def plot(path, cnn, fit):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 3, figsize=(15, 8))
    x = np.arange(J)
    for a, key, title in ((ax[0, 0], "med_px_visible", "median 2D error, visible (px)"),
                          (ax[0, 1], "p90_px_visible", "p90 2D error, visible (px)")):
        a.bar(x - 0.2, cnn[key], 0.4, label="CNN")
        a.bar(x + 0.2, fit[key], 0.4, label="fitted model")
        a.set_xticks(x, fd.NAMES, rotation=60, fontsize=7)
        a.set_title(title)
        a.legend()
    a = ax[0, 2]
    a.bar(x - 0.2, np.array(cnn["swap_rate"]) * 100, 0.4, label="CNN")
    a.bar(x + 0.2, np.array(fit["swap_rate"]) * 100, 0.4, label="fitted model")
    a.set_xticks(x, fd.NAMES, rotation=60, fontsize=7)
    a.set_title("left/right swaps (% of frames)")
    a.legend()
    a = ax[1, 0]
    for key, ls in (("acf_uv", "-"), ("acf_depth", "--")):
        a.plot(LAGS, cnn[key], "C0" + ls, label=f"CNN {key[4:]}")
        a.plot(LAGS, fit[key], "C1" + ls, label=f"model {key[4:]}")
    a.set_xlabel("lag (frames)")
    a.set_title("error autocorrelation")
    a.legend()
    a = ax[1, 1]
    b = np.arange(len(cnn["peak_by_err"]))
    a.plot(b, cnn["peak_by_err"], "o-", label=f"CNN (Spearman {cnn['spearman_peak_err']:.2f})")
    a.plot(b, fit["peak_by_err"], "o-", label=f"model (Spearman {fit['spearman_peak_err']:.2f})")
    a.set_xticks(b, [f"{v:g}+" for v in cnn["peak_bins_px"]])
    a.set_xlabel("2D error (px)")
    a.set_title("mean peak by 2D error")
    a.legend()
    a = ax[1, 2]
    a.bar(x - 0.2, cnn["med_depth_visible"], 0.4, label="CNN")
    a.bar(x + 0.2, fit["med_depth_visible"], 0.4, label="fitted model")
    a.set_xticks(x, fd.NAMES, rotation=60, fontsize=7)
    a.set_title("median |relative depth error|, visible")
    a.legend()
    fig.suptitle("The fitted detector against the shipped CNN (tune clips, seeds 1-3): "
                 "models/train/fit_detector.py")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


BEGIN = "# BEGIN fitted detector (written by models/train/fit_detector.py; do not edit by hand)"
END = "# END fitted detector"


def write_manifest(text, frames, clips, seeds):
    q = lambda v: json.dumps(str(v))
    entry = "\n".join([
        BEGIN, "", "[[artifact]]", 'name = "detector_cnn_errors"', 'path = "detector/cnn_errors.json"',
        'kind = "detector"', f"sha256 = {q(hashlib.sha256(text.encode()).hexdigest())}",
        f"bytes = {len(text.encode())}",
        'shape = "error model of scripts/fitted_detector.py: per joint (15) x visibility (2) bias and sd of u, v px and relative depth; bad-spell and swap chains per joint; time and cross-joint correlation; peak model"',
        'source = "fitted by models/train/fit_detector.py (this repository) to the shipped f32 CNN (local/pose_f32.onnx)"',
        f"data = {q(f'{frames} frames of simulated sessions (seeds {seeds}) of the tune clips ' + ', '.join(clips) + ' of models/train/split.toml')}",
        f"seed = {seeds[0]}",
        f"how = {q('cargo build --release; python3 models/train/fit_detector.py --seeds ' + ' '.join(map(str, seeds)))}",
        'validation = "python3 scripts/report_table.py --detectors fitted model: raw PA, BA/PA and +Smooth gain against the CNN on the report clips"',
        "", END, ""])
    path = os.path.join(ROOT, "models", "manifest.toml")
    m = replace_block(open(path).read(), BEGIN, END, entry)
    open(path, "w").write(m)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sessions", default=os.path.join(ROOT, "out", "report"))
    ap.add_argument("--work", default=os.path.join(ROOT, "out", "fit"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--ramps", type=float, nargs="+", default=RAMPS,
                    help="the bad spells' ramp times (s) to choose from by the method's numbers")
    ap.add_argument("--smooth-scales", type=float, nargs="+", default=SMOOTH_SCALES,
                    help="shares of the CNN's per-joint smoothing gain to calibrate towards")
    ap.add_argument("--png", default=PNG)
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    clips = clips_of("tune")
    recs, frames = collect(a.sessions, a.work, clips, a.seeds)
    n_frames = sum(len(r[2]) for r in recs)
    print(f"fitting on {len(recs)} sessions, {n_frames} frames", file=sys.stderr, flush=True)
    base = fit(recs)
    sc = stats(recs)
    cnn = method_numbers(a.sessions, a.work, recs, "cnn")
    keys = ("raw_pa_mm", "ba_over_pa", "smooth_gain")
    sweep, best = [], None
    global SMOOTH_TARGET_SCALE
    for ramp, scale in [(r, k) for r in a.ramps for k in a.smooth_scales]:
        SMOOTH_TARGET_SCALE = scale
        q = json.loads(json.dumps(base))
        q["bad"]["ramp_s"] = ramp
        q = calibrate(recs, q, sc)
        q["calibration"]["smooth_target_scale"] = scale
        generated(a.work, recs, frames, q, tag="fit")
        m = method_numbers(a.sessions, a.work, recs, "fit")
        miss = {k: m[k] / cnn[k] - 1.0 for k in keys}
        worst = max(abs(v) for v in miss.values())
        print(f"ramp {ramp:g} s, smoothing target x{scale:g}: " + ", ".join(f"{k} {m[k]:.3f} ({100 * miss[k]:+.1f} %)" for k in keys),
              file=sys.stderr, flush=True)
        sweep.append({"ramp_s": ramp, "smooth_target_scale": scale, **{k: m[k] for k in keys}, "worst_miss": worst})
        if best is None or worst < best[0]:
            best = (worst, q, m)
    _, params, mf = best
    params["ramp_sweep"] = {"cnn": {k: cnn[k] for k in keys}, "runs": sweep,
                            "rule": "the run whose largest relative miss of the three is smallest"}
    params["fitted_on"] = {"clips": clips, "seeds": a.seeds, "frames": n_frames,
                           "model": "local/pose_f32.onnx"}
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    text = json.dumps(params, indent=1) + "\n"
    open(OUT, "w").write(text)
    write_manifest(text, n_frames, clips, a.seeds)
    sim = generated(a.work, recs, frames, params)
    sf = stats(sim)
    plot(a.png, sc, sf)
    print("statistic (tune clips) | CNN | fitted model")
    for k in ("spearman_peak_err", "mean_peak", "corr_same_uv", "corr_diff_uv", "corr_same_depth",
              "corr_diff_depth"):
        print(f"{k} | {sc[k]:.3f} | {sf[k]:.3f}")
    for k in ("med_px_visible", "p90_px_visible", "med_px_hidden", "swap_rate", "shrink_beta_u",
              "smooth_gain_uv", "smooth_gain_depth"):
        print(f"{k} (mean over joints) | {np.nanmean(sc[k]):.3f} | {np.nanmean(sf[k]):.3f}")
    print(f"acf_uv lag 1/4/8 | {sc['acf_uv'][0]:.2f}/{sc['acf_uv'][3]:.2f}/{sc['acf_uv'][7]:.2f} | "
          f"{sf['acf_uv'][0]:.2f}/{sf['acf_uv'][3]:.2f}/{sf['acf_uv'][7]:.2f}")
    for k in keys:
        print(f"method {k} | {cnn[k]:.3f} | {mf[k]:.3f} | {100 * (mf[k] / cnn[k] - 1):+.1f} %")


if __name__ == "__main__":
    main()

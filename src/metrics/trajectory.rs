//! Camera-trajectory error: how far an estimated camera path is from the true one, and how
//! wrong its scale is. Core (no heap, no std), f64.
//!
//! A trajectory is a slice of [`StampedPose`]s (`T_world_cam` at time `t_s`, seconds, strictly
//! increasing), as in the TUM format (`t x y z qx qy qz qw`; reader in `crate::device::tum`).
//!
//! ## Association
//! The estimate and the truth are matched by timestamp ([`associate`]): each estimated pose,
//! in time order, is paired with the nearest not-yet-used ground-truth pose, when the two times
//! differ by at most `tol_s`; pairs are one-to-one and in increasing order on both sides.
//! Estimated poses without a partner are skipped (and counted by the caller if it wants).
//!
//! ## Alignment ([`Alignment`])
//! The world frame of a fused trajectory is gravity-aligned but its origin and its heading
//! (yaw about world z) are arbitrary: the fusion cannot know where the wearer started or which
//! way north is. Its *scale* and its *roll and pitch*, on the other hand, are observable (IMU),
//! so an honest error must not align them away. Hence the default, [`Alignment::YawTranslation`]:
//! the 4-DoF rigid transform `p -> R_z(yaw) p + t` minimising `sum |g_k - R_z p_k - t|^2`, in
//! closed form: with centred points `p'`, `g'`, the yaw is
//! `atan2(sum (p'_x g'_y - p'_y g'_x), sum (p'_x g'_x + p'_y g'_y))` and
//! `t = mean(g) - R_z mean(p)` (z is untouched by `R_z`, so only the horizontal parts decide the
//! yaw). [`Alignment::YawTranslationScale`] adds one uniform scale, `s = sum g'.(R_z p') /
//! sum |p'|^2` (the least-squares scale for that yaw; the optimal yaw does not depend on `s > 0`).
//! [`Alignment::Similarity`] is the full 7-DoF Umeyama fit (for a raw monocular VO, whose map is
//! neither gravity-aligned nor metric).
//!
//! ## Measures
//! - [`ate`] (absolute trajectory error): after the alignment, the per-pose position error
//!   `|g_k - T(p_k)|`; its RMS, mean, max and last value, and the ground-truth path length over
//!   the matched poses (sum of `|g_{k+1} - g_k|`), so the RMS can be read as a percentage of the
//!   distance travelled ([`Ate::rms_pct_of_path`]).
//! - **Scale** ([`Ate::trajectory_scale`]): the estimate's length per true metre,
//!   `1 / s` of the [`Alignment::YawTranslationScale`] fit, so a copy of the truth enlarged by
//!   3 % has scale 1.03 and scale error +3 %. `TrajOptions::skip_s` leaves out the first
//!   seconds (from the first ground-truth pose), so "scale after 10 s" is a fit over
//!   `t >= t_gt0 + 10`.
//! - [`rpe`] (relative pose error over a fixed time `delta_s`): for each matched pose `k` and
//!   the first later matched pose `k'` at least `delta_s` later (ground-truth time), the relative
//!   motions `E = P_k^-1 P_k'` and `G = G_k^-1 G_k'`, error `G^-1 E`: its translation (metres;
//!   RMS and mean) and its rotation angle (mean). Needs no alignment; it sees drift and scale
//!   but not the arbitrary origin or heading.
//!
//! Degenerate input is an error, never a NaN: an empty or non-finite trajectory, times that do
//! not strictly increase, fewer than 2 matched poses, an estimate that does not move
//! horizontally (the yaw is undefined) or does not move at all (no scale).

use glam::{DMat3, DQuat, DVec3};

use super::Side;
use crate::geometry::{Align, AlignError, Similarity, umeyama_pairs};

/// One camera pose at a time: `T_world_cam`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StampedPose {
    /// Time, seconds.
    pub t_s: f64,
    /// Camera centre in the world, metres.
    pub p_world_cam: DVec3,
    /// Camera orientation (maps camera-frame vectors into the world), unit quaternion.
    pub q_world_cam: DQuat,
}

/// Why a trajectory measure could not be computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrajError {
    /// A trajectory has no poses.
    Empty {
        /// Which one.
        side: Side,
    },
    /// A time, position or orientation is NaN or infinite, or the quaternion has zero norm.
    NonFinite {
        /// Which trajectory.
        side: Side,
        /// Index of the pose.
        index: usize,
    },
    /// `t_s[index] <= t_s[index - 1]`.
    NotIncreasing {
        /// Which trajectory.
        side: Side,
        /// Index of the pose.
        index: usize,
    },
    /// Fewer than two poses were matched within the time tolerance (or after `skip_s`).
    TooFewPairs {
        /// Pairs found.
        pairs: usize,
    },
    /// The matched estimated poses do not spread (horizontally for a yaw alignment): the
    /// alignment is undefined.
    Degenerate,
    /// The tolerance or the time step is negative or not finite (or zero for `delta_s`).
    BadParameter,
}

impl core::fmt::Display for TrajError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            TrajError::Empty { side } => write!(f, "the {} trajectory is empty", side.as_str()),
            TrajError::NonFinite { side, index } => write!(
                f,
                "{} trajectory pose {index}: not finite (or a zero quaternion)",
                side.as_str()
            ),
            TrajError::NotIncreasing { side, index } => write!(
                f,
                "{} trajectory pose {index}: time does not increase",
                side.as_str()
            ),
            TrajError::TooFewPairs { pairs } => write!(
                f,
                "only {pairs} pose(s) matched by timestamp; at least 2 are needed"
            ),
            TrajError::Degenerate => write!(
                f,
                "the estimated trajectory does not move enough to be aligned (no yaw/scale)"
            ),
            TrajError::BadParameter => {
                write!(f, "time tolerance / step must be finite and non-negative")
            }
        }
    }
}

/// Checks one trajectory: not empty, finite, times strictly increasing.
pub fn check(traj: &[StampedPose], side: Side) -> Result<(), TrajError> {
    if traj.is_empty() {
        return Err(TrajError::Empty { side });
    }
    for (index, s) in traj.iter().enumerate() {
        let q = s.q_world_cam;
        if !s.t_s.is_finite() || !s.p_world_cam.is_finite() || !q.is_finite() || q.length() == 0.0 {
            return Err(TrajError::NonFinite { side, index });
        }
        if index > 0 && s.t_s <= traj[index - 1].t_s {
            return Err(TrajError::NotIncreasing { side, index });
        }
    }
    Ok(())
}

/// The timestamp association of [`associate`]: yields `(est_index, gt_index)`.
#[derive(Clone, Debug)]
pub struct Associate<'a> {
    est: &'a [StampedPose],
    gt: &'a [StampedPose],
    i: usize,
    j: usize,
    tol_s: f64,
}

impl Iterator for Associate<'_> {
    type Item = (usize, usize);

    fn next(&mut self) -> Option<(usize, usize)> {
        while self.i < self.est.len() && self.j < self.gt.len() {
            let t = self.est[self.i].t_s;
            // j: the last unused ground-truth pose at or before t (or the first unused one).
            while self.j + 1 < self.gt.len() && self.gt[self.j + 1].t_s <= t {
                self.j += 1;
            }
            let mut k = self.j;
            if k + 1 < self.gt.len() && (self.gt[k + 1].t_s - t).abs() < (self.gt[k].t_s - t).abs()
            {
                k += 1;
            }
            self.i += 1;
            if (self.gt[k].t_s - t).abs() <= self.tol_s {
                self.j = k + 1;
                return Some((self.i - 1, k));
            }
        }
        None
    }
}

/// Matches `est` to `gt` by timestamp within `tol_s` (see the module doc). Both must already be
/// [`check`]ed (sorted); the iterator allocates nothing and can be cloned to walk it again.
pub fn associate<'a>(est: &'a [StampedPose], gt: &'a [StampedPose], tol_s: f64) -> Associate<'a> {
    Associate {
        est,
        gt,
        i: 0,
        j: 0,
        tol_s,
    }
}

/// What an alignment may remove before the position error is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alignment {
    /// Heading (yaw about world z) and translation: the fused trajectory's gauge freedom.
    YawTranslation,
    /// Yaw, translation and one uniform scale (the scale estimate of a gravity-aligned path).
    YawTranslationScale,
    /// Rotation, translation and scale (Umeyama): for a VO map that is neither gravity-aligned
    /// nor metric.
    Similarity,
}

/// Options of [`ate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajOptions {
    /// Largest time difference of a matched pair, seconds.
    pub tol_s: f64,
    /// What to align away.
    pub alignment: Alignment,
    /// Leave out pairs whose ground-truth time is less than this many seconds after the first
    /// ground-truth pose.
    pub skip_s: f64,
}

impl Default for TrajOptions {
    /// 5 ms tolerance, yaw + translation, nothing skipped.
    fn default() -> Self {
        TrajOptions {
            tol_s: 0.005,
            alignment: Alignment::YawTranslation,
            skip_s: 0.0,
        }
    }
}

/// The 4-DoF (or, `with_scale`, 5-DoF) alignment `p -> s R_z(yaw) p + t` of the `(est, gt)`
/// position pairs (closed form, see the module doc). Returns the transform and the yaw.
pub fn fit_yaw<I>(pairs: I, with_scale: bool) -> Result<(Similarity, f64), TrajError>
where
    I: Iterator<Item = (DVec3, DVec3)> + Clone,
{
    let (mut n, mut sum_p, mut sum_g) = (0usize, DVec3::ZERO, DVec3::ZERO);
    for (p, g) in pairs.clone() {
        n += 1;
        sum_p += p;
        sum_g += g;
    }
    if n < 2 {
        return Err(TrajError::TooFewPairs { pairs: n });
    }
    let (mu_p, mu_g) = (sum_p / n as f64, sum_g / n as f64);
    let (mut a, mut b, mut var_xy, mut var_z, mut gz_pz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (p, g) in pairs {
        let (p, g) = (p - mu_p, g - mu_g);
        a += p.x * g.x + p.y * g.y;
        b += p.x * g.y - p.y * g.x;
        var_xy += p.x * p.x + p.y * p.y;
        var_z += p.z * p.z;
        gz_pz += p.z * g.z;
    }
    let scale_ref = mu_p.length_squared().max(1.0) * n as f64;
    if var_xy <= 1e-24 * scale_ref {
        return Err(TrajError::Degenerate);
    }
    let yaw = libm::atan2(b, a);
    let rotation = DMat3::from_rotation_z(yaw);
    let scale = if with_scale {
        // sum g'.(R p') = cos(yaw) a + sin(yaw) b + sum g'_z p'_z = hypot(a, b) + gz_pz.
        let s = (libm::hypot(a, b) + gz_pz) / (var_xy + var_z);
        if !(s > 0.0 && s.is_finite()) {
            return Err(TrajError::Degenerate);
        }
        s
    } else {
        1.0
    };
    let translation = mu_g - scale * (rotation * mu_p);
    Ok((
        Similarity {
            scale,
            rotation,
            translation,
        },
        yaw,
    ))
}

/// Absolute trajectory error (see the module doc); positions in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ate {
    /// Matched pose pairs that took part.
    pub pairs: usize,
    /// The alignment applied to the estimate (`T(p) = s R p + t`).
    pub alignment: Similarity,
    /// Which alignment it is.
    pub kind: Alignment,
    /// RMS position error after alignment, m.
    pub rms_m: f64,
    /// Mean position error, m.
    pub mean_m: f64,
    /// Largest position error, m.
    pub max_m: f64,
    /// Error of the last matched pose, m.
    pub final_m: f64,
    /// Ground-truth path length over the matched poses, m.
    pub path_length_m: f64,
    /// Ground-truth time from the first to the last matched pose, s.
    pub duration_s: f64,
}

impl Ate {
    /// RMS error as a percentage of the distance travelled (`None` if the truth did not move).
    pub fn rms_pct_of_path(&self) -> Option<f64> {
        (self.path_length_m > 0.0).then(|| 100.0 * self.rms_m / self.path_length_m)
    }

    /// The estimate's length per true metre (`1 / s` of the alignment; 1 when it has no scale).
    pub fn trajectory_scale(&self) -> f64 {
        1.0 / self.alignment.scale
    }
}

/// The pairs of `associate` that start `skip_s` after the first ground-truth pose, as positions.
fn position_pairs<'a>(
    est: &'a [StampedPose],
    gt: &'a [StampedPose],
    opt: &TrajOptions,
) -> impl Iterator<Item = (usize, usize)> + Clone + 'a {
    let t0 = gt[0].t_s + opt.skip_s;
    associate(est, gt, opt.tol_s).filter(move |&(_, j)| gt[j].t_s >= t0)
}

fn check_both(est: &[StampedPose], gt: &[StampedPose], tol_s: f64) -> Result<(), TrajError> {
    check(est, Side::Pred)?;
    check(gt, Side::Gt)?;
    if !(tol_s.is_finite() && tol_s >= 0.0) {
        return Err(TrajError::BadParameter);
    }
    Ok(())
}

/// The alignment `opt.alignment` of `est` onto `gt` over the matched pairs.
pub fn align(
    est: &[StampedPose],
    gt: &[StampedPose],
    opt: &TrajOptions,
) -> Result<Similarity, TrajError> {
    check_both(est, gt, opt.tol_s)?;
    if !(opt.skip_s.is_finite() && opt.skip_s >= 0.0) {
        return Err(TrajError::BadParameter);
    }
    let pairs = position_pairs(est, gt, opt).map(|(i, j)| (est[i].p_world_cam, gt[j].p_world_cam));
    match opt.alignment {
        Alignment::YawTranslation => Ok(fit_yaw(pairs, false)?.0),
        Alignment::YawTranslationScale => Ok(fit_yaw(pairs, true)?.0),
        Alignment::Similarity => {
            let n = pairs.clone().count();
            if n < 3 {
                return Err(TrajError::TooFewPairs { pairs: n });
            }
            umeyama_pairs(pairs, Align::Similarity).map_err(|e| match e {
                AlignError::BadCount => TrajError::TooFewPairs { pairs: n },
                AlignError::NonFinite | AlignError::Degenerate => TrajError::Degenerate,
            })
        }
    }
}

/// Absolute trajectory error of `est` against `gt` (see the module doc).
pub fn ate(est: &[StampedPose], gt: &[StampedPose], opt: &TrajOptions) -> Result<Ate, TrajError> {
    let t = align(est, gt, opt)?;
    let (mut n, mut sum, mut sum2, mut max, mut last, mut path) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut t_first, mut t_last) = (0.0, 0.0);
    let mut prev: Option<DVec3> = None;
    for (i, j) in position_pairs(est, gt, opt) {
        let g = gt[j].p_world_cam;
        let e = (t.apply(est[i].p_world_cam) - g).length();
        if n == 0 {
            t_first = gt[j].t_s;
        }
        t_last = gt[j].t_s;
        n += 1;
        sum += e;
        sum2 += e * e;
        max = f64::max(max, e);
        last = e;
        if let Some(p) = prev {
            path += (g - p).length();
        }
        prev = Some(g);
    }
    Ok(Ate {
        pairs: n,
        alignment: t,
        kind: opt.alignment,
        rms_m: libm::sqrt(sum2 / n as f64),
        mean_m: sum / n as f64,
        max_m: max,
        final_m: last,
        path_length_m: path,
        duration_s: t_last - t_first,
    })
}

/// Relative pose error over a fixed time (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rpe {
    /// Relative-motion pairs evaluated.
    pub pairs: usize,
    /// The time step, s.
    pub delta_s: f64,
    /// RMS translation error of the relative motion, m.
    pub trans_rms_m: f64,
    /// Mean translation error, m.
    pub trans_mean_m: f64,
    /// Mean rotation error, rad.
    pub rot_mean_rad: f64,
    /// Mean ground-truth distance travelled over `delta_s`, m (to read the error against).
    pub gt_step_mean_m: f64,
}

/// Relative pose error of `est` over steps of `delta_s` seconds of ground-truth time, pairs
/// matched within `tol_s`. Errors with [`TrajError::TooFewPairs`] when no pair of matched poses
/// is `delta_s` apart.
pub fn rpe(
    est: &[StampedPose],
    gt: &[StampedPose],
    tol_s: f64,
    delta_s: f64,
) -> Result<Rpe, TrajError> {
    check_both(est, gt, tol_s)?;
    if !(delta_s.is_finite() && delta_s > 0.0) {
        return Err(TrajError::BadParameter);
    }
    let mut ahead = associate(est, gt, tol_s).peekable();
    let (mut n, mut sum, mut sum2, mut rot, mut step) = (0usize, 0.0, 0.0, 0.0, 0.0);
    for (i, j) in associate(est, gt, tol_s) {
        let target = gt[j].t_s + delta_s;
        while ahead.peek().is_some_and(|&(_, j2)| gt[j2].t_s < target) {
            ahead.next();
        }
        let Some(&(i2, j2)) = ahead.peek() else {
            break;
        };
        let (e0, e1, g0, g1) = (&est[i], &est[i2], &gt[j], &gt[j2]);
        let (qe0, qe1) = (e0.q_world_cam.normalize(), e1.q_world_cam.normalize());
        let (qg0, qg1) = (g0.q_world_cam.normalize(), g1.q_world_cam.normalize());
        // Relative motions in the first pose's frame.
        let (qe, te) = (
            qe0.inverse() * qe1,
            qe0.inverse() * (e1.p_world_cam - e0.p_world_cam),
        );
        let (qg, tg) = (
            qg0.inverse() * qg1,
            qg0.inverse() * (g1.p_world_cam - g0.p_world_cam),
        );
        // G^-1 E.
        let dt = qg.inverse() * (te - tg);
        let dq = qg.inverse() * qe;
        let e = dt.length();
        n += 1;
        sum += e;
        sum2 += e * e;
        rot += 2.0 * libm::atan2(dq.xyz().length(), dq.w.abs());
        step += tg.length();
    }
    if n == 0 {
        return Err(TrajError::TooFewPairs { pairs: 0 });
    }
    let k = n as f64;
    Ok(Rpe {
        pairs: n,
        delta_s,
        trans_rms_m: libm::sqrt(sum2 / k),
        trans_mean_m: sum / k,
        rot_mean_rad: rot / k,
        gt_step_mean_m: step / k,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A walk: a lazy figure of eight with a slow bob, 10 Hz, 20 s, heading along the path.
    fn walk() -> [StampedPose; 200] {
        core::array::from_fn(|k| {
            let t = k as f64 * 0.1;
            let p = DVec3::new(
                3.0 * libm::sin(0.3 * t),
                2.0 * libm::sin(0.6 * t),
                1.6 + 0.03 * libm::sin(5.0 * t),
            );
            StampedPose {
                t_s: t,
                p_world_cam: p,
                q_world_cam: DQuat::from_rotation_z(0.3 * t) * DQuat::from_rotation_x(2.0),
            }
        })
    }

    fn moved(traj: &[StampedPose; 200], q: DQuat, s: f64, t: DVec3) -> [StampedPose; 200] {
        traj.map(|p| StampedPose {
            t_s: p.t_s,
            p_world_cam: s * (q * p.p_world_cam) + t,
            q_world_cam: q * p.q_world_cam,
        })
    }

    #[test]
    fn association_is_nearest_one_to_one_within_tolerance() {
        let gt = walk();
        // Estimate at 10 Hz, shifted by 3 ms, with every other pose 40 ms off (unmatched at 5 ms).
        let est: [StampedPose; 200] = core::array::from_fn(|k| {
            let mut p = gt[k];
            p.t_s += if k % 2 == 0 { 0.003 } else { 0.04 };
            p
        });
        let pairs: heapless::Vec<(usize, usize), 200> = associate(&est, &gt, 0.005).collect();
        assert_eq!(pairs.len(), 100);
        assert!(pairs.iter().all(|&(i, j)| i == j && i % 2 == 0));
        // A wide tolerance still pairs each ground-truth pose at most once.
        let wide: heapless::Vec<(usize, usize), 200> = associate(&est, &gt, 1.0).collect();
        assert!(wide.windows(2).all(|w| w[1].1 > w[0].1 && w[1].0 > w[0].0));
        assert_eq!(wide.len(), 200);
    }

    #[test]
    fn yaw_translation_alignment_removes_exactly_yaw_and_translation() {
        let gt = walk();
        let opt = TrajOptions::default();
        for yaw in [0.0, 0.7, -2.5, 3.1] {
            let est = moved(
                &gt,
                DQuat::from_rotation_z(yaw),
                1.0,
                DVec3::new(5.0, -3.0, 0.4),
            );
            let a = ate(&est, &gt, &opt).unwrap();
            assert!(a.rms_m < 1e-9, "yaw {yaw}: {}", a.rms_m);
            assert_eq!(a.pairs, 200);
            // The fitted rotation undoes the yaw.
            let r = a.alignment.rotation * DMat3::from_rotation_z(yaw);
            assert!(r.abs_diff_eq(DMat3::IDENTITY, 1e-9));
        }
        // A roll is not aligned away: it stays as error.
        let tilt = DQuat::from_rotation_x(0.05);
        let est = moved(&gt, tilt, 1.0, DVec3::ZERO);
        let a = ate(&est, &gt, &opt).unwrap();
        assert!(a.rms_m > 0.02, "{}", a.rms_m);
        // ...but a similarity alignment removes it.
        let sim = TrajOptions {
            alignment: Alignment::Similarity,
            ..opt
        };
        assert!(ate(&est, &gt, &sim).unwrap().rms_m < 1e-9);
    }

    #[test]
    fn a_scaled_copy_has_its_scale_error_and_the_predicted_rms() {
        let gt = walk();
        let est = moved(
            &gt,
            DQuat::from_rotation_z(1.0),
            1.03,
            DVec3::new(1.0, 2.0, 0.0),
        );
        // Yaw + translation only: the residual is 3 % of each centred ground-truth point.
        let a = ate(&est, &gt, &TrajOptions::default()).unwrap();
        let mu = gt.iter().map(|p| p.p_world_cam).sum::<DVec3>() / 200.0;
        let want = 0.03
            * libm::sqrt(
                gt.iter()
                    .map(|p| (p.p_world_cam - mu).length_squared())
                    .sum::<f64>()
                    / 200.0,
            );
        assert!(
            (a.rms_m - want).abs() < 1e-9 * want.max(1.0),
            "{} {want}",
            a.rms_m
        );
        assert!((a.trajectory_scale() - 1.0).abs() < 1e-12);
        let s = ate(
            &est,
            &gt,
            &TrajOptions {
                alignment: Alignment::YawTranslationScale,
                ..TrajOptions::default()
            },
        )
        .unwrap();
        assert!(
            (s.trajectory_scale() - 1.03).abs() < 1e-9,
            "{}",
            s.trajectory_scale()
        );
        assert!(s.rms_m < 1e-9);
        // Path length of the truth: the sum of its steps.
        let path: f64 = gt
            .windows(2)
            .map(|w| (w[1].p_world_cam - w[0].p_world_cam).length())
            .sum();
        assert!((a.path_length_m - path).abs() < 1e-9);
        assert!((a.rms_pct_of_path().unwrap() - 100.0 * want / path).abs() < 1e-6);
    }

    #[test]
    fn skip_leaves_out_the_start() {
        let gt = walk();
        // The first 5 s are scaled 1.2, the rest is exact.
        let mut est = gt;
        for p in est.iter_mut().take(50) {
            p.p_world_cam *= 1.2;
        }
        let opt = TrajOptions {
            alignment: Alignment::YawTranslationScale,
            skip_s: 5.0,
            ..TrajOptions::default()
        };
        let a = ate(&est, &gt, &opt).unwrap();
        assert_eq!(a.pairs, 150);
        assert!((a.trajectory_scale() - 1.0).abs() < 1e-9);
        assert!((a.duration_s - 14.9).abs() < 1e-9);
        let whole = ate(&est, &gt, &TrajOptions { skip_s: 0.0, ..opt }).unwrap();
        assert!(whole.rms_m > 0.01);
    }

    #[test]
    fn relative_error_sees_drift_but_not_the_gauge() {
        let gt = walk();
        let est = moved(
            &gt,
            DQuat::from_rotation_z(2.0),
            1.0,
            DVec3::new(9.0, 1.0, -1.0),
        );
        let r = rpe(&est, &gt, 0.005, 1.0).unwrap();
        assert!(r.trans_rms_m < 1e-9 && r.rot_mean_rad < 1e-9, "{r:?}");
        assert_eq!(r.pairs, 190);
        // A 10 % scale error: each 1 s step is 10 % too long.
        let big = moved(&gt, DQuat::IDENTITY, 1.1, DVec3::ZERO);
        let r = rpe(&big, &gt, 0.005, 1.0).unwrap();
        assert!(
            (r.trans_mean_m - 0.1 * r.gt_step_mean_m).abs() < 1e-9,
            "{r:?}"
        );
        // A camera heading that turns 0.01 rad per pose more than the truth's shows as rotation
        // error (steps of 0.95 s are always 10 poses; 1.0 s is 10 or 11 by rounding).
        let mut turned = gt;
        for (k, p) in turned.iter_mut().enumerate() {
            p.q_world_cam = DQuat::from_rotation_z(0.01 * k as f64) * p.q_world_cam;
        }
        let r = rpe(&turned, &gt, 0.005, 0.95).unwrap();
        assert!((r.rot_mean_rad - 0.1).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn degenerate_input_is_an_error() {
        let gt = walk();
        let opt = TrajOptions::default();
        assert_eq!(
            ate(&[], &gt, &opt),
            Err(TrajError::Empty { side: Side::Pred })
        );
        let mut bad = gt;
        bad[7].t_s = bad[6].t_s;
        assert_eq!(
            ate(&gt, &bad, &opt),
            Err(TrajError::NotIncreasing {
                side: Side::Gt,
                index: 7
            })
        );
        bad = gt;
        bad[3].p_world_cam.y = f64::NAN;
        assert_eq!(
            ate(&bad, &gt, &opt),
            Err(TrajError::NonFinite {
                side: Side::Pred,
                index: 3
            })
        );
        bad = gt;
        bad[3].q_world_cam = DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0);
        assert!(matches!(
            rpe(&bad, &gt, 0.005, 1.0),
            Err(TrajError::NonFinite { index: 3, .. })
        ));
        // No time overlap: nothing matched.
        let late = gt.map(|mut p| {
            p.t_s += 100.0;
            p
        });
        assert_eq!(
            ate(&late, &gt, &opt),
            Err(TrajError::TooFewPairs { pairs: 0 })
        );
        // Standing still (only a vertical bob): no yaw.
        let still = gt.map(|mut p| {
            p.p_world_cam.x = 1.0;
            p.p_world_cam.y = 2.0;
            p
        });
        assert_eq!(ate(&still, &gt, &opt), Err(TrajError::Degenerate));
        assert_eq!(
            ate(
                &gt,
                &gt,
                &TrajOptions {
                    tol_s: f64::NAN,
                    ..opt
                }
            ),
            Err(TrajError::BadParameter)
        );
        assert_eq!(rpe(&gt, &gt, 0.005, 0.0), Err(TrajError::BadParameter));
        assert_eq!(
            rpe(&gt, &gt, 0.005, 100.0),
            Err(TrajError::TooFewPairs { pairs: 0 })
        );
    }
}

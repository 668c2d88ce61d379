//! Temporal measures: jitter and foot skate, over sequences of consecutive frames taken at a
//! fixed period `dt_s`.
//!
//! Both return an [`Accum`] (sum and sample count) rather than a bare mean, so a caller that has
//! to split a recording into runs of consecutive evaluated frames (the CLI leaves out invalid
//! records) can merge the runs into one mean weighted by samples.
//!
//! - **Jitter**: the mean, over joints and over interior frames `i = 1..n-1`, of the magnitude of
//!   the second finite difference `|p[i+1] - 2 p[i] + p[i-1]| / dt^2` (m/s^2). Computed for the
//!   prediction and, separately, for the ground truth (its own motion is the floor to compare with).
//! - **Foot skate**: the usual notion (e.g. Shimada et al., PhysCap, 2020; Rempe et al., HuMoR,
//!   2021): a foot that is in contact with the ground should not slide horizontally. Contact is
//!   decided on the **ground truth**, per foot joint ([`skeleton::FEET`]: ankles and toes) and per
//!   pair of consecutive frames `(i, i+1)`: the joint's height above the floor (world z, floor at
//!   z = 0, z up) is at most its threshold in both frames, and its 3D speed
//!   `|g[i+1] - g[i]| / dt` is at most `max_speed_m_s`. For each contact sample the skate is the
//!   horizontal (xy) displacement of the *predicted* joint between the two frames, metres per
//!   frame; the result is its mean over contact samples. The same displacement of the ground
//!   truth itself is reported alongside (bounded by `max_speed_m_s * dt`).

use super::{MetricError, Pose, Side, check_finite, check_pair, v};
use crate::skeleton::{self, Joint};

/// A running sum of samples and their count; `mean()` is `None` when there are none.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Accum {
    /// Sum of the samples.
    pub sum: f64,
    /// Number of samples.
    pub count: u64,
}

impl Accum {
    /// Adds one sample.
    pub fn push(&mut self, x: f64) {
        self.sum += x;
        self.count += 1;
    }

    /// Merges another accumulator into this one.
    pub fn merge(&mut self, other: Accum) {
        self.sum += other.sum;
        self.count += other.count;
    }

    /// The mean of the samples, if any.
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }
}

fn check_dt(dt_s: f64) -> Result<(), MetricError> {
    if dt_s.is_finite() && dt_s > 0.0 {
        Ok(())
    } else {
        Err(MetricError::BadTimeStep)
    }
}

/// Jitter of a sequence of consecutive frames: mean joint acceleration magnitude, m/s^2
/// (samples: 15 per interior frame; none when there are fewer than 3 frames).
pub fn jitter(poses: &[Pose], dt_s: f64) -> Result<Accum, MetricError> {
    check_finite(poses, Side::Pred)?;
    check_dt(dt_s)?;
    let mut acc = Accum::default();
    let inv_dt2 = 1.0 / (dt_s * dt_s);
    for w in poses.windows(3) {
        for ((p0, p1), p2) in w[0].iter().zip(&w[1]).zip(&w[2]) {
            let a = v(*p2) - 2.0 * v(*p1) + v(*p0);
            acc.push(a.length() * inv_dt2);
        }
    }
    Ok(acc)
}

/// Thresholds of the ground-truth foot contact test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootContact {
    /// Highest ankle (world z, metres) still in contact. The Mo2Cap2 ankle sits about 0.08 m
    /// above the floor when standing.
    pub ankle_height_m: f64,
    /// Highest toe (ball of the foot) still in contact.
    pub toe_height_m: f64,
    /// Fastest ground-truth joint speed (m/s) still counted as planted.
    pub max_speed_m_s: f64,
}

impl Default for FootContact {
    /// Ankle 0.10 m, toe 0.05 m, speed 0.2 m/s.
    fn default() -> Self {
        FootContact {
            ankle_height_m: 0.10,
            toe_height_m: 0.05,
            max_speed_m_s: 0.2,
        }
    }
}

impl FootContact {
    fn height(&self, joint: usize) -> f64 {
        if joint == Joint::RAnkle as usize || joint == Joint::LAnkle as usize {
            self.ankle_height_m
        } else {
            self.toe_height_m
        }
    }
}

/// Result of [`foot_skate`]: horizontal displacement per frame (metres) of the prediction and of
/// the ground truth, over the same contact samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FootSkate {
    /// Predicted foot joints' horizontal displacement per contact sample.
    pub pred: Accum,
    /// Ground-truth foot joints' horizontal displacement per contact sample.
    pub gt: Accum,
}

impl FootSkate {
    /// Merges another run's result into this one.
    pub fn merge(&mut self, other: FootSkate) {
        self.pred.merge(other.pred);
        self.gt.merge(other.gt);
    }
}

/// Foot skate over a sequence of consecutive frames (world frame, z up, floor at z = 0).
pub fn foot_skate(
    pred: &[Pose],
    gt: &[Pose],
    dt_s: f64,
    contact: &FootContact,
) -> Result<FootSkate, MetricError> {
    check_pair(pred, gt)?;
    check_dt(dt_s)?;
    let mut out = FootSkate::default();
    for i in 1..gt.len() {
        for &f in &skeleton::FEET {
            let (g0, g1) = (v(gt[i - 1][f]), v(gt[i][f]));
            let h = contact.height(f);
            if g0.z > h || g1.z > h || (g1 - g0).length() > contact.max_speed_m_s * dt_s {
                continue;
            }
            let (p0, p1) = (v(pred[i - 1][f]), v(pred[i][f]));
            out.pred.push((p1 - p0).truncate().length());
            out.gt.push((g1 - g0).truncate().length());
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::MEAN3D_CAM;

    #[test]
    fn constant_acceleration_gives_its_magnitude() {
        // x = a t^2 / 2 with a = (3, 0, 4) m/s^2: every second difference is a dt^2, |a| = 5.
        let dt = 0.04;
        let poses: [Pose; 6] = core::array::from_fn(|i| {
            let t = i as f32 * dt as f32;
            MEAN3D_CAM.map(|p| [p[0] + 1.5 * t * t, p[1], p[2] + 2.0 * t * t])
        });
        let j = jitter(&poses, dt).unwrap();
        assert_eq!(j.count, 4 * 15);
        assert!((j.mean().unwrap() - 5.0).abs() < 1e-3, "{:?}", j.mean());
        // Uniform motion has no jitter; two frames give no samples.
        let still = jitter(&poses[..2], dt).unwrap();
        assert_eq!(still.mean(), None);
        assert_eq!(jitter(&poses, 0.0), Err(MetricError::BadTimeStep));
        assert_eq!(jitter(&poses, f64::NAN), Err(MetricError::BadTimeStep));
    }

    #[test]
    fn a_planted_foot_that_slides_in_the_prediction_skates() {
        let dt = 0.04;
        // Ground truth: standing, every foot joint on the floor and still.
        let mut stand = MEAN3D_CAM;
        for &f in &skeleton::FEET {
            stand[f][2] = 0.03;
        }
        let gt = [stand; 5];
        // Prediction: the whole body glides 1 cm per frame along x and 1 cm up (z is ignored).
        let pred: [Pose; 5] = core::array::from_fn(|i| {
            stand.map(|p| [p[0] + 0.01 * i as f32, p[1], p[2] + 0.01 * i as f32])
        });
        let s = foot_skate(&pred, &gt, dt, &FootContact::default()).unwrap();
        assert_eq!(s.pred.count, 4 * 4);
        assert!((s.pred.mean().unwrap() - 0.01).abs() < 1e-6);
        assert_eq!(s.gt.mean(), Some(0.0));
        // Lifted feet are not in contact: no samples.
        let mut air = gt;
        for p in air.iter_mut() {
            for &f in &skeleton::FEET {
                p[f][2] = 0.3;
            }
        }
        let s = foot_skate(&pred, &air, dt, &FootContact::default()).unwrap();
        assert_eq!(s.pred.count, 0);
        assert_eq!(s.pred.mean(), None);
    }
}

//! Confidence calibration: a model's raw per-joint peak height to the probability that the
//! joint is right. No heap, no allocation.
//!
//! The decoder's confidence is the heatmap peak's height ([`super::decode`]). It ranks joints
//! (higher peaks are better on average) but is not a probability: for the shipped CNN a wrist
//! at peak 0.4 was as often right as one at 0.6, and 0.9 did not mean 90 %. A
//! [`ConfidenceMap`] turns the peak of joint `j` into the fraction of joints with that peak
//! that lay within [`ConfidenceMap::RADIUS_M`] of the truth after the frame's Procrustes
//! alignment (the joint's share of PA-MPJPE: the body's shape, what the avatar's proportions
//! and a consumer's per-joint trust need, not the camera's placement), on tune clips nobody
//! reports on. The table holds that fraction at [`KNOTS`] evenly spaced peaks per joint
//! (isotonic regression, so it never decreases with the peak), linear in between.
//!
//! A joint whose raw peak is 0 (or not a number) is not detected and stays at 0; any positive
//! peak maps through the table. The map belongs to exactly one model file: the std edge applies
//! the shipped map only to the model whose SHA-256 it was fitted on (`device::tract`), and
//! `models/train/fit_confidence.py` refits it for a new model.

use super::J;

/// Peaks at which the table is given: `0, 1/(KNOTS−1), …, 1`.
pub const KNOTS: usize = 11;

/// Per-joint table from raw peak height to calibrated confidence (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConfidenceMap {
    table: [[f32; KNOTS]; J],
}

/// Why a table is not a calibration map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfidenceMapError {
    /// Joint `joint`'s value at knot `knot` is not finite or outside `[0, 1]`.
    OutOfRange {
        /// The joint.
        joint: usize,
        /// The knot.
        knot: usize,
    },
    /// Joint `joint`'s value at knot `knot` is below the one before it.
    Decreasing {
        /// The joint.
        joint: usize,
        /// The knot.
        knot: usize,
    },
}

impl core::fmt::Display for ConfidenceMapError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ConfidenceMapError::OutOfRange { joint, knot } => write!(
                f,
                "confidence map: joint {joint}, knot {knot} is not a number in [0, 1]"
            ),
            ConfidenceMapError::Decreasing { joint, knot } => write!(
                f,
                "confidence map: joint {joint} decreases at knot {knot} (a calibration never \
                 gives a higher peak less confidence)"
            ),
        }
    }
}

impl core::error::Error for ConfidenceMapError {}

impl ConfidenceMap {
    /// The error radius the shipped map's probabilities refer to (after Procrustes alignment).
    pub const RADIUS_M: f32 = 0.1;

    /// The identity (calibrated = raw), what an uncalibrated model reports.
    pub const IDENTITY: ConfidenceMap = {
        let mut row = [0.0f32; KNOTS];
        let mut k = 0;
        while k < KNOTS {
            row[k] = k as f32 / (KNOTS - 1) as f32;
            k += 1;
        }
        ConfidenceMap { table: [row; J] }
    };

    /// A map from its table (`table[j][k]`: joint `j`'s confidence at peak `k / (KNOTS − 1)`);
    /// every value in `[0, 1]` and non-decreasing along each row.
    pub fn new(table: [[f32; KNOTS]; J]) -> Result<ConfidenceMap, ConfidenceMapError> {
        for (joint, row) in table.iter().enumerate() {
            for (knot, v) in row.iter().enumerate() {
                if !(0.0..=1.0).contains(v) {
                    return Err(ConfidenceMapError::OutOfRange { joint, knot });
                }
                if knot > 0 && *v < row[knot - 1] {
                    return Err(ConfidenceMapError::Decreasing { joint, knot });
                }
            }
        }
        Ok(ConfidenceMap { table })
    }

    /// The table.
    pub fn table(&self) -> &[[f32; KNOTS]; J] {
        &self.table
    }

    /// Joint `j`'s calibrated confidence at raw peak `raw` (0 stays 0; above 1 reads as 1).
    pub fn apply(&self, j: usize, raw: f32) -> f32 {
        if raw.is_nan() || raw <= 0.0 {
            return 0.0;
        }
        let x = raw.min(1.0) * (KNOTS - 1) as f32;
        let k = (x as usize).min(KNOTS - 2);
        let w = x - k as f32;
        let row = &self.table[j];
        row[k] + (row[k + 1] - row[k]) * w
    }

    /// All joints of one frame, in place.
    pub fn apply_all(&self, confidence: &mut [f32; J]) {
        for (j, c) in confidence.iter_mut().enumerate() {
            *c = self.apply(j, *c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(lo: f32, hi: f32) -> [f32; KNOTS] {
        core::array::from_fn(|k| lo + (hi - lo) * k as f32 / (KNOTS - 1) as f32)
    }

    #[test]
    fn identity_is_the_identity_and_zero_stays_zero() {
        let m = ConfidenceMap::IDENTITY;
        for raw in [0.05f32, 0.1, 0.33, 0.5, 0.77, 1.0] {
            assert!((m.apply(3, raw) - raw).abs() < 1e-6, "{raw}");
        }
        assert_eq!(m.apply(0, 0.0), 0.0);
        assert_eq!(m.apply(0, -1.0), 0.0);
        assert_eq!(m.apply(0, f32::NAN), 0.0);
        assert_eq!(m.apply(0, 7.0), 1.0);
    }

    #[test]
    fn interpolates_per_joint_and_keeps_order() {
        let mut t = [ramp(0.0, 1.0); J];
        t[4] = ramp(0.3, 0.6);
        let m = ConfidenceMap::new(t).unwrap();
        // Joint 4 at raw 0.25: a quarter of the way from 0.3 to 0.6.
        assert!((m.apply(4, 0.25) - 0.375).abs() < 1e-6);
        // A detected joint with a tiny peak gets the table's first value, not 0.
        assert!((m.apply(4, 1e-3) - 0.3003).abs() < 1e-4);
        let mut prev = 0.0;
        for i in 1..=1000 {
            let c = m.apply(4, i as f32 / 1000.0);
            assert!(c >= prev, "not monotone at {i}");
            prev = c;
        }
        let mut frame = [0.5f32; J];
        frame[4] = 0.0;
        m.apply_all(&mut frame);
        assert_eq!(frame[4], 0.0);
        assert!((frame[0] - 0.5).abs() < 1e-6);
    }

    #[test]
    fn refuses_tables_that_are_not_calibrations() {
        let mut t = [ramp(0.0, 1.0); J];
        t[2][5] = 0.1;
        assert_eq!(
            ConfidenceMap::new(t),
            Err(ConfidenceMapError::Decreasing { joint: 2, knot: 5 })
        );
        let mut t = [ramp(0.0, 1.0); J];
        t[7][10] = 1.5;
        assert_eq!(
            ConfidenceMap::new(t),
            Err(ConfidenceMapError::OutOfRange { joint: 7, knot: 10 })
        );
        t[7][10] = f32::NAN;
        assert!(ConfidenceMap::new(t).is_err());
    }
}

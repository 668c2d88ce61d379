//! Settings by name: `NAME=VALUE` on a command line (`egopose replay --local-w pose=4`,
//! `egopose fuse --set gate_chi2=30`) and keys of a config file, for every tunable struct
//! alike. One table per struct lists each field's name and kind; setting a field checks the
//! name and the value and says what was wrong, naming both.

use crate::fusion::FusionConfig;
use crate::solve::Weights;
use std::fmt;

/// What kind of value a field takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A finite number at least 0.
    NonNegative,
    /// Any finite number.
    Number,
    /// A whole number `0..=u32::MAX`.
    Count,
    /// A whole number `1..=u32::MAX`.
    PositiveCount,
}

impl Kind {
    fn describe(self) -> &'static str {
        match self {
            Kind::NonNegative => "a number >= 0",
            Kind::Number => "a finite number",
            Kind::Count => "a whole number >= 0",
            Kind::PositiveCount => "a whole number >= 1",
        }
    }
}

/// A setting that could not be applied.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SettingError {
    /// No `=` in `NAME=VALUE`.
    NoEquals {
        /// The argument.
        arg: String,
    },
    /// The struct has no field of that name.
    UnknownName {
        /// What was being set (`solver weight`, `fusion setting`).
        what: &'static str,
        /// The name given.
        name: String,
        /// The names it has.
        known: &'static [&'static str],
    },
    /// The value does not parse or is out of range for the field.
    BadValue {
        /// The field.
        name: String,
        /// The value given.
        value: String,
        /// What the field takes.
        expected: &'static str,
    },
}

impl fmt::Display for SettingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SettingError::NoEquals { arg } => {
                write!(f, "{arg:?}: expected NAME=VALUE, e.g. pose=4")
            }
            SettingError::UnknownName { what, name, known } => {
                write!(f, "unknown {what} {name:?} (known: {})", known.join(", "))
            }
            SettingError::BadValue {
                name,
                value,
                expected,
            } => write!(f, "{name}={value}: the value must be {expected}"),
        }
    }
}

impl std::error::Error for SettingError {}

/// A value as a field of `kind` takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A real number.
    Real(f64),
    /// A whole number.
    Count(u32),
}

fn parse_value(name: &str, value: &str, kind: Kind) -> Result<Value, SettingError> {
    let bad = || SettingError::BadValue {
        name: name.to_string(),
        value: value.to_string(),
        expected: kind.describe(),
    };
    match kind {
        Kind::NonNegative | Kind::Number => {
            let v: f64 = value.trim().parse().map_err(|_| bad())?;
            let ok = v.is_finite() && (kind == Kind::Number || v >= 0.0);
            ok.then_some(Value::Real(v)).ok_or_else(bad)
        }
        Kind::Count | Kind::PositiveCount => {
            let v: u32 = value.trim().parse().map_err(|_| bad())?;
            (kind == Kind::Count || v >= 1)
                .then_some(Value::Count(v))
                .ok_or_else(bad)
        }
    }
}

/// A struct whose fields can be set by name.
pub trait Settings {
    /// What the fields are called in messages (`solver weight`).
    const WHAT: &'static str;
    /// Every field's name and kind.
    const FIELDS: &'static [(&'static str, Kind)];
    /// The names alone, in [`Settings::FIELDS`] order.
    const NAMES: &'static [&'static str];

    /// Writes a value already checked against the field's kind.
    fn put(&mut self, name: &str, v: Value);

    /// Sets field `name` from its text `value`.
    fn set(&mut self, name: &str, value: &str) -> Result<(), SettingError> {
        let Some((_, kind)) = Self::FIELDS.iter().find(|(n, _)| *n == name) else {
            return Err(SettingError::UnknownName {
                what: Self::WHAT,
                name: name.to_string(),
                known: Self::NAMES,
            });
        };
        let v = parse_value(name, value, *kind)?;
        self.put(name, v);
        Ok(())
    }

    /// Applies `NAME=VALUE`.
    fn assign(&mut self, arg: &str) -> Result<(), SettingError> {
        let (name, value) = arg.split_once('=').ok_or_else(|| SettingError::NoEquals {
            arg: arg.to_string(),
        })?;
        self.set(name.trim(), value)
    }
}

/// A field type a [`Value`] can be written into.
trait FromValue {
    fn from_value(v: Value) -> Self;
}

impl FromValue for f64 {
    fn from_value(v: Value) -> f64 {
        match v {
            Value::Real(x) => x,
            Value::Count(n) => n as f64,
        }
    }
}

impl FromValue for f32 {
    fn from_value(v: Value) -> f32 {
        f64::from_value(v) as f32
    }
}

impl FromValue for u32 {
    fn from_value(v: Value) -> u32 {
        match v {
            Value::Count(n) => n,
            Value::Real(x) => x as u32,
        }
    }
}

/// Declares a struct's tunable fields once: the table, the names and the writes come from one
/// list.
macro_rules! settings {
    ($ty:ty, $what:literal, { $($name:ident: $kind:ident),* $(,)? }) => {
        impl Settings for $ty {
            const WHAT: &'static str = $what;
            const FIELDS: &'static [(&'static str, Kind)] =
                &[$((stringify!($name), Kind::$kind)),*];
            const NAMES: &'static [&'static str] = &[$(stringify!($name)),*];

            fn put(&mut self, name: &str, v: Value) {
                match name {
                    $(stringify!($name) => self.$name = FromValue::from_value(v),)*
                    _ => unreachable!("checked against FIELDS"),
                }
            }
        }
    };
}

settings!(Weights, "solver weight", {
    heatmap: NonNegative,
    keypoint: NonNegative,
    pose: NonNegative,
    accel: NonNegative,
    bone: NonNegative,
    latent: NonNegative,
    pose_floor: NonNegative,
    pose_robust: NonNegative,
});

settings!(FusionConfig, "fusion setting", {
    imu_rate_hz: NonNegative,
    gravity_m_s2: NonNegative,
    gyro_noise_density: NonNegative,
    accel_noise_density: NonNegative,
    gyro_bias_walk: NonNegative,
    accel_bias_walk: NonNegative,
    gyro_bias_sigma0: NonNegative,
    accel_bias_sigma0: NonNegative,
    init_samples: PositiveCount,
    init_velocity_sigma_m_s: NonNegative,
    init_tilt_sigma_rad: NonNegative,
    init_yaw_sigma_rad: NonNegative,
    vo_position_sigma_m: NonNegative,
    vo_rotation_sigma_rad: NonNegative,
    vo_yaw_walk_rad_per_sqrt_s: NonNegative,
    vo_tilt_walk_rad_per_sqrt_s: NonNegative,
    vo_drift_m2_per_m: NonNegative,
    vo_position_walk_m_per_sqrt_s: NonNegative,
    scale_prior: NonNegative,
    scale_prior_rel_sigma: NonNegative,
    scale_walk_rel_per_sqrt_s: NonNegative,
    gate_chi2: NonNegative,
    reanchor_after_rejections: PositiveCount,
    max_vo_delay_s: NonNegative,
    imu_gap_periods: NonNegative,
    coast_after_s: NonNegative,
    lost_after_s: NonNegative,
    scale_converged_rel_sigma: NonNegative,
    align_min_poses: Count,
    align_rel_sigma: NonNegative,
    align_velocity_sigma_m_s: NonNegative,
    max_extrapolation_s: NonNegative,
    accel_full_scale_m_s2: NonNegative,
    gyro_full_scale_rad_s: NonNegative,
    saturation_fraction: NonNegative,
    imu_reset_gap_s: NonNegative,
    nis_alarm_mean: NonNegative,
    recover_poses: Count,
    jump_rot_tol_rad: NonNegative,
    jump_pos_tol_m: NonNegative,
});

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_and_fusion_settings_by_name() {
        let mut w = Weights::TUNED;
        w.assign("pose=4").unwrap();
        w.assign("latent = 0").unwrap();
        assert_eq!((w.pose, w.latent), (4.0, 0.0));
        assert_eq!(Weights::NAMES.len(), Weights::FIELDS.len());
        let e = w.assign("nope=1").unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown solver weight \"nope\" (known: heatmap, keypoint, pose, accel, bone, latent, pose_floor, pose_robust)"
        );
        assert_eq!(
            w.assign("bone=-1").unwrap_err().to_string(),
            "bone=-1: the value must be a number >= 0"
        );
        assert!(
            w.assign("bone")
                .unwrap_err()
                .to_string()
                .contains("NAME=VALUE")
        );

        let mut f = FusionConfig::default();
        f.assign("gate_chi2=30").unwrap();
        f.assign("align_min_poses=0").unwrap();
        f.assign("init_samples=40").unwrap();
        assert_eq!(
            (f.gate_chi2, f.align_min_poses, f.init_samples),
            (30.0, 0, 40)
        );
        assert_eq!(
            f.assign("init_samples=0").unwrap_err().to_string(),
            "init_samples=0: the value must be a whole number >= 1"
        );
        assert_eq!(
            f.assign("align_min_poses=2.5").unwrap_err().to_string(),
            "align_min_poses=2.5: the value must be a whole number >= 0"
        );
        assert!(
            f.assign("q_cam_imu=1").is_err(),
            "a vector is not a scalar setting"
        );
        assert_eq!(FusionConfig::NAMES.len(), FusionConfig::FIELDS.len());
    }
}

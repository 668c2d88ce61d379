//! What a recording's session metadata tells the device: the fusion's extrinsic and IMU rate,
//! and the pipeline's emission settings of the run that recorded it (`pipeline_hop`,
//! `pipeline_prepad`, written by the live loop's tee), which a replay takes as its defaults so
//! that it gives the live run's records.
//!
//! `egopose sim` (and the live loop's recording tee) store `t_cam_imu` as `qx qy qz qw px py pz`
//! (the IMU in the camera frame, metres; shortest round-trip decimals) and `imu_rate_hz`; a
//! replay configures its fusion from them, as the board configures it from its config file.
//! A key that is present but does not parse is an error naming it; an absent key keeps the
//! default (the simulator's extrinsic and 400 Hz).

use std::collections::BTreeMap;

use crate::fusion::FusionConfig;

/// Parses `qx qy qz qw px py pz` (a unit quaternion and a translation).
pub fn parse_t_cam_imu(text: &str) -> Result<([f64; 4], [f64; 3]), String> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|w| {
            w.parse::<f64>()
                .map_err(|_| format!("{w:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let [qx, qy, qz, qw, px, py, pz] = v.as_slice() else {
        return Err(format!(
            "expected 7 numbers (qx qy qz qw px py pz), got {}",
            v.len()
        ));
    };
    if !v.iter().all(|x| x.is_finite()) {
        return Err("a value is not finite".into());
    }
    let n = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
    if (n - 1.0).abs() >= 1e-6 {
        return Err(format!("the quaternion is not unit length (|q| = {n})"));
    }
    Ok(([*qx, *qy, *qz, *qw], [*px, *py, *pz]))
}

/// The fusion's configuration for a recording with this session metadata (module doc).
pub fn fusion_config(session: &BTreeMap<String, String>) -> Result<FusionConfig, String> {
    let mut cfg = FusionConfig::default();
    if let Some(text) = session.get("t_cam_imu") {
        let (q, p) =
            parse_t_cam_imu(text).map_err(|e| format!("metadata t_cam_imu {text:?}: {e}"))?;
        cfg.q_cam_imu = q;
        cfg.p_cam_imu = p;
    }
    if let Some(r) = session.get("imu_rate_hz") {
        cfg.imu_rate_hz = r
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite() && *x > 0.0)
            .ok_or_else(|| format!("metadata imu_rate_hz {r:?} is not a positive rate"))?;
    }
    Ok(cfg)
}

/// The pipeline's `hop` and `prepad` that the session metadata names, where it does; a value
/// that does not parse is an error naming the key.
pub fn pipeline_settings(
    session: &BTreeMap<String, String>,
) -> Result<(Option<usize>, Option<bool>), String> {
    let hop = session
        .get("pipeline_hop")
        .map(|h| {
            h.parse()
                .ok()
                .filter(|h| (1..=crate::pipeline::B).contains(h))
                .ok_or_else(|| format!("metadata pipeline_hop {h:?} is not a hop in 1..=10"))
        })
        .transpose()?;
    let prepad = session
        .get("pipeline_prepad")
        .map(|p| {
            p.parse()
                .map_err(|_| format!("metadata pipeline_prepad {p:?} is not true or false"))
        })
        .transpose()?;
    Ok((hop, prepad))
}

/// The session metadata key of the wearer's bone lengths (`[wearer] bone_lengths_m` of the run
/// that recorded it), metres separated by spaces.
pub const WEARER_BONES_KEY: &str = "wearer_bone_lengths";

/// Checks a wearer's bone lengths: one length in metres (0 to 2) per bone of
/// `skeleton::BONES`; the error says what is wrong, for the caller to prefix with where.
pub fn bone_lengths(values: &[f32]) -> Result<[f32; crate::skeleton::NUM_BONES], String> {
    let n = crate::skeleton::NUM_BONES;
    let l: [f32; crate::skeleton::NUM_BONES] = values.try_into().map_err(|_| {
        format!(
            "{} values, expected {n} (metres, skeleton::BONES order)",
            values.len()
        )
    })?;
    if let Some((b, x)) = l
        .iter()
        .enumerate()
        .find(|(_, x)| !(x.is_finite() && **x > 0.0 && **x < 2.0))
    {
        return Err(format!(
            "bone {b} is {x}, expected a length in metres (0 to 2)"
        ));
    }
    Ok(l)
}

/// The wearer's bone lengths that the session metadata names ([`WEARER_BONES_KEY`]), where it
/// does; a value that does not parse is an error naming the key.
pub fn wearer_bone_lengths(
    session: &BTreeMap<String, String>,
) -> Result<Option<[f32; crate::skeleton::NUM_BONES]>, String> {
    let Some(text) = session.get(WEARER_BONES_KEY) else {
        return Ok(None);
    };
    let bad = |e: String| format!("metadata {WEARER_BONES_KEY} {text:?}: {e}");
    let v: Vec<f32> = text
        .split_whitespace()
        .map(|w| w.parse().map_err(|_| bad(format!("{w:?} is not a number"))))
        .collect::<Result<_, _>>()?;
    bone_lengths(&v).map(Some).map_err(bad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrinsic_and_rate_come_from_the_metadata() {
        let mut m = BTreeMap::new();
        assert_eq!(fusion_config(&m), Ok(FusionConfig::default()));
        m.insert("t_cam_imu".into(), "0 0 0 1 0.03 0.01 0.005".into());
        m.insert("imu_rate_hz".into(), "1000".into());
        let c = fusion_config(&m).unwrap();
        assert_eq!(c.q_cam_imu, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(c.p_cam_imu, [0.03, 0.01, 0.005]);
        assert_eq!(c.imu_rate_hz, 1000.0);
        m.insert("t_cam_imu".into(), "0 0 0 2 0 0 0".into());
        assert!(fusion_config(&m).unwrap_err().contains("not unit length"));
        m.insert("t_cam_imu".into(), "0 0 0 1 0 0".into());
        assert!(
            fusion_config(&m)
                .unwrap_err()
                .contains("expected 7 numbers")
        );
        m.remove("t_cam_imu");
        m.insert("imu_rate_hz".into(), "fast".into());
        assert!(fusion_config(&m).unwrap_err().contains("imu_rate_hz"));
    }

    #[test]
    fn the_wearers_bone_lengths_are_read_and_checked() {
        let mut m = BTreeMap::new();
        assert_eq!(wearer_bone_lengths(&m), Ok(None));
        let l = crate::skeleton::MEAN3D_BONE_LENGTHS;
        let text = l.map(|x| x.to_string()).join(" ");
        m.insert(WEARER_BONES_KEY.into(), text);
        assert_eq!(wearer_bone_lengths(&m), Ok(Some(l)));
        m.insert(WEARER_BONES_KEY.into(), "0.1 0.2".into());
        assert!(
            wearer_bone_lengths(&m)
                .unwrap_err()
                .contains("2 values, expected 14")
        );
        m.insert(WEARER_BONES_KEY.into(), "0.1 x".into());
        assert!(
            wearer_bone_lengths(&m)
                .unwrap_err()
                .contains("\"x\" is not a number")
        );
        let mut v = l.to_vec();
        v[3] = 0.0;
        assert_eq!(
            bone_lengths(&v),
            Err("bone 3 is 0, expected a length in metres (0 to 2)".into())
        );
    }

    #[test]
    fn the_recording_runs_pipeline_settings_are_read_and_checked() {
        let mut m = BTreeMap::new();
        assert_eq!(pipeline_settings(&m), Ok((None, None)));
        m.insert("pipeline_hop".into(), "1".into());
        m.insert("pipeline_prepad".into(), "true".into());
        assert_eq!(pipeline_settings(&m), Ok((Some(1), Some(true))));
        m.insert("pipeline_hop".into(), "0".into());
        assert!(
            pipeline_settings(&m)
                .unwrap_err()
                .contains("pipeline_hop \"0\"")
        );
        m.insert("pipeline_hop".into(), "2".into());
        m.insert("pipeline_prepad".into(), "yes".into());
        assert!(
            pipeline_settings(&m)
                .unwrap_err()
                .contains("pipeline_prepad")
        );
    }
}

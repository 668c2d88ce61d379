//! DeepMimic humanoid3d clips (`deepmimic/`, `cmu_jump/`): JSON `{"Loop", "Frames"}` with 44
//! numbers per keyframe.
//!
//! Keyframe layout: `dt`, root position (3, metres), root rotation (4, **w first**), then chest,
//! neck, right hip (4 each), right knee (1 angle, rad), right ankle, right shoulder (4 each),
//! right elbow (1), left hip, left knee (1), left ankle, left shoulder (4, 4, ...), left elbow
//! (1). Quaternions are local joint rotations. Knees and elbows are revolute joints about their
//! local z axis (DeepMimic's convention; with the humanoid facing +x, a negative knee angle
//! swings the shin backwards). Wrists are fixed joints. `dt` is the length of each keyframe; frame
//! `i` starts at the sum of the earlier `dt`s (the last keyframe's `dt` may be 0).
//!
//! The skeleton (`characters/humanoid3d.txt`) is built in as [`HUMANOID3D`]; a test checks it
//! against the bundled file, and [`parse_skeleton`] reads another copy. Toes and head are not
//! joints: the rig table adds them as points fixed in the ankle and neck frames (see
//! `rig.rs`).

use super::MocapError;
use super::motion::{Motion, Skeleton};
use glam::{DQuat, DVec3};

/// Numbers per keyframe.
pub const VALUES_PER_FRAME: usize = 44;

/// The humanoid3d joints, their parents and offsets (metres, Y up, facing +X, right at +Z), as
/// in DeepMimic's `data/characters/humanoid3d.txt`.
pub const HUMANOID3D: [(&str, Option<usize>, [f64; 3]); 15] = [
    ("root", None, [0.0, 0.0, 0.0]),
    ("chest", Some(0), [0.0, 0.236151, 0.0]),
    ("neck", Some(1), [0.0, 0.223894, 0.0]),
    ("right_hip", Some(0), [0.0, 0.0, 0.084887]),
    ("right_knee", Some(3), [0.0, -0.421546, 0.0]),
    ("right_ankle", Some(4), [0.0, -0.40987, 0.0]),
    ("right_shoulder", Some(1), [-0.02405, 0.2435, 0.18311]),
    ("right_elbow", Some(6), [0.0, -0.274788, 0.0]),
    ("right_wrist", Some(7), [0.0, -0.258947, 0.0]),
    ("left_hip", Some(0), [0.0, 0.0, -0.084887]),
    ("left_knee", Some(9), [0.0, -0.421546, 0.0]),
    ("left_ankle", Some(10), [0.0, -0.40987, 0.0]),
    ("left_shoulder", Some(1), [-0.02405, 0.2435, -0.18311]),
    ("left_elbow", Some(12), [0.0, -0.274788, 0.0]),
    ("left_wrist", Some(13), [0.0, -0.258947, 0.0]),
];

/// How each joint's rotation is stored in a keyframe, in the order of the 44 numbers.
#[derive(Clone, Copy)]
enum Dof {
    Quat(usize),
    Revolute(usize),
}

/// Joints in the order of the keyframe vector after the root (wrists have no values).
const ORDER: [Dof; 12] = [
    Dof::Quat(1),      // chest
    Dof::Quat(2),      // neck
    Dof::Quat(3),      // right_hip
    Dof::Revolute(4),  // right_knee
    Dof::Quat(5),      // right_ankle
    Dof::Quat(6),      // right_shoulder
    Dof::Revolute(7),  // right_elbow
    Dof::Quat(9),      // left_hip
    Dof::Revolute(10), // left_knee
    Dof::Quat(11),     // left_ankle
    Dof::Quat(12),     // left_shoulder
    Dof::Revolute(13), // left_elbow
];

/// The built-in humanoid3d skeleton.
pub fn humanoid3d() -> Skeleton {
    Skeleton {
        names: HUMANOID3D.iter().map(|j| j.0.to_string()).collect(),
        parents: HUMANOID3D.iter().map(|j| j.1).collect(),
        offsets: HUMANOID3D.iter().map(|j| DVec3::from_array(j.2)).collect(),
    }
}

/// Reads a DeepMimic character file (`{"Skeleton": {"Joints": [...]}}`) into a skeleton.
pub fn parse_skeleton(text: &str, name: &str) -> Result<Skeleton, MocapError> {
    let v: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| MocapError::at(name, e.line(), format!("invalid JSON: {e}")))?;
    let joints = v["Skeleton"]["Joints"]
        .as_array()
        .ok_or_else(|| MocapError::new(name, "no Skeleton.Joints array"))?;
    let mut s = Skeleton {
        names: vec![],
        parents: vec![],
        offsets: vec![],
    };
    for (i, j) in joints.iter().enumerate() {
        let field = |k: &str| {
            j[k].as_f64()
                .ok_or_else(|| MocapError::new(name, format!("joint {i}: field {k} missing")))
        };
        let n = j["Name"]
            .as_str()
            .ok_or_else(|| MocapError::new(name, format!("joint {i}: no Name")))?;
        let p = field("Parent")? as i64;
        s.names.push(n.to_string());
        s.parents.push(if p < 0 { None } else { Some(p as usize) });
        s.offsets.push(DVec3::new(
            field("AttachX")?,
            field("AttachY")?,
            field("AttachZ")?,
        ));
    }
    Ok(s)
}

/// Parses a DeepMimic motion. `dt_override_s` replaces every keyframe's `dt` (for the
/// `cmu_jump` subject-88 clips, whose true `dt` is 1/15 s).
pub fn parse_motion(
    text: &str,
    name: &str,
    dt_override_s: Option<f64>,
) -> Result<Motion, MocapError> {
    #[derive(serde::Deserialize)]
    #[serde(rename_all = "PascalCase")]
    struct File {
        frames: Vec<Vec<f64>>,
    }
    let f: File = serde_json::from_str(text)
        .map_err(|e| MocapError::at(name, e.line(), format!("not a DeepMimic motion: {e}")))?;
    if f.frames.is_empty() {
        return Err(MocapError::new(name, "the clip has zero frames"));
    }
    let skeleton = humanoid3d();
    let n = skeleton.len();
    let mut times_s = Vec::with_capacity(f.frames.len());
    let mut translations = Vec::with_capacity(f.frames.len() * n);
    let mut rotations = Vec::with_capacity(f.frames.len() * n);
    let mut t = 0.0;
    for (i, fr) in f.frames.iter().enumerate() {
        let bad = |msg: String| MocapError::new(name, format!("frame {i}: {msg}"));
        if fr.len() != VALUES_PER_FRAME {
            return Err(bad(format!(
                "{} numbers, expected {VALUES_PER_FRAME}",
                fr.len()
            )));
        }
        if let Some(k) = fr.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("value {k} is not finite")));
        }
        times_s.push(t);
        let dt = dt_override_s.unwrap_or(fr[0]);
        if i + 1 < f.frames.len() && dt.partial_cmp(&0.0) != Some(core::cmp::Ordering::Greater) {
            return Err(bad(format!("dt {dt} is not positive")));
        }
        t += dt;
        let quat = |k: usize| -> Result<DQuat, MocapError> {
            let q = DQuat::from_xyzw(fr[k + 1], fr[k + 2], fr[k + 3], fr[k]);
            let len = q.length();
            // Several DeepMimic clips store quaternions with norms of 0.85..1.09 (DeepMimic
            // normalises on load); only a norm far from 1 means misplaced numbers.
            if !(0.5..=1.5).contains(&len) {
                return Err(bad(format!("quaternion at value {k} has norm {len:.3}")));
            }
            Ok(q / len)
        };
        let mut rot = [DQuat::IDENTITY; 15];
        rot[0] = quat(4)?;
        let mut k = 8;
        for dof in ORDER {
            match dof {
                Dof::Quat(j) => {
                    rot[j] = quat(k)?;
                    k += 4;
                }
                Dof::Revolute(j) => {
                    rot[j] = DQuat::from_rotation_z(fr[k]);
                    k += 1;
                }
            }
        }
        debug_assert_eq!(k, VALUES_PER_FRAME);
        for (j, r) in rot.iter().enumerate().take(n) {
            translations.push(if j == 0 {
                DVec3::new(fr[1], fr[2], fr[3])
            } else {
                skeleton.offsets[j]
            });
            rotations.push(*r);
        }
    }
    Ok(Motion {
        skeleton,
        times_s,
        translations,
        rotations,
    })
}

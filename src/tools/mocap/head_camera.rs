//! The head frame and the head-mounted camera.
//!
//! **Head frame H** (PROVENANCE, "Where the head-mounted camera sits"): built from joints, not
//! from a BVH joint's local axes (CC3 and Bandai use other rest frames). On a frame t:
//! `up = normalise(head - neck)`, `left = LShoulder - RShoulder` made orthogonal to `up`,
//! `forward = left x up`; columns `(left, up, forward)` = x left, y up, z forward. That
//! anatomical frame moves with the shoulders, so for the camera the head frame instead follows
//! the head joint's world rotation: `R_H(t) = R_headjoint(t) * R0`, origin at the head pivot.
//! `R0 = R_headjoint(t0)^T * R_anat(t0)` is a property of the rig (how its head joint's axes
//! sit in the head), so it is taken on the rig's **rest pose** (all rotations zero: the
//! cgspeed T-pose, DeepMimic's and Rigify's rest, CC3's rest lying along its z axis), where
//! the head is neutral by construction. Where the rest pose is not an upright figure (Bandai
//! Namco's bone-aligned rest, see [`rest_pose_is_upright_figure`]) `R0` is the quaternion mean
//! over the clip's upright frames (head above neck above hips, each within 35 deg of
//! vertical); a clip with no upright frame uses all frames. (A per-clip mean put the camera
//! below the head in bvh11's 131_02, whose dancer holds the head tilted throughout.)
//!
//! **Camera**: `T_world_cam = T_world_head * T_head_cam`, with `T_head_cam` fixed per rig
//! family ([`super::rig::RigSpec::t_head_cam`]).
//!
//! **Fit of `T_head_cam`** ([`fit_head_camera`], `egopose mocap fit-camera CLIP`): express the 15
//! joints of a span of frames in the head frame, average them per joint, and find `T_cam_head`
//! that maps that mean pose onto `MEAN3D_CAM`:
//! - the rotation is that of a *similarity* Umeyama over all 15 joints: the scale absorbs the
//!   difference between the person's bone lengths and `mean3D`'s (averaging poses shrinks
//!   `mean3D`'s bones, e.g. shin 0.316 m), so the body's direction from the camera is fitted
//!   without being pulled by the length mismatch;
//! - the translation puts the centroid of the neck and the two shoulders (the joints nearest
//!   the camera, where bone-length differences have the least leverage) on theirs in `mean3D`.
//!   A rigid fit over all 15 joints would instead slide a tall person's camera down the body to
//!   split the foot error; its residual is reported next to this one for comparison.
//!
//! The fitted `T_head_cam` of each rig is stored in [`super::rig::RIGS`] with the command that
//! reproduced it.

use super::Clip;
use super::rig::RigidPose;
use crate::geometry::{Align, umeyama};
use crate::skeleton::{Joint, MEAN3D_CAM, NUM_JOINTS};
use glam::{DMat3, DQuat, DVec3};

/// The anatomical head frame (x left, y up, z forward) from the head pivot, the neck and the
/// shoulders; `None` when degenerate (coincident points, shoulders along the head axis).
pub fn anatomical_frame(
    head: DVec3,
    neck: DVec3,
    r_shoulder: DVec3,
    l_shoulder: DVec3,
) -> Option<DQuat> {
    let up = (head - neck).try_normalize()?;
    let l = l_shoulder - r_shoulder;
    let left = (l - up * l.dot(up)).try_normalize()?;
    let forward = left.cross(up);
    Some(DQuat::from_mat3(&DMat3::from_cols(left, up, forward)).normalize())
}

/// True when the pose stands upright in the z-up world: head over neck over the hip centre,
/// each segment within 35 degrees of vertical.
pub fn is_upright(joints: &[DVec3; NUM_JOINTS], head: DVec3) -> bool {
    let hips = (joints[Joint::RHip as usize] + joints[Joint::LHip as usize]) * 0.5;
    let neck = joints[Joint::Neck as usize];
    let cos = 35f64.to_radians().cos();
    let up_ok = |d: DVec3| d.try_normalize().is_some_and(|d| d.z > cos);
    up_ok(neck - hips) && up_ok(head - neck)
}

/// True when a rest pose (all rotations zero) is an upright figure in its own axes, so that
/// it can define `R0`: head over neck along the body axis (neck minus hip centre) within 30
/// degrees, and the shoulder line within 20 degrees of square to it. Bandai Namco's rest pose,
/// with every bone along its parent's x axis, is not.
pub fn rest_pose_is_upright_figure(joints: &[DVec3; NUM_JOINTS], head: DVec3) -> bool {
    let hips = (joints[Joint::RHip as usize] + joints[Joint::LHip as usize]) * 0.5;
    let neck = joints[Joint::Neck as usize];
    let (Some(body), Some(up), Some(sh)) = (
        (neck - hips).try_normalize(),
        (head - neck).try_normalize(),
        (joints[Joint::LShoulder as usize] - joints[Joint::RShoulder as usize]).try_normalize(),
    ) else {
        return false;
    };
    body.dot(up) > 30f64.to_radians().cos() && sh.dot(body).abs() < 20f64.to_radians().sin()
}

/// Mean of unit quaternions (sign-aligned to the first, summed, normalised); fine for the
/// tightly clustered rotations it is used on.
pub fn mean_rotation(qs: &[DQuat]) -> Option<DQuat> {
    let first = *qs.first()?;
    let mut acc = glam::DVec4::ZERO;
    for &q in qs {
        let q = if q.dot(first) < 0.0 { -q } else { q };
        acc += glam::DVec4::new(q.x, q.y, q.z, q.w);
    }
    let v = acc.try_normalize()?;
    Some(DQuat::from_xyzw(v.x, v.y, v.z, v.w))
}

/// Result of [`fit_head_camera`].
#[derive(Clone, Copy, Debug)]
pub struct CameraFit {
    /// The fitted camera pose in the head frame.
    pub t_head_cam: RigidPose,
    /// Mean per-joint distance (mm) between the fitted mean pose in the camera frame and
    /// `MEAN3D_CAM`.
    pub mpjpe_mm: f64,
    /// The same for a plain rigid Umeyama over all 15 joints, for comparison.
    pub rigid_mpjpe_mm: f64,
    /// The similarity's scale (person's mean pose to `mean3D`).
    pub scale: f64,
    /// The fitted mean pose in the camera frame, metres.
    pub mean_cam: [DVec3; NUM_JOINTS],
    /// Frames used.
    pub frames: usize,
}

/// Why a fit failed.
#[derive(Clone, Debug, PartialEq)]
pub enum FitError {
    /// The frame span is empty.
    NoFrames,
    /// Umeyama failed (degenerate pose).
    Degenerate,
}

impl core::fmt::Display for FitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FitError::NoFrames => write!(f, "no frames in the chosen span"),
            FitError::Degenerate => write!(f, "degenerate pose, no alignment"),
        }
    }
}

/// The mean 15-joint pose of `frames` in the head frame.
pub fn mean_pose_in_head(
    clip: &Clip,
    frames: core::ops::Range<usize>,
) -> Option<[DVec3; NUM_JOINTS]> {
    let frames = frames.start.min(clip.frames.len())..frames.end.min(clip.frames.len());
    if frames.is_empty() {
        return None;
    }
    let mut acc = [DVec3::ZERO; NUM_JOINTS];
    for f in &clip.frames[frames.clone()] {
        let inv = f.t_world_head.inverse();
        for (j, a) in acc.iter_mut().enumerate() {
            *a += inv.apply(DVec3::from_array(f.joints_world[j].map(f64::from)));
        }
    }
    let n = frames.len() as f64;
    Some(acc.map(|a| a / n))
}

/// Fits `T_head_cam` on `frames` of a clip (see the module doc for the method).
pub fn fit_head_camera(
    clip: &Clip,
    frames: core::ops::Range<usize>,
) -> Result<CameraFit, FitError> {
    let count = frames
        .end
        .min(clip.frames.len())
        .saturating_sub(frames.start);
    let head = mean_pose_in_head(clip, frames).ok_or(FitError::NoFrames)?;
    let target: [DVec3; NUM_JOINTS] = MEAN3D_CAM.map(|p| DVec3::from_array(p.map(f64::from)));
    let sim = umeyama(&head, &target, Align::Similarity).map_err(|_| FitError::Degenerate)?;
    let rot = DQuat::from_mat3(&sim.rotation).normalize();
    let upper = [Joint::Neck, Joint::RShoulder, Joint::LShoulder];
    let mean_of = |pts: &[DVec3; NUM_JOINTS]| {
        upper.iter().map(|&j| pts[j as usize]).sum::<DVec3>() / upper.len() as f64
    };
    let t = mean_of(&target) - rot * mean_of(&head);
    let t_cam_head = RigidPose {
        rotation: rot,
        translation: t,
    };
    let mean_cam = head.map(|p| t_cam_head.apply(p));
    let mpjpe = |pts: &[DVec3; NUM_JOINTS]| {
        pts.iter()
            .zip(&target)
            .map(|(a, b)| a.distance(*b))
            .sum::<f64>()
            / NUM_JOINTS as f64
            * 1e3
    };
    let rigid = umeyama(&head, &target, Align::Rigid).map_err(|_| FitError::Degenerate)?;
    let rigid_pts = head.map(|p| rigid.apply(p));
    Ok(CameraFit {
        t_head_cam: t_cam_head.inverse(),
        mpjpe_mm: mpjpe(&mean_cam),
        rigid_mpjpe_mm: mpjpe(&rigid_pts),
        scale: sim.scale,
        mean_cam,
        frames: count,
    })
}

//! Bone rotations for an avatar from the 15 Mo2Cap2 joints and the head camera's pose: the
//! first stage of the avatar feed (issue 15; the VMC, BVH and JSON writers build on it).
//!
//! # The rig
//! A humanoid of [`NUM_BONES`] bones named as Unity's `HumanBodyBones` (what VMC receivers
//! drive): [`Bone::ALL`], each with its parent ([`Bone::parent`]). Its **rest pose** is a
//! T-pose in the avatar frame: +x the avatar's right, +y forward, +z up (right-handed, the
//! world's z up), every bone's rest rotation the identity. The rest offsets (a bone's joint
//! relative to its parent's, in the parent's frame) come from the wearer's [`Proportions`]
//! ([`rest_offsets`]).
//!
//! # Rotations from joints ([`BodyPose::from_joints`])
//! - **Hips** at the midpoint of the hip joints. Its frame: up (+z) along hips-midpoint → neck,
//!   right (+x) along left hip → right hip made orthogonal to it.
//! - **Chest**: the same up, right along left shoulder → right shoulder. **Spine** halfway
//!   between the two (slerp). Because all three share the up axis, the spine chain's forward
//!   kinematics puts the neck exactly on the measured neck; the hip and shoulder lines are
//!   reproduced only as far as they are orthogonal to the torso (a rigid rest offset cannot
//!   follow a skewed pelvis).
//! - **Limbs** (upper and lower arm and leg, foot): a swing that takes the rest direction onto
//!   the measured bone direction (exactly), with the twist about the bone set by the limb's
//!   hinge: the normal of the plane of the two bones of the arm or leg (elbow and knee bend in
//!   it), blended towards the parent's frame (the chest's or the hips' axis) as the limb
//!   straightens and the plane vanishes ([`HINGE_FALLBACK`]).
//! - **Hands and toes** have no joint beyond them: their local rotation is the identity.
//! - **Head**: the head camera's orientation (the fusion's), through the fixed camera-to-head
//!   rotation of the rig ([`cam_to_head`], from `mean3D`: the head upright when the body is as
//!   in `mean3D`). **Neck** halfway between the chest and the head. Without a camera pose the
//!   head keeps the chest's orientation.
//!
//! Local rotations are `world[parent]⁻¹ · world[bone]` (the hips' is its world rotation).
//! Everything is f32 on fixed arrays: no heap, no_std.
//!
//! # Proportions ([`ProportionEstimator`])
//! The wearer's bone lengths start at `mean3D`'s and become the running mean over the tracked
//! frames whose joints are all confident; left and right are averaged (one symmetric avatar).
//! The published proportions change only when a length moves by more than
//! [`RESCALE_THRESHOLD_M`], and each change bumps a counter ([`ProportionEstimator::changes`],
//! as OpenXR's skeleton-changed count) so a renderer knows when to rescale the avatar.

pub mod vmc;

use glam::{Mat3, Quat, Vec3};

use crate::hal::{PoseRecord, TrackStatus};
use crate::skeleton::{Joint, MEAN3D_CAM, NUM_JOINTS};

/// Bones of the rig.
pub const NUM_BONES: usize = 19;

/// The rig's bones, named as Unity's `HumanBodyBones`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Bone {
    Hips = 0,
    Spine,
    Chest,
    Neck,
    Head,
    LeftUpperLeg,
    LeftLowerLeg,
    LeftFoot,
    LeftToes,
    RightUpperLeg,
    RightLowerLeg,
    RightFoot,
    RightToes,
    LeftUpperArm,
    LeftLowerArm,
    LeftHand,
    RightUpperArm,
    RightLowerArm,
    RightHand,
}

impl Bone {
    /// Every bone, parents before children.
    pub const ALL: [Bone; NUM_BONES] = [
        Bone::Hips,
        Bone::Spine,
        Bone::Chest,
        Bone::Neck,
        Bone::Head,
        Bone::LeftUpperLeg,
        Bone::LeftLowerLeg,
        Bone::LeftFoot,
        Bone::LeftToes,
        Bone::RightUpperLeg,
        Bone::RightLowerLeg,
        Bone::RightFoot,
        Bone::RightToes,
        Bone::LeftUpperArm,
        Bone::LeftLowerArm,
        Bone::LeftHand,
        Bone::RightUpperArm,
        Bone::RightLowerArm,
        Bone::RightHand,
    ];

    /// The `HumanBodyBones` name (VMC's bone name, the BVH joint name).
    pub const fn name(self) -> &'static str {
        match self {
            Bone::Hips => "Hips",
            Bone::Spine => "Spine",
            Bone::Chest => "Chest",
            Bone::Neck => "Neck",
            Bone::Head => "Head",
            Bone::LeftUpperLeg => "LeftUpperLeg",
            Bone::LeftLowerLeg => "LeftLowerLeg",
            Bone::LeftFoot => "LeftFoot",
            Bone::LeftToes => "LeftToes",
            Bone::RightUpperLeg => "RightUpperLeg",
            Bone::RightLowerLeg => "RightLowerLeg",
            Bone::RightFoot => "RightFoot",
            Bone::RightToes => "RightToes",
            Bone::LeftUpperArm => "LeftUpperArm",
            Bone::LeftLowerArm => "LeftLowerArm",
            Bone::LeftHand => "LeftHand",
            Bone::RightUpperArm => "RightUpperArm",
            Bone::RightLowerArm => "RightLowerArm",
            Bone::RightHand => "RightHand",
        }
    }

    /// The parent bone (the hips are the root: their own parent).
    pub const fn parent(self) -> Bone {
        match self {
            Bone::Hips | Bone::Spine | Bone::LeftUpperLeg | Bone::RightUpperLeg => Bone::Hips,
            Bone::Chest => Bone::Spine,
            Bone::Neck | Bone::LeftUpperArm | Bone::RightUpperArm => Bone::Chest,
            Bone::Head => Bone::Neck,
            Bone::LeftLowerLeg => Bone::LeftUpperLeg,
            Bone::LeftFoot => Bone::LeftLowerLeg,
            Bone::LeftToes => Bone::LeftFoot,
            Bone::RightLowerLeg => Bone::RightUpperLeg,
            Bone::RightFoot => Bone::RightLowerLeg,
            Bone::RightToes => Bone::RightFoot,
            Bone::LeftLowerArm => Bone::LeftUpperArm,
            Bone::LeftHand => Bone::LeftLowerArm,
            Bone::RightLowerArm => Bone::RightUpperArm,
            Bone::RightHand => Bone::RightLowerArm,
        }
    }

    /// The index of this bone in every per-bone array.
    pub const fn index(self) -> usize {
        self as usize
    }
}

/// Distance from the neck joint to the head bone's pivot, m (no joint gives it: the Mo2Cap2
/// skeleton ends at the neck).
pub const NECK_TO_HEAD_M: f32 = 0.10;
/// Where the spine and chest bones sit up the torso (hips midpoint → neck), as fractions.
pub const SPINE_AT: f32 = 0.25;
/// See [`SPINE_AT`].
pub const CHEST_AT: f32 = 0.55;
/// How much of the parent's axis is blended into a limb's hinge normal: the plane of a bent
/// limb (|normal| = sin of the bend) dominates from about 6 degrees of bend.
pub const HINGE_FALLBACK: f32 = 0.1;
/// A published length changes only when its estimate moves by more than this, m.
pub const RESCALE_THRESHOLD_M: f32 = 0.01;

/// The wearer's proportions, m (left and right averaged).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Proportions {
    /// Left hip to right hip.
    pub hip_width: f32,
    /// Left shoulder to right shoulder.
    pub shoulder_width: f32,
    /// Hips midpoint to neck.
    pub torso: f32,
    /// Height of the neck above the shoulders' midpoint, along the torso.
    pub neck_above_shoulders: f32,
    /// Hip to knee.
    pub thigh: f32,
    /// Knee to ankle.
    pub shin: f32,
    /// Ankle to toe.
    pub foot: f32,
    /// Shoulder to elbow.
    pub upper_arm: f32,
    /// Elbow to wrist.
    pub forearm: f32,
}

/// The number of lengths in [`Proportions`].
const NUM_LENGTHS: usize = 9;

impl Proportions {
    /// The proportions of one 15-joint pose (any frame: world or camera).
    pub fn from_joints(j: &[[f32; 3]; NUM_JOINTS]) -> Proportions {
        let p = |k: Joint| Vec3::from(j[k.index()]);
        let d = |a: Joint, b: Joint| p(a).distance(p(b));
        let mid = |a: Joint, b: Joint| (p(a) + p(b)) * 0.5;
        let hips = mid(Joint::LHip, Joint::RHip);
        let up = (p(Joint::Neck) - hips).normalize_or_zero();
        let shoulders = mid(Joint::LShoulder, Joint::RShoulder);
        Proportions {
            hip_width: d(Joint::LHip, Joint::RHip),
            shoulder_width: d(Joint::LShoulder, Joint::RShoulder),
            torso: p(Joint::Neck).distance(hips),
            neck_above_shoulders: (p(Joint::Neck) - shoulders).dot(up).max(0.0),
            thigh: 0.5 * (d(Joint::LHip, Joint::LKnee) + d(Joint::RHip, Joint::RKnee)),
            shin: 0.5 * (d(Joint::LKnee, Joint::LAnkle) + d(Joint::RKnee, Joint::RAnkle)),
            foot: 0.5 * (d(Joint::LAnkle, Joint::LToe) + d(Joint::RAnkle, Joint::RToe)),
            upper_arm: 0.5
                * (d(Joint::LShoulder, Joint::LElbow) + d(Joint::RShoulder, Joint::RElbow)),
            forearm: 0.5 * (d(Joint::LElbow, Joint::LWrist) + d(Joint::RElbow, Joint::RWrist)),
        }
    }

    /// `mean3D`'s proportions (the paper's standard skeleton), where the estimate starts.
    pub fn mean3d() -> Proportions {
        Proportions::from_joints(&MEAN3D_CAM)
    }

    fn to_array(self) -> [f32; NUM_LENGTHS] {
        [
            self.hip_width,
            self.shoulder_width,
            self.torso,
            self.neck_above_shoulders,
            self.thigh,
            self.shin,
            self.foot,
            self.upper_arm,
            self.forearm,
        ]
    }

    fn from_array(a: [f32; NUM_LENGTHS]) -> Proportions {
        Proportions {
            hip_width: a[0],
            shoulder_width: a[1],
            torso: a[2],
            neck_above_shoulders: a[3],
            thigh: a[4],
            shin: a[5],
            foot: a[6],
            upper_arm: a[7],
            forearm: a[8],
        }
    }
}

/// Each bone's rest offset from its parent's joint, in the parent's frame (avatar axes: +x
/// right, +y forward, +z up), m. The hips' is zero (their position is the root's).
pub fn rest_offsets(p: &Proportions) -> [Vec3; NUM_BONES] {
    let t = p.torso;
    let shoulder_z = t - p.neck_above_shoulders - CHEST_AT * t;
    let mut o = [Vec3::ZERO; NUM_BONES];
    for (b, side) in [(Bone::LeftUpperLeg, -1.0), (Bone::RightUpperLeg, 1.0)] {
        let i = b.index();
        o[i] = Vec3::new(side * 0.5 * p.hip_width, 0.0, 0.0);
        o[i + 1] = Vec3::new(0.0, 0.0, -p.thigh);
        o[i + 2] = Vec3::new(0.0, 0.0, -p.shin);
        o[i + 3] = Vec3::new(0.0, p.foot, 0.0);
    }
    for (b, side) in [(Bone::LeftUpperArm, -1.0), (Bone::RightUpperArm, 1.0)] {
        let i = b.index();
        o[i] = Vec3::new(side * 0.5 * p.shoulder_width, 0.0, shoulder_z);
        o[i + 1] = Vec3::new(side * p.upper_arm, 0.0, 0.0);
        o[i + 2] = Vec3::new(side * p.forearm, 0.0, 0.0);
    }
    o[Bone::Spine.index()] = Vec3::new(0.0, 0.0, SPINE_AT * t);
    o[Bone::Chest.index()] = Vec3::new(0.0, 0.0, (CHEST_AT - SPINE_AT) * t);
    o[Bone::Neck.index()] = Vec3::new(0.0, 0.0, (1.0 - CHEST_AT) * t);
    o[Bone::Head.index()] = Vec3::new(0.0, 0.0, NECK_TO_HEAD_M);
    o
}

/// The rig's fixed rotation from the head frame (+x right, +y forward, +z up) into the head
/// camera's frame (+x the wearer's right, +z the optical axis, +y towards the body): the head
/// is upright, facing forward, when the body stands as in `mean3D`.
pub fn cam_to_head() -> Mat3 {
    let j = &MEAN3D_CAM;
    let p = |k: Joint| Vec3::from(j[k.index()]);
    let hips = (p(Joint::LHip) + p(Joint::RHip)) * 0.5;
    let up = (p(Joint::Neck) - hips).normalize();
    let right = (Vec3::X - up * up.x).normalize();
    let forward = up.cross(right);
    Mat3::from_cols(right, forward, up)
}

/// One frame of the avatar: where its hips are and how every bone is turned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyPose {
    /// The hips (midpoint of the hip joints) in the world, m.
    pub hips: Vec3,
    /// Each bone's rotation in the world (rest: identity), by [`Bone::index`].
    pub world: [Quat; NUM_BONES],
    /// Each bone's rotation relative to its parent's (the hips': their world rotation).
    pub local: [Quat; NUM_BONES],
}

/// The rotation taking the rest frame (`rest_dir`, `rest_hinge`) onto (`dir`, `hinge`); the
/// direction exactly, the hinge as far as it is orthogonal to it.
fn aim(rest_dir: Vec3, rest_hinge: Vec3, dir: Vec3, hinge: Vec3) -> Quat {
    let frame = |d: Vec3, h: Vec3| {
        let d = d.normalize_or(rest_dir);
        let h = (h - d * h.dot(d)).normalize_or(d.any_orthonormal_vector());
        Mat3::from_cols(d, h, d.cross(h))
    };
    let r = frame(dir, hinge) * frame(rest_dir, rest_hinge).transpose();
    Quat::from_mat3(&r).normalize()
}

/// A frame with up (+z) exactly `up` and right (+x) along `right` made orthogonal to it.
fn upright(up: Vec3, right: Vec3) -> Quat {
    let x = (right - up * right.dot(up)).normalize_or(up.any_orthonormal_vector());
    Quat::from_mat3(&Mat3::from_cols(x, up.cross(x), up)).normalize()
}

impl BodyPose {
    /// The avatar's pose for world joints `j` and, when known, the head camera's rotation in
    /// the world (`R_world_cam`).
    pub fn from_joints(j: &[[f32; 3]; NUM_JOINTS], camera: Option<Quat>) -> BodyPose {
        let p = |k: Joint| Vec3::from(j[k.index()]);
        let hips = (p(Joint::LHip) + p(Joint::RHip)) * 0.5;
        let up = (p(Joint::Neck) - hips).normalize_or(Vec3::Z);
        let hips_rot = upright(up, p(Joint::RHip) - p(Joint::LHip));
        let chest_rot = upright(up, p(Joint::RShoulder) - p(Joint::LShoulder));
        let mut w = [Quat::IDENTITY; NUM_BONES];
        w[Bone::Hips.index()] = hips_rot;
        w[Bone::Chest.index()] = chest_rot;
        w[Bone::Spine.index()] = hips_rot.slerp(chest_rot, 0.5);
        let head = match camera {
            Some(q) => (q * Quat::from_mat3(&cam_to_head())).normalize(),
            None => chest_rot,
        };
        w[Bone::Head.index()] = head;
        w[Bone::Neck.index()] = chest_rot.slerp(head, 0.5);

        // Legs: rest straight down, the knee's hinge along +x (the shin swings back).
        for (b, hip, knee, ankle, toe) in [
            (
                Bone::LeftUpperLeg,
                Joint::LHip,
                Joint::LKnee,
                Joint::LAnkle,
                Joint::LToe,
            ),
            (
                Bone::RightUpperLeg,
                Joint::RHip,
                Joint::RKnee,
                Joint::RAnkle,
                Joint::RToe,
            ),
        ] {
            let (thigh, shin) = (p(knee) - p(hip), p(ankle) - p(knee));
            let foot = p(toe) - p(ankle);
            let fallback = hips_rot * Vec3::X;
            let hinge = shin.normalize_or_zero().cross(thigh.normalize_or_zero())
                + HINGE_FALLBACK * fallback;
            let i = b.index();
            w[i] = aim(Vec3::NEG_Z, Vec3::X, thigh, hinge);
            w[i + 1] = aim(Vec3::NEG_Z, Vec3::X, shin, hinge);
            w[i + 2] = aim(Vec3::Y, Vec3::X, foot, w[i + 1] * Vec3::X);
            w[i + 3] = w[i + 2];
        }
        // Arms: rest out to the side, the elbow's hinge along ±z (the forearm swings forward).
        for (b, side, shoulder, elbow, wrist) in [
            (
                Bone::LeftUpperArm,
                -1.0,
                Joint::LShoulder,
                Joint::LElbow,
                Joint::LWrist,
            ),
            (
                Bone::RightUpperArm,
                1.0,
                Joint::RShoulder,
                Joint::RElbow,
                Joint::RWrist,
            ),
        ] {
            let (upper, fore) = (p(elbow) - p(shoulder), p(wrist) - p(elbow));
            let rest_dir = Vec3::X * side;
            let rest_hinge = Vec3::Z * side;
            let hinge = upper.normalize_or_zero().cross(fore.normalize_or_zero())
                + HINGE_FALLBACK * (chest_rot * rest_hinge);
            let i = b.index();
            w[i] = aim(rest_dir, rest_hinge, upper, hinge);
            w[i + 1] = aim(rest_dir, rest_hinge, fore, hinge);
            w[i + 2] = w[i + 1];
        }
        let mut local = [Quat::IDENTITY; NUM_BONES];
        for b in Bone::ALL {
            local[b.index()] = if b == Bone::Hips {
                w[0]
            } else {
                (w[b.parent().index()].inverse() * w[b.index()]).normalize()
            };
        }
        BodyPose {
            hips,
            world: w,
            local,
        }
    }

    /// Forward kinematics through the rig with `offsets` ([`rest_offsets`]): each bone's
    /// joint in the world.
    pub fn joint_positions(&self, offsets: &[Vec3; NUM_BONES]) -> [Vec3; NUM_BONES] {
        let mut pos = [Vec3::ZERO; NUM_BONES];
        for b in Bone::ALL {
            let i = b.index();
            pos[i] = if b == Bone::Hips {
                self.hips
            } else {
                let parent = b.parent().index();
                pos[parent] + self.world[parent] * offsets[i]
            };
        }
        pos
    }
}

/// The wearer's proportions, estimated online (module doc).
#[derive(Clone, Copy, Debug)]
pub struct ProportionEstimator {
    sum: [f64; NUM_LENGTHS],
    frames: u64,
    published: Proportions,
    changes: u32,
}

impl Default for ProportionEstimator {
    fn default() -> Self {
        Self::new()
    }
}

impl ProportionEstimator {
    /// Frames averaged before the first published estimate replaces `mean3D`'s.
    pub const MIN_FRAMES: u64 = 25;
    /// Least per-joint confidence of a frame that counts. The shipped CNN's confidence is
    /// calibrated (the probability of a joint within 100 mm, [`crate::local::confidence`]);
    /// 0.3 was chosen on its tune clips (`scripts/confidence_table.py`'s sessions): it keeps
    /// 53 % of the tracked records with a mean per-joint error of 59 mm after Procrustes,
    /// where the raw peaks' former 0.5 kept 58 % at 62 mm (0.5 calibrated keeps 28 %).
    pub const MIN_CONFIDENCE: f32 = 0.3;

    /// Starts at `mean3D`'s proportions, no change yet.
    pub const fn new() -> Self {
        ProportionEstimator {
            sum: [0.0; NUM_LENGTHS],
            frames: 0,
            published: MEAN3D_PROPORTIONS,
            changes: 0,
        }
    }

    /// Takes one tracked frame's world joints and confidences (frames not all confident are
    /// ignored); `true` when the published proportions changed.
    pub fn update(&mut self, j: &[[f32; 3]; NUM_JOINTS], confidence: &[f32; NUM_JOINTS]) -> bool {
        if confidence
            .iter()
            .any(|c| c.is_nan() || *c < Self::MIN_CONFIDENCE)
            || j.iter().flatten().any(|v| !v.is_finite())
        {
            return false;
        }
        for (s, v) in self
            .sum
            .iter_mut()
            .zip(Proportions::from_joints(j).to_array())
        {
            *s += f64::from(v);
        }
        self.frames += 1;
        if self.frames < Self::MIN_FRAMES {
            return false;
        }
        let n = self.frames as f64;
        let mean = self.sum.map(|s| (s / n) as f32);
        let moved = mean
            .iter()
            .zip(self.published.to_array())
            .any(|(m, p)| libm::fabsf(m - p) > RESCALE_THRESHOLD_M);
        if moved {
            self.published = Proportions::from_array(mean);
            self.changes += 1;
        }
        moved
    }

    /// The published proportions.
    pub fn proportions(&self) -> &Proportions {
        &self.published
    }

    /// How many times the published proportions have changed.
    pub fn changes(&self) -> u32 {
        self.changes
    }
}

/// What every avatar output keeps between records: the wearer's proportions and the last head
/// orientation (module doc; `docs/output.md`).
#[derive(Clone, Copy, Debug, Default)]
pub struct Avatar {
    proportions: ProportionEstimator,
    head: Option<Quat>,
}

impl Avatar {
    /// The avatar of `rec`: its bones, and the rig's rest offsets for the proportions so far.
    /// Tracked records update the proportions; records with a camera pose the head.
    pub fn pose(&mut self, rec: &PoseRecord) -> (BodyPose, [Vec3; NUM_BONES]) {
        if rec.status == TrackStatus::Tracked {
            self.proportions.update(&rec.joints_world, &rec.confidence);
        }
        if let Some(c) = rec.camera {
            self.head = Some(Quat::from_array(c.q_world_cam).normalize());
        }
        (
            BodyPose::from_joints(&rec.joints_world, self.head),
            rest_offsets(self.proportions.proportions()),
        )
    }

    /// The proportions estimate.
    pub fn proportions(&self) -> &ProportionEstimator {
        &self.proportions
    }
}

/// `mean3D`'s proportions as a constant (checked against [`Proportions::mean3d`] in the tests).
const MEAN3D_PROPORTIONS: Proportions = Proportions {
    hip_width: 0.17497137,
    shoulder_width: 0.27687335,
    torso: 0.50400823,
    neck_above_shoulders: 0.05015719,
    thigh: 0.3641286,
    shin: 0.31691518,
    foot: 0.15497527,
    upper_arm: 0.22238475,
    forearm: 0.14578366,
};

#[cfg(test)]
mod tests;

//! The source rigs, recognised by joint names, and their mapping to the 15 Mo2Cap2 joints.
//!
//! The tables follow `shared/data/PROVENANCE.md` ("Mapping the mocap skeletons"): each Mo2Cap2
//! joint is the world position (pivot) of one source joint, except
//! - the neck of the cgspeed MotionBuilder and 3dsMax rigs, a blend halfway between the base of
//!   the neck and the next neck joint (note (b): `mean3D` puts the neck about 0.05 m above the
//!   shoulder line);
//! - toes that are End Sites (Daz, ReActIdle), shortened to 0.15 m from the ankle where the End
//!   Site is a toe tip (ReActIdle), since the Mo2Cap2 toe is the ball of the foot (note (a));
//! - the DeepMimic toes and head, points fixed in the ankle and neck frames (no such joints).
//!
//! Twist, ShareBone, finger and face joints stay in the FK chain but are not mapped (note (c)).
//! Units (note (e)) are per rig, checked against the leg length (see [`units_for`]).

use super::motion::{END_SITE_SUFFIX, Skeleton, WorldPose};
use crate::skeleton::NUM_JOINTS;
use glam::{DQuat, DVec3};

/// The rigs the importer knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rig {
    /// CMU, cgspeed "MotionBuilder-friendly" BVH (31 joints, `LeftUpLeg`, `Neck1`).
    CgspeedMotionBuilder,
    /// CMU, cgspeed "3dsMax-friendly" BVH (31 joints, `LeftHip`, `lowerneck`), e.g. bvh11.
    Cgspeed3dsMax,
    /// CMU, cgspeed "Daz-friendly" BVH (43 joints, `lShldr`, `lThigh`).
    CgspeedDaz,
    /// CMU retargeted to the Reallusion CC3 rig (`CC_Base_*`).
    Cc3,
    /// Bandai Namco Research Motion Dataset (22 joints, 6 channels each).
    BandaiNamco,
    /// Blender Rigify metarig (ReActIdle, 19 joints).
    Rigify,
    /// DeepMimic humanoid3d (JSON clips).
    DeepMimic,
}

impl Rig {
    /// True for the cgspeed conversions of CMU, which put a T-pose frame before each take.
    pub fn prepends_tpose(self) -> bool {
        matches!(
            self,
            Rig::CgspeedMotionBuilder | Rig::Cgspeed3dsMax | Rig::CgspeedDaz
        )
    }
}

/// A point of the source skeleton, named by joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Point {
    /// The pivot of a joint.
    Joint(&'static str),
    /// `a + t * (b - a)` between two pivots.
    Blend(&'static str, &'static str, f64),
    /// From pivot `a` towards pivot `b`, at most `len_m` metres (the whole way if shorter).
    Along(&'static str, &'static str, f64),
    /// A point fixed in a joint's frame: `pivot + R_world * offset`, offset in metres.
    Local(&'static str, [f64; 3]),
}

impl Point {
    fn names(&self) -> [Option<&'static str>; 2] {
        match *self {
            Point::Joint(a) | Point::Local(a, _) => [Some(a), None],
            Point::Blend(a, b, _) | Point::Along(a, b, _) => [Some(a), Some(b)],
        }
    }
}

/// A rigid transform `p -> rotation * p + translation`, f64.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidPose {
    /// Rotation (unit quaternion).
    pub rotation: DQuat,
    /// Translation, metres.
    pub translation: DVec3,
}

impl RigidPose {
    /// The identity.
    pub const IDENTITY: RigidPose = RigidPose {
        rotation: DQuat::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// Maps a point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// The inverse transform.
    pub fn inverse(&self) -> RigidPose {
        let r = self.rotation.inverse();
        RigidPose {
            rotation: r,
            translation: -(r * self.translation),
        }
    }

    /// Composition `self * other` (apply `other` first).
    pub fn mul(&self, other: &RigidPose) -> RigidPose {
        RigidPose {
            rotation: (self.rotation * other.rotation).normalize(),
            translation: self.apply(other.translation),
        }
    }
}

/// How one rig maps to the 15 joints and where its head-mounted camera sits.
#[derive(Clone, Copy, Debug)]
pub struct RigSpec {
    /// Which rig.
    pub rig: Rig,
    /// Human-readable name.
    pub name: &'static str,
    /// Source units in metres (the default; see [`units_for`]).
    pub units_m: f64,
    /// The 15 joints, Mo2Cap2 order.
    pub joints: [Point; NUM_JOINTS],
    /// Origin of the head frame (the head pivot).
    pub head_origin: Point,
    /// The joint whose world rotation the head frame follows.
    pub head_joint: &'static str,
    /// `T_head_cam`: the camera in the anatomical head frame (x left, y up, z forward; origin at
    /// `head_origin`), fitted once per rig family with `egopose mocap fit-camera CLIP ARGS`
    /// (method in [`head_camera`]), which prints these numbers. Fits (clip under
    /// `tests/data/mocap/` where bundled, else under `shared/data/`; span; MPJPE of the fitted
    /// mean pose to `mean3D`, and of a rigid Umeyama over all joints):
    ///
    /// | rig | command arguments | MPJPE | rigid |
    /// |---|---|---|---|
    /// | cgspeed MB | `cmu_01_01_cgspeed_10s.bvh --to 1` (standing, before the jumps) | 75 mm | 74 mm |
    /// | cgspeed 3dsMax | `cmu_131_01_bvh11.bvh --to 1` (standing start) | 89 mm | 88 mm |
    /// | cgspeed Daz | `cmu_daz/135_04.bvh --to 1` (karate ready stance) | 126 mm | 124 mm |
    /// | CC3 | `cmu_001_01_cc3_10s.bvh --to 1` (same take as the MB fit) | 142 mm | 130 mm |
    /// | Bandai Namco | `bandai_namco/dataset-1/dataset-1_walk_normal_001.bvh --to 1` | 100 mm | 101 mm |
    /// | Rigify | `reactidle/genuine/003_genuine.bvh` (whole idle clip) | 79 mm | 70 mm |
    /// | DeepMimic | `humanoid3d_walk.txt` (whole walk cycle) | 85 mm | 71 mm |
    ///
    /// Most of the residual is the wrists (arms hang at the sides when standing; `mean3D`, a
    /// mean over varied poses, holds them 0.15 m in front of the body) and the legs of
    /// people taller than `mean3D`'s shrunk skeleton (CC3's character: similarity scale 0.79).
    /// The head frame's `R0` comes from the rig's rest pose (see [`head_camera`]) except for
    /// Bandai Namco, whose `R0` is a per-clip mean; so the Bandai constant holds for other
    /// clips only as far as their mean head pose matches the fit clip's.
    ///
    /// [`head_camera`]: super::head_camera
    pub t_head_cam: RigidPose,
}

impl RigSpec {
    /// Every source joint the mapping needs.
    pub fn required_joints(&self) -> Vec<&'static str> {
        let mut v: Vec<&'static str> = Vec::new();
        let all = self.joints.iter().chain([&self.head_origin]);
        for p in all {
            for n in p.names().into_iter().flatten() {
                if !v.contains(&n) {
                    v.push(n);
                }
            }
        }
        if !v.contains(&self.head_joint) {
            v.push(self.head_joint);
        }
        v
    }
}

/// Indices of the source joints a [`RigSpec`] uses, resolved once per skeleton.
#[derive(Clone, Debug)]
pub struct Resolved {
    joints: [ResolvedPoint; NUM_JOINTS],
    head_origin: ResolvedPoint,
    head_joint: usize,
    units_m: f64,
}

#[derive(Clone, Copy, Debug)]
enum ResolvedPoint {
    Joint(usize),
    Blend(usize, usize, f64),
    Along(usize, usize, f64),
    Local(usize, DVec3),
}

impl Resolved {
    /// Resolves a spec against a skeleton; `Err` lists the missing joints.
    pub fn new(
        spec: &RigSpec,
        skel: &Skeleton,
        units_m: f64,
    ) -> Result<Resolved, Vec<&'static str>> {
        let missing: Vec<&'static str> = spec
            .required_joints()
            .into_iter()
            .filter(|n| skel.index(n).is_none())
            .collect();
        if !missing.is_empty() {
            return Err(missing);
        }
        let ix = |n: &str| skel.index(n).expect("checked above");
        let res = |p: &Point| match *p {
            Point::Joint(a) => ResolvedPoint::Joint(ix(a)),
            Point::Blend(a, b, t) => ResolvedPoint::Blend(ix(a), ix(b), t),
            Point::Along(a, b, l) => ResolvedPoint::Along(ix(a), ix(b), l / units_m),
            Point::Local(a, o) => ResolvedPoint::Local(ix(a), DVec3::from_array(o) / units_m),
        };
        Ok(Resolved {
            joints: spec.joints.map(|p| res(&p)),
            head_origin: res(&spec.head_origin),
            head_joint: ix(spec.head_joint),
            units_m,
        })
    }

    /// Source units in metres.
    pub fn units_m(&self) -> f64 {
        self.units_m
    }

    fn eval(p: ResolvedPoint, w: &WorldPose) -> DVec3 {
        match p {
            ResolvedPoint::Joint(a) => w.positions[a],
            ResolvedPoint::Blend(a, b, t) => w.positions[a].lerp(w.positions[b], t),
            ResolvedPoint::Along(a, b, len) => {
                let d = w.positions[b] - w.positions[a];
                let l = d.length();
                if l > len {
                    w.positions[a] + d * (len / l)
                } else {
                    w.positions[b]
                }
            }
            ResolvedPoint::Local(a, o) => w.positions[a] + w.rotations[a] * o,
        }
    }

    /// The 15 joints, the head origin and the head joint's world rotation, in source units
    /// and axes.
    pub fn map(&self, w: &WorldPose) -> ([DVec3; NUM_JOINTS], DVec3, DQuat) {
        (
            self.joints.map(|p| Self::eval(p, w)),
            Self::eval(self.head_origin, w),
            w.rotations[self.head_joint],
        )
    }
}

/// The starting value of `T_head_cam` (PROVENANCE, "Where the head-mounted camera sits"):
/// `z_cam = -Y_H` (down), `y_cam = -Z_H` (towards the body), `x_cam = -X_H` (wearer's right),
/// 0.21 m in front of and 0.04 m above the head pivot.
pub fn t_head_cam_initial() -> RigidPose {
    let m = glam::DMat3::from_cols(-DVec3::X, -DVec3::Z, -DVec3::Y);
    RigidPose {
        rotation: DQuat::from_mat3(&m),
        translation: DVec3::new(0.0, 0.04, 0.21),
    }
}

const fn pose(q: [f64; 4], t: [f64; 3]) -> RigidPose {
    RigidPose {
        rotation: DQuat::from_xyzw(q[0], q[1], q[2], q[3]),
        translation: DVec3::new(t[0], t[1], t[2]),
    }
}

/// Unit of CMU lengths (cgspeed BVH, ASF): (1 / 0.45) * 2.54 / 100 m, per the CMU FAQ.
pub const CMU_UNIT_M: f64 = 0.056444;

use Point::{Along, Blend, Joint, Local};

/// DeepMimic's toe: the ball of the foot in the ankle frame (the foot box spans x -0.044..0.134
/// m, sole at y = -0.05 m): 0.147 m forward and down from the ankle.
pub const DEEPMIMIC_TOE_M: [f64; 3] = [0.14, -0.045, 0.0];
/// DeepMimic's head pivot in the neck frame: the centre of the head sphere (`BodyDefs`).
pub const DEEPMIMIC_HEAD_M: [f64; 3] = [0.0, 0.175, 0.0];

/// All rigs. Detection takes the first whose required joints are all present.
pub const RIGS: [RigSpec; 7] = [
    RigSpec {
        rig: Rig::CgspeedMotionBuilder,
        name: "cgspeed MotionBuilder (CMU)",
        units_m: CMU_UNIT_M,
        joints: [
            Blend("Neck", "Neck1", 1.0),
            Joint("RightArm"),
            Joint("RightForeArm"),
            Joint("RightHand"),
            Joint("LeftArm"),
            Joint("LeftForeArm"),
            Joint("LeftHand"),
            Joint("RightUpLeg"),
            Joint("RightLeg"),
            Joint("RightFoot"),
            Joint("RightToeBase"),
            Joint("LeftUpLeg"),
            Joint("LeftLeg"),
            Joint("LeftFoot"),
            Joint("LeftToeBase"),
        ],
        head_origin: Joint("Head"),
        head_joint: "Head",
        t_head_cam: pose(
            [-0.073214, 0.669189, -0.739346, 0.013913],
            [-0.0060, 0.1158, 0.2113],
        ),
    },
    RigSpec {
        rig: Rig::Cgspeed3dsMax,
        name: "cgspeed 3dsMax (CMU)",
        units_m: CMU_UNIT_M,
        joints: [
            Blend("lowerneck", "Neck", 1.0),
            Joint("RightShoulder"),
            Joint("RightElbow"),
            Joint("RightWrist"),
            Joint("LeftShoulder"),
            Joint("LeftElbow"),
            Joint("LeftWrist"),
            Joint("RightHip"),
            Joint("RightKnee"),
            Joint("RightAnkle"),
            Joint("RightToe"),
            Joint("LeftHip"),
            Joint("LeftKnee"),
            Joint("LeftAnkle"),
            Joint("LeftToe"),
        ],
        head_origin: Joint("Head"),
        head_joint: "Head",
        t_head_cam: pose(
            [-0.007589, -0.785881, 0.618252, -0.009890],
            [-0.0016, 0.0518, 0.2670],
        ),
    },
    RigSpec {
        rig: Rig::CgspeedDaz,
        name: "cgspeed Daz (CMU)",
        units_m: 0.01,
        joints: [
            Joint("neck"),
            Joint("rShldr"),
            Joint("rForeArm"),
            Joint("rHand"),
            Joint("lShldr"),
            Joint("lForeArm"),
            Joint("lHand"),
            Joint("rThigh"),
            Joint("rShin"),
            Joint("rFoot"),
            Joint("rFoot:end"),
            Joint("lThigh"),
            Joint("lShin"),
            Joint("lFoot"),
            Joint("lFoot:end"),
        ],
        head_origin: Joint("head"),
        head_joint: "head",
        t_head_cam: pose(
            [-0.048473, 0.662674, -0.747338, -0.000087],
            [-0.0207, 0.1382, 0.1881],
        ),
    },
    RigSpec {
        rig: Rig::Cc3,
        name: "Reallusion CC3 (CMU retarget)",
        units_m: 0.01,
        joints: [
            Joint("CC_Base_NeckTwist01"),
            Joint("CC_Base_R_Upperarm"),
            Joint("CC_Base_R_Forearm"),
            Joint("CC_Base_R_Hand"),
            Joint("CC_Base_L_Upperarm"),
            Joint("CC_Base_L_Forearm"),
            Joint("CC_Base_L_Hand"),
            Joint("CC_Base_R_Thigh"),
            Joint("CC_Base_R_Calf"),
            Joint("CC_Base_R_Foot"),
            Joint("CC_Base_R_ToeBase"),
            Joint("CC_Base_L_Thigh"),
            Joint("CC_Base_L_Calf"),
            Joint("CC_Base_L_Foot"),
            Joint("CC_Base_L_ToeBase"),
        ],
        head_origin: Joint("CC_Base_Head"),
        head_joint: "CC_Base_Head",
        t_head_cam: pose(
            [-0.059940, 0.631113, -0.773277, -0.012096],
            [0.0088, 0.1336, 0.1852],
        ),
    },
    RigSpec {
        rig: Rig::BandaiNamco,
        name: "Bandai Namco",
        units_m: 0.01,
        joints: [
            Joint("Neck"),
            Joint("UpperArm_R"),
            Joint("LowerArm_R"),
            Joint("Hand_R"),
            Joint("UpperArm_L"),
            Joint("LowerArm_L"),
            Joint("Hand_L"),
            Joint("UpperLeg_R"),
            Joint("LowerLeg_R"),
            Joint("Foot_R"),
            Joint("Toes_R"),
            Joint("UpperLeg_L"),
            Joint("LowerLeg_L"),
            Joint("Foot_L"),
            Joint("Toes_L"),
        ],
        head_origin: Joint("Head"),
        head_joint: "Head",
        t_head_cam: pose(
            [0.014271, -0.790932, 0.609613, -0.050939],
            [-0.0224, 0.0536, 0.2753],
        ),
    },
    RigSpec {
        rig: Rig::Rigify,
        name: "Blender Rigify metarig (ReActIdle)",
        units_m: 1.0,
        joints: [
            Joint("neck"),
            Joint("upper_arm.R"),
            Joint("forearm.R"),
            Joint("forearm.R:end"),
            Joint("upper_arm.L"),
            Joint("forearm.L"),
            Joint("forearm.L:end"),
            Joint("thigh.R"),
            Joint("shin.R"),
            Joint("foot.R"),
            Along("foot.R", "foot.R:end", 0.15),
            Joint("thigh.L"),
            Joint("shin.L"),
            Joint("foot.L"),
            Along("foot.L", "foot.L:end", 0.15),
        ],
        head_origin: Joint("face"),
        head_joint: "face",
        t_head_cam: pose(
            [-0.046927, 0.624705, -0.778676, -0.034711],
            [0.0274, 0.0964, 0.1721],
        ),
    },
    RigSpec {
        rig: Rig::DeepMimic,
        name: "DeepMimic humanoid3d",
        units_m: 1.0,
        joints: [
            Joint("neck"),
            Joint("right_shoulder"),
            Joint("right_elbow"),
            Joint("right_wrist"),
            Joint("left_shoulder"),
            Joint("left_elbow"),
            Joint("left_wrist"),
            Joint("right_hip"),
            Joint("right_knee"),
            Joint("right_ankle"),
            Local("right_ankle", DEEPMIMIC_TOE_M),
            Joint("left_hip"),
            Joint("left_knee"),
            Joint("left_ankle"),
            Local("left_ankle", DEEPMIMIC_TOE_M),
        ],
        head_origin: Local("neck", DEEPMIMIC_HEAD_M),
        head_joint: "neck",
        t_head_cam: pose(
            [0.007597, -0.718244, 0.695044, -0.031341],
            [-0.0122, 0.0398, 0.2259],
        ),
    },
];

/// The spec of a rig.
pub fn spec(rig: Rig) -> &'static RigSpec {
    RIGS.iter()
        .find(|s| s.rig == rig)
        .expect("every rig has a spec")
}

/// Recognises the rig by joint names. `Err` gives the closest rig and the joints it lacks.
pub fn detect(skel: &Skeleton) -> Result<&'static RigSpec, (&'static RigSpec, Vec<&'static str>)> {
    let mut best: Option<(&'static RigSpec, Vec<&'static str>)> = None;
    for s in &RIGS {
        let missing: Vec<&'static str> = s
            .required_joints()
            .into_iter()
            .filter(|n| skel.index(n).is_none())
            .collect();
        if missing.is_empty() {
            return Ok(s);
        }
        if best.as_ref().is_none_or(|(_, m)| missing.len() < m.len()) {
            best = Some((s, missing));
        }
    }
    Err(best.expect("RIGS is not empty"))
}

/// Plausible range of thigh + shin length of an adult, metres.
pub const LEG_LENGTH_RANGE_M: (f64, f64) = (0.55, 1.2);

/// Source units for a skeleton: the rig's default when the rest-pose leg (hip to knee to ankle
/// offsets) then measures 0.55..1.2 m, else the first of metres, centimetres, CMU units and
/// inches that does (bvh11's `scaled_131_01.bvh` is the 3dsMax rig already in metres). `None`
/// when none fits.
pub fn units_for(spec: &RigSpec, skel: &Skeleton) -> Option<f64> {
    let (hip, knee, ankle) = (spec.joints[7], spec.joints[8], spec.joints[9]);
    let idx = |p: Point| match p {
        Point::Joint(n) => skel.index(n),
        _ => None,
    };
    let leg = match (idx(hip), idx(knee), idx(ankle)) {
        (Some(h), Some(k), Some(a)) => {
            // Sum of offsets along the chain from the hip to the ankle.
            let chain_len = |from: usize, to: usize| {
                let mut len = 0.0;
                let mut j = to;
                while j != from {
                    len += skel.offsets[j].length();
                    match skel.parents[j] {
                        Some(p) => j = p,
                        None => return None,
                    }
                }
                Some(len)
            };
            chain_len(h, k)? + chain_len(k, a)?
        }
        _ => return Some(spec.units_m),
    };
    let ok = |u: f64| {
        let l = leg * u;
        l >= LEG_LENGTH_RANGE_M.0 && l <= LEG_LENGTH_RANGE_M.1
    };
    if ok(spec.units_m) {
        return Some(spec.units_m);
    }
    [1.0, 0.01, CMU_UNIT_M, 0.0254].into_iter().find(|&u| ok(u))
}

/// True when `name` is an End Site (`<joint>:end`).
pub fn is_end_site(name: &str) -> bool {
    name.ends_with(END_SITE_SUFFIX)
}

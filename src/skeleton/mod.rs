//! The 15-joint Mo2Cap2 skeleton: joint order, kinematic parents, bones, left-right symmetry,
//! and the standard pose and bone lengths of `mean3D`.
//!
//! The order and parents are those of Mo2Cap2 and the GlobalEgoMocap code: the root is the
//! neck and each hip hangs from the shoulder on its side (there is no pelvis joint).
//!
//! `mean3D` (GlobalEgoMocap, `mean3D.mat`, 3 x 15 f64, millimetres) is the mean 15-joint pose
//! in the egocentric camera frame. Its numbers are kept here as constants, in metres, read once
//! from the file by `egopose mean3d ../shared/data/fisheye_calib/globalegomocap/mean3D.mat`,
//! which reads the MAT file and checks it against these constants. The file itself is an
//! unlicensed academic release and is not shipped; the 45 numbers are kept as facts about it.
//! Bone lengths of a mean pose are shorter than a person's (averaging joint positions over poses
//! shrinks the distances between them, e.g. forearm 0.145 m, shin 0.316 m); they are the
//! paper's "standard skeleton" for BA-MPJPE all the same.

/// Number of joints: the hal's (the wire carries 15), the one joint count of the crate
/// (`local::J` and `prior::window::J` are this constant by a short name).
pub const NUM_JOINTS: usize = egopose_hal::NUM_JOINTS;
/// Number of bones (every joint but the root has one, to its parent).
pub const NUM_BONES: usize = NUM_JOINTS - 1;

/// The Mo2Cap2 joints, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Joint {
    Neck = 0,
    RShoulder = 1,
    RElbow = 2,
    RWrist = 3,
    LShoulder = 4,
    LElbow = 5,
    LWrist = 6,
    RHip = 7,
    RKnee = 8,
    RAnkle = 9,
    RToe = 10,
    LHip = 11,
    LKnee = 12,
    LAnkle = 13,
    LToe = 14,
}

impl Joint {
    /// All joints in order.
    pub const ALL: [Joint; NUM_JOINTS] = [
        Joint::Neck,
        Joint::RShoulder,
        Joint::RElbow,
        Joint::RWrist,
        Joint::LShoulder,
        Joint::LElbow,
        Joint::LWrist,
        Joint::RHip,
        Joint::RKnee,
        Joint::RAnkle,
        Joint::RToe,
        Joint::LHip,
        Joint::LKnee,
        Joint::LAnkle,
        Joint::LToe,
    ];

    /// The index of this joint in every 15-joint array.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The joint with index `i`, if any.
    pub const fn from_index(i: usize) -> Option<Joint> {
        if i < NUM_JOINTS {
            Some(Joint::ALL[i])
        } else {
            None
        }
    }

    /// Short snake-case name (`neck`, `r_shoulder`, ...), as used in files.
    pub const fn name(self) -> &'static str {
        NAMES[self as usize]
    }

    /// The kinematic parent (the neck is its own parent).
    pub const fn parent(self) -> Joint {
        Joint::ALL[PARENTS[self as usize]]
    }

    /// The same joint on the other side (the neck maps to itself).
    pub const fn mirror(self) -> Joint {
        Joint::ALL[MIRROR[self as usize]]
    }

    /// True for the hips, knees, ankles and toes.
    pub const fn is_lower_body(self) -> bool {
        (self as usize) >= Joint::RHip as usize
    }
}

/// Joint names in order.
pub const NAMES: [&str; NUM_JOINTS] = [
    "neck",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_hip",
    "r_knee",
    "r_ankle",
    "r_toe",
    "l_hip",
    "l_knee",
    "l_ankle",
    "l_toe",
];

/// Kinematic parent of each joint (Mo2Cap2 / GlobalEgoMocap); the root (neck) is its own parent.
pub const PARENTS: [usize; NUM_JOINTS] = [0, 0, 1, 2, 0, 4, 5, 1, 7, 8, 9, 4, 11, 12, 13];

/// Left-right mirror: the index of the same joint on the other side.
pub const MIRROR: [usize; NUM_JOINTS] = [0, 4, 5, 6, 1, 2, 3, 11, 12, 13, 14, 7, 8, 9, 10];

/// Bones as `(parent, child)` pairs; bone `b` ends at joint `b + 1`.
pub const BONES: [(usize, usize); NUM_BONES] = {
    let mut b = [(0, 0); NUM_BONES];
    let mut j = 1;
    while j < NUM_JOINTS {
        b[j - 1] = (PARENTS[j], j);
        j += 1;
    }
    b
};

/// The foot joints used for contact and foot-skate measures: ankles and toes.
pub const FEET: [usize; 4] = [
    Joint::RAnkle as usize,
    Joint::RToe as usize,
    Joint::LAnkle as usize,
    Joint::LToe as usize,
];

/// `mean3D` of GlobalEgoMocap in the egocentric camera frame, metres (the file's millimetres
/// divided by 1000, f64 values rounded to f32). +z along the optical axis down the body, +y
/// towards the wearer, +x to the wearer's right.
pub const MEAN3D_CAM: [[f32; 3]; NUM_JOINTS] = [
    [0.006_124_548, 0.233_908_13, 0.176_251_76],
    [0.145_977_61, 0.232_608_24, 0.220_731_13],
    [0.258_720_83, 0.188_184_94, 0.404_398_36],
    [0.281_275_55, 0.072_791_36, 0.488_379_88],
    [-0.130_587_58, 0.239_165_65, 0.232_024_33],
    [-0.217_636_63, 0.203_688_25, 0.436_148_42],
    [-0.234_478_18, 0.091_058_89, 0.529_222_55],
    [0.122_573_91, 0.239_958_56, 0.675_050_7],
    [0.157_990_32, 0.133_013_98, 1.019_178_3],
    [0.172_098_8, 0.176_200_99, 1.331_949_4],
    [0.215_333_57, 0.037_421_65, 1.391_750_7],
    [-0.052_157_504, 0.243_046_18, 0.683_675_1],
    [-0.059_095_975, 0.149_382_53, 1.037_583_6],
    [-0.036_187_174, 0.180_444_82, 1.353_007_7],
    [-0.080_102_65, 0.044_797_21, 1.407_874_6],
];

/// Standard bone lengths (metres), bone `b` from `PARENTS[b + 1]` to joint `b + 1`, measured on
/// [`MEAN3D_CAM`] (f64 from the file, rounded to f32).
pub const MEAN3D_BONE_LENGTHS: [f32; NUM_BONES] = [
    0.146_761_65,
    0.220_041_17,
    0.144_489_75,
    0.147_744_47,
    0.224_728_34,
    0.147_077_55,
    0.454_981_33,
    0.362_098_5,
    0.316_053_62,
    0.157_178_73,
    0.458_426_4,
    0.366_158_8,
    0.317_776_66,
    0.152_771_81,
];

/// Bone lengths of a 15-joint pose, in the order of [`BONES`].
pub fn bone_lengths(joints: &[[f32; 3]; NUM_JOINTS]) -> [f32; NUM_BONES] {
    let mut out = [0.0; NUM_BONES];
    for (b, &(p, c)) in BONES.iter().enumerate() {
        let d = [
            joints[c][0] - joints[p][0],
            joints[c][1] - joints[p][1],
            joints[c][2] - joints[p][2],
        ];
        out[b] = libm::sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_form_a_tree_rooted_at_the_neck() {
        assert_eq!(PARENTS[0], 0);
        for (j, &p) in PARENTS.iter().enumerate().skip(1) {
            // Parents come before children, so one forward pass visits a parent first.
            assert!(p < j, "joint {j} has parent {p}");
        }
        assert_eq!(Joint::RHip.parent(), Joint::RShoulder);
        assert_eq!(Joint::LHip.parent(), Joint::LShoulder);
        assert_eq!(Joint::LToe.parent(), Joint::LAnkle);
    }

    #[test]
    fn mirror_is_an_involution_that_keeps_the_tree() {
        for j in 0..NUM_JOINTS {
            assert_eq!(MIRROR[MIRROR[j]], j);
            assert_eq!(PARENTS[MIRROR[j]], MIRROR[PARENTS[j]]);
        }
        for j in Joint::ALL {
            let m = j.mirror();
            if j != Joint::Neck {
                assert_ne!(j, m);
                assert_eq!(&j.name()[1..], &m.name()[1..]);
            }
            assert_eq!(j.is_lower_body(), m.is_lower_body());
        }
    }

    #[test]
    fn bone_length_constants_are_the_lengths_of_mean3d() {
        let l = bone_lengths(&MEAN3D_CAM);
        for b in 0..NUM_BONES {
            assert!((l[b] - MEAN3D_BONE_LENGTHS[b]).abs() < 1e-6, "bone {b}");
        }
        // The facts PROVENANCE.md states about mean3D: forearm ~0.145 m, shin ~0.316 m,
        // shoulder width ~0.28 m, hip width ~0.175 m.
        assert!((MEAN3D_BONE_LENGTHS[Joint::RWrist as usize - 1] - 0.1445).abs() < 1e-3);
        assert!((MEAN3D_BONE_LENGTHS[Joint::RAnkle as usize - 1] - 0.316).abs() < 1e-3);
        let d = |a: Joint, b: Joint| {
            let (p, q) = (MEAN3D_CAM[a as usize], MEAN3D_CAM[b as usize]);
            libm::sqrtf((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
        };
        assert!((d(Joint::RShoulder, Joint::LShoulder) - 0.28).abs() < 0.01);
        assert!((d(Joint::RHip, Joint::LHip) - 0.175).abs() < 0.01);
    }

    #[test]
    fn mean3d_lies_down_the_optical_axis_behind_it() {
        // Feet are farthest along +z; the body sits at y ~ +0.23 m; right joints at +x.
        for j in Joint::ALL {
            let p = MEAN3D_CAM[j as usize];
            assert!(p[2] > 0.15, "{j:?} in front of the camera");
        }
        assert!(MEAN3D_CAM[Joint::RToe as usize][2] > MEAN3D_CAM[Joint::RKnee as usize][2]);
        assert!(MEAN3D_CAM[Joint::RShoulder as usize][0] > 0.0);
        assert!(MEAN3D_CAM[Joint::LShoulder as usize][0] < 0.0);
    }
}

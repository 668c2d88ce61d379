use super::*;
use crate::skeleton::{Joint, MEAN3D_CAM};

/// A world pose: `mean3D` carried from the camera frame into a world frame by a camera that
/// looks forward and down, plus a pose-dependent bend of the limbs.
fn world_pose(yaw: f32, bend: f32) -> ([[f32; 3]; NUM_JOINTS], Quat) {
    // R_world_cam: the camera frame's axes in the world (z up), head facing +y then yawed.
    let head = Mat3::from_cols(Vec3::X, Vec3::Y, Vec3::Z);
    let r_cam = Quat::from_rotation_z(yaw) * Quat::from_mat3(&(head * cam_to_head().transpose()));
    let mut j = [[0.0; 3]; NUM_JOINTS];
    for (k, p) in MEAN3D_CAM.iter().enumerate() {
        let v = r_cam * Vec3::from(*p) + Vec3::new(1.0, 2.0, 1.6);
        j[k] = v.into();
    }
    // Bend the right elbow and the left knee by `bend` about their parents' hinge-ish axes.
    let rot_about = |j: &mut [[f32; 3]; NUM_JOINTS], pivot: Joint, ends: &[Joint], q: Quat| {
        let c = Vec3::from(j[pivot.index()]);
        for e in ends {
            j[e.index()] = (c + q * (Vec3::from(j[e.index()]) - c)).into();
        }
    };
    rot_about(
        &mut j,
        Joint::RElbow,
        &[Joint::RWrist],
        Quat::from_rotation_z(bend),
    );
    rot_about(
        &mut j,
        Joint::LKnee,
        &[Joint::LAnkle, Joint::LToe],
        Quat::from_rotation_x(-bend),
    );
    (j, r_cam)
}

fn angle(a: Vec3, b: Vec3) -> f32 {
    a.normalize()
        .dot(b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn mean3d_proportions_constant_matches_the_constants_of_the_skeleton() {
    let m = Proportions::mean3d().to_array();
    let c = MEAN3D_PROPORTIONS.to_array();
    for (a, b) in m.iter().zip(c) {
        assert!((a - b).abs() < 1e-6, "{m:?} vs {c:?}");
    }
}

#[test]
fn forward_kinematics_reproduces_the_limb_directions_the_neck_and_the_hips() {
    let limbs = [
        (Bone::LeftUpperArm, Joint::LShoulder, Joint::LElbow),
        (Bone::LeftLowerArm, Joint::LElbow, Joint::LWrist),
        (Bone::RightUpperArm, Joint::RShoulder, Joint::RElbow),
        (Bone::RightLowerArm, Joint::RElbow, Joint::RWrist),
        (Bone::LeftUpperLeg, Joint::LHip, Joint::LKnee),
        (Bone::LeftLowerLeg, Joint::LKnee, Joint::LAnkle),
        (Bone::LeftFoot, Joint::LAnkle, Joint::LToe),
        (Bone::RightUpperLeg, Joint::RHip, Joint::RKnee),
        (Bone::RightLowerLeg, Joint::RKnee, Joint::RAnkle),
        (Bone::RightFoot, Joint::RAnkle, Joint::RToe),
    ];
    for (yaw, bend) in [(0.0, 0.0), (1.0, 0.4), (-2.5, 1.2), (3.0, 0.05)] {
        let (j, cam) = world_pose(yaw, bend);
        let props = Proportions::from_joints(&j);
        let off = rest_offsets(&props);
        let pose = BodyPose::from_joints(&j, Some(cam));
        let fk = pose.joint_positions(&off);
        for q in pose.world.iter().chain(&pose.local) {
            assert!((q.length() - 1.0).abs() < 1e-5);
        }
        let jp = |k: Joint| Vec3::from(j[k.index()]);
        for (bone, a, b) in limbs {
            let child = Bone::ALL[bone.index() + 1];
            let got = fk[child.index()] - fk[bone.index()];
            let a_deg = angle(got, jp(b) - jp(a));
            assert!(
                a_deg < 0.05,
                "{bone:?} at yaw {yaw} bend {bend}: {a_deg} deg"
            );
        }
        let hips = (jp(Joint::LHip) + jp(Joint::RHip)) * 0.5;
        assert!(fk[0].distance(hips) < 1e-6);
        // The spine chain ends on the measured neck.
        assert!(fk[Bone::Neck.index()].distance(jp(Joint::Neck)) < 1e-4);
        // The head follows the camera: rest forward is the camera's forward-level axis.
        let head_fwd = pose.world[Bone::Head.index()] * Vec3::Y;
        let cam_fwd = cam * (cam_to_head() * Vec3::Y);
        assert!(angle(head_fwd, cam_fwd) < 0.05);
    }
}

#[test]
fn mean3d_stands_upright_and_faces_along_the_camera() {
    let r = cam_to_head();
    // The camera looks down the body: with the head level, its optical axis points down (the
    // head's up is about -z in the camera frame) and the head faces away from the chest
    // (about -y, +y being towards the body).
    assert!((r * Vec3::Z).z < -0.9, "{:?}", r * Vec3::Z);
    assert!((r * Vec3::Y).y < -0.9, "{:?}", r * Vec3::Y);
    let (j, cam) = world_pose(0.0, 0.0);
    let pose = BodyPose::from_joints(&j, Some(cam));
    // The hips of mean3D, with the head level and facing +y: upright, facing +y.
    let hips = pose.world[0];
    assert!(angle(hips * Vec3::Z, Vec3::Z) < 1e-3);
    assert!(
        angle(hips * Vec3::Y, Vec3::Y) < 15.0,
        "{:?}",
        hips * Vec3::Y
    );
}

#[test]
fn a_straight_limb_takes_its_twist_from_the_parent() {
    let (mut j, cam) = world_pose(0.7, 0.0);
    // Straighten the right arm exactly.
    let (s, e) = (
        Vec3::from(j[Joint::RShoulder.index()]),
        Vec3::from(j[Joint::RElbow.index()]),
    );
    j[Joint::RWrist.index()] = (e + (e - s) * 0.6).into();
    let pose = BodyPose::from_joints(&j, Some(cam));
    let local = pose.local[Bone::RightLowerArm.index()];
    assert!(local.angle_between(Quat::IDENTITY) < 1e-3, "{local:?}");
    for q in pose.world {
        assert!(q.is_finite() && (q.length() - 1.0).abs() < 1e-5);
    }
}

#[test]
fn proportions_are_estimated_and_changes_counted_once_they_settle() {
    let (j, _) = world_pose(0.3, 0.2);
    // A wearer 10 % taller than mean3D.
    let hips = Vec3::from(j[Joint::LHip.index()]);
    let tall = j.map(|p| (hips + (Vec3::from(p) - hips) * 1.1).into());
    let mut est = ProportionEstimator::new();
    let start = est.proportions().to_array();
    for (a, b) in start.iter().zip(Proportions::mean3d().to_array()) {
        assert!((a - b).abs() < 1e-6);
    }
    let conf = [0.9; NUM_JOINTS];
    let mut changed = 0;
    for _ in 0..100 {
        changed += est.update(&tall, &conf) as u32;
    }
    assert_eq!((changed, est.changes()), (1, 1));
    let want = Proportions::from_joints(&tall);
    assert!((est.proportions().thigh - want.thigh).abs() < 1e-5);
    // Unconfident or non-finite frames do not count.
    let mut low = conf;
    low[3] = 0.1;
    let mut bad = tall;
    bad[0][1] = f32::NAN;
    let before = *est.proportions();
    for _ in 0..100 {
        assert!(!est.update(&j, &low));
        assert!(!est.update(&bad, &conf));
    }
    assert_eq!(est.proportions(), &before);
}

#[test]
fn an_all_zero_pose_gives_finite_rotations() {
    // Invalid records before the first valid one carry zero joints.
    let pose = BodyPose::from_joints(&[[0.0; 3]; NUM_JOINTS], None);
    for q in pose.world.iter().chain(&pose.local) {
        assert!(q.is_finite() && (q.length() - 1.0).abs() < 1e-5, "{q:?}");
    }
}

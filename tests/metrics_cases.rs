//! The metrics at their hard cases, with answers known analytically: what each alignment
//! removes and what it must keep.

use egopose::geometry::Similarity;
use egopose::metrics::{
    MetricError, Pose, Side, ba_mpjpe, global_mpjpe, global_window, mpjpe, pa_mpjpe, retarget,
};
use egopose::skeleton::{MEAN3D_BONE_LENGTHS, MEAN3D_CAM, MIRROR, NUM_JOINTS, PARENTS};
use glam::{DMat3, DQuat, DVec3};

fn to_pose(p: [DVec3; NUM_JOINTS]) -> Pose {
    p.map(|q| [q.x as f32, q.y as f32, q.z as f32])
}

fn pts(p: &Pose) -> [DVec3; NUM_JOINTS] {
    p.map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
}

/// A moving, bending sequence: mean3D with its limbs swung a little differently each frame.
fn sequence(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.1;
            let base = pts(&MEAN3D_CAM);
            let mut out = base;
            for j in 1..NUM_JOINTS {
                let p = PARENTS[j];
                let q = DQuat::from_euler(
                    glam::EulerRot::XYZ,
                    0.3 * (t + j as f64).sin(),
                    0.2 * (1.7 * t).cos(),
                    0.0,
                );
                out[j] = out[p] + q * (base[j] - base[p]);
            }
            let drift = DVec3::new(0.3 * t, 0.05 * t * t, 0.0);
            to_pose(out.map(|x| x + drift))
        })
        .collect()
}

fn apply(t: &Similarity, pose: &Pose) -> Pose {
    to_pose(pts(pose).map(|p| t.apply(p)))
}

fn sim(scale: f64, axis: DVec3, angle: f64, tr: DVec3) -> Similarity {
    Similarity {
        scale,
        rotation: DMat3::from_quat(DQuat::from_axis_angle(axis.normalize(), angle)),
        translation: tr,
    }
}

// f32 storage of the transformed poses leaves ~1e-7 m of rounding.
const EPS: f64 = 1e-6;

#[test]
fn one_similarity_for_the_whole_sequence_is_removed_by_pa_ba_and_global_not_by_mpjpe() {
    let gt = sequence(130);
    let t = sim(
        1.35,
        DVec3::new(0.2, 1.0, -0.4),
        2.5,
        DVec3::new(3.0, -1.0, 0.7),
    );
    let pred: Vec<Pose> = gt.iter().map(|p| apply(&t, p)).collect();
    assert!(pa_mpjpe(&pred, &gt).unwrap() < EPS);
    assert!(ba_mpjpe(&pred, &gt).unwrap() < EPS);
    assert!(global_mpjpe(&pred, &gt, 100).unwrap() < EPS);
    assert!(global_mpjpe(&pred, &gt, 1).unwrap() < EPS);
    assert!(mpjpe(&pred, &gt).unwrap() > 1.0);
}

#[test]
fn a_constant_offset_is_exactly_the_mpjpe() {
    let gt = sequence(40);
    let off = DVec3::new(0.03, -0.04, 0.12); // |off| = 0.13 m
    let pred: Vec<Pose> = gt
        .iter()
        .map(|p| to_pose(pts(p).map(|q| q + off)))
        .collect();
    let e = mpjpe(&pred, &gt).unwrap();
    assert!((e - 0.13).abs() < EPS, "{e}");
    assert!(pa_mpjpe(&pred, &gt).unwrap() < EPS);
    assert!(global_mpjpe(&pred, &gt, 100).unwrap() < EPS);
}

#[test]
fn a_different_similarity_per_frame_is_removed_by_pa_but_not_by_global() {
    let gt = sequence(100);
    let pred: Vec<Pose> = gt
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = i as f64;
            apply(
                &sim(
                    1.0 + 0.01 * k,
                    DVec3::new(k.sin(), 1.0, 0.3),
                    0.02 * k,
                    DVec3::new(0.0, 0.01 * k, 0.0),
                ),
                p,
            )
        })
        .collect();
    assert!(pa_mpjpe(&pred, &gt).unwrap() < EPS);
    let g = global_mpjpe(&pred, &gt, 100).unwrap();
    assert!(g > 0.05, "{g}");
    // With one-frame windows Global MPJPE is PA-MPJPE.
    assert!(global_mpjpe(&pred, &gt, 1).unwrap() < EPS);
}

#[test]
fn a_mirror_image_is_not_undone_by_a_rotation() {
    let gt = sequence(10);
    // Reflect in the sagittal plane x = x_neck, keeping the labels: right joints land on the left.
    let pred: Vec<Pose> = gt
        .iter()
        .map(|p| {
            let x0 = p[0][0];
            p.map(|q| [2.0 * x0 - q[0], q[1], q[2]])
        })
        .collect();
    let pa = pa_mpjpe(&pred, &gt).unwrap();
    assert!(pa > 0.05, "a reflection must keep an error, got {pa}");
    // A left-right symmetric body: its mirror image is the same point set with left and right
    // labels swapped. Relabelled, the mirror is the truth again (PA 0); with the labels kept,
    // no rotation undoes it (the body is not planar), so PA stays well above zero.
    let mut sym = MEAN3D_CAM;
    sym[0][0] = 0.0;
    for j in [1, 2, 3, 7, 8, 9, 10] {
        sym[MIRROR[j]] = [-sym[j][0], sym[j][1], sym[j][2]];
    }
    let mirrored = sym.map(|q| [-q[0], q[1], q[2]]);
    let relabelled: Pose = core::array::from_fn(|j| mirrored[MIRROR[j]]);
    assert!(pa_mpjpe(&[relabelled], &[sym]).unwrap() < EPS);
    let pa_sym = pa_mpjpe(&[mirrored], &[sym]).unwrap();
    assert!(pa_sym > 0.03, "{pa_sym}");
    assert!(ba_mpjpe(&pred, &gt).unwrap() > 0.05);
}

#[test]
fn different_bone_lengths_with_the_same_directions_give_zero_ba() {
    let gt = sequence(20);
    // Every bone scaled by its own factor (0.7 .. 1.4), directions kept: not a similarity.
    let pred: Vec<Pose> = gt
        .iter()
        .map(|p| {
            let g = pts(p);
            let mut out = g;
            for j in 1..NUM_JOINTS {
                let f = 0.7 + 0.05 * j as f64;
                out[j] = out[PARENTS[j]] + (g[j] - g[PARENTS[j]]) * f;
            }
            to_pose(out.map(|x| x + DVec3::new(0.2, 0.0, 0.0)))
        })
        .collect();
    assert!(pa_mpjpe(&pred, &gt).unwrap() > 0.01);
    assert!(ba_mpjpe(&pred, &gt).unwrap() < EPS);
    // The re-targeted pose has the standard lengths exactly and the original root.
    let r = retarget(&pred[3], &MEAN3D_BONE_LENGTHS, Side::Pred, 3).unwrap();
    for j in 1..NUM_JOINTS {
        let l = (r[j] - r[PARENTS[j]]).length();
        assert!(
            (l - MEAN3D_BONE_LENGTHS[j - 1] as f64).abs() < 1e-9,
            "bone {j}"
        );
    }
    assert_eq!(r[0], pts(&pred[3])[0]);
}

#[test]
fn windows_split_at_their_boundary_and_the_tail_is_aligned_alone() {
    let gt = sequence(130);
    // Frames 0..100 one similarity, 100..130 another: zero with 100-frame windows (the tail is
    // its own window), not zero once a window straddles the jump.
    let a = sim(1.1, DVec3::Z, 0.4, DVec3::new(1.0, 0.0, 0.0));
    let b = sim(0.9, DVec3::X, -0.8, DVec3::new(0.0, 2.0, 0.0));
    let pred: Vec<Pose> = gt
        .iter()
        .enumerate()
        .map(|(i, p)| apply(if i < 100 { &a } else { &b }, p))
        .collect();
    assert!(global_mpjpe(&pred, &gt, 100).unwrap() < EPS);
    assert!(global_mpjpe(&pred, &gt, 50).unwrap() < EPS);
    assert!(global_mpjpe(&pred, &gt, 130).unwrap() > 0.05);
    assert!(global_mpjpe(&pred, &gt, 60).unwrap() > 0.01);

    // The result weighs each window by its frames: exact first window, noisy 30-frame tail.
    let mut noisy = gt.clone();
    for (i, p) in noisy.iter_mut().enumerate().skip(100) {
        for (j, q) in p.iter_mut().enumerate() {
            q[0] += 0.02 * ((i * 7 + j * 3) as f32).sin();
            q[2] += 0.03 * ((i * 5 + j) as f32).cos();
        }
    }
    let tail = global_window(&noisy[100..], &gt[100..], 100).unwrap().1;
    assert!(tail > 0.005);
    let whole = global_mpjpe(&noisy, &gt, 100).unwrap();
    assert!(
        (whole - tail * 30.0 / 130.0).abs() < 1e-12,
        "{whole} vs {tail}"
    );
}

#[test]
fn degenerate_and_bad_input_are_errors() {
    let gt = sequence(5);
    let mut pred = gt.clone();
    pred[3] = [[0.5; 3]; NUM_JOINTS];
    assert_eq!(
        pa_mpjpe(&pred, &gt),
        Err(MetricError::DegeneratePrediction { frame: 3 })
    );
    // MPJPE needs no alignment: still defined.
    assert!(mpjpe(&pred, &gt).unwrap().is_finite());
    let mut pred = gt.clone();
    pred[2][8] = pred[2][7]; // r_knee on r_hip
    assert_eq!(
        ba_mpjpe(&pred, &gt),
        Err(MetricError::ZeroLengthBone {
            side: Side::Pred,
            frame: 2,
            joint: 8
        })
    );
    assert_eq!(
        MetricError::ZeroLengthBone {
            side: Side::Pred,
            frame: 2,
            joint: 8
        }
        .to_string(),
        "prediction frame 2: bone r_hip -> r_knee has zero length"
    );
    assert_eq!(
        global_mpjpe(&gt, &gt[..4], 100),
        Err(MetricError::LengthMismatch { pred: 5, gt: 4 })
    );
    assert_eq!(global_mpjpe(&[], &[], 100), Err(MetricError::Empty));
    // A whole window collapsed to one point.
    let flat = vec![[[1.0f32; 3]; NUM_JOINTS]; 5];
    assert_eq!(
        global_mpjpe(&flat, &gt, 2),
        Err(MetricError::DegeneratePrediction { frame: 0 })
    );
}

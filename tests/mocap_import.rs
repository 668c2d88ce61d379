//! The import pipeline on the bundled clips: world frame, floor, rates, DeepMimic, and the
//! head-mounted camera.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

use egopose::skeleton::{FEET, Joint, MEAN3D_CAM, NUM_JOINTS};
use egopose::tools::mocap::deepmimic::{self, HUMANOID3D};
use egopose::tools::mocap::head_camera::{fit_head_camera, mean_pose_in_head};
use egopose::tools::mocap::rig::{self, Rig};
use egopose::tools::mocap::{Clip, ImportOptions, import_motion, import_path};
use glam::DVec3;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mocap")
        .join(name)
}

fn v(p: [f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

const CLIPS: [(&str, Rig); 5] = [
    ("cmu_01_01_cgspeed_10s.bvh", Rig::CgspeedMotionBuilder),
    ("cmu_001_01_cc3_10s.bvh", Rig::Cc3),
    ("cmu_131_01_bvh11.bvh", Rig::Cgspeed3dsMax),
    ("humanoid3d_walk.txt", Rig::DeepMimic),
    ("humanoid3d_run.txt", Rig::DeepMimic),
];

fn import(name: &str) -> Clip {
    import_path(&data(name), &ImportOptions::default()).unwrap()
}

#[test]
fn every_bundled_clip_stands_upright_in_a_right_handed_z_up_world_on_its_floor() {
    for (name, rig) in CLIPS {
        let c = import(name);
        assert_eq!(c.rig, rig, "{name}");
        let mut lows: Vec<f64> = Vec::new();
        let (mut handed, mut up) = (0.0, 0usize);
        for f in &c.frames {
            let j = f.joints_world.map(v);
            let hips = (j[Joint::RHip as usize] + j[Joint::LHip as usize]) * 0.5;
            if j[0].z > hips.z
                && hips.z > j[Joint::RAnkle as usize].z.min(j[Joint::LAnkle as usize].z)
            {
                up += 1;
            }
            // Handedness: left x up points forward (the way the toes point from the ankles).
            let left = j[Joint::LShoulder as usize] - j[Joint::RShoulder as usize];
            let fwd = (j[Joint::RToe as usize] - j[Joint::RAnkle as usize])
                + (j[Joint::LToe as usize] - j[Joint::LAnkle as usize]);
            handed += left.cross(j[0] - hips).dot(fwd).signum();
            lows.push(FEET.iter().map(|&k| j[k].z).fold(f64::INFINITY, f64::min));
        }
        let n = c.frames.len() as f64;
        assert!(up as f64 > 0.9 * n, "{name}: upright in {up} of {n} frames");
        assert!(
            handed > 0.8 * n,
            "{name}: left-right mirrored ({handed} of {n})"
        );
        // Floor: the 5th percentile of the lowest foot joint is z = 0; nothing sinks far below.
        lows.sort_by(f64::total_cmp);
        let p5 = lows[((lows.len() - 1) as f64 * 0.05).round() as usize];
        assert!(p5.abs() < 1e-6, "{name}: p5 {p5}");
        assert!(lows[0] > -0.05, "{name}: a foot at {} m", lows[0]);
        // Height: the head pivot of an adult, in metres (units are right).
        let h = c.median_head_height_m();
        assert!((1.2..1.8).contains(&h), "{name}: head pivot at {h} m");
        // The output frame has the requested rate.
        for w in c.frames.windows(2) {
            assert!((w[1].t_s - w[0].t_s - 0.04).abs() < 1e-9);
        }
    }
}

#[test]
fn rates_frame_counts_and_the_source_rate_override() {
    // cgspeed: 1201 frames at 120 fps, the T-pose dropped: 1199 / 120 s = 9.992 s -> 250
    // frames at 25 fps (a 4.8 ratio, not an integer).
    let c = import("cmu_01_01_cgspeed_10s.bvh");
    assert!(c.dropped_tpose);
    assert_eq!((c.source_frames, c.frames.len()), (1201, 250));
    // CC3 at 60 fps: 599 / 60 s -> 250 frames; read as 30 fps it lasts twice as long.
    let c = import("cmu_001_01_cc3_10s.bvh");
    assert!(!c.dropped_tpose, "CC3 frame 0 is motion, not a T-pose");
    assert_eq!(c.frames.len(), 250);
    // The header's frame time is 0.016667 s, not 1/60; say 60 exactly to compare with 30.
    let c = import_path(
        &data("cmu_001_01_cc3_10s.bvh"),
        &ImportOptions {
            source_fps: Some(60.0),
            ..Default::default()
        },
    )
    .unwrap();
    let slow = import_path(
        &data("cmu_001_01_cc3_10s.bvh"),
        &ImportOptions {
            source_fps: Some(30.0),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(slow.frames.len(), 500);
    assert!((slow.source_fps - 30.0).abs() < 1e-9);
    // Played at half speed, frame 2k of the slow import is frame k of the normal one.
    for k in [0, 37, 120, 249] {
        let (a, b) = (&c.frames[k], &slow.frames[2 * k]);
        let d = (0..NUM_JOINTS)
            .map(|j| {
                let mut p = v(a.joints_world[j]);
                let mut q = v(b.joints_world[j]);
                p.z += c.floor_offset_m;
                q.z += slow.floor_offset_m;
                p.distance(q)
            })
            .fold(0.0, f64::max);
        assert!(d < 1e-5, "frame {k}: {d}");
    }
    // At output times that hit a source frame, resampling returns that frame: 0.2 s is frame
    // 24 at 120 fps and frame 5 at 25 fps.
    let fine = import_path(
        &data("cmu_01_01_cgspeed_10s.bvh"),
        &ImportOptions {
            fps: 120.0,
            ..Default::default()
        },
    )
    .unwrap();
    let c25 = import("cmu_01_01_cgspeed_10s.bvh");
    for j in 0..NUM_JOINTS {
        let mut p = v(fine.frames[24].joints_world[j]);
        let mut q = v(c25.frames[5].joints_world[j]);
        p.z += fine.floor_offset_m;
        q.z += c25.floor_offset_m;
        assert!(p.distance(q) < 1e-5, "joint {j}");
    }
    // Between source frames it interpolates: 0.04 s lies between 120 fps frames 4 and 5
    // exactly at frame 4.8; the result is close to both neighbours (the motion is smooth)
    // and not equal to either.
    let mid = v(c25.frames[1].joints_world[Joint::RWrist as usize]);
    let f4 = v(fine.frames[4].joints_world[Joint::RWrist as usize]);
    let f5 = v(fine.frames[5].joints_world[Joint::RWrist as usize]);
    let shift = fine.floor_offset_m - c25.floor_offset_m;
    let (f4, f5) = (f4 + DVec3::Z * shift, f5 + DVec3::Z * shift);
    assert!(mid.distance(f4) < f4.distance(f5) * 1.01 && mid.distance(f5) < f4.distance(f5));
    // DeepMimic: 39 keyframes of 1/30 s -> 38/30 s -> 32 frames; dt read as 1/15 doubles it.
    let text = std::fs::read_to_string(data("humanoid3d_walk.txt")).unwrap();
    let m = deepmimic::parse_motion(&text, "walk", Some(1.0 / 15.0)).unwrap();
    let c = import_motion(m, "walk", &ImportOptions::default()).unwrap();
    assert_eq!(c.frames.len(), 64);
}

#[test]
fn units_are_recognised_from_the_leg_length() {
    // bvh11's 131_01 in CMU units; the same clip scaled to metres would read 1 m per unit.
    let (m, _) = egopose::tools::mocap::bvh::read_bvh(&data("cmu_131_01_bvh11.bvh")).unwrap();
    let spec = rig::spec(Rig::Cgspeed3dsMax);
    assert_eq!(rig::units_for(spec, &m.skeleton), Some(rig::CMU_UNIT_M));
    let mut scaled = m.skeleton.clone();
    for o in &mut scaled.offsets {
        *o *= rig::CMU_UNIT_M;
    }
    assert_eq!(rig::units_for(spec, &scaled), Some(1.0));
    for o in &mut scaled.offsets {
        *o *= 1e-3;
    }
    assert_eq!(
        rig::units_for(spec, &scaled),
        None,
        "a 1 mm leg fits no unit"
    );
}

#[test]
fn deepmimic_skeleton_matches_the_character_file_and_joints_bend_the_right_way() {
    let text = std::fs::read_to_string(data("humanoid3d.txt")).unwrap();
    let s = deepmimic::parse_skeleton(&text, "humanoid3d.txt").unwrap();
    assert_eq!(s, deepmimic::humanoid3d());
    assert_eq!(s.len(), HUMANOID3D.len());
    // One keyframe: identity everywhere, right knee -90 deg, right elbow +90 deg.
    let mut fr = vec![0.0; 44];
    fr[0] = 1.0 / 30.0;
    fr[2] = 1.0; // root height
    for k in [4, 8, 12, 16, 21, 25, 30, 35, 39] {
        fr[k] = 1.0; // w of each quaternion
    }
    fr[20] = -std::f64::consts::FRAC_PI_2; // right knee
    fr[29] = std::f64::consts::FRAC_PI_2; // right elbow
    let json = |frames: &[Vec<f64>]| {
        format!(
            "{{\"Loop\": \"none\", \"Frames\": {}}}",
            serde_json::to_string(frames).unwrap()
        )
    };
    let m = deepmimic::parse_motion(&json(&[fr.clone(), fr.clone()]), "bend", None).unwrap();
    let mut w = egopose::tools::mocap::motion::WorldPose::default();
    m.fk(0, &mut w);
    let ix = |n: &str| m.skeleton.index(n).unwrap();
    // Facing +x: the shin swings backwards (-x), the forearm forwards (+x).
    let shin = w.positions[ix("right_ankle")] - w.positions[ix("right_knee")];
    assert!(
        shin.abs_diff_eq(DVec3::new(-0.40987, 0.0, 0.0), 1e-9),
        "{shin}"
    );
    let fore = w.positions[ix("right_wrist")] - w.positions[ix("right_elbow")];
    assert!(
        fore.abs_diff_eq(DVec3::new(0.258947, 0.0, 0.0), 1e-9),
        "{fore}"
    );
    // Errors: a short keyframe, a non-unit quaternion, no frames.
    let mut short = fr.clone();
    short.pop();
    let e = deepmimic::parse_motion(&json(&[fr.clone(), short]), "short.txt", None).unwrap_err();
    assert!(
        e.to_string()
            .contains("short.txt: frame 1: 43 numbers, expected 44"),
        "{e}"
    );
    let mut bad = fr.clone();
    bad[8] = 3.0;
    let e = deepmimic::parse_motion(&json(&[bad]), "q.txt", None).unwrap_err();
    assert!(
        e.to_string().contains("frame 0: quaternion at value 8"),
        "{e}"
    );
    let e = deepmimic::parse_motion(&json(&[]), "empty.txt", None).unwrap_err();
    assert!(e.to_string().contains("zero frames"), "{e}");
}

/// The span each bundled rig's `T_head_cam` was fitted on (see `rig::RigSpec::t_head_cam`).
const FITS: [(&str, f64); 4] = [
    ("cmu_01_01_cgspeed_10s.bvh", 1.0),
    ("cmu_001_01_cc3_10s.bvh", 1.0),
    ("cmu_131_01_bvh11.bvh", 1.0),
    ("humanoid3d_walk.txt", f64::INFINITY),
];

#[test]
fn the_stored_head_camera_is_the_fit_and_sees_the_standing_pose_as_mean3d() {
    for (name, to_s) in FITS {
        let c = import(name);
        let k1 = if to_s.is_finite() {
            (to_s * c.fps).round() as usize + 1
        } else {
            c.frames.len()
        };
        let fit = fit_head_camera(&c, 0..k1).unwrap();
        let stored = rig::spec(c.rig).t_head_cam;
        let dt = fit.t_head_cam.translation.distance(stored.translation);
        let dq = fit
            .t_head_cam
            .rotation
            .angle_between(stored.rotation.normalize())
            .to_degrees();
        println!(
            "{name}: fit MPJPE {:.1} mm (rigid {:.1} mm), scale {:.3}; stored constant off by \
             {:.2} mm, {:.3} deg",
            fit.mpjpe_mm,
            fit.rigid_mpjpe_mm,
            fit.scale,
            dt * 1e3,
            dq
        );
        assert!(
            dt < 1e-3 && dq < 0.05,
            "{name}: refit differs by {dt} m, {dq} deg"
        );
        // Through the stored camera, the fitted span's mean pose looks like mean3D.
        let cam = mean_pose_in_head(&c, 0..k1)
            .unwrap()
            .map(|p| stored.inverse().apply(p));
        let mpjpe = cam
            .iter()
            .zip(MEAN3D_CAM)
            .map(|(a, b)| a.distance(v(b)))
            .sum::<f64>()
            / NUM_JOINTS as f64;
        assert!(mpjpe < 0.15, "{name}: {mpjpe} m from mean3D");
        // Body behind the optical axis: neck and shoulders at y ~ 0.23 m, the toes near the
        // axis, everything down the +z axis, right on +x.
        assert!(
            (cam[0].y - 0.23).abs() < 0.03,
            "{name}: neck y {}",
            cam[0].y
        );
        // (131_01 starts in a posed stance, its right toe at y 0.136 m: each toe within
        // 0.15 m, their mean within 0.11 m of the axis.)
        let toes = (cam[Joint::RToe as usize].y + cam[Joint::LToe as usize].y) / 2.0;
        assert!((0.0..0.11).contains(&toes), "{name}: toes y {toes}");
        for t in [Joint::RToe, Joint::LToe] {
            assert!(
                (-0.02..0.15).contains(&cam[t as usize].y),
                "{name}: {t:?} y {}",
                cam[t as usize].y
            );
        }
        assert!(cam.iter().all(|p| p.z > 0.1), "{name}");
        assert!(
            cam[Joint::RShoulder as usize].x > 0.05 && cam[Joint::LShoulder as usize].x < -0.05
        );
        // The camera looks down, above the neck and in front of the face.
        for f in &c.frames[0..k1.min(c.frames.len())] {
            let z_cam = f.t_world_cam.rotation * DVec3::Z;
            assert!(z_cam.z < -0.8, "{name}: optical axis {z_cam}");
            let above = f.t_world_cam.translation.z - f64::from(f.joints_world[0][2]);
            assert!(
                (0.05..0.35).contains(&above),
                "{name}: camera {above} m above the neck"
            );
        }
    }
}

#[test]
fn camera_frame_joints_are_the_world_joints_seen_from_the_camera() {
    let c = import("humanoid3d_run.txt");
    for f in &c.frames {
        let inv = f.t_world_cam.inverse();
        for j in 0..NUM_JOINTS {
            let p = inv.apply(v(f.joints_world[j]));
            assert!(p.distance(v(f.joints_cam[j])) < 1e-5);
        }
        // The head frame is a proper rotation that follows the head: T_world_cam is
        // T_world_head * T_head_cam.
        let comp = f.t_world_head.mul(&c.t_head_cam);
        assert!(comp.translation.distance(f.t_world_cam.translation) < 1e-12);
    }
}

#[test]
fn the_head_frame_offset_r0_is_a_property_of_the_rig_not_of_the_clip() {
    // R0 comes from the rest pose, so two spans of one take (or a different take on the same
    // rig) share it; a per-clip mean would follow how each span holds the head.
    for name in [
        "cmu_01_01_cgspeed_10s.bvh",
        "cmu_001_01_cc3_10s.bvh",
        "humanoid3d_walk.txt",
    ] {
        let a = import(name);
        let b = import_path(
            &data(name),
            &ImportOptions {
                start_s: 0.9,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(a.head_r0_from_rest && b.head_r0_from_rest, "{name}");
        assert!(a.head_r0.angle_between(b.head_r0) < 1e-9, "{name}");
    }
    let walk = import("humanoid3d_walk.txt");
    let run = import("humanoid3d_run.txt");
    assert!(walk.head_r0.angle_between(run.head_r0) < 1e-9);
}

//! The BVH reader and forward kinematics on hand-written files with known answers, and its
//! errors on bad input.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

use egopose::tools::mocap::bvh::{Channel, parse_bvh_str, read_bvh, rotation_from_channels};
use egopose::tools::mocap::motion::WorldPose;
use egopose::tools::mocap::{ImportOptions, import_path};
use glam::{DMat3, DVec3};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mocap")
        .join(name)
}

/// A root with 6 channels, a child one unit along +x, and the child's End Site one unit along
/// +y. `root_rot` and `child_rot` are the rotation channel names in order.
fn tiny(root_rot: &str, child_rot: &str, motion: &str) -> String {
    format!(
        "HIERARCHY\nROOT A\n{{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition {root_rot}\n  \
         JOINT B\n  {{\n    OFFSET 1 0 0\n    CHANNELS 3 {child_rot}\n    End Site\n    {{\n      \
         OFFSET 0 1 0\n    }}\n  }}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.01\n{motion}\n"
    )
}

fn fk(text: &str) -> WorldPose {
    let (m, _) = parse_bvh_str(text, "tiny.bvh").unwrap();
    let mut w = WorldPose::default();
    m.fk(0, &mut w);
    w
}

#[test]
fn ninety_degrees_about_z_moves_the_child_along_the_rotated_offset() {
    // Root at (1, 2, 3), turned 90 deg about z: the child's +x offset becomes +y.
    let w = fk(&tiny(
        "Zrotation Yrotation Xrotation",
        "Zrotation Yrotation Xrotation",
        "1 2 3 90 0 0 0 0 0",
    ));
    assert!(w.positions[0].abs_diff_eq(DVec3::new(1.0, 2.0, 3.0), 1e-12));
    assert!(w.positions[1].abs_diff_eq(DVec3::new(1.0, 3.0, 3.0), 1e-12));
    // The End Site (+y in B's frame) turns to -x.
    assert!(w.positions[2].abs_diff_eq(DVec3::new(0.0, 3.0, 3.0), 1e-12));
    // A child rotation moves only what hangs below it: B turned 90 deg about x sends the End
    // Site's +y to +z.
    let w = fk(&tiny(
        "Zrotation Yrotation Xrotation",
        "Zrotation Yrotation Xrotation",
        "0 0 0 0 0 0 0 0 90",
    ));
    assert!(w.positions[1].abs_diff_eq(DVec3::X, 1e-12));
    assert!(w.positions[2].abs_diff_eq(DVec3::new(1.0, 0.0, 1.0), 1e-12));
}

#[test]
fn rotation_channels_apply_in_the_listed_order() {
    // Z then X (R = Rz * Rx) against X then Z (R = Rx * Rz), both 90 deg, on the End Site's
    // +y offset under an unrotated child: Rz*Rx*y = Rz*z = z, while Rx*Rz*y = Rx*(-x) = -x.
    let zx = fk(&tiny(
        "Zrotation Xrotation Yrotation",
        "Zrotation Xrotation Yrotation",
        "0 0 0 90 90 0 0 0 0",
    ));
    let xz = fk(&tiny(
        "Xrotation Zrotation Yrotation",
        "Zrotation Xrotation Yrotation",
        "0 0 0 90 90 0 0 0 0",
    ));
    let end_zx = zx.positions[2] - zx.positions[1];
    let end_xz = xz.positions[2] - xz.positions[1];
    assert!(end_zx.abs_diff_eq(DVec3::Z, 1e-12), "{end_zx}");
    assert!(end_xz.abs_diff_eq(-DVec3::X, 1e-12), "{end_xz}");
    // Three generic angles in the orders ZXY, ZYX and XYZ: each equals the matrix product in
    // its listed order, and they differ from each other.
    let (a, b, c) = (30f64, -50f64, 70f64);
    let (rx, ry, rz) = (
        DMat3::from_rotation_x(a.to_radians()),
        DMat3::from_rotation_y(b.to_radians()),
        DMat3::from_rotation_z(c.to_radians()),
    );
    let q = |order: [Channel; 3]| {
        let ang = |ch: Channel| match ch {
            Channel::Xrotation => a,
            Channel::Yrotation => b,
            _ => c,
        };
        DMat3::from_quat(rotation_from_channels(&order.map(|ch| (ch, ang(ch)))))
    };
    use Channel::{Xrotation as X, Yrotation as Y, Zrotation as Z};
    let zxy = q([Z, X, Y]);
    let zyx = q([Z, Y, X]);
    let xyz = q([X, Y, Z]);
    assert!(zxy.abs_diff_eq(rz * rx * ry, 1e-12));
    assert!(zyx.abs_diff_eq(rz * ry * rx, 1e-12));
    assert!(xyz.abs_diff_eq(rx * ry * rz, 1e-12));
    assert!(!zxy.abs_diff_eq(zyx, 0.1) && !zyx.abs_diff_eq(xyz, 0.1));
    // The parser gives the same as rotation_from_channels for a declared order.
    let text = format!("0 0 0 {c} {a} {b} 0 0 0");
    let w = fk(&tiny(
        "Zrotation Xrotation Yrotation",
        "Zrotation Xrotation Yrotation",
        &text,
    ));
    let got = DMat3::from_quat(w.rotations[0]);
    assert!(got.abs_diff_eq(rz * rx * ry, 1e-12));
}

#[test]
fn crlf_tabs_and_six_channel_joints() {
    let lf = tiny(
        "Zrotation Yrotation Xrotation",
        "Zrotation Yrotation Xrotation",
        "1 2 3 10 20 30 40 50 60",
    );
    let crlf = lf.replace('\n', "\r\n").replace("  ", "\t");
    let (a, _) = parse_bvh_str(&lf, "lf.bvh").unwrap();
    let (b, _) = parse_bvh_str(&crlf, "crlf.bvh").unwrap();
    assert_eq!(a.skeleton, b.skeleton);
    assert_eq!(a.rotations, b.rotations);
    assert_eq!(a.translations, b.translations);
    // A non-root joint with position channels takes them as its local translation (Bandai
    // Namco, ReActIdle), while the root adds its channels to its OFFSET.
    let six = "HIERARCHY\nROOT R\n{\nOFFSET 0 5 0\nCHANNELS 6 Xposition Yposition Zposition \
               Zrotation Xrotation Yrotation\nJOINT C\n{\nOFFSET 1 0 0\nCHANNELS 6 Xposition \
               Yposition Zposition Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\n\
               MOTION\nFrames: 1\nFrame Time: 0.0333333\n0 1 0 0 0 0 2 0 0 0 0 0\n";
    let w = fk(six);
    assert!(w.positions[0].abs_diff_eq(DVec3::new(0.0, 6.0, 0.0), 1e-12));
    assert!(w.positions[1].abs_diff_eq(DVec3::new(2.0, 6.0, 0.0), 1e-12));
}

fn err_of(name: &str) -> String {
    match read_bvh(&data(name)) {
        Ok(_) => panic!("{name} parsed"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_files_give_errors_naming_file_line_and_problem() {
    let e = err_of("bad/nan_channel.bvh");
    assert!(e.contains("nan_channel.bvh:20:"), "{e}");
    assert!(
        e.contains("Yrotation") && e.contains("\"Spine\"") && e.contains("frame 1"),
        "{e}"
    );
    let e = err_of("bad/zero_frames.bvh");
    assert!(
        e.contains("zero_frames.bvh:") && e.contains("zero frames"),
        "{e}"
    );
    let e = err_of("bad/unknown_channel.bvh");
    assert!(
        e.contains("unknown_channel.bvh:9:") && e.contains("\"Wrotation\""),
        "{e}"
    );
    let e = err_of("bad/truncated_line.bvh");
    assert!(
        e.contains("truncated_line.bvh:20:") && e.contains("has 8 values, expected 9"),
        "{e}"
    );
    let e = err_of("bad/missing_frames.bvh");
    assert!(
        e.contains("ends after 2 motion lines") && e.contains("3 frames"),
        "{e}"
    );
    // A hierarchy error: an unbalanced brace.
    let broken = tiny(
        "Zrotation Yrotation Xrotation",
        "Zrotation Yrotation Xrotation",
        "0 0 0 0 0 0 0 0 0",
    )
    .replacen("  }\n}\n", "  }\n}\n}\n", 1);
    let e = parse_bvh_str(&broken, "braces.bvh")
        .unwrap_err()
        .to_string();
    assert!(e.contains("braces.bvh:") && e.contains("'}'"), "{e}");
}

#[test]
fn a_skeleton_missing_a_mapped_joint_is_named_in_the_error() {
    // The bundled cgspeed walk with its right toe joint renamed.
    let text = std::fs::read_to_string(data("cmu_131_01_bvh11.bvh")).unwrap();
    let text = text.replace("JOINT RightToe", "JOINT RightToeX");
    let path = std::env::temp_dir().join(format!("egopose_missing_{}.bvh", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let e = import_path(&path, &ImportOptions::default())
        .unwrap_err()
        .to_string();
    std::fs::remove_file(&path).ok();
    assert!(e.contains(&path.display().to_string()), "{e}");
    assert!(
        e.contains("cgspeed 3dsMax") && e.contains("RightToe") && !e.contains("LeftToe"),
        "{e}"
    );
}

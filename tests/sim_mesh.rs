//! The skinned body (`--body mesh`, `src/tools/sim/mesh.rs`): it changes the body and nothing
//! else, is as deterministic as the capsules, follows the joints, and bad asset files are
//! refused by name.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
mod render_support;
use egopose::camera::Calibration;
use egopose::skeleton::NUM_JOINTS;
use egopose::tools::sim::mesh::{BodyMesh, bundled_dir};
use egopose::tools::sim::render::{ID_OUTSIDE, ID_ROOM, Part, Renderer, SIDE};
use render_support::{Frame, N, S, clip, render, scene_for};
use std::path::Path;

fn is_body(id: u8) -> bool {
    id != ID_ROOM && id != ID_OUTSIDE
}

/// Capsules and mesh on the same frames: the labels' geometry (pixels, depths, camera-frame
/// joints) is the same, the room is the same pixel for pixel wherever neither body is near,
/// and the mesh covers an area of the same order as the capsules, around the same joints.
#[test]
fn the_mesh_changes_the_body_and_nothing_else() {
    let calib = Calibration::default_egowholemocap();
    let mut caps = Renderer::new(&calib, SIDE);
    let mut mesh = Renderer::new(&calib, SIDE).with_mesh(BodyMesh::shared().unwrap());
    assert!(mesh.has_mesh() && !caps.has_mesh());
    let c = clip("cmu_01_01_cgspeed_10s.bvh");
    let (mut room_px, mut room_same) = (0usize, 0usize);
    for seed in [0, 4] {
        let scene = scene_for(&c, seed);
        for f in [10, 90, 170, 240] {
            let a = render(&mut caps, &scene, &c, f);
            let b = render(&mut mesh, &scene, &c, f);
            assert_eq!(a.labels.joints_px, b.labels.joints_px);
            assert_eq!(a.labels.depth_m, b.labels.depth_m);
            assert_eq!(a.labels.joints_cam, b.labels.joints_cam);
            let body_a = a.ids.iter().filter(|&&i| is_body(i)).count();
            let body_b = b.ids.iter().filter(|&&i| is_body(i)).count();
            let ratio = body_b as f64 / body_a as f64;
            assert!(
                (0.5..1.5).contains(&ratio),
                "seed {seed} frame {f}: body pixels {body_b} (mesh) against {body_a}"
            );
            // Away from both bodies (a 2-pixel margin for the blur), the room is unchanged.
            for row in 2..S - 2 {
                for col in 2..S - 2 {
                    let near = (row - 2..=row + 2).any(|r| {
                        (col - 2..=col + 2)
                            .any(|q| is_body(a.ids[r * S + q]) || is_body(b.ids[r * S + q]))
                    });
                    let i = row * S + col;
                    if !near && a.ids[i] == ID_ROOM {
                        room_px += 1;
                        room_same += usize::from(a.grey[i] == b.grey[i] && b.ids[i] == ID_ROOM);
                    }
                }
            }
            // The mesh is drawn and its depths are real distances, nearer than the room.
            for i in 0..N {
                if let Some(p) = Part::from_id(b.ids[i])
                    && p != Part::Head
                {
                    assert!(
                        b.depth[i] > 0.05 && b.depth[i] < 2.5,
                        "depth {}",
                        b.depth[i]
                    );
                }
            }
        }
    }
    assert!(room_px > 8 * 20_000, "{room_px} room pixels");
    assert_eq!(room_same, room_px, "room pixels changed by the mesh");
}

/// Culling the primitives stays exact with the mesh on, and a clone renders the same bytes as
/// the renderer it came from (the dataset writer clones one per thread).
#[test]
fn mesh_frames_are_deterministic() {
    let calib = Calibration::default_egowholemocap();
    let mesh = BodyMesh::shared().unwrap();
    let mut culled = Renderer::new(&calib, SIDE).with_mesh(mesh.clone());
    let mut full = Renderer::new(&calib, SIDE)
        .with_culling(false)
        .with_mesh(mesh);
    let c = clip("humanoid3d_walk.txt");
    let scene = scene_for(&c, 3);
    let mut cloned = culled.clone();
    for f in [0, 15, 30] {
        let a = render(&mut culled, &scene, &c, f);
        let b = render(&mut full, &scene, &c, f);
        let d = render(&mut cloned, &scene, &c, f);
        assert!(
            a.ids == b.ids && a.grey == b.grey && a.depth == b.depth,
            "frame {f}"
        );
        assert_eq!(a.labels, b.labels);
        assert!(a.grey == d.grey && a.labels == d.labels);
    }
}

/// Moving one wrist moves the mesh's forearm pixels with it and leaves the other arm's alone.
#[test]
fn the_mesh_follows_the_joints() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE).with_mesh(BodyMesh::shared().unwrap());
    let c = clip("cmu_01_01_cgspeed_10s.bvh");
    let scene = scene_for(&c, 1);
    let f = 60;
    let a = render(&mut r, &scene, &c, f);
    let mut moved = c.clone();
    let fr = &mut moved.frames[f];
    let j = egopose::skeleton::Joint::RWrist as usize;
    let e = egopose::skeleton::Joint::RElbow as usize;
    // Swing the right forearm 60 degrees about the world's vertical through the elbow.
    let (p, q) = (
        glam::Vec3::from(fr.joints_world[j]),
        glam::Vec3::from(fr.joints_world[e]),
    );
    let rot = glam::Quat::from_rotation_z(1.05);
    fr.joints_world[j] = (q + rot * (p - q)).to_array();
    let b = render(&mut r, &scene, &moved, f);
    let count = |fr: &Frame, part: Part| fr.ids.iter().filter(|&&i| i == part.id()).count();
    let changed = |part: Part| {
        (0..N)
            .filter(|&i| (a.ids[i] == part.id()) != (b.ids[i] == part.id()))
            .count()
    };
    assert!(count(&a, Part::RForearm) > 20, "forearm not in view");
    assert!(
        changed(Part::RForearm) > count(&a, Part::RForearm) / 3,
        "the forearm did not move: {} of {} pixels changed",
        changed(Part::RForearm),
        count(&a, Part::RForearm)
    );
    assert_eq!(changed(Part::LForearm), 0);
    assert_eq!(changed(Part::LUpperArm), 0);
    assert_ne!(a.labels.joints_px[j], b.labels.joints_px[j]);
    assert_eq!(a.labels.joints_px[..j], b.labels.joints_px[..j]);
    assert_eq!(NUM_JOINTS, a.labels.joints_px.len());
}

fn copy_assets(to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for f in ["base.obj", "default.mhskel", "default_weights.mhw"] {
        std::fs::copy(bundled_dir().join(f), to.join(f)).unwrap();
    }
}

/// Missing files, a bone the mapping does not know, and a face beyond the vertices are each
/// refused with the file and what was wrong.
#[test]
fn bad_asset_files_are_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("egopose_mesh_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    copy_assets(&dir);
    assert!(BodyMesh::load(&dir).is_ok());

    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = format!("{:#}", BodyMesh::load(&empty).unwrap_err());
    assert!(e.contains("base.obj"), "{e}");

    let w_path = dir.join("default_weights.mhw");
    let mut w: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&w_path).unwrap()).unwrap();
    w["weights"]["tail.L"] = serde_json::json!([[0, 1.0]]);
    std::fs::write(&w_path, w.to_string()).unwrap();
    let e = format!("{:#}", BodyMesh::load(&dir).unwrap_err());
    assert!(
        e.contains("tail.L") && e.contains("default_weights.mhw"),
        "{e}"
    );
    copy_assets(&dir);

    let obj_path = dir.join("base.obj");
    let mut obj = std::fs::read_to_string(&obj_path).unwrap();
    obj = obj.replacen("g body\n", "g body\nf 1 2 99999999\n", 1);
    std::fs::write(&obj_path, obj).unwrap();
    let e = format!("{:#}", BodyMesh::load(&dir).unwrap_err());
    assert!(e.contains("base.obj") && e.contains("99999999"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

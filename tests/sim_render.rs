//! Renderer checks over real clips: the labels agree with the rendered pixels, culling is
//! exact, frames are deterministic, bad input is refused, and the standing view looks like the
//! real rigs' (body at the lower edge, feet near the centre).
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
mod render_support;
use egopose::camera::Calibration;
use egopose::skeleton::{Joint, MEAN3D_CAM, NUM_JOINTS};
use egopose::tools::sim::mesh::BodyMesh;
use egopose::tools::sim::render::{
    Aux, FrameLabels, ID_OUTSIDE, ID_ROOM, OWN_PARTS, Part, RenderError, Renderer, SIDE,
    Visibility, standing_pose_from_cam,
};
use egopose::tools::sim::scene::Scene;
use render_support::{N, S, clip, render, scene_for};

fn pixel(l: &FrameLabels, j: usize) -> usize {
    let [u, v] = l.joints_px[j];
    let (c, r) = (u.round() as usize, v.round() as usize);
    assert!(c < S && r < S, "joint {j} at {u}, {v} outside the crop");
    r * S + c
}

/// Over two clips (a CMU jump sequence, a DeepMimic walk) and three seeds: a visible joint's
/// pixel shows the body (and mostly the joint's own part); an occluded joint's pixel shows
/// another part, nearer than the joint; an outside joint projects outside the image circle.
#[test]
fn labels_agree_with_the_rendered_pixels_over_clips() {
    let calib = Calibration::default_egowholemocap();
    labels_agree(Renderer::new(&calib, SIDE));
}

/// The same with the skinned body (`--body mesh`), whose labels come from its depth buffer.
#[test]
fn mesh_labels_agree_with_the_rendered_pixels_over_clips() {
    let calib = Calibration::default_egowholemocap();
    let mesh = BodyMesh::shared().unwrap();
    labels_agree(Renderer::new(&calib, SIDE).with_mesh(mesh));
}

#[allow(clippy::needless_range_loop)]
fn labels_agree(mut r: Renderer) {
    let (mut vis, mut vis_body, mut vis_own) = (0usize, 0usize, 0usize);
    let (mut occ, mut occ_ok) = (0usize, 0usize);
    let mut outside = 0usize;
    for name in ["cmu_01_01_cgspeed_10s.bvh", "humanoid3d_walk.txt"] {
        let c = clip(name);
        for seed in 0..3 {
            let scene = scene_for(&c, seed);
            for f in (0..c.frames.len()).step_by(5) {
                let fr = render(&mut r, &scene, &c, f);
                let l = &fr.labels;
                for j in 0..NUM_JOINTS {
                    match l.visibility[j] {
                        Visibility::Visible => {
                            vis += 1;
                            let id = fr.ids[pixel(l, j)];
                            if let Some(p) = Part::from_id(id) {
                                vis_body += 1;
                                if OWN_PARTS[j] & (1 << p as u32) != 0 {
                                    vis_own += 1;
                                }
                            }
                        }
                        Visibility::OccludedByBody => {
                            occ += 1;
                            let i = pixel(l, j);
                            if let Some(p) = Part::from_id(fr.ids[i])
                                && OWN_PARTS[j] & (1 << p as u32) == 0
                                && fr.depth[i] < l.depth_m[j]
                            {
                                occ_ok += 1;
                            }
                        }
                        Visibility::OutsideImage => {
                            outside += 1;
                            let [u, v] = l.joints_px[j];
                            let d = ((u - S as f32 / 2.0).powi(2) + (v - S as f32 / 2.0).powi(2))
                                .sqrt();
                            assert!(
                                d.is_nan() || d >= S as f32 / 2.0 - 0.01,
                                "joint {j} inside: {d}"
                            );
                        }
                        Visibility::OccludedByScene => {}
                    }
                    assert!(l.depth_m[j] > 0.0 && l.depth_m[j].is_finite());
                }
            }
        }
    }
    let rate = |a: usize, b: usize| a as f64 / b.max(1) as f64;
    eprintln!(
        "visible {vis}: on body {:.4}, on own part {:.4}; occluded {occ}: behind another part {:.4}; outside {outside}",
        rate(vis_body, vis),
        rate(vis_own, vis),
        rate(occ_ok, occ)
    );
    assert!(
        vis > 500 && occ > 100,
        "too few cases: {vis} visible, {occ} occluded"
    );
    assert!(
        rate(vis_body, vis) >= 0.99,
        "visible on body {}",
        rate(vis_body, vis)
    );
    assert!(
        rate(vis_own, vis) >= 0.95,
        "visible on own part {}",
        rate(vis_own, vis)
    );
    assert!(
        rate(occ_ok, occ) >= 0.95,
        "occluded behind another part {}",
        rate(occ_ok, occ)
    );
}

/// Tile culling is exact: with it off (every pixel tests every primitive) the images, ids and
/// depths are identical, on frames where the body fills much of the view.
#[test]
fn culling_changes_nothing() {
    let calib = Calibration::default_egowholemocap();
    let c = clip("cmu_01_01_cgspeed_10s.bvh");
    let mut culled = Renderer::new(&calib, SIDE);
    let mut full = Renderer::new(&calib, SIDE).with_culling(false);
    for seed in [0, 7] {
        let scene = scene_for(&c, seed);
        for f in [0, 60, 130, 200, 240] {
            let a = render(&mut culled, &scene, &c, f);
            let b = render(&mut full, &scene, &c, f);
            assert_eq!(a.ids, b.ids, "ids, frame {f}");
            assert!(a.grey == b.grey && a.depth == b.depth, "frame {f}");
            assert_eq!(a.labels, b.labels);
        }
    }
}

/// The same (seed, clip, frame) gives the same bytes whatever was rendered before and by which
/// renderer; another seed or frame gives other bytes.
#[test]
fn same_seed_is_bit_identical_other_seeds_differ() {
    let calib = Calibration::default_egowholemocap();
    let c = clip("humanoid3d_walk.txt");
    let s1 = scene_for(&c, 1);
    let mut r1 = Renderer::new(&calib, SIDE);
    let a = render(&mut r1, &s1, &c, 9);
    let mut r2 = Renderer::new(&calib, SIDE);
    render(&mut r2, &scene_for(&c, 5), &c, 3);
    render(&mut r2, &s1, &c, 20);
    let b = render(&mut r2, &scene_for(&c, 1), &c, 9);
    assert!(a.grey == b.grey && a.labels == b.labels && a.ids == b.ids);
    let other = render(&mut r2, &scene_for(&c, 2), &c, 9);
    let diff = a
        .grey
        .iter()
        .zip(&other.grey)
        .filter(|(x, y)| x != y)
        .count();
    assert!(diff > N / 10, "seed 2 differs in only {diff} pixels");
    // Same scene, another frame index: at least the noise differs.
    let mut g = vec![0u8; N];
    let fr = &c.frames[9];
    r2.render(&s1, &fr.joints_world, &fr.t_world_cam, 10, &mut g)
        .unwrap();
    assert_ne!(g, a.grey);
}

#[test]
fn bad_buffers_and_poses_are_refused() {
    let calib = Calibration::default_egowholemocap();
    let c = clip("humanoid3d_walk.txt");
    let scene = scene_for(&c, 0);
    let mut r = Renderer::new(&calib, SIDE);
    let fr = &c.frames[0];
    let mut small = vec![0u8; N - 1];
    assert_eq!(
        r.render(&scene, &fr.joints_world, &fr.t_world_cam, 0, &mut small),
        Err(RenderError::BufferSize {
            buffer: "grey",
            expected: N,
            got: N - 1
        })
    );
    let mut g = vec![0u8; N];
    let mut ids = vec![0u8; 10];
    let e = r
        .render_aux(
            &scene,
            &fr.joints_world,
            &fr.t_world_cam,
            0,
            &mut g,
            Aux {
                ids: Some(&mut ids),
                depth_m: None,
            },
        )
        .unwrap_err();
    assert!(e.to_string().contains("ids buffer has 10"), "{e}");
    let mut j = fr.joints_world;
    j[Joint::LKnee as usize][1] = f32::NAN;
    let e = r
        .render(&scene, &j, &fr.t_world_cam, 0, &mut g)
        .unwrap_err();
    assert_eq!(e.to_string(), "l_knee is not finite");
    let mut t = fr.t_world_cam;
    t.translation.z = f64::INFINITY;
    assert!(matches!(
        r.render(&scene, &fr.joints_world, &t, 0, &mut g),
        Err(RenderError::NotFinite {
            what: "T_world_cam"
        })
    ));
}

/// The standing mean pose seen as on the real rigs: feet near the centre, shoulders and neck in
/// the lower part, the chin at the lower edge of the circle, black outside the circle, a
/// visible floor around the feet.
#[test]
fn standing_view_has_feet_near_the_centre_and_the_chin_at_the_edge() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let (jw, t) = standing_pose_from_cam(&MEAN3D_CAM);
    // The world built from the camera-frame pose is consistent: the floor is under the feet.
    let low = [9, 10, 13, 14].map(|k| jw[k][2]);
    assert!(low.iter().cloned().fold(f32::INFINITY, f32::min).abs() < 1e-5);
    let scene = Scene::nominal(0);
    let (mut g, mut ids) = (vec![0u8; N], vec![0u8; N]);
    let l = r
        .render_aux(
            &scene,
            &jw,
            &t,
            0,
            &mut g,
            Aux {
                ids: Some(&mut ids),
                depth_m: None,
            },
        )
        .unwrap();
    let half = S as f32 / 2.0;
    for k in [Joint::RToe, Joint::LToe, Joint::RAnkle, Joint::LAnkle] {
        let [u, v] = l.joints_px[k as usize];
        assert!(
            ((u - half).powi(2) + (v - half).powi(2)).sqrt() < 0.2 * S as f32,
            "{k:?} at {u}, {v}"
        );
    }
    for k in [Joint::Neck, Joint::RShoulder, Joint::LShoulder] {
        let v = l.joints_px[k as usize][1];
        assert!(v > 0.65 * S as f32, "{k:?} at row {v}");
        assert_eq!(l.visibility[k as usize], Visibility::Visible, "{k:?}");
    }
    // Right side of the wearer on the right of the image.
    assert!(l.joints_px[Joint::RShoulder as usize][0] > half);
    // Chin at the lower edge, room above the head of the image, nothing outside the circle.
    assert_eq!(Part::from_id(ids[(S - 4) * S + S / 2]), Some(Part::Head));
    assert_eq!(ids[S / 8 * S + S / 2], ID_ROOM);
    for i in [0, S - 1, N - S, N - 1] {
        assert_eq!((g[i], ids[i]), (0, ID_OUTSIDE));
    }
    // The floor is lit: brighter than black, with texture.
    let floor: Vec<u8> = (0..N)
        .filter(|&i| ids[i] == ID_ROOM)
        .map(|i| g[i])
        .collect();
    let mean = floor.iter().map(|&x| x as f64).sum::<f64>() / floor.len() as f64;
    assert!(mean > 40.0, "room mean {mean}");
    assert!(floor.iter().any(|&x| (x as f64 - mean).abs() > 20.0));
}

/// A rendered crop of another size and calibration keeps the geometry: the mask of the image
/// circle follows the crop side.
#[test]
fn other_sides_work() {
    let calib = Calibration::default_egowholemocap();
    let r = Renderer::new(&calib, 64);
    assert_eq!(r.side(), 64);
    assert!(r.ray(32, 32).is_some() && r.ray(0, 0).is_none() && r.ray(64, 0).is_none());
    let centre = r.ray(32, 32).unwrap();
    assert!(centre.z > 0.99, "{centre}");
}

/// Camera turned to look up (180 degrees about its x axis): the body is behind it, so every
/// joint is outside the image, and its pixel is NaN or outside the circle.
#[test]
fn joints_behind_the_camera_are_outside() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let (jw, mut t) = standing_pose_from_cam(&MEAN3D_CAM);
    t.rotation *= glam::DQuat::from_rotation_x(std::f64::consts::PI);
    let mut g = vec![0u8; N];
    let l = r.render(&Scene::nominal(0), &jw, &t, 0, &mut g).unwrap();
    let half = S as f32 / 2.0;
    for j in 0..NUM_JOINTS {
        assert_eq!(l.visibility[j], Visibility::OutsideImage, "joint {j}");
        let [u, v] = l.joints_px[j];
        assert!(u.is_nan() || ((u - half).powi(2) + (v - half).powi(2)).sqrt() > half);
        assert!(l.joints_cam[j][2] < 0.0 && l.depth_m[j] > 0.15);
    }
}

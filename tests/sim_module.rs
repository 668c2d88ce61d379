//! The camera module (`--sensor module`, `src/tools/sim/module.rs`): its labels are the frame's
//! own, a still scene shows neither motion blur nor a rolling shutter, each band of rows is
//! read at its own time, a moving one blurs, and the auto-exposure turns a dim room into a
//! long, noisy exposure of about the same brightness.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
mod render_support;
use egopose::camera::Calibration;
use egopose::skeleton::NUM_JOINTS;
use egopose::tools::mocap::Clip;
use egopose::tools::mocap::rig::RigidPose;
use egopose::tools::sim::module::{BANDS, Module, REFERENCE_EXPOSURE_S, clip_pose_at};
use egopose::tools::sim::render::{Renderer, SIDE};
use egopose::tools::sim::scene::{Scene, Sensor};
use render_support::{N, S, clip, scene_for};

type Pose = ([[f32; 3]; NUM_JOINTS], RigidPose);

fn module_render(
    r: &mut Renderer,
    scene: &Scene,
    m: &Module,
    pose_at: &mut dyn FnMut(f32) -> Pose,
    f: usize,
) -> (Vec<u8>, egopose::tools::sim::module::Exposure) {
    let mut grey = vec![0u8; N];
    let (_, e) = r
        .render_module(scene, m, pose_at, f as u64, &mut grey)
        .unwrap();
    (grey, e)
}

/// A module whose exposure and gain are fixed whatever the frame meters: the auto-exposure is
/// asked for more than it can give, so it takes the longest exposure at gain 1, and the
/// illuminance makes that the basic sensor's signal.
fn fixed(exposure_s: f32, readout_s: f32) -> Module {
    Module {
        illuminance: REFERENCE_EXPOSURE_S / exposure_s,
        ae_target: 1e3,
        max_exposure_s: exposure_s,
        max_gain: 1.0,
        readout_s,
        edge_blur: 0.0,
    }
}

/// The scene without noise or the basic blur, which would hide exact comparisons.
fn quiet(mut s: Scene) -> Scene {
    s.sensor = Sensor {
        read_noise: 0.0,
        shot_noise: 0.0,
        blur: false,
        ..s.sensor
    };
    s
}

/// The frame of `c` whose joints move fastest in the camera's frame, between its neighbours.
fn fastest_frame(c: &Clip) -> usize {
    (1..c.frames.len() - 1)
        .max_by(|&a, &b| {
            let speed = |f: usize| -> f32 {
                let (p, q) = (&c.frames[f - 1].joints_cam, &c.frames[f + 1].joints_cam);
                p.iter()
                    .zip(q)
                    .map(|(u, v)| (0..3).map(|k| (u[k] - v[k]).powi(2)).sum::<f32>().sqrt())
                    .sum()
            };
            speed(a).total_cmp(&speed(b))
        })
        .unwrap()
}

/// Sum of squared differences between neighbouring pixels (both directions).
fn gradient_energy(g: &[u8]) -> f64 {
    let mut e = 0.0;
    for row in 0..S - 1 {
        for col in 0..S - 1 {
            let i = row * S + col;
            let dx = g[i + 1] as f64 - g[i] as f64;
            let dy = g[i + S] as f64 - g[i] as f64;
            e += dx * dx + dy * dy;
        }
    }
    e
}

#[test]
fn the_labels_are_the_frames_own_and_the_image_changes() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let c = clip("cmu_01_01_cgspeed_10s.bvh");
    for seed in [0, 3] {
        let scene = scene_for(&c, seed);
        let m = Module::sample(seed, scene.clip_id);
        for f in [20, 130, fastest_frame(&c)] {
            let fr = &c.frames[f];
            let mut plain = vec![0u8; N];
            let a = r
                .render(
                    &scene,
                    &fr.joints_world,
                    &fr.t_world_cam,
                    f as u64,
                    &mut plain,
                )
                .unwrap();
            let mut grey = vec![0u8; N];
            let mut pose_at = |dt: f32| clip_pose_at(&c, f, dt);
            let (b, e) = r
                .render_module(&scene, &m, &mut pose_at, f as u64, &mut grey)
                .unwrap();
            assert_eq!(a.joints_px, b.joints_px);
            assert_eq!(a.depth_m, b.depth_m);
            assert_eq!(a.visibility, b.visibility);
            assert_eq!(a.joints_cam, b.joints_cam);
            assert_ne!(plain, grey, "seed {seed} frame {f}");
            assert!(e.exposure_s > 0.0 && e.exposure_s <= m.max_exposure_s);
            assert!((1.0..=m.max_gain).contains(&e.gain));
            // The same request gives the same bytes.
            let mut again = vec![0u8; N];
            let mut pose_at = |dt: f32| clip_pose_at(&c, f, dt);
            r.render_module(&scene, &m, &mut pose_at, f as u64, &mut again)
                .unwrap();
            assert_eq!(grey, again);
        }
    }
}

#[test]
fn a_still_scene_shows_no_shutter_and_no_blur() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let c = clip("cmu_01_01_cgspeed_10s.bvh");
    let scene = quiet(scene_for(&c, 1));
    let f = fastest_frame(&c);
    let still = (c.frames[f].joints_world, c.frames[f].t_world_cam);
    let mut pose_at = |_dt: f32| still;
    // A 20 ms exposure (5 sub-exposures) with and without a 25 ms rolling shutter: the same
    // bytes, so the bands join without a seam.
    let (global, _) = module_render(&mut r, &scene, &fixed(0.02, 0.0), &mut pose_at, f);
    let (rolling, _) = module_render(&mut r, &scene, &fixed(0.02, 0.025), &mut pose_at, f);
    assert_eq!(global, rolling);
    // And a 0.1 ms exposure (one sub-exposure) of the same signal is the same image to within
    // one grey level (the two scales differ in rounding).
    let (short, _) = module_render(&mut r, &scene, &fixed(0.0001, 0.0), &mut pose_at, f);
    let worst = short
        .iter()
        .zip(&global)
        .map(|(a, b)| a.abs_diff(*b))
        .max()
        .unwrap();
    assert!(worst <= 1, "still frame differs by {worst} grey levels");
}

#[test]
fn each_band_of_rows_is_read_at_its_own_time() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let c = clip("cmu_01_01_cgspeed_10s.bvh");
    let scene = quiet(scene_for(&c, 2));
    let f = fastest_frame(&c);
    let readout = 0.03;
    let rolling_m = fixed(0.0001, readout);
    let mut pose_at = |dt: f32| clip_pose_at(&c, f, dt);
    let (rolling, _) = module_render(&mut r, &scene, &rolling_m, &mut pose_at, f);
    let (global, _) = module_render(&mut r, &scene, &fixed(0.0001, 0.0), &mut pose_at, f);
    let mut skewed = 0;
    for b in 0..BANDS {
        let t = rolling_m.time_of(0.0001, 1, 0, b);
        let mut at_band = |dt: f32| clip_pose_at(&c, f, dt + t);
        let (snap, _) = module_render(&mut r, &scene, &fixed(0.0001, 0.0), &mut at_band, f);
        let rows = (b * S / BANDS) * S..((b + 1) * S / BANDS) * S;
        assert_eq!(
            rolling[rows.clone()],
            snap[rows.clone()],
            "band {b} is not the scene at {t} s"
        );
        skewed += rolling[rows.clone()]
            .iter()
            .zip(&global[rows])
            .filter(|(a, b)| a.abs_diff(**b) > 8)
            .count();
    }
    eprintln!(
        "rolling shutter, 30 ms readout, frame {f}: {skewed} pixels off by more than 8 levels"
    );
    // The fastest frame moves enough for a 30 ms readout to show.
    assert!(skewed > 200, "{skewed} pixels moved by the rolling shutter");
}

#[test]
fn a_long_exposure_blurs_what_moves() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let c = clip("cmu_01_01_cgspeed_10s.bvh");
    let scene = quiet(scene_for(&c, 1));
    let f = fastest_frame(&c);
    let mut pose_at = |dt: f32| clip_pose_at(&c, f, dt);
    let (long, e) = module_render(&mut r, &scene, &fixed(0.03, 0.0), &mut pose_at, f);
    assert!((e.exposure_s - 0.03).abs() < 1e-7 && e.gain == 1.0);
    let (short, _) = module_render(&mut r, &scene, &fixed(0.0001, 0.0), &mut pose_at, f);
    let (gl, gs) = (gradient_energy(&long), gradient_energy(&short));
    eprintln!(
        "motion blur, frame {f}: gradient energy 30 ms / 0.1 ms = {:.3}",
        gl / gs
    );
    assert!(
        gl < 0.9 * gs,
        "gradient energy {gl:.0} (30 ms) against {gs:.0} (0.1 ms)"
    );
    let moved = long
        .iter()
        .zip(&short)
        .filter(|(a, b)| a.abs_diff(**b) > 8)
        .count();
    assert!(moved > 300, "{moved} pixels blurred");
}

#[test]
fn a_dim_room_gets_a_long_exposure_more_gain_and_more_noise() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let c = clip("cmu_131_01_bvh11.bvh");
    let mut scene = scene_for(&c, 0);
    scene.sensor.read_noise = 0.01;
    scene.sensor.shot_noise = 0.002;
    scene.sensor.blur = false;
    let f = 100;
    let still = (c.frames[f].joints_world, c.frames[f].t_world_cam);
    let mut pose_at = |_dt: f32| still;
    let bright = Module {
        illuminance: 1.0,
        ae_target: 0.2,
        max_exposure_s: 0.02,
        max_gain: 16.0,
        readout_s: 0.0,
        edge_blur: 0.0,
    };
    let dim = Module {
        illuminance: 0.05,
        ..bright
    };
    // Two frame indices: the same still scene with independent noise.
    let mean = |g: &[u8]| g.iter().map(|&v| v as f64).sum::<f64>() / g.len() as f64;
    let noise = |a: &[u8], b: &[u8]| {
        let d: Vec<f64> = a
            .iter()
            .zip(b)
            .map(|(x, y)| *x as f64 - *y as f64)
            .collect();
        let m = d.iter().sum::<f64>() / d.len() as f64;
        (d.iter().map(|v| (v - m).powi(2)).sum::<f64>() / d.len() as f64).sqrt()
    };
    let (b1, eb) = module_render(&mut r, &scene, &bright, &mut pose_at, f);
    let (b2, _) = module_render(&mut r, &scene, &bright, &mut pose_at, f + 1);
    let (d1, ed) = module_render(&mut r, &scene, &dim, &mut pose_at, f);
    let (d2, _) = module_render(&mut r, &scene, &dim, &mut pose_at, f + 1);
    assert!(
        ed.exposure_s >= eb.exposure_s && ed.exposure_s == 0.02,
        "{ed:?} {eb:?}"
    );
    assert!(
        ed.gain > 3.0 * eb.gain,
        "gain {} dim, {} bright",
        ed.gain,
        eb.gain
    );
    let (mb, md) = (mean(&b1), mean(&d1));
    assert!(
        (md - mb).abs() < 0.15 * mb,
        "mean grey {md:.1} dim, {mb:.1} bright"
    );
    let (nb, nd) = (noise(&b1, &b2), noise(&d1, &d2));
    eprintln!(
        "bright: {:.1} ms, gain {:.2}, mean {mb:.1}, noise {nb:.2}; dim: {:.1} ms, gain {:.2}, mean {md:.1}, noise {nd:.2} (grey levels)",
        eb.exposure_s * 1e3,
        eb.gain,
        ed.exposure_s * 1e3,
        ed.gain
    );
    assert!(
        nd > 1.5 * nb,
        "noise {nd:.2} dim, {nb:.2} bright (grey levels)"
    );
}

#[test]
fn the_edge_of_the_circle_is_softer_than_its_centre() {
    let calib = Calibration::default_egowholemocap();
    let mut r = Renderer::new(&calib, SIDE);
    let c = clip("cmu_131_01_bvh11.bvh");
    let scene = quiet(scene_for(&c, 0));
    let f = 60;
    let still = (c.frames[f].joints_world, c.frames[f].t_world_cam);
    let mut pose_at = |_dt: f32| still;
    let sharp_m = fixed(0.0001, 0.0);
    let soft_m = Module {
        edge_blur: 1.0,
        ..sharp_m
    };
    let (sharp, _) = module_render(&mut r, &scene, &sharp_m, &mut pose_at, f);
    let (soft, _) = module_render(&mut r, &scene, &soft_m, &mut pose_at, f);
    // Changed pixels by distance from the crop's centre: none near it, many towards the rim.
    let (mut inner, mut outer) = (0, 0);
    let h = (S as f32 - 1.0) / 2.0;
    for row in 0..S {
        for col in 0..S {
            let rr = ((row as f32 - h).powi(2) + (col as f32 - h).powi(2)).sqrt() / h;
            let i = row * S + col;
            let changed = sharp[i].abs_diff(soft[i]) > 2;
            if rr < 0.3 {
                inner += changed as usize;
            } else if (0.7..0.95).contains(&rr) {
                outer += changed as usize;
            }
        }
    }
    eprintln!(
        "edge blur 1.0: {inner} pixels changed within 0.3 of the radius, {outer} within 0.7-0.95"
    );
    assert_eq!(inner, 0, "the centre changed");
    assert!(outer > 500, "{outer} pixels softened towards the rim");
}

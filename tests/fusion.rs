//! The visual-inertial filter on simulated sessions: scale, trajectory, gravity, resets,
//! faults, gating, determinism. `cargo test -p egopose --test fusion -- --nocapture` prints the
//! measured numbers.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
use egopose::fusion::{CameraEstimate, FusionConfig, FusionCounters};
use egopose::hal::{ImuSample, VoPose};
use egopose::tools::eval::fusion::{replay, scale_error, trajectory_error};
use egopose::tools::mocap::{Clip, ImportOptions, import_path};
use egopose::tools::sim::sensors::{SensorConfig, SensorSim};
use glam::DVec3;
use std::path::Path;

fn clip(path: &str) -> Clip {
    let opts = ImportOptions {
        fps: 120.0,
        ..Default::default()
    };
    import_path(Path::new(path), &opts).unwrap()
}

/// The bundled CMU 131_01 walk ("start, walk, stop", 8.3 s).
fn walk() -> Clip {
    clip("tests/data/mocap/cmu_131_01_bvh11.bvh")
}

struct Run {
    sim: SensorSim,
    est: Vec<Option<CameraEstimate>>,
    counters: FusionCounters,
}

fn vo_stream(sim: &SensorSim) -> Vec<(i64, VoPose)> {
    sim.vo_deliveries().map(|(t, p)| (t, *p)).collect()
}

fn run_with(sim: SensorSim, imu: &[ImuSample], vo: &[(i64, VoPose)], cfg: &FusionConfig) -> Run {
    let frames: Vec<i64> = sim.frames.iter().map(|f| f.t_ns).collect();
    let (est, counters) = replay(cfg, imu, vo, &frames, 50_000_000);
    Run { sim, est, counters }
}

fn run(clip: &Clip, config: &SensorConfig, seed: u64) -> Run {
    let sim = SensorSim::new(clip, config, seed).unwrap();
    let imu = sim.imu.samples.clone();
    let vo = vo_stream(&sim);
    run_with(sim, &imu, &vo, &FusionConfig::default())
}

fn gt_positions(sim: &SensorSim) -> Vec<DVec3> {
    sim.frames
        .iter()
        .map(|f| f.t_world_cam.translation)
        .collect()
}

fn est_positions(est: &[Option<CameraEstimate>]) -> Vec<Option<DVec3>> {
    est.iter()
        .map(|e| {
            e.map(|e| {
                let p = e.p_world_cam;
                DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
            })
        })
        .collect()
}

/// True metres per map unit of each map, from the simulator.
fn true_scales(sim: &SensorSim) -> Vec<(u32, f64)> {
    let mut v: Vec<(u32, f64)> = sim
        .vo
        .iter()
        .filter_map(|m| m.map_from_world.map(|w| (m.pose.map_id, 1.0 / w.scale)))
        .collect();
    v.dedup_by_key(|x| x.0);
    v
}

/// Scale error of frame estimates at trajectory time `t_s` from the session start.
fn scale_err_at(r: &Run, t_s: f64) -> f64 {
    let k = ((t_s * r.sim.config.frame_fps).round() as usize).min(r.est.len() - 1);
    let truths = true_scales(&r.sim);
    scale_error(r.est[k].as_ref().unwrap(), &truths).unwrap()
}

#[test]
fn walk_scale_within_3_percent_and_trajectory_within_5_percent() {
    let c = walk();
    let mut config = SensorConfig::default();
    config.vo.loss_mean_interval_s = None;
    for seed in 1..=4 {
        let r = run(&c, &config, seed);
        let te = trajectory_error(&est_positions(&r.est), &gt_positions(&r.sim)).unwrap();
        let n = r.est.len();
        let t_end = (n - 1) as f64 / config.frame_fps;
        println!(
            "seed {seed}: rms {:.3} m of {:.2} m = {:.2} %, scale err at 3 s {:+.3}, 5 s {:+.3}, end ({t_end:.1} s) {:+.4}; {:?}",
            te.rms_m,
            te.path_m,
            te.rms_percent,
            scale_err_at(&r, 3.0),
            scale_err_at(&r, 5.0),
            scale_err_at(&r, t_end),
            r.counters
        );
        // The clip is 8.2 s: the scale must be within 3 % well before the 10 s of the target.
        assert!(te.rms_percent <= 5.0, "seed {seed}: {} %", te.rms_percent);
        for t in [5.0, t_end] {
            let e = scale_err_at(&r, t);
            assert!(e.abs() <= 0.03, "seed {seed}: scale error {e} at {t} s");
        }
        assert_eq!(r.counters.vo_rejected, 0);
        assert_eq!(r.counters.filter_resets, 0);
    }
}

/// Gravity direction in the camera frame, `R_world_cam^T (0, 0, -1)`.
fn down_in_cam(q: glam::DQuat) -> DVec3 {
    q.inverse() * DVec3::NEG_Z
}

fn dquat(q: [f32; 4]) -> glam::DQuat {
    glam::DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64).normalize()
}

#[test]
fn gravity_direction_is_found() {
    let c = walk();
    let mut config = SensorConfig::default();
    config.vo.loss_mean_interval_s = None;
    let r = run(&c, &config, 7);
    let mut worst = 0.0f64;
    for (e, f) in r.est.iter().zip(&r.sim.frames) {
        if f.t_s - r.sim.frames[0].t_s < 3.0 {
            continue;
        }
        let e = e.expect("an estimate after 3 s");
        let a = down_in_cam(dquat(e.q_world_cam));
        let b = down_in_cam(f.t_world_cam.rotation);
        worst = worst.max(a.angle_between(b).to_degrees());
    }
    println!("gravity direction error after 3 s: worst {worst:.3} deg");
    assert!(worst < 1.0, "gravity direction off by {worst} deg");
}

fn no_loss() -> SensorConfig {
    let mut config = SensorConfig::default();
    config.vo.loss_mean_interval_s = None;
    config
}

fn rms(r: &Run) -> f64 {
    trajectory_error(&est_positions(&r.est), &gt_positions(&r.sim))
        .unwrap()
        .rms_m
}

fn frame_index(sim: &SensorSim, t_rel_s: f64) -> usize {
    ((t_rel_s * sim.config.frame_fps).round() as usize).min(sim.frames.len() - 1)
}

#[test]
fn vo_reset_is_not_a_jump_and_scale_reconverges() {
    let c = walk();
    let sim = SensorSim::new(&c, &no_loss(), 3).unwrap();
    let imu = sim.imu.samples.clone();
    // From 3 s on, the VO starts a new map: new id, 1.6 times the scale, another orientation
    // and origin (as after a re-initialisation).
    let t_reset = sim.frames[frame_index(&sim, 3.0)].t_ns;
    let (k, rot, off) = (
        1.6,
        glam::DQuat::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 0.7),
        DVec3::new(0.4, -0.3, 0.2),
    );
    let mut vo = vo_stream(&sim);
    for (_, p) in vo.iter_mut().filter(|(_, p)| p.t_ns >= t_reset) {
        let x = DVec3::new(
            p.p_map_cam[0] as f64,
            p.p_map_cam[1] as f64,
            p.p_map_cam[2] as f64,
        );
        p.p_map_cam = (k * (rot * x + off)).as_vec3().to_array();
        p.q_map_cam = (rot * dquat(p.q_map_cam)).normalize().as_quat().to_array();
        p.map_id += 1;
    }
    let r = run_with(sim, &imu, &vo, &FusionConfig::default());
    assert_eq!(r.counters.vo_resets, 2, "{:?}", r.counters);
    // Continuity: the frame-to-frame motion around the reset follows the truth.
    let k0 = frame_index(&r.sim, 3.0);
    // The filter's world differs from the simulator's by the yaw gauge: rotate its steps.
    let align = trajectory_error(&est_positions(&r.est), &gt_positions(&r.sim))
        .unwrap()
        .align;
    let yaw = glam::DQuat::from_rotation_z(align.yaw_rad);
    let mut worst = 0.0f64;
    for k in k0 - 5..k0 + 25 {
        let (a, b) = (r.est[k].unwrap(), r.est[k + 1].unwrap());
        let d_est = yaw
            * (DVec3::from(b.p_world_cam.map(|x| x as f64))
                - DVec3::from(a.p_world_cam.map(|x| x as f64)));
        let d_gt =
            r.sim.frames[k + 1].t_world_cam.translation - r.sim.frames[k].t_world_cam.translation;
        let dev = (d_est - d_gt).length();
        if dev > 0.02 {
            println!(
                "frame {k}: step deviation {dev:.4} m, health {:?}",
                b.health
            );
        }
        worst = worst.max(dev);
    }
    // The new map's truth: the old one divided by 1.6.
    let old = true_scales(&r.sim)[0].1;
    let end = r.est.last().unwrap().unwrap();
    let err_end = end.scale as f64 / (old / k) - 1.0;
    println!(
        "reset at 3 s: worst frame-step deviation {:.4} m over 1 s; scale at end {:+.2} % off; rms {:.3} m",
        worst,
        100.0 * err_end,
        rms(&r)
    );
    assert!(
        worst < 0.02,
        "the estimate jumped by {worst} m at the reset"
    );
    assert_eq!(end.map_id, Some(1));
    assert!(err_end.abs() < 0.05, "scale did not re-converge: {err_end}");
}

#[test]
fn imu_faults_are_counted_and_do_not_corrupt_the_state() {
    let c = walk();
    let sim = SensorSim::new(&c, &no_loss(), 5).unwrap();
    let vo = vo_stream(&sim);
    let clean = sim.imu.samples.clone();
    let t_at = |s: f64| sim.frames[frame_index(&sim, s)].t_ns;
    let (gap0, gap1) = (t_at(4.0), t_at(4.0) + 50_000_000);
    let mut faulty: Vec<ImuSample> = Vec::new();
    for s in &clean {
        if s.t_ns >= gap0 && s.t_ns < gap1 {
            continue; // 50 ms of samples missing
        }
        faulty.push(*s);
        if s.t_ns == t_at(5.0) {
            // A stale sample re-delivered (10 ms old).
            let mut old = *s;
            old.t_ns -= 10_000_000;
            faulty.push(old);
        }
        if s.t_ns == t_at(5.5) {
            let mut bad = *s;
            bad.t_ns += 1_000_000;
            bad.gyro_rad_s[1] = f32::NAN;
            faulty.push(bad);
        }
        if s.t_ns == t_at(6.0) {
            let mut bad = *s;
            bad.t_ns += 1_000_000;
            bad.accel_m_s2[2] = f32::INFINITY;
            faulty.push(bad);
        }
    }
    let base = rms(&run_with(
        SensorSim::new(&c, &no_loss(), 5).unwrap(),
        &clean,
        &vo,
        &FusionConfig::default(),
    ));
    let r = run_with(sim, &faulty, &vo, &FusionConfig::default());
    let cn = r.counters;
    println!("faults: rms {:.4} m (clean {base:.4} m); {cn:?}", rms(&r));
    assert_eq!(cn.imu_gaps, 1);
    assert_eq!(cn.imu_out_of_order, 1);
    assert_eq!(cn.imu_non_finite, 2);
    assert_eq!(cn.filter_resets, 0);
    assert!(
        r.est
            .iter()
            .flatten()
            .all(|e| e.p_world_cam.iter().all(|x| x.is_finite()))
    );
    assert!(rms(&r) < base + 0.01, "faults cost {} m", rms(&r) - base);
}

#[test]
fn vo_outlier_is_gated() {
    let c = walk();
    let sim = SensorSim::new(&c, &no_loss(), 6).unwrap();
    let imu = sim.imu.samples.clone();
    let clean_vo = vo_stream(&sim);
    let k = frame_index(&sim, 5.0);
    let units_per_m = sim.vo[k].map_from_world.unwrap().scale;
    let mut vo = clean_vo.clone();
    vo[k].1.p_map_cam[0] += units_per_m as f32; // a 1 m jump on one frame
    let clean = run_with(
        SensorSim::new(&c, &no_loss(), 6).unwrap(),
        &imu,
        &clean_vo,
        &FusionConfig::default(),
    );
    let r = run_with(sim, &imu, &vo, &FusionConfig::default());
    let dev = (0..r.est.len())
        .filter(|&i| r.est[i].is_some() || clean.est[i].is_some())
        .map(|i| {
            let (a, b) = (
                r.est[i].unwrap().p_world_cam,
                clean.est[i].unwrap().p_world_cam,
            );
            (0..3).map(|j| (a[j] - b[j]).powi(2)).sum::<f32>().sqrt()
        })
        .fold(0.0f32, f32::max);
    println!(
        "outlier: rejected {} (clean run {}), worst deviation from the clean run {dev:.5} m",
        r.counters.vo_rejected, clean.counters.vo_rejected
    );
    assert_eq!(r.counters.vo_rejected, clean.counters.vo_rejected + 1);
    assert_eq!(r.counters.vo_reanchors, 0);
    assert!(dev < 0.005, "the outlier moved the estimate by {dev} m");
}

#[test]
fn deterministic_bit_for_bit() {
    let c = walk();
    let a = run(&c, &SensorConfig::default(), 11);
    let b = run(&c, &SensorConfig::default(), 11);
    assert_eq!(a.counters, b.counters);
    assert_eq!(a.est.len(), b.est.len());
    assert!(a.est.iter().filter(|e| e.is_some()).count() > 190);
    for (x, y) in a.est.iter().zip(&b.est) {
        assert_eq!(x.is_some(), y.is_some());
        let (Some(x), Some(y)) = (x, y) else {
            continue;
        };
        assert_eq!(x.t_ns, y.t_ns);
        for k in 0..3 {
            assert_eq!(x.p_world_cam[k].to_bits(), y.p_world_cam[k].to_bits());
            assert_eq!(x.cov_p_m2[k].to_bits(), y.cov_p_m2[k].to_bits());
        }
        for k in 0..4 {
            assert_eq!(x.q_world_cam[k].to_bits(), y.q_world_cam[k].to_bits());
        }
        assert_eq!(x.scale.to_bits(), y.scale.to_bits());
        assert_eq!(x.health, y.health);
    }
}

#[test]
fn latency_is_handled_at_the_image_time() {
    // The same session with the VO delivered at its image time (no latency) and with the
    // default 35-40 ms latency: the re-propagation makes them nearly equal.
    let c = walk();
    let sim = SensorSim::new(&c, &no_loss(), 8).unwrap();
    let imu = sim.imu.samples.clone();
    let late = vo_stream(&sim);
    let now: Vec<(i64, VoPose)> = late.iter().map(|(_, p)| (p.t_ns, *p)).collect();
    let r_late = run_with(sim, &imu, &late, &FusionConfig::default());
    let r_now = run_with(
        SensorSim::new(&c, &no_loss(), 8).unwrap(),
        &imu,
        &now,
        &FusionConfig::default(),
    );
    let (a, b) = (rms(&r_late), rms(&r_now));
    println!("latency: rms {a:.4} m with latency, {b:.4} m without");
    assert_eq!(r_late.counters.vo_late, 0);
    assert!(a < b * 1.1 + 0.002, "latency costs: {a} vs {b}");
}

#[test]
fn defaults_are_the_simulators_sensors() {
    use egopose::tools::sim::imu::{ImuConfig, default_t_cam_imu};
    let f = FusionConfig::default();
    let i = ImuConfig::default();
    let t = default_t_cam_imu();
    let q = glam::DQuat::from_array(f.q_cam_imu);
    assert!(q.angle_between(t.rotation) < 1e-12);
    assert!((DVec3::from(f.p_cam_imu) - t.translation).length() < 1e-12);
    assert_eq!(f.imu_rate_hz, i.rate_hz);
    assert_eq!(f.gravity_m_s2, i.gravity_m_s2);
    // Densities: the datasheet's, doubled (see FusionConfig::default).
    assert!((f.gyro_noise_density / i.gyro.white_density - 2.0).abs() < 1e-12);
    assert!((f.accel_noise_density / i.accel.white_density - 2.0).abs() < 1e-12);
    assert_eq!(f.gyro_bias_walk, i.gyro.bias_walk_density);
    assert_eq!(f.accel_bias_walk, i.accel.bias_walk_density);
    assert!(f.gyro_bias_sigma0 >= i.gyro.turn_on_sigma);
    assert!(f.accel_bias_sigma0 >= i.accel.turn_on_sigma);
}

/// The first 3 s of CMU 135_06 (karate): the head turns and accelerates by several m/s² while
/// the filter finds gravity. The former start-up (40 samples averaged as they came, tilt prior
/// 0.1 rad, no alignment) lost every VO pose after the anchor to the gate (3 of 75 used) and
/// dead-reckoned away (900 % of the path); the default (0.5 s of gyro-compensated samples, a
/// 0.5 rad prior, the first map aligned) uses the VO it is given.
#[test]
fn a_karate_start_keeps_the_vo() {
    let c = clip("tests/data/mocap/cmu_135_06_daz_3s.bvh");
    let sim = SensorSim::new(&c, &SensorConfig::default(), 1).unwrap();
    let imu = sim.imu.samples.clone();
    let vo = vo_stream(&sim);
    let used = |cfg: &FusionConfig| {
        let sim = SensorSim::new(&c, &SensorConfig::default(), 1).unwrap();
        let r = run_with(sim, &imu, &vo, cfg);
        let k = r.counters;
        // Poses before the filter has gravity are late, lost ones never usable.
        let usable = k.vo_received - k.vo_lost - k.vo_late;
        (k.vo_used as f64 / usable as f64, rms(&r))
    };
    let (default, rms_default) = used(&FusionConfig::default());
    let (old, rms_old) = used(&FusionConfig {
        init_samples: 40,
        init_tilt_sigma_rad: 0.1,
        align_min_poses: 0,
        // And its answer to a run of rejections: always re-anchor the map at the IMU's state
        // (now the navigation states are reset from the VO when its motion disagrees).
        jump_rot_tol_rad: f64::INFINITY,
        jump_pos_tol_m: f64::INFINITY,
        ..FusionConfig::default()
    });
    println!(
        "karate start: VO used {default:.2} of the usable (default, rms {rms_default:.3} m), \
         {old:.2} (former start-up, rms {rms_old:.3} m)"
    );
    assert!(default > 0.9, "default config used {default:.2} of the VO");
    assert!(rms_default < 0.1, "default config: rms {rms_default} m");
    assert!(
        old < 0.2,
        "the clip no longer exercises the start-up ({old:.2})"
    );
    drop(sim);
}

/// The first 3 s of CMU 135_03 (karate): a start on which the filter's own linearisation goes
/// wrong. Without the first map's visual-inertial alignment the scale runs onto its floor within
/// eight poses and the gate then rejects the VO (seeds 1-3: 21-267 % of the path, the scale
/// -1 to -99.8 % off); with it, the map is re-run from its first pose with the fitted scale,
/// velocity and tilt (2.0-3.5 %).
#[test]
fn a_start_that_loses_the_scale_is_realigned() {
    let c = clip("tests/data/mocap/cmu_135_03_daz_3s.bvh");
    let go = |cfg: &FusionConfig| {
        let sim = SensorSim::new(&c, &SensorConfig::default(), 2).unwrap();
        let imu = sim.imu.samples.clone();
        let vo = vo_stream(&sim);
        let r = run_with(sim, &imu, &vo, cfg);
        let e = trajectory_error(&est_positions(&r.est), &gt_positions(&r.sim)).unwrap();
        let end = r.est.last().unwrap().unwrap();
        let truth = true_scales(&r.sim)[0].1;
        (e, end.scale as f64 / truth - 1.0, r.counters)
    };
    let (e, scale_err, k) = go(&FusionConfig::default());
    let (e_off, scale_off, _) = go(&FusionConfig {
        align_min_poses: 0,
        ..FusionConfig::default()
    });
    println!(
        "karate 135_03 start ({:.2} m): aligned {:.2} % of the path, scale {:+.2} %; \
         without the alignment {:.2} %, scale {:+.2} %",
        e.path_m,
        e.rms_percent,
        100.0 * scale_err,
        e_off.rms_percent,
        100.0 * scale_off
    );
    assert!(k.vo_alignments >= 1, "{k:?}");
    assert!(
        e.rms_percent < 6.0,
        "aligned: {:.2} % of the path",
        e.rms_percent
    );
    assert!(scale_err.abs() < 0.05, "aligned: scale {scale_err:+.4}");
    assert!(
        scale_off < -0.5,
        "the clip no longer exercises the failure (scale {scale_off:+.3} without alignment)"
    );
}

/// Issue 16's IMU faults mid-walk: a 1 s gap, 0.5 s at the rails (±16 g, ±2000 °/s, the
/// hal's fault injector's figures) and a gyro bias step of 0.05 rad/s. The filter must not call
/// a wrong estimate `Tracking`: every frame it calls so is within 5 cm of the clean run's
/// estimate (the same gauge: the faults come after the start-up). After the fault it resets
/// the navigation states from the VO, earns `Tracking` back within 2 s and, with hysteresis,
/// changes between tracking and not at most twice.
#[test]
fn imu_faults_are_reset_and_never_tracked_while_wrong() {
    use egopose::fusion::FusionHealth;
    let c = walk();
    let sim = SensorSim::new(&c, &no_loss(), 2).unwrap();
    let clean_imu = sim.imu.samples.clone();
    let vo = vo_stream(&sim);
    let cfg = FusionConfig::default();
    let clean = run_with(
        SensorSim::new(&c, &no_loss(), 2).unwrap(),
        &clean_imu,
        &vo,
        &cfg,
    );
    let t0 = sim.frames[0].t_ns;
    let secs = |t: i64| (t - t0) as f64 * 1e-9;
    let rail = |v: f32, r: f32| if v < 0.0 { -r } else { r };
    let faults: [(&str, f64, f64); 3] = [("gap", 4.0, 5.0), ("sat", 4.0, 4.5), ("bias", 4.0, 4.0)];
    for (name, start, end) in faults {
        let mut imu = Vec::new();
        for s in &clean_imu {
            let t = secs(s.t_ns);
            let mut s = *s;
            match name {
                "gap" if (start..end).contains(&t) => continue,
                "sat" if (start..end).contains(&t) => {
                    s.accel_m_s2 = s.accel_m_s2.map(|v| rail(v, 16.0 * 9.80665));
                    s.gyro_rad_s = s.gyro_rad_s.map(|v| rail(v, 2000f32.to_radians()));
                }
                "bias" if t >= start => s.gyro_rad_s = s.gyro_rad_s.map(|v| v + 0.05),
                _ => {}
            }
            imu.push(s);
        }
        let r = run_with(SensorSim::new(&c, &no_loss(), 2).unwrap(), &imu, &vo, &cfg);
        let tracked =
            |e: &Option<CameraEstimate>| e.is_some_and(|e| e.health == FusionHealth::Tracking);
        let mut worst = 0.0f32;
        for (e, ce) in r.est.iter().zip(&clean.est) {
            if let (Some(e), Some(ce)) = (e, ce)
                && e.health == FusionHealth::Tracking
            {
                let d = (0..3)
                    .map(|k| (e.p_world_cam[k] - ce.p_world_cam[k]).powi(2))
                    .sum::<f32>()
                    .sqrt();
                worst = worst.max(d);
            }
        }
        let after: Vec<(f64, bool)> = r
            .est
            .iter()
            .zip(&r.sim.frames)
            .map(|(e, f)| (secs(f.t_ns), tracked(e)))
            .filter(|(t, _)| *t >= end)
            .collect();
        let back = after.iter().find(|(_, tr)| *tr).map(|(t, _)| t - end);
        let changes = after.windows(2).filter(|w| w[0].1 != w[1].1).count();
        println!(
            "{name}: worst tracked deviation from the clean run {worst:.3} m, tracked again {back:?} s after, {changes} changes; {:?}",
            r.counters
        );
        assert!(worst < 0.05, "{name}: tracked while {worst} m off");
        assert!(
            back.is_some_and(|b| b <= 2.0),
            "{name}: tracked again {back:?} s after"
        );
        assert!(
            changes <= 2,
            "{name}: {changes} status changes after the fault"
        );
        assert!(
            r.counters.nav_resets + r.counters.nis_alarms >= 1,
            "{name}: {:?}",
            r.counters
        );
    }
}

/// The other answer to a run of rejections: the VO jumped (a relocalisation it did not
/// announce: every pose from 5 s on 0.5 m off in its map, same map id). Its motion over the
/// rejected run agrees with the IMU's, so the map is re-anchored (the camera estimate does not
/// jump with the VO) rather than the navigation states reset.
#[test]
fn an_unannounced_vo_jump_reanchors_the_map() {
    let c = walk();
    let sim = SensorSim::new(&c, &no_loss(), 4).unwrap();
    let imu = sim.imu.samples.clone();
    let mut vo = vo_stream(&sim);
    let k = frame_index(&sim, 5.0);
    let units_per_m = sim.vo[k].map_from_world.unwrap().scale as f32;
    let t_jump = sim.frames[k].t_ns;
    for (_, p) in vo.iter_mut().filter(|(_, p)| p.t_ns >= t_jump) {
        p.p_map_cam[1] += 0.5 * units_per_m;
    }
    let clean = run_with(
        SensorSim::new(&c, &no_loss(), 4).unwrap(),
        &imu,
        &vo_stream(&sim),
        &FusionConfig::default(),
    );
    let r = run_with(sim, &imu, &vo, &FusionConfig::default());
    let largest_step = |r: &Run| {
        r.est
            .windows(2)
            .filter_map(|w| {
                let (a, b) = (w[0]?.p_world_cam, w[1]?.p_world_cam);
                Some((0..3).map(|j| (a[j] - b[j]).powi(2)).sum::<f32>().sqrt())
            })
            .fold(0.0f32, f32::max)
    };
    let (step, base) = (largest_step(&r), largest_step(&clean));
    println!(
        "VO jump: largest frame-to-frame step {step:.3} m (clean run {base:.3} m); {:?}",
        r.counters
    );
    assert_eq!(r.counters.vo_reanchors, 1);
    assert_eq!(r.counters.nav_resets, 0);
    assert!(step < base + 0.05, "the estimate jumped {step} m");
}

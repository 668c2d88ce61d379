//! Sensor simulation: trajectory derivatives, IMU physics and frames, noise statistics, VO model,
//! determinism. Run with `cargo test -p egopose --test sim_sensors -- --nocapture` to see the
//! measured numbers.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
use egopose::hal::{ImuSample, VoState};
use egopose::tools::mocap::rig::RigidPose;
use egopose::tools::mocap::{Clip, ImportOptions, import_path};
use egopose::tools::sim::imu::{
    self, ImuConfig, STANDARD_GRAVITY, TriadNoise, allan_deviation, default_t_cam_imu,
    ideal_reading,
};
use egopose::tools::sim::sensors::{SensorConfig, SensorSim, stream_rng};
use egopose::tools::sim::trajectory::{Trajectory, exp_so3, log_so3};
use egopose::tools::sim::vo::{self, VoConfig};
use glam::{DQuat, DVec3};
use std::path::Path;

/// The bundled walking clip (CMU 131_01, "start, walk, stop"), at its source rate.
fn walk_clip() -> Clip {
    let opts = ImportOptions {
        fps: 120.0,
        ..Default::default()
    };
    import_path(Path::new("tests/data/mocap/cmu_131_01_bvh11.bvh"), &opts).unwrap()
}

/// CMU 01_01 (forward jumps, turn around), 10 s: the hard case for the IMU.
fn jump_clip() -> Clip {
    let opts = ImportOptions {
        fps: 120.0,
        ..Default::default()
    };
    import_path(
        Path::new("tests/data/mocap/cmu_01_01_cgspeed_10s.bvh"),
        &opts,
    )
    .unwrap()
}

fn v(a: [f32; 3]) -> DVec3 {
    DVec3::new(a[0] as f64, a[1] as f64, a[2] as f64)
}

/// Times to probe: random-ish points, knots, just either side of knots, and the span's ends.
fn probe_times(t: &Trajectory) -> Vec<f64> {
    let (a, b, dt) = (t.start_s(), t.end_s(), t.knot_spacing_s());
    let mut ts = vec![a + 1e-4, b - 1e-4];
    for k in [1usize, 7, 100, 333, 500] {
        let tk = a + k as f64 * dt;
        if tk < b - 1e-3 {
            ts.extend([tk, tk + 1e-9, tk - 1e-9]);
        }
    }
    for i in 0..40 {
        ts.push(a + (b - a) * (0.013 + 0.024 * i as f64));
    }
    ts
}

fn near_knot(t: &Trajectory, time: f64, within: f64) -> bool {
    let x = (time - t.start_s()) / t.knot_spacing_s();
    (x - x.round()).abs() * t.knot_spacing_s() < within
}

#[test]
fn trajectory_derivatives_match_finite_differences() {
    let traj = Trajectory::from_clip(&walk_clip()).unwrap();
    let h = 1e-5;
    let (mut ev, mut ea, mut ew, mut edw) = (0f64, 0f64, 0f64, 0f64);
    for t in probe_times(&traj) {
        let t = t.clamp(traj.start_s() + h, traj.end_s() - h);
        let k = traj.kinematics(t);
        let (p1, q1) = traj.pose_at(t + h);
        let (p0, q0) = traj.pose_at(t - h);
        let v_fd = (p1 - p0) / (2.0 * h);
        let a_fd = (traj.velocity(t + h) - traj.velocity(t - h)) / (2.0 * h);
        let w_fd = log_so3(q0.inverse() * q1) / (2.0 * h);
        let dw_fd =
            (traj.angular_velocity_body(t + h) - traj.angular_velocity_body(t - h)) / (2.0 * h);
        // Relative to the signal's size (the walk's velocities are ~1 m/s, rates ~1 rad/s).
        ev = ev.max((k.v_world - v_fd).length() / (1.0 + v_fd.length()));
        ew = ew.max((k.w_cam - w_fd).length() / (1.0 + w_fd.length()));
        // The acceleration has kinks at the knots (a cubic's second derivative is piecewise
        // linear), where a difference quotient straddling a knot is off by ~h * jerk jump:
        // second derivatives are compared away from knots (continuity at knots is its own test).
        if !near_knot(&traj, t, 2.0 * h) {
            ea = ea.max((k.a_world - a_fd).length() / (1.0 + a_fd.length()));
            edw = edw.max((k.dw_cam - dw_fd).length() / (1.0 + dw_fd.length()));
        }
        // kinematics() agrees with the separate accessors.
        assert_eq!(k.v_world, traj.velocity(t));
        assert_eq!(k.a_world, traj.acceleration_world(t));
        assert_eq!(k.w_cam, traj.angular_velocity_body(t));
        assert_eq!(k.dw_cam, traj.angular_acceleration_body(t));
    }
    println!(
        "derivative vs central difference (relative): v {ev:.1e} a {ea:.1e} w {ew:.1e} dw {edw:.1e}"
    );
    assert!(ev < 1e-6 && ea < 1e-5 && ew < 1e-6 && edw < 1e-5);
    // A wrong basis or a dropped term would be off by O(1): e.g. a body rate taken in the
    // world frame instead.
    let t = traj.start_s() + 2.345;
    let k = traj.kinematics(t);
    assert!((k.q_world_cam * k.w_cam - k.w_cam).length() > 0.01 * k.w_cam.length());
}

#[test]
fn trajectory_is_continuous_across_knots_and_clamped_outside() {
    let traj = Trajectory::from_clip(&walk_clip()).unwrap();
    let dt = traj.knot_spacing_s();
    for k in [1usize, 50, 400] {
        let tk = traj.start_s() + k as f64 * dt;
        let (a, b) = (traj.kinematics(tk - 1e-10), traj.kinematics(tk + 1e-10));
        assert!((a.p_world_cam - b.p_world_cam).length() < 1e-9);
        assert!((a.v_world - b.v_world).length() < 1e-7);
        // C2: acceleration and angular acceleration are continuous too.
        assert!(
            (a.a_world - b.a_world).length() < 1e-4,
            "{:?} {:?}",
            a.a_world,
            b.a_world
        );
        assert!((a.w_cam - b.w_cam).length() < 1e-7);
        assert!((a.dw_cam - b.dw_cam).length() < 1e-4);
    }
    assert_eq!(
        traj.pose_at(traj.start_s() - 5.0),
        traj.pose_at(traj.start_s())
    );
    assert_eq!(traj.pose_at(traj.end_s() + 5.0), traj.pose_at(traj.end_s()));
}

#[test]
fn constant_angular_velocity_is_reproduced_exactly() {
    // Equally spaced geodesic control rotations: the cumulative spline turns at exactly that
    // rate (its cumulative basis sums to u + 1), with zero angular acceleration.
    let w = DVec3::new(0.3, -1.1, 0.7);
    let dt = 0.01;
    let poses: Vec<RigidPose> = (0..50)
        .map(|k| RigidPose {
            rotation: exp_so3(w * (k as f64 * dt)),
            translation: DVec3::new(1.0, 2.0, 1.6),
        })
        .collect();
    let traj = Trajectory::from_poses(0.0, dt, &poses).unwrap();
    for t in [0.0, 0.0123, 0.25, 0.4899] {
        let k = traj.kinematics(t);
        assert!((k.w_cam - w).length() < 1e-12, "{:?}", k.w_cam);
        assert!(k.dw_cam.length() < 1e-10);
        assert!(k.v_world.length() < 1e-10 && k.a_world.length() < 1e-8);
        assert!(k.q_world_cam.angle_between(exp_so3(w * t)) < 1e-12);
    }
}

#[test]
fn bad_trajectory_input_is_rejected_with_a_reason() {
    let mut clip = walk_clip();
    clip.frames.truncate(1);
    let e = Trajectory::from_clip(&clip).unwrap_err();
    assert!(e.to_string().contains("cmu_131_01_bvh11") && e.message.contains("at least 2"));
    let mut clip = walk_clip();
    clip.frames[5].t_world_cam.translation.x = f64::NAN;
    let e = Trajectory::from_clip(&clip).unwrap_err();
    assert!(e.message.contains("frame 5"), "{e}");
    let e = Trajectory::from_poses(0.0, 0.0, &[RigidPose::IDENTITY; 3]).unwrap_err();
    assert!(e.message.contains("spacing"));
}

#[test]
fn a_static_tilted_imu_reads_gravity_up_and_no_rotation() {
    // A camera pitched and rolled; the IMU (non-trivially rotated in the camera) must read
    // +g along the world's up axis, expressed in the IMU frame, and zero rate.
    let q_world_cam = DQuat::from_euler(glam::EulerRot::ZYX, 0.7, -0.4, 2.6);
    let pose = RigidPose {
        rotation: q_world_cam,
        translation: DVec3::new(0.5, -1.0, 1.6),
    };
    let traj = Trajectory::constant(pose, 0.0, 2.0);
    let cfg = ImuConfig::default().noise_free();
    let s = imu::simulate(&traj, &cfg, 0, stream_rng(1, 1));
    assert_eq!(s.samples.len(), 801);
    let q_world_imu = q_world_cam * cfg.t_cam_imu.rotation;
    let up_in_imu = q_world_imu.inverse() * DVec3::Z;
    for smp in &s.samples {
        let f = v(smp.accel_m_s2);
        assert!((f.length() - STANDARD_GRAVITY).abs() < 1e-5, "{f}");
        assert!((f.normalize() - up_in_imu).length() < 1e-6);
        // Rotated back into the world, it points up (+z): not down, not in camera axes.
        let f_world = q_world_imu * f;
        assert!((f_world - DVec3::new(0.0, 0.0, STANDARD_GRAVITY)).length() < 1e-5);
        assert!(v(smp.gyro_rad_s).length() < 1e-12, "{:?}", smp.gyro_rad_s);
    }
    // The IMU axes differ from the camera's: the camera-frame reading would be different.
    let up_in_cam = q_world_cam.inverse() * DVec3::Z;
    assert!((up_in_cam - up_in_imu).length() > 0.5);
}

#[test]
fn pure_rotation_about_the_camera_centre_gives_the_centripetal_term_at_the_imu() {
    let w_world = DVec3::new(0.0, 0.0, 3.0); // 3 rad/s about the vertical (a quick head turn)
    let dt = 0.005;
    let q0 = DQuat::from_rotation_x(2.0); // camera looking down and forward
    let poses: Vec<RigidPose> = (0..200)
        .map(|k| RigidPose {
            rotation: exp_so3(w_world * (k as f64 * dt)) * q0,
            translation: DVec3::new(0.0, 0.0, 1.6),
        })
        .collect();
    let traj = Trajectory::from_poses(0.0, dt, &poses).unwrap();
    let cfg = ImuConfig::default().noise_free();
    for t in [0.1, 0.5, 0.77] {
        let k = traj.kinematics(t);
        let r = ideal_reading(&k, &cfg.t_cam_imu, cfg.gravity_m_s2);
        let q_world_imu = k.q_world_cam * cfg.t_cam_imu.rotation;
        let lever_world = k.q_world_cam * cfg.t_cam_imu.translation;
        // Expected: a = w x (w x r) (no tangential term: constant rate), so f = a + g up.
        let a = w_world.cross(w_world.cross(lever_world));
        let expect = q_world_imu.inverse() * (a + DVec3::new(0.0, 0.0, STANDARD_GRAVITY));
        assert!(
            (r.accel - expect).length() < 1e-9,
            "{} vs {}",
            r.accel,
            expect
        );
        // Centripetal magnitude: w^2 times the lever arm's horizontal distance from the axis.
        let rho = DVec3::new(lever_world.x, lever_world.y, 0.0).length();
        assert!((a.length() - 9.0 * rho).abs() < 1e-9 && rho > 0.01);
        assert!((q_world_imu * r.gyro - w_world).length() < 1e-9);
    }
}

#[test]
fn lever_arm_matches_the_second_derivative_of_the_imu_position() {
    // Independent of the rigid-body formula: differentiate the IMU's own world position.
    let traj = Trajectory::from_clip(&jump_clip()).unwrap();
    let cfg = ImuConfig::default().noise_free();
    let l = cfg.t_cam_imu.translation;
    let p_imu = |t: f64| {
        let (p, q) = traj.pose_at(t);
        p + q * l
    };
    let h = 1e-4;
    let mut worst = 0f64;
    for t in probe_times(&traj) {
        let t = t.clamp(traj.start_s() + h, traj.end_s() - h);
        if near_knot(&traj, t, 2.0 * h) {
            continue;
        }
        let a_fd = (p_imu(t + h) - 2.0 * p_imu(t) + p_imu(t - h)) / (h * h);
        let k = traj.kinematics(t);
        let q_world_imu = k.q_world_cam * cfg.t_cam_imu.rotation;
        let r = ideal_reading(&k, &cfg.t_cam_imu, cfg.gravity_m_s2);
        let a_sim = q_world_imu * r.accel - DVec3::new(0.0, 0.0, STANDARD_GRAVITY);
        worst = worst.max((a_sim - a_fd).length());
    }
    println!("IMU acceleration vs 2nd difference of the IMU position: {worst:.1e} m/s^2");
    assert!(worst < 1e-3);
}

/// Strapdown integration of IMU samples in the world (gravity known), from the true initial
/// IMU pose and velocity: rotation by the second-order Magnus step, velocity and position
/// exact for an acceleration linear within a step. Returns the camera poses at the samples.
fn integrate(samples: &[ImuSample], cfg: &ImuConfig, traj: &Trajectory) -> Vec<(DVec3, DQuat)> {
    let t_cam_imu = cfg.t_cam_imu;
    let k0 = traj.kinematics(traj.start_s());
    let mut q = k0.q_world_cam * t_cam_imu.rotation;
    let mut p = k0.p_world_cam + k0.q_world_cam * t_cam_imu.translation;
    let mut vel = k0.v_world + k0.q_world_cam * k0.w_cam.cross(t_cam_imu.translation);
    let g = DVec3::new(0.0, 0.0, -cfg.gravity_m_s2);
    let t_imu_cam = t_cam_imu.inverse();
    let mut out = Vec::with_capacity(samples.len());
    let cam = |q: DQuat, p: DVec3| (p + q * t_imu_cam.translation, q * t_imu_cam.rotation);
    out.push(cam(q, p));
    for w in samples.windows(2) {
        let dt = (w[1].t_ns - w[0].t_ns) as f64 * 1e-9;
        let (w0, w1) = (v(w[0].gyro_rad_s), v(w[1].gyro_rad_s));
        let q1 = q * exp_so3(0.5 * (w0 + w1) * dt + w0.cross(w1) * (dt * dt / 12.0));
        let a0 = q * v(w[0].accel_m_s2) + g;
        let a1 = q1 * v(w[1].accel_m_s2) + g;
        p += vel * dt + (2.0 * a0 + a1) * (dt * dt / 6.0);
        vel += 0.5 * (a0 + a1) * dt;
        q = q1.normalize();
        out.push(cam(q, p));
    }
    out
}

fn integration_error(clip: &Clip, rate_hz: f64) -> (f64, f64, f64) {
    let traj = Trajectory::from_clip(clip).unwrap();
    let cfg = ImuConfig {
        rate_hz,
        ..ImuConfig::default().noise_free()
    };
    let s = imu::simulate(&traj, &cfg, 0, stream_rng(0, 1));
    let poses = integrate(&s.samples, &cfg, &traj);
    let (mut ep, mut er) = (0f64, 0f64);
    for (smp, (p, q)) in s.samples.iter().zip(&poses) {
        let (pt, qt) = traj.pose_at(traj.start_s() + smp.t_ns as f64 * 1e-9);
        ep = ep.max((*p - pt).length());
        er = er.max(q.angle_between(qt));
    }
    (traj.duration_s(), ep, er.to_degrees())
}

#[test]
fn integrating_the_noise_free_imu_reproduces_the_camera_trajectory() {
    for (name, clip) in [("walk 131_01", walk_clip()), ("jumps 01_01", jump_clip())] {
        let (dur, ep, er) = integration_error(&clip, 400.0);
        println!(
            "{name}: {dur:.2} s at 400 Hz: max position error {:.3} mm, rotation {er:.5} deg",
            ep * 1e3
        );
        assert!(dur > 8.0);
        assert!(ep < 0.005, "{name}: position drift {ep} m");
        assert!(er < 0.01, "{name}: rotation drift {er} deg");
    }
    // The bound is the integrator's, not luck: at 100 Hz the same integration is worse.
    let (_, ep100, _) = integration_error(&jump_clip(), 100.0);
    let (_, ep400, _) = integration_error(&jump_clip(), 400.0);
    println!("jumps at 100 Hz: {:.3} mm", ep100 * 1e3);
    assert!(ep100 > ep400);
}

#[test]
fn a_frame_error_would_break_the_integration() {
    // Sanity of the test above: integrating with the camera frame taken for the IMU frame (a
    // missing extrinsic rotation) drifts by metres.
    let clip = walk_clip();
    let traj = Trajectory::from_clip(&clip).unwrap();
    let cfg = ImuConfig::default().noise_free();
    let s = imu::simulate(&traj, &cfg, 0, stream_rng(0, 1));
    let wrong = ImuConfig {
        t_cam_imu: RigidPose {
            rotation: DQuat::IDENTITY,
            ..default_t_cam_imu()
        },
        ..cfg
    };
    let poses = integrate(&s.samples, &wrong, &traj);
    let (p_end, _) = poses[poses.len() - 1];
    let (p_true, _) = traj.pose_at(traj.end_s());
    assert!((p_end - p_true).length() > 1.0);
}

fn sensor_config() -> SensorConfig {
    SensorConfig {
        vo: VoConfig {
            loss_mean_interval_s: Some(3.0),
            ..VoConfig::default()
        },
        ..SensorConfig::default()
    }
}

#[test]
fn same_seed_is_bit_identical_and_different_seeds_differ() {
    let clip = walk_clip();
    let cfg = sensor_config();
    let a = SensorSim::new(&clip, &cfg, 7).unwrap();
    let b = SensorSim::new(&clip, &cfg, 7).unwrap();
    let c = SensorSim::new(&clip, &cfg, 8).unwrap();
    let bits = |s: &SensorSim| -> (Vec<u32>, Vec<u32>) {
        let imu = s
            .imu
            .samples
            .iter()
            .flat_map(|m| {
                m.gyro_rad_s
                    .iter()
                    .chain(&m.accel_m_s2)
                    .map(|x| x.to_bits())
            })
            .collect();
        let vo =
            s.vo.iter()
                .flat_map(|m| {
                    let p = &m.pose;
                    p.p_map_cam
                        .iter()
                        .chain(&p.q_map_cam)
                        .map(|x| x.to_bits())
                        .chain([p.map_id, (m.delivered_ns - p.t_ns) as u32])
                })
                .collect();
        (imu, vo)
    };
    let (ia, va) = bits(&a);
    let (ib, vb) = bits(&b);
    let (ic, vc) = bits(&c);
    assert!(ia == ib && va == vb);
    assert_eq!(a.imu.samples, b.imu.samples);
    assert_eq!(a.vo, b.vo);
    assert_eq!(a.frames, b.frames);
    assert_eq!(ia.len(), ic.len());
    let differ = ia.iter().zip(&ic).filter(|(x, y)| x != y).count();
    assert!(differ > ia.len() * 9 / 10, "{differ} of {}", ia.len());
    assert_ne!(va, vc);
    // The streams are independent: switching the VO off leaves the IMU's draws unchanged.
    let no_vo = SensorConfig {
        vo: VoConfig::ideal(),
        ..cfg
    };
    assert_eq!(
        SensorSim::new(&clip, &no_vo, 7).unwrap().imu.samples,
        a.imu.samples
    );
}

#[test]
fn session_streams_cover_the_clip_in_time_order_on_one_clock() {
    let clip = walk_clip();
    let cfg = SensorConfig {
        t0_ns: 1_000_000_000,
        ..sensor_config()
    };
    let s = SensorSim::new(&clip, &cfg, 3).unwrap();
    let dur = s.trajectory.duration_s();
    assert_eq!(s.imu.samples.len(), (dur * 400.0).floor() as usize + 1);
    assert_eq!(s.frames.len(), (dur * 25.0).floor() as usize + 1);
    assert_eq!(s.vo.len(), s.frames.len());
    assert_eq!(s.imu.samples[0].t_ns, 1_000_000_000);
    assert_eq!(s.imu.samples[1].t_ns - s.imu.samples[0].t_ns, 2_500_000);
    assert!(s.imu.samples.windows(2).all(|w| w[1].t_ns > w[0].t_ns));
    assert!(
        s.vo.windows(2)
            .all(|w| w[1].delivered_ns >= w[0].delivered_ns)
    );
    for (f, m) in s.frames.iter().zip(&s.vo) {
        assert_eq!(m.pose.t_ns, f.t_ns);
        assert_eq!(s.t_ns_at(f.t_s), f.t_ns);
        // Ground truth is the spline at the frame time, from either clock.
        assert_eq!(f.t_world_cam, s.trajectory.rigid_pose_at(f.t_s));
        let gt = s.ground_truth_at(f.t_ns);
        assert!((gt.translation - f.t_world_cam.translation).length() < 1e-8);
    }
}

/// Mean and standard deviation of one axis.
fn mean_std(x: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = x.clone().count() as f64;
    let m = x.clone().sum::<f64>() / n;
    let var = x.map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

fn static_run(cfg: &ImuConfig, seconds: f64, seed: u64) -> imu::ImuStream {
    let pose = RigidPose {
        rotation: DQuat::from_rotation_y(0.3),
        translation: DVec3::ZERO,
    };
    imu::simulate(
        &Trajectory::constant(pose, 0.0, seconds),
        cfg,
        0,
        stream_rng(seed, 1),
    )
}

#[test]
fn white_noise_matches_the_configured_density() {
    let base = ImuConfig::default();
    let cfg = ImuConfig {
        gyro: TriadNoise {
            bias_walk_density: 0.0,
            turn_on_sigma: 0.0,
            ..base.gyro
        },
        accel: TriadNoise {
            bias_walk_density: 0.0,
            turn_on_sigma: 0.0,
            ..base.accel
        },
        ..base
    };
    let s = static_run(&cfg, 250.0, 11); // 100k samples
    let truth = static_run(&cfg.noise_free(), 250.0, 11);
    for axis in 0..3 {
        let g = s.samples.iter().map(|m| m.gyro_rad_s[axis] as f64);
        let a = s
            .samples
            .iter()
            .zip(&truth.samples)
            .map(|(m, t)| (m.accel_m_s2[axis] - t.accel_m_s2[axis]) as f64);
        let (gm, gs) = mean_std(g);
        let (_, as_) = mean_std(a);
        let expect_g = base.gyro.white_density * 400f64.sqrt();
        let expect_a = base.accel.white_density * 400f64.sqrt();
        println!(
            "axis {axis}: gyro std {gs:.3e} (model {expect_g:.3e}), accel std {as_:.3e} (model {expect_a:.3e})"
        );
        assert!((gs / expect_g - 1.0).abs() < 0.02 && (as_ / expect_a - 1.0).abs() < 0.02);
        assert!(gm.abs() < 4.0 * expect_g / (s.samples.len() as f64).sqrt());
    }
}

#[test]
fn allan_deviation_of_a_simulated_static_run_matches_the_model() {
    // Full default model (white + walk + turn-on), 2000 s: the slope -1/2 region gives the
    // noise density at tau = 1 s, the +1/2 region the random walk.
    let cfg = ImuConfig::default();
    let secs = 2000.0;
    let s = static_run(&cfg, secs, 5);
    let tau0 = 1.0 / cfg.rate_hz;
    // tau = 1 s and tau = 200 s (m = 80 000 of 800 000 samples: 10 clusters).
    let factors = [400usize, 80_000];
    for axis in 0..3 {
        let g: Vec<f64> = s
            .samples
            .iter()
            .map(|m| m.gyro_rad_s[axis] as f64)
            .collect();
        let adev = allan_deviation(&g, tau0, &factors);
        let at = |tau: f64| {
            adev.iter()
                .min_by(|a, b| (a.0 - tau).abs().total_cmp(&(b.0 - tau).abs()))
                .copied()
                .unwrap()
        };
        let (t1, a1) = at(1.0);
        assert!((t1 - 1.0).abs() < 1e-9);
        let rel1 = a1 / cfg.gyro.allan_deviation(1.0) - 1.0;
        let rel_density = a1 / cfg.gyro.white_density - 1.0;
        let (t2, a2) = at(200.0);
        let rel2 = a2 / cfg.gyro.allan_deviation(t2) - 1.0;
        println!(
            "gyro axis {axis}: ADEV(1 s) {a1:.3e} vs model {:.3e} ({:+.1} %), density {:.3e} ({:+.1} %); ADEV({t2:.0} s) {a2:.3e} vs model {:.3e} ({:+.1} %)",
            cfg.gyro.allan_deviation(1.0),
            rel1 * 100.0,
            cfg.gyro.white_density,
            rel_density * 100.0,
            cfg.gyro.allan_deviation(t2),
            rel2 * 100.0
        );
        // At tau = 1 s: 2000 clusters, ~2 % estimate spread; the walk lifts the model 2.7 %
        // above the density, which is still the reading of the -1/2 slope at 1 s within 6 %.
        assert!(rel1.abs() < 0.04 && rel_density.abs() < 0.06);
        // At tau = 200 s only ~10 clusters: the estimate's own spread is ~25 %.
        assert!(rel2.abs() < 0.5);
    }
}

#[test]
fn turn_on_bias_and_bias_walk_have_the_configured_spread() {
    let cfg = ImuConfig::default();
    // Turn-on bias: one draw per session; over 400 sessions (1200 axis draws) its std is the
    // configured sigma within ~4 % (2 sigma of the estimate).
    let mut b0 = Vec::new();
    let mut b_end = Vec::new();
    for seed in 0..400u64 {
        let s = static_run(&cfg, 10.0, seed);
        b0.extend(s.bias[0].gyro.to_array());
        let last = s.bias[s.bias.len() - 1].gyro - s.bias[0].gyro;
        b_end.extend(last.to_array());
    }
    let (_, s0) = mean_std(b0.iter().copied());
    assert!((s0 / cfg.gyro.turn_on_sigma - 1.0).abs() < 0.08, "{s0}");
    // Bias walk after 10 s: sigma_b sqrt(10 s).
    let (_, sw) = mean_std(b_end.iter().copied());
    let expect = cfg.gyro.bias_walk_density * 10f64.sqrt();
    println!(
        "turn-on bias std {s0:.3e} (model {:.3e}); walk over 10 s {sw:.3e} (model {expect:.3e})",
        cfg.gyro.turn_on_sigma
    );
    assert!((sw / expect - 1.0).abs() < 0.08);
    // The recorded bias is the one in the samples: sample mean = truth + mean bias.
    let s = static_run(&cfg, 10.0, 1);
    let truth = static_run(&cfg.noise_free(), 10.0, 1);
    let n = s.samples.len() as f64;
    let mean_err: DVec3 = s
        .samples
        .iter()
        .zip(&truth.samples)
        .zip(&s.bias)
        .map(|((m, t), b)| v(m.accel_m_s2) - v(t.accel_m_s2) - b.accel)
        .sum::<DVec3>()
        / n;
    assert!(mean_err.length() < 5.0 * cfg.accel.white_density * 400f64.sqrt() / n.sqrt());
}

#[test]
fn ideal_vo_is_the_ground_truth() {
    let clip = walk_clip();
    let cfg = SensorConfig {
        vo: VoConfig::ideal(),
        ..SensorConfig::default()
    };
    let s = SensorSim::new(&clip, &cfg, 1).unwrap();
    for (f, m) in s.frames.iter().zip(&s.vo) {
        assert_eq!(m.pose.state, VoState::Tracking);
        assert_eq!(m.pose.map_id, 0);
        assert_eq!(m.delivered_ns, m.pose.t_ns);
        let p = v(m.pose.p_map_cam);
        let q = quat(m.pose.q_map_cam);
        assert!((p - f.t_world_cam.translation).length() < 1e-6);
        assert!(q.angle_between(f.t_world_cam.rotation) < 1e-6);
    }
}

fn quat(q: [f32; 4]) -> DQuat {
    DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64).normalize()
}

#[test]
fn vo_is_a_similarity_of_the_world_with_noise_and_resets_on_loss() {
    let clip = walk_clip();
    let vc = VoConfig {
        loss_mean_interval_s: Some(2.0),
        ..VoConfig::default()
    };
    let cfg = SensorConfig {
        vo: vc,
        ..SensorConfig::default()
    };
    let mut resets = 0;
    let mut lost_runs = Vec::new();
    for seed in 0..20u64 {
        let s = SensorSim::new(&clip, &cfg, seed).unwrap();
        let mut prev: Option<&vo::VoMeasurement> = None;
        let mut lost_since: Option<f64> = None;
        for (f, m) in s.frames.iter().zip(&s.vo) {
            let lat = (m.delivered_ns - m.pose.t_ns) as f64 * 1e-9;
            assert!(lat >= vc.latency_s - 1e-9 && lat <= vc.latency_s + vc.latency_jitter_s + 1e-3);
            if f.t_s < vc.init_s - 1e-9 {
                assert_eq!(m.pose.state, VoState::Lost, "before the first map");
                assert!(m.map_from_world.is_none());
                continue;
            }
            let mw = m.map_from_world.expect("a map after init");
            assert!(mw.scale >= 0.5 && mw.scale <= 2.0);
            match m.pose.state {
                VoState::Tracking => {
                    // The reported pose is the true map pose within the white noise.
                    let p_true = mw.apply(f.t_world_cam.translation);
                    let q_true = mw.rotation * f.t_world_cam.rotation;
                    let dp = (v(m.pose.p_map_cam) - p_true).length() / mw.scale;
                    assert!(dp < 6.0 * vc.position_noise_m, "{dp}");
                    assert!(
                        quat(m.pose.q_map_cam).angle_between(q_true) < 6.0 * vc.rotation_noise_rad
                    );
                    if let Some(p) = prev {
                        if p.pose.state == VoState::Lost && p.map_from_world.is_some() {
                            // Re-initialised: a new map id, anchored at this camera.
                            assert_eq!(m.pose.map_id, p.pose.map_id + 1);
                            assert!(v(m.pose.p_map_cam).length() < 1e-6);
                            assert!(quat(m.pose.q_map_cam).angle_between(DQuat::IDENTITY) < 1e-6);
                            resets += 1;
                            let since = lost_since.take().unwrap();
                            lost_runs.push(f.t_s - since);
                        } else {
                            assert_eq!(m.pose.map_id, p.pose.map_id);
                        }
                    }
                }
                VoState::Lost => {
                    let p = prev.unwrap();
                    // Lost frames repeat the last valid pose under the old map id.
                    assert_eq!(m.pose.p_map_cam, p.pose.p_map_cam);
                    assert_eq!(m.pose.q_map_cam, p.pose.q_map_cam);
                    assert_eq!(m.pose.map_id, p.pose.map_id);
                    if p.pose.state == VoState::Tracking {
                        lost_since = Some(f.t_s);
                    }
                }
            }
            prev = Some(m);
        }
    }
    let (lo, hi) = lost_runs
        .iter()
        .fold((f64::INFINITY, 0f64), |(a, b), &x| (a.min(x), b.max(x)));
    println!("{resets} resets in 20 sessions of 8.3 s; lost for {lo:.2}-{hi:.2} s");
    // ~8 s / (2 s + 1.25 s) ~ 2.4 losses per session expected.
    assert!(resets > 20 && resets < 80);
    // A loss lasts 0.5-2 s; the reset happens on the first frame after it (+1 frame period).
    assert!(lo >= 0.5 - 1e-9 && hi <= 2.0 + 0.04 + 1e-9);
}

#[test]
fn vo_drift_grows_as_configured() {
    // Only drift on: yaw random walk over time, position random walk over the path.
    let clip = walk_clip();
    let vc = VoConfig {
        map_from_camera: false,
        scale_range: (1.0, 1.0),
        position_noise_m: 0.0,
        rotation_noise_rad: 0.0,
        init_s: 0.0,
        loss_mean_interval_s: None,
        ..VoConfig::default()
    };
    let traj = Trajectory::from_clip(&clip).unwrap();
    let times: Vec<(f64, i64)> = (0..200)
        .map(|k| {
            let t = k as f64 * 0.04;
            (t, (t * 1e9) as i64)
        })
        .collect();
    let path: f64 = times
        .windows(2)
        .map(|w| (traj.pose_at(w[1].0).0 - traj.pose_at(w[0].0).0).length())
        .sum();
    let dur = times[times.len() - 1].0;
    let (mut yaws, mut pos) = (Vec::new(), Vec::new());
    let (mut step_err2, mut step_len2) = (0.0, 0.0);
    for seed in 0..300u64 {
        let out = vo::simulate(&traj, &vc, &times, stream_rng(seed, 2));
        // Frame-to-frame: the error added per step is ~1 % of the step (smooth drift), not a
        // white jump per frame.
        for (w, tw) in out.windows(2).zip(times.windows(2)) {
            let (p0, _) = traj.pose_at(tw[0].0);
            let (p1, _) = traj.pose_at(tw[1].0);
            let e0 = w[0].map_from_world.unwrap().apply(p0) - p0;
            let e1 = w[1].map_from_world.unwrap().apply(p1) - p1;
            step_err2 += (e1 - e0).length_squared();
            step_len2 += (p1 - p0).length_squared();
        }
        let last = out.last().unwrap().map_from_world.unwrap();
        let (axis, ang) = last.rotation.to_axis_angle();
        yaws.push(ang * axis.z.signum());
        assert!(
            axis.z.abs() > 0.999 || ang < 1e-9,
            "drift is about the vertical only"
        );
        // Position error of the camera at the end.
        let (p, _) = traj.pose_at(dur);
        pos.push(last.apply(p) - p);
    }
    let (_, sy) = mean_std(yaws.iter().copied());
    let expect_y = vc.yaw_walk_rad_per_sqrt_s * dur.sqrt();
    println!(
        "yaw drift after {dur:.1} s: std {:.3} deg (model {:.3}); path {path:.2} m",
        sy.to_degrees(),
        expect_y.to_degrees()
    );
    assert!((sy / expect_y - 1.0).abs() < 0.15);
    // Position error: at least the direct walk (yaw about the current camera adds to it).
    let (_, sx) = mean_std(pos.iter().map(|p| p.z));
    let (r, l) = (vc.position_drift_rate, vc.position_drift_corr_m);
    let expect_p = (2.0 * r * r * l * l * (path / l - 1.0 + (-path / l).exp())).sqrt();
    println!("vertical drift std {sx:.3} m (model {expect_p:.3}, yaw does not move z)");
    assert!((sx / expect_p - 1.0).abs() < 0.15);
    let step_rel = (step_err2 / step_len2).sqrt();
    println!(
        "frame-to-frame drift: {:.2} % of the step (rms)",
        step_rel * 100.0
    );
    assert!(step_rel > 0.005 && step_rel < 0.03, "{step_rel}");
    // A still camera does not drift in position.
    let still = Trajectory::constant(RigidPose::IDENTITY, 0.0, 8.0);
    let out = vo::simulate(&still, &vc, &times, stream_rng(1, 2));
    let mw = out.last().unwrap().map_from_world.unwrap();
    assert!(mw.apply(DVec3::ZERO).length() < 1e-12);
}

#[test]
fn bad_sensor_configs_name_the_field() {
    let clip = walk_clip();
    let mut c = SensorConfig::default();
    c.imu.rate_hz = 0.0;
    let e = SensorSim::new(&clip, &c, 0).unwrap_err();
    assert!(
        e.message.contains("rate_hz") && e.message.contains("cmu_131_01"),
        "{e}"
    );
    let mut c = SensorConfig::default();
    c.imu.accel.white_density = f64::NAN;
    assert!(
        SensorSim::new(&clip, &c, 0)
            .unwrap_err()
            .message
            .contains("accel.white_density")
    );
    let mut c = SensorConfig::default();
    c.vo.scale_range = (2.0, 1.0);
    assert!(
        SensorSim::new(&clip, &c, 0)
            .unwrap_err()
            .message
            .contains("scale_range")
    );
    let mut c = SensorConfig::default();
    c.vo.loss_mean_interval_s = Some(0.0);
    assert!(
        SensorSim::new(&clip, &c, 0)
            .unwrap_err()
            .message
            .contains("loss_mean_interval_s")
    );
    let c = SensorConfig {
        frame_fps: -1.0,
        ..SensorConfig::default()
    };
    assert!(
        SensorSim::new(&clip, &c, 0)
            .unwrap_err()
            .message
            .contains("frame_fps")
    );
}

#[test]
fn ground_truth_records_join_the_clip_joints_and_the_spline_camera() {
    let clip = walk_clip();
    let s = SensorSim::new(&clip, &SensorConfig::default(), 0).unwrap();
    // Frame 3 is at 0.12 s = clip frame 14.4: joints interpolated 40 % of the way.
    let gt = s.ground_truth(&clip, 3).unwrap();
    assert_eq!((gt.seq, gt.t_ns), (3, 120_000_000));
    let (a, b) = (clip.frames[14].joints_world, clip.frames[15].joints_world);
    for j in 0..15 {
        for c in 0..3 {
            let want = a[j][c] + 0.4 * (b[j][c] - a[j][c]);
            assert!((gt.joints_world[j][c] - want).abs() < 1e-5);
        }
    }
    let cam = s.frames[3].t_world_cam;
    assert_eq!(gt.p_world_cam, cam.translation.as_vec3().to_array());
    // Camera-frame joints use the spline camera, and map back onto the world joints.
    let jc = s.joints_cam(&clip, 3).unwrap();
    for (c, w) in jc.iter().zip(&gt.joints_world) {
        assert!((cam.apply(v(*c)) - v(*w)).length() < 1e-5);
    }
    assert!(s.ground_truth(&clip, s.frames.len() as u64).is_none());
}

#[test]
fn default_smoothing_gives_head_like_accelerations_on_both_walk_sources() {
    // 120 Hz CMU mocap and the 30 Hz DeepMimic walk: unsmoothed, twice-differentiated mocap
    // reads 100-400 m/s^2 (see trajectory.rs); the defaults must bring it to what a head IMU
    // sees walking (a few m/s^2 rms, peaks of 1-3 g).
    let deepmimic = import_path(
        Path::new("tests/data/mocap/humanoid3d_walk.txt"),
        &ImportOptions {
            fps: 120.0,
            ..Default::default()
        },
    )
    .unwrap();
    for clip in [walk_clip(), deepmimic] {
        let s = SensorSim::new(&clip, &SensorConfig::default(), 0).unwrap();
        let cfg = ImuConfig::default().noise_free();
        let f: Vec<DVec3> = (0..s.imu.samples.len())
            .map(|k| {
                let t = s.trajectory.start_s() + k as f64 / cfg.rate_hz;
                ideal_reading(
                    &s.trajectory.kinematics(t),
                    &cfg.t_cam_imu,
                    cfg.gravity_m_s2,
                )
                .accel
            })
            .collect();
        let n = f.len() as f64;
        let mean = f.iter().copied().sum::<DVec3>() / n;
        let rms = (f.iter().map(|x| (*x - mean).length_squared()).sum::<f64>() / n).sqrt();
        let peak = f.iter().map(|x| x.length()).fold(0.0, f64::max);
        println!(
            "{}: specific force rms about the mean {rms:.2} m/s^2, peak |f| {peak:.1}",
            clip.name
        );
        assert!(rms > 0.5 && rms < 8.0, "{rms}");
        assert!(peak < 40.0, "{peak}");
    }
}

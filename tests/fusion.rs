//! The visual-inertial filter on simulated sessions: scale, trajectory, gravity, resets,
//! faults, gating, determinism. `cargo test -p egopose --test fusion -- --nocapture` prints the
//! measured numbers.
use egopose::fusion::eval::{replay, scale_error, trajectory_error};
use egopose::fusion::{CameraEstimate, FusionConfig, FusionCounters};
use egopose::hal::{ImuSample, VoPose};
use egopose::mocap::{Clip, ImportOptions, import_path};
use egopose::sim::sensors::{SensorConfig, SensorSim};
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
fn walk_scale_and_trajectory() {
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
    }
}

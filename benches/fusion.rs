//! The fusion filter's per-sample costs: `cargo bench --bench fusion`.
//!
//! - `push_imu`: one IMU sample (front propagation of state and 22x22 covariance, recording
//!   the estimate), the filter tracking with a VO map;
//! - `push_vo`: one VO pose (core advance to its image time, gated update, re-propagation of
//!   the ~16 buffered samples since) — the whole cost a pose adds;
//! - `camera_at`: one interpolated query.
//!
//! The state before each measured call is a clone of a filter that has run 4 s of a
//! simulated walk, so each call does the same work.
use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use egopose::fusion::{Fusion, FusionConfig};
use egopose::hal::{ImuSample, VoPose};
use egopose::tools::mocap::{ImportOptions, import_path};
use egopose::tools::sim::sensors::{SensorConfig, SensorSim};

fn session() -> (Vec<ImuSample>, Vec<(i64, VoPose)>) {
    let opts = ImportOptions {
        fps: 120.0,
        ..Default::default()
    };
    let clip = import_path(
        std::path::Path::new("tests/data/mocap/cmu_131_01_bvh11.bvh"),
        &opts,
    )
    .unwrap();
    let mut config = SensorConfig::default();
    config.vo.loss_mean_interval_s = None;
    let sim = SensorSim::new(&clip, &config, 1).unwrap();
    let vo = sim.vo_deliveries().map(|(t, p)| (t, *p)).collect();
    (sim.imu.samples.clone(), vo)
}

fn benches(c: &mut Criterion) {
    let (imu, vo) = session();
    let cfg = FusionConfig::default();
    let mut f = Box::new(Fusion::new(&cfg));
    let (mut i, mut j) = (0usize, 0usize);
    // Run 4 s, stopping just before a VO pose arrives.
    let until = imu[0].t_ns + 4_000_000_000;
    while imu[i].t_ns < until || vo[j].0 > imu[i].t_ns {
        while j < vo.len() && vo[j].0 <= imu[i].t_ns {
            f.push_vo(&vo[j].1);
            j += 1;
        }
        f.push_imu(&imu[i]);
        i += 1;
    }
    let (next_imu, next_vo) = (imu[i], vo[j].1);
    c.bench_function("fusion push_imu", |b| {
        b.iter_batched_ref(
            || f.clone(),
            |g| g.push_imu(black_box(&next_imu)),
            criterion::BatchSize::LargeInput,
        )
    });
    c.bench_function("fusion push_vo", |b| {
        b.iter_batched_ref(
            || f.clone(),
            |g| g.push_vo(black_box(&next_vo)),
            criterion::BatchSize::LargeInput,
        )
    });
    let t = imu[i - 1].t_ns - 30_000_123;
    c.bench_function("fusion camera_at", |b| b.iter(|| f.camera_at(black_box(t))));
    println!(
        "Fusion is {} bytes; counters after 4 s: {:?}",
        std::mem::size_of::<Fusion>(),
        f.counters()
    );
}

criterion_group!(fusion, benches);
criterion_main!(fusion);

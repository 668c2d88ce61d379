//! Zero heap allocations in the filter: `Fusion::new`, `push_imu`, `push_vo` (anchoring,
//! updates, gating, resets, the first map's alignment) and `camera_at` under a counting global allocator. The session is
//! simulated before the count starts.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
mod alloc_support;

use alloc_support::count;
use egopose::fusion::{Fusion, FusionConfig};
use egopose::tools::mocap::{ImportOptions, import_path};
use egopose::tools::sim::sensors::{SensorConfig, SensorSim};

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

#[test]
fn push_and_query_allocate_nothing() {
    // The counter sees allocations at all.
    let (_v, n) = count(|| vec![1u8; 16]);
    assert!(n >= 1);

    let opts = ImportOptions {
        fps: 120.0,
        ..Default::default()
    };
    let clip = import_path(
        std::path::Path::new("tests/data/mocap/cmu_131_01_bvh11.bvh"),
        &opts,
    )
    .unwrap();
    // Frequent VO losses: resets and anchoring are inside the counted window too.
    let mut config = SensorConfig::default();
    config.vo.loss_mean_interval_s = Some(2.0);
    config.vo.loss_duration_s = (0.2, 0.4);
    let sim = SensorSim::new(&clip, &config, 2).unwrap();
    let vo: Vec<_> = sim.vo_deliveries().map(|(t, p)| (t, *p)).collect();
    let imu = sim.imu.samples.clone();
    let cfg = FusionConfig::default();
    let (fresh, n_new) = count(|| Fusion::new(&cfg));
    assert_eq!(n_new, 0, "Fusion::new allocated {n_new} times");
    let mut f = Box::new(fresh);
    let (hits, n) = count(|| {
        let mut j = 0;
        let mut hits = 0usize;
        for s in &imu {
            while j < vo.len() && vo[j].0 <= s.t_ns {
                f.push_vo(&vo[j].1);
                j += 1;
            }
            f.push_imu(s);
            if f.camera_at(s.t_ns - 20_000_000).is_some() {
                hits += 1;
            }
        }
        hits
    });
    assert_eq!(n, 0, "push_imu / push_vo / camera_at allocated {n} times");
    assert!(hits > imu.len() / 2);
    let c = f.counters();
    assert!(c.vo_resets >= 2 && c.vo_used > 50, "{c:?}");
    // The first map's visual-inertial alignment (snapshot, window, re-run) ran in the window.
    assert!(c.vo_alignments >= 1, "{c:?}");
    println!(
        "Fusion: {} bytes by value; counters {c:?}",
        std::mem::size_of::<Fusion>()
    );
}

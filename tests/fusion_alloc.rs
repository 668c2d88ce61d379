//! Zero heap allocations in the filter: `Fusion::new`, `push_imu`, `push_vo` (anchoring,
//! updates, gating, resets) and `camera_at` under a counting global allocator. The session is
//! simulated before the count starts.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use egopose::fusion::{Fusion, FusionConfig};
use egopose::mocap::{ImportOptions, import_path};
use egopose::sim::sensors::{SensorConfig, SensorSim};

struct Counting;

thread_local! {
    /// Allocations made by this thread (the harness's threads allocate as they like).
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn bump() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged; the only
// addition is a thread-local counter (a const-initialised `Cell`, which never allocates).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as `GlobalAlloc::alloc`, forwarded.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: forwarded.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: forwarded.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCS.with(Cell::get);
    let r = f();
    (r, ALLOCS.with(Cell::get) - before)
}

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
}

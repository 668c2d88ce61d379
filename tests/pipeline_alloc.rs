//! Zero heap allocations in `Pipeline::step` after start-up: a counting global allocator wraps
//! `System` and the counter must not move across 1000 frame ticks (with the noisy detector,
//! sequence gaps bridged and flushed, bad frames, model failures) and the final flush. The
//! detector's ground truth is a table made before the counted windows.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
mod alloc_support;

mod pipeline_support;

use alloc_support::count;
use egopose::camera::Calibration;
use egopose::hal::{Frame, PixelFormat};
use egopose::local::INPUT_SIDE;
use egopose::pipeline::{Config, Inputs, Pipeline, Variant, heatmap_ring};
use pipeline_support::{ScriptedCamera, long_truth, noisy_detector};

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

/// One test function only: another test's setup would allocate inside this one's windows.
#[test]
fn step_allocates_nothing_over_a_1000_frame_stream() {
    // The counter sees allocations at all.
    let (v, n) = count(|| vec![1u8; 10]);
    assert!(n >= 1 && v.len() == 10);

    let n_frames = 1060;
    let gt = long_truth(n_frames);
    let calib = Calibration::default_egowholemocap();
    for variant in [Variant::Full, Variant::Smooth] {
        let cfg = Config {
            variant,
            ..Config::DEFAULT
        };
        // Frame 800 has no truth: a model failure.
        let det = noisy_detector(&gt, 5, |s| s != 800);
        let mut ring = heatmap_ring();
        let mut pipe = Box::new(Pipeline::new(
            &cfg,
            &calib,
            det,
            ScriptedCamera::plain(&gt),
            &mut ring,
        ));
        let px = pipeline_support::scene_pixels();
        let s = INPUT_SIDE as u32;
        let mut records = 0usize;
        let mut allocs = 0usize;
        let mut ticks = 0usize;
        for g in &gt {
            let seq = g.seq;
            // Gaps: 3 frames (bridged) and 30 (flush and a gap run).
            if (100..103).contains(&seq) || (500..530).contains(&seq) {
                continue;
            }
            let frame = if seq == 700 {
                Frame::new_checked(seq, g.t_ns, 8, 8, 8, PixelFormat::Grey8, &px[..64]).unwrap()
            } else {
                Frame::new_checked(seq, g.t_ns, s, s, s, PixelFormat::Grey8, &px).unwrap()
            };
            let (n, a) = count(|| {
                let o = pipe.step(
                    g.t_ns,
                    &Inputs {
                        frame: Some(&frame),
                        ..Inputs::default()
                    },
                );
                o.iter().count()
            });
            records += n;
            allocs += a;
            ticks += 1;
        }
        let (n, a) = count(|| pipe.finish(gt.last().unwrap().t_ns).iter().count());
        records += n;
        allocs += a;
        assert!(ticks >= 1000);
        assert_eq!(
            allocs, 0,
            "{variant:?}: {allocs} allocations in {ticks} ticks"
        );
        assert_eq!(records, n_frames);
        let c = pipe.counters();
        assert_eq!((c.bad_frames, c.model_failures, c.gap_frames), (1, 1, 33));
        println!(
            "{variant:?}: {ticks} ticks, {records} records, 0 allocations; Pipeline is {} bytes, ring {} bytes",
            std::mem::size_of_val(&*pipe),
            std::mem::size_of::<egopose::pipeline::HeatmapRing>()
        );
    }
}

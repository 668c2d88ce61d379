//! The device's loop allocates nothing per frame outside tract: the one loop of
//! `egopose::device::run` over a recording's sources and clock, `Pipeline::step` over the
//! shipped CNN (f32, in tract), the ESKF fusion fed the recording's IMU and VO, both segment
//! solves, and the sinks (pose CSV, TUM, a tally), for 1000 frames of a simulated walk after
//! start-up.
//!
//! The local model is wrapped in [`Measured`], which counts the allocations made inside each
//! `infer` (tract's intermediate tensors) on its own; the test asserts that every allocation
//! the loop made after start-up was one of those, and prints tract's count (a measurement: the
//! README reports it). The recording is made by `egopose sim` and read into memory before the
//! loop starts (the reader lends frames from the file buffer). The bundled walk (CMU 131_01) is
//! 8.3 s; the test walks it forth, back and forth again (a BVH of the clip's frames in
//! palindrome order, so the motion stays continuous for the IMU) to get 41 s, 1000+ frames.
mod alloc_support;

use alloc_support::{allocated, count_bytes};
use egopose::camera::Calibration;
use egopose::device::clock::MonotonicClock;
use egopose::device::run::{Device, Observer, run};
use egopose::device::sink::{CsvSink, SinkSet, TumSink};
use egopose::device::tract::{Precision, TractModel};
use egopose::fusion::{Fusion, FusionConfig};
use egopose::hal::recording::Recording;
use egopose::hal::{Frame, PoseRecord, PoseSink, TrackStatus};
use egopose::local::{LocalError, LocalModel, LocalOutput};
use egopose::pipeline::{Config, Pipeline, heatmap_ring};
use std::cell::Cell;

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

/// tract's own tally, shared with the observer: (runs, allocations, bytes).
type Tally = Cell<(usize, usize, usize)>;
/// The thread's (allocations, bytes) and tract's tally at one moment.
type Snapshot = ((usize, usize), (usize, usize, usize));

/// A local model whose own allocations are tallied apart from the caller's.
struct Measured<'t, M> {
    inner: M,
    tally: &'t Tally,
}

impl<M: LocalModel> LocalModel for Measured<'_, M> {
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        let (r, (n, b)) = count_bytes(|| self.inner.infer(frame, out));
        let (runs, allocs, bytes) = self.tally.get();
        self.tally.set((runs + 1, allocs + n, bytes + b));
        r
    }

    fn confidence_map(&self) -> Option<&egopose::local::ConfidenceMap> {
        self.inner.confidence_map()
    }
}

/// Opens the counted window after the start-up frames: the thread's and tract's tallies then.
struct Window<'t> {
    warm: u64,
    tract: &'t Tally,
    at_warm: Option<Snapshot>,
}

impl Observer for Window<'_> {
    fn frame_done(&mut self, frames: u64, _step_ns: i64) {
        if frames == self.warm {
            self.at_warm = Some((allocated(), self.tract.get()));
        }
    }
}

/// Counts records and tracked ones (a sink like any other).
#[derive(Default)]
struct Count {
    records: usize,
    tracked: usize,
}

impl PoseSink for Count {
    type Error = core::convert::Infallible;
    fn send(&mut self, r: &PoseRecord) -> Result<(), Self::Error> {
        self.records += 1;
        self.tracked += usize::from(r.status == TrackStatus::Tracked);
        Ok(())
    }
}

/// The BVH at `path` with its motion played `laps` times, every other lap backwards.
fn palindrome(path: &str, laps: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let at = text.find("Frames:").expect("a BVH MOTION section");
    let (head, motion) = text.split_at(at);
    let mut lines = motion.lines();
    let n: usize = lines.next().unwrap()["Frames:".len()..]
        .trim()
        .parse()
        .unwrap();
    let frame_time = lines.next().unwrap();
    let frames: Vec<&str> = lines.filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(frames.len(), n);
    let mut order: Vec<usize> = Vec::new();
    for lap in 0..laps {
        // Each lap starts at the frame after the turning point.
        let skip = usize::from(lap > 0);
        if lap % 2 == 0 {
            order.extend((0..n).skip(skip));
        } else {
            order.extend((0..n).rev().skip(skip));
        }
    }
    let mut out = format!("{head}Frames: {}\n{frame_time}\n", order.len());
    for i in order {
        out.push_str(frames[i]);
        out.push('\n');
    }
    out
}

/// One test function only: another test's set-up would allocate inside this one's windows.
/// The body runs on a thread with a 64 MiB stack: the pipeline (two D = 80 solvers, the model's
/// output, the ring's bookkeeping: about 1.3 MB) is built by value before it is boxed, which
/// the test harness's 2 MiB threads do not hold in an unoptimised build. The counter is per
/// thread, and everything counted happens on that thread.
#[test]
fn the_device_loop_allocates_only_inside_tract_over_a_1000_frame_replay_with_fusion() {
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(body)
        .unwrap()
        .join()
        .unwrap();
}

fn body() {
    let (_v, n) = count_bytes(|| vec![1u8; 10]);
    assert!(n.0 >= 1, "the counter does not see allocations");

    let dir = std::env::temp_dir().join(format!("egopose-device-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bvh = dir.join("walk_palindrome.bvh");
    std::fs::write(&bvh, palindrome("tests/data/mocap/cmu_131_01_bvh11.bvh", 5)).unwrap();
    let rec = dir.join("walk.mcap");
    let sim = std::process::Command::new(env!("CARGO_BIN_EXE_egopose"))
        .arg("sim")
        .arg(&bvh)
        .args(["--size", "256", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "egopose sim: {}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let rec = Recording::open(&rec).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let frames = rec.frame_count();
    assert!(frames >= 1000, "{frames} frames");

    let calib = Calibration::default_egowholemocap();
    let tract = Tally::default();
    let model = Measured {
        inner: TractModel::from_embedded(Precision::F32, &calib).unwrap(),
        tally: &tract,
    };
    let mut ring = heatmap_ring();
    let mut pipe = Box::new(Pipeline::new(
        &Config::DEFAULT,
        &calib,
        model,
        Fusion::new(&FusionConfig::default()),
        &mut ring,
    ));
    let mut csv = CsvSink::new(std::io::sink()).unwrap();
    let mut tum = TumSink::new(std::io::sink());
    let mut count = Count::default();
    let mut sinks = SinkSet::new();
    sinks
        .add("pose CSV", &mut csv)
        .add("TUM", &mut tum)
        .add("count", &mut count);
    let mut dev = Device::from(rec.replay());
    // Start-up: the first second (fusion anchoring, the first segments, tract's first runs,
    // which size its buffers) is outside the counted window.
    let mut window = Window {
        warm: 25,
        tract: &tract,
        at_warm: None,
    };
    let out = run(
        &mut dev,
        &mut pipe,
        &mut sinks,
        &MonotonicClock,
        &mut window,
    );
    let end = (allocated(), tract.get());
    let ((a0, b0), (r0, ta0, tb0)) = window.at_warm.expect("past start-up");
    let ((a1, b1), (r1, ta1, tb1)) = end;
    let (runs, t_allocs, t_bytes) = (r1 - r0, ta1 - ta0, tb1 - tb0);
    let (allocs, bytes) = (a1 - a0, b1 - b0);
    assert!(sinks.first_failure().is_none());
    drop(sinks);
    assert_eq!(out.frames as usize, frames);
    assert_eq!(count.records, frames, "one record per frame");
    let tracked = count.tracked;
    assert!(
        tracked * 10 >= frames * 9,
        "the fusion tracks the walk: {tracked} of {frames} frames tracked"
    );
    assert!(runs >= 1000, "{runs} counted tract runs");
    assert_eq!(
        (allocs - t_allocs, bytes - t_bytes),
        (0, 0),
        "the device loop allocated outside tract over {runs} frames"
    );
    println!(
        "{runs} frames after start-up: 0 allocations outside tract (loop, pipeline, fusion, \
         sinks); tract (f32) {} allocations ({:.0} per run), {:.1} MB requested ({:.2} MB per run)",
        t_allocs,
        t_allocs as f64 / runs as f64,
        t_bytes as f64 / 1e6,
        t_bytes as f64 / 1e6 / runs as f64
    );
}

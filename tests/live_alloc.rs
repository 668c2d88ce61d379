//! The live loop's own parts allocate nothing per frame after start-up: the device's loop over
//! the live source types (a recording played as camera, IMU and VO on the device's clock, as
//! `egopose run --camera mcap:F` does; the same `Camera`/`Imu`/`Vo` enums the board builds) with
//! the noisy detector, the ESKF, the pose CSV sink, the VMC sender (bone rotations, OSC
//! bundles, UDP sends to 127.0.0.1), the JSON-lines writer and the BVH writer, counted over the frames after
//! the first 50. The recording tee is counted apart: the MCAP writer buffers a chunk in memory
//! and its allocations are reported, not asserted (the tee is off unless `--record` asks).
#![cfg(feature = "tools")] // the session and the detector are the simulator's

mod alloc_support;

use alloc_support::allocated;
use egopose::camera::Calibration;
use egopose::device::bvh::BvhSink;
use egopose::device::clock::MonotonicClock;
use egopose::device::jsonl::JsonlSink;
use egopose::device::live::{Camera, Imu, PacedFrames, PacedSamples, Tee, Vo, offset_of};
use egopose::device::run::{Device, Observer, run};
use egopose::device::sink::{CsvSink, SinkSet};
use egopose::device::vmc::VmcSink;
use egopose::fusion::{Fusion, FusionConfig};
use egopose::hal::Clock;
use egopose::hal::recording::{Recording, RecordingWriter, SessionInfo};
use egopose::pipeline::{Config, Pipeline, heatmap_ring};
use egopose::tools::sim::detector::{NoisyConfig, NoisyDetector};
use egopose::tools::truth::JointTruth;

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

struct Window {
    warm: u64,
    at_warm: Option<(usize, usize)>,
}

impl Observer for Window {
    fn frame_done(&mut self, frames: u64, _: i64) {
        if frames == self.warm {
            self.at_warm = Some(allocated());
        }
    }
}

fn replay_live(rec: &Recording, tee: bool) -> (u64, usize) {
    let calib = Calibration::default_egowholemocap();
    let det = NoisyDetector::new(
        &calib,
        NoisyConfig::MO2CAP2,
        1,
        JointTruth::from_ground_truth(rec.ground_truth()),
    );
    let mut ring = heatmap_ring();
    let mut pipe = Box::new(Pipeline::new(
        &Config::DEFAULT,
        &calib,
        det,
        Fusion::new(&FusionConfig::default()),
        &mut ring,
    ));
    // Played with its times in the recent past, so nothing waits for the clock.
    let span = rec.imu().last().unwrap().t_ns + 1_000_000_000;
    let off = offset_of(rec, MonotonicClock.now_ns() - span);
    let mut dev = Device {
        frames: Camera::Mcap(PacedFrames::new(rec, off)),
        imu: Imu::Mcap(PacedSamples::new(rec.imu(), rec.imu_received_ns(), off)),
        vo: Vo::Mcap(PacedSamples::new(rec.vo(), rec.vo_received_ns(), off)),
        clock: MonotonicClock,
    };
    let mut csv = CsvSink::new(std::io::sink()).unwrap();
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut vmc = VmcSink::new(&rx.local_addr().unwrap().to_string(), false).unwrap();
    let mut jsonl = JsonlSink::new("/dev/null").unwrap();
    let mut bvh = BvhSink::new(std::path::Path::new("/dev/null"), 40_000_000).unwrap();
    let mut sinks = SinkSet::new();
    sinks.add("pose CSV", &mut csv);
    sinks.add("VMC", &mut vmc);
    sinks.add("JSON lines", &mut jsonl);
    sinks.add("BVH", &mut bvh);
    let mut w = Window {
        warm: 50,
        at_warm: None,
    };
    let dir = std::env::temp_dir().join(format!("egopose-live-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut writer =
        RecordingWriter::create(dir.join("tee.mcap"), &SessionInfo::default()).unwrap();
    let out = if tee {
        let mut t = Tee::new(&mut writer);
        let o = run(
            &mut dev,
            &mut pipe,
            &mut sinks,
            &MonotonicClock,
            &mut Both2(&mut w, &mut t),
        );
        assert_eq!(t.failed, 0);
        o
    } else {
        run(&mut dev, &mut pipe, &mut sinks, &MonotonicClock, &mut w)
    };
    let end = allocated();
    let start = w.at_warm.expect("past start-up");
    drop(sinks);
    assert_eq!(vmc.stats().failed, 0, "{}", vmc.summary());
    assert_eq!(vmc.stats().frames, out.records);
    drop(writer);
    std::fs::remove_dir_all(&dir).ok();
    (out.frames, end.0 - start.0)
}

/// Two observers (the board's `Both`, here without its lifetimes).
struct Both2<'a, A: Observer, B: Observer>(&'a mut A, &'a mut B);

impl<A: Observer, B: Observer> Observer for Both2<'_, A, B> {
    fn frame_in(&mut self, f: &egopose::hal::Frame<'_>, now: i64) {
        self.0.frame_in(f, now);
        self.1.frame_in(f, now);
    }
    fn imu_in(&mut self, s: &egopose::hal::ImuSample, now: i64) {
        self.1.imu_in(s, now);
    }
    fn vo_in(&mut self, v: &egopose::hal::VoPose, now: i64) {
        self.1.vo_in(v, now);
    }
    fn frame_done(&mut self, n: u64, s: i64) {
        self.0.frame_done(n, s);
    }
}

#[test]
fn the_live_loop_allocates_nothing_per_frame() {
    let dir = std::env::temp_dir().join(format!("egopose-live-alloc-src-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mcap = dir.join("walk.mcap");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(["sim", "--duration", "8", "--out", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = Recording::open(&mcap).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(move || {
            let (frames, allocs) = replay_live(&rec, false);
            assert!(frames >= 200, "{frames}");
            assert_eq!(
                allocs,
                0,
                "the live loop allocated over {} frames",
                frames - 50
            );
            let (frames, tee_allocs) = replay_live(&rec, true);
            println!(
                "live loop: 0 allocations over {} frames; with the recording tee: {tee_allocs} \
                 allocations ({:.2} per frame, the MCAP writer's chunk buffers)",
                frames - 50,
                tee_allocs as f64 / (frames - 50) as f64
            );
        })
        .unwrap()
        .join()
        .unwrap();
}

//! The one loop of the device (`egopose::device::run`) over recordings made here, with the
//! shipped CNN and the fusion: every frame gets its record whatever the sources do; a cut file
//! is replayed up to its damage and the damage reported; a failing IMU stops being polled while
//! the frames go on; the observer stops the loop cleanly. Device build only (no tools).

use egopose::camera::Calibration;
use egopose::device::clock::MonotonicClock;
use egopose::device::run::{Device, Observer, run};
use egopose::device::sink::{Collect, SinkSet};
use egopose::device::tract::{Precision, TractModel};
use egopose::fusion::{Fusion, FusionConfig};
use egopose::hal::recording::{
    Recording, RecordingError, RecordingWriter, SessionInfo, WriterOptions,
};
use egopose::hal::{
    ErrorKind, Frame, ImuSample, ImuSource, PixelFormat, Polled, PoseRecord, VoPose, VoState,
};
use egopose::pipeline::{Config, Pipeline, heatmap_ring};
use std::io::Cursor;

const DT_NS: i64 = 40_000_000;

/// `frames` grey 256 x 256 frames at 25 fps of a still head, 400 Hz IMU at rest, 25 Hz VO.
fn still_session(frames: u64) -> Vec<u8> {
    // Chunks of ~3 frames, so a cut keeps a prefix of whole chunks.
    let opts = WriterOptions {
        chunk_size: 200_000,
    };
    let mut w =
        RecordingWriter::with_options(Cursor::new(Vec::new()), &SessionInfo::default(), opts)
            .unwrap();
    let px: Vec<u8> = (0..256 * 256).map(|i| (i % 251) as u8).collect();
    for k in 0..frames {
        let t = k as i64 * DT_NS;
        for i in 0..16 {
            w.write_imu(&ImuSample {
                t_ns: t + i * 2_500_000,
                gyro_rad_s: [0.0; 3],
                accel_m_s2: [0.0, -9.80665, 0.0],
            })
            .unwrap();
        }
        w.write_vo(&VoPose {
            t_ns: t,
            p_map_cam: [0.0; 3],
            q_map_cam: [0.0, 0.0, 0.0, 1.0],
            map_id: 0,
            state: VoState::Tracking,
        })
        .unwrap();
        let f = Frame::new_checked(k, t, 256, 256, 256, PixelFormat::Grey8, &px).unwrap();
        w.write_frame(&f).unwrap();
    }
    w.finish().unwrap().into_inner()
}

struct Run {
    records: Vec<PoseRecord>,
    outcome: egopose::device::run::Outcome,
    pipeline_records: u64,
}

fn replay<F, I, V>(
    dev: &mut Device<F, I, V, impl egopose::hal::Clock>,
    obs: &mut impl Observer,
) -> Run
where
    F: egopose::hal::FrameSource,
    F::Error: std::fmt::Display,
    I: ImuSource,
    I::Error: std::fmt::Display,
    V: egopose::hal::OdometrySource,
    V::Error: std::fmt::Display,
{
    let calib = Calibration::default_egowholemocap();
    let model = TractModel::from_embedded(Precision::F32, &calib).unwrap();
    let mut ring = heatmap_ring();
    let fusion = Fusion::new(&FusionConfig::default());
    let mut pipe = Box::new(Pipeline::new(
        &Config::DEFAULT,
        &calib,
        model,
        fusion,
        &mut ring,
    ));
    let mut all = Collect::default();
    let outcome = {
        let mut sinks = SinkSet::new();
        sinks.add("records", &mut all);
        run(dev, &mut pipe, &mut sinks, &MonotonicClock, obs)
    };
    Run {
        records: all.0,
        outcome,
        pipeline_records: pipe.counters().records,
    }
}

fn assert_one_record_per_frame(r: &Run, frames: u64) {
    assert_eq!(r.outcome.frames, frames);
    assert_eq!(r.records.len() as u64, frames, "one record per frame");
    assert_eq!(r.outcome.records, r.pipeline_records);
    let seqs: Vec<u64> = r.records.iter().map(|r| r.seq).collect();
    assert_eq!(seqs, (0..frames).collect::<Vec<_>>(), "in sequence order");
}

#[test]
fn a_clean_session_gives_one_record_per_frame_and_ends_its_streams() {
    let rec = Recording::from_bytes(still_session(20)).unwrap();
    let r = replay(&mut Device::from(rec.replay()), &mut ());
    assert_one_record_per_frame(&r, 20);
    assert_eq!(r.outcome.frame_fault, None);
    // Up to the last frame's time: the IMU samples after it never arrive, the VO has ended.
    assert_eq!(r.outcome.imu_samples, 19 * 16 + 1);
    assert!(!r.outcome.imu_ended && r.outcome.vo_ended);
    assert_eq!(r.outcome.vo_poses, 20);
}

#[test]
fn a_cut_file_is_replayed_up_to_its_damage_and_the_damage_reported() {
    let bytes = still_session(30);
    let cut = bytes[..bytes.len() * 46 / 100].to_vec();
    let rec = Recording::from_bytes(cut).unwrap();
    let kept = rec.frame_count() as u64;
    assert!(kept > 5 && kept < 30, "{kept} frames kept");
    assert_eq!(rec.damage().unwrap().kind(), ErrorKind::Disconnected);
    let r = replay(&mut Device::from(rec.replay()), &mut ());
    assert_one_record_per_frame(&r, kept);
    let f = r.outcome.frame_fault.expect("the damage is reported");
    assert_eq!(f.kind, ErrorKind::Disconnected);
    assert_eq!(f.after_frames, kept);
}

/// An IMU that fails after `ok` samples (a test device, like smoltcp's fault injector).
struct FailingImu<I> {
    inner: I,
    ok: usize,
}

impl<I: ImuSource<Error = RecordingError>> ImuSource for FailingImu<I> {
    type Error = RecordingError;
    fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, RecordingError> {
        if self.ok == 0 {
            return Err(RecordingError::new(ErrorKind::Io, "IMU read failed"));
        }
        let p = self.inner.poll_imu(until_ns)?;
        if matches!(p, Polled::Ready(_)) {
            self.ok -= 1;
        }
        Ok(p)
    }
}

#[test]
fn a_failing_imu_is_reported_and_the_frames_go_on() {
    let rec = Recording::from_bytes(still_session(20)).unwrap();
    let r = rec.replay();
    let mut dev = Device {
        frames: r.frames,
        imu: FailingImu {
            inner: r.imu,
            ok: 100,
        },
        vo: r.vo,
        clock: r.clock,
    };
    let out = replay(&mut dev, &mut ());
    assert_one_record_per_frame(&out, 20);
    let f = out.outcome.imu_fault.expect("the IMU failure is reported");
    assert_eq!(
        (f.kind, f.message.as_str()),
        (ErrorKind::Io, "IMU read failed")
    );
    assert_eq!(
        out.outcome.imu_samples, 100,
        "not polled again after it failed"
    );
}

/// Stops after `n` frames.
struct StopAfter(u64, u64);

impl Observer for StopAfter {
    fn frame_done(&mut self, frames: u64, step_ns: i64) {
        assert!(step_ns > 0);
        self.1 = frames;
    }
    fn keep_going(&mut self) -> bool {
        self.1 < self.0
    }
}

#[test]
fn the_observer_stops_the_loop_cleanly() {
    let rec = Recording::from_bytes(still_session(20)).unwrap();
    let r = replay(&mut Device::from(rec.replay()), &mut StopAfter(7, 0));
    assert!(r.outcome.stopped);
    assert_one_record_per_frame(&r, 7);
}

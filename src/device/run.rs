//! The one loop: sources in, pipeline, every record into every sink. On the board and in a
//! replay alike; only the sources and the clock differ.
//!
//! Per captured frame, as lent by the [`FrameSource`]:
//! 1. `now` = the [`Clock`]'s time (never before the previous tick's): on the board the
//!    monotonic clock when the frame was dequeued, in a replay the frame's capture time
//!    ([`crate::hal::recording::ReplayClock`]);
//! 2. every IMU sample and VO pose that had reached the device by `now` is polled, in batches of
//!    at most [`IMU_BATCH`] and [`VO_BATCH`]: a backlog beyond that (after a long frame gap)
//!    goes first in extra ticks without a frame, as a device drains its queues;
//! 3. one [`Pipeline::step`] with the frame, timed by a second clock (the tick's compute time,
//!    reported to the [`Observer`]);
//! 4. every record the tick emitted goes to every sink of the [`SinkSet`].
//!
//! At the end of the frames (or when the observer asks to stop) [`Pipeline::finish`] flushes
//! the frames still waiting, so every captured frame has its record.
//!
//! # Faults
//! A source error never panics and never loses a record. A sample source (IMU, VO) that fails is
//! not polled again (its backend reconnects by itself where it can); the pipeline coasts or
//! reports `invalid:no_camera_pose` as its tracker decides. A frame source that fails ends the
//! loop after the flush. The first error of each is in the [`Outcome`]. A source that has ended
//! ([`Polled::Ended`], e.g. no VO at all) is not polled again either.
//!
//! # Memory
//! The batches are `heapless` buffers on the stack; the loop allocates nothing per frame
//! (a source error's message is formatted once, when it happens).

use crate::hal::{
    Clock, ErrorKind, FrameSource, ImuSample, ImuSource, OdometrySource, Polled, VoPose,
};
use crate::local::LocalModel;
use crate::pipeline::{CameraTracker, Inputs, Pipeline, PoseOutput};

use super::sink::SinkSet;

/// Most IMU samples handed over in one tick.
pub const IMU_BATCH: usize = 64;
/// Most VO poses handed over in one tick.
pub const VO_BATCH: usize = 8;

/// What the loop runs on: the three sources and the clock of `now`.
#[derive(Debug)]
pub struct Device<F, I, V, K> {
    /// Fisheye frames.
    pub frames: F,
    /// IMU samples.
    pub imu: I,
    /// VO poses.
    pub vo: V,
    /// The clock the pipeline's `now` comes from.
    pub clock: K,
}

impl<'r> From<crate::hal::recording::Replay<'r>>
    for Device<
        crate::hal::recording::FrameCursor<'r>,
        crate::hal::recording::SampleCursor<'r, ImuSample>,
        crate::hal::recording::SampleCursor<'r, VoPose>,
        crate::hal::recording::ReplayClock,
    >
{
    /// A recording as the device: its cursors and its own clock.
    fn from(r: crate::hal::recording::Replay<'r>) -> Self {
        Device {
            frames: r.frames,
            imu: r.imu,
            vo: r.vo,
            clock: r.clock,
        }
    }
}

/// What the loop tells as it goes, and asks: progress bars, health lines, stop requests.
pub trait Observer {
    /// After each frame's tick: frames so far and the tick's compute time, ns.
    fn frame_done(&mut self, _frames: u64, _step_ns: i64) {}
    /// Asked before each frame; `false` ends the loop (cleanly: the waiting frames are flushed).
    fn keep_going(&mut self) -> bool {
        true
    }
}

/// An observer that watches nothing.
impl Observer for () {}

/// A source's failure.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Fault {
    /// The error's coarse kind.
    pub kind: ErrorKind,
    /// The driver's message.
    pub message: String,
    /// Frames handed to the pipeline before it.
    pub after_frames: u64,
}

/// How a loop ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Outcome {
    /// Frames handed to the pipeline.
    pub frames: u64,
    /// Ticks without a frame (IMU or VO backlog).
    pub backlog_ticks: u64,
    /// IMU samples handed over.
    pub imu_samples: u64,
    /// VO poses handed over.
    pub vo_poses: u64,
    /// Records sent to the sinks (the pipeline's ledger counts the same).
    pub records: u64,
    /// The observer asked to stop.
    pub stopped: bool,
    /// The IMU source ended (clean end of its stream).
    pub imu_ended: bool,
    /// The VO source ended.
    pub vo_ended: bool,
    /// The frame source failed (the loop ended after the flush).
    pub frame_fault: Option<Fault>,
    /// The IMU source failed (not polled again).
    pub imu_fault: Option<Fault>,
    /// The VO source failed (not polled again).
    pub vo_fault: Option<Fault>,
}

fn fault<E: crate::hal::Error + core::fmt::Display>(e: &E, after_frames: u64) -> Fault {
    Fault {
        kind: e.kind(),
        message: e.to_string(),
        after_frames,
    }
}

/// Fills `batch` from `poll` while the source is open (not ended, not failed) and has a sample
/// ready; marks it ended or failed as its answers say.
fn drain<T, E, const N: usize>(
    batch: &mut heapless::Vec<T, N>,
    ended: &mut bool,
    failed: &mut Option<Fault>,
    frames: u64,
    mut poll: impl FnMut() -> Result<Polled<T>, E>,
) where
    E: crate::hal::Error + core::fmt::Display,
{
    while !*ended && failed.is_none() && !batch.is_full() {
        match poll() {
            Ok(Polled::Ready(s)) => {
                // Cannot fail: the loop runs only while the batch has room.
                let _ = batch.push(s);
            }
            Ok(Polled::NotYet) => break,
            Ok(Polled::Ended) => *ended = true,
            Err(e) => *failed = Some(fault(&e, frames)),
        }
    }
}

fn deliver(out: &PoseOutput, sinks: &mut SinkSet<'_>, o: &mut Outcome) {
    for r in out.iter() {
        sinks.send(&r);
        o.records += 1;
    }
}

/// Runs `pipe` over `dev` until the frames end, the frame source fails or `obs` asks to stop
/// (module doc); `timer` times each tick.
pub fn run<F, I, V, K, M, C>(
    dev: &mut Device<F, I, V, K>,
    pipe: &mut Pipeline<'_, M, C>,
    sinks: &mut SinkSet<'_>,
    timer: &impl Clock,
    obs: &mut impl Observer,
) -> Outcome
where
    F: FrameSource,
    F::Error: core::fmt::Display,
    I: ImuSource,
    I::Error: core::fmt::Display,
    V: OdometrySource,
    V::Error: core::fmt::Display,
    K: Clock,
    M: LocalModel,
    C: CameraTracker,
{
    let mut o = Outcome::default();
    let mut last_now = i64::MIN;
    let Device {
        frames,
        imu,
        vo,
        clock,
    } = dev;
    loop {
        if !obs.keep_going() {
            o.stopped = true;
            break;
        }
        let got = frames.next_frame(|frame| {
            let now = clock.now_ns().max(last_now);
            last_now = now;
            let mut imu_batch: heapless::Vec<ImuSample, IMU_BATCH> = heapless::Vec::new();
            let mut vo_batch: heapless::Vec<VoPose, VO_BATCH> = heapless::Vec::new();
            loop {
                imu_batch.clear();
                vo_batch.clear();
                let f = o.frames;
                drain(
                    &mut imu_batch,
                    &mut o.imu_ended,
                    &mut o.imu_fault,
                    f,
                    || imu.poll_imu(now),
                );
                drain(&mut vo_batch, &mut o.vo_ended, &mut o.vo_fault, f, || {
                    vo.poll_vo(now)
                });
                o.imu_samples += imu_batch.len() as u64;
                o.vo_poses += vo_batch.len() as u64;
                if !(imu_batch.is_full() || vo_batch.is_full()) {
                    break;
                }
                // A backlog: hand it over in a frameless tick, then keep draining.
                let out = pipe.step(
                    now,
                    &Inputs {
                        frame: None,
                        imu: &imu_batch,
                        vo: &vo_batch,
                    },
                );
                o.backlog_ticks += 1;
                deliver(&out, sinks, &mut o);
            }
            let t0 = timer.now_ns();
            let out = pipe.step(
                now,
                &Inputs {
                    frame: Some(frame),
                    imu: &imu_batch,
                    vo: &vo_batch,
                },
            );
            let step_ns = timer.now_ns() - t0;
            deliver(&out, sinks, &mut o);
            step_ns
        });
        match got {
            Ok(Some(step_ns)) => {
                o.frames += 1;
                obs.frame_done(o.frames, step_ns);
            }
            Ok(None) => break,
            Err(e) => {
                o.frame_fault = Some(fault(&e, o.frames));
                break;
            }
        }
    }
    let out = pipe.finish(last_now);
    deliver(&out, sinks, &mut o);
    o
}

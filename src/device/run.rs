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
//! The [`Observer`] sees every input as it is handed over, with the tick's `now` (the live
//! loop's recording tee writes them so, and a replay of that recording repeats the run), each
//! tick's compute time, and may stop the loop.
//!
//! At the end of the frames (or when the observer asks to stop) [`Pipeline::finish`] flushes
//! the frames still waiting, so every captured frame has its record.
//!
//! # Faults
//! A source error never panics and never loses a record. A frame source error (a camera that
//! timed out or was unplugged, the damage at the end of a cut file) is counted and the loop goes
//! on: it drains the IMU and VO in a tick without a frame and asks for the next frame; only the
//! end of the frames ends it. A sample source (IMU, VO) that fails is not polled again (its
//! backend reconnects by itself where it can); the pipeline coasts or reports
//! `invalid:no_camera_pose` as its tracker decides. The first error of each is in the
//! [`Outcome`]. A source that has ended ([`Polled::Ended`], e.g. no VO at all) is not polled
//! again either.
//!
//! # Memory
//! The batches are `heapless` buffers on the stack; the loop allocates nothing per frame
//! (a source error's message is formatted once, when it happens).

use crate::hal::{
    Clock, ErrorKind, Frame, FrameSource, ImuSample, ImuSource, OdometrySource, Polled, VoPose,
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

/// What the loop tells as it goes, and asks: progress bars, health lines, the recording tee,
/// stop requests.
pub trait Observer {
    /// A frame about to be handed to the pipeline at `now_ns`.
    fn frame_in(&mut self, _frame: &Frame<'_>, _now_ns: i64) {}
    /// An IMU sample about to be handed over at `now_ns`.
    fn imu_in(&mut self, _s: &ImuSample, _now_ns: i64) {}
    /// A VO pose about to be handed over at `now_ns`.
    fn vo_in(&mut self, _v: &VoPose, _now_ns: i64) {}
    /// After each frame's tick: frames so far and the tick's compute time, ns.
    fn frame_done(&mut self, _frames: u64, _step_ns: i64) {}
    /// A frame source error (counted; the loop goes on).
    fn frame_error(&mut self, _fault: &Fault) {}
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
    /// The first frame source error.
    pub frame_fault: Option<Fault>,
    /// Frame source errors in all (the loop went on after each).
    pub frame_errors: u64,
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

/// Hands the IMU and VO that had arrived by `now` to the pipeline: in frameless ticks while
/// a batch fills (a backlog), the rest into `imu` and `vo` for the caller's tick.
#[allow(clippy::too_many_arguments)]
fn drain_inputs<I, V, M, C>(
    now: i64,
    imu: &mut I,
    vo: &mut V,
    pipe: &mut Pipeline<'_, M, C>,
    sinks: &mut SinkSet<'_>,
    obs: &mut impl Observer,
    o: &mut Outcome,
    imu_batch: &mut heapless::Vec<ImuSample, IMU_BATCH>,
    vo_batch: &mut heapless::Vec<VoPose, VO_BATCH>,
) where
    I: ImuSource,
    I::Error: core::fmt::Display,
    V: OdometrySource,
    V::Error: core::fmt::Display,
    M: LocalModel,
    C: CameraTracker,
{
    loop {
        imu_batch.clear();
        vo_batch.clear();
        let f = o.frames;
        drain(imu_batch, &mut o.imu_ended, &mut o.imu_fault, f, || {
            imu.poll_imu(now)
        });
        drain(vo_batch, &mut o.vo_ended, &mut o.vo_fault, f, || {
            vo.poll_vo(now)
        });
        o.imu_samples += imu_batch.len() as u64;
        o.vo_poses += vo_batch.len() as u64;
        imu_batch.iter().for_each(|s| obs.imu_in(s, now));
        vo_batch.iter().for_each(|v| obs.vo_in(v, now));
        if !(imu_batch.is_full() || vo_batch.is_full()) {
            return;
        }
        // A backlog: hand it over in a frameless tick, then keep draining.
        let out = pipe.step(
            now,
            &Inputs {
                frame: None,
                imu: imu_batch,
                vo: vo_batch,
            },
        );
        o.backlog_ticks += 1;
        deliver(&out, sinks, o);
    }
}

/// Runs `pipe` over `dev` until the frames end or `obs` asks to stop (module doc); `timer`
/// times each tick.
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
    let mut imu_batch: heapless::Vec<ImuSample, IMU_BATCH> = heapless::Vec::new();
    let mut vo_batch: heapless::Vec<VoPose, VO_BATCH> = heapless::Vec::new();
    loop {
        if !obs.keep_going() {
            o.stopped = true;
            break;
        }
        let got = frames.next_frame(|frame| {
            let now = clock.now_ns().max(last_now);
            last_now = now;
            drain_inputs(
                now,
                imu,
                vo,
                pipe,
                sinks,
                obs,
                &mut o,
                &mut imu_batch,
                &mut vo_batch,
            );
            obs.frame_in(frame, now);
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
                let f = fault(&e, o.frames);
                obs.frame_error(&f);
                o.frame_errors += 1;
                o.frame_fault.get_or_insert(f);
                // No frame this tick: keep the IMU and VO flowing.
                let now = clock.now_ns().max(last_now);
                last_now = now;
                drain_inputs(
                    now,
                    imu,
                    vo,
                    pipe,
                    sinks,
                    obs,
                    &mut o,
                    &mut imu_batch,
                    &mut vo_batch,
                );
                if !(imu_batch.is_empty() && vo_batch.is_empty()) {
                    let out = pipe.step(
                        now,
                        &Inputs {
                            frame: None,
                            imu: &imu_batch,
                            vo: &vo_batch,
                        },
                    );
                    deliver(&out, sinks, &mut o);
                }
            }
        }
    }
    let out = pipe.finish(last_now);
    deliver(&out, sinks, &mut o);
    o
}

//! The live sources of `egopose run` and `egopose record capture`, behind the hal traits the
//! one loop takes ([`crate::device::run`]).
//!
//! - **Camera**: a V4L2 camera ([`crate::hal::v4l`]) on the loop's own thread: the driver's
//!   buffer ring is its bounded queue, and frames are lent from the mmap'd buffers without a
//!   copy. Or a recording's frames ([`PacedFrames`]), played at their own pace on the device's
//!   clock.
//! - **IMU** and **VO**: a capture thread each ([`spawn_imu`], [`spawn_vo`]) reads the device
//!   (IIO scans, UDP datagrams) as they come and pushes the samples into a bounded lock-free
//!   queue ([`heapless::spsc`], [`IMU_QUEUE`] / [`VO_QUEUE`] slots, no heap); the loop pops
//!   them ([`Queued`]). A full queue drops the new sample and counts it ([`CaptureStats`]). Or a
//!   recording's samples ([`PacedSamples`]), or nothing ([`NoSamples`], VO `none`).
//!
//! A recording played live is re-timed onto the device's clock: every message's time plus one
//! offset per file, so the first message lands at the moment the run started and the
//! recording's own spacing is kept between its channels.
//!
//! [`Tee`] is the observer that writes every input as the loop handed it to the pipeline (frame,
//! IMU sample, VO pose, each with the tick's `now` as its arrival) into a session recording:
//! `egopose replay` of that file gives the live run's records again (the replay's clock is the
//! frames' arrivals; its cursors hand samples over at theirs). Inputs the loop takes in ticks
//! without a frame (while the camera has stalled) are delivered by a replay at the next frame's
//! tick instead, so across a camera stall a replay may differ from the live run.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use heapless::spsc::{Consumer, Producer};

use crate::device::run::{Fault, Observer};
use crate::hal::clock::{MonotonicClock, sleep_until};
use crate::hal::iio::{IioImu, Read};
use crate::hal::recording::{Recording, RecordingError, RecordingWriter};
use crate::hal::udp::{Recv, UdpVo};
use crate::hal::{
    Clock, ErrorKind, Frame, FrameSource, ImuSample, ImuSource, OdometrySource, Polled, VoPose,
};

/// Slots of the IMU queue (4 s at 1 kHz).
pub const IMU_QUEUE: usize = 4096;
/// Slots of the VO queue (2.5 s at 100 Hz).
pub const VO_QUEUE: usize = 256;

/// What a capture thread has done: shared with the loop's health line.
#[derive(Debug, Default)]
pub struct CaptureStats {
    /// Samples pushed into the queue.
    pub pushed: AtomicU64,
    /// Samples the loop took out of it.
    pub popped: AtomicU64,
    /// Samples dropped because the queue was full.
    pub dropped: AtomicU64,
    /// Datagrams or reads that failed a check (counted, dropped).
    pub rejected: AtomicU64,
    /// Device errors (the thread retries after each).
    pub errors: AtomicU64,
    /// The device's stream ended.
    pub ended: AtomicBool,
}

impl CaptureStats {
    /// Samples in the queue now.
    pub fn depth(&self) -> u64 {
        let popped = self.popped.load(Ordering::Relaxed);
        self.pushed.load(Ordering::Relaxed).saturating_sub(popped)
    }

    fn push<T>(&self, tx: &mut Producer<'_, T>, v: T) {
        match tx.enqueue(v) {
            Ok(()) => self.pushed.fetch_add(1, Ordering::Relaxed),
            Err(_) => self.dropped.fetch_add(1, Ordering::Relaxed),
        };
    }
}

/// A live source's error: the device's message and kind (made only when something fails).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LiveError {
    /// The coarse kind.
    pub kind: ErrorKind,
    /// What the device said.
    pub message: String,
}

impl std::fmt::Display for LiveError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for LiveError {}

impl crate::hal::Error for LiveError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

fn live_err(e: &(impl crate::hal::Error + std::fmt::Display)) -> LiveError {
    LiveError {
        kind: e.kind(),
        message: e.to_string(),
    }
}

/// Reads `imu` until `stop`, pushing every sample into `tx` (module doc).
pub fn spawn_imu<'s, 'q: 's>(
    scope: &'s std::thread::Scope<'s, '_>,
    mut imu: IioImu,
    mut tx: Producer<'q, ImuSample>,
    stats: &'s CaptureStats,
    stop: &'s AtomicBool,
) -> std::thread::ScopedJoinHandle<'s, ()> {
    scope.spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            match imu.read(Duration::from_millis(100), |s| stats.push(&mut tx, s)) {
                Ok(Read::Ended) => break,
                Ok(_) => {}
                Err(e) => {
                    stats.errors.fetch_add(1, Ordering::Relaxed);
                    log::warn!("{e}");
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        }
        stats.ended.store(true, Ordering::Release);
    })
}

/// Receives VO datagrams until `stop`, pushing every pose into `tx` (module doc).
pub fn spawn_vo<'s, 'q: 's>(
    scope: &'s std::thread::Scope<'s, '_>,
    mut vo: UdpVo,
    mut tx: Producer<'q, VoPose>,
    stats: &'s CaptureStats,
    stop: &'s AtomicBool,
) -> std::thread::ScopedJoinHandle<'s, ()> {
    scope.spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            match vo.recv() {
                Ok(Recv::Pose(p)) => stats.push(&mut tx, p),
                Ok(Recv::Dropped(_)) => {
                    stats.rejected.fetch_add(1, Ordering::Relaxed);
                }
                Ok(Recv::Timeout) => {}
                Err(e) => {
                    stats.errors.fetch_add(1, Ordering::Relaxed);
                    log::warn!("{e}");
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        }
        stats.ended.store(true, Ordering::Release);
    })
}

/// Something with a time, for the queue and paced sources.
pub trait Stamped: Copy {
    /// The measurement (or image) time, ns.
    fn t_ns(&self) -> i64;
    /// The same with its time moved by `d` ns.
    fn shifted(self, d: i64) -> Self;
}

impl Stamped for ImuSample {
    fn t_ns(&self) -> i64 {
        self.t_ns
    }
    fn shifted(self, d: i64) -> Self {
        ImuSample {
            t_ns: self.t_ns + d,
            ..self
        }
    }
}

impl Stamped for VoPose {
    fn t_ns(&self) -> i64 {
        self.t_ns
    }
    fn shifted(self, d: i64) -> Self {
        VoPose {
            t_ns: self.t_ns + d,
            ..self
        }
    }
}

/// The loop's end of a capture thread's queue: every queued sample has arrived, so each poll
/// hands the next over; [`Polled::Ended`] once the thread has stopped and the queue is empty.
pub struct Queued<'q, T> {
    rx: Consumer<'q, T>,
    stats: &'q CaptureStats,
}

impl<'q, T> Queued<'q, T> {
    /// The consumer `rx` of the thread whose tally is `stats`.
    pub fn new(rx: Consumer<'q, T>, stats: &'q CaptureStats) -> Self {
        Queued { rx, stats }
    }

    /// Samples waiting.
    pub fn depth(&self) -> usize {
        self.rx.len()
    }

    fn poll(&mut self) -> Polled<T> {
        let got = match self.rx.dequeue() {
            Some(v) => Polled::Ready(v),
            None if self.stats.ended.load(Ordering::Acquire) => {
                // The thread may have pushed its last samples just before it stopped.
                self.rx.dequeue().map_or(Polled::Ended, Polled::Ready)
            }
            None => Polled::NotYet,
        };
        if matches!(got, Polled::Ready(_)) {
            self.stats.popped.fetch_add(1, Ordering::Relaxed);
        }
        got
    }
}

impl ImuSource for Queued<'_, ImuSample> {
    type Error = LiveError;
    fn poll_imu(&mut self, _until_ns: i64) -> Result<Polled<ImuSample>, LiveError> {
        Ok(self.poll())
    }
}

impl OdometrySource for Queued<'_, VoPose> {
    type Error = LiveError;
    fn poll_vo(&mut self, _until_ns: i64) -> Result<Polled<VoPose>, LiveError> {
        Ok(self.poll())
    }
}

/// No samples at all (VO `none`: the fusion runs on the IMU alone).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoSamples;

impl ImuSource for NoSamples {
    type Error = LiveError;
    fn poll_imu(&mut self, _until_ns: i64) -> Result<Polled<ImuSample>, LiveError> {
        Ok(Polled::Ended)
    }
}

impl OdometrySource for NoSamples {
    type Error = LiveError;
    fn poll_vo(&mut self, _until_ns: i64) -> Result<Polled<VoPose>, LiveError> {
        Ok(Polled::Ended)
    }
}

/// The offset that puts `rec`'s first sensor message at `start_ns` on the device's clock.
pub fn offset_of(rec: &Recording, start_ns: i64) -> i64 {
    let first = [
        rec.frame_received_ns(0),
        rec.imu_received_ns().first().copied(),
        rec.vo_received_ns().first().copied(),
    ]
    .into_iter()
    .flatten()
    .min()
    .unwrap_or(start_ns);
    start_ns - first
}

/// A recording's frames at their own pace on the device's clock (module doc): frame `i` is
/// lent when the clock reaches its arrival plus the offset, with its time moved by the offset.
pub struct PacedFrames<'r> {
    rec: &'r Recording,
    next: usize,
    offset_ns: i64,
}

impl<'r> PacedFrames<'r> {
    /// `rec`'s frames, re-timed by `offset_ns` ([`offset_of`]).
    pub fn new(rec: &'r Recording, offset_ns: i64) -> Self {
        PacedFrames {
            rec,
            next: 0,
            offset_ns,
        }
    }
}

impl FrameSource for PacedFrames<'_> {
    type Error = RecordingError;

    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, Self::Error> {
        let (Some(frame), Some(at)) = (
            self.rec.frame(self.next),
            self.rec.frame_received_ns(self.next),
        ) else {
            return Ok(None);
        };
        self.next += 1;
        sleep_until(&MonotonicClock, at + self.offset_ns);
        let frame = frame.with_seq(frame.seq(), frame.t_ns() + self.offset_ns);
        Ok(Some(f(&frame)))
    }
}

/// A recording's IMU samples or VO poses on the device's clock (module doc): each available
/// once the clock has passed its arrival plus the offset.
pub struct PacedSamples<'r, T> {
    samples: &'r [T],
    arrivals: &'r [i64],
    next: usize,
    offset_ns: i64,
}

impl<'r, T: Stamped> PacedSamples<'r, T> {
    /// `samples` arriving at `arrivals`, re-timed by `offset_ns`.
    pub fn new(samples: &'r [T], arrivals: &'r [i64], offset_ns: i64) -> Self {
        PacedSamples {
            samples,
            arrivals,
            next: 0,
            offset_ns,
        }
    }

    fn poll(&mut self) -> Polled<T> {
        let now = MonotonicClock.now_ns();
        match (self.samples.get(self.next), self.arrivals.get(self.next)) {
            (Some(s), Some(at)) if at + self.offset_ns <= now => {
                self.next += 1;
                Polled::Ready(s.shifted(self.offset_ns))
            }
            (Some(_), Some(_)) => Polled::NotYet,
            _ => Polled::Ended,
        }
    }
}

impl ImuSource for PacedSamples<'_, ImuSample> {
    type Error = LiveError;
    fn poll_imu(&mut self, _until_ns: i64) -> Result<Polled<ImuSample>, LiveError> {
        Ok(self.poll())
    }
}

impl OdometrySource for PacedSamples<'_, VoPose> {
    type Error = LiveError;
    fn poll_vo(&mut self, _until_ns: i64) -> Result<Polled<VoPose>, LiveError> {
        Ok(self.poll())
    }
}

/// One of the camera kinds.
pub enum Camera<'r> {
    /// V4L2.
    V4l(Box<crate::hal::v4l::V4l2Camera>),
    /// A recording.
    Mcap(PacedFrames<'r>),
}

impl FrameSource for Camera<'_> {
    type Error = LiveError;
    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, LiveError> {
        match self {
            Camera::V4l(c) => c.next_frame(f).map_err(|e| live_err(&e)),
            Camera::Mcap(p) => p.next_frame(f).map_err(|e| live_err(&e)),
        }
    }
}

/// One of the IMU kinds.
pub enum Imu<'r> {
    /// An IIO capture thread's queue.
    Queued(Queued<'r, ImuSample>),
    /// A recording.
    Mcap(PacedSamples<'r, ImuSample>),
    /// None.
    None(NoSamples),
}

impl ImuSource for Imu<'_> {
    type Error = LiveError;
    fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, LiveError> {
        match self {
            Imu::Queued(q) => q.poll_imu(until_ns),
            Imu::Mcap(p) => p.poll_imu(until_ns),
            Imu::None(n) => n.poll_imu(until_ns),
        }
    }
}

/// One of the VO kinds.
pub enum Vo<'r> {
    /// A UDP capture thread's queue.
    Queued(Queued<'r, VoPose>),
    /// A recording.
    Mcap(PacedSamples<'r, VoPose>),
    /// None.
    None(NoSamples),
}

impl OdometrySource for Vo<'_> {
    type Error = LiveError;
    fn poll_vo(&mut self, until_ns: i64) -> Result<Polled<VoPose>, LiveError> {
        match self {
            Vo::Queued(q) => q.poll_vo(until_ns),
            Vo::Mcap(p) => p.poll_vo(until_ns),
            Vo::None(n) => n.poll_vo(until_ns),
        }
    }
}

/// The recording tee (module doc): writes each input as the loop hands it over. A write that
/// fails is counted and the first error kept; the run goes on.
pub struct Tee<'w, W: std::io::Write + std::io::Seek> {
    w: &'w mut RecordingWriter<W>,
    /// Writes that failed.
    pub failed: u64,
    /// The first failure.
    pub first_error: Option<RecordingError>,
}

impl<'w, W: std::io::Write + std::io::Seek> Tee<'w, W> {
    /// A tee into `w`.
    pub fn new(w: &'w mut RecordingWriter<W>) -> Self {
        Tee {
            w,
            failed: 0,
            first_error: None,
        }
    }

    fn note(&mut self, r: Result<(), RecordingError>) {
        if let Err(e) = r {
            self.failed += 1;
            self.first_error.get_or_insert(e);
        }
    }
}

impl<W: std::io::Write + std::io::Seek> Observer for Tee<'_, W> {
    fn frame_in(&mut self, frame: &Frame<'_>, now_ns: i64) {
        let r = self.w.write_frame_received(frame, now_ns.max(frame.t_ns()));
        self.note(r);
    }
    fn imu_in(&mut self, s: &ImuSample, now_ns: i64) {
        let r = self.w.write_imu_received(s, now_ns.max(s.t_ns));
        self.note(r);
    }
    fn vo_in(&mut self, v: &VoPose, now_ns: i64) {
        let r = self.w.write_vo_received(v, now_ns.max(v.t_ns));
        self.note(r);
    }
}

/// Observers side by side: each sees everything; the loop stops when either asks.
pub struct Both<'a, A: Observer, B: Observer>(pub &'a mut A, pub &'a mut B);

impl<A: Observer, B: Observer> Observer for Both<'_, A, B> {
    fn frame_in(&mut self, frame: &Frame<'_>, now_ns: i64) {
        self.0.frame_in(frame, now_ns);
        self.1.frame_in(frame, now_ns);
    }
    fn imu_in(&mut self, s: &ImuSample, now_ns: i64) {
        self.0.imu_in(s, now_ns);
        self.1.imu_in(s, now_ns);
    }
    fn vo_in(&mut self, v: &VoPose, now_ns: i64) {
        self.0.vo_in(v, now_ns);
        self.1.vo_in(v, now_ns);
    }
    fn frame_done(&mut self, frames: u64, step_ns: i64) {
        self.0.frame_done(frames, step_ns);
        self.1.frame_done(frames, step_ns);
    }
    fn frame_error(&mut self, fault: &Fault) {
        self.0.frame_error(fault);
        self.1.frame_error(fault);
    }
    fn keep_going(&mut self) -> bool {
        // Both are asked every time (a timer in either keeps running).
        let a = self.0.keep_going();
        let b = self.1.keep_going();
        a && b
    }
}

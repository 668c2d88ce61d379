//! A seeded fault injector for the three sources: wrappers that put faults into the stream of
//! the source they wrap, on a plan ([`FaultPlan`], parsed from one spec such as
//! `black@50+20,drop@120+30,dup@200,drop~0.02,imu-gap@6+1,vo-lost@10+2`). It is how the tests
//! and `egopose replay --faults SPEC` put a device's faults into a clean recording (issue 16).
//!
//! - [`FaultyFrames`]: the camera's faults, by frame (`KIND@FRAME[+COUNT]`).
//! - [`FaultyImu`]: the IMU's, by time (`KIND@SECONDS+SECONDS` from the first sample): a gap
//!   (`imu-gap`), saturation at ±16 g and ±2000 °/s (`imu-sat`), NaN from the driver
//!   (`imu-nan`), and a gyro bias step from a time on (`gyro-bias@SECONDS:RAD_PER_S`, on every
//!   axis).
//! - [`FaultyVo`]: the VO's, by time from the first pose: lost (`vo-lost`, no poses), a reset
//!   (`vo-reset@SECONDS`: from then on a new map, its origin at the camera, turned 90° in yaw
//!   and at twice the scale), and none at all (`vo-none`).
//!
//! Frame `k` of the plan is the `k`-th frame the wrapped source hands out (0-based), whatever
//! its sequence number. A dropped frame is read and never handed on: the consumer sees a
//! sequence gap, as after a driver's drop or a camera outage. A duplicate is handed out twice,
//! with the same sequence number and time. Black and white frames keep the geometry; a
//! wrong-size frame is 8 × 8 GREY8. Random drops draw from a xorshift generator seeded by the
//! plan, so a plan and a source give the same stream every time.
//!
//! Not for the per-frame path of a device: the wrapper copies faulty frames into a buffer it
//! grows on first use.
use std::vec::Vec;

use crate::{
    Frame, FrameSource, ImuSample, ImuSource, OdometrySource, PixelFormat, Polled, VoPose,
};

/// What happens to one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameFault {
    /// Never handed on (a gap).
    Drop,
    /// Handed on twice.
    Duplicate,
    /// Every pixel 0 (a covered lens, a dark frame).
    Black,
    /// Every pixel 255 (blown out).
    White,
    /// Replaced by an 8 × 8 GREY8 frame (a driver that changed mode).
    WrongSize,
    /// Its timestamp 50 ms earlier: before the previous frame's (a timestamp going backwards).
    Back,
    /// Never handed on, and the frames after it renumbered so that the sequence has no gap:
    /// the camera stalled (its time jumps, its numbers do not).
    Stall,
    /// From this frame on, every timestamp 1 s later (the camera's clock stepped forward).
    ClockJump,
}

impl FrameFault {
    /// The spec's name of the fault.
    pub const fn name(self) -> &'static str {
        match self {
            FrameFault::Drop => "drop",
            FrameFault::Duplicate => "dup",
            FrameFault::Black => "black",
            FrameFault::White => "white",
            FrameFault::WrongSize => "size",
            FrameFault::Back => "back",
            FrameFault::Stall => "stall",
            FrameFault::ClockJump => "tjump",
        }
    }

    const ALL: [FrameFault; 8] = [
        FrameFault::Drop,
        FrameFault::Duplicate,
        FrameFault::Black,
        FrameFault::White,
        FrameFault::WrongSize,
        FrameFault::Back,
        FrameFault::Stall,
        FrameFault::ClockJump,
    ];
}

/// A fault of the IMU or the VO, over a span of time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SampleFault {
    /// No IMU samples.
    ImuGap,
    /// Every IMU value at its rail (±16 g, ±2000 °/s), with its sign.
    ImuSaturated,
    /// Every IMU value NaN.
    ImuNan,
    /// Every IMU value infinite, with its sign.
    ImuInf,
    /// Consecutive IMU samples swapped in pairs (out of order).
    ImuOrder,
    /// Every IMU timestamp this much later, ns, from the start on (no end): clock skew between
    /// the IMU and the camera, or (large) a step of the IMU's clock; negative goes backwards.
    ImuSkew(i64),
    /// VO poses at most this rate, Hz (a VO running at the wrong rate).
    VoRate(f64),
    /// The gyro reads this much more on every axis, rad/s, from the start on (no end).
    GyroBias(f32),
    /// No VO poses.
    VoLost,
    /// From the start on, a new map: origin at the camera, 90° of yaw, twice the scale.
    VoReset,
}

/// ±16 g, m/s².
pub const ACCEL_RAIL_M_S2: f32 = 16.0 * 9.806_65;
/// ±2000 °/s, rad/s.
pub const GYRO_RAIL_RAD_S: f32 = 2000.0 * core::f32::consts::PI / 180.0;

/// Which frames get which fault.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultPlan {
    /// `(start s, duration s, fault)` of the IMU and VO, times from each stream's first sample.
    pub timed: Vec<(f64, f64, SampleFault)>,
    /// `(first frame, count, fault)` runs, in the spec's order (the first that covers a frame
    /// wins).
    pub runs: Vec<(u64, u64, FrameFault)>,
    /// Probability of dropping any other frame.
    pub drop_rate: f64,
    /// Seed of the random drops.
    pub seed: u64,
}

impl FaultPlan {
    /// Parses a comma-separated spec of `KIND@FRAME[+COUNT]` runs (KIND: drop, dup, black,
    /// white, size) and at most one `drop~P` (each other frame dropped with probability P);
    /// `seed` seeds the random drops. An empty spec is no fault.
    pub fn parse(spec: &str, seed: u64) -> Result<FaultPlan, String> {
        let mut plan = FaultPlan {
            seed,
            ..FaultPlan::default()
        };
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            if let Some(t) = timed(item)? {
                plan.timed.push(t);
                continue;
            }
            if let Some(p) = item.strip_prefix("drop~") {
                let p: f64 = p
                    .parse()
                    .ok()
                    .filter(|p| (0.0..=1.0).contains(p))
                    .ok_or_else(|| format!("fault {item:?}: drop~P needs P in [0, 1]"))?;
                plan.drop_rate = p;
                continue;
            }
            let (kind, at) = item
                .split_once('@')
                .ok_or_else(|| format!("fault {item:?}: expected KIND@FRAME[+COUNT]"))?;
            let fault = FrameFault::ALL
                .into_iter()
                .find(|f| f.name() == kind)
                .ok_or_else(|| {
                    format!("fault {item:?}: unknown kind {kind:?} (drop, dup, black, white, size)")
                })?;
            let (first, count) = match at.split_once('+') {
                Some((a, n)) => (a, n),
                None => (at, "1"),
            };
            let num = |s: &str| {
                s.parse::<u64>()
                    .map_err(|_| format!("fault {item:?}: {s:?} is not a frame count"))
            };
            let (first, count) = (num(first)?, num(count)?);
            if count == 0 {
                return Err(format!("fault {item:?}: a run of 0 frames"));
            }
            plan.runs.push((first, count, fault));
        }
        Ok(plan)
    }

    /// The IMU or VO fault at `t_s` from the stream's start; `imu` picks the stream.
    fn timed_at(&self, t_s: f64, imu: bool) -> Option<SampleFault> {
        self.timed
            .iter()
            .find(|(a, d, f)| {
                let on_imu = !matches!(
                    f,
                    SampleFault::VoLost | SampleFault::VoReset | SampleFault::VoRate(_)
                );
                // A skew moves every sample's time (`FaultyImu::skew_ns`), it is no sample's
                // fault: it must not hide the faults listed after it.
                let skew = matches!(f, SampleFault::ImuSkew(_));
                on_imu == imu && !skew && t_s >= *a && t_s < a + d
            })
            .map(|r| r.2)
    }

    fn scheduled(&self, k: u64) -> Option<FrameFault> {
        self.runs
            .iter()
            .find(|(a, n, _)| (*a..a + n).contains(&k))
            .map(|r| r.2)
    }
}

/// Parses one IMU or VO item (`None`: not one of theirs).
fn timed(item: &str) -> Result<Option<(f64, f64, SampleFault)>, String> {
    let Some((kind, at)) = item.split_once('@') else {
        return Ok(match item {
            "vo-none" => Some((0.0, f64::INFINITY, SampleFault::VoLost)),
            _ => None,
        });
    };
    let secs = |s: &str| {
        s.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| format!("fault {item:?}: {s:?} is not a time in seconds"))
    };
    let span = |f: SampleFault| -> Result<Option<(f64, f64, SampleFault)>, String> {
        let (a, d) = at
            .split_once('+')
            .ok_or_else(|| format!("fault {item:?}: expected {kind}@SECONDS+SECONDS"))?;
        Ok(Some((secs(a)?, secs(d)?, f)))
    };
    match kind {
        "imu-gap" => span(SampleFault::ImuGap),
        "imu-sat" => span(SampleFault::ImuSaturated),
        "imu-nan" => span(SampleFault::ImuNan),
        "imu-inf" => span(SampleFault::ImuInf),
        "imu-order" => span(SampleFault::ImuOrder),
        "imu-skew" => {
            let (a, ms) = at
                .split_once(':')
                .ok_or_else(|| format!("fault {item:?}: expected imu-skew@SECONDS:MILLISECONDS"))?;
            let ms: f64 = ms
                .parse()
                .ok()
                .filter(|m: &f64| m.is_finite() && m.abs() < 1e9)
                .ok_or_else(|| format!("fault {item:?}: {ms:?} is not a time in milliseconds"))?;
            let skew = SampleFault::ImuSkew((ms * 1e6).round() as i64);
            Ok(Some((secs(a)?, f64::INFINITY, skew)))
        }
        "vo-rate" => {
            let (span_text, hz) = at
                .split_once(':')
                .ok_or_else(|| format!("fault {item:?}: expected vo-rate@SECONDS+SECONDS:HZ"))?;
            let hz: f64 = hz
                .parse()
                .ok()
                .filter(|h: &f64| h.is_finite() && *h > 0.0)
                .ok_or_else(|| format!("fault {item:?}: {hz:?} is not a rate in Hz"))?;
            let (a, d) = span_text
                .split_once('+')
                .ok_or_else(|| format!("fault {item:?}: expected vo-rate@SECONDS+SECONDS:HZ"))?;
            Ok(Some((secs(a)?, secs(d)?, SampleFault::VoRate(hz))))
        }
        "vo-lost" => span(SampleFault::VoLost),
        "vo-reset" => Ok(Some((secs(at)?, f64::INFINITY, SampleFault::VoReset))),
        "gyro-bias" => {
            let (a, b) = at
                .split_once(':')
                .ok_or_else(|| format!("fault {item:?}: expected gyro-bias@SECONDS:RAD_PER_S"))?;
            let b: f32 = b
                .parse()
                .ok()
                .filter(|b: &f32| b.is_finite())
                .ok_or_else(|| format!("fault {item:?}: {b:?} is not a rate in rad/s"))?;
            Ok(Some((secs(a)?, f64::INFINITY, SampleFault::GyroBias(b))))
        }
        _ => Ok(None),
    }
}

/// The IMU's faults over any [`ImuSource`] (module doc).
#[derive(Debug)]
pub struct FaultyImu<I> {
    inner: I,
    plan: FaultPlan,
    t0: Option<i64>,
    /// A sample held back to be handed out after the next one (`imu-order`).
    held: Option<ImuSample>,
    /// Samples dropped, and changed.
    pub counts: (u64, u64),
}

impl<I: ImuSource> FaultyImu<I> {
    /// `inner`'s samples under `plan`'s IMU faults.
    pub fn new(inner: I, plan: FaultPlan) -> Self {
        FaultyImu {
            inner,
            plan,
            t0: None,
            held: None,
            counts: (0, 0),
        }
    }

    /// The skew in force at `t_s` (the sum of the `imu-skew` items begun by then).
    fn skew_ns(&self, t_s: f64) -> i64 {
        self.plan
            .timed
            .iter()
            .filter_map(|(a, _, f)| match f {
                SampleFault::ImuSkew(ns) if t_s >= *a => Some(*ns),
                _ => None,
            })
            .sum()
    }
}

impl<I: ImuSource> ImuSource for FaultyImu<I> {
    type Error = I::Error;

    fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, I::Error> {
        if let Some(s) = self.held.take() {
            return Ok(Polled::Ready(s));
        }
        loop {
            let mut s = match self.inner.poll_imu(until_ns)? {
                Polled::Ready(s) => s,
                other => return Ok(other),
            };
            let t0 = *self.t0.get_or_insert(s.t_ns);
            let t = (s.t_ns - t0) as f64 * 1e-9;
            let rail = |v: f32, r: f32| if v < 0.0 { -r } else { r };
            let skew = self.skew_ns(t);
            if skew != 0 {
                s.t_ns += skew;
                self.counts.1 += 1;
            }
            let fault = self.plan.timed_at(t, true);
            match fault {
                None => return Ok(Polled::Ready(s)),
                Some(SampleFault::ImuGap) => {
                    self.counts.0 += 1;
                    continue;
                }
                Some(SampleFault::ImuSaturated) => {
                    s.accel_m_s2 = s.accel_m_s2.map(|v| rail(v, ACCEL_RAIL_M_S2));
                    s.gyro_rad_s = s.gyro_rad_s.map(|v| rail(v, GYRO_RAIL_RAD_S));
                }
                Some(SampleFault::ImuNan) => {
                    s.accel_m_s2 = [f32::NAN; 3];
                    s.gyro_rad_s = [f32::NAN; 3];
                }
                Some(SampleFault::ImuInf) => {
                    s.accel_m_s2 = s.accel_m_s2.map(|v| rail(v, f32::INFINITY));
                    s.gyro_rad_s = s.gyro_rad_s.map(|v| rail(v, f32::INFINITY));
                }
                Some(SampleFault::ImuOrder) => {
                    // Hand out the next sample first, this one after it.
                    if let Polled::Ready(mut next) = self.inner.poll_imu(until_ns)? {
                        next.t_ns += self.skew_ns((next.t_ns - t0) as f64 * 1e-9);
                        self.held = Some(s);
                        self.counts.1 += 2;
                        return Ok(Polled::Ready(next));
                    }
                    return Ok(Polled::Ready(s));
                }
                Some(SampleFault::GyroBias(b)) => s.gyro_rad_s = s.gyro_rad_s.map(|v| v + b),
                Some(
                    SampleFault::ImuSkew(_)
                    | SampleFault::VoLost
                    | SampleFault::VoReset
                    | SampleFault::VoRate(_),
                ) => unreachable!("timed_at gives the IMU's sample faults only"),
            }
            self.counts.1 += 1;
            return Ok(Polled::Ready(s));
        }
    }
}

/// The VO's faults over any [`OdometrySource`] (module doc).
#[derive(Debug)]
pub struct FaultyVo<V> {
    inner: V,
    plan: FaultPlan,
    t0: Option<i64>,
    /// The camera's map position when the reset came, map units.
    reset_at: Option<[f32; 3]>,
    /// Time of the last pose handed on under `vo-rate`, ns.
    last_kept_ns: Option<i64>,
    /// Poses dropped, and moved into a reset map.
    pub counts: (u64, u64),
}

impl<V: OdometrySource> FaultyVo<V> {
    /// `inner`'s poses under `plan`'s VO faults.
    pub fn new(inner: V, plan: FaultPlan) -> Self {
        FaultyVo {
            inner,
            plan,
            t0: None,
            reset_at: None,
            last_kept_ns: None,
            counts: (0, 0),
        }
    }
}

impl<V: OdometrySource> OdometrySource for FaultyVo<V> {
    type Error = V::Error;

    fn poll_vo(&mut self, until_ns: i64) -> Result<Polled<VoPose>, V::Error> {
        loop {
            let mut v = match self.inner.poll_vo(until_ns)? {
                Polled::Ready(v) => v,
                other => return Ok(other),
            };
            let t0 = *self.t0.get_or_insert(v.t_ns);
            match self.plan.timed_at((v.t_ns - t0) as f64 * 1e-9, false) {
                None => return Ok(Polled::Ready(v)),
                Some(SampleFault::VoLost) => {
                    self.counts.0 += 1;
                    continue;
                }
                Some(SampleFault::VoRate(hz)) => {
                    let period_ns = (1e9 / hz) as i64;
                    if self
                        .last_kept_ns
                        .is_some_and(|t| v.t_ns - t < period_ns - period_ns / 20)
                    {
                        self.counts.0 += 1;
                        continue;
                    }
                    self.last_kept_ns = Some(v.t_ns);
                    return Ok(Polled::Ready(v));
                }
                Some(_) => {
                    // The new map: origin at the camera then, +90° of yaw, twice the scale.
                    let o = *self.reset_at.get_or_insert(v.p_map_cam);
                    let d = [
                        v.p_map_cam[0] - o[0],
                        v.p_map_cam[1] - o[1],
                        v.p_map_cam[2] - o[2],
                    ];
                    v.p_map_cam = [-2.0 * d[1], 2.0 * d[0], 2.0 * d[2]];
                    // q' = q_z(90°) · q, q_z = (0, 0, s, s) with s = √½.
                    let s = core::f32::consts::FRAC_1_SQRT_2;
                    let [x, y, z, w] = v.q_map_cam;
                    v.q_map_cam = [s * (x - y), s * (y + x), s * (z + w), s * (w - z)];
                    v.map_id = v.map_id.wrapping_add(1);
                    self.counts.1 += 1;
                    return Ok(Polled::Ready(v));
                }
            }
        }
    }
}

/// Frames handed on under each fault.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultCounts {
    /// Frames dropped.
    pub dropped: u64,
    /// Frames handed out twice.
    pub duplicated: u64,
    /// Frames blacked out.
    pub black: u64,
    /// Frames blown out.
    pub white: u64,
    /// Frames of the wrong size.
    pub wrong_size: u64,
    /// Frames whose timestamp went backwards.
    pub back: u64,
    /// Frames withheld by a stall.
    pub stalled: u64,
    /// Steps of the camera's clock.
    pub clock_jumps: u64,
}

/// A frame's header: sequence number, time, width, height, stride, format.
type Header = (u64, i64, u32, u32, u32, PixelFormat);

fn header(fr: &Frame<'_>) -> Header {
    (
        fr.seq(),
        fr.t_ns(),
        fr.width(),
        fr.height(),
        fr.stride(),
        fr.format(),
    )
}

/// `h`'s frame over `buf`, which holds its pixels.
fn frame_of(h: Header, buf: &[u8]) -> Frame<'_> {
    let (seq, t, w, ht, stride, fmt) = h;
    Frame::new_checked(seq, t, w, ht, stride, fmt, buf)
        .expect("a header and a buffer made to match")
}

/// `h`'s frame over `len` bytes of `v`, in `buf`.
fn filled(buf: &mut Vec<u8>, len: usize, v: u8, h: Header) -> Frame<'_> {
    buf.clear();
    buf.resize(len, v);
    frame_of(h, buf)
}

/// The fault-injecting frame source (module doc).
#[derive(Debug)]
pub struct FaultyFrames<F> {
    inner: F,
    plan: FaultPlan,
    next: u64,
    rng: u64,
    buf: Vec<u8>,
    /// A duplicate to hand out next: its header (its pixels are in `buf`).
    dup: Option<Header>,
    /// Frames stalled so far (taken off the sequence numbers after them).
    seq_shift: u64,
    /// The camera clock's steps so far, ns (added to the timestamps after them).
    t_shift_ns: i64,
    counts: FaultCounts,
}

impl<F: FrameSource> FaultyFrames<F> {
    /// `inner`'s frames under `plan`.
    pub fn new(inner: F, plan: FaultPlan) -> Self {
        FaultyFrames {
            inner,
            rng: plan.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
            plan,
            next: 0,
            buf: Vec::new(),
            dup: None,
            seq_shift: 0,
            t_shift_ns: 0,
            counts: FaultCounts::default(),
        }
    }

    /// What was injected so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    /// Whether the next random draw drops a frame (xorshift64*).
    fn draw_drop(&mut self) -> bool {
        if self.plan.drop_rate <= 0.0 {
            return false;
        }
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        let u = (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
        u < self.plan.drop_rate
    }
}

impl<F: FrameSource> FrameSource for FaultyFrames<F> {
    type Error = F::Error;

    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, F::Error> {
        if let Some(h) = self.dup.take() {
            return Ok(Some(f(&frame_of(h, &self.buf))));
        }
        let mut f = Some(f);
        loop {
            let k = self.next;
            self.next += 1;
            let fault = match self.plan.scheduled(k) {
                Some(x) => Some(x),
                None if self.draw_drop() => Some(FrameFault::Drop),
                None => None,
            };
            if fault == Some(FrameFault::ClockJump) {
                self.counts.clock_jumps += 1;
                self.t_shift_ns += 1_000_000_000;
            }
            let (seq_shift, t_shift) = (self.seq_shift, self.t_shift_ns);
            let (buf, dup, counts) = (&mut self.buf, &mut self.dup, &mut self.counts);
            let mut stalled = false;
            let got = self.inner.next_frame(|fr| {
                // The header as handed on: renumbered after a stall, moved by the clock's steps
                // (and 50 ms back for `back`).
                let back = if fault == Some(FrameFault::Back) {
                    50_000_000
                } else {
                    0
                };
                let moved = |h: Header| {
                    (
                        h.0 - seq_shift.min(h.0),
                        h.1 + t_shift - back,
                        h.2,
                        h.3,
                        h.4,
                        h.5,
                    )
                };
                let mut hand = |fr: &Frame<'_>| {
                    let h = moved(header(fr));
                    let f = f.take()?;
                    if h == header(fr) {
                        Some(f(fr))
                    } else {
                        Some(f(&fr.with_header(h.0, h.1)))
                    }
                };
                match fault {
                    // A corrupt frame has no pixels to fault: it goes on as it is.
                    _ if fr.is_corrupt() => hand(fr),
                    None | Some(FrameFault::ClockJump) => hand(fr),
                    Some(FrameFault::Back) => {
                        counts.back += 1;
                        hand(fr)
                    }
                    Some(FrameFault::Drop) => {
                        counts.dropped += 1;
                        None
                    }
                    Some(FrameFault::Stall) => {
                        counts.stalled += 1;
                        stalled = true;
                        None
                    }
                    Some(FrameFault::Duplicate) => {
                        counts.duplicated += 1;
                        buf.clear();
                        buf.extend_from_slice(fr.data());
                        *dup = Some(moved(header(fr)));
                        hand(fr)
                    }
                    Some(FrameFault::Black | FrameFault::White) => {
                        let v = if fault == Some(FrameFault::Black) {
                            counts.black += 1;
                            0
                        } else {
                            counts.white += 1;
                            255
                        };
                        hand(&filled(buf, fr.data().len(), v, header(fr)))
                    }
                    Some(FrameFault::WrongSize) => {
                        counts.wrong_size += 1;
                        let h = (fr.seq(), fr.t_ns(), 8, 8, 8, PixelFormat::Grey8);
                        hand(&filled(buf, 64, 128, h))
                    }
                }
            })?;
            if stalled {
                self.seq_shift += 1;
            }
            match got {
                None => return Ok(None),
                Some(None) => continue, // dropped: read the next one
                Some(Some(r)) => return Ok(Some(r)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` frames of 4 × 4 grey, pixel value = sequence number.
    struct Frames {
        n: u64,
        next: u64,
        px: [u8; 16],
    }

    impl FrameSource for Frames {
        type Error = core::convert::Infallible;
        fn next_frame<R>(
            &mut self,
            f: impl FnOnce(&Frame<'_>) -> R,
        ) -> Result<Option<R>, Self::Error> {
            if self.next == self.n {
                return Ok(None);
            }
            let s = self.next;
            self.next += 1;
            self.px = [s as u8; 16];
            let fr = Frame::new_checked(s, s as i64 * 40, 4, 4, 4, PixelFormat::Grey8, &self.px)
                .unwrap();
            Ok(Some(f(&fr)))
        }
    }

    /// `look` of each frame handed out of `n` under `spec`, and the counts.
    fn collect<T>(
        spec: &str,
        seed: u64,
        n: u64,
        look: impl Fn(&Frame<'_>) -> T,
    ) -> (Vec<T>, FaultCounts) {
        let plan = FaultPlan::parse(spec, seed).unwrap();
        let mut src = FaultyFrames::new(
            Frames {
                n,
                next: 0,
                px: [0; 16],
            },
            plan,
        );
        let mut out = Vec::new();
        while let Some(x) = src.next_frame(&look).unwrap() {
            out.push(x);
        }
        (out, src.counts())
    }

    fn stream(spec: &str, seed: u64, n: u64) -> (Vec<(u64, u32, u8)>, FaultCounts) {
        collect(spec, seed, n, |f| (f.seq(), f.width(), f.data()[0]))
    }

    #[test]
    fn each_fault_does_what_its_name_says() {
        let (s, c) = stream("drop@2+2,dup@5,black@6,white@7,size@8", 0, 10);
        let seqs: Vec<u64> = s.iter().map(|x| x.0).collect();
        assert_eq!(seqs, [0, 1, 4, 5, 5, 6, 7, 8, 9]);
        assert_eq!(
            (s[3].2, s[4].2),
            (5, 5),
            "the duplicate has the same pixels"
        );
        assert_eq!(s[5].2, 0);
        assert_eq!(s[6].2, 255);
        assert_eq!(s[7].1, 8, "8 x 8");
        assert_eq!(
            c,
            FaultCounts {
                dropped: 2,
                duplicated: 1,
                black: 1,
                white: 1,
                wrong_size: 1,
                ..FaultCounts::default()
            }
        );
    }

    /// (seq, t) of each frame handed out.
    fn times(spec: &str, n: u64) -> (Vec<(u64, i64)>, FaultCounts) {
        collect(spec, 0, n, |f| (f.seq(), f.t_ns()))
    }

    #[test]
    fn timestamps_go_back_jump_and_stall() {
        // The test source's frames are 40 ns apart; `back` is 50 ms, a clock step 1 s.
        let (s, c) = times("back@2,stall@4+2,tjump@7", 9);
        assert_eq!(s[2], (2, 80 - 50_000_000), "back: earlier than frame 1");
        // Frames 4 and 5 stalled: 6, 7, 8 come as 4, 5, 6 (no sequence gap, the time jumps).
        assert_eq!(s[3], (3, 120));
        assert_eq!(s[4], (4, 240));
        assert_eq!(
            s[5],
            (5, 280 + 1_000_000_000),
            "the clock stepped at frame 7"
        );
        assert_eq!(s[6], (6, 320 + 1_000_000_000));
        assert_eq!((c.back, c.stalled, c.clock_jumps), (1, 2, 1));
    }

    #[test]
    fn random_drops_follow_the_rate_and_the_seed() {
        let (a, ca) = stream("drop~0.1", 7, 5000);
        let (b, _) = stream("drop~0.1", 7, 5000);
        let (c, _) = stream("drop~0.1", 8, 5000);
        assert_eq!(a, b, "same seed, same stream");
        assert_ne!(a, c);
        assert!((400..600).contains(&ca.dropped), "{} of 5000", ca.dropped);
        assert_eq!(a.len() as u64 + ca.dropped, 5000);
    }

    /// 400 Hz IMU samples for 2 s, at rest.
    struct Imu(i64);
    impl ImuSource for Imu {
        type Error = core::convert::Infallible;
        fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, Self::Error> {
            if self.0 >= 800 {
                return Ok(Polled::Ended);
            }
            let t_ns = self.0 * 2_500_000;
            if t_ns > until_ns {
                return Ok(Polled::NotYet);
            }
            self.0 += 1;
            Ok(Polled::Ready(ImuSample {
                t_ns,
                gyro_rad_s: [0.01, -0.02, 0.0],
                accel_m_s2: [0.0, 0.0, 9.81],
            }))
        }
    }

    #[test]
    fn imu_faults_by_time_from_the_first_sample() {
        let plan = FaultPlan::parse("imu-gap@0.5+0.25,imu-sat@1+0.1,gyro-bias@1.5:0.05", 0);
        let mut imu = FaultyImu::new(Imu(0), plan.unwrap());
        let mut got = Vec::new();
        while let Polled::Ready(s) = imu.poll_imu(i64::MAX).unwrap() {
            got.push(s);
        }
        assert_eq!(got.len(), 800 - 100, "0.25 s at 400 Hz missing");
        assert!(
            !got.iter()
                .any(|s| (500_000_000..750_000_000).contains(&s.t_ns))
        );
        let at = |t: i64| got.iter().find(|s| s.t_ns == t).unwrap();
        assert_eq!(at(1_000_000_000).accel_m_s2, [ACCEL_RAIL_M_S2; 3]);
        assert_eq!(at(1_000_000_000).gyro_rad_s[1], -GYRO_RAIL_RAD_S);
        assert_eq!(at(1_200_000_000).accel_m_s2, [0.0, 0.0, 9.81]);
        assert!((at(1_600_000_000).gyro_rad_s[0] - 0.06).abs() < 1e-6);
        assert_eq!(imu.counts, (100, 40 + 200));
    }

    #[test]
    fn imu_order_inf_and_skew() {
        let plan = FaultPlan::parse("imu-order@0.5+0.01,imu-inf@1+0.005,imu-skew@1.5:-20", 0);
        let mut imu = FaultyImu::new(Imu(0), plan.unwrap());
        let mut got = Vec::new();
        while let Polled::Ready(s) = imu.poll_imu(i64::MAX).unwrap() {
            got.push(s);
        }
        assert_eq!(got.len(), 800, "nothing dropped");
        let k = got.iter().position(|s| s.t_ns == 502_500_000).unwrap();
        assert_eq!(got[k + 1].t_ns, 500_000_000, "pairs swapped");
        assert!(got.windows(2).filter(|w| w[1].t_ns < w[0].t_ns).count() >= 2);
        let inf = got.iter().find(|s| s.t_ns == 1_000_000_000).unwrap();
        assert_eq!(inf.accel_m_s2[2], f32::INFINITY);
        assert_eq!(inf.gyro_rad_s[1], f32::NEG_INFINITY);
        // From 1.5 s on, 20 ms earlier: the stream steps back by 20 ms once.
        assert!(got.iter().any(|s| s.t_ns == 1_500_000_000 - 20_000_000));
        assert_eq!(got.last().unwrap().t_ns, 799 * 2_500_000 - 20_000_000);
    }

    /// VO at 20 Hz for 2 s, walking along +x at 1 map unit per second.
    struct Vo(i64);
    impl OdometrySource for Vo {
        type Error = core::convert::Infallible;
        fn poll_vo(&mut self, _: i64) -> Result<Polled<VoPose>, Self::Error> {
            if self.0 >= 40 {
                return Ok(Polled::Ended);
            }
            let k = self.0;
            self.0 += 1;
            Ok(Polled::Ready(VoPose {
                t_ns: k * 50_000_000,
                p_map_cam: [k as f32 * 0.05, 0.0, 1.0],
                q_map_cam: [0.0, 0.0, 0.0, 1.0],
                map_id: 0,
                state: crate::VoState::Tracking,
            }))
        }
    }

    #[test]
    fn vo_faults_lose_and_reset_the_map() {
        let plan = FaultPlan::parse("vo-lost@0.5+0.5,vo-reset@1.5", 0).unwrap();
        let mut vo = FaultyVo::new(Vo(0), plan);
        let mut got = Vec::new();
        while let Polled::Ready(v) = vo.poll_vo(i64::MAX).unwrap() {
            got.push(v);
        }
        assert_eq!(got.len(), 30, "0.5 s at 20 Hz lost");
        let after: Vec<&VoPose> = got.iter().filter(|v| v.t_ns >= 1_500_000_000).collect();
        assert!(after.iter().all(|v| v.map_id == 1));
        // The new map starts at the camera, turned +90° in yaw, twice the scale: walking +x
        // becomes walking +y at 2 units per second.
        assert_eq!(after[0].p_map_cam, [0.0, 0.0, 0.0]);
        assert!((after[2].p_map_cam[1] - 0.2).abs() < 1e-6, "{:?}", after[2]);
        let q = after[0].q_map_cam;
        assert!((q[2] - core::f32::consts::FRAC_1_SQRT_2).abs() < 1e-6);
        let mut none = FaultyVo::new(Vo(0), FaultPlan::parse("vo-none", 0).unwrap());
        assert_eq!(none.poll_vo(i64::MAX).unwrap(), Polled::Ended);
    }

    #[test]
    fn vo_at_a_wrong_rate() {
        let plan = FaultPlan::parse("vo-rate@0.5+1:5", 0).unwrap();
        let mut vo = FaultyVo::new(Vo(0), plan);
        let mut got = Vec::new();
        while let Polled::Ready(v) = vo.poll_vo(i64::MAX).unwrap() {
            got.push(v.t_ns);
        }
        // 1 s at 5 Hz instead of 20 Hz: 5 of its 20 poses kept.
        let inside = got
            .iter()
            .filter(|&&t| (500_000_000..1_500_000_000).contains(&t))
            .count();
        assert_eq!(inside, 5);
        assert_eq!(got.len(), 40 - 15);
    }

    #[test]
    fn bad_specs_are_named() {
        let e = |s: &str| FaultPlan::parse(s, 0).unwrap_err();
        assert!(e("smoke@3").contains("unknown kind \"smoke\""));
        assert!(e("drop3").contains("expected KIND@FRAME"));
        assert!(e("drop@x").contains("\"x\" is not a frame count"));
        assert!(e("drop~2").contains("P in [0, 1]"));
        assert!(e("black@4+0").contains("a run of 0 frames"));
        assert!(e("imu-gap@1").contains("expected imu-gap@SECONDS+SECONDS"));
        assert!(e("imu-sat@x+1").contains("\"x\" is not a time"));
        assert!(e("gyro-bias@1").contains("gyro-bias@SECONDS:RAD_PER_S"));
        assert!(e("imu-skew@1").contains("imu-skew@SECONDS:MILLISECONDS"));
        assert!(e("vo-rate@1+2").contains("vo-rate@SECONDS+SECONDS:HZ"));
        assert!(e("vo-rate@1+2:0").contains("not a rate in Hz"));
        assert_eq!(FaultPlan::parse("", 0).unwrap(), FaultPlan::default());
    }
}

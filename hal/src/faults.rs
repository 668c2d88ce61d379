//! A seeded fault injector for frame sources: a [`FrameSource`] wrapper that drops, duplicates,
//! blacks out, blows out or shrinks the frames of the source it wraps, on a plan
//! ([`FaultPlan`], parsed from a spec such as `black@50+20,drop@120+30,dup@200,drop~0.02`).
//! It is how the tests and `egopose replay --faults SPEC` put a camera's faults into a clean
//! recording (issue 16; the IMU and VO faults are not built yet).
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

use crate::{Frame, FrameSource, PixelFormat};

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
        }
    }

    const ALL: [FrameFault; 5] = [
        FrameFault::Drop,
        FrameFault::Duplicate,
        FrameFault::Black,
        FrameFault::White,
        FrameFault::WrongSize,
    ];
}

/// Which frames get which fault.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FaultPlan {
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

    fn scheduled(&self, k: u64) -> Option<FrameFault> {
        self.runs
            .iter()
            .find(|(a, n, _)| (*a..a + n).contains(&k))
            .map(|r| r.2)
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
            let (buf, dup, counts) = (&mut self.buf, &mut self.dup, &mut self.counts);
            let got = self.inner.next_frame(|fr| {
                let mut hand = |fr: &Frame<'_>| f.take().map(|f| f(fr));
                match fault {
                    // A corrupt frame has no pixels to fault: it goes on as it is.
                    _ if fr.is_corrupt() => hand(fr),
                    None => hand(fr),
                    Some(FrameFault::Drop) => {
                        counts.dropped += 1;
                        None
                    }
                    Some(FrameFault::Duplicate) => {
                        counts.duplicated += 1;
                        buf.clear();
                        buf.extend_from_slice(fr.data());
                        *dup = Some(header(fr));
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

    fn stream(spec: &str, seed: u64, n: u64) -> (Vec<(u64, u32, u8)>, FaultCounts) {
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
        while let Some(x) = src
            .next_frame(|f| (f.seq(), f.width(), f.data()[0]))
            .unwrap()
        {
            out.push(x);
        }
        (out, src.counts())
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
                wrong_size: 1
            }
        );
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

    #[test]
    fn bad_specs_are_named() {
        let e = |s: &str| FaultPlan::parse(s, 0).unwrap_err();
        assert!(e("smoke@3").contains("unknown kind \"smoke\""));
        assert!(e("drop3").contains("expected KIND@FRAME"));
        assert!(e("drop@x").contains("\"x\" is not a frame count"));
        assert!(e("drop~2").contains("P in [0, 1]"));
        assert!(e("black@4+0").contains("a run of 0 frames"));
        assert_eq!(FaultPlan::parse("", 0).unwrap(), FaultPlan::default());
    }
}

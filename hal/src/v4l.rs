//! The fisheye camera over V4L2 (the `v4l` crate): a memory-mapped capture stream lent frame by
//! frame, zero copy.
//!
//! [`V4l2Camera::open`] opens `/dev/videoN`, sets the configured format (GREY or YUYV, width x
//! height) and refuses to go on if the driver picks another (the error names both), then maps
//! [`V4l2Config::buffers`] buffers and starts streaming. Each [`FrameSource::next_frame`]
//! dequeues one buffer (waiting at most [`V4l2Config::timeout`]: a stalled camera is an
//! [`ErrorKind::Timeout`] error, not a hang), lends its first `bytesused` bytes as a
//! [`Frame`], and queues it again when the callback returns. The buffer's metadata becomes the
//! frame's sequence number and time by [`Tracker::convert`] (a pure function, tested without a
//! device):
//!
//! - **Sequence**: the driver's `sequence` counts frames from the stream's start; a jump means
//!   the driver dropped frames, which the pipeline turns into `invalid:sequence_gap` records.
//!   Across a reopen (after an unplug) the count restarts, so the camera keeps its own
//!   sequence: the frames the outage lasted (its duration over the frame period) are skipped
//!   in it, and the pipeline writes a gap record for each.
//! - **Time**: with `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC` the timestamp is on `CLOCK_MONOTONIC`;
//!   with `TSTAMP_SRC_SOE` it marks the start of exposure, otherwise (`EOF`, the default) the end
//!   of the frame's readout. Mid-exposure is then `ts + exposure/2` (SOE) or
//!   `ts − readout − exposure/2` (EOF), with the exposure read from
//!   `V4L2_CID_EXPOSURE_ABSOLUTE` at start-up (or [`V4l2Config::exposure_us`]) and the readout
//!   from [`V4l2Config::readout_us`]. A driver whose timestamps are not monotonic (`COPY`,
//!   `UNKNOWN`) is stamped with the dequeue time on `CLOCK_MONOTONIC` minus the readout and
//!   half the exposure, and counted ([`V4l2Counters::restamped`]).
//! - **Errors**: a buffer the driver flags `V4L2_BUF_FLAG_ERROR` is lent flagged corrupt
//!   ([`Frame::is_corrupt`]): the pipeline answers it `invalid:bad_frame`. A `bytesused` short of
//!   the format's size is the same.
//! - **Unplug** (`ENODEV`): the stream is dropped, the error returned
//!   ([`ErrorKind::Disconnected`]); the next calls try to reopen with a backoff of 0.1 s doubling
//!   to 2 s, returning the same error until the device is back.
//!
//! The crate's stream panics in its `Drop` when `STREAMOFF` fails with anything but `ENODEV`.
//! This module stops the stream itself first; if that fails with another error the stream is
//! leaked (its buffers stay mapped until the process exits) and the failure logged in
//! [`V4l2Counters::leaked_streams`], never a panic.
//!
//! Not run on hardware here: no video device exists on the build machines (README).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use v4l::buffer::{Flags, Type};
use v4l::io::mmap::Stream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::Capture;
use v4l::{Device, FourCC};

use crate::clock::MonotonicClock;
use crate::{Clock, ErrorKind, Frame, FrameError, FrameSource, PixelFormat};

/// What to ask of the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct V4l2Config {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// GREY or YUYV.
    pub format: PixelFormat,
    /// Buffers mapped (3-4: one being read, the others filling).
    pub buffers: u32,
    /// Longest wait for a frame.
    pub timeout: Duration,
    /// Exposure, µs, when the driver has no `V4L2_CID_EXPOSURE_ABSOLUTE`.
    pub exposure_us: u32,
    /// Time from the end of exposure to the end-of-frame timestamp, µs (the sensor's readout).
    pub readout_us: u32,
    /// Nominal frame period, ns (for the frames an outage skipped).
    pub frame_period_ns: i64,
}

impl Default for V4l2Config {
    fn default() -> Self {
        V4l2Config {
            width: 1280,
            height: 1024,
            format: PixelFormat::Grey8,
            buffers: 4,
            timeout: Duration::from_secs(1),
            exposure_us: 0,
            readout_us: 0,
            frame_period_ns: 40_000_000,
        }
    }
}

/// A V4L2 failure, naming the device.
#[derive(Debug)]
pub struct V4l2Error {
    /// The device.
    pub path: String,
    /// What went wrong.
    pub message: String,
    /// The coarse kind.
    pub kind: ErrorKind,
}

impl std::fmt::Display for V4l2Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "v4l:{}: {}", self.path, self.message)
    }
}

impl std::error::Error for V4l2Error {}

impl crate::Error for V4l2Error {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// The metadata of one dequeued buffer, as the driver gave it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferMeta {
    /// Bytes of image data in the buffer.
    pub bytesused: u32,
    /// `V4L2_BUF_FLAG_*`.
    pub flags: u32,
    /// The driver's frame counter.
    pub sequence: u32,
    /// Timestamp, seconds and microseconds.
    pub sec: i64,
    /// See [`BufferMeta::sec`].
    pub usec: i64,
}

/// What a buffer became.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Converted {
    /// The camera's sequence number.
    pub seq: u64,
    /// Mid-exposure time on `CLOCK_MONOTONIC`, ns.
    pub t_ns: i64,
    /// The buffer is unusable (flagged by the driver, or short).
    pub corrupt: bool,
    /// The timestamp was not monotonic and the dequeue time stood in.
    pub restamped: bool,
}

/// The camera's sequence across stream restarts, and the timestamp rules (module doc).
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    /// Sequence of this stream's first buffer in the camera's numbering, and the driver's.
    base: Option<(u64, u32)>,
    last: Option<(u64, i64)>,
}

impl Tracker {
    /// A new stream starts (after a reopen): its first buffer continues the count after the
    /// frames the outage skipped.
    pub fn restart(&mut self) {
        self.base = None;
    }

    /// Converts one buffer's metadata (module doc). `frame_bytes` is the format's image size,
    /// `now_ns` the dequeue time, `exposure_ns` / `readout_ns` the sensor's.
    pub fn convert(
        &mut self,
        m: &BufferMeta,
        frame_bytes: usize,
        now_ns: i64,
        exposure_ns: i64,
        readout_ns: i64,
        period_ns: i64,
    ) -> Converted {
        let flags = Flags::from_bits_truncate(m.flags);
        let ts_ns = m.sec.saturating_mul(1_000_000_000) + m.usec * 1000;
        let ts_type = flags & Flags::TIMESTAMP_MASK;
        let (t_ns, restamped) = if ts_type == Flags::TIMESTAMP_MONOTONIC {
            if (flags & Flags::TSTAMP_SRC_MASK) == Flags::TSTAMP_SRC_SOE {
                (ts_ns + exposure_ns / 2, false)
            } else {
                (ts_ns - readout_ns - exposure_ns / 2, false)
            }
        } else {
            (now_ns - readout_ns - exposure_ns / 2, true)
        };
        let seq = match (self.base, self.last) {
            (Some((b, s0)), _) => b + m.sequence.wrapping_sub(s0) as u64,
            (None, None) => {
                self.base = Some((0, m.sequence));
                0
            }
            (None, Some((last_seq, last_t))) => {
                let skipped = if period_ns > 0 && t_ns > last_t {
                    ((t_ns - last_t) as f64 / period_ns as f64).round() as u64
                } else {
                    1
                };
                let b = last_seq + skipped.max(1);
                self.base = Some((b, m.sequence));
                b
            }
        };
        self.last = Some((seq, t_ns));
        Converted {
            seq,
            t_ns,
            corrupt: flags.contains(Flags::ERROR) || (m.bytesused as usize) < frame_bytes,
            restamped,
        }
    }
}

/// What the camera has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct V4l2Counters {
    /// Frames lent.
    pub frames: u64,
    /// Frames the driver dropped (sequence jumps).
    pub dropped: u64,
    /// Buffers flagged corrupt or short.
    pub corrupt: u64,
    /// Frames stamped with the dequeue time (non-monotonic driver timestamps).
    pub restamped: u64,
    /// Waits that timed out.
    pub timeouts: u64,
    /// Times the device went away.
    pub unplugs: u64,
    /// Reopens that succeeded.
    pub reopens: u64,
    /// Streams leaked because `STREAMOFF` failed (see the module doc).
    pub leaked_streams: u64,
}

const V4L2_CID_EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;

fn fourcc(f: PixelFormat) -> FourCC {
    match f {
        PixelFormat::Grey8 => FourCC::new(b"GREY"),
        PixelFormat::Yuyv => FourCC::new(b"YUYV"),
    }
}

/// The camera (module doc).
pub struct V4l2Camera {
    path: PathBuf,
    cfg: V4l2Config,
    stream: Option<(Device, Stream<'static>)>,
    stride: u32,
    exposure_ns: i64,
    tracker: Tracker,
    last_driver_seq: Option<u32>,
    next_try: Option<(Instant, Duration)>,
    counters: V4l2Counters,
}

impl std::fmt::Debug for V4l2Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Camera")
            .field("path", &self.path)
            .field("cfg", &self.cfg)
            .field("counters", &self.counters)
            .finish()
    }
}

impl V4l2Camera {
    /// Opens and starts the camera at `path` (module doc).
    pub fn open(path: &Path, cfg: &V4l2Config) -> Result<V4l2Camera, V4l2Error> {
        let mut cam = V4l2Camera {
            path: path.to_path_buf(),
            cfg: cfg.clone(),
            stream: None,
            stride: 0,
            exposure_ns: cfg.exposure_us as i64 * 1000,
            tracker: Tracker::default(),
            last_driver_seq: None,
            next_try: None,
            counters: V4l2Counters::default(),
        };
        cam.start()?;
        Ok(cam)
    }

    /// The tally.
    pub fn counters(&self) -> V4l2Counters {
        self.counters
    }

    fn err(&self, kind: ErrorKind, message: impl Into<String>) -> V4l2Error {
        V4l2Error {
            path: self.path.display().to_string(),
            message: message.into(),
            kind,
        }
    }

    fn io(&self, what: &str, e: std::io::Error) -> V4l2Error {
        let kind = match e.raw_os_error() {
            Some(19) | Some(6) => ErrorKind::Disconnected,
            _ if e.kind() == std::io::ErrorKind::TimedOut => ErrorKind::Timeout,
            _ if e.kind() == std::io::ErrorKind::NotFound => ErrorKind::Disconnected,
            _ => ErrorKind::Io,
        };
        self.err(kind, format!("{what}: {e}"))
    }

    fn start(&mut self) -> Result<(), V4l2Error> {
        let dev = Device::with_path(&self.path).map_err(|e| self.io("cannot open", e))?;
        let want = fourcc(self.cfg.format);
        let mut fmt = dev.format().map_err(|e| self.io("VIDIOC_G_FMT", e))?;
        fmt.width = self.cfg.width;
        fmt.height = self.cfg.height;
        fmt.fourcc = want;
        let got = dev
            .set_format(&fmt)
            .map_err(|e| self.io("VIDIOC_S_FMT", e))?;
        if (got.width, got.height, got.fourcc) != (self.cfg.width, self.cfg.height, want) {
            return Err(self.err(
                ErrorKind::Unsupported,
                format!(
                    "asked for {}x{} {}, the driver set {}x{} {}",
                    self.cfg.width, self.cfg.height, want, got.width, got.height, got.fourcc
                ),
            ));
        }
        // A checked frame of this geometry must fit the buffers the driver will fill.
        let row = self.cfg.width as usize * self.cfg.format.bytes_per_pixel();
        if (got.stride as usize) < row {
            return Err(self.err(
                ErrorKind::Unsupported,
                format!(
                    "the driver's stride {} is below one row ({row} bytes)",
                    got.stride
                ),
            ));
        }
        if let Ok(c) = dev.control(V4L2_CID_EXPOSURE_ABSOLUTE)
            && let v4l::control::Value::Integer(v) = c.value
        {
            // 100 µs units.
            self.exposure_ns = v * 100_000;
        }
        let mut stream = Stream::with_buffers(&dev, Type::VideoCapture, self.cfg.buffers.max(2))
            .map_err(|e| self.io("mapping buffers", e))?;
        stream.set_timeout(self.cfg.timeout);
        self.stride = got.stride;
        self.stream = Some((dev, stream));
        self.tracker.restart();
        self.last_driver_seq = None;
        Ok(())
    }

    /// Stops and drops the stream without the crate's panic (module doc).
    fn stop(&mut self) {
        if let Some((dev, mut stream)) = self.stream.take() {
            match stream.stop() {
                Ok(()) => drop(stream),
                Err(e) if e.raw_os_error() == Some(19) => drop(stream),
                Err(e) => {
                    log::warn!(
                        "v4l:{}: STREAMOFF failed ({e}); the stream is leaked",
                        self.path.display()
                    );
                    self.counters.leaked_streams += 1;
                    std::mem::forget(stream);
                }
            }
            drop(dev);
        }
    }

    /// Tries to reopen after an unplug, no more often than the backoff allows.
    fn reopen(&mut self) -> Result<(), V4l2Error> {
        let now = Instant::now();
        let (at, backoff) = self.next_try.unwrap_or((now, Duration::from_millis(100)));
        if now < at {
            std::thread::sleep((at - now).min(self.cfg.timeout));
            if Instant::now() < at {
                return Err(self.err(ErrorKind::Disconnected, "unplugged; waiting to reopen"));
            }
        }
        match self.start() {
            Ok(()) => {
                self.next_try = None;
                self.counters.reopens += 1;
                Ok(())
            }
            Err(e) => {
                self.next_try = Some((
                    Instant::now() + backoff,
                    (backoff * 2).min(Duration::from_secs(2)),
                ));
                Err(e)
            }
        }
    }
}

impl Drop for V4l2Camera {
    fn drop(&mut self) {
        self.stop();
    }
}

impl FrameSource for V4l2Camera {
    type Error = V4l2Error;

    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, Self::Error> {
        if self.stream.is_none() {
            self.reopen()?;
        }
        let (w, h, format, stride) = (
            self.cfg.width,
            self.cfg.height,
            self.cfg.format,
            self.stride,
        );
        let frame_bytes =
            stride as usize * (h as usize - 1) + w as usize * format.bytes_per_pixel();
        let (readout_ns, period) = (self.cfg.readout_us as i64 * 1000, self.cfg.frame_period_ns);
        let exposure_ns = self.exposure_ns;
        let (_, stream) = self.stream.as_mut().expect("started above");
        // time_t is 32 bits on some boards' ABIs, 64 on others: widen without a lint.
        #[allow(clippy::useless_conversion)]
        let next = stream.next().map(|(buf, meta)| {
            let m = BufferMeta {
                bytesused: meta.bytesused,
                flags: meta.flags.bits(),
                sequence: meta.sequence,
                sec: i64::from(meta.timestamp.sec),
                usec: i64::from(meta.timestamp.usec),
            };
            (buf, m)
        });
        let (buf, m) = match next {
            Ok(x) => x,
            Err(e) => {
                let err = self.io("VIDIOC_DQBUF", e);
                match err.kind {
                    ErrorKind::Timeout => self.counters.timeouts += 1,
                    ErrorKind::Disconnected => {
                        self.counters.unplugs += 1;
                        self.stop();
                    }
                    _ => {}
                }
                return Err(err);
            }
        };
        let now = MonotonicClock.now_ns();
        let c = self
            .tracker
            .convert(&m, frame_bytes, now, exposure_ns, readout_ns, period);
        if let Some(prev) = self.last_driver_seq {
            self.counters.dropped += m.sequence.wrapping_sub(prev).saturating_sub(1) as u64;
        }
        self.last_driver_seq = Some(m.sequence);
        self.counters.restamped += c.restamped as u64;
        self.counters.corrupt += c.corrupt as u64;
        self.counters.frames += 1;
        let used = &buf[..(m.bytesused as usize).min(buf.len())];
        let frame = if c.corrupt || used.len() < frame_bytes {
            // Lent with its geometry over a zero image, flagged: the pipeline never reads it.
            Frame::corrupt(c.seq, c.t_ns, w, h, stride, format)
        } else {
            let path = &self.path;
            Frame::new_checked(c.seq, c.t_ns, w, h, stride, format, used).map_err(
                |e: FrameError| V4l2Error {
                    path: path.display().to_string(),
                    message: e.to_string(),
                    kind: ErrorKind::Corrupt,
                },
            )?
        };
        Ok(Some(f(&frame)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MONO: u32 = 0x2000;
    const SOE: u32 = 0x1_0000;
    const ERROR: u32 = 0x40;

    fn meta(sequence: u32, t_us: i64, flags: u32) -> BufferMeta {
        BufferMeta {
            bytesused: 100,
            flags,
            sequence,
            sec: t_us / 1_000_000,
            usec: t_us % 1_000_000,
        }
    }

    #[test]
    fn timestamps_become_mid_exposure_by_their_source() {
        let mut t = Tracker::default();
        // End of frame (the default): minus readout and half the exposure.
        let c = t.convert(
            &meta(0, 1_000_000, MONO),
            100,
            0,
            8_000_000,
            12_000_000,
            40_000_000,
        );
        assert_eq!(c.t_ns, 1_000_000_000 - 12_000_000 - 4_000_000);
        assert!(!c.restamped && !c.corrupt);
        // Start of exposure: plus half the exposure.
        let c = t.convert(
            &meta(1, 1_040_000, MONO | SOE),
            100,
            0,
            8_000_000,
            12_000_000,
            40_000_000,
        );
        assert_eq!(c.t_ns, 1_040_000_000 + 4_000_000);
        // Not monotonic: the dequeue time stands in.
        let c = t.convert(
            &meta(2, 5, 0x4000),
            100,
            2_000_000_000,
            8_000_000,
            0,
            40_000_000,
        );
        assert_eq!((c.t_ns, c.restamped), (2_000_000_000 - 4_000_000, true));
    }

    #[test]
    fn sequence_jumps_stay_and_a_reopen_skips_the_outage() {
        let mut t = Tracker::default();
        let s = |t: &mut Tracker, seq: u32, ms: i64| {
            t.convert(&meta(seq, ms * 1000, MONO), 100, 0, 0, 0, 40_000_000)
                .seq
        };
        assert_eq!(s(&mut t, 7, 0), 0);
        assert_eq!(s(&mut t, 8, 40), 1);
        assert_eq!(s(&mut t, 11, 160), 4, "two dropped frames");
        // Unplugged for 1 s; the new stream's counter restarts at 0.
        t.restart();
        assert_eq!(s(&mut t, 0, 1_160), 29);
        assert_eq!(s(&mut t, 1, 1_200), 30);
    }

    #[test]
    fn flagged_and_short_buffers_are_corrupt() {
        let mut t = Tracker::default();
        assert!(
            t.convert(&meta(0, 0, MONO | ERROR), 100, 0, 0, 0, 1)
                .corrupt
        );
        assert!(t.convert(&meta(1, 40, MONO), 101, 0, 0, 0, 1).corrupt);
        assert!(!t.convert(&meta(2, 80, MONO), 100, 0, 0, 0, 1).corrupt);
    }
}

//! # egopose-hal: the hardware edge
//!
//! The small, driver-facing crate of egopose (the split `embassy-time-driver` / `embassy-time`
//! makes): the traits the firmware core calls to get sensor data and hand out poses, and the
//! sample types that cross that line. `no_std`, no heap, no dependencies beyond `defmt` (off by
//! default). Real drivers and test devices live side by side behind the same traits, as
//! smoltcp's `phy` does: the recorded-file replay ([`recording`], feature `recording`) is a
//! [`FrameSource`], [`ImuSource`] and [`OdometrySource`] at once, so the pipeline can replay a
//! file as if it were the device. [`faults`] (feature `std`) wraps a frame source to inject a
//! camera's faults (drops, duplicates, black, white and wrong-size frames) on a seeded plan.
//!
//! ## Conventions
//! - Time: `t_ns`, integer nanoseconds on the device's monotonic clock ([`Clock`]). Samples carry
//!   the time the sensor measured them (mid-exposure for frames), not the time they arrived.
//! - Units: metres, radians, seconds; accelerations in m/s^2 (specific force, gravity included),
//!   angular rates in rad/s.
//! - Quaternions are `[x, y, z, w]` (glam's order), unit length, active rotations.
//! - `T_a_b` / `p_a_b` / `q_a_b` is the pose of frame `b` expressed in frame `a` (it maps points
//!   from `b` into `a`).
//! - Errors: drivers keep rich error types; generic code matches the coarse [`ErrorKind`], as
//!   embedded-hal does.
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "clock")]
pub mod clock;
#[cfg(feature = "json")]
pub mod datagram;
#[cfg(feature = "std")]
pub mod faults;
#[cfg(feature = "iio")]
pub mod iio;
#[cfg(feature = "recording")]
pub mod recording;
#[cfg(feature = "udp")]
pub mod udp;
#[cfg(feature = "v4l")]
pub mod v4l;
pub mod wire;

/// Number of joints in the Mo2Cap2 skeleton every record carries.
pub const NUM_JOINTS: usize = 15;

/// A coarse error kind that generic code can act on, whatever the driver.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device or file went away (unplugged, closed, end of a truncated file).
    Disconnected,
    /// Nothing arrived within the driver's deadline.
    Timeout,
    /// Bytes arrived but do not decode (bad CRC, wrong length, unknown layout).
    Corrupt,
    /// The device offers something this build cannot handle (pixel format, rate, version).
    Unsupported,
    /// An operating-system I/O error.
    Io,
    /// Anything else; the driver's own error says more.
    Other,
}

/// The error trait every driver error implements.
pub trait Error: core::fmt::Debug {
    /// The coarse kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// Pixel layout of a fisheye frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum PixelFormat {
    /// 8-bit luminance, one byte per pixel.
    Grey8,
    /// YUV 4:2:2 packed as Y0 U Y1 V, two bytes per pixel (V4L2 `YUYV`).
    Yuyv,
}

impl PixelFormat {
    /// Bytes per pixel of this layout.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Grey8 => 1,
            PixelFormat::Yuyv => 2,
        }
    }

    /// A stable one-byte code for file formats.
    pub const fn code(self) -> u8 {
        match self {
            PixelFormat::Grey8 => 0,
            PixelFormat::Yuyv => 1,
        }
    }

    /// The inverse of [`PixelFormat::code`].
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(PixelFormat::Grey8),
            1 => Some(PixelFormat::Yuyv),
            _ => None,
        }
    }
}

/// Why a frame's geometry does not match its bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrameError {
    /// Width or height is zero.
    EmptyImage,
    /// `stride` is smaller than `width * bytes_per_pixel`.
    StrideTooSmall,
    /// YUYV needs an even width.
    OddYuyvWidth,
    /// The buffer is shorter than `stride * height`.
    BufferTooShort {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::EmptyImage => write!(f, "frame has zero width or height"),
            FrameError::StrideTooSmall => write!(f, "frame stride is smaller than one row"),
            FrameError::OddYuyvWidth => write!(f, "YUYV frame width must be even"),
            FrameError::BufferTooShort { needed, got } => {
                write!(f, "frame buffer holds {got} bytes, geometry needs {needed}")
            }
        }
    }
}

/// One fisheye frame, lent by its source for the duration of a callback (zero copy: a V4L2
/// mmap buffer or a slice of a recording).
///
/// Made only by [`Frame::new_checked`], so a `Frame` in hand is always consistent: its
/// geometry is non-empty, YUYV frames have an even width, the stride holds a row and the buffer
/// holds every row. The pipeline, the detectors and the writers rely on that and do not check
/// again (smoltcp's `Packet::new_checked`). The one exception says so: a frame the driver
/// captured but flagged unusable ([`Frame::corrupt`], e.g. `V4L2_BUF_FLAG_ERROR`) carries its
/// sequence number, time and nominal geometry and no pixels; [`Frame::is_corrupt`] tells, and
/// the pipeline answers it `invalid:bad_frame` without reading it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    seq: u64,
    t_ns: i64,
    width: u32,
    height: u32,
    stride: u32,
    format: PixelFormat,
    data: &'a [u8],
    corrupt: bool,
}

impl<'a> Frame<'a> {
    /// A frame whose geometry is checked against its buffer.
    pub fn new_checked(
        seq: u64,
        t_ns: i64,
        width: u32,
        height: u32,
        stride: u32,
        format: PixelFormat,
        data: &'a [u8],
    ) -> Result<Self, FrameError> {
        if width == 0 || height == 0 {
            return Err(FrameError::EmptyImage);
        }
        if format == PixelFormat::Yuyv && !width.is_multiple_of(2) {
            return Err(FrameError::OddYuyvWidth);
        }
        let row = width as usize * format.bytes_per_pixel();
        if (stride as usize) < row {
            return Err(FrameError::StrideTooSmall);
        }
        let needed = stride as usize * (height as usize - 1) + row;
        if data.len() < needed {
            return Err(FrameError::BufferTooShort {
                needed,
                got: data.len(),
            });
        }
        Ok(Frame {
            seq,
            t_ns,
            width,
            height,
            stride,
            format,
            data,
            corrupt: false,
        })
    }

    /// A frame that was captured but whose bytes are unusable: no pixels (module doc of
    /// [`Frame`]).
    pub const fn corrupt(
        seq: u64,
        t_ns: i64,
        width: u32,
        height: u32,
        stride: u32,
        format: PixelFormat,
    ) -> Frame<'static> {
        Frame {
            seq,
            t_ns,
            width,
            height,
            stride,
            format,
            data: &[],
            corrupt: true,
        }
    }

    /// The same frame (pixels, geometry, corruption) under another sequence number and time: a
    /// driver's renumbering, a clock step (the fault injector's).
    pub const fn with_header(&self, seq: u64, t_ns: i64) -> Frame<'a> {
        Frame { seq, t_ns, ..*self }
    }

    /// Whether this is a [`Frame::corrupt`] frame (no pixels).
    pub const fn is_corrupt(&self) -> bool {
        self.corrupt
    }

    /// The sensor's frame counter. Consecutive frames differ by one; a jump is a dropped frame
    /// the pipeline must account for.
    pub const fn seq(&self) -> u64 {
        self.seq
    }

    /// Capture time (mid-exposure), ns.
    pub const fn t_ns(&self) -> i64 {
        self.t_ns
    }

    /// Width in pixels.
    pub const fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub const fn height(&self) -> u32 {
        self.height
    }

    /// Bytes from the start of one row to the next.
    pub const fn stride(&self) -> u32 {
        self.stride
    }

    /// Pixel layout.
    pub const fn format(&self) -> PixelFormat {
        self.format
    }

    /// The pixels: at least `stride * (height - 1) + width * bytes_per_pixel` bytes (none for
    /// a [`Frame::corrupt`] one).
    pub const fn data(&self) -> &'a [u8] {
        self.data
    }

    /// The same pixels under another sequence number and time (a fault injector's duplicate, a
    /// renumbered replay).
    pub const fn with_seq(self, seq: u64, t_ns: i64) -> Self {
        Frame { seq, t_ns, ..self }
    }

    /// The bytes of row `y` (`width * bytes_per_pixel` of them). Panics on a corrupt frame.
    pub fn row(&self, y: u32) -> &'a [u8] {
        let start = y as usize * self.stride as usize;
        &self.data[start..start + self.width as usize * self.format.bytes_per_pixel()]
    }
}

/// One IMU sample in the IMU's own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ImuSample {
    /// Measurement time, ns.
    pub t_ns: i64,
    /// Angular rate, rad/s, IMU frame.
    pub gyro_rad_s: [f32; 3],
    /// Specific force (gravity included: +9.81 up at rest), m/s^2, IMU frame.
    pub accel_m_s2: [f32; 3],
}

/// Tracking state reported by the visual odometry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum VoState {
    /// The pose is valid in the current map.
    Tracking,
    /// Tracking is lost; the pose fields repeat the last valid pose and must not be used.
    Lost,
}

/// One camera pose from the visual odometry, in the VO's own map frame: unknown scale, arbitrary
/// origin and yaw, and a new map (with a new scale) after every reset.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct VoPose {
    /// Time of the image the pose belongs to, ns.
    pub t_ns: i64,
    /// Camera position in the VO map, map units (metres times an unknown scale).
    pub p_map_cam: [f32; 3],
    /// Camera orientation in the VO map, `[x, y, z, w]`.
    pub q_map_cam: [f32; 4],
    /// Map identity: increments each time the VO re-initialises (new origin and scale).
    pub map_id: u32,
    /// Tracking state.
    pub state: VoState,
}

/// How much a pose record can be trusted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum TrackStatus {
    /// Measured this frame.
    Tracked,
    /// Predicted from earlier frames; the measurement was missing or rejected.
    Coasting,
    /// No usable pose; the joints repeat the last pose (or zeros before the first one).
    Invalid(InvalidReason),
}

/// Why a record is invalid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum InvalidReason {
    /// Frames went missing (the sequence number jumped); one record per missing frame.
    SequenceGap,
    /// The frame's bytes or geometry were unusable.
    BadFrame,
    /// The local model failed or produced non-finite output.
    ModelFailure,
    /// No camera pose is known yet (fusion not initialised).
    NoCameraPose,
    /// Still filling the first segment.
    WarmingUp,
    /// The solver's result failed its checks.
    SolverRejected,
    /// The frame shows nothing: nearly one brightness over the image (a covered lens, a black
    /// or blown-out frame); the model is not run on it.
    NoImage,
}

impl InvalidReason {
    /// Every reason, in declaration order.
    pub const ALL: [InvalidReason; 7] = [
        InvalidReason::SequenceGap,
        InvalidReason::BadFrame,
        InvalidReason::ModelFailure,
        InvalidReason::NoCameraPose,
        InvalidReason::WarmingUp,
        InvalidReason::SolverRejected,
        InvalidReason::NoImage,
    ];

    /// The lowercase name used in CSV and logs (`invalid:<name>`).
    pub const fn as_str(self) -> &'static str {
        match self {
            InvalidReason::SequenceGap => "sequence_gap",
            InvalidReason::BadFrame => "bad_frame",
            InvalidReason::ModelFailure => "model_failure",
            InvalidReason::NoCameraPose => "no_camera_pose",
            InvalidReason::WarmingUp => "warming_up",
            InvalidReason::SolverRejected => "solver_rejected",
            InvalidReason::NoImage => "no_image",
        }
    }

    /// The inverse of [`InvalidReason::as_str`]; `None` for an unknown name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.as_str() == name)
    }
}

/// A camera pose in the world frame (z up, metres) at a record's time: the head-mounted
/// camera's position and orientation, which is the head's.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CameraPose {
    /// Camera position in the world, metres.
    pub p_world_cam: [f32; 3],
    /// Camera orientation in the world, `[x, y, z, w]`.
    pub q_world_cam: [f32; 4],
}

/// The record handed to a [`PoseSink`] once per captured frame (or sequence gap).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseRecord {
    /// Sequence number of the frame this record answers.
    pub seq: u64,
    /// Time of that frame, ns.
    pub t_ns: i64,
    /// Trust in this record.
    pub status: TrackStatus,
    /// The 15 Mo2Cap2 joints in the world frame (z up, metres).
    pub joints_world: [[f32; 3]; NUM_JOINTS],
    /// Per-joint confidence in [0, 1].
    pub confidence: [f32; NUM_JOINTS],
    /// Per-joint P(the joint is visible in the frame) in [0, 1], from the local model's
    /// visibility head: low for a joint hidden by the body or by furniture, or outside the
    /// image. A separate number from the confidence, which says how likely the joint's
    /// position is right (a hidden joint is often still placed well). 1 for every joint of a
    /// valid record when the model has no visibility head; 0 in invalid records.
    pub visibility: [f32; NUM_JOINTS],
    /// The camera pose the joints were lifted into the world with (`None` when there was
    /// none, e.g. before the fusion found gravity, or for a sequence gap).
    pub camera: Option<CameraPose>,
}

/// A source of fisheye frames.
pub trait FrameSource {
    /// The driver's error.
    type Error: Error;

    /// Waits for the next frame and lends it to `f`; the buffer goes back to the driver when `f`
    /// returns. `Ok(None)` means the stream has ended (a replay at its end).
    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, Self::Error>;
}

/// What a poll of a sample stream found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Polled<T> {
    /// The next sample.
    Ready(T),
    /// Nothing yet: the stream goes on, ask again later.
    NotYet,
    /// The stream has ended (a replay at its end, a source that was never there): no sample
    /// will come again.
    Ended,
}

impl<T> Polled<T> {
    /// The sample, if one was ready.
    pub fn ready(self) -> Option<T> {
        match self {
            Polled::Ready(t) => Some(t),
            Polled::NotYet | Polled::Ended => None,
        }
    }
}

/// A source of IMU samples.
pub trait ImuSource {
    /// The driver's error.
    type Error: Error;

    /// The next sample measured at or before `until_ns`, oldest first; [`Polled::NotYet`] when
    /// none is pending yet, [`Polled::Ended`] once the stream has ended.
    fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, Self::Error>;
}

/// A source of visual-odometry poses.
pub trait OdometrySource {
    /// The driver's error.
    type Error: Error;

    /// The next pose that has reached the device by `until_ns` (a VO delivers a pose some
    /// latency after its image time, `VoPose::t_ns`), in arrival order; [`Polled::NotYet`] when
    /// none is pending yet, [`Polled::Ended`] once the stream has ended (or for a device
    /// without VO).
    fn poll_vo(&mut self, until_ns: i64) -> Result<Polled<VoPose>, Self::Error>;
}

/// Where pose records go (the avatar feed, a file).
pub trait PoseSink {
    /// The driver's error.
    type Error: Error;

    /// Hands one record over; must not block for long.
    fn send(&mut self, pose: &PoseRecord) -> Result<(), Self::Error>;
}

/// The device's monotonic clock.
pub trait Clock {
    /// Nanoseconds since an arbitrary, fixed origin.
    fn now_ns(&self) -> i64;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_geometry_is_checked() {
        let buf = [0u8; 16];
        assert!(Frame::new_checked(0, 0, 4, 4, 4, PixelFormat::Grey8, &buf).is_ok());
        assert_eq!(
            Frame::new_checked(0, 0, 4, 4, 4, PixelFormat::Yuyv, &buf),
            Err(FrameError::StrideTooSmall)
        );
        assert_eq!(
            Frame::new_checked(0, 0, 3, 2, 8, PixelFormat::Yuyv, &buf),
            Err(FrameError::OddYuyvWidth)
        );
        assert_eq!(
            Frame::new_checked(0, 0, 4, 5, 4, PixelFormat::Grey8, &buf),
            Err(FrameError::BufferTooShort {
                needed: 20,
                got: 16
            })
        );
        // The last row needs only `width` bytes, not a full stride.
        let f = Frame::new_checked(0, 0, 2, 2, 8, PixelFormat::Yuyv, &buf[..12]).unwrap();
        assert_eq!(f.row(1), &buf[8..12]);
    }

    #[test]
    fn invalid_reason_names_round_trip() {
        for r in InvalidReason::ALL {
            assert_eq!(InvalidReason::parse(r.as_str()), Some(r));
        }
        assert_eq!(InvalidReason::parse("Sequence_Gap"), None);
        assert_eq!(InvalidReason::parse(""), None);
    }

    #[test]
    fn pixel_format_codes_round_trip() {
        for f in [PixelFormat::Grey8, PixelFormat::Yuyv] {
            assert_eq!(PixelFormat::from_code(f.code()), Some(f));
        }
        assert_eq!(PixelFormat::from_code(7), None);
    }
}

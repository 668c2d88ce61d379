//! Wire codecs of the sample types: fixed little-endian binary layouts, one per type, encoded
//! into fixed-size arrays and decoded from byte slices. `no_std`, no heap: the recording files
//! ([`crate::recording`]) and the live loop's network backends use the same bytes.
//! `docs/recording.md` gives the tables; [`crate::recording::Stream::schema_text`] carries them
//! into every file.
//!
//! Decoding checks everything it can without context: the length, the codes (pixel format,
//! VO state, record status), that reserved bytes are zero, that floats are finite, and for a
//! frame header that its geometry fits the pixel bytes that follow ([`crate::Frame::new_checked`]).
//! Errors are [`WireError`] values whose `Display` names the field and the value.
use crate::{
    CameraPose, Frame, FrameError, ImuSample, InvalidReason, NUM_JOINTS, PixelFormat, PoseRecord,
    TrackStatus, VoPose, VoState,
};
use core::fmt;

/// Bytes of the frame header in front of the pixels.
pub const FRAME_HEADER_LEN: usize = 32;
/// Bytes of an IMU message.
pub const IMU_LEN: usize = 32;
/// Bytes of a VO message.
pub const VO_LEN: usize = 44;
/// Bytes of a ground-truth message.
pub const GROUND_TRUTH_LEN: usize = 224;
/// Bytes of a pose-record message, layout v1 (no camera pose).
pub const POSE_V1_LEN: usize = 260;
/// Bytes of a pose-record message, layout v2 (v1 plus the camera pose the record was lifted
/// with).
pub const POSE_V2_LEN: usize = 292;
/// Bytes of a pose-record message, layout v3 (v2 plus the per-joint visibility).
pub const POSE_LEN: usize = 352;

/// Simulator ground truth for one frame: what a simulated session really did. Not a sensor
/// sample: the device never sees it; recordings of simulated sessions carry it for evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct GroundTruth {
    /// Sequence number of the frame this truth belongs to.
    pub seq: u64,
    /// Time, ns.
    pub t_ns: i64,
    /// The 15 joints in the world frame (z up, metres).
    pub joints_world: [[f32; 3]; NUM_JOINTS],
    /// Camera position in the world, metres.
    pub p_world_cam: [f32; 3],
    /// Camera orientation in the world, `[x, y, z, w]`.
    pub q_world_cam: [f32; 4],
}

/// The first non-finite value of a message: field, index, value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NonFinite {
    /// The field's name.
    pub field: &'static str,
    /// Index of the value inside the field.
    pub index: usize,
    /// The value (NaN or an infinity).
    pub value: f32,
}

impl fmt::Display for NonFinite {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}[{}] is {} (must be finite)",
            self.field, self.index, self.value
        )
    }
}

/// The first non-finite value among `fields`, if any.
pub fn first_non_finite(fields: &[(&'static str, &[f32])]) -> Option<NonFinite> {
    fields.iter().find_map(|(field, vals)| {
        vals.iter()
            .position(|v| !v.is_finite())
            .map(|index| NonFinite {
                field,
                index,
                value: vals[index],
            })
    })
}

/// Why bytes do not decode.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum WireError {
    /// The message has the wrong length for its layout.
    Length {
        /// The message type (`"IMU"`, `"VO"`, ...).
        what: &'static str,
        /// Bytes given.
        got: usize,
        /// Bytes of the layout.
        want: usize,
        /// The layout's version.
        layout: u32,
    },
    /// A frame message shorter than its header.
    ShortFrameHeader {
        /// Bytes given.
        got: usize,
    },
    /// An unknown pixel format code.
    PixelFormat {
        /// The frame's sequence number.
        seq: u64,
        /// The code.
        code: u8,
    },
    /// A frame header whose geometry does not fit the pixel bytes.
    Geometry {
        /// The frame's sequence number.
        seq: u64,
        /// What is wrong.
        error: FrameError,
    },
    /// A frame whose pixel bytes are more than its geometry needs.
    PixelLength {
        /// The frame's sequence number.
        seq: u64,
        /// Pixel bytes given.
        got: usize,
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
        /// Row stride, bytes.
        stride: u32,
        /// Pixel bytes the geometry needs.
        needed: usize,
    },
    /// Reserved bytes that are not zero.
    Reserved {
        /// The message type.
        what: &'static str,
        /// First byte offset of the reserved range.
        from: usize,
        /// End of the range.
        to: usize,
    },
    /// An unknown VO state code.
    VoState {
        /// The code.
        code: u8,
    },
    /// A pose record's status and reason codes do not go together or are unknown.
    Status {
        /// The record's sequence number.
        seq: u64,
        /// Status code.
        status: u8,
        /// Reason code.
        reason: u8,
    },
    /// An unknown camera-presence flag of a pose record.
    CameraFlag {
        /// The record's sequence number.
        seq: u64,
        /// The flag.
        flag: u8,
    },
    /// A NaN or an infinity.
    NonFinite {
        /// The message type.
        what: &'static str,
        /// The value.
        value: NonFinite,
    },
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            WireError::Length {
                what,
                got,
                want,
                layout,
            } => write!(
                f,
                "{what} message is {got} bytes, layout v{layout} has {want}"
            ),
            WireError::ShortFrameHeader { got } => write!(
                f,
                "frame message is {got} bytes, shorter than its {FRAME_HEADER_LEN}-byte header"
            ),
            WireError::PixelFormat { seq, code } => {
                write!(f, "frame seq {seq}: unknown pixel format code {code}")
            }
            WireError::Geometry { seq, error } => write!(f, "frame seq {seq}: {error}"),
            WireError::PixelLength {
                seq,
                got,
                width,
                height,
                stride,
                needed,
            } => write!(
                f,
                "frame seq {seq}: {got} pixel bytes, geometry {width}x{height} stride {stride} \
                 needs {needed}"
            ),
            WireError::Reserved { what, from, to } => {
                write!(f, "{what}: reserved bytes at {from}..{to} are not zero")
            }
            WireError::VoState { code } => {
                write!(f, "VO state code {code} (known: 0 Tracking, 1 Lost)")
            }
            WireError::Status {
                seq,
                status,
                reason,
            } => {
                write!(f, "pose seq {seq}: ")?;
                match status {
                    2 => write!(f, "invalid reason code {reason} (known: 1..=7)"),
                    0 | 1 => write!(
                        f,
                        "reason code {reason} on a record whose status {status} is not Invalid"
                    ),
                    s => write!(
                        f,
                        "status code {s} (known: 0 Tracked, 1 Coasting, 2 Invalid)"
                    ),
                }
            }
            WireError::CameraFlag { seq, flag } => write!(
                f,
                "pose seq {seq}: camera flag {flag} (known: 0 none, 1 present)"
            ),
            WireError::NonFinite { what, value } => write!(f, "{what}: {value}"),
        }
    }
}

impl core::error::Error for WireError {}

/// The number of pixel bytes a frame's geometry needs (the last row without stride padding).
pub fn frame_pixel_len(width: u32, height: u32, stride: u32, format: PixelFormat) -> usize {
    stride as usize * (height as usize).saturating_sub(1)
        + width as usize * format.bytes_per_pixel()
}

/// Little-endian writer into a fixed buffer; the layouts fill it exactly.
struct Put<'a> {
    b: &'a mut [u8],
    at: usize,
}

impl Put<'_> {
    fn bytes(&mut self, v: &[u8]) {
        self.b[self.at..self.at + v.len()].copy_from_slice(v);
        self.at += v.len();
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_le_bytes());
        }
    }
}

/// Little-endian field reader over one message; lengths are checked by the caller.
struct Fields<'a> {
    b: &'a [u8],
    at: usize,
}

impl Fields<'_> {
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        out.copy_from_slice(&self.b[self.at..self.at + N]);
        self.at += N;
        out
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.bytes())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    fn u8(&mut self) -> u8 {
        self.bytes::<1>()[0]
    }
    fn f32s<const N: usize>(&mut self) -> [f32; N] {
        let mut out = [0f32; N];
        for x in &mut out {
            *x = f32::from_le_bytes(self.bytes());
        }
        out
    }
    fn joints(&mut self) -> [[f32; 3]; NUM_JOINTS] {
        let mut out = [[0f32; 3]; NUM_JOINTS];
        for j in &mut out {
            *j = self.f32s();
        }
        out
    }
    fn reserved(&mut self, n: usize, what: &'static str) -> Result<(), WireError> {
        if self.b[self.at..self.at + n].iter().any(|&x| x != 0) {
            return Err(WireError::Reserved {
                what,
                from: self.at,
                to: self.at + n,
            });
        }
        self.at += n;
        Ok(())
    }
}

fn check_len(b: &[u8], want: usize, what: &'static str, layout: u32) -> Result<(), WireError> {
    if b.len() != want {
        return Err(WireError::Length {
            what,
            got: b.len(),
            want,
            layout,
        });
    }
    Ok(())
}

fn finite(what: &'static str, fields: &[(&'static str, &[f32])]) -> Result<(), WireError> {
    match first_non_finite(fields) {
        Some(value) => Err(WireError::NonFinite { what, value }),
        None => Ok(()),
    }
}

/// The 32-byte header of a frame message, layout v2 (the pixels follow it; none for a corrupt
/// frame, whose flag is bit 0 of byte 29).
pub fn encode_frame_header(f: &Frame<'_>) -> [u8; FRAME_HEADER_LEN] {
    let mut out = [0u8; FRAME_HEADER_LEN];
    let mut p = Put { b: &mut out, at: 0 };
    p.bytes(&f.seq.to_le_bytes());
    p.bytes(&f.t_ns.to_le_bytes());
    p.bytes(&f.width.to_le_bytes());
    p.bytes(&f.height.to_le_bytes());
    p.bytes(&f.stride.to_le_bytes());
    p.bytes(&[f.format.code(), f.is_corrupt() as u8, 0, 0]);
    out
}

/// Decodes a whole frame message (header and pixels) of layout `version` and lends the frame
/// from it: its pixels are the `frame_pixel_len` bytes after the header, exactly (no trailing
/// bytes); v2's corrupt flag (byte 29, bit 0) means no pixels at all. v1 has no flags byte.
pub fn decode_frame(b: &[u8], version: u32) -> Result<Frame<'_>, WireError> {
    if b.len() < FRAME_HEADER_LEN {
        return Err(WireError::ShortFrameHeader { got: b.len() });
    }
    let mut f = Fields { b, at: 0 };
    let seq = f.u64();
    let t_ns = f.i64();
    let width = f.u32();
    let height = f.u32();
    let stride = f.u32();
    let code = f.u8();
    let format = PixelFormat::from_code(code).ok_or(WireError::PixelFormat { seq, code })?;
    if version >= 2 {
        match f.u8() {
            0 => {}
            1 if b.len() == FRAME_HEADER_LEN => {
                f.reserved(2, "frame header")?;
                return Ok(Frame::corrupt(seq, t_ns, width, height, stride, format));
            }
            1 => {
                return Err(WireError::PixelLength {
                    seq,
                    got: b.len() - FRAME_HEADER_LEN,
                    width,
                    height,
                    stride,
                    needed: 0,
                });
            }
            _ => {
                return Err(WireError::Reserved {
                    what: "frame flags",
                    from: 29,
                    to: 30,
                });
            }
        }
        f.reserved(2, "frame header")?;
    } else {
        f.reserved(3, "frame header")?;
    }
    let pixels = &b[FRAME_HEADER_LEN..];
    let frame = Frame::new_checked(seq, t_ns, width, height, stride, format, pixels)
        .map_err(|error| WireError::Geometry { seq, error })?;
    let pixel_len = frame_pixel_len(width, height, stride, format);
    if pixels.len() != pixel_len {
        return Err(WireError::PixelLength {
            seq,
            got: pixels.len(),
            width,
            height,
            stride,
            needed: pixel_len,
        });
    }
    Ok(frame)
}

/// An IMU sample's 32 bytes.
pub fn encode_imu(s: &ImuSample) -> [u8; IMU_LEN] {
    let mut out = [0u8; IMU_LEN];
    let mut p = Put { b: &mut out, at: 0 };
    p.bytes(&s.t_ns.to_le_bytes());
    p.f32s(&s.gyro_rad_s);
    p.f32s(&s.accel_m_s2);
    out
}

/// Decodes an IMU sample.
pub fn decode_imu(b: &[u8]) -> Result<ImuSample, WireError> {
    check_len(b, IMU_LEN, "IMU", 1)?;
    let mut f = Fields { b, at: 0 };
    let s = ImuSample {
        t_ns: f.i64(),
        gyro_rad_s: f.f32s(),
        accel_m_s2: f.f32s(),
    };
    finite(
        "IMU sample",
        &[("gyro_rad_s", &s.gyro_rad_s), ("accel_m_s2", &s.accel_m_s2)],
    )?;
    Ok(s)
}

/// A VO pose's 44 bytes.
pub fn encode_vo(v: &VoPose) -> [u8; VO_LEN] {
    let mut out = [0u8; VO_LEN];
    let mut p = Put { b: &mut out, at: 0 };
    p.bytes(&v.t_ns.to_le_bytes());
    p.f32s(&v.p_map_cam);
    p.f32s(&v.q_map_cam);
    p.bytes(&v.map_id.to_le_bytes());
    let state = match v.state {
        VoState::Tracking => 0,
        VoState::Lost => 1,
    };
    p.bytes(&[state, 0, 0, 0]);
    out
}

/// Decodes a VO pose.
pub fn decode_vo(b: &[u8]) -> Result<VoPose, WireError> {
    check_len(b, VO_LEN, "VO", 1)?;
    let mut f = Fields { b, at: 0 };
    let t_ns = f.i64();
    let p_map_cam = f.f32s();
    let q_map_cam = f.f32s();
    let map_id = f.u32();
    let state = match f.u8() {
        0 => VoState::Tracking,
        1 => VoState::Lost,
        code => return Err(WireError::VoState { code }),
    };
    f.reserved(3, "VO pose")?;
    finite(
        "VO pose",
        &[("p_map_cam", &p_map_cam), ("q_map_cam", &q_map_cam)],
    )?;
    Ok(VoPose {
        t_ns,
        p_map_cam,
        q_map_cam,
        map_id,
        state,
    })
}

/// A ground-truth record's 224 bytes.
pub fn encode_ground_truth(g: &GroundTruth) -> [u8; GROUND_TRUTH_LEN] {
    let mut out = [0u8; GROUND_TRUTH_LEN];
    let mut p = Put { b: &mut out, at: 0 };
    p.bytes(&g.seq.to_le_bytes());
    p.bytes(&g.t_ns.to_le_bytes());
    p.f32s(g.joints_world.as_flattened());
    p.f32s(&g.p_world_cam);
    p.f32s(&g.q_world_cam);
    out
}

/// Decodes a ground-truth record.
pub fn decode_ground_truth(b: &[u8]) -> Result<GroundTruth, WireError> {
    check_len(b, GROUND_TRUTH_LEN, "ground-truth", 1)?;
    let mut f = Fields { b, at: 0 };
    let g = GroundTruth {
        seq: f.u64(),
        t_ns: f.i64(),
        joints_world: f.joints(),
        p_world_cam: f.f32s(),
        q_world_cam: f.f32s(),
    };
    finite(
        "ground truth",
        &[
            ("joints_world", g.joints_world.as_flattened()),
            ("p_world_cam", &g.p_world_cam),
            ("q_world_cam", &g.q_world_cam),
        ],
    )?;
    Ok(g)
}

/// Wire codes of [`TrackStatus`]: (status, reason).
pub const fn status_codes(s: TrackStatus) -> (u8, u8) {
    match s {
        TrackStatus::Tracked => (0, 0),
        TrackStatus::Coasting => (1, 0),
        TrackStatus::Invalid(r) => (
            2,
            match r {
                InvalidReason::SequenceGap => 1,
                InvalidReason::BadFrame => 2,
                InvalidReason::ModelFailure => 3,
                InvalidReason::NoCameraPose => 4,
                InvalidReason::WarmingUp => 5,
                InvalidReason::SolverRejected => 6,
                InvalidReason::NoImage => 7,
            },
        ),
    }
}

/// The inverse of [`status_codes`]; `None` for codes that do not go together.
pub const fn status_from_codes(status: u8, reason: u8) -> Option<TrackStatus> {
    let r = match reason {
        1 => InvalidReason::SequenceGap,
        2 => InvalidReason::BadFrame,
        3 => InvalidReason::ModelFailure,
        4 => InvalidReason::NoCameraPose,
        5 => InvalidReason::WarmingUp,
        6 => InvalidReason::SolverRejected,
        7 => InvalidReason::NoImage,
        _ => {
            return match (status, reason) {
                (0, 0) => Some(TrackStatus::Tracked),
                (1, 0) => Some(TrackStatus::Coasting),
                _ => None,
            };
        }
    };
    match status {
        2 => Some(TrackStatus::Invalid(r)),
        _ => None,
    }
}

/// A pose record's bytes, layout v3: the v1 fields, then the camera pose, then the visibility.
pub fn encode_pose(r: &PoseRecord) -> [u8; POSE_LEN] {
    let mut out = [0u8; POSE_LEN];
    let mut p = Put { b: &mut out, at: 0 };
    p.bytes(&r.seq.to_le_bytes());
    p.bytes(&r.t_ns.to_le_bytes());
    let (status, reason) = status_codes(r.status);
    p.bytes(&[status, reason, 0, 0]);
    p.f32s(r.joints_world.as_flattened());
    p.f32s(&r.confidence);
    match &r.camera {
        None => p.bytes(&[0u8; 32]),
        Some(c) => {
            p.bytes(&[1, 0, 0, 0]);
            p.f32s(&c.p_world_cam);
            p.f32s(&c.q_world_cam);
        }
    }
    p.f32s(&r.visibility);
    out
}

/// Decodes a pose record of layout `version` (1: 260 bytes, no camera; 2: 292 bytes, no
/// visibility; 3: 352 bytes). Records of layouts 1 and 2 were written before the visibility
/// and by models without a visibility head: they read visibility 1 for every joint of a valid
/// record and 0 in an invalid one, what layout 3 carries for such a model.
pub fn decode_pose(b: &[u8], version: u32) -> Result<PoseRecord, WireError> {
    let want = match version {
        ..=1 => POSE_V1_LEN,
        2 => POSE_V2_LEN,
        _ => POSE_LEN,
    };
    check_len(b, want, "pose-record", version.clamp(1, 3))?;
    let mut f = Fields { b, at: 0 };
    let seq = f.u64();
    let t_ns = f.i64();
    let status = f.u8();
    let reason = f.u8();
    let status = status_from_codes(status, reason).ok_or(WireError::Status {
        seq,
        status,
        reason,
    })?;
    f.reserved(2, "pose record")?;
    let joints_world = f.joints();
    let confidence: [f32; NUM_JOINTS] = f.f32s();
    let camera = if version >= 2 {
        match f.u8() {
            0 => {
                f.reserved(31, "pose record")?;
                None
            }
            1 => {
                f.reserved(3, "pose record")?;
                Some(CameraPose {
                    p_world_cam: f.f32s(),
                    q_world_cam: f.f32s(),
                })
            }
            flag => return Err(WireError::CameraFlag { seq, flag }),
        }
    } else {
        None
    };
    let visibility: [f32; NUM_JOINTS] = if version >= 3 {
        f.f32s()
    } else if matches!(status, TrackStatus::Invalid(_)) {
        [0.0; NUM_JOINTS]
    } else {
        [1.0; NUM_JOINTS]
    };
    let cam = camera.unwrap_or(CameraPose {
        p_world_cam: [0.0; 3],
        q_world_cam: [0.0, 0.0, 0.0, 1.0],
    });
    finite(
        "pose record",
        &[
            ("joints_world", joints_world.as_flattened()),
            ("confidence", &confidence),
            ("visibility", &visibility),
            ("p_world_cam", &cam.p_world_cam),
            ("q_world_cam", &cam.q_world_cam),
        ],
    )?;
    Ok(PoseRecord {
        seq,
        t_ns,
        status,
        joints_world,
        confidence,
        visibility,
        camera,
    })
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::{format, vec};

    fn record(camera: Option<CameraPose>) -> PoseRecord {
        PoseRecord {
            seq: 7,
            t_ns: 280_000_000,
            status: TrackStatus::Invalid(InvalidReason::SolverRejected),
            joints_world: core::array::from_fn(|j| [j as f32, -0.5, 1.25]),
            confidence: core::array::from_fn(|j| j as f32 / 15.0),
            visibility: core::array::from_fn(|j| 1.0 - j as f32 / 30.0),
            camera,
        }
    }

    #[test]
    fn pose_records_round_trip_with_and_without_camera() {
        for cam in [
            None,
            Some(CameraPose {
                p_world_cam: [0.1, -2.0, 1.6],
                q_world_cam: [0.0, 0.6, 0.0, 0.8],
            }),
        ] {
            let r = record(cam);
            let b = encode_pose(&r);
            assert_eq!(decode_pose(&b, 3), Ok(r));
            // v2 is the v3 layout without its visibility tail, v1 without the camera either;
            // both were written before the visibility: an invalid record reads 0, a valid one 1.
            let v2 = decode_pose(&b[..POSE_V2_LEN], 2).unwrap();
            assert_eq!(
                v2,
                PoseRecord {
                    visibility: [0.0; NUM_JOINTS],
                    ..r
                }
            );
            let v1 = decode_pose(&b[..POSE_V1_LEN], 1).unwrap();
            assert_eq!(
                v1,
                PoseRecord {
                    camera: None,
                    visibility: [0.0; NUM_JOINTS],
                    ..r
                }
            );
            let tracked = PoseRecord {
                status: TrackStatus::Tracked,
                ..r
            };
            let v2 = decode_pose(&encode_pose(&tracked)[..POSE_V2_LEN], 2).unwrap();
            assert_eq!(v2.visibility, [1.0; NUM_JOINTS]);
            // A layout's length is its own: a v3 record is not a v2 one.
            assert!(decode_pose(&b, 2).is_err());
            assert!(decode_pose(&b[..POSE_V2_LEN], 3).is_err());
        }
    }

    #[test]
    fn a_non_finite_visibility_is_refused_by_name() {
        let mut r = record(None);
        r.visibility[4] = f32::NAN;
        let e = decode_pose(&encode_pose(&r), 3).unwrap_err();
        assert!(format!("{e}").contains("visibility"), "{e}");
    }

    #[test]
    fn every_status_code_pair_round_trips_and_others_are_refused() {
        let mut all = vec![TrackStatus::Tracked, TrackStatus::Coasting];
        all.extend(InvalidReason::ALL.map(TrackStatus::Invalid));
        for s in all {
            let (a, b) = status_codes(s);
            assert_eq!(status_from_codes(a, b), Some(s));
        }
        for (a, b) in [(0, 1), (1, 6), (2, 0), (2, 8), (3, 0)] {
            assert_eq!(status_from_codes(a, b), None, "({a}, {b})");
        }
    }

    #[test]
    fn errors_name_the_field() {
        let mut b = encode_imu(&ImuSample {
            t_ns: 5,
            gyro_rad_s: [0.0; 3],
            accel_m_s2: [0.0, 0.0, 9.8],
        });
        b[12..16].copy_from_slice(&f32::NAN.to_le_bytes());
        let e = decode_imu(&b).unwrap_err();
        assert_eq!(
            format!("{e}"),
            "IMU sample: gyro_rad_s[1] is NaN (must be finite)"
        );
        assert_eq!(
            format!("{}", decode_vo(&[0u8; 43]).unwrap_err()),
            "VO message is 43 bytes, layout v1 has 44"
        );
        let mut r = encode_pose(&record(None));
        r[16] = 1;
        r[17] = 3;
        assert_eq!(
            format!("{}", decode_pose(&r, 3).unwrap_err()),
            "pose seq 7: reason code 3 on a record whose status 1 is not Invalid"
        );
        r[16] = 2;
        r[17] = 9;
        assert_eq!(
            format!("{}", decode_pose(&r, 3).unwrap_err()),
            "pose seq 7: invalid reason code 9 (known: 1..=7)"
        );
    }
}

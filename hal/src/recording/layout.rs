//! Message layouts: fixed little-endian binary, one layout per channel, version in the schema
//! name. `docs/recording.md` gives the same tables; the schema record of each channel carries
//! its table as text ([`Stream::schema_text`]) so a file explains itself in any MCAP tool.
use crate::{
    Frame, GroundTruth, ImuSample, InvalidReason, NUM_JOINTS, PixelFormat, PoseRecord, TrackStatus,
    VoPose, VoState,
};

/// Message encoding of every egopose channel: fixed little-endian layouts of `docs/recording.md`.
pub const MESSAGE_ENCODING: &str = "egopose-le";
/// Schema encoding: the schema data is a UTF-8 text description of the layout.
pub const SCHEMA_ENCODING: &str = "egopose-le-text";
/// Version of the message layouts this build writes and reads (also in every schema name).
pub const LAYOUT_VERSION: u32 = 1;

/// Bytes of the frame header in front of the pixels.
pub const FRAME_HEADER_LEN: usize = 32;
/// Bytes of an IMU message.
pub const IMU_LEN: usize = 32;
/// Bytes of a VO message.
pub const VO_LEN: usize = 44;
/// Bytes of a ground-truth message.
pub const GROUND_TRUTH_LEN: usize = 224;
/// Bytes of a pose-record message.
pub const POSE_LEN: usize = 260;

/// The five channels of a session, in channel-id order (ids 1..=5 in files this crate writes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stream {
    /// `/camera/image`: fisheye frames.
    Frame,
    /// `/imu`: IMU samples.
    Imu,
    /// `/vo`: visual-odometry poses.
    Vo,
    /// `/ground_truth`: simulator ground truth (joints and camera pose in the world).
    GroundTruth,
    /// `/pose`: the pipeline's output records.
    Pose,
}

impl Stream {
    /// All channels, in channel-id order.
    pub const ALL: [Stream; 5] = [
        Stream::Frame,
        Stream::Imu,
        Stream::Vo,
        Stream::GroundTruth,
        Stream::Pose,
    ];

    /// Index in [`Stream::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The MCAP topic.
    pub const fn topic(self) -> &'static str {
        match self {
            Stream::Frame => "/camera/image",
            Stream::Imu => "/imu",
            Stream::Vo => "/vo",
            Stream::GroundTruth => "/ground_truth",
            Stream::Pose => "/pose",
        }
    }

    /// The schema name; the suffix is [`LAYOUT_VERSION`].
    pub const fn schema_name(self) -> &'static str {
        match self {
            Stream::Frame => "egopose.Frame.v1",
            Stream::Imu => "egopose.ImuSample.v1",
            Stream::Vo => "egopose.VoPose.v1",
            Stream::GroundTruth => "egopose.GroundTruth.v1",
            Stream::Pose => "egopose.PoseRecord.v1",
        }
    }

    /// The schema name without its version suffix (to tell "newer version" from "unknown").
    pub(crate) const fn schema_family(self) -> &'static str {
        match self {
            Stream::Frame => "egopose.Frame.",
            Stream::Imu => "egopose.ImuSample.",
            Stream::Vo => "egopose.VoPose.",
            Stream::GroundTruth => "egopose.GroundTruth.",
            Stream::Pose => "egopose.PoseRecord.",
        }
    }

    /// The layout as text, stored as the schema's data.
    pub const fn schema_text(self) -> &'static str {
        match self {
            Stream::Frame => {
                "egopose.Frame v1, little-endian, 32-byte header then pixels\n\
                 0  u64 seq      sensor frame counter\n\
                 8  i64 t_ns     capture time (mid-exposure), ns, device monotonic clock\n\
                 16 u32 width    pixels\n\
                 20 u32 height   pixels\n\
                 24 u32 stride   bytes from one row to the next\n\
                 28 u8  format   0 = Grey8 (1 B/px), 1 = YUYV 4:2:2 (Y0 U Y1 V, 2 B/px)\n\
                 29 u8[3]        reserved, zero\n\
                 32 u8[n] pixels n = stride*(height-1) + width*bytes_per_pixel, row-major\n"
            }
            Stream::Imu => {
                "egopose.ImuSample v1, little-endian, 32 bytes, IMU frame\n\
                 0  i64    t_ns        measurement time, ns\n\
                 8  f32[3] gyro_rad_s  angular rate x y z, rad/s\n\
                 20 f32[3] accel_m_s2  specific force x y z (gravity included, +9.81 up at rest), m/s^2\n"
            }
            Stream::Vo => {
                "egopose.VoPose v1, little-endian, 44 bytes, camera pose in the VO map\n\
                 0  i64    t_ns       time of the image, ns\n\
                 8  f32[3] p_map_cam  position, map units (unknown scale)\n\
                 20 f32[4] q_map_cam  orientation quaternion x y z w\n\
                 36 u32    map_id     increments at every VO re-initialisation\n\
                 40 u8     state      0 = Tracking, 1 = Lost (pose repeats the last valid one)\n\
                 41 u8[3]             reserved, zero\n"
            }
            Stream::GroundTruth => {
                "egopose.GroundTruth v1, little-endian, 224 bytes, world frame (z up, metres)\n\
                 0   u64        seq           frame this truth belongs to\n\
                 8   i64        t_ns          time, ns\n\
                 16  f32[15][3] joints_world  Mo2Cap2 joint order, x y z per joint\n\
                 196 f32[3]     p_world_cam   camera position, m\n\
                 208 f32[4]     q_world_cam   camera orientation quaternion x y z w\n"
            }
            Stream::Pose => {
                "egopose.PoseRecord v1, little-endian, 260 bytes, world frame (z up, metres)\n\
                 0   u64        seq           frame this record answers\n\
                 8   i64        t_ns          time of that frame, ns\n\
                 16  u8         status        0 = Tracked, 1 = Coasting, 2 = Invalid\n\
                 17  u8         reason        0 when status != Invalid; else 1 sequence_gap, \
                 2 bad_frame, 3 model_failure, 4 no_camera_pose, 5 warming_up, 6 solver_rejected\n\
                 18  u8[2]                    reserved, zero\n\
                 20  f32[15][3] joints_world  Mo2Cap2 joint order, x y z per joint\n\
                 200 f32[15]    confidence    per joint, [0, 1]\n"
            }
        }
    }

    /// The stream a topic names, if it is one of ours.
    pub fn from_topic(topic: &str) -> Option<Stream> {
        Stream::ALL.into_iter().find(|s| s.topic() == topic)
    }
}

/// The number of pixel bytes a frame's geometry needs (the last row without stride padding).
pub(crate) fn frame_pixel_len(width: u32, height: u32, stride: u32, format: PixelFormat) -> usize {
    stride as usize * (height as usize - 1) + width as usize * format.bytes_per_pixel()
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

pub(crate) fn encode_frame_header(f: &Frame<'_>, out: &mut Vec<u8>) {
    out.extend_from_slice(&f.seq.to_le_bytes());
    out.extend_from_slice(&f.t_ns.to_le_bytes());
    out.extend_from_slice(&f.width.to_le_bytes());
    out.extend_from_slice(&f.height.to_le_bytes());
    out.extend_from_slice(&f.stride.to_le_bytes());
    out.extend_from_slice(&[f.format.code(), 0, 0, 0]);
}

pub(crate) fn encode_imu(s: &ImuSample, out: &mut Vec<u8>) {
    out.extend_from_slice(&s.t_ns.to_le_bytes());
    put_f32s(out, &s.gyro_rad_s);
    put_f32s(out, &s.accel_m_s2);
}

pub(crate) fn encode_vo(v: &VoPose, out: &mut Vec<u8>) {
    out.extend_from_slice(&v.t_ns.to_le_bytes());
    put_f32s(out, &v.p_map_cam);
    put_f32s(out, &v.q_map_cam);
    out.extend_from_slice(&v.map_id.to_le_bytes());
    let state = match v.state {
        VoState::Tracking => 0,
        VoState::Lost => 1,
    };
    out.extend_from_slice(&[state, 0, 0, 0]);
}

pub(crate) fn encode_ground_truth(g: &GroundTruth, out: &mut Vec<u8>) {
    out.extend_from_slice(&g.seq.to_le_bytes());
    out.extend_from_slice(&g.t_ns.to_le_bytes());
    put_f32s(out, g.joints_world.as_flattened());
    put_f32s(out, &g.p_world_cam);
    put_f32s(out, &g.q_world_cam);
}

/// Wire codes of [`TrackStatus`]: (status, reason).
pub(crate) const fn status_codes(s: TrackStatus) -> (u8, u8) {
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
            },
        ),
    }
}

fn status_from_codes(status: u8, reason: u8) -> Result<TrackStatus, String> {
    let reason_or_err = |r: u8| match r {
        1 => Ok(InvalidReason::SequenceGap),
        2 => Ok(InvalidReason::BadFrame),
        3 => Ok(InvalidReason::ModelFailure),
        4 => Ok(InvalidReason::NoCameraPose),
        5 => Ok(InvalidReason::WarmingUp),
        6 => Ok(InvalidReason::SolverRejected),
        other => Err(format!("invalid reason code {other} (known: 1..=6)")),
    };
    match (status, reason) {
        (0, 0) => Ok(TrackStatus::Tracked),
        (1, 0) => Ok(TrackStatus::Coasting),
        (2, r) => reason_or_err(r).map(TrackStatus::Invalid),
        (0 | 1, r) => Err(format!(
            "reason code {r} on a record whose status {status} is not Invalid"
        )),
        (s, _) => Err(format!(
            "status code {s} (known: 0 Tracked, 1 Coasting, 2 Invalid)"
        )),
    }
}

pub(crate) fn encode_pose(p: &PoseRecord, out: &mut Vec<u8>) {
    out.extend_from_slice(&p.seq.to_le_bytes());
    out.extend_from_slice(&p.t_ns.to_le_bytes());
    let (status, reason) = status_codes(p.status);
    out.extend_from_slice(&[status, reason, 0, 0]);
    put_f32s(out, p.joints_world.as_flattened());
    put_f32s(out, &p.confidence);
}

/// Little-endian field reader over one message; lengths are checked by the caller.
struct Fields<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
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
    fn reserved(&mut self, n: usize, what: &str) -> Result<(), String> {
        if self.b[self.at..self.at + n].iter().any(|&x| x != 0) {
            return Err(format!(
                "{what}: reserved bytes at {}..{} are not zero",
                self.at,
                self.at + n
            ));
        }
        self.at += n;
        Ok(())
    }
}

fn check_len(b: &[u8], want: usize, what: &str) -> Result<(), String> {
    if b.len() != want {
        return Err(format!(
            "{what} message is {} bytes, layout v1 has {want}",
            b.len()
        ));
    }
    Ok(())
}

/// The first non-finite value among `fields`, as an error naming it.
pub(crate) fn check_finite(what: &str, fields: &[(&str, &[f32])]) -> Result<(), String> {
    for (name, vals) in fields {
        if let Some(i) = vals.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "{what}: {name}[{i}] is {} (must be finite)",
                vals[i]
            ));
        }
    }
    Ok(())
}

/// A frame header as decoded, plus the byte range of its pixels inside the message.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FrameHeader {
    pub seq: u64,
    pub t_ns: i64,
    pub width: u32,
    pub height: u32,
    pub stride: u32,
    pub format: PixelFormat,
    pub pixel_len: usize,
}

pub(crate) fn decode_frame_header(b: &[u8]) -> Result<FrameHeader, String> {
    if b.len() < FRAME_HEADER_LEN {
        return Err(format!(
            "frame message is {} bytes, shorter than its {FRAME_HEADER_LEN}-byte header",
            b.len()
        ));
    }
    let mut f = Fields { b, at: 0 };
    let seq = f.u64();
    let t_ns = f.i64();
    let width = f.u32();
    let height = f.u32();
    let stride = f.u32();
    let code = f.u8();
    let format = PixelFormat::from_code(code)
        .ok_or_else(|| format!("frame seq {seq}: unknown pixel format code {code}"))?;
    f.reserved(3, "frame header")?;
    let pixels = &b[FRAME_HEADER_LEN..];
    // The geometry check of the hal (zero size, odd YUYV width, stride, length).
    Frame::new_checked(seq, t_ns, width, height, stride, format, pixels)
        .map_err(|e| format!("frame seq {seq}: {e}"))?;
    let pixel_len = frame_pixel_len(width, height, stride, format);
    if pixels.len() != pixel_len {
        return Err(format!(
            "frame seq {seq}: {} pixel bytes, geometry {width}x{height} stride {stride} needs {pixel_len}",
            pixels.len()
        ));
    }
    Ok(FrameHeader {
        seq,
        t_ns,
        width,
        height,
        stride,
        format,
        pixel_len,
    })
}

pub(crate) fn decode_imu(b: &[u8]) -> Result<ImuSample, String> {
    check_len(b, IMU_LEN, "IMU")?;
    let mut f = Fields { b, at: 0 };
    let s = ImuSample {
        t_ns: f.i64(),
        gyro_rad_s: f.f32s(),
        accel_m_s2: f.f32s(),
    };
    check_finite(
        "IMU sample",
        &[("gyro_rad_s", &s.gyro_rad_s), ("accel_m_s2", &s.accel_m_s2)],
    )?;
    Ok(s)
}

pub(crate) fn decode_vo(b: &[u8]) -> Result<VoPose, String> {
    check_len(b, VO_LEN, "VO")?;
    let mut f = Fields { b, at: 0 };
    let t_ns = f.i64();
    let p_map_cam = f.f32s();
    let q_map_cam = f.f32s();
    let map_id = f.u32();
    let state = match f.u8() {
        0 => VoState::Tracking,
        1 => VoState::Lost,
        other => return Err(format!("VO state code {other} (known: 0 Tracking, 1 Lost)")),
    };
    f.reserved(3, "VO pose")?;
    check_finite(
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

pub(crate) fn decode_ground_truth(b: &[u8]) -> Result<GroundTruth, String> {
    check_len(b, GROUND_TRUTH_LEN, "ground-truth")?;
    let mut f = Fields { b, at: 0 };
    let g = GroundTruth {
        seq: f.u64(),
        t_ns: f.i64(),
        joints_world: f.joints(),
        p_world_cam: f.f32s(),
        q_world_cam: f.f32s(),
    };
    check_finite(
        "ground truth",
        &[
            ("joints_world", g.joints_world.as_flattened()),
            ("p_world_cam", &g.p_world_cam),
            ("q_world_cam", &g.q_world_cam),
        ],
    )?;
    Ok(g)
}

pub(crate) fn decode_pose(b: &[u8]) -> Result<PoseRecord, String> {
    check_len(b, POSE_LEN, "pose-record")?;
    let mut f = Fields { b, at: 0 };
    let seq = f.u64();
    let t_ns = f.i64();
    let status = f.u8();
    let reason = f.u8();
    let status = status_from_codes(status, reason).map_err(|e| format!("pose seq {seq}: {e}"))?;
    f.reserved(2, "pose record")?;
    let p = PoseRecord {
        seq,
        t_ns,
        status,
        joints_world: f.joints(),
        confidence: f.f32s(),
    };
    check_finite(
        "pose record",
        &[
            ("joints_world", p.joints_world.as_flattened()),
            ("confidence", &p.confidence),
        ],
    )?;
    Ok(p)
}

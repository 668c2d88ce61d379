//! [`RecordingWriter`]: samples in, an MCAP file out.
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use mcap::records::{MessageHeader, Metadata};

use super::layout::{self, Stream};
use super::{METADATA_NAME, PROFILE, RecordingError};
use crate::wire::{self, GroundTruth, first_non_finite};
use crate::{ErrorKind, Frame, ImuSample, PoseRecord, PoseSink, VoPose};

/// Session facts stored in the file's `egopose.session` metadata record.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SessionInfo {
    /// Name of the camera calibration the session was captured or simulated with (e.g. the file
    /// name); empty if unknown.
    pub calibration: String,
    /// Free key/values (device id, simulator seed, wearer height, ...). Keys must not be one of
    /// the reserved keys of [`SessionInfo::RESERVED_KEYS`].
    pub extra: BTreeMap<String, String>,
}

impl SessionInfo {
    /// Keys the writer sets itself.
    pub const RESERVED_KEYS: [&'static str; 3] = ["format_version", "writer", "calibration"];

    /// The metadata map as written: the reserved keys plus `extra`.
    pub(crate) fn to_map(&self) -> Result<BTreeMap<String, String>, RecordingError> {
        let mut map = BTreeMap::new();
        for (k, v) in &self.extra {
            if Self::RESERVED_KEYS.contains(&k.as_str()) {
                return Err(RecordingError::new(
                    ErrorKind::Other,
                    format!("session metadata key {k:?} is reserved for the writer"),
                ));
            }
            map.insert(k.clone(), v.clone());
        }
        map.insert("format_version".into(), layout::LAYOUT_VERSION.to_string());
        map.insert("writer".into(), super::WRITER_ID.into());
        map.insert("calibration".into(), self.calibration.clone());
        Ok(map)
    }
}

/// Writer options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriterOptions {
    /// Target chunk size in bytes: a chunk is closed (and its CRC written) once it holds more than
    /// this. Smaller chunks lose less to a crash (the open chunk is what a killed writer loses)
    /// and localise corruption; larger ones cost less index overhead. Default
    /// [`WriterOptions::DEFAULT_CHUNK_SIZE`].
    pub chunk_size: u64,
}

impl WriterOptions {
    /// 1 MiB: about 0.6 s of a 256x256 grey 25 fps session with IMU and VO.
    pub const DEFAULT_CHUNK_SIZE: u64 = 1 << 20;
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            chunk_size: Self::DEFAULT_CHUNK_SIZE,
        }
    }
}

/// Writes one session to an MCAP file.
///
/// Every `write_*` call validates its sample first and writes nothing if it is refused, so a
/// refused sample (negative time, non-finite value, time running backwards on its channel, bad
/// frame geometry) leaves the writer usable. Call [`RecordingWriter::finish`] at the end: it
/// writes the summary, footer and end magic. A writer dropped without `finish` still tries to
/// finish (the `mcap` writer does so on drop) but cannot report a failure.
///
/// The output depends only on the calls made: no wall-clock time, host name or random id is
/// written, so the same session gives a byte-identical file.
pub struct RecordingWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    channel_ids: [u16; 5],
    /// Last `t_ns` written per channel (order check).
    last_t_ns: [Option<i64>; 5],
    /// MCAP `sequence` for the channels without a sequence number of their own (IMU, VO).
    counters: [u32; 5],
    scratch: Vec<u8>,
}

impl RecordingWriter<BufWriter<File>> {
    /// Creates (or truncates) the file at `path` and starts a recording in it.
    pub fn create(path: impl AsRef<Path>, info: &SessionInfo) -> Result<Self, RecordingError> {
        let path = path.as_ref();
        let file = File::create(path)
            .map_err(|e| RecordingError::io(format!("cannot create {}", path.display()), &e))?;
        Self::new(BufWriter::new(file), info).map_err(|e| e.context(path.display()))
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Starts a recording in `w` with default options.
    pub fn new(w: W, info: &SessionInfo) -> Result<Self, RecordingError> {
        Self::with_options(w, info, WriterOptions::default())
    }

    /// Starts a recording in `w`: writes the MCAP header, the session metadata, and the five
    /// schemas and channels.
    pub fn with_options(
        w: W,
        info: &SessionInfo,
        options: WriterOptions,
    ) -> Result<Self, RecordingError> {
        let meta = info.to_map()?;
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .profile(PROFILE)
            .library(super::WRITER_ID)
            .chunk_size(Some(options.chunk_size.max(1)))
            .calculate_chunk_crcs(true)
            .calculate_data_section_crc(true)
            .calculate_summary_section_crc(true);
        let mcap_err = |e| RecordingError::mcap("starting the MCAP file", e);
        let mut mcap = opts.create(w).map_err(mcap_err)?;
        // Metadata first, outside any chunk, so even a file cut short names its session.
        mcap.write_metadata(&Metadata {
            name: METADATA_NAME.into(),
            metadata: meta,
        })
        .map_err(mcap_err)?;
        let mut channel_ids = [0u16; 5];
        for s in Stream::ALL {
            let schema = mcap
                .add_schema(
                    s.schema_name(),
                    layout::SCHEMA_ENCODING,
                    s.schema_text().as_bytes(),
                )
                .map_err(mcap_err)?;
            channel_ids[s.index()] = mcap
                .add_channel(
                    schema,
                    s.topic(),
                    layout::MESSAGE_ENCODING,
                    &BTreeMap::new(),
                )
                .map_err(mcap_err)?;
        }
        Ok(RecordingWriter {
            mcap,
            channel_ids,
            last_t_ns: [None; 5],
            counters: [0; 5],
            scratch: Vec::new(),
        })
    }

    /// Checks time (non-negative, not before the channel's last message) before anything is
    /// written; returns the MCAP log time.
    fn check_time(&self, s: Stream, t_ns: i64) -> Result<u64, RecordingError> {
        if t_ns < 0 {
            return Err(RecordingError::new(
                ErrorKind::Other,
                format!(
                    "{}: t_ns {t_ns} is negative; MCAP log times are unsigned",
                    s.topic()
                ),
            ));
        }
        if let Some(last) = self.last_t_ns[s.index()]
            && t_ns < last
        {
            return Err(RecordingError::new(
                ErrorKind::Other,
                format!(
                    "{}: t_ns {t_ns} is before the channel's previous message ({last}); \
                     each channel must be written in time order",
                    s.topic()
                ),
            ));
        }
        Ok(t_ns as u64)
    }

    fn emit(&mut self, s: Stream, t_ns: i64, sequence: Option<u64>) -> Result<(), RecordingError> {
        self.emit_at(s, t_ns, t_ns, sequence)
    }

    /// Writes the scratch payload with `log_time` = `received_ns` (arrival, the channel's order)
    /// and `publish_time` = `t_ns` (measurement).
    fn emit_at(
        &mut self,
        s: Stream,
        received_ns: i64,
        t_ns: i64,
        sequence: Option<u64>,
    ) -> Result<(), RecordingError> {
        let log_time = received_ns as u64;
        let i = s.index();
        let sequence = match sequence {
            // MCAP's sequence is 32 bits; the full number is in the payload.
            Some(seq) => seq as u32,
            None => self.counters[i],
        };
        let header = MessageHeader {
            channel_id: self.channel_ids[i],
            sequence,
            log_time,
            publish_time: t_ns as u64,
        };
        self.mcap
            .write_to_known_channel(&header, &self.scratch)
            .map_err(|e| RecordingError::mcap(format!("writing a {} message", s.topic()), e))?;
        self.counters[i] = self.counters[i].wrapping_add(1);
        self.last_t_ns[i] = Some(received_ns);
        Ok(())
    }

    fn refuse(msg: String) -> RecordingError {
        RecordingError::new(ErrorKind::Other, msg)
    }

    /// Refuses the first non-finite value among `fields` (module doc), naming `what` and it.
    fn finite(
        what: impl FnOnce() -> String,
        fields: &[(&'static str, &[f32])],
    ) -> Result<(), RecordingError> {
        match first_non_finite(fields) {
            Some(bad) => Err(Self::refuse(format!("{}: {bad}", what()))),
            None => Ok(()),
        }
    }

    /// Writes one frame (`/camera/image`). Stores the bytes the geometry needs
    /// (`stride * (height - 1) + width * bytes_per_pixel`), stride padding included; bytes of
    /// `frame.data` beyond that are not stored.
    pub fn write_frame(&mut self, frame: &Frame<'_>) -> Result<(), RecordingError> {
        self.write_frame_received(frame, frame.t_ns)
    }

    /// Writes one frame that reached the device at `received_ns` (its MCAP log time; the live
    /// loop's tee records when the pipeline took it). A corrupt frame is written as its header
    /// alone, flagged.
    pub fn write_frame_received(
        &mut self,
        frame: &Frame<'_>,
        received_ns: i64,
    ) -> Result<(), RecordingError> {
        let s = Stream::Frame;
        self.check_received(s, frame.t_ns, received_ns)?;
        // A `Frame` is consistent by construction (`Frame::new_checked`).
        let n = if frame.is_corrupt() {
            0
        } else {
            wire::frame_pixel_len(frame.width, frame.height, frame.stride, frame.format)
        };
        self.scratch.clear();
        self.scratch.reserve(wire::FRAME_HEADER_LEN + n);
        self.scratch
            .extend_from_slice(&wire::encode_frame_header(frame));
        self.scratch.extend_from_slice(&frame.data[..n]);
        self.emit_at(s, received_ns, frame.t_ns, Some(frame.seq))
    }

    /// `received_ns` is a valid arrival for a message of time `t_ns` on `s`.
    fn check_received(
        &mut self,
        s: Stream,
        t_ns: i64,
        received_ns: i64,
    ) -> Result<(), RecordingError> {
        if t_ns < 0 {
            return Err(Self::refuse(format!(
                "{}: t_ns {t_ns} is negative; MCAP times are unsigned",
                s.topic()
            )));
        }
        if received_ns < t_ns {
            return Err(Self::refuse(format!(
                "{}: message of time {t_ns} received at {received_ns}, before it was taken",
                s.topic()
            )));
        }
        self.check_time(s, received_ns).map(|_| ())
    }

    /// Writes one IMU sample (`/imu`). Non-finite values are refused (see the module doc).
    pub fn write_imu(&mut self, imu: &ImuSample) -> Result<(), RecordingError> {
        self.write_imu_received(imu, imu.t_ns)
    }

    /// Writes one IMU sample that reached the device at `received_ns` (its MCAP log time).
    pub fn write_imu_received(
        &mut self,
        imu: &ImuSample,
        received_ns: i64,
    ) -> Result<(), RecordingError> {
        let s = Stream::Imu;
        self.check_received(s, imu.t_ns, received_ns)?;
        Self::finite(
            || format!("{} t_ns {}", s.topic(), imu.t_ns),
            &[
                ("gyro_rad_s", &imu.gyro_rad_s),
                ("accel_m_s2", &imu.accel_m_s2),
            ],
        )?;
        self.scratch.clear();
        self.scratch.extend_from_slice(&wire::encode_imu(imu));
        self.emit_at(s, received_ns, imu.t_ns, None)
    }

    /// Writes one visual-odometry pose (`/vo`) that reached the device at its image time (no
    /// latency). Non-finite values are refused, also for a Lost pose (it repeats the last valid
    /// one, which is finite).
    pub fn write_vo(&mut self, vo: &VoPose) -> Result<(), RecordingError> {
        self.write_vo_received(vo, vo.t_ns)
    }

    /// Writes one visual-odometry pose that reached the device at `received_ns`, after its image
    /// time `vo.t_ns` (the VO's latency). The MCAP `log_time` is the arrival and `publish_time`
    /// the image time, so a replay hands the pose over when the device would have had it. The
    /// channel must be written in arrival order.
    pub fn write_vo_received(
        &mut self,
        vo: &VoPose,
        received_ns: i64,
    ) -> Result<(), RecordingError> {
        let s = Stream::Vo;
        self.check_received(s, vo.t_ns, received_ns)?;
        Self::finite(
            || format!("{} t_ns {}", s.topic(), vo.t_ns),
            &[("p_map_cam", &vo.p_map_cam), ("q_map_cam", &vo.q_map_cam)],
        )?;
        self.scratch.clear();
        self.scratch.extend_from_slice(&wire::encode_vo(vo));
        self.emit_at(s, received_ns, vo.t_ns, None)
    }

    /// Writes one ground-truth sample (`/ground_truth`).
    pub fn write_ground_truth(&mut self, gt: &GroundTruth) -> Result<(), RecordingError> {
        let s = Stream::GroundTruth;
        self.check_time(s, gt.t_ns)?;
        Self::finite(
            || format!("{} seq {}", s.topic(), gt.seq),
            &[
                ("joints_world", gt.joints_world.as_flattened()),
                ("p_world_cam", &gt.p_world_cam),
                ("q_world_cam", &gt.q_world_cam),
            ],
        )?;
        self.scratch.clear();
        self.scratch
            .extend_from_slice(&wire::encode_ground_truth(gt));
        self.emit(s, gt.t_ns, Some(gt.seq))
    }

    /// Writes one output record of the pipeline (`/pose`).
    pub fn write_pose(&mut self, pose: &PoseRecord) -> Result<(), RecordingError> {
        let s = Stream::Pose;
        self.check_time(s, pose.t_ns)?;
        let cam = pose.camera.unwrap_or(crate::CameraPose {
            p_world_cam: [0.0; 3],
            q_world_cam: [0.0, 0.0, 0.0, 1.0],
        });
        Self::finite(
            || format!("{} seq {}", s.topic(), pose.seq),
            &[
                ("joints_world", pose.joints_world.as_flattened()),
                ("confidence", &pose.confidence),
                ("p_world_cam", &cam.p_world_cam),
                ("q_world_cam", &cam.q_world_cam),
            ],
        )?;
        self.scratch.clear();
        self.scratch.extend_from_slice(&wire::encode_pose(pose));
        self.emit(s, pose.t_ns, Some(pose.seq))
    }

    /// Closes the open chunk and flushes the output, so everything written so far survives a
    /// crash (a reader of the cut file sees it, then a truncation error).
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.mcap
            .flush()
            .map_err(|e| RecordingError::mcap("flushing the recording", e))
    }

    /// Finishes the file (last chunk, data-end CRC, summary, footer, end magic) and hands the
    /// output back, flushed.
    pub fn finish(mut self) -> Result<W, RecordingError> {
        self.mcap
            .finish()
            .map_err(|e| RecordingError::mcap("finishing the recording", e))?;
        let mut w = self.mcap.into_inner();
        w.flush()
            .map_err(|e| RecordingError::io("flushing the recording", &e))?;
        Ok(w)
    }
}

impl<W: Write + Seek> PoseSink for RecordingWriter<W> {
    type Error = RecordingError;

    fn send(&mut self, pose: &PoseRecord) -> Result<(), Self::Error> {
        self.write_pose(pose)
    }
}

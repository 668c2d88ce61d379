//! The channels of a recording and their schemas: topic, schema name (with the layout's
//! version) and the layout as text. The byte layouts themselves are the no_std codecs of
//! [`crate::wire`]; `docs/recording.md` gives the same tables, and the schema record of each
//! channel carries its table as text ([`Stream::schema_text`]) so a file explains itself in any
//! MCAP tool.
pub use crate::wire::{
    FRAME_HEADER_LEN, GROUND_TRUTH_LEN, IMU_LEN, POSE_LEN, POSE_V1_LEN, POSE_V2_LEN, VO_LEN,
};

/// Message encoding of every egopose channel: fixed little-endian layouts of `docs/recording.md`.
pub const MESSAGE_ENCODING: &str = "egopose-le";
/// Schema encoding: the schema data is a UTF-8 text description of the layout.
pub const SCHEMA_ENCODING: &str = "egopose-le-text";
/// Version of the session format this build writes (the `format_version` metadata key). Each
/// channel's layout has its own version, in its schema name ([`Stream::schema_name`]).
pub const LAYOUT_VERSION: u32 = 1;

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

    /// The schema name this build writes; the suffix is the channel's layout version.
    pub const fn schema_name(self) -> &'static str {
        match self {
            Stream::Frame => "egopose.Frame.v2",
            Stream::Imu => "egopose.ImuSample.v1",
            Stream::Vo => "egopose.VoPose.v1",
            Stream::GroundTruth => "egopose.GroundTruth.v1",
            Stream::Pose => "egopose.PoseRecord.v3",
        }
    }

    /// The layout version a schema name of this channel stands for, if this build reads it
    /// (`/pose` files of layouts v1, before the camera pose, and v2, before the visibility, are
    /// still read; so are `/camera/image` files of layout v1).
    pub fn read_version(self, schema_name: &str) -> Option<u32> {
        let (current, older): (u32, &[(&str, u32)]) = match self {
            Stream::Pose => (
                3,
                &[("egopose.PoseRecord.v1", 1), ("egopose.PoseRecord.v2", 2)],
            ),
            Stream::Frame => (2, &[("egopose.Frame.v1", 1)]),
            _ => (1, &[]),
        };
        if schema_name == self.schema_name() {
            return Some(current);
        }
        older
            .iter()
            .find(|(name, _)| *name == schema_name)
            .map(|(_, v)| *v)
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
                "egopose.Frame v2, little-endian, 32-byte header then pixels\n\
                 0  u64 seq      sensor frame counter\n\
                 8  i64 t_ns     capture time (mid-exposure), ns, device monotonic clock\n\
                 16 u32 width    pixels\n\
                 20 u32 height   pixels\n\
                 24 u32 stride   bytes from one row to the next\n\
                 28 u8  format   0 = Grey8 (1 B/px), 1 = YUYV 4:2:2 (Y0 U Y1 V, 2 B/px)\n\
                 29 u8  flags    bit 0: corrupt (captured, unusable; no pixels follow)\n\
                 30 u8[2]        reserved, zero\n\
                 32 u8[n] pixels n = stride*(height-1) + width*bytes_per_pixel, row-major\n\
                 (v1: byte 29 reserved too)\n"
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
                "egopose.PoseRecord v3, little-endian, 352 bytes, world frame (z up, metres)\n\
                 0   u64        seq           frame this record answers\n\
                 8   i64        t_ns          time of that frame, ns\n\
                 16  u8         status        0 = Tracked, 1 = Coasting, 2 = Invalid\n\
                 17  u8         reason        0 when status != Invalid; else 1 sequence_gap, \
                 2 bad_frame, 3 model_failure, 4 no_camera_pose, 5 warming_up, 6 solver_rejected, \
                 7 no_image\n\
                 18  u8[2]                    reserved, zero\n\
                 20  f32[15][3] joints_world  Mo2Cap2 joint order, x y z per joint\n\
                 200 f32[15]    confidence    per joint, [0, 1]\n\
                 260 u8         camera        0 = none (bytes 261..292 zero), 1 = present\n\
                 261 u8[3]                    reserved, zero\n\
                 264 f32[3]     p_world_cam   camera position the joints were lifted with, m\n\
                 276 f32[4]     q_world_cam   camera orientation quaternion x y z w\n\
                 292 f32[15]    visibility    per joint, P(visible) in [0, 1]: the model's \
                 visibility head; 1 without one; 0 in invalid records\n\
                 (v2: the first 292 bytes, no visibility; v1: the first 260, no camera)\n"
            }
        }
    }

    /// The stream a topic names, if it is one of ours.
    pub fn from_topic(topic: &str) -> Option<Stream> {
        Stream::ALL.into_iter().find(|s| s.topic() == topic)
    }
}

//! # Session recordings in MCAP
//!
//! One file format for a session: fisheye frames, IMU samples, VO poses, optional simulator
//! ground truth and the pipeline's own output, in an [MCAP](https://mcap.dev) file so it opens in
//! standard robotics tools (the `mcap` CLI, Foxglove). [`RecordingWriter`] writes one (and is a
//! [`crate::PoseSink`], so the pipeline can record its output); [`Recording`] reads one back and
//! replays it through [`crate::FrameSource`], [`crate::ImuSource`] and [`crate::OdometrySource`]
//! as if it were the device. `docs/recording.md` has the byte layouts and how to inspect a file.
//!
//! ## Channels
//! | topic | schema | payload | MCAP `sequence` |
//! |---|---|---|---|
//! | `/camera/image` | `egopose.Frame.v2` (v1 read too) | 32-byte header + pixels | frame `seq` (low 32 bits) |
//! | `/imu` | `egopose.ImuSample.v1` | 32 bytes | per-channel counter |
//! | `/vo` | `egopose.VoPose.v1` | 44 bytes | per-channel counter |
//! | `/ground_truth` | `egopose.GroundTruth.v1` | 224 bytes | frame `seq` (low 32 bits) |
//! | `/pose` | `egopose.PoseRecord.v3` (v1, v2 read too) | 352 bytes (v2: 292, v1: 260) | frame `seq` (low 32 bits) |
//!
//! Payloads are the fixed little-endian layouts of [`crate::wire`] (schemas in [`layout`]); `publish_time` is the sample's `t_ns`
//! and `log_time` the time the device received it: on the sensor channels (`/camera/image`,
//! `/imu`, `/vo`) it may be later (`write_*_received`; a replay hands each input over at its
//! arrival), on `/ground_truth` and `/pose` it is the same. The writer refuses negative times, since MCAP times are unsigned. The
//! version is in the schema name: a new layout gets a new name, and a reader of this build
//! reports a file with a newer one as [`crate::ErrorKind::Unsupported`].
//!
//! ## Design decisions
//! - **Chunked, uncompressed, every CRC on.** Messages go in chunks of about
//!   [`WriterOptions::chunk_size`] (1 MiB by default); each chunk carries a CRC of its records,
//!   the DataEnd record a CRC of the whole data section and the footer a CRC of the summary. No
//!   compression: raw frames barely compress losslessly and zstd/lz4 would pull C builds into
//!   the firmware's host tools. Smaller chunks lose less when a writer dies (the open chunk is
//!   lost) at ~50 bytes of index per chunk.
//! - **Summary and indexes kept** (the `mcap` defaults): `mcap info` and Foxglove use them to
//!   open a file fast. The reader here never trusts them; it only cross-checks the summary's
//!   statistics against what it read.
//! - **Linear, checked read.** [`Recording`] walks the records from the start magic: framing,
//!   chunk sizes and CRC, message time inside the chunk's time range, channel and schema, and
//!   payload layout. It stops at the first damage and keeps everything before it, so the
//!   messages of a damaged file are always a prefix of what was written, with no holes. A file
//!   that ends early (no DataEnd, a record running past the end of a file that lacks the end
//!   magic) is [`crate::ErrorKind::Disconnected`]; bytes that do not decode or fail a CRC are
//!   [`crate::ErrorKind::Corrupt`]. Every error names the record and its byte offset.
//! - **Whole file in memory**, frames lent from it without a copy. A minute of 256x256 grey at
//!   25 fps is ~100 MB; sessions are minutes long, so this is the simple, fast choice. The
//!   writer copies each frame once (header and pixels must be contiguous in the message).
//! - **Non-finite values are refused** by the writer with an error naming the field, and by
//!   the reader as corruption. The simulator must never write NaN, and a real driver should turn
//!   a NaN sample into a dropped sample (a refused sample leaves the writer usable), so a file
//!   never holds values the pipeline would have to guard against.
//! - **Arrival order per channel** is enforced by both sides (non-decreasing `log_time`); channels may
//!   interleave freely (a VO pose may be written after IMU samples that are newer).
//! - **Deterministic output**: no wall-clock time or host name is written, so the same calls give
//!   a byte-identical file ("same seed, same recording").
mod error;
pub mod layout;
mod reader;
mod writer;

pub use crate::wire::GroundTruth;
pub use error::RecordingError;
pub use layout::Stream;
pub use reader::{ChannelStats, FrameCursor, Recording, Replay, ReplayClock, SampleCursor, Timed};
pub use writer::{RecordingWriter, SessionInfo, WriterOptions};

/// The MCAP header profile of egopose recordings.
pub const PROFILE: &str = "egopose";

/// Name of the session metadata record (keys: `format_version`, `writer`, `calibration`, then
/// [`SessionInfo::extra`]).
pub const METADATA_NAME: &str = "egopose.session";

/// The writer's name and version, in the MCAP header's `library` and the session metadata.
pub const WRITER_ID: &str = concat!("egopose-hal ", env!("CARGO_PKG_VERSION"), " (mcap-rs 0.26)");

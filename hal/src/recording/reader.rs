//! [`Recording`]: a whole MCAP session file in memory, checked record by record, replayed through
//! the hal source traits.
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

use mcap::records::{Record, op};

use super::layout::{self, Stream};
use super::{METADATA_NAME, RecordingError};
use crate::wire::{self, GroundTruth};
use crate::{
    Clock, ErrorKind, Frame, FrameSource, ImuSample, ImuSource, OdometrySource, Polled, PoseRecord,
    VoPose,
};
use std::cell::Cell;
use std::rc::Rc;

/// Opcode (1 byte) + record length (u64): the framing in front of every MCAP record.
const RECORD_PREFIX: usize = 9;
/// Message header inside a message record: channel id u16, sequence u32, log and publish time.
const MESSAGE_HEADER_LEN: usize = 2 + 4 + 8 + 8;

/// A frame as indexed: its time and where its message (header and pixels) sits in the file
/// buffer. The message was decoded and checked when the file was read; lending decodes its
/// header again (a few field reads) instead of keeping a copy of it.
#[derive(Clone, Debug)]
struct FrameEntry {
    t_ns: i64,
    /// When it reached the device (its MCAP log time; >= its capture time).
    received_ns: i64,
    message: Range<usize>,
    /// The channel's layout version.
    version: u32,
}

/// Per-channel statistics of a recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelStats {
    /// The channel.
    pub stream: Stream,
    /// Messages read (before any damage).
    pub count: usize,
    /// Time of the first message, ns.
    pub first_t_ns: Option<i64>,
    /// Time of the last message, ns.
    pub last_t_ns: Option<i64>,
    /// Payload bytes of the channel's messages (frame pixels and headers included).
    pub payload_bytes: u64,
}

/// One session file, read whole into memory and checked.
///
/// [`Recording::open`] reads the file and walks it once, record by record from the start (it
/// does not trust the summary section: a truncated file has none). Every message before the
/// first damage is kept; the damage itself (truncation, a failed chunk CRC, a record that does
/// not decode) is kept as [`Recording::damage`] and handed out by the sources once they have
/// delivered everything before it. Only a file that is not MCAP at all (or cannot be read) fails
/// to open.
///
/// Memory: the file's bytes (frames are lent straight out of them, never copied) plus the decoded
/// small samples (about 32 B per IMU sample, 44 B per VO pose, 300 B per pose record). A
/// 256x256 grey session costs about 1.7 MB per second, so ~100 MB per minute.
#[derive(Clone, Debug)]
pub struct Recording {
    bytes: Vec<u8>,
    frames: Vec<FrameEntry>,
    imu: Vec<ImuSample>,
    /// When each IMU sample reached the device (its MCAP log time; >= its measurement time).
    imu_received_ns: Vec<i64>,
    vo: Vec<VoPose>,
    /// When each VO pose reached the device (its MCAP log time; >= its image time).
    vo_received_ns: Vec<i64>,
    ground_truth: Vec<GroundTruth>,
    poses: Vec<PoseRecord>,
    payload_bytes: [u64; 5],
    metadata: Vec<(String, BTreeMap<String, String>)>,
    profile: String,
    library: String,
    chunks: usize,
    other_messages: u64,
    finished: bool,
    damage: Option<RecordingError>,
}

/// What a channel id stands for.
#[derive(Clone, Copy, Debug)]
enum ChannelUse {
    /// One of ours, with the layout version of its schema.
    Ours(Stream, u32),
    /// Another writer's channel: counted, not decoded.
    Foreign,
}

/// (channel id, log time, offset inside the chunk's records) of one message.
type IndexEntry = (u16, u64, u64);

/// One decoded message of ours.
enum Decoded {
    Frame(FrameEntry),
    Imu(ImuSample),
    Vo(VoPose),
    GroundTruth(GroundTruth),
    Pose(PoseRecord),
}

impl Decoded {
    fn t_ns(&self) -> i64 {
        match self {
            Decoded::Frame(e) => e.t_ns,
            Decoded::Imu(v) => v.t_ns,
            Decoded::Vo(v) => v.t_ns,
            Decoded::GroundTruth(v) => v.t_ns,
            Decoded::Pose(v) => v.t_ns,
        }
    }
}

/// The walk's state.
struct Walker<'b> {
    bytes: &'b [u8],
    /// The file ends with the MCAP magic, so a record running past the end is corruption, not
    /// truncation.
    ends_with_magic: bool,
    schemas: BTreeMap<u16, (String, String)>,
    channels: BTreeMap<u16, ChannelUse>,
    /// (schema id, topic, message encoding) per channel id, to refuse a redefinition.
    channel_defs: BTreeMap<u16, (u16, String, String)>,
    /// The last chunk read: its number and (channel, log time, offset in chunk) per message.
    last_chunk: Option<(usize, Vec<IndexEntry>)>,
    rec: Recording,
}

fn opcode_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "Header",
        op::FOOTER => "Footer",
        op::SCHEMA => "Schema",
        op::CHANNEL => "Channel",
        op::MESSAGE => "Message",
        op::CHUNK => "Chunk",
        op::MESSAGE_INDEX => "MessageIndex",
        op::CHUNK_INDEX => "ChunkIndex",
        op::ATTACHMENT => "Attachment",
        op::ATTACHMENT_INDEX => "AttachmentIndex",
        op::STATISTICS => "Statistics",
        op::METADATA => "Metadata",
        op::METADATA_INDEX => "MetadataIndex",
        op::SUMMARY_OFFSET => "SummaryOffset",
        op::DATA_END => "DataEnd",
        0x80..=0xff => "private",
        _ => "unknown",
    }
}

fn corrupt(offset: usize, msg: impl Into<String>) -> RecordingError {
    RecordingError::at(ErrorKind::Corrupt, offset as u64, msg)
}

fn truncated(offset: usize, msg: impl Into<String>) -> RecordingError {
    RecordingError::at(ErrorKind::Disconnected, offset as u64, msg)
}

/// Checks every length field of a record body against the bytes it has, before the `mcap`
/// crate reads it: the crate allocates what a string's length prefix claims before it reads
/// the string, so a damaged length (found by `fuzz/`, target mcap: 2.3 GB claimed in a
/// Metadata record) would be an allocation failure, not an error. Layouts from the MCAP
/// specification; records without length-prefixed fields pass.
fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
    struct Cur<'a> {
        b: &'a [u8],
        at: usize,
    }
    impl<'a> Cur<'a> {
        fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
            let left = (self.b.len() - self.at) as u64;
            if n > left {
                return Err(format!("{what} claims {n} bytes, {left} are left"));
            }
            let s = &self.b[self.at..self.at + n as usize];
            self.at += n as usize;
            Ok(s)
        }
        fn fixed(&mut self, n: u64) -> Result<(), String> {
            self.take(n, "a fixed field").map(|_| ())
        }
        fn len32(&mut self, what: &str) -> Result<&'a [u8], String> {
            let l = self.take(4, what)?;
            let n = u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as u64;
            self.take(n, what)
        }
        fn len64(&mut self, what: &str) -> Result<&'a [u8], String> {
            let l = self.take(8, what)?;
            let mut a = [0u8; 8];
            a.copy_from_slice(l);
            self.take(u64::from_le_bytes(a), what)
        }
        fn string_map(&mut self) -> Result<(), String> {
            let mut m = Cur {
                b: self.len32("a string map")?,
                at: 0,
            };
            while m.at < m.b.len() {
                m.len32("a map key")?;
                m.len32("a map value")?;
            }
            Ok(())
        }
    }
    let mut c = Cur { b: body, at: 0 };
    match opcode {
        op::HEADER => {
            c.len32("the profile")?;
            c.len32("the library")?;
        }
        op::SCHEMA => {
            c.fixed(2)?;
            c.len32("the name")?;
            c.len32("the encoding")?;
            c.len32("the data")?;
        }
        op::CHANNEL => {
            c.fixed(4)?;
            c.len32("the topic")?;
            c.len32("the message encoding")?;
            c.string_map()?;
        }
        op::CHUNK => {
            c.fixed(28)?;
            c.len32("the compression")?;
            c.len64("the records")?;
        }
        op::MESSAGE_INDEX => {
            c.fixed(2)?;
            c.len32("the records")?;
        }
        op::CHUNK_INDEX => {
            c.fixed(32)?;
            c.len32("the message index offsets")?;
            c.fixed(8)?;
            c.len32("the compression")?;
        }
        op::ATTACHMENT => {
            c.fixed(16)?;
            c.len32("the name")?;
            c.len32("the media type")?;
            c.len64("the data")?;
        }
        op::ATTACHMENT_INDEX => {
            c.fixed(40)?;
            c.len32("the name")?;
            c.len32("the media type")?;
        }
        op::STATISTICS => {
            c.fixed(42)?;
            c.len32("the channel message counts")?;
        }
        op::METADATA => {
            c.len32("the name")?;
            c.string_map()?;
        }
        op::METADATA_INDEX => {
            c.fixed(16)?;
            c.len32("the name")?;
        }
        _ => {}
    }
    Ok(())
}

/// One framed record: opcode, body range, and the offset of the next record.
struct Framed {
    opcode: u8,
    body: Range<usize>,
    next: usize,
}

impl<'b> Walker<'b> {
    /// The record framed at `pos`, which must end by `end` (the file, or the enclosing chunk).
    fn frame(&self, pos: usize, end: usize, in_chunk: bool) -> Result<Framed, RecordingError> {
        let left = end - pos;
        let where_ = if in_chunk { "chunk" } else { "file" };
        if left < RECORD_PREFIX {
            let msg =
                format!("{where_} ends {left} bytes into a record's 9-byte opcode+length prefix");
            return Err(if in_chunk || self.ends_with_magic {
                corrupt(pos, msg)
            } else {
                truncated(pos, format!("{msg}: truncated"))
            });
        }
        let opcode = self.bytes[pos];
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&self.bytes[pos + 1..pos + RECORD_PREFIX]);
        let len = u64::from_le_bytes(len8);
        let avail = (left - RECORD_PREFIX) as u64;
        if len > avail {
            let msg = format!(
                "{} record (opcode 0x{opcode:02x}) claims {len} bytes, the {where_} has {avail} left",
                opcode_name(opcode)
            );
            return Err(if in_chunk || self.ends_with_magic {
                corrupt(pos, msg)
            } else {
                truncated(pos, format!("{msg}: truncated (the writer did not finish)"))
            });
        }
        let start = pos + RECORD_PREFIX;
        let stop = start + len as usize;
        Ok(Framed {
            opcode,
            body: start..stop,
            next: stop,
        })
    }

    fn parse(&self, pos: usize, f: &Framed) -> Result<Record<'b>, RecordingError> {
        let body = &self.bytes[f.body.clone()];
        check_lengths(f.opcode, body).map_err(|what| {
            corrupt(
                pos,
                format!("{} record does not parse: {what}", opcode_name(f.opcode)),
            )
        })?;
        mcap::parse_record(f.opcode, body).map_err(|e| {
            corrupt(
                pos,
                format!("{} record does not parse: {e}", opcode_name(f.opcode)),
            )
        })
    }

    /// Walks the data section from just after the start magic. Returns `Ok` at a clean end of
    /// the file, or the first damage.
    fn walk(&mut self) -> Result<(), RecordingError> {
        let len = self.bytes.len();
        let mut pos = mcap::MAGIC.len();
        let mut records = 0usize;
        loop {
            if pos == len {
                let msg = if records == 0 {
                    "file ends right after the MCAP magic, before the header record".to_string()
                } else {
                    format!(
                        "file ends after {records} records with no DataEnd record: truncated \
                         (the writer did not finish)"
                    )
                };
                return Err(truncated(pos, msg));
            }
            let f = self.frame(pos, len, false)?;
            if records == 0 && f.opcode != op::HEADER {
                return Err(corrupt(
                    pos,
                    format!(
                        "first record is {} (opcode 0x{:02x}), an MCAP file starts with a Header",
                        opcode_name(f.opcode),
                        f.opcode
                    ),
                ));
            }
            match f.opcode {
                op::HEADER => {
                    if records != 0 {
                        return Err(corrupt(pos, "a second Header record"));
                    }
                    if let Record::Header(h) = self.parse(pos, &f)? {
                        self.rec.profile = h.profile;
                        self.rec.library = h.library;
                    }
                }
                op::CHUNK => self.chunk(pos, &f)?,
                op::SCHEMA | op::CHANNEL => {
                    self.data_record(pos, &f)?;
                }
                op::MESSAGE => {
                    return Err(corrupt(
                        pos,
                        "message record outside a chunk: egopose writes every message in a \
                         CRC-checked chunk, so this is a damaged record or an unchunked file",
                    ));
                }
                op::METADATA => {
                    if let Record::Metadata(m) = self.parse(pos, &f)? {
                        self.rec.metadata.push((m.name, m.metadata));
                    }
                }
                op::DATA_END => return self.data_end(pos, &f),
                op::FOOTER => {
                    return Err(corrupt(pos, "Footer record before the DataEnd record"));
                }
                op::MESSAGE_INDEX => self.message_index(pos, &f)?,
                // Attachments carry their own CRC (checked by the parser); a zero one is
                // refused, so a damaged chunk cannot pass for an attachment.
                op::ATTACHMENT => match self.parse(pos, &f)? {
                    Record::Attachment { crc, .. } if crc != 0 => {}
                    _ => return Err(corrupt(pos, "attachment record without a CRC")),
                },
                // Anything else would be skipped unchecked, which could hide a chunk whose
                // opcode byte was damaged: refuse it.
                other => {
                    return Err(corrupt(
                        pos,
                        format!(
                            "{} record (opcode 0x{other:02x}) in the data section; egopose files \
                             hold none, so the record (or its opcode byte) is damaged",
                            opcode_name(other)
                        ),
                    ));
                }
            }
            records += 1;
            pos = f.next;
        }
    }

    /// Checks a chunk (uncompressed, sizes consistent, CRC) and reads the records inside it.
    fn chunk(&mut self, pos: usize, f: &Framed) -> Result<(), RecordingError> {
        let n = self.rec.chunks;
        let Record::Chunk { header, data } = self.parse(pos, f)? else {
            return Err(corrupt(pos, format!("chunk {n} does not parse")));
        };
        if !header.compression.is_empty() {
            return Err(RecordingError::at(
                ErrorKind::Unsupported,
                pos as u64,
                format!(
                    "chunk {n} is compressed with {:?}; this build reads uncompressed chunks only",
                    header.compression
                ),
            ));
        }
        // Header: 3 x u64 + u32 CRC + compression string (u32 length + bytes) + u64 size.
        let header_len = 8 * 3 + 4 + 4 + header.compression.len() + 8;
        let records_start = f.body.start + header_len;
        let records_end = records_start + data.len();
        if header.uncompressed_size != header.compressed_size || records_end != f.body.end {
            return Err(corrupt(
                pos,
                format!(
                    "chunk {n}: sizes disagree (record body {} bytes, header {header_len}, \
                     compressed {}, uncompressed {})",
                    f.body.len(),
                    header.compressed_size,
                    header.uncompressed_size
                ),
            ));
        }
        // A CRC of 0 means "not computed" in MCAP. egopose insists on one: it is what keeps a
        // damaged file's messages a clean prefix (without it a flipped opcode can pass a
        // message index off as a chunk).
        if header.uncompressed_crc == 0 {
            return Err(corrupt(
                pos,
                format!(
                    "chunk {n} has no CRC (0): a damaged record, or a file written without \
                     chunk CRCs, which egopose does not read"
                ),
            ));
        }
        let crc = crc32fast::hash(&data);
        if crc != header.uncompressed_crc {
            return Err(corrupt(
                pos,
                format!(
                    "chunk {n} (bytes {pos}..{}) fails its CRC: stored 0x{:08x}, computed \
                     0x{crc:08x}; its messages and everything after are dropped",
                    f.next, header.uncompressed_crc
                ),
            ));
        }
        let mut index = Vec::new();
        let mut at = records_start;
        while at < records_end {
            let r = self.frame(at, records_end, true)?;
            match r.opcode {
                op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                    let Some((t, ch)) = self.data_record(at, &r)? else {
                        at = r.next;
                        continue;
                    };
                    index.push((ch, t, (at - records_start) as u64));
                    if t < header.message_start_time || t > header.message_end_time {
                        return Err(corrupt(
                            at,
                            format!(
                                "chunk {n}: message on channel {ch} at log time {t} lies outside \
                                 the chunk's time range {}..={}",
                                header.message_start_time, header.message_end_time
                            ),
                        ));
                    }
                }
                other => {
                    return Err(corrupt(
                        at,
                        format!(
                            "chunk {n} holds a {} record (opcode 0x{other:02x}); chunks hold \
                             schemas, channels and messages only",
                            opcode_name(other)
                        ),
                    ));
                }
            }
            at = r.next;
        }
        self.rec.chunks += 1;
        self.last_chunk = Some((n, index));
        Ok(())
    }

    /// A message index must describe the messages of the chunk just before it exactly: a record
    /// that merely looks like one (a chunk with a damaged opcode) is refused.
    fn message_index(&mut self, pos: usize, f: &Framed) -> Result<(), RecordingError> {
        let Record::MessageIndex(mi) = self.parse(pos, f)? else {
            return Err(corrupt(pos, "MessageIndex record does not parse"));
        };
        let Some((n, index)) = &self.last_chunk else {
            return Err(corrupt(pos, "MessageIndex record with no chunk before it"));
        };
        let mut want: Vec<(u64, u64)> = index
            .iter()
            .filter(|e| e.0 == mi.channel_id)
            .map(|e| (e.1, e.2))
            .collect();
        let mut got: Vec<(u64, u64)> = mi.records.iter().map(|e| (e.log_time, e.offset)).collect();
        want.sort_unstable();
        got.sort_unstable();
        if want.is_empty() || want != got {
            return Err(corrupt(
                pos,
                format!(
                    "MessageIndex for channel {} lists {} messages that do not match the {} \
                     of chunk {n}",
                    mi.channel_id,
                    got.len(),
                    want.len()
                ),
            ));
        }
        Ok(())
    }

    /// A schema, channel or message record; returns (log time, channel id) for a message.
    fn data_record(
        &mut self,
        pos: usize,
        f: &Framed,
    ) -> Result<Option<(u64, u16)>, RecordingError> {
        match self.parse(pos, f)? {
            Record::Schema { header, data: _ } => {
                if header.id == 0 {
                    return Err(corrupt(pos, "schema with the reserved id 0"));
                }
                let entry = (header.name, header.encoding);
                if let Some(old) = self.schemas.get(&header.id)
                    && *old != entry
                {
                    return Err(corrupt(
                        pos,
                        format!("schema {} redefined differently", header.id),
                    ));
                }
                self.schemas.insert(header.id, entry);
                Ok(None)
            }
            Record::Channel(c) => {
                let usage = match Stream::from_topic(&c.topic) {
                    None => ChannelUse::Foreign,
                    Some(s) => {
                        let Some((name, enc)) = self.schemas.get(&c.schema_id) else {
                            return Err(corrupt(
                                pos,
                                format!("channel {} names unknown schema {}", c.topic, c.schema_id),
                            ));
                        };
                        let version = s.read_version(name);
                        if version.is_none()
                            || enc != layout::SCHEMA_ENCODING
                            || c.message_encoding != layout::MESSAGE_ENCODING
                        {
                            let kind = if name.starts_with(s.schema_family()) {
                                ErrorKind::Unsupported
                            } else {
                                ErrorKind::Corrupt
                            };
                            return Err(RecordingError::at(
                                kind,
                                pos as u64,
                                format!(
                                    "channel {} has schema {name:?} ({enc}), message encoding \
                                     {:?}; this build reads {:?} ({}), {:?}",
                                    c.topic,
                                    c.message_encoding,
                                    s.schema_name(),
                                    layout::SCHEMA_ENCODING,
                                    layout::MESSAGE_ENCODING
                                ),
                            ));
                        }
                        ChannelUse::Ours(s, version.expect("checked above"))
                    }
                };
                let entry = (c.schema_id, c.topic.clone(), c.message_encoding.clone());
                if let Some(old) = self.channel_defs.get(&c.id)
                    && *old != entry
                {
                    return Err(corrupt(
                        pos,
                        format!("channel {} redefined differently ({})", c.id, c.topic),
                    ));
                }
                self.channel_defs.insert(c.id, entry);
                self.channels.insert(c.id, usage);
                Ok(None)
            }
            Record::Message { header, data } => {
                let payload_start = f.body.start + MESSAGE_HEADER_LEN;
                let payload = payload_start..payload_start + data.len();
                debug_assert_eq!(payload.end, f.body.end);
                self.message(
                    pos,
                    header.channel_id,
                    header.log_time,
                    header.publish_time,
                    payload,
                )?;
                Ok(Some((header.log_time, header.channel_id)))
            }
            _ => Ok(None),
        }
    }

    fn message(
        &mut self,
        pos: usize,
        channel: u16,
        log_time: u64,
        publish_time: u64,
        payload: Range<usize>,
    ) -> Result<(), RecordingError> {
        let s = match self.channels.get(&channel) {
            None => {
                return Err(corrupt(
                    pos,
                    format!("message on channel id {channel}, which no Channel record defined"),
                ));
            }
            Some(ChannelUse::Foreign) => {
                self.rec.other_messages += 1;
                return Ok(());
            }
            Some(ChannelUse::Ours(s, version)) => (*s, *version),
        };
        let (s, version) = s;
        let b = &self.bytes[payload.clone()];
        let bad = |e: String| corrupt(pos, format!("{} message: {e}", s.topic()));
        let wire = |e: wire::WireError| bad(e.to_string());
        let decoded = match s {
            Stream::Frame => {
                let f = wire::decode_frame(b, version).map_err(wire)?;
                Decoded::Frame(FrameEntry {
                    t_ns: f.t_ns(),
                    received_ns: 0,
                    message: payload.clone(),
                    version,
                })
            }
            Stream::Imu => Decoded::Imu(wire::decode_imu(b).map_err(wire)?),
            Stream::Vo => Decoded::Vo(wire::decode_vo(b).map_err(wire)?),
            Stream::GroundTruth => {
                Decoded::GroundTruth(wire::decode_ground_truth(b).map_err(wire)?)
            }
            Stream::Pose => Decoded::Pose(wire::decode_pose(b, version).map_err(wire)?),
        };
        // The payload's time is the MCAP publish time; the log time is when the device received
        // it, the same for every channel but /vo (whose latency it records).
        let t_ns = decoded.t_ns();
        if t_ns < 0 || t_ns as u64 != publish_time {
            return Err(bad(format!(
                "payload t_ns {t_ns} differs from the publish time {publish_time}"
            )));
        }
        // Sensor channels may carry an arrival later than the measurement (VO latency; the live
        // loop's tee records when each input was handed to the pipeline); the others may not.
        let sensor = matches!(s, Stream::Vo | Stream::Imu | Stream::Frame);
        let delayed_ok = sensor && log_time >= publish_time;
        if log_time != publish_time && !delayed_ok {
            return Err(bad(format!(
                "log time {log_time} differs from the payload t_ns {t_ns}{}",
                if sensor { " and is before it" } else { "" }
            )));
        }
        if log_time > i64::MAX as u64 {
            return Err(bad(format!("log time {log_time} is out of range")));
        }
        let received_ns = log_time as i64;
        if let Some(prev) = self.rec.last_received_ns(s)
            && received_ns < prev
        {
            return Err(bad(format!(
                "log time {received_ns} is before the previous message on the channel ({prev})"
            )));
        }
        match decoded {
            Decoded::Frame(mut e) => {
                e.received_ns = received_ns;
                self.rec.frames.push(e);
            }
            Decoded::Imu(v) => {
                self.rec.imu.push(v);
                self.rec.imu_received_ns.push(received_ns);
            }
            Decoded::Vo(v) => {
                self.rec.vo.push(v);
                self.rec.vo_received_ns.push(received_ns);
            }
            Decoded::GroundTruth(v) => self.rec.ground_truth.push(v),
            Decoded::Pose(v) => self.rec.poses.push(v),
        }
        self.rec.payload_bytes[s.index()] += payload.len() as u64;
        Ok(())
    }

    /// DataEnd: the data-section CRC, then the summary section (framing and its CRC), footer and
    /// end magic.
    fn data_end(&mut self, pos: usize, f: &Framed) -> Result<(), RecordingError> {
        let Record::DataEnd(de) = self.parse(pos, f)? else {
            return Err(corrupt(pos, "DataEnd record does not parse"));
        };
        if de.data_section_crc != 0 {
            let crc = crc32fast::hash(&self.bytes[..pos]);
            if crc != de.data_section_crc {
                return Err(corrupt(
                    pos,
                    format!(
                        "data section (bytes 0..{pos}) fails its CRC: stored 0x{:08x}, computed \
                         0x{crc:08x}; a record outside the chunks (header, metadata, index) is \
                         damaged",
                        de.data_section_crc
                    ),
                ));
            }
        }
        let len = self.bytes.len();
        let summary_start = f.next;
        let mut at = summary_start;
        let mut statistics = None;
        loop {
            if at == len {
                return Err(truncated(
                    at,
                    "file ends in the summary section, before the Footer: truncated",
                ));
            }
            let r = self.frame(at, len, false)?;
            match r.opcode {
                op::FOOTER => {
                    let Record::Footer(footer) = self.parse(at, &r)? else {
                        return Err(corrupt(at, "Footer record does not parse"));
                    };
                    if footer.summary_crc != 0 {
                        // CRC of the summary section and the footer up to its CRC field.
                        let crc = crc32fast::hash(&self.bytes[summary_start..r.body.start + 16]);
                        if crc != footer.summary_crc {
                            return Err(corrupt(
                                at,
                                format!(
                                    "summary section (bytes {summary_start}..{}) fails its CRC: \
                                     stored 0x{:08x}, computed 0x{crc:08x}",
                                    r.next, footer.summary_crc
                                ),
                            ));
                        }
                    }
                    let tail = &self.bytes[r.next..];
                    if tail != mcap::MAGIC {
                        let msg = format!(
                            "{} bytes after the Footer, expected the 8-byte end magic",
                            tail.len()
                        );
                        return Err(if mcap::MAGIC.starts_with(tail) {
                            truncated(r.next, format!("{msg}: truncated"))
                        } else {
                            corrupt(r.next, msg)
                        });
                    }
                    if let Some((spos, srange)) = statistics {
                        self.check_statistics(spos, srange)?;
                    }
                    self.rec.finished = true;
                    return Ok(());
                }
                op::STATISTICS => statistics = Some((at, r.body.clone())),
                op::SCHEMA
                | op::CHANNEL
                | op::CHUNK_INDEX
                | op::ATTACHMENT_INDEX
                | op::METADATA_INDEX
                | op::SUMMARY_OFFSET
                | 0x80..=0xff => {}
                other => {
                    return Err(corrupt(
                        at,
                        format!(
                            "{} record (opcode 0x{other:02x}) in the summary section",
                            opcode_name(other)
                        ),
                    ));
                }
            }
            at = r.next;
        }
    }

    /// The summary's statistics must agree with what the linear pass read.
    fn check_statistics(&self, pos: usize, body: Range<usize>) -> Result<(), RecordingError> {
        let f = Framed {
            opcode: op::STATISTICS,
            next: body.end,
            body,
        };
        let Record::Statistics(st) = self.parse(pos, &f)? else {
            return Err(corrupt(pos, "Statistics record does not parse"));
        };
        let read = self.rec.message_count() as u64 + self.rec.other_messages;
        if st.message_count != read || st.chunk_count as usize != self.rec.chunks {
            return Err(corrupt(
                pos,
                format!(
                    "summary statistics count {} messages in {} chunks, the file holds {read} in {}",
                    st.message_count, st.chunk_count, self.rec.chunks
                ),
            ));
        }
        Ok(())
    }
}

impl Recording {
    /// Reads and checks the file at `path`. Fails only if the file cannot be read or is not
    /// MCAP; damage further in is reported by [`Recording::damage`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path)
            .map_err(|e| RecordingError::io(format!("cannot read {}", path.display()), &e))?;
        Self::from_bytes(bytes).map_err(|e| e.context(path.display()))
    }

    /// Checks a recording held in memory (see [`Recording::open`]).
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, RecordingError> {
        let magic = mcap::MAGIC;
        if bytes.is_empty() {
            return Err(RecordingError::at(
                ErrorKind::Corrupt,
                0,
                "empty file, not an MCAP recording",
            ));
        }
        if bytes.len() < magic.len() && magic.starts_with(&bytes) {
            return Err(RecordingError::at(
                ErrorKind::Disconnected,
                0,
                format!("file is {} bytes, cut inside the MCAP magic", bytes.len()),
            ));
        }
        if !bytes.starts_with(magic) {
            return Err(RecordingError::at(
                ErrorKind::Corrupt,
                0,
                "not an MCAP file (the first 8 bytes are not the MCAP magic)",
            ));
        }
        let ends_with_magic = bytes.len() >= 2 * magic.len() && bytes.ends_with(magic);
        let mut w = Walker {
            bytes: &bytes,
            ends_with_magic,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            channel_defs: BTreeMap::new(),
            last_chunk: None,
            rec: Recording {
                bytes: Vec::new(),
                frames: Vec::new(),
                imu: Vec::new(),
                imu_received_ns: Vec::new(),
                vo: Vec::new(),
                vo_received_ns: Vec::new(),
                ground_truth: Vec::new(),
                poses: Vec::new(),
                payload_bytes: [0; 5],
                metadata: Vec::new(),
                profile: String::new(),
                library: String::new(),
                chunks: 0,
                other_messages: 0,
                finished: false,
                damage: None,
            },
        };
        let result = w.walk();
        let mut rec = w.rec;
        rec.damage = result.err();
        rec.bytes = bytes;
        Ok(rec)
    }

    /// When the channel's last message reached the device (its order): the arrival time of
    /// the sensor channels, the time of the others.
    fn last_received_ns(&self, s: Stream) -> Option<i64> {
        match s {
            Stream::Vo => self.vo_received_ns.last().copied(),
            Stream::Imu => self.imu_received_ns.last().copied(),
            Stream::Frame => self.frames.last().map(|f| f.received_ns),
            _ => self.last_t_ns(s),
        }
    }

    fn last_t_ns(&self, s: Stream) -> Option<i64> {
        match s {
            Stream::Frame => self.frames.last().map(|f| f.t_ns),
            Stream::Imu => self.imu.last().map(|v| v.t_ns),
            Stream::Vo => self.vo.last().map(|v| v.t_ns),
            Stream::GroundTruth => self.ground_truth.last().map(|v| v.t_ns),
            Stream::Pose => self.poses.last().map(|v| v.t_ns),
        }
    }

    fn first_t_ns(&self, s: Stream) -> Option<i64> {
        match s {
            Stream::Frame => self.frames.first().map(|f| f.t_ns),
            Stream::Imu => self.imu.first().map(|v| v.t_ns),
            Stream::Vo => self.vo.first().map(|v| v.t_ns),
            Stream::GroundTruth => self.ground_truth.first().map(|v| v.t_ns),
            Stream::Pose => self.poses.first().map(|v| v.t_ns),
        }
    }

    /// The first damage found, if any: every message before it was read, nothing after it.
    pub fn damage(&self) -> Option<&RecordingError> {
        self.damage.as_ref()
    }

    /// `Ok` if the whole file, from magic to magic, checked out.
    pub fn check(&self) -> Result<(), RecordingError> {
        match &self.damage {
            Some(e) => Err(e.clone()),
            None => Ok(()),
        }
    }

    /// The file's bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Number of messages read on the five egopose channels.
    pub fn message_count(&self) -> usize {
        self.frames.len()
            + self.imu.len()
            + self.vo.len()
            + self.ground_truth.len()
            + self.poses.len()
    }

    /// Messages on channels that are not egopose's (another writer's extra topics), skipped.
    pub fn other_message_count(&self) -> u64 {
        self.other_messages
    }

    /// Chunks read and checked.
    pub fn chunk_count(&self) -> usize {
        self.chunks
    }

    /// The MCAP header's profile (`"egopose"` for files this crate writes).
    pub fn profile(&self) -> &str {
        &self.profile
    }

    /// The MCAP header's library (the writer's name and version).
    pub fn library(&self) -> &str {
        &self.library
    }

    /// Metadata records in file order: (name, key/values).
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// The `egopose.session` metadata record (see [`super::SessionInfo`]), if present.
    pub fn session(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|(name, _)| name == METADATA_NAME)
            .map(|(_, m)| m)
    }

    /// Statistics of each channel, in [`Stream::ALL`] order.
    pub fn channel_stats(&self) -> [ChannelStats; 5] {
        Stream::ALL.map(|s| ChannelStats {
            stream: s,
            count: match s {
                Stream::Frame => self.frames.len(),
                Stream::Imu => self.imu.len(),
                Stream::Vo => self.vo.len(),
                Stream::GroundTruth => self.ground_truth.len(),
                Stream::Pose => self.poses.len(),
            },
            first_t_ns: self.first_t_ns(s),
            last_t_ns: self.last_t_ns(s),
            payload_bytes: self.payload_bytes[s.index()],
        })
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    fn lend(&self, e: &FrameEntry) -> Frame<'_> {
        wire::decode_frame(&self.bytes[e.message.clone()], e.version)
            .expect("checked when the file was read")
    }

    /// Frame `i` (in file order, which is time order), lent from the file buffer.
    pub fn frame(&self, i: usize) -> Option<Frame<'_>> {
        self.frames.get(i).map(|e| self.lend(e))
    }

    /// All frames in time order, lent from the file buffer.
    pub fn frames(&self) -> impl ExactSizeIterator<Item = Frame<'_>> + '_ {
        self.frames.iter().map(|e| self.lend(e))
    }

    /// IMU samples in time order.
    pub fn imu(&self) -> &[ImuSample] {
        &self.imu
    }

    /// VO poses in time order.
    pub fn vo(&self) -> &[VoPose] {
        &self.vo
    }

    /// When each pose of [`Recording::vo`] reached the device, ns (its image time plus the VO's
    /// latency; equal to the image time for poses written by `write_vo`).
    pub fn vo_received_ns(&self) -> &[i64] {
        &self.vo_received_ns
    }

    /// When each sample of [`Recording::imu`] reached the device, ns (its measurement time for
    /// samples written by `write_imu`).
    pub fn imu_received_ns(&self) -> &[i64] {
        &self.imu_received_ns
    }

    /// When frame `i` reached the device, ns (its capture time for frames written by
    /// `write_frame`).
    pub fn frame_received_ns(&self, i: usize) -> Option<i64> {
        self.frames.get(i).map(|e| e.received_ns)
    }

    /// Ground truth in time order.
    pub fn ground_truth(&self) -> &[GroundTruth] {
        &self.ground_truth
    }

    /// Recorded pipeline output in time order.
    pub fn poses(&self) -> &[PoseRecord] {
        &self.poses
    }

    /// A frame source over this recording (its own cursor).
    pub fn frame_source(&self) -> FrameCursor<'_> {
        FrameCursor {
            rec: self,
            next: 0,
            reported: false,
            clock: None,
        }
    }

    /// An IMU source over this recording (its own cursor), each sample handed over at its
    /// arrival.
    pub fn imu_source(&self) -> SampleCursor<'_, ImuSample> {
        SampleCursor::new(self, &self.imu).arriving_at(&self.imu_received_ns)
    }

    /// A VO source over this recording (its own cursor).
    pub fn vo_source(&self) -> SampleCursor<'_, VoPose> {
        SampleCursor::new(self, &self.vo).arriving_at(&self.vo_received_ns)
    }

    /// The recording as the device: its three sources and its clock, which stands at the
    /// arrival of the frame last lent (see [`ReplayClock`]).
    pub fn replay(&self) -> Replay<'_> {
        let clock = ReplayClock::default();
        Replay {
            frames: FrameCursor {
                rec: self,
                next: 0,
                reported: false,
                clock: Some(clock.clone()),
            },
            imu: self.imu_source(),
            vo: self.vo_source(),
            clock,
        }
    }
}

/// The clock of a replay: the recording's own time. It stands at the arrival of the last frame
/// the replay's [`FrameCursor`] lent (before the first one: `i64::MIN`): its capture time in a
/// simulated session, the time the live loop took it in a recording of a live run; the samples
/// are then polled up to that time, by their own arrivals.
/// Shared between the cursor that advances it and the loop that reads it: clones share one
/// time, so a clone of a [`Replay`] moves the original's clock too.
#[derive(Clone, Debug)]
pub struct ReplayClock {
    t_ns: Rc<Cell<i64>>,
}

impl Default for ReplayClock {
    fn default() -> Self {
        ReplayClock {
            t_ns: Rc::new(Cell::new(i64::MIN)),
        }
    }
}

impl Clock for ReplayClock {
    fn now_ns(&self) -> i64 {
        self.t_ns.get()
    }
}

/// Lends a recording's frames in time order; after the last one `Ok(None)`, but for a damaged
/// file the damage error first (once: the stream then ends, as a device's loop expects).
#[derive(Clone, Debug)]
pub struct FrameCursor<'r> {
    rec: &'r Recording,
    next: usize,
    /// The damage was handed out.
    reported: bool,
    /// The replay's clock, set to each frame's time as it is lent.
    clock: Option<ReplayClock>,
}

impl FrameCursor<'_> {
    /// Frames not yet lent.
    pub fn remaining(&self) -> usize {
        self.rec.frames.len() - self.next
    }
}

impl FrameSource for FrameCursor<'_> {
    type Error = RecordingError;

    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, Self::Error> {
        match self.rec.frame(self.next) {
            Some(frame) => {
                self.next += 1;
                if let Some(c) = &self.clock {
                    let at = self.rec.frames[self.next - 1].received_ns;
                    c.t_ns.set(c.t_ns.get().max(at));
                }
                Ok(Some(f(&frame)))
            }
            None if self.reported => Ok(None),
            None => {
                self.reported = true;
                self.rec.check().map(|()| None)
            }
        }
    }
}

/// Something with a time stamp, for [`SampleCursor`].
pub trait Timed: Copy {
    /// The sample's time, ns.
    fn t_ns(&self) -> i64;
}

impl Timed for ImuSample {
    fn t_ns(&self) -> i64 {
        self.t_ns
    }
}

impl Timed for VoPose {
    fn t_ns(&self) -> i64 {
        self.t_ns
    }
}

/// Replays one sample channel by `until_ns` polls: the next sample that had reached the device
/// by `until_ns` (IMU: `t_ns <= until_ns`; VO: its arrival time, image time plus latency), in
/// arrival order; [`Polled::NotYet`] while the next one is later. Once the channel is exhausted:
/// [`Polled::Ended`] for a clean file, the damage error (every call) for a damaged one, since
/// samples may have been lost with the damage.
#[derive(Clone, Debug)]
pub struct SampleCursor<'r, T> {
    rec: &'r Recording,
    samples: &'r [T],
    /// When each sample becomes available (None: at its own `t_ns`).
    arrival_ns: Option<&'r [i64]>,
    next: usize,
}

impl<'r, T: Timed> SampleCursor<'r, T> {
    fn new(rec: &'r Recording, samples: &'r [T]) -> Self {
        SampleCursor {
            rec,
            samples,
            arrival_ns: None,
            next: 0,
        }
    }

    fn arriving_at(mut self, arrival_ns: &'r [i64]) -> Self {
        debug_assert_eq!(arrival_ns.len(), self.samples.len());
        self.arrival_ns = Some(arrival_ns);
        self
    }

    /// Samples not yet delivered.
    pub fn remaining(&self) -> usize {
        self.samples.len() - self.next
    }

    fn poll(&mut self, until_ns: i64) -> Result<Polled<T>, RecordingError> {
        let available = |i: usize, s: &T| self.arrival_ns.map_or(s.t_ns(), |a| a[i]);
        match self.samples.get(self.next) {
            Some(s) if available(self.next, s) <= until_ns => {
                self.next += 1;
                Ok(Polled::Ready(*s))
            }
            Some(_) => Ok(Polled::NotYet),
            None => self.rec.check().map(|()| Polled::Ended),
        }
    }
}

impl ImuSource for SampleCursor<'_, ImuSample> {
    type Error = RecordingError;

    fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, Self::Error> {
        self.poll(until_ns)
    }
}

impl OdometrySource for SampleCursor<'_, VoPose> {
    type Error = RecordingError;

    fn poll_vo(&mut self, until_ns: i64) -> Result<Polled<VoPose>, Self::Error> {
        self.poll(until_ns)
    }
}

/// A recording as the device: its three sources (independent cursors) and its clock.
#[derive(Clone, Debug)]
pub struct Replay<'r> {
    /// Frames.
    pub frames: FrameCursor<'r>,
    /// IMU samples.
    pub imu: SampleCursor<'r, ImuSample>,
    /// VO poses.
    pub vo: SampleCursor<'r, VoPose>,
    /// The recording's time, advanced by [`Replay::frames`].
    pub clock: ReplayClock,
}

impl FrameSource for Replay<'_> {
    type Error = RecordingError;

    fn next_frame<R>(&mut self, f: impl FnOnce(&Frame<'_>) -> R) -> Result<Option<R>, Self::Error> {
        self.frames.next_frame(f)
    }
}

impl ImuSource for Replay<'_> {
    type Error = RecordingError;

    fn poll_imu(&mut self, until_ns: i64) -> Result<Polled<ImuSample>, Self::Error> {
        self.imu.poll_imu(until_ns)
    }
}

impl OdometrySource for Replay<'_> {
    type Error = RecordingError;

    fn poll_vo(&mut self, until_ns: i64) -> Result<Polled<VoPose>, Self::Error> {
        self.vo.poll_vo(until_ns)
    }
}

//! The JSON-lines joint stream (`--jsonl FILE` or `--jsonl udp:HOST:PORT` on `egopose run`
//! and `egopose replay`): one JSON object per record, for custom renderers (a browser page
//! behind a WebSocket bridge, a game engine plug-in). Schema in `docs/output.md`.
//!
//! Each object is formatted into a fixed buffer ([`MAX_LINE`] bytes; f32 printed shortest
//! round-trip, so a parser gets the record's exact values), then written as one line to the
//! file or sent as one UDP datagram: nothing allocates per record. As for VMC, the UDP socket
//! is non-blocking and connected at start-up (an unresolvable host is an error then) and a
//! failed send is counted, never a stall or a failed run; a file write that fails is a sink
//! failure like the CSV's.
use std::fmt::Write as _;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::net::{ToSocketAddrs, UdpSocket};
use std::path::Path;

use anyhow::Context;

use super::sink::SinkError;
use crate::avatar::{Avatar, Bone};
use crate::hal::{PoseRecord, PoseSink, TrackStatus};

/// Longest line, bytes (a record measures about 2.2 kB: 2,158 median, 2,199 at most on a
/// 2 s simulated walk replayed with the shipped CNN).
pub const MAX_LINE: usize = 4096;

enum Out {
    File(BufWriter<File>),
    Udp(UdpSocket),
}

/// The JSON-lines sink (module doc).
pub struct JsonlSink {
    out: Out,
    line: Box<Line>,
    avatar: Avatar,
    /// UDP sends that failed.
    pub failed_sends: u64,
}

impl core::fmt::Debug for JsonlSink {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("JsonlSink")
            .field("failed_sends", &self.failed_sends)
            .finish_non_exhaustive()
    }
}

/// A fixed line buffer that `write!` formats into.
struct Line {
    buf: [u8; MAX_LINE],
    len: usize,
}

impl core::fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.len + s.len();
        if end > MAX_LINE {
            return Err(core::fmt::Error);
        }
        self.buf[self.len..end].copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

impl JsonlSink {
    /// A sink to `target`: `udp:HOST:PORT`, or a file path (created).
    pub fn new(target: &str) -> anyhow::Result<JsonlSink> {
        let out = match target.strip_prefix("udp:") {
            Some(addr) => {
                let a = addr
                    .to_socket_addrs()
                    .with_context(|| format!("--jsonl {target:?}: cannot resolve {addr:?}"))?
                    .next()
                    .with_context(|| format!("--jsonl {target:?}: no address"))?;
                let local = if a.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
                let s = UdpSocket::bind(local)
                    .and_then(|s| s.connect(a).map(|()| s))
                    .and_then(|s| s.set_nonblocking(true).map(|()| s))
                    .with_context(|| format!("--jsonl {target:?}: cannot open a socket"))?;
                Out::Udp(s)
            }
            None => {
                let p = Path::new(target);
                let f = File::create(p).with_context(|| format!("creating {}", p.display()))?;
                Out::File(BufWriter::new(f))
            }
        };
        Ok(JsonlSink {
            out,
            line: Box::new(Line {
                buf: [0; MAX_LINE],
                len: 0,
            }),
            avatar: Avatar::default(),
            failed_sends: 0,
        })
    }

    /// Flushes a file target.
    pub fn finish(self) -> Result<(), SinkError> {
        match self.out {
            Out::File(mut w) => w.flush().map_err(|error| SinkError {
                sink: "JSON lines",
                error,
            }),
            Out::Udp(_) => Ok(()),
        }
    }

    fn format(&mut self, r: &PoseRecord) -> core::fmt::Result {
        let (body, _) = self.avatar.pose(r);
        let l = &mut *self.line;
        l.len = 0;
        let (status, reason) = match r.status {
            TrackStatus::Tracked => ("tracked", None),
            TrackStatus::Coasting => ("coasting", None),
            TrackStatus::Invalid(why) => ("invalid", Some(why.as_str())),
        };
        write!(
            l,
            r#"{{"seq":{},"t_ns":{},"status":"{status}","reason":"#,
            r.seq, r.t_ns
        )?;
        match reason {
            Some(why) => write!(l, r#""{why}""#)?,
            None => l.write_str("null")?,
        }
        l.write_str(r#","joints":["#)?;
        for (k, p) in r.joints_world.iter().enumerate() {
            let sep = if k == 0 { "" } else { "," };
            write!(l, "{sep}[{},{},{}]", p[0], p[1], p[2])?;
        }
        l.write_str(r#"],"confidence":"#)?;
        numbers(l, &r.confidence)?;
        l.write_str(r#","visibility":"#)?;
        numbers(l, &r.visibility)?;
        write!(
            l,
            r#","hips":[{},{},{}],"bones":{{"#,
            body.hips.x, body.hips.y, body.hips.z
        )?;
        for b in Bone::ALL {
            let q = body.local[b.index()];
            let sep = if b == Bone::Hips { "" } else { "," };
            write!(
                l,
                r#"{sep}"{}":[{},{},{},{}]"#,
                b.name(),
                q.x,
                q.y,
                q.z,
                q.w
            )?;
        }
        l.write_str("},\"camera\":")?;
        match r.camera {
            Some(c) => {
                let (p, q) = (c.p_world_cam, c.q_world_cam);
                write!(
                    l,
                    r#"{{"p":[{},{},{}],"q":[{},{},{},{}]}}"#,
                    p[0], p[1], p[2], q[0], q[1], q[2], q[3]
                )?;
            }
            None => l.write_str("null")?,
        }
        write!(
            l,
            r#","skeleton_changes":{}}}"#,
            self.avatar.proportions().changes()
        )?;
        l.write_str("\n")
    }
}

impl PoseSink for JsonlSink {
    type Error = SinkError;

    fn send(&mut self, r: &PoseRecord) -> Result<(), SinkError> {
        let err = |error| SinkError {
            sink: "JSON lines",
            error,
        };
        self.format(r)
            .map_err(|_| err(io::Error::other("a record longer than MAX_LINE")))?;
        let line = &self.line.buf[..self.line.len];
        match &mut self.out {
            Out::File(w) => w.write_all(line).map_err(err),
            Out::Udp(s) => {
                // One datagram per record, without the newline; a failed send is counted.
                if s.send(&line[..line.len() - 1]).is_err() {
                    self.failed_sends += 1;
                }
                Ok(())
            }
        }
    }
}

/// A JSON array of `v` (f32 printed shortest round-trip).
fn numbers(l: &mut Line, v: &[f32]) -> core::fmt::Result {
    l.write_str("[")?;
    for (k, x) in v.iter().enumerate() {
        let sep = if k == 0 { "" } else { "," };
        write!(l, "{sep}{x}")?;
    }
    l.write_str("]")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::{CameraPose, InvalidReason};

    #[test]
    fn each_record_is_one_json_object_with_the_records_values() {
        let dir = std::env::temp_dir().join(format!("egopose-jsonl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("poses.jsonl");
        let mut sink = JsonlSink::new(path.to_str().unwrap()).unwrap();
        let mut j = crate::skeleton::MEAN3D_CAM;
        j[3][1] = 0.1 + 0.2; // an f32 that needs all its digits
        let rec = |seq, status| PoseRecord {
            seq,
            t_ns: 40_000_000 * seq as i64,
            status,
            joints_world: j,
            confidence: [0.75; 15],
            visibility: core::array::from_fn(|k| k as f32 / 16.0),
            camera: (seq == 0).then_some(CameraPose {
                p_world_cam: [0.0, 0.0, 1.7],
                q_world_cam: [0.0, 0.0, 0.0, 1.0],
            }),
        };
        sink.send(&rec(0, TrackStatus::Tracked)).unwrap();
        sink.send(&rec(1, TrackStatus::Invalid(InvalidReason::SequenceGap)))
            .unwrap();
        sink.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0]["status"], "tracked");
        assert!(lines[0]["reason"].is_null());
        assert_eq!(lines[1]["status"], "invalid");
        assert_eq!(lines[1]["reason"], "sequence_gap");
        assert!(lines[1]["camera"].is_null());
        assert_eq!(lines[0]["joints"][3][1].as_f64().unwrap() as f32, j[3][1]);
        assert_eq!(lines[0]["joints"].as_array().unwrap().len(), 15);
        let vis = lines[0]["visibility"].as_array().unwrap();
        assert_eq!(vis.len(), 15);
        for (k, v) in vis.iter().enumerate() {
            assert_eq!(
                v.as_f64().unwrap() as f32,
                k as f32 / 16.0,
                "visibility {k}"
            );
        }
        assert_eq!(lines[0]["bones"].as_object().unwrap().len(), 19);
        let q = &lines[0]["bones"]["LeftUpperArm"];
        let n: f64 = (0..4).map(|k| q[k].as_f64().unwrap().powi(2)).sum();
        assert!((n - 1.0).abs() < 1e-5);
    }

    #[test]
    fn over_udp_each_record_is_one_datagram_and_a_bad_host_is_named() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(std::time::Duration::from_secs(2)))
            .unwrap();
        let target = format!("udp:{}", rx.local_addr().unwrap());
        let mut sink = JsonlSink::new(&target).unwrap();
        let rec = PoseRecord {
            seq: 7,
            t_ns: 280_000_000,
            status: TrackStatus::Coasting,
            joints_world: crate::skeleton::MEAN3D_CAM,
            confidence: [0.5; 15],
            visibility: [0.25; 15],
            camera: None,
        };
        sink.send(&rec).unwrap();
        let mut buf = [0u8; MAX_LINE];
        let n = rx.recv(&mut buf).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
        assert_eq!(
            (v["seq"].as_u64(), v["status"].as_str()),
            (Some(7), Some("coasting"))
        );
        assert_eq!(sink.failed_sends, 0);
        let e = JsonlSink::new("udp:no-such-host.invalid:9").unwrap_err();
        assert!(format!("{e:#}").contains("no-such-host.invalid"), "{e:#}");
    }
}

//! The sinks the loop hands records to: every record goes to every sink of a [`SinkSet`].
//!
//! - [`CsvSink`]: the pose CSV of the evaluation contract ([`super::csv`]), one row per record.
//! - [`TumSink`]: the camera each record was lifted with, as a TUM trajectory ([`super::tum`]);
//!   records without a camera are left out.
//! - The hal's MCAP [`crate::hal::recording::RecordingWriter`] (its `/pose` channel) is a
//!   [`PoseSink`] too.
//! - [`Collect`]: every record in a `Vec` (tests and tools; it allocates as it grows).
//!
//! Writing a record allocates nothing: rows are formatted straight into the writer. A sink that
//! fails is counted and keeps being offered the next records (a full disk may clear, a closed
//! port may reopen); the first failure's message is kept for the end of the run. A sink never
//! stops the loop.
use std::fmt;
use std::io::{self, Write};

use super::{csv, tum};
use crate::hal::{self, ErrorKind, PoseRecord, PoseSink};

/// Most sinks one [`SinkSet`] holds.
pub const MAX_SINKS: usize = 8;

/// A file sink's write failure.
#[derive(Debug)]
pub struct SinkError {
    /// Which sink (`pose CSV`, `TUM trajectory`).
    pub sink: &'static str,
    /// The I/O error.
    pub error: io::Error,
}

impl fmt::Display for SinkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.sink, self.error)
    }
}

impl std::error::Error for SinkError {}

impl hal::Error for SinkError {
    fn kind(&self) -> ErrorKind {
        ErrorKind::Io
    }
}

/// A writer and the name its errors carry.
#[derive(Debug)]
struct Named<W: Write> {
    w: W,
    sink: &'static str,
}

impl<W: Write> Named<W> {
    fn err(&self, error: io::Error) -> SinkError {
        SinkError {
            sink: self.sink,
            error,
        }
    }

    fn finish(mut self) -> Result<W, SinkError> {
        match self.w.flush() {
            Ok(()) => Ok(self.w),
            Err(e) => Err(self.err(e)),
        }
    }
}

/// The pose CSV, header first (written by [`CsvSink::new`]).
#[derive(Debug)]
pub struct CsvSink<W: Write>(Named<W>);

impl<W: Write> CsvSink<W> {
    /// Writes the header to `w`.
    pub fn new(w: W) -> Result<Self, SinkError> {
        let mut n = Named {
            w,
            sink: "pose CSV",
        };
        match writeln!(n.w, "{}", csv::header()) {
            Ok(()) => Ok(CsvSink(n)),
            Err(e) => Err(n.err(e)),
        }
    }

    /// Flushes and hands the writer back.
    pub fn finish(self) -> Result<W, SinkError> {
        self.0.finish()
    }
}

impl<W: Write> PoseSink for CsvSink<W> {
    type Error = SinkError;

    fn send(&mut self, pose: &PoseRecord) -> Result<(), SinkError> {
        csv::write_row(&mut self.0.w, &csv::PoseRow::from(pose)).map_err(|e| self.0.err(e))
    }
}

/// The camera pose of every record that has one, as TUM lines.
#[derive(Debug)]
pub struct TumSink<W: Write>(Named<W>);

impl<W: Write> TumSink<W> {
    /// A sink writing to `w` (TUM has no header).
    pub fn new(w: W) -> Self {
        TumSink(Named {
            w,
            sink: "TUM trajectory",
        })
    }

    /// Flushes and hands the writer back.
    pub fn finish(self) -> Result<W, SinkError> {
        self.0.finish()
    }
}

impl<W: Write> PoseSink for TumSink<W> {
    type Error = SinkError;

    fn send(&mut self, pose: &PoseRecord) -> Result<(), SinkError> {
        let Some(c) = pose.camera else {
            return Ok(());
        };
        let (p, q) = (c.p_world_cam.map(f64::from), c.q_world_cam.map(f64::from));
        tum::write_pose(&mut self.0.w, pose.t_ns, p, q).map_err(|e| self.0.err(e))
    }
}

/// Every record, in order (allocates as it grows: for tests and tools, not the board).
#[derive(Clone, Debug, Default)]
pub struct Collect(pub Vec<PoseRecord>);

impl PoseSink for Collect {
    type Error = core::convert::Infallible;

    fn send(&mut self, pose: &PoseRecord) -> Result<(), Self::Error> {
        self.0.push(*pose);
        Ok(())
    }
}

/// A [`PoseSink`] of any error type, behind one object-safe face.
pub trait DynSink {
    /// Sends `pose`; the error as text (made only when it fails).
    fn send_record(&mut self, pose: &PoseRecord) -> Result<(), String>;
}

impl<S: PoseSink> DynSink for S
where
    S::Error: fmt::Display,
{
    fn send_record(&mut self, pose: &PoseRecord) -> Result<(), String> {
        self.send(pose).map_err(|e| e.to_string())
    }
}

/// How one sink of a set fared.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SinkStats {
    /// The sink's name, as given to [`SinkSet::add`].
    pub name: &'static str,
    /// Records it took.
    pub sent: u64,
    /// Records it failed on.
    pub failed: u64,
    /// The first failure's message.
    pub first_error: Option<String>,
}

/// The sinks of one run: each record goes to each of them, in the order they were added.
pub struct SinkSet<'a> {
    sinks: heapless::Vec<(&'a mut dyn DynSink, SinkStats), MAX_SINKS>,
}

impl Default for SinkSet<'_> {
    fn default() -> Self {
        SinkSet {
            sinks: heapless::Vec::new(),
        }
    }
}

impl fmt::Debug for SinkSet<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list()
            .entries(self.sinks.iter().map(|(_, s)| s))
            .finish()
    }
}

impl<'a> SinkSet<'a> {
    /// No sinks yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `sink` under `name`. Panics beyond [`MAX_SINKS`] (a start-up mistake).
    pub fn add(&mut self, name: &'static str, sink: &'a mut dyn DynSink) -> &mut Self {
        let stats = SinkStats {
            name,
            ..SinkStats::default()
        };
        if self.sinks.push((sink, stats)).is_err() {
            panic!("more than {MAX_SINKS} sinks");
        }
        self
    }

    /// Hands `pose` to every sink.
    pub fn send(&mut self, pose: &PoseRecord) {
        for (sink, stats) in &mut self.sinks {
            match sink.send_record(pose) {
                Ok(()) => stats.sent += 1,
                Err(e) => {
                    stats.failed += 1;
                    stats.first_error.get_or_insert(e);
                }
            }
        }
    }

    /// Each sink's tally, in the order added.
    pub fn stats(&self) -> impl Iterator<Item = &SinkStats> {
        self.sinks.iter().map(|(_, s)| s)
    }

    /// The first failure of any sink, as `name: message`.
    pub fn first_failure(&self) -> Option<String> {
        self.stats().find_map(|s| {
            s.first_error
                .as_ref()
                .map(|e| format!("{} ({} records failed): {e}", s.name, s.failed))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::{CameraPose, InvalidReason, TrackStatus};

    fn record(seq: u64, camera: bool) -> PoseRecord {
        PoseRecord {
            seq,
            t_ns: seq as i64 * 40_000_000 + 7,
            status: if camera {
                TrackStatus::Tracked
            } else {
                TrackStatus::Invalid(InvalidReason::SequenceGap)
            },
            joints_world: [[0.5, -0.25, 1.0]; 15],
            confidence: [1.0; 15],
            visibility: [1.0; 15],
            camera: camera.then_some(CameraPose {
                p_world_cam: [0.1, 0.2, 1.6],
                q_world_cam: [0.0, 0.0, 0.0, 1.0],
            }),
        }
    }

    /// A writer that fails every write.
    struct Broken;
    impl Write for Broken {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            Err(io::Error::other("disk full"))
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn every_record_reaches_every_sink_and_failures_are_counted() {
        let mut csv = CsvSink::new(Vec::new()).unwrap();
        let mut tum = TumSink::new(Vec::new());
        let mut all = Collect::default();
        let mut broken = TumSink::new(Broken);
        {
            let mut set = SinkSet::new();
            set.add("csv", &mut csv)
                .add("tum", &mut tum)
                .add("all", &mut all)
                .add("broken", &mut broken);
            for k in 0..3 {
                set.send(&record(k, k != 1));
            }
            let stats: Vec<_> = set.stats().cloned().collect();
            assert_eq!(stats[0].sent, 3);
            assert_eq!((stats[3].sent, stats[3].failed), (1, 2));
            let f = set.first_failure().unwrap();
            assert!(
                f.starts_with("broken (2 records failed)") && f.contains("disk full"),
                "{f}"
            );
        }
        let text = String::from_utf8(csv.finish().unwrap()).unwrap();
        let rows = csv::parse_pose_csv(&text, "x.csv").unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(
            rows[1].status,
            TrackStatus::Invalid(InvalidReason::SequenceGap)
        );
        let tum = String::from_utf8(tum.finish().unwrap()).unwrap();
        assert_eq!(
            tum,
            "0.000000007 0.10000000149011612 0.20000000298023224 1.600000023841858 0 0 0 1\n\
             0.080000007 0.10000000149011612 0.20000000298023224 1.600000023841858 0 0 0 1\n"
        );
        assert_eq!(all.0.len(), 3);
    }
}

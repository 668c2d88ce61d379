//! The one error type of recordings: what went wrong, where in the file, and its coarse kind.
use std::fmt;

use crate::ErrorKind;

/// An error writing or reading a recording.
///
/// It carries the coarse [`ErrorKind`] generic code acts on (through [`crate::Error`]), the byte
/// offset in the file where the damage was found (when the error is about file bytes), and a
/// message that names the record, channel or field. It is `Clone` so a reader can hand the same
/// damage report to every source that runs into it.
///
/// Kinds used: [`ErrorKind::Disconnected`] for a file that ends early (truncated: the writer did
/// not finish), [`ErrorKind::Corrupt`] for bytes that do not decode or fail a CRC,
/// [`ErrorKind::Unsupported`] for a valid MCAP file this build cannot read (compressed chunks, a
/// newer layout version), [`ErrorKind::Io`] for operating-system errors and [`ErrorKind::Other`]
/// for input the writer refuses (negative time, non-finite value, bad frame geometry).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordingError {
    kind: ErrorKind,
    offset: Option<u64>,
    message: String,
}

impl RecordingError {
    /// An error of `kind` with a message and no file offset.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        RecordingError {
            kind,
            offset: None,
            message: message.into(),
        }
    }

    /// An error of `kind` found at byte `offset` of the file.
    pub fn at(kind: ErrorKind, offset: u64, message: impl Into<String>) -> Self {
        RecordingError {
            kind,
            offset: Some(offset),
            message: message.into(),
        }
    }

    /// The coarse kind.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// Byte offset in the file where the damage was found, if the error is about file bytes.
    pub fn offset(&self) -> Option<u64> {
        self.offset
    }

    /// What went wrong, naming the record, channel or field (without the offset).
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The same error with `context` (a path, a phase) put in front of the message.
    pub fn context(mut self, context: impl fmt::Display) -> Self {
        self.message = format!("{context}: {}", self.message);
        self
    }

    pub(crate) fn io(what: impl fmt::Display, e: &std::io::Error) -> Self {
        RecordingError::new(ErrorKind::Io, format!("{what}: {e}"))
    }

    pub(crate) fn mcap(what: impl fmt::Display, e: mcap::McapError) -> Self {
        match e {
            mcap::McapError::Io(io) => Self::io(what, &io),
            other => RecordingError::new(ErrorKind::Other, format!("{what}: {other}")),
        }
    }
}

impl fmt::Display for RecordingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.offset {
            Some(off) => write!(f, "{} (at byte {off})", self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for RecordingError {}

impl crate::Error for RecordingError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

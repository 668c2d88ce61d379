//! The tracker's VO poses over UDP ([`crate::datagram`] is the format): a socket bound to
//! `HOST:PORT`, one datagram per pose. A datagram that does not parse or fails a check is
//! counted and dropped, never a panic; receiving allocates nothing (a fixed 2 KiB buffer, the
//! pose parsed in place).

use std::fmt;
use std::net::{ToSocketAddrs, UdpSocket};
use std::time::Duration;

use crate::datagram::{DatagramError, parse_vo};
use crate::{ErrorKind, VoPose};

/// A socket that could not be set up or read.
#[derive(Debug)]
pub struct UdpError {
    /// The address.
    pub addr: String,
    /// What went wrong.
    pub message: String,
    /// The coarse kind.
    pub kind: ErrorKind,
}

impl fmt::Display for UdpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "udp:{}: {}", self.addr, self.message)
    }
}

impl std::error::Error for UdpError {}

impl crate::Error for UdpError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

/// What the socket has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UdpCounters {
    /// Poses received and parsed.
    pub poses: u64,
    /// Datagrams dropped: not JSON of the datagram's shape.
    pub malformed: u64,
    /// Datagrams dropped: parsed but a check failed (non-finite, negative time, quaternion,
    /// state).
    pub rejected: u64,
    /// Datagrams longer than the buffer (dropped).
    pub oversized: u64,
}

/// What one [`UdpVo::recv`] got.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Recv {
    /// A pose.
    Pose(VoPose),
    /// A datagram was dropped, and why (also counted).
    Dropped(DatagramError),
    /// Nothing within the timeout.
    Timeout,
}

/// Bytes of the receive buffer: a datagram is about 120 bytes.
pub const DATAGRAM_MAX: usize = 2048;

/// The VO socket.
#[derive(Debug)]
pub struct UdpVo {
    socket: UdpSocket,
    addr: String,
    buf: [u8; DATAGRAM_MAX],
    counters: UdpCounters,
}

impl UdpVo {
    /// Binds `addr` (`HOST:PORT`, e.g. `127.0.0.1:5600`, `0.0.0.0:5600`); each receive waits at
    /// most `timeout`.
    pub fn bind(addr: &str, timeout: Duration) -> Result<UdpVo, UdpError> {
        let err = |kind, message: String| UdpError {
            addr: addr.to_string(),
            message,
            kind,
        };
        let sa = addr
            .to_socket_addrs()
            .map_err(|e| {
                err(
                    ErrorKind::Unsupported,
                    format!("not a HOST:PORT address: {e}"),
                )
            })?
            .next()
            .ok_or_else(|| {
                err(
                    ErrorKind::Unsupported,
                    "the host resolves to no address".into(),
                )
            })?;
        let socket =
            UdpSocket::bind(sa).map_err(|e| err(ErrorKind::Io, format!("cannot bind: {e}")))?;
        socket
            .set_read_timeout(Some(timeout.max(Duration::from_millis(1))))
            .map_err(|e| err(ErrorKind::Io, format!("cannot set the timeout: {e}")))?;
        // A deep kernel buffer (1 MiB, thousands of datagrams: seconds at 100 Hz) rides out a
        // capture thread that is descheduled for a while; the system may cap it lower.
        let _ = rustix::net::sockopt::set_socket_recv_buffer_size(&socket, 1 << 20);
        Ok(UdpVo {
            addr: socket
                .local_addr()
                .map_or(addr.to_string(), |a| a.to_string()),
            socket,
            buf: [0; DATAGRAM_MAX],
            counters: UdpCounters::default(),
        })
    }

    /// The address bound (with the port the system chose for port 0).
    pub fn local_addr(&self) -> &str {
        &self.addr
    }

    /// The tally.
    pub fn counters(&self) -> UdpCounters {
        self.counters
    }

    /// Waits for one datagram.
    pub fn recv(&mut self) -> Result<Recv, UdpError> {
        let n = match self.socket.recv(&mut self.buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                return Ok(Recv::Timeout);
            }
            Err(e) => {
                return Err(UdpError {
                    addr: self.addr.clone(),
                    message: format!("receive failed: {e}"),
                    kind: ErrorKind::Io,
                });
            }
        };
        if n == DATAGRAM_MAX {
            self.counters.oversized += 1;
            return Ok(Recv::Dropped(DatagramError::Json(
                "longer than the receive buffer",
            )));
        }
        match parse_vo(&self.buf[..n]) {
            Ok(v) => {
                self.counters.poses += 1;
                Ok(Recv::Pose(v))
            }
            Err(e @ DatagramError::Json(_)) => {
                self.counters.malformed += 1;
                Ok(Recv::Dropped(e))
            }
            Err(e) => {
                self.counters.rejected += 1;
                Ok(Recv::Dropped(e))
            }
        }
    }
}

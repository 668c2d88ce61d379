//! The VMC sender (`--vmc HOST:PORT` on `egopose run` and `egopose replay`): each record's
//! avatar frame ([`crate::avatar`]) as VMC bundles ([`crate::avatar::vmc`]) over UDP.
//!
//! - The target is resolved and the socket connected at start-up: an unresolvable host is an
//!   error then, naming it. The socket is non-blocking, so a send never stalls the loop: a
//!   send that fails (a closed port answers with ICMP, which the next send reports as
//!   "connection refused"; a full socket buffer) is counted in [`VmcStats`] and the frame is
//!   dropped. A receiver that comes back later gets the frames from then on. A lost receiver
//!   does not fail the run.
//! - The wearer's proportions are estimated from the tracked records
//!   ([`Avatar`]); the bones' rest offsets follow them.
//! - Invalid records send the pose they carry (the last valid one, held) with tracking 0; the
//!   head keeps the last camera orientation.
//! - `paced` (replay): each record is sent at its own time relative to the first, so a
//!   receiver sees the recording's pace; the loop waits for it. Live runs are paced by the
//!   camera.
//!
//! Nothing allocates per record: the bundles are fixed buffers, the socket sends from them.
use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use crate::avatar::Avatar;
use crate::avatar::vmc::Frame;
use crate::hal::{PoseRecord, PoseSink, TrackStatus};

/// How the sender fared.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct VmcStats {
    /// Records whose bundles all went out.
    pub frames: u64,
    /// Records with at least one failed send.
    pub failed: u64,
    /// The first failure.
    pub first_error: Option<String>,
    /// Times the published proportions changed (the avatar was rescaled).
    pub rescales: u32,
}

/// The VMC sender (module doc).
#[derive(Debug)]
pub struct VmcSink {
    socket: UdpSocket,
    target: SocketAddr,
    frame: Box<Frame>,
    avatar: Avatar,
    t0_ns: Option<i64>,
    paced: Option<Instant>,
    pace: bool,
    stats: VmcStats,
}

impl VmcSink {
    /// A sender to `target` (`HOST:PORT`); `pace` sends each record at its own time.
    pub fn new(target: &str, pace: bool) -> anyhow::Result<VmcSink> {
        use anyhow::Context;
        let addr = target
            .to_socket_addrs()
            .with_context(|| format!("VMC target {target:?}: cannot resolve it (HOST:PORT)"))?
            .next()
            .with_context(|| format!("VMC target {target:?}: no address"))?;
        let local: SocketAddr = if addr.is_ipv4() {
            "0.0.0.0:0".parse()?
        } else {
            "[::]:0".parse()?
        };
        let socket = UdpSocket::bind(local)
            .and_then(|s| s.connect(addr).map(|()| s))
            .and_then(|s| s.set_nonblocking(true).map(|()| s))
            .with_context(|| format!("VMC target {target:?} ({addr}): cannot open a socket"))?;
        Ok(VmcSink {
            socket,
            target: addr,
            frame: Box::default(),
            avatar: Avatar::default(),
            t0_ns: None,
            paced: None,
            pace,
            stats: VmcStats::default(),
        })
    }

    /// Where the frames go.
    pub fn target(&self) -> SocketAddr {
        self.target
    }

    /// The tally so far.
    pub fn stats(&self) -> &VmcStats {
        &self.stats
    }

    /// One line for the end of a run: target, frames sent and failed, rescales.
    pub fn summary(&self) -> String {
        let s = &self.stats;
        let mut line = format!(
            "VMC to {}: {} frames sent, {} failed, avatar rescaled {} times",
            self.target, s.frames, s.failed, s.rescales
        );
        if let Some(e) = &s.first_error {
            line += &format!(" (first failure: {e})");
        }
        line
    }

    fn wait_for(&mut self, t_ns: i64) {
        let t0 = *self.t0_ns.get_or_insert(t_ns);
        if !self.pace {
            return;
        }
        let start = *self.paced.get_or_insert_with(Instant::now);
        let due = start + Duration::from_nanos((t_ns - t0).max(0) as u64);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

impl PoseSink for VmcSink {
    type Error = core::convert::Infallible;

    /// Sends `pose`'s frame; failures are counted, never returned (module doc).
    fn send(&mut self, pose: &PoseRecord) -> Result<(), Self::Error> {
        self.wait_for(pose.t_ns);
        let (body, offsets) = self.avatar.pose(pose);
        self.stats.rescales = self.avatar.proportions().changes();
        let time_s = (pose.t_ns - self.t0_ns.unwrap_or(pose.t_ns)) as f32 * 1e-9;
        let tracking = !matches!(pose.status, TrackStatus::Invalid(_));
        self.frame.encode(&body, &offsets, time_s, tracking);
        let mut failed: Option<io::Error> = None;
        for d in self.frame.datagrams() {
            if let Err(e) = self.socket.send(d) {
                failed.get_or_insert(e);
            }
        }
        match failed {
            None => self.stats.frames += 1,
            Some(e) => {
                self.stats.failed += 1;
                if self.stats.first_error.is_none() {
                    self.stats.first_error = Some(format!("sending to {}: {e}", self.target));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::{CameraPose, InvalidReason};

    fn record(seq: u64, status: TrackStatus) -> PoseRecord {
        let mut j = crate::skeleton::MEAN3D_CAM;
        for p in &mut j {
            p[2] = 1.6 - p[2];
        }
        PoseRecord {
            seq,
            t_ns: seq as i64 * 40_000_000,
            status,
            joints_world: j,
            confidence: [0.9; 15],
            visibility: [1.0; 15],
            camera: Some(CameraPose {
                p_world_cam: [0.0, 0.0, 1.7],
                q_world_cam: [1.0, 0.0, 0.0, 0.0],
            }),
        }
    }

    #[test]
    fn frames_reach_a_receiver_and_a_closed_port_is_counted_not_fatal() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut tx = VmcSink::new(&rx.local_addr().unwrap().to_string(), false).unwrap();
        tx.send(&record(0, TrackStatus::Tracked)).unwrap();
        tx.send(&record(1, TrackStatus::Invalid(InvalidReason::BadFrame)))
            .unwrap();
        let mut buf = [0u8; 2048];
        let sizes: Vec<usize> = (0..4).map(|_| rx.recv(&mut buf).unwrap()).collect();
        assert_eq!(sizes, [996, 628, 996, 628]);
        assert_eq!(tx.stats().frames, 2);
        // The receiver goes away: sends fail (refused) and are counted; the sink goes on.
        let port = rx.local_addr().unwrap().port();
        drop(rx);
        let mut tx = VmcSink::new(&format!("127.0.0.1:{port}"), false).unwrap();
        for k in 0..5 {
            tx.send(&record(k, TrackStatus::Tracked)).unwrap();
        }
        let s = tx.stats();
        assert_eq!(s.frames + s.failed, 5);
        assert!(s.failed >= 1, "{s:?}");
        assert!(s.first_error.as_ref().unwrap().contains("refused"), "{s:?}");
    }

    #[test]
    fn an_unresolvable_target_is_an_error_naming_it() {
        let e = VmcSink::new("no-such-host.invalid:39539", false).unwrap_err();
        assert!(format!("{e:#}").contains("no-such-host.invalid"), "{e:#}");
        let e = VmcSink::new("127.0.0.1", false).unwrap_err();
        assert!(format!("{e:#}").contains("HOST:PORT"), "{e:#}");
    }
}

//! The VO socket against datagrams sent on 127.0.0.1, with garbage mixed in: every good pose
//! comes out in order, every bad datagram is counted and dropped, nothing panics.

use std::net::UdpSocket;
use std::time::Duration;

use egopose_hal::VoState;
use egopose_hal::datagram::DatagramError;
use egopose_hal::udp::{Recv, UdpVo};

#[test]
fn poses_arrive_and_garbage_is_counted_and_dropped() {
    let mut vo = UdpVo::bind("127.0.0.1:0", Duration::from_millis(500)).unwrap();
    let to = vo.local_addr().to_string();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut sent = 0;
    for k in 0..50i64 {
        let state = if k == 20 { "lost" } else { "tracking" };
        let good = format!(
            r#"{{"t_ns": {}, "p": [{}, 0.5, -1], "q": [0, 0, 0, 1], "map_id": {}, "state": "{state}"}}"#,
            1_000_000_000 + k * 10_000_000,
            k as f32 * 0.01,
            k / 25
        );
        tx.send_to(good.as_bytes(), &to).unwrap();
        sent += 1;
        if k % 10 == 3 {
            for junk in [
                &b"\x00\xff garbage"[..],
                br#"{"t_ns": 5}"#,
                br#"{"t_ns":1,"p":[0,0,0],"q":[0,0,0,5],"map_id":0,"state":"tracking"}"#,
                br#"{"t_ns":1,"p":[0,0,0],"q":[0,0,0,1],"map_id":0,"state":"maybe"}"#,
                &[b'{'; 3000][..],
            ] {
                tx.send_to(junk, &to).unwrap();
            }
        }
    }
    let mut poses = Vec::new();
    let mut dropped = Vec::new();
    loop {
        match vo.recv().unwrap() {
            Recv::Pose(p) => poses.push(p),
            Recv::Dropped(e) => dropped.push(e),
            Recv::Timeout => break,
        }
    }
    assert_eq!(poses.len(), sent, "every good datagram");
    assert!(poses.windows(2).all(|w| w[1].t_ns > w[0].t_ns), "in order");
    assert_eq!(poses[20].state, VoState::Lost);
    assert_eq!(
        (poses[30].map_id, poses[30].p_map_cam[0]),
        (1, 30.0 * 0.01f32)
    );
    let c = vo.counters();
    assert_eq!(c.poses, 50);
    assert_eq!(dropped.len(), 25);
    assert_eq!((c.malformed, c.rejected, c.oversized), (10, 10, 5));
    assert!(dropped.contains(&DatagramError::NotUnitQuaternion));
    assert!(dropped.contains(&DatagramError::UnknownState));
}

#[test]
fn bad_addresses_are_clear_errors() {
    let e = UdpVo::bind("not-an-address", Duration::from_millis(10)).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("udp:not-an-address: not a HOST:PORT address"),
        "{e}"
    );
    let taken = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let e = UdpVo::bind(&addr, Duration::from_millis(10)).unwrap_err();
    assert!(e.to_string().contains("cannot bind"), "{e}");
}

#[path = "../../tests/alloc_support/mod.rs"]
mod alloc_support;

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

/// Receiving and parsing a datagram allocates nothing (bad ones included).
#[test]
fn receiving_allocates_nothing() {
    let mut vo = UdpVo::bind("127.0.0.1:0", Duration::from_millis(500)).unwrap();
    // Resolved once: sending to a text address resolves it (and allocates) every time.
    let to: std::net::SocketAddr = vo.local_addr().parse().unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let good =
        br#"{"t_ns": 1, "p": [0, 0.5, -1], "q": [0, 0, 0, 1], "map_id": 0, "state": "tracking"}"#;
    let (got, allocs) = alloc_support::count(|| {
        let mut n = 0;
        for round in 0..30 {
            for k in 0..10 {
                let d: &[u8] = if (round + k) % 3 == 0 { b"junk" } else { good };
                tx.send_to(d, to).unwrap();
            }
            for _ in 0..10 {
                if let Recv::Pose(_) = vo.recv().unwrap() {
                    n += 1;
                }
            }
        }
        n
    });
    assert_eq!(got, 200);
    assert_eq!(allocs, 0);
}

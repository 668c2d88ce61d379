//! The documented Python sender (`docs/vo_sender.py`) against the VO socket: an outside
//! implementation of the datagram, every pose received and parsed.
use std::process::Command;
use std::time::Duration;

use egopose_hal::udp::{Recv, UdpVo};

#[test]
fn the_documented_python_sender_talks_to_the_socket() {
    let mut vo = UdpVo::bind("127.0.0.1:0", Duration::from_millis(2000)).unwrap();
    let port = vo.local_addr().rsplit(':').next().unwrap().to_string();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/vo_sender.py");
    let mut child = Command::new("python3")
        .args([script, &port, "40", "200"])
        .spawn()
        .expect("python3 runs the sender");
    let mut got = Vec::new();
    while got.len() < 40 {
        match vo.recv().unwrap() {
            Recv::Pose(p) => got.push(p),
            Recv::Dropped(e) => panic!("the sender's datagram was dropped: {e}"),
            Recv::Timeout => break,
        }
    }
    assert!(child.wait().unwrap().success());
    assert_eq!(got.len(), 40);
    assert!(got.windows(2).all(|w| w[1].t_ns > w[0].t_ns));
    let q = got[39].q_map_cam;
    assert!((q.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-5);
    assert_eq!(vo.counters().malformed + vo.counters().rejected, 0);
}

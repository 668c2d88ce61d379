//! The live capture path on this machine, against fake sources: `cargo bench --bench capture`.
//!
//! - **IIO at 1 kHz**: a fake device (a sysfs tree and a FIFO, the hal tests' builder) fed one
//!   scan per millisecond for 5 s; the capture thread pushes into the loop's queue, which the
//!   main thread drains every 40 ms as the loop does at 25 fps. Drops must be 0.
//! - **UDP at 100 Hz**: the tracker's datagrams sent on 127.0.0.1 for 5 s, the same way.
//! - **The loop's share**: what draining one frame period's worth of queued samples (40 IMU
//!   samples, 4 VO poses) costs the loop thread per frame (median, p99), the part of capture
//!   that runs on the loop (a V4L2 frame is lent from its mmap buffer without a copy; the
//!   dequeue itself needs a device and is not measured here).
//!
//! - **The avatar outputs**: one record through the VMC sender, the JSON-lines writer and the
//!   BVH writer, each (median, p99).
//!
//! A plain harness: the questions are counts and a distribution, not a mean.

#[path = "../hal/tests/support/iio_fake.rs"]
#[allow(dead_code)]
mod iio_fake;

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use egopose::device::live::{CaptureStats, IMU_QUEUE, Queued, VO_QUEUE, spawn_imu, spawn_vo};
use egopose::hal::iio::{IioConfig, IioDevice, IioImu};
use egopose::hal::udp::UdpVo;
use egopose::hal::{ImuSample, ImuSource, OdometrySource, Polled, VoPose};
use heapless::spsc::Queue;
use iio_fake::{SIX_AXIS_LE16, fake_device, tmp};

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn iio_at_1khz(seconds: u64) {
    let root = tmp("bench");
    let (dir, fifo) = fake_device(&root, "iio:device0", &SIX_AXIS_LE16, &[]);
    let n = seconds as i64 * 1000;
    let fifo2 = fifo.clone();
    let writer = std::thread::spawn(move || {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(&fifo2)
            .unwrap();
        let t0 = Instant::now();
        for k in 0..n {
            let mut s = [0u8; 24];
            s[16..].copy_from_slice(&(k * 1_000_000).to_le_bytes());
            f.write_all(&s).unwrap();
            let due = t0 + Duration::from_micros(k as u64 * 1000);
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
    });
    let cfg = IioConfig {
        sampling_hz: Some(1000.0),
        buffer_scans: 2048,
    };
    let imu = IioImu::new(
        vec![IioDevice::open(&dir, &fifo, &cfg).unwrap()],
        [0.0, 0.0, 0.0, 1.0],
    )
    .unwrap();
    let mut q: Box<Queue<ImuSample, IMU_QUEUE>> = Box::new(Queue::new());
    let stats = CaptureStats::default();
    let stop = AtomicBool::new(false);
    let (mut got, mut max_depth) = (0u64, 0u64);
    std::thread::scope(|s| {
        let (tx, rx) = q.split();
        spawn_imu(s, imu, tx, &stats, &stop);
        let mut src = Queued::new(rx, &stats);
        loop {
            std::thread::sleep(Duration::from_millis(40));
            max_depth = max_depth.max(stats.depth());
            let mut ended = false;
            loop {
                match src.poll_imu(i64::MAX).unwrap() {
                    Polled::Ready(_) => got += 1,
                    Polled::NotYet => break,
                    Polled::Ended => {
                        ended = true;
                        break;
                    }
                }
            }
            if ended {
                break;
            }
        }
        stop.store(true, Ordering::Relaxed);
    });
    writer.join().unwrap();
    println!(
        "IIO at 1 kHz for {seconds} s: {n} scans written, {got} through the queue, dropped {}, deepest queue {max_depth} of {}",
        stats.dropped.load(Ordering::Relaxed),
        IMU_QUEUE - 1
    );
    assert_eq!(got as i64, n);
}

fn udp_at_100hz(seconds: u64) {
    let vo = UdpVo::bind("127.0.0.1:0", Duration::from_millis(100)).unwrap();
    let to: std::net::SocketAddr = vo.local_addr().parse().unwrap();
    let n = seconds * 100;
    let sender = std::thread::spawn(move || {
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let t0 = Instant::now();
        for k in 0..n {
            let d = format!(
                r#"{{"t_ns": {}, "p": [0.1, 0.2, 0.3], "q": [0, 0, 0, 1], "map_id": 0, "state": "tracking"}}"#,
                k * 10_000_000
            );
            tx.send_to(d.as_bytes(), to).unwrap();
            let due = t0 + Duration::from_millis(k * 10);
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
    });
    let mut q: Box<Queue<VoPose, VO_QUEUE>> = Box::new(Queue::new());
    let stats = CaptureStats::default();
    let stop = AtomicBool::new(false);
    let mut got = 0u64;
    std::thread::scope(|s| {
        let (tx, rx) = q.split();
        spawn_vo(s, vo, tx, &stats, &stop);
        let mut src = Queued::new(rx, &stats);
        let t0 = Instant::now();
        while got < n && t0.elapsed() < Duration::from_secs(seconds + 2) {
            std::thread::sleep(Duration::from_millis(40));
            while let Polled::Ready(_) = src.poll_vo(i64::MAX).unwrap() {
                got += 1;
            }
        }
        stop.store(true, Ordering::Relaxed);
    });
    sender.join().unwrap();
    println!(
        "UDP at 100 Hz for {seconds} s: {n} datagrams sent, {got} through the queue, dropped {}, rejected {}",
        stats.dropped.load(Ordering::Relaxed),
        stats.rejected.load(Ordering::Relaxed)
    );
}

fn loop_share() {
    let mut iq: Box<Queue<ImuSample, IMU_QUEUE>> = Box::new(Queue::new());
    let mut vq: Box<Queue<VoPose, VO_QUEUE>> = Box::new(Queue::new());
    let (is, vs) = (CaptureStats::default(), CaptureStats::default());
    let (mut itx, irx) = iq.split();
    let (mut vtx, vrx) = vq.split();
    let (mut imu, mut vo) = (Queued::new(irx, &is), Queued::new(vrx, &vs));
    let s = ImuSample {
        t_ns: 0,
        gyro_rad_s: [0.0; 3],
        accel_m_s2: [0.0, 0.0, 9.8],
    };
    let v = VoPose {
        t_ns: 0,
        p_map_cam: [0.0; 3],
        q_map_cam: [0.0, 0.0, 0.0, 1.0],
        map_id: 0,
        state: egopose::hal::VoState::Tracking,
    };
    let mut us = Vec::with_capacity(2000);
    for _ in 0..2000 {
        for _ in 0..40 {
            itx.enqueue(s).unwrap();
            is.pushed.fetch_add(1, Ordering::Relaxed);
        }
        for _ in 0..4 {
            vtx.enqueue(v).unwrap();
            vs.pushed.fetch_add(1, Ordering::Relaxed);
        }
        let t0 = Instant::now();
        let mut n = 0;
        while let Polled::Ready(x) = imu.poll_imu(i64::MAX).unwrap() {
            std::hint::black_box(x);
            n += 1;
        }
        while let Polled::Ready(x) = vo.poll_vo(i64::MAX).unwrap() {
            std::hint::black_box(x);
            n += 1;
        }
        us.push(t0.elapsed().as_secs_f64() * 1e6);
        assert_eq!(n, 44);
    }
    println!(
        "the loop's share per frame (40 IMU samples + 4 VO poses from the queues): median {:.2} us, p99 {:.2} us",
        pct(&mut us, 0.5),
        pct(&mut us, 0.99)
    );
}

/// A walking record `k` (the camera above the body, looking down).
fn record(k: i64) -> egopose::hal::PoseRecord {
    use egopose::hal::{CameraPose, PoseRecord, TrackStatus};
    let mut joints = egopose::skeleton::MEAN3D_CAM;
    for p in &mut joints {
        p[2] = 1.6 - p[2];
    }
    // A little motion, so the rotations are not the same every record.
    joints[3][0] += 0.05 * (k as f32 * 0.1).sin();
    PoseRecord {
        seq: k as u64,
        t_ns: k * 40_000_000,
        status: TrackStatus::Tracked,
        joints_world: joints,
        confidence: [0.9; 15],
        visibility: [1.0; 15],
        camera: Some(CameraPose {
            p_world_cam: [0.0, 0.0, 1.7],
            q_world_cam: [1.0, 0.0, 0.0, 0.0],
        }),
    }
}

/// One output stage's time per record (median, p99 over 5,000 records), us; `between` runs
/// untimed after every 64th record.
fn per_record<S: egopose::hal::PoseSink>(sink: &mut S, mut between: impl FnMut()) -> (f64, f64) {
    let mut t = Vec::with_capacity(5000);
    for k in 0..5000i64 {
        let rec = record(k);
        let t0 = Instant::now();
        let _ = sink.send(&rec);
        t.push(t0.elapsed().as_secs_f64() * 1e6);
        if k % 64 == 0 {
            between();
        }
    }
    (pct(&mut t, 0.5), pct(&mut t, 0.99))
}

/// The avatar feed's output stages per record (target 0.2 ms each): VMC (bone rotations,
/// proportions, two OSC bundles encoded and sent to a socket on 127.0.0.1), JSON lines (one
/// object formatted and written to a file) and BVH (one motion line written to a file).
fn avatar_outputs() {
    use egopose::device::bvh::BvhSink;
    use egopose::device::jsonl::JsonlSink;
    use egopose::device::vmc::VmcSink;
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_nonblocking(true).unwrap();
    let mut vmc = VmcSink::new(&rx.local_addr().unwrap().to_string(), false).unwrap();
    let (m, p) = per_record(&mut vmc, || {
        // Keep the receiver's buffer from filling (a full one still takes the send).
        let mut buf = [0u8; 2048];
        while rx.recv(&mut buf).is_ok() {}
    });
    println!(
        "VMC output per record (rotations, bundles, 2 UDP sends): median {m:.1} us, p99 {p:.1} us; {}",
        vmc.summary()
    );
    let dir = std::env::temp_dir().join(format!("egopose-bench-out-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut jsonl = JsonlSink::new(dir.join("poses.jsonl").to_str().unwrap()).unwrap();
    let (m, p) = per_record(&mut jsonl, || ());
    jsonl.finish().unwrap();
    println!(
        "JSON lines per record (rotations, one object to a file): median {m:.1} us, p99 {p:.1} us"
    );
    let mut bvh = BvhSink::new(&dir.join("walk.bvh"), 40_000_000).unwrap();
    let (m, p) = per_record(&mut bvh, || ());
    bvh.finish().unwrap();
    println!(
        "BVH per record (rotations, Euler angles, one motion line to a file): median {m:.1} us, p99 {p:.1} us"
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let secs = if quick { 2 } else { 5 };
    loop_share();
    avatar_outputs();
    iio_at_1khz(secs);
    udp_at_100hz(secs);
}

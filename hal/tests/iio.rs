//! The IIO reader against fake sysfs trees and character devices (FIFOs) built here, in the
//! layouts of three real drivers (bmi160: one device; inv_icm42600: two big-endian devices;
//! st_lsm6dsx: two devices with per-channel scales) and broken ones. No IIO device exists on
//! the build machines; these trees follow the kernel's ABI documentation
//! (Documentation/ABI/testing/sysfs-bus-iio) and the drivers' channel tables.

use std::path::Path;
use std::time::Duration;

use egopose_hal::ErrorKind;
use egopose_hal::iio::{IioConfig, IioDevice, IioImu, Read};

mod support;
use support::iio_fake::{Ch, SIX_AXIS_LE16, fake_device, feed, tmp};

fn read_all(imu: &mut IioImu, out: &mut Vec<egopose_hal::ImuSample>) {
    loop {
        match imu.read(Duration::from_secs(5), |s| out.push(s)).unwrap() {
            Read::Data(_) => {}
            Read::Ended => return,
            Read::Timeout => panic!("the fake device stalled"),
        }
    }
}

const ID: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

/// bmi160: gyro (index 0-2) and accel (3-5) s16 little-endian, then the s64 timestamp; scales
/// shared by type. Scan: 12 bytes of samples, the timestamp aligned to 16, 24 in all.
#[test]
fn bmi160_one_device_little_endian_shared_scales() {
    let root = tmp("bmi160");
    let (dir, fifo) = fake_device(
        &root,
        "iio:device0",
        &[
            Ch("anglvel_x", 0, "le:s16/16>>0"),
            Ch("anglvel_y", 1, "le:s16/16>>0"),
            Ch("anglvel_z", 2, "le:s16/16>>0"),
            Ch("accel_x", 3, "le:s16/16>>0"),
            Ch("accel_y", 4, "le:s16/16>>0"),
            Ch("accel_z", 5, "le:s16/16>>0"),
            Ch("timestamp", 6, "le:s64/64>>0"),
            Ch("temp", 7, "le:s16/16>>0"),
        ],
        &[
            ("in_anglvel_scale", "0.001065264\n"),
            ("in_accel_scale", "0.000598\n"),
        ],
    );
    let scans: Vec<Vec<u8>> = (0..100i64)
        .map(|k| {
            let mut s = Vec::new();
            for v in [100i16, -200, 300, 0, 0, 16384] {
                s.extend_from_slice(&v.to_le_bytes());
            }
            s.extend_from_slice(&[0u8; 4]); // alignment of the timestamp
            s.extend_from_slice(&(1_000_000_000 + k * 1_000_000).to_le_bytes());
            s
        })
        .collect();
    let w = feed(&fifo, scans);
    let cfg = IioConfig {
        sampling_hz: Some(1000.0),
        buffer_scans: 512,
    };
    let dev = IioDevice::open(&dir, &fifo, &cfg).unwrap();
    assert_eq!(dev.layout().size, 24);
    // What the reader set up.
    let read = |f: &str| {
        std::fs::read_to_string(dir.join(f))
            .unwrap()
            .trim()
            .to_string()
    };
    assert_eq!(read("current_timestamp_clock"), "monotonic");
    assert_eq!(read("buffer/enable"), "1");
    assert_eq!(read("buffer/length"), "512");
    assert_eq!(read("sampling_frequency"), "1000");
    assert_eq!(
        read("scan_elements/in_temp_en"),
        "0",
        "channels it does not use are off"
    );
    assert_eq!(read("scan_elements/in_accel_z_en"), "1");
    let mut imu = IioImu::new(vec![dev], ID).unwrap();
    let mut got = Vec::new();
    read_all(&mut imu, &mut got);
    w.join().unwrap();
    assert_eq!(got.len(), 100);
    let s = got[3];
    assert_eq!(s.t_ns, 1_003_000_000);
    assert!((s.gyro_rad_s[1] - (-200.0 * 0.001065264) as f32).abs() < 1e-6);
    assert!((s.accel_m_s2[2] - 16384.0 * 0.000598).abs() < 1e-4);
    assert_eq!(imu.devices()[0].counters().gaps, 0);
    drop(imu);
    assert_eq!(
        read("buffer/enable"),
        "0",
        "dropping the device stops its buffer"
    );
}

/// inv_icm42600: an accelerometer and a gyro device, big-endian s16 x, y, z and temperature,
/// then the timestamp at 8; merged into samples at the gyro's times, through a mount rotation.
#[test]
fn icm42600_two_big_endian_devices_merge_by_time() {
    let root = tmp("icm42600");
    let chans = |ty: &'static str| -> Vec<Ch> {
        let n =
            |a: &'static str| -> &'static str { Box::leak(format!("{ty}_{a}").into_boxed_str()) };
        vec![
            Ch(n("x"), 0, "be:s16/16>>0"),
            Ch(n("y"), 1, "be:s16/16>>0"),
            Ch(n("z"), 2, "be:s16/16>>0"),
            Ch("temp", 3, "be:s16/16>>0"),
            Ch("timestamp", 4, "le:s64/64>>0"),
        ]
    };
    let (adir, afifo) = fake_device(
        &root,
        "iio:device1",
        &chans("accel"),
        &[("in_accel_scale", "0.0047856\n")],
    );
    let (gdir, gfifo) = fake_device(
        &root,
        "iio:device2",
        &chans("anglvel"),
        &[("in_anglvel_scale", "0.0010652\n")],
    );
    // Accel at 500 Hz (t = 0, 2, 4 ... ms), gyro at 1 kHz offset by 0.5 ms.
    // The temperature is not enabled, so a scan is x, y, z, padding to 8, the timestamp.
    let scan = |v: [i16; 3], t: i64| {
        let mut s = Vec::new();
        for x in v {
            s.extend_from_slice(&x.to_be_bytes());
        }
        s.extend_from_slice(&[0u8; 2]);
        s.extend_from_slice(&t.to_le_bytes());
        s
    };
    let base = 5_000_000_000i64;
    let a: Vec<Vec<u8>> = (0..50)
        .map(|k| scan([0, 0, (k * 10) as i16], base + k * 2_000_000))
        .collect();
    let g: Vec<Vec<u8>> = (0..90)
        .map(|k| scan([k as i16, 0, 0], base + 500_000 + k * 1_000_000))
        .collect();
    let (wa, wg) = (feed(&afifo, a), feed(&gfifo, g));
    let cfg = IioConfig::default();
    let acc = IioDevice::open(&adir, &afifo, &cfg).unwrap();
    let gyr = IioDevice::open(&gdir, &gfifo, &cfg).unwrap();
    assert_eq!((acc.layout().size, gyr.layout().size), (16, 16));
    // Mount: 180 deg about x (y and z flip).
    let mut imu = IioImu::new(vec![acc, gyr], [1.0, 0.0, 0.0, 0.0]).unwrap();
    let mut got = Vec::new();
    read_all(&mut imu, &mut got);
    wa.join().unwrap();
    wg.join().unwrap();
    // Every gyro scan (the last at 89.5 ms, before the last accelerometer scan at 98 ms) comes
    // out at its own time.
    assert_eq!(got.len(), 90);
    assert!(got.windows(2).all(|w| w[1].t_ns > w[0].t_ns));
    let s = got[11]; // gyro k = 11 at 11.5 ms: accel z interpolated between 10 ms (50) and 12 ms (60)
    assert_eq!(s.t_ns, base + 11_500_000);
    assert!((s.gyro_rad_s[0] - 11.0 * 0.0010652).abs() < 1e-6);
    assert!(
        (s.accel_m_s2[2] - -(57.5 * 0.0047856) as f32).abs() < 1e-5,
        "{}",
        s.accel_m_s2[2]
    );
}

/// st_lsm6dsx: two devices, little-endian, a scale file per channel and an offset.
#[test]
fn lsm6dsx_per_channel_scales_and_offsets() {
    let root = tmp("lsm6dsx");
    let (dir, fifo) = fake_device(
        &root,
        "iio:device3",
        &[
            Ch("accel_x", 0, "le:s16/16>>0"),
            Ch("accel_y", 1, "le:s16/16>>0"),
            Ch("accel_z", 2, "le:s16/16>>0"),
            Ch("timestamp", 3, "le:s64/64>>0"),
        ],
        &[
            ("in_accel_x_scale", "0.001\n"),
            ("in_accel_y_scale", "0.002\n"),
            ("in_accel_z_scale", "0.004\n"),
            ("in_accel_offset", "10\n"),
        ],
    );
    let (gdir, gfifo) = fake_device(
        &root,
        "iio:device4",
        &[
            Ch("anglvel_x", 0, "le:s16/16>>0"),
            Ch("anglvel_y", 1, "le:s16/16>>0"),
            Ch("anglvel_z", 2, "le:s16/16>>0"),
            Ch("timestamp", 3, "le:s64/64>>0"),
        ],
        &[("in_anglvel_scale", "0.01\n")],
    );
    let scan = |v: [i16; 3], t: i64| {
        let mut s = Vec::new();
        for x in v {
            s.extend_from_slice(&x.to_le_bytes());
        }
        s.extend_from_slice(&[0u8; 2]);
        s.extend_from_slice(&t.to_le_bytes());
        s
    };
    let wa = feed(
        &fifo,
        vec![scan([90, 90, 90], 100), scan([90, 90, 90], 200)],
    );
    let wg = feed(&gfifo, vec![scan([1, 2, 3], 150)]);
    let cfg = IioConfig {
        sampling_hz: None,
        buffer_scans: 64,
    };
    let mut imu = IioImu::new(
        vec![
            IioDevice::open(&dir, &fifo, &cfg).unwrap(),
            IioDevice::open(&gdir, &gfifo, &cfg).unwrap(),
        ],
        ID,
    )
    .unwrap();
    let mut got = Vec::new();
    read_all(&mut imu, &mut got);
    wa.join().unwrap();
    wg.join().unwrap();
    assert_eq!(
        got.len(),
        1,
        "the gyro scan at 150, between the accelerometer's at 100 and 200"
    );
    assert_eq!(got[0].accel_m_s2, [0.1, 0.2, 0.4]);
    assert_eq!(got[0].gyro_rad_s, [0.01, 0.02, 0.03]);
}

/// A short read keeps its partial scan; a timestamp that goes back is dropped and a jump is
/// counted as a gap (an overflowed kernel buffer).
#[test]
fn partial_scans_out_of_order_and_gaps() {
    let root = tmp("faults");
    let (dir, fifo) = fake_device(&root, "iio:device5", &SIX_AXIS_LE16, &[]);
    let scan = |t: i64| {
        let mut s = vec![0u8; 16];
        s.extend_from_slice(&t.to_le_bytes());
        s
    };
    // 1 kHz: 0, 1, 2 ms, back to 1.5 ms (dropped), then a jump to 10 ms (a gap).
    let mut bytes: Vec<u8> = [0, 1_000_000, 2_000_000, 1_500_000, 10_000_000]
        .iter()
        .flat_map(|t| scan(*t))
        .collect();
    // Split one scan across two writes.
    let tail = bytes.split_off(24 * 2 + 7);
    let fifo2 = fifo.clone();
    let w = std::thread::spawn(move || {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(&fifo2)
            .unwrap();
        f.write_all(&bytes).unwrap();
        f.flush().unwrap();
        std::thread::sleep(Duration::from_millis(50));
        f.write_all(&tail).unwrap();
    });
    let cfg = IioConfig {
        sampling_hz: Some(1000.0),
        buffer_scans: 64,
    };
    let mut imu = IioImu::new(vec![IioDevice::open(&dir, &fifo, &cfg).unwrap()], ID).unwrap();
    let mut got = Vec::new();
    read_all(&mut imu, &mut got);
    w.join().unwrap();
    let times: Vec<i64> = got.iter().map(|s| s.t_ns).collect();
    assert_eq!(times, [0, 1_000_000, 2_000_000, 10_000_000]);
    let c = imu.devices()[0].counters();
    assert_eq!((c.scans, c.out_of_order, c.gaps), (4, 1, 1));
    assert!(c.short_reads >= 1);
}

#[test]
fn broken_devices_are_clear_errors_naming_the_file() {
    let root = tmp("broken");
    let cfg = IioConfig::default();
    let open = |chans: &[Ch], files: &[(&str, &str)], name: &str| {
        let (dir, fifo) = fake_device(&root, name, chans, files);
        IioDevice::open(&dir, &fifo, &cfg).unwrap_err()
    };
    let ts = Ch("timestamp", 3, "le:s64/64>>0");
    // accel_y missing.
    let e = open(
        &[
            Ch("accel_x", 0, "le:s16/16>>0"),
            Ch("accel_z", 2, "le:s16/16>>0"),
            Ch("timestamp", 3, "le:s64/64>>0"),
        ],
        &[],
        "no-y",
    );
    assert_eq!(e.kind, ErrorKind::Unsupported);
    assert!(
        e.to_string()
            .contains("in_accel_y_en: channel accel_y missing"),
        "{e}"
    );
    // A type that does not parse.
    let e = open(
        &[
            Ch("accel_x", 0, "le:s16/16>>0"),
            Ch("accel_y", 1, "le:s16"),
            Ch("accel_z", 2, "le:s16/16>>0"),
            ts,
        ],
        &[],
        "bad-type",
    );
    assert!(
        e.to_string()
            .contains("in_accel_y_type: \"le:s16\" is not an IIO scan type"),
        "{e}"
    );
    // No timestamp.
    let e = open(
        &[
            Ch("accel_x", 0, "le:s16/16>>0"),
            Ch("accel_y", 1, "le:s16/16>>0"),
            Ch("accel_z", 2, "le:s16/16>>0"),
        ],
        &[],
        "no-ts",
    );
    assert!(e.to_string().contains("no timestamp channel"), "{e}");
    // A scale that is not a number.
    let e = open(
        &[
            Ch("accel_x", 0, "le:s16/16>>0"),
            Ch("accel_y", 1, "le:s16/16>>0"),
            Ch("accel_z", 2, "le:s16/16>>0"),
            Ch("timestamp", 3, "le:s64/64>>0"),
        ],
        &[("in_accel_scale", "fast\n")],
        "bad-scale",
    );
    assert!(
        e.to_string()
            .contains("in_accel_scale: \"fast\" is not a number"),
        "{e}"
    );
    // Not an IIO buffer device at all.
    let e = IioDevice::open(&root, Path::new("/nonexistent"), &cfg).unwrap_err();
    assert!(e.to_string().contains("scan_elements"), "{e}");
    // Only an accelerometer: not an IMU.
    let (dir, fifo) = fake_device(
        &root,
        "accel-only",
        &[
            Ch("accel_x", 0, "le:s16/16>>0"),
            Ch("accel_y", 1, "le:s16/16>>0"),
            Ch("accel_z", 2, "le:s16/16>>0"),
            Ch("timestamp", 3, "le:s64/64>>0"),
        ],
        &[],
    );
    let w = feed(&fifo, vec![]);
    let d = IioDevice::open(&dir, &fifo, &cfg).unwrap();
    let e = IioImu::new(vec![d], ID).unwrap_err();
    assert!(
        e.to_string()
            .contains("need one device with accel and anglvel"),
        "{e}"
    );
    w.join().unwrap();
}

#[path = "../../tests/alloc_support/mod.rs"]
mod alloc_support;

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

/// Reading scans allocates nothing after the device is open: 2,000 scans at 1 kHz's worth of
/// data through the character device, counted on the reading thread.
#[test]
fn reading_scans_allocates_nothing() {
    let root = tmp("alloc");
    let (dir, fifo) = fake_device(&root, "iio:device7", &SIX_AXIS_LE16, &[]);
    let scans: Vec<Vec<u8>> = (0..2000i64)
        .map(|k| {
            let mut s = vec![1u8; 16];
            s.extend_from_slice(&(k * 1_000_000).to_le_bytes());
            s
        })
        .collect();
    let w = feed(&fifo, scans);
    let cfg = IioConfig {
        sampling_hz: Some(1000.0),
        buffer_scans: 64,
    };
    let mut imu = IioImu::new(vec![IioDevice::open(&dir, &fifo, &cfg).unwrap()], ID).unwrap();
    let mut n = 0usize;
    // Warm up with the first read, then count.
    imu.read(Duration::from_secs(5), |_| n += 1).unwrap();
    let (r, allocs) = alloc_support::count(|| {
        loop {
            match imu.read(Duration::from_secs(5), |_| n += 1).unwrap() {
                Read::Ended => break,
                Read::Timeout => panic!("stalled"),
                Read::Data(_) => {}
            }
        }
        n
    });
    w.join().unwrap();
    assert_eq!(r, 2000);
    assert_eq!(allocs, 0, "allocations while reading {r} scans");
}

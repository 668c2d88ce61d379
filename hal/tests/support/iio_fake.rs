//! Fake IIO devices: a sysfs directory tree and a FIFO as the character device, the layouts of
//! the kernel's ABI (Documentation/ABI/testing/sysfs-bus-iio).

use std::path::{Path, PathBuf};

/// A fresh directory under the target's temp dir.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("egopose-iio-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One channel of a fake device: name, index, type.
pub struct Ch(pub &'static str, pub u32, pub &'static str);

/// The common layout: gyro then accelerometer as little-endian s16, then the s64 timestamp
/// (12 bytes of samples, the timestamp aligned to 16: 24 bytes a scan).
pub const SIX_AXIS_LE16: [Ch; 7] = [
    Ch("anglvel_x", 0, "le:s16/16>>0"),
    Ch("anglvel_y", 1, "le:s16/16>>0"),
    Ch("anglvel_z", 2, "le:s16/16>>0"),
    Ch("accel_x", 3, "le:s16/16>>0"),
    Ch("accel_y", 4, "le:s16/16>>0"),
    Ch("accel_z", 5, "le:s16/16>>0"),
    Ch("timestamp", 6, "le:s64/64>>0"),
];

/// Writes a fake device directory: `scan_elements/in_<ch>_{en,index,type}`, the files the
/// reader writes (`buffer/{enable,length}`, `current_timestamp_clock`, `sampling_frequency`),
/// the given scale files, and a FIFO as its character device. Returns (dir, fifo).
pub fn fake_device(
    root: &Path,
    name: &str,
    chans: &[Ch],
    files: &[(&str, &str)],
) -> (PathBuf, PathBuf) {
    let dir = root.join(name);
    std::fs::create_dir_all(dir.join("scan_elements")).unwrap();
    std::fs::create_dir_all(dir.join("buffer")).unwrap();
    for c in chans {
        let s = dir.join("scan_elements");
        std::fs::write(s.join(format!("in_{}_en", c.0)), "0\n").unwrap();
        std::fs::write(s.join(format!("in_{}_index", c.0)), format!("{}\n", c.1)).unwrap();
        std::fs::write(s.join(format!("in_{}_type", c.0)), format!("{}\n", c.2)).unwrap();
    }
    for (f, v) in [
        ("buffer/enable", "0\n"),
        ("buffer/length", "0\n"),
        ("current_timestamp_clock", "realtime\n"),
        ("sampling_frequency", "100\n"),
    ]
    .iter()
    .chain(files)
    {
        std::fs::write(dir.join(f), v).unwrap();
    }
    let fifo = root.join(format!("{name}.fifo"));
    rustix::fs::mkfifoat(
        rustix::fs::CWD,
        &fifo,
        rustix::fs::Mode::from_raw_mode(0o600),
    )
    .unwrap();
    (dir, fifo)
}

/// Writes `scans` into the FIFO from a thread (opening it blocks until the reader opens).
pub fn feed(fifo: &Path, scans: Vec<Vec<u8>>) -> std::thread::JoinHandle<()> {
    let fifo = fifo.to_path_buf();
    std::thread::spawn(move || {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
        for s in scans {
            f.write_all(&s).unwrap();
        }
    })
}

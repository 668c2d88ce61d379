//! Linux IIO buffered capture of an IMU, in pure Rust through sysfs and the character device.
//!
//! A device directory (`/sys/bus/iio/devices/iio:deviceN`) describes its scan in
//! `scan_elements/`: per channel `in_<ch>_en`, `in_<ch>_index` and `in_<ch>_type`
//! (`le:s16/16>>0`: byte order, sign, bits, storage bits, an optional `X<repeat>`, shift). The
//! character device (`/dev/iio:deviceN`) then delivers whole scans: the enabled channels in
//! index order, each aligned to its own storage size, the scan padded to its largest element.
//!
//! [`IioDevice::open`] enables the accelerometer (`accel_x/y/z`), gyro (`anglvel_x/y/z`) and
//! `timestamp` channels it finds (and disables the others), sets `current_timestamp_clock` to
//! `monotonic` (so scan times share the clock of the camera and the tracker), the sampling
//! frequency and `buffer/length`, and enables the buffer; dropping it disables the buffer. Raw
//! values become SI units as the IIO ABI defines them: `(raw + offset) · scale`, with `scale`
//! and `offset` per channel (`in_accel_x_scale`) or shared by type (`in_accel_scale`), accel in
//! m/s², angular rate in rad/s, timestamps in ns.
//!
//! [`IioImu`] turns one device (a combined IMU, e.g. bmi160) or two (drivers that split the
//! accelerometer and the gyro into two devices, e.g. inv_icm42600 and st_lsm6dsx) into
//! [`ImuSample`]s in the IMU frame: the mount rotation of the configuration applied, the two
//! devices merged by time (each gyro scan gets the accelerometer linearly interpolated at its
//! time, so a sample waits for the first accelerometer scan after it).
//!
//! Faults: a missing channel, a `*_type` that does not parse, a file that cannot be written is
//! an [`IioError`] at start-up naming the file; at run time a read error is an error, a short
//! read keeps its partial scan for the next read, and a scan whose timestamp does not advance
//! or jumps (the kernel buffer overflowed and dropped scans) is counted in [`IioCounters`]. A
//! non-finite or implausible value never comes out of the decoder: raw integers times finite
//! scales.

use std::fmt;
use std::fs::File;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use rustix::event::{PollFd, PollFlags};

use crate::{ErrorKind, ImuSample};

/// The storage format of one scan element (`*_type`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScanType {
    /// Big-endian storage.
    pub big_endian: bool,
    /// Two's-complement signed value.
    pub signed: bool,
    /// Bits of the value.
    pub bits: u8,
    /// Bits of storage (8, 16, 32 or 64).
    pub storage_bits: u8,
    /// Repeat count (`X<n>`, 1 without it).
    pub repeat: u8,
    /// Right shift applied to the stored word before masking.
    pub shift: u8,
}

impl ScanType {
    /// Parses the kernel's `[be|le]:[s|u]<bits>/<storagebits>[X<repeat>]>><shift>`.
    pub fn parse(text: &str) -> Result<ScanType, String> {
        let t = text.trim();
        let err = |why: &str| format!("{t:?} is not an IIO scan type ({why})");
        let (endian, rest) = t.split_once(':').ok_or_else(|| err("no ':'"))?;
        let big_endian = match endian {
            "be" => true,
            "le" => false,
            _ => return Err(err("byte order is not be or le")),
        };
        let mut chars = rest.chars();
        let signed = match chars.next() {
            Some('s') => true,
            Some('u') => false,
            _ => return Err(err("sign is not s or u")),
        };
        let rest = chars.as_str();
        let (sizes, shift) = rest.split_once(">>").ok_or_else(|| err("no '>>'"))?;
        let (bits, storage) = sizes.split_once('/').ok_or_else(|| err("no '/'"))?;
        let (storage, repeat) = match storage.split_once('X') {
            Some((s, r)) => (s, r),
            None => (storage, "1"),
        };
        let num = |s: &str, what: &str| s.parse::<u8>().map_err(|_| err(what));
        let ty = ScanType {
            big_endian,
            signed,
            bits: num(bits, "bits")?,
            storage_bits: num(storage, "storage bits")?,
            repeat: num(repeat, "repeat")?,
            shift: num(shift, "shift")?,
        };
        if ![8, 16, 32, 64].contains(&ty.storage_bits) {
            return Err(err("storage bits are not 8, 16, 32 or 64"));
        }
        if ty.bits == 0 || ty.bits > ty.storage_bits || ty.shift >= ty.storage_bits {
            return Err(err("bits or shift do not fit the storage"));
        }
        if ty.repeat == 0 {
            return Err(err("repeat 0"));
        }
        Ok(ty)
    }

    /// Bytes of one stored value.
    pub const fn bytes(&self) -> usize {
        self.storage_bits as usize / 8
    }

    /// The value stored in `b` (exactly [`ScanType::bytes`] long): shifted, masked to `bits`,
    /// sign-extended when signed.
    pub fn decode(&self, b: &[u8]) -> i64 {
        let mut word = 0u64;
        for i in 0..self.bytes() {
            let byte = if self.big_endian {
                b[i]
            } else {
                b[self.bytes() - 1 - i]
            };
            word = (word << 8) | byte as u64;
        }
        let v = word >> self.shift;
        let bits = self.bits as u32;
        let masked = if bits == 64 {
            v
        } else {
            v & ((1u64 << bits) - 1)
        };
        if self.signed && bits < 64 && masked >> (bits - 1) & 1 == 1 {
            (masked | !((1u64 << bits) - 1)) as i64
        } else {
            masked as i64
        }
    }
}

/// Why an IIO device could not be used.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IioError {
    /// The file or device.
    pub path: String,
    /// What is wrong.
    pub message: String,
    /// The coarse kind.
    pub kind: ErrorKind,
}

impl IioError {
    fn new(path: &Path, kind: ErrorKind, message: impl Into<String>) -> IioError {
        IioError {
            path: path.display().to_string(),
            message: message.into(),
            kind,
        }
    }
}

impl fmt::Display for IioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path, self.message)
    }
}

impl std::error::Error for IioError {}

impl crate::Error for IioError {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

fn read_text(path: &Path) -> Result<String, IioError> {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .map_err(|e| IioError::new(path, ErrorKind::Io, format!("cannot read: {e}")))
}

fn write_text(path: &Path, value: &str) -> Result<(), IioError> {
    std::fs::write(path, value)
        .map_err(|e| IioError::new(path, ErrorKind::Io, format!("cannot write {value:?}: {e}")))
}

/// What one scan element stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Accelerometer axis 0..3.
    Accel(usize),
    /// Gyro axis 0..3.
    Gyro(usize),
    /// The scan's timestamp.
    Timestamp,
}

/// One enabled scan element.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// The element's name (`accel_x`).
    pub name: String,
    /// What it stands for.
    pub role: Role,
    /// Its `in_<name>_index`.
    pub index: u32,
    /// Its storage.
    pub ty: ScanType,
    /// Its byte offset in a scan.
    pub offset_in_scan: usize,
    /// `(raw + offset) · scale` gives SI units (1 and 0 for the timestamp).
    pub scale: f64,
    /// See [`Channel::scale`].
    pub offset: f64,
}

/// The layout of one device's scans.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanLayout {
    /// The enabled elements, in index order.
    pub channels: Vec<Channel>,
    /// Bytes of one scan.
    pub size: usize,
}

/// One decoded scan: its time and whichever of the two vectors the device has.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scan {
    /// The scan's timestamp, ns.
    pub t_ns: i64,
    /// Specific force, sensor axes, m/s².
    pub accel: Option<[f64; 3]>,
    /// Angular rate, sensor axes, rad/s.
    pub gyro: Option<[f64; 3]>,
}

const AXES: [&str; 3] = ["x", "y", "z"];

impl ScanLayout {
    /// Orders `channels` by index and places them in the scan: each element aligned to its
    /// storage size, the scan padded to the largest one (the kernel's rule).
    pub fn place(mut channels: Vec<Channel>) -> ScanLayout {
        channels.sort_by_key(|c| c.index);
        let mut at = 0usize;
        let mut largest = 1usize;
        for c in &mut channels {
            let n = c.ty.bytes();
            at = at.div_ceil(n) * n;
            c.offset_in_scan = at;
            at += n * c.ty.repeat as usize;
            largest = largest.max(n);
        }
        let size = at.div_ceil(largest) * largest;
        ScanLayout { channels, size }
    }

    /// Decodes one scan (`size` bytes).
    pub fn decode(&self, scan: &[u8]) -> Scan {
        let mut out = Scan {
            t_ns: 0,
            accel: None,
            gyro: None,
        };
        for c in &self.channels {
            let raw =
                c.ty.decode(&scan[c.offset_in_scan..c.offset_in_scan + c.ty.bytes()]);
            let v = (raw as f64 + c.offset) * c.scale;
            match c.role {
                Role::Timestamp => out.t_ns = raw,
                Role::Accel(k) => out.accel.get_or_insert([0.0; 3])[k] = v,
                Role::Gyro(k) => out.gyro.get_or_insert([0.0; 3])[k] = v,
            }
        }
        out
    }
}

/// What to ask of a device.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IioConfig {
    /// Sampling frequency to set, Hz (`None`: leave the device's).
    pub sampling_hz: Option<f64>,
    /// `buffer/length`, scans the kernel holds before it drops the oldest.
    pub buffer_scans: u32,
}

impl Default for IioConfig {
    fn default() -> Self {
        IioConfig {
            sampling_hz: Some(1000.0),
            buffer_scans: 2048,
        }
    }
}

/// What a device's stream has shown.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IioCounters {
    /// Scans decoded.
    pub scans: u64,
    /// Reads that ended inside a scan (the rest came with the next read).
    pub short_reads: u64,
    /// Scans whose timestamp did not advance (dropped).
    pub out_of_order: u64,
    /// Steps between scans longer than 1.5 nominal periods (the kernel buffer overflowed and
    /// dropped scans, or the sensor stalled).
    pub gaps: u64,
}

/// One IIO device, set up for buffered capture (module doc).
#[derive(Debug)]
pub struct IioDevice {
    dir: PathBuf,
    dev: PathBuf,
    layout: ScanLayout,
    file: File,
    buf: Vec<u8>,
    filled: usize,
    period_ns: Option<i64>,
    last_t_ns: Option<i64>,
    counters: IioCounters,
}

/// The `scale` / `offset` of channel `name` of type `ty`: per channel, else shared, else the
/// default.
fn channel_value(
    dir: &Path,
    ty: &str,
    name: &str,
    what: &str,
    default: f64,
) -> Result<f64, IioError> {
    for file in [format!("in_{name}_{what}"), format!("in_{ty}_{what}")] {
        let p = dir.join(&file);
        if p.exists() {
            let text = read_text(&p)?;
            return text
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    IioError::new(
                        &p,
                        ErrorKind::Unsupported,
                        format!("{text:?} is not a number"),
                    )
                });
        }
    }
    Ok(default)
}

impl IioDevice {
    /// Sets up the device at `dir` (its sysfs directory) and opens `dev` (its character
    /// device): module doc.
    pub fn open(dir: &Path, dev: &Path, cfg: &IioConfig) -> Result<IioDevice, IioError> {
        let scan_dir = dir.join("scan_elements");
        if !scan_dir.is_dir() {
            return Err(IioError::new(
                &scan_dir,
                ErrorKind::Unsupported,
                "no scan_elements directory: not an IIO device with a buffer",
            ));
        }
        let buffer_dir = [dir.join("buffer0"), dir.join("buffer")]
            .into_iter()
            .find(|d| d.join("enable").exists())
            .ok_or_else(|| {
                IioError::new(
                    &dir.join("buffer"),
                    ErrorKind::Unsupported,
                    "no buffer/enable",
                )
            })?;
        // Reconfigure from a stopped buffer.
        write_text(&buffer_dir.join("enable"), "0")?;
        let mut names: Vec<String> = std::fs::read_dir(&scan_dir)
            .map_err(|e| IioError::new(&scan_dir, ErrorKind::Io, format!("cannot list: {e}")))?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.strip_prefix("in_")?
                    .strip_suffix("_en")
                    .map(str::to_string)
            })
            .collect();
        names.sort();
        let role_of = |n: &str| -> Option<Role> {
            if n == "timestamp" {
                return Some(Role::Timestamp);
            }
            for (ty, make) in [
                ("accel", Role::Accel as fn(usize) -> Role),
                ("anglvel", Role::Gyro),
            ] {
                for (k, a) in AXES.iter().enumerate() {
                    if n == format!("{ty}_{a}") {
                        return Some(make(k));
                    }
                }
            }
            None
        };
        let mut channels = Vec::new();
        for n in &names {
            let en = scan_dir.join(format!("in_{n}_en"));
            let Some(role) = role_of(n) else {
                write_text(&en, "0")?;
                continue;
            };
            let ty_path = scan_dir.join(format!("in_{n}_type"));
            let ty = ScanType::parse(&read_text(&ty_path)?)
                .map_err(|m| IioError::new(&ty_path, ErrorKind::Unsupported, m))?;
            let idx_path = scan_dir.join(format!("in_{n}_index"));
            let idx_text = read_text(&idx_path)?;
            let index = idx_text.parse::<u32>().map_err(|_| {
                IioError::new(
                    &idx_path,
                    ErrorKind::Unsupported,
                    format!("{idx_text:?} is not an index"),
                )
            })?;
            let (scale, offset) = match role {
                Role::Timestamp => (1.0, 0.0),
                Role::Accel(_) => (
                    channel_value(dir, "accel", n, "scale", 1.0)?,
                    channel_value(dir, "accel", n, "offset", 0.0)?,
                ),
                Role::Gyro(_) => (
                    channel_value(dir, "anglvel", n, "scale", 1.0)?,
                    channel_value(dir, "anglvel", n, "offset", 0.0)?,
                ),
            };
            write_text(&en, "1")?;
            channels.push(Channel {
                name: n.clone(),
                role,
                index,
                ty,
                offset_in_scan: 0,
                scale,
                offset,
            });
        }
        let has = |r: Role| channels.iter().any(|c| c.role == r);
        if !has(Role::Timestamp) {
            return Err(IioError::new(
                &scan_dir.join("in_timestamp_en"),
                ErrorKind::Unsupported,
                "no timestamp channel",
            ));
        }
        for (ty, make) in [
            ("accel", Role::Accel as fn(usize) -> Role),
            ("anglvel", Role::Gyro),
        ] {
            let n = (0..3).filter(|k| has(make(*k))).count();
            if n != 0 && n != 3 {
                let missing = (0..3).find(|k| !has(make(*k))).expect("one is missing");
                return Err(IioError::new(
                    &scan_dir.join(format!("in_{ty}_{}_en", AXES[missing])),
                    ErrorKind::Unsupported,
                    format!("channel {ty}_{} missing", AXES[missing]),
                ));
            }
        }
        if !(0..3).any(|k| has(Role::Accel(k)) || has(Role::Gyro(k))) {
            return Err(IioError::new(
                &scan_dir,
                ErrorKind::Unsupported,
                "neither accel_x/y/z nor anglvel_x/y/z channels",
            ));
        }
        let clock = dir.join("current_timestamp_clock");
        write_text(&clock, "monotonic\n")?;
        let mut period_ns = None;
        if let Some(hz) = cfg.sampling_hz {
            let f = [
                "sampling_frequency",
                "in_accel_sampling_frequency",
                "in_anglvel_sampling_frequency",
            ]
            .into_iter()
            .map(|n| dir.join(n))
            .find(|p| p.exists())
            .ok_or_else(|| {
                IioError::new(
                    &dir.join("sampling_frequency"),
                    ErrorKind::Unsupported,
                    "no sampling_frequency",
                )
            })?;
            write_text(&f, &format!("{hz}"))?;
            let got = read_text(&f)?;
            let got_hz: f64 = got.parse().map_err(|_| {
                IioError::new(
                    &f,
                    ErrorKind::Unsupported,
                    format!("{got:?} is not a frequency"),
                )
            })?;
            if got_hz.is_nan() || got_hz <= 0.0 {
                return Err(IioError::new(
                    &f,
                    ErrorKind::Unsupported,
                    format!("frequency {got_hz}"),
                ));
            }
            period_ns = Some((1e9 / got_hz).round() as i64);
        }
        write_text(&buffer_dir.join("length"), &cfg.buffer_scans.to_string())?;
        write_text(&buffer_dir.join("enable"), "1")?;
        let layout = ScanLayout::place(channels);
        let file = File::open(dev).map_err(|e| {
            IioError::new(
                dev,
                ErrorKind::Disconnected,
                format!("cannot open the character device: {e}"),
            )
        })?;
        Ok(IioDevice {
            dir: dir.to_path_buf(),
            dev: dev.to_path_buf(),
            buf: vec![0u8; layout.size * 64],
            layout,
            file,
            filled: 0,
            period_ns,
            last_t_ns: None,
            counters: IioCounters::default(),
        })
    }

    /// The scan layout.
    pub fn layout(&self) -> &ScanLayout {
        &self.layout
    }

    /// The stream's tally.
    pub fn counters(&self) -> IioCounters {
        self.counters
    }

    /// Waits up to `timeout` for data, then decodes every whole scan read into `f`, in order.
    pub fn read(&mut self, timeout: Duration, f: impl FnMut(Scan)) -> Result<Read, IioError> {
        let io_err = |e: std::io::Error, what: &str| {
            let kind = if e.raw_os_error() == Some(19) {
                ErrorKind::Disconnected
            } else {
                ErrorKind::Io
            };
            IioError::new(&self.dev, kind, format!("{what} failed: {e}"))
        };
        let ts = rustix::time::Timespec {
            tv_sec: timeout.as_secs() as i64,
            tv_nsec: timeout.subsec_nanos() as i64,
        };
        let mut fds = [PollFd::new(&self.file, PollFlags::IN)];
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(0) => return Ok(Read::Timeout),
            Ok(_) => {}
            Err(rustix::io::Errno::INTR) => return Ok(Read::Timeout),
            Err(e) => return Err(io_err(e.into(), "poll")),
        }
        self.read_now(f)
    }

    /// Reads what is there now (blocking if nothing is) and decodes every whole scan into `f`.
    pub fn read_now(&mut self, mut f: impl FnMut(Scan)) -> Result<Read, IioError> {
        let io_err = |e: std::io::Error, what: &str| {
            let kind = if e.raw_os_error() == Some(19) {
                ErrorKind::Disconnected
            } else {
                ErrorKind::Io
            };
            IioError::new(&self.dev, kind, format!("{what} failed: {e}"))
        };
        let n = loop {
            match self.file.read(&mut self.buf[self.filled..]) {
                Ok(n) => break n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(Read::Timeout),
                Err(e) => return Err(io_err(e, "read")),
            }
        };
        if n == 0 {
            return Ok(Read::Ended);
        }
        self.filled += n;
        let size = self.layout.size;
        let whole = self.filled / size;
        for k in 0..whole {
            let s = self.layout.decode(&self.buf[k * size..(k + 1) * size]);
            if let Some(last) = self.last_t_ns {
                if s.t_ns <= last {
                    self.counters.out_of_order += 1;
                    continue;
                }
                if let Some(p) = self.period_ns
                    && (s.t_ns - last) * 2 > p * 3
                {
                    self.counters.gaps += 1;
                }
            }
            self.last_t_ns = Some(s.t_ns);
            self.counters.scans += 1;
            f(s);
        }
        let rest = self.filled - whole * size;
        if rest > 0 {
            self.counters.short_reads += 1;
            self.buf.copy_within(whole * size..self.filled, 0);
        }
        self.filled = rest;
        Ok(Read::Data(n))
    }
}

/// What one [`IioDevice::read`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Read {
    /// This many bytes were read (their whole scans decoded).
    Data(usize),
    /// Nothing within the timeout.
    Timeout,
    /// The stream ended (the device went away, the FIFO's writer closed it).
    Ended,
}

impl Drop for IioDevice {
    fn drop(&mut self) {
        for b in ["buffer0", "buffer"] {
            let p = self.dir.join(b).join("enable");
            if p.exists() {
                let _ = std::fs::write(p, "0");
            }
        }
    }
}

/// Rotates `v` by the unit quaternion `q` (`[x, y, z, w]`).
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [x, y, z, w] = q;
    // t = 2 q_vec × v; v' = v + w t + q_vec × t
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// Merges gyro scans with accelerometer scans of another device by time (module doc): each
/// gyro scan waits for the first accelerometer scan at or after its time, then gets the
/// accelerometer linearly interpolated between the two scans around it (the nearest one
/// before the accelerometer's first scan). Both queues hold at most [`Merger::CAPACITY`] scans
/// (0.25 s at 1 kHz); a gyro scan pushed out of a full queue is counted in `dropped`.
#[derive(Clone, Debug)]
pub struct Merger {
    accel: std::collections::VecDeque<(i64, [f64; 3])>,
    waiting: std::collections::VecDeque<(i64, [f64; 3])>,
    /// Gyro scans dropped because the accelerometer fell too far behind.
    pub dropped: u64,
}

impl Default for Merger {
    fn default() -> Self {
        Merger {
            accel: std::collections::VecDeque::with_capacity(Self::CAPACITY),
            waiting: std::collections::VecDeque::with_capacity(Self::CAPACITY),
            dropped: 0,
        }
    }
}

impl Merger {
    /// Scans each queue holds.
    pub const CAPACITY: usize = 256;

    /// A gyro scan; ready samples go to `out`.
    pub fn gyro(&mut self, t_ns: i64, w: [f64; 3], out: &mut impl FnMut(i64, [f64; 3], [f64; 3])) {
        if self.waiting.len() == Self::CAPACITY {
            self.waiting.pop_front();
            self.dropped += 1;
        }
        self.waiting.push_back((t_ns, w));
        self.flush(out);
    }

    /// An accelerometer scan; ready samples go to `out`.
    pub fn accel(&mut self, t_ns: i64, a: [f64; 3], out: &mut impl FnMut(i64, [f64; 3], [f64; 3])) {
        if self.accel.len() == Self::CAPACITY {
            self.accel.pop_front();
        }
        self.accel.push_back((t_ns, a));
        self.flush(out);
    }

    /// The accelerometer at `t` (which is at or before the newest accelerometer scan).
    fn accel_at(&self, t: i64) -> [f64; 3] {
        let i = self.accel.partition_point(|(ta, _)| *ta < t);
        match (
            i.checked_sub(1).and_then(|k| self.accel.get(k)),
            self.accel.get(i),
        ) {
            (Some(&(t0, a0)), Some(&(t1, a1))) if t1 > t0 => {
                let f = (t - t0) as f64 / (t1 - t0) as f64;
                core::array::from_fn(|k| a0[k] + (a1[k] - a0[k]) * f)
            }
            (_, Some(&(_, a1))) => a1,
            (Some(&(_, a0)), None) => a0,
            (None, None) => [0.0; 3],
        }
    }

    fn flush(&mut self, out: &mut impl FnMut(i64, [f64; 3], [f64; 3])) {
        let Some(&(newest, _)) = self.accel.back() else {
            return;
        };
        while let Some(&(t, w)) = self.waiting.front() {
            if t > newest {
                return;
            }
            self.waiting.pop_front();
            out(t, w, self.accel_at(t));
        }
    }
}

/// An IMU on one IIO device or two (module doc).
#[derive(Debug)]
pub struct IioImu {
    devices: Vec<IioDevice>,
    ended: Vec<bool>,
    mount: [f64; 4],
    merger: Merger,
}

impl IioImu {
    /// The IMU of `devices` (one with both vectors, or one accelerometer and one gyro), whose
    /// sensor axes the unit quaternion `mount` (`[x, y, z, w]`) rotates into the IMU frame.
    pub fn new(devices: Vec<IioDevice>, mount: [f64; 4]) -> Result<IioImu, IioError> {
        if devices.is_empty() || devices.len() > 2 {
            return Err(IioError::new(
                Path::new("iio"),
                ErrorKind::Unsupported,
                format!("{} devices: an IMU is one IIO device or two", devices.len()),
            ));
        }
        let has = |d: &IioDevice, accel: bool| {
            d.layout.channels.iter().any(|c| {
                matches!(
                    (c.role, accel),
                    (Role::Accel(_), true) | (Role::Gyro(_), false)
                )
            })
        };
        let ok = match devices.as_slice() {
            [d] => has(d, true) && has(d, false),
            [a, b] => (has(a, true) || has(b, true)) && (has(a, false) || has(b, false)),
            _ => false,
        };
        if !ok {
            let path = devices
                .first()
                .map_or_else(|| PathBuf::from("(no device)"), |d| d.dir.clone());
            return Err(IioError::new(
                &path,
                ErrorKind::Unsupported,
                "need one device with accel and anglvel channels, or two that have one each",
            ));
        }
        let n = (mount.iter().map(|v| v * v).sum::<f64>()).sqrt();
        if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
            return Err(IioError::new(
                &devices[0].dir,
                ErrorKind::Unsupported,
                format!("the mount rotation is not a unit quaternion (|q| = {n})"),
            ));
        }
        Ok(IioImu {
            ended: vec![false; devices.len()],
            devices,
            mount,
            merger: Merger::default(),
        })
    }

    /// The devices.
    pub fn devices(&self) -> &[IioDevice] {
        &self.devices
    }

    /// Gyro scans dropped while waiting for the accelerometer (two-device layout).
    pub fn merge_dropped(&self) -> u64 {
        self.merger.dropped
    }

    /// Waits up to `timeout` for any device to have data, reads each that has, and hands
    /// every sample that became complete to `f`. [`Read::Ended`] once every device's stream has
    /// ended.
    pub fn read(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(ImuSample),
    ) -> Result<Read, IioError> {
        let ts = rustix::time::Timespec {
            tv_sec: timeout.as_secs() as i64,
            tv_nsec: timeout.subsec_nanos() as i64,
        };
        // At most two devices: fixed arrays, no heap per read.
        let mut open = [0usize; 2];
        let mut n_open = 0;
        for k in 0..self.devices.len() {
            if !self.ended[k] {
                open[n_open] = k;
                n_open += 1;
            }
        }
        if n_open == 0 {
            return Ok(Read::Ended);
        }
        let mut ready = [false; 2];
        {
            let d = &self.devices;
            let mut fds = [
                PollFd::new(&d[open[0]].file, PollFlags::IN),
                PollFd::new(&d[open[n_open - 1]].file, PollFlags::IN),
            ];
            match rustix::event::poll(&mut fds[..n_open], Some(&ts)) {
                Ok(0) | Err(rustix::io::Errno::INTR) => return Ok(Read::Timeout),
                Ok(_) => {}
                Err(e) => {
                    return Err(IioError::new(
                        &d[open[0]].dev,
                        ErrorKind::Io,
                        format!("poll failed: {e}"),
                    ));
                }
            }
            for (r, p) in ready.iter_mut().zip(&fds[..n_open]) {
                *r = !p.revents().is_empty();
            }
        }
        let mount = self.mount;
        let mut emit = |t_ns: i64, w: [f64; 3], a: [f64; 3]| {
            let (w, a) = (rotate(mount, w), rotate(mount, a));
            f(ImuSample {
                t_ns,
                gyro_rad_s: w.map(|x| x as f32),
                accel_m_s2: a.map(|x| x as f32),
            });
        };
        let (mut bytes, mut ended_now) = (0, false);
        for (k, _) in open[..n_open].iter().zip(&ready).filter(|(_, r)| **r) {
            let merger = &mut self.merger;
            match self.devices[*k].read_now(|s| match (s.gyro, s.accel) {
                (Some(w), Some(a)) => emit(s.t_ns, w, a),
                (Some(w), None) => merger.gyro(s.t_ns, w, &mut emit),
                (None, Some(a)) => merger.accel(s.t_ns, a, &mut emit),
                (None, None) => {}
            })? {
                Read::Data(n) => bytes += n,
                Read::Ended => {
                    self.ended[*k] = true;
                    ended_now = true;
                }
                Read::Timeout => {}
            }
        }
        if self.ended.iter().all(|e| *e) {
            return Ok(Read::Ended);
        }
        Ok(if bytes > 0 || ended_now {
            Read::Data(bytes)
        } else {
            Read::Timeout
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_types_parse_and_decode() {
        let t = ScanType::parse("le:s16/16>>0").unwrap();
        assert_eq!(
            (t.big_endian, t.signed, t.bits, t.storage_bits, t.shift),
            (false, true, 16, 16, 0)
        );
        assert_eq!(t.decode(&(-1234i16).to_le_bytes()), -1234);
        let be = ScanType::parse("be:s16/16>>0").unwrap();
        assert_eq!(be.decode(&(-2i16).to_be_bytes()), -2);
        // 12 bits in the top of a 16-bit word (shift 4), sign-extended.
        let t = ScanType::parse("le:s12/16>>4").unwrap();
        assert_eq!(t.decode(&((-5i16 << 4) as u16).to_le_bytes()), -5);
        let u = ScanType::parse("le:u12/16>>4").unwrap();
        assert_eq!(u.decode(&0xfff0u16.to_le_bytes()), 4095);
        let ts = ScanType::parse("le:s64/64>>0\n").unwrap();
        assert_eq!(ts.decode(&i64::MIN.to_le_bytes()), i64::MIN);
        assert_eq!(ScanType::parse("le:s16/32X2>>0").unwrap().repeat, 2);
        for bad in [
            "",
            "xe:s16/16>>0",
            "le:q16/16>>0",
            "le:s16/16",
            "le:s17/16>>0",
            "le:s16/24>>0",
            "le:s16/16>>16",
            "le:s16/16X0>>0",
        ] {
            assert!(ScanType::parse(bad).is_err(), "{bad:?}");
        }
        assert!(
            ScanType::parse("le:s17/16>>0")
                .unwrap_err()
                .contains("\"le:s17/16>>0\"")
        );
    }

    fn ch(name: &str, role: Role, index: u32, ty: &str) -> Channel {
        Channel {
            name: name.into(),
            role,
            index,
            ty: ScanType::parse(ty).unwrap(),
            offset_in_scan: 0,
            scale: 1.0,
            offset: 0.0,
        }
    }

    #[test]
    fn elements_are_aligned_to_their_size_and_the_scan_padded() {
        // inv_icm42600: 3 x s16 and a s16 temperature (not enabled), then the s64 timestamp.
        let l = ScanLayout::place(vec![
            ch("timestamp", Role::Timestamp, 4, "le:s64/64>>0"),
            ch("anglvel_x", Role::Gyro(0), 0, "be:s16/16>>0"),
            ch("anglvel_y", Role::Gyro(1), 1, "be:s16/16>>0"),
            ch("anglvel_z", Role::Gyro(2), 2, "be:s16/16>>0"),
        ]);
        let offs: Vec<usize> = l.channels.iter().map(|c| c.offset_in_scan).collect();
        assert_eq!(offs, [0, 2, 4, 8]);
        assert_eq!(l.size, 16);
        // A lone u8 then a u32: the u32 at 4; the scan padded to 8.
        let l = ScanLayout::place(vec![
            ch("accel_x", Role::Accel(0), 0, "le:u8/8>>0"),
            ch("accel_y", Role::Accel(1), 1, "le:u32/32>>0"),
        ]);
        assert_eq!((l.channels[1].offset_in_scan, l.size), (4, 8));
    }

    #[test]
    fn two_devices_merge_at_the_gyro_times() {
        let mut m = Merger::default();
        let mut got = Vec::new();
        let mut out = |t, w: [f64; 3], a: [f64; 3]| got.push((t, w[0], a[0]));
        m.gyro(5, [1.0; 3], &mut out);
        m.accel(10, [10.0; 3], &mut out); // before the first accel scan: the nearest
        m.gyro(15, [2.0; 3], &mut out); // waits for an accel after it
        m.accel(20, [20.0; 3], &mut out);
        m.gyro(20, [3.0; 3], &mut out);
        // Arrival out of step (one device read ahead of the other) interpolates the same.
        m.accel(30, [30.0; 3], &mut out);
        m.accel(40, [40.0; 3], &mut out);
        m.gyro(25, [4.0; 3], &mut out);
        assert_eq!(
            got,
            [
                (5, 1.0, 10.0),
                (15, 2.0, 15.0),
                (20, 3.0, 20.0),
                (25, 4.0, 25.0)
            ]
        );
    }

    #[test]
    fn the_mount_rotation_turns_sensor_axes_into_imu_axes() {
        let h = 0.5f64.sqrt();
        // 90 deg about z: sensor x is IMU y.
        let v = rotate([0.0, 0.0, h, h], [1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12 && v[2].abs() < 1e-12);
    }
}

//! `egopose record`: inspect, check and benchmark MCAP session recordings
//! (`egopose_hal::recording`, layouts in `docs/recording.md`).
//!
//! - `record info FILE`: header, session metadata, per-channel counts, time span and rates; walks
//!   and checks the whole file and fails (exit 1) naming the damage if there is any.
//! - `record dump FILE [--topic T] [--limit N]`: every message, merged in time order, one line
//!   each (f32 values printed in Rust's shortest round-trip form, so they are exact).
//! - `record bench [--seconds S] [--width W] [--height H] [--out FILE]`: writes a synthetic
//!   session (W x H grey at 25 fps, 400 Hz IMU, 25 Hz VO) to memory, reads it back, and reports
//!   the file size per second and the write/read throughput.
use std::ffi::OsString;
use std::io::Cursor;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use egopose_hal::recording::{Recording, RecordingWriter, SessionInfo, Stream};
use egopose_hal::{Frame, FrameSource, ImuSample, PixelFormat, TrackStatus, VoPose, VoState};
use lexopt::prelude::*;

const HELP: &str = "\
usage: egopose record capture [--config FILE] [--camera SRC] [--imu SRC] [--imu-dev PATH]
                              [--vo SRC] --duration S --out FILE
       egopose record info FILE
       egopose record dump FILE [--topic TOPIC] [--limit N]
       egopose record bench [--seconds S] [--width W] [--height H] [--out FILE]

  capture  the sensors alone into a session recording (sources as for `egopose run`): every
           frame, IMU sample and VO pose with the time the sensor gave it and its arrival
  info   summary (channels, counts, time span, rates, metadata); checks the whole file and
         exits with an error naming the damage (what, byte offset) if there is any
  dump   every message in time order, one line each
  bench  write + read a synthetic W x H grey 25 fps session with 400 Hz IMU and 25 Hz VO
         (default 10 s, 256 x 256) and report bytes per second and MB/s
";

/// Runs `egopose record ...`.
pub fn run(args: Vec<OsString>) -> anyhow::Result<()> {
    let mut p = lexopt::Parser::from_args(args);
    let sub = match p.next()? {
        Some(Value(v)) => v.string()?,
        Some(Short('h') | Long("help")) | None => {
            print!("{HELP}");
            return Ok(());
        }
        Some(other) => bail!("{}\n\n{HELP}", other.unexpected()),
    };
    match sub.as_str() {
        "capture" => capture(p),
        "info" => info(p),
        "dump" => dump(p),
        "bench" => bench(p),
        other => bail!("unknown record command {other:?}\n\n{HELP}"),
    }
}

fn capture(mut p: lexopt::Parser) -> anyhow::Result<()> {
    use crate::cli::run::{SourceArgs, stop_flag};
    let mut src = SourceArgs::default();
    let (mut out, mut duration) = (None::<PathBuf>, None::<f64>);
    while let Some(arg) = p.next()? {
        match arg {
            Long(n) if SourceArgs::NAMES.contains(&n) => {
                let n = n.to_string();
                src.set(&n, p.value()?.string()?);
            }
            Long("out") => out = Some(p.value()?.into()),
            Long("duration") => duration = Some(p.value()?.parse()?),
            Long("help") | Short('h') => {
                print!("{HELP}");
                return Ok(());
            }
            _ => bail!("{}\n\n{HELP}", arg.unexpected()),
        }
    }
    let out = out.context("record capture: --out FILE is required")?;
    let d = duration.context("record capture: --duration S is required")?;
    if !(d.is_finite() && d > 0.0) {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    let o = egopose::device::board::RunOptions {
        config: src.config()?,
        imu_dev: src.imu_dev,
        out: None,
        record: None,
        duration_s: Some(d),
        health: false,
        vmc: None,
        jsonl: None,
        bvh: None,
    };
    let stop = stop_flag()?;
    let s = egopose::device::board::capture(&o, &out, &stop)?;
    println!(
        "{}: {} frames, {} IMU samples, {} VO poses in {:.1} s; camera errors {}",
        out.display(),
        s.frames,
        s.imu,
        s.vo,
        s.wall_s,
        s.camera_errors
    );
    Ok(())
}

fn open(path: &PathBuf) -> anyhow::Result<Recording> {
    Recording::open(path).with_context(|| format!("opening recording {}", path.display()))
}

fn secs(t_ns: i64) -> f64 {
    t_ns as f64 * 1e-9
}

fn info(mut p: lexopt::Parser) -> anyhow::Result<()> {
    let mut file = None;
    while let Some(arg) = p.next()? {
        match arg {
            Value(v) if file.is_none() => file = Some(PathBuf::from(v)),
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            other => bail!("record info: {}", other.unexpected()),
        }
    }
    let Some(path) = file else {
        bail!("record info: no FILE given\n\n{HELP}")
    };
    let rec = open(&path)?;
    let size = rec.as_bytes().len();
    println!("file:     {} ({size} bytes)", path.display());
    println!(
        "profile:  {:?}   library: {:?}",
        rec.profile(),
        rec.library()
    );
    println!("chunks:   {}", rec.chunk_count());
    for (name, kv) in rec.metadata() {
        println!("metadata: {name}");
        for (k, v) in kv {
            println!("  {k} = {v}");
        }
    }
    let stats = rec.channel_stats();
    let first = stats.iter().filter_map(|s| s.first_t_ns).min();
    let last = stats.iter().filter_map(|s| s.last_t_ns).max();
    println!(
        "{:<15} {:<24} {:>8} {:>14} {:>14} {:>9} {:>12}",
        "topic", "schema", "count", "first_s", "last_s", "rate_hz", "bytes"
    );
    for s in &stats {
        let rate = match (s.first_t_ns, s.last_t_ns) {
            (Some(a), Some(b)) if b > a && s.count > 1 => {
                format!("{:.2}", (s.count - 1) as f64 / secs(b - a))
            }
            _ => "-".into(),
        };
        let t = |t: Option<i64>| t.map_or("-".into(), |t| format!("{:.6}", secs(t)));
        println!(
            "{:<15} {:<24} {:>8} {:>14} {:>14} {:>9} {:>12}",
            s.stream.topic(),
            s.stream.schema_name(),
            s.count,
            t(s.first_t_ns),
            t(s.last_t_ns),
            rate,
            s.payload_bytes
        );
    }
    if rec.other_message_count() > 0 {
        println!(
            "other:    {} messages on foreign channels (skipped)",
            rec.other_message_count()
        );
    }
    if let (Some(a), Some(b)) = (first, last) {
        let span = secs(b - a);
        println!(
            "span:     {:.6} s .. {:.6} s ({span:.3} s){}",
            secs(a),
            secs(b),
            // Bytes per second only when every byte belongs to the span read.
            if span > 0.0 && rec.damage().is_none() {
                format!(", {:.0} bytes/s", size as f64 / span)
            } else {
                String::new()
            }
        );
    }
    match rec.damage() {
        None => {
            println!("check:    OK (every record, chunk CRC, data and summary CRC, end magic)");
            Ok(())
        }
        Some(e) => {
            println!(
                "check:    DAMAGED; the {} messages above were read before it",
                rec.message_count()
            );
            Err(anyhow::Error::new(e.clone()))
                .with_context(|| format!("{} is damaged ({:?})", path.display(), e.kind()))
        }
    }
}

fn dump(mut p: lexopt::Parser) -> anyhow::Result<()> {
    let mut file = None;
    let mut topic: Option<Stream> = None;
    let mut limit = usize::MAX;
    while let Some(arg) = p.next()? {
        match arg {
            Long("topic") => {
                let t = p.value()?.string()?;
                topic = Some(Stream::from_topic(&t).with_context(|| {
                    let known: Vec<_> = Stream::ALL.iter().map(|s| s.topic()).collect();
                    format!("--topic {t:?}: not one of {known:?}")
                })?);
            }
            Long("limit") => limit = p.value()?.parse()?,
            Value(v) if file.is_none() => file = Some(PathBuf::from(v)),
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            other => bail!("record dump: {}", other.unexpected()),
        }
    }
    let Some(path) = file else {
        bail!("record dump: no FILE given\n\n{HELP}")
    };
    let rec = open(&path)?;
    // (t_ns, channel order, index): a stable merge of the five time-ordered channels.
    let mut order: Vec<(i64, Stream, usize)> = Vec::with_capacity(rec.message_count());
    order.extend(
        rec.frames()
            .enumerate()
            .map(|(i, f)| (f.t_ns(), Stream::Frame, i)),
    );
    order.extend(
        rec.imu()
            .iter()
            .enumerate()
            .map(|(i, s)| (s.t_ns, Stream::Imu, i)),
    );
    order.extend(
        rec.vo()
            .iter()
            .enumerate()
            .map(|(i, s)| (s.t_ns, Stream::Vo, i)),
    );
    order.extend(
        rec.ground_truth()
            .iter()
            .enumerate()
            .map(|(i, s)| (s.t_ns, Stream::GroundTruth, i)),
    );
    order.extend(
        rec.poses()
            .iter()
            .enumerate()
            .map(|(i, s)| (s.t_ns, Stream::Pose, i)),
    );
    order.sort_by_key(|&(t, s, i)| (t, s, i));
    for (t, s, i) in order
        .into_iter()
        .filter(|o| topic.is_none_or(|t| t == o.1))
        .take(limit)
    {
        let body = match s {
            Stream::Frame => {
                let f = rec.frame(i).expect("indexed frame");
                let sum: u64 = f.data().iter().map(|&b| b as u64).sum();
                format!(
                    "seq={} {}x{} stride={} {:?} bytes={} byte_sum={sum}",
                    f.seq(),
                    f.width(),
                    f.height(),
                    f.stride(),
                    f.format(),
                    f.data().len()
                )
            }
            Stream::Imu => {
                let v = &rec.imu()[i];
                format!(
                    "gyro_rad_s={:?} accel_m_s2={:?}",
                    v.gyro_rad_s, v.accel_m_s2
                )
            }
            Stream::Vo => {
                let v = &rec.vo()[i];
                format!(
                    "map_id={} {:?} p_map_cam={:?} q_map_cam={:?}",
                    v.map_id, v.state, v.p_map_cam, v.q_map_cam
                )
            }
            Stream::GroundTruth => {
                let v = &rec.ground_truth()[i];
                format!(
                    "seq={} p_world_cam={:?} q_world_cam={:?} joints_world={:?}",
                    v.seq, v.p_world_cam, v.q_world_cam, v.joints_world
                )
            }
            Stream::Pose => {
                let v = &rec.poses()[i];
                let status = match v.status {
                    TrackStatus::Tracked => "tracked".to_string(),
                    TrackStatus::Coasting => "coasting".to_string(),
                    TrackStatus::Invalid(r) => format!("invalid:{}", r.as_str()),
                };
                format!(
                    "seq={} {status} joints_world={:?} confidence={:?}",
                    v.seq, v.joints_world, v.confidence
                )
            }
        };
        println!("{t} {} {body}", s.topic());
    }
    if let Some(e) = rec.damage() {
        return Err(anyhow::Error::new(e.clone()))
            .with_context(|| format!("{} is damaged after the messages above", path.display()));
    }
    Ok(())
}

fn bench(mut p: lexopt::Parser) -> anyhow::Result<()> {
    let mut seconds: u32 = 10;
    let mut width: u32 = 256;
    let mut height: u32 = 256;
    let mut out: Option<PathBuf> = None;
    while let Some(arg) = p.next()? {
        match arg {
            Long("seconds") => seconds = p.value()?.parse()?,
            Long("width") => width = p.value()?.parse()?,
            Long("height") => height = p.value()?.parse()?,
            Long("out") => out = Some(PathBuf::from(p.value()?)),
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            other => bail!("record bench: {}", other.unexpected()),
        }
    }
    if seconds == 0 || width == 0 || height == 0 {
        bail!("record bench: --seconds, --width and --height must be positive");
    }
    // Pixels: a cheap hash, so nothing about the data is special.
    let mut pixels = vec![0u8; width as usize * height as usize];
    let n_frames = 25 * seconds as i64;
    let frame_dt = 40_000_000i64;
    let imu_dt = 2_500_000i64;
    let mut info = SessionInfo {
        calibration: "synthetic".into(),
        ..SessionInfo::default()
    };
    info.extra
        .insert("generator".into(), "egopose record bench".into());

    let t_write = Instant::now();
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()), &info)?;
    let mut imu_k = 0i64;
    for k in 0..n_frames {
        let t = 1_000_000 + k * frame_dt;
        while 1_000_000 + imu_k * imu_dt <= t {
            let x = imu_k as f32 * 1e-3;
            w.write_imu(&ImuSample {
                t_ns: 1_000_000 + imu_k * imu_dt,
                gyro_rad_s: [x.sin(), x.cos(), 0.1],
                accel_m_s2: [0.0, 0.2, 9.81],
            })?;
            imu_k += 1;
        }
        for (i, px) in pixels.iter_mut().enumerate() {
            *px = ((i as u64).wrapping_mul(2654435761) ^ k as u64) as u8;
        }
        let frame = Frame::new_checked(
            k as u64,
            t,
            width,
            height,
            width,
            PixelFormat::Grey8,
            &pixels,
        )
        .map_err(|e| anyhow::anyhow!("bench frame: {e}"))?;
        w.write_frame(&frame)?;
        w.write_vo(&VoPose {
            t_ns: t,
            p_map_cam: [k as f32 * 0.01, 0.0, 1.6],
            q_map_cam: [0.0, 0.0, 0.0, 1.0],
            map_id: 0,
            state: VoState::Tracking,
        })?;
    }
    let bytes = w.finish()?.into_inner();
    let write_s = t_write.elapsed().as_secs_f64();

    let t_read = Instant::now();
    let rec = Recording::from_bytes(bytes)?;
    rec.check()?;
    // Touch every pixel through the FrameSource, as a replay would.
    let mut src = rec.frame_source();
    let mut sum = 0u64;
    while let Some(s) = src.next_frame(|f| f.data().iter().map(|&b| b as u64).sum::<u64>())? {
        sum = sum.wrapping_add(s);
    }
    let read_s = t_read.elapsed().as_secs_f64();

    let size = rec.as_bytes().len() as f64;
    let span = secs((n_frames - 1) * frame_dt);
    println!(
        "session:  {seconds} s, {width}x{height} grey 25 fps ({} frames), {} IMU @400 Hz, {} VO @25 Hz",
        rec.frame_count(),
        rec.imu().len(),
        rec.vo().len()
    );
    println!(
        "file:     {size:.0} bytes in {} chunks, {:.0} bytes/s of session ({:.1} MB/min)",
        rec.chunk_count(),
        size / span,
        size / span * 60.0 / 1e6
    );
    println!(
        "write:    {:.3} s, {:.0} MB/s (into memory)",
        write_s,
        size / write_s / 1e6
    );
    println!(
        "read:     {:.3} s, {:.0} MB/s (check every record and CRC, lend every frame, sum its pixels: {sum})",
        read_s,
        size / read_s / 1e6
    );
    if let Some(path) = out {
        std::fs::write(&path, rec.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote:    {}", path.display());
    }
    Ok(())
}

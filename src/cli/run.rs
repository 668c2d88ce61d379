//! `egopose run`: the pipeline live on the board ([`egopose::device::board::run`] does the
//! work; this file parses, wires the signals and prints).
use std::ffi::OsString;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use egopose::device::board::{self, RunOptions};
use egopose::device::config::Config;

const USAGE: &str = "\
usage: egopose run [--config FILE] [--camera SRC] [--imu SRC] [--imu-dev PATH] [--vo SRC]
                   [--out poses.csv] [--record FILE] [--vmc HOST:PORT] [--jsonl TARGET]
                   [--bvh FILE] [--duration S] [--no-health]

  --config FILE   the board's TOML configuration (docs/deploy/egopose.toml); flags override it
  --camera SRC    v4l:/dev/videoN | mcap:FILE (a recording played at its own pace)
  --imu SRC       iio:SYSFS_DIR[,SYSFS_DIR] | mcap:FILE | none
  --imu-dev PATH  the IIO character device(s), comma-separated (default /dev/<dir name>)
  --vo SRC        udp:HOST:PORT | mcap:FILE | none
  --out FILE      the pose CSV, one row per captured frame (default poses.csv)
  --record FILE   also tee every input, as it was handed to the pipeline, into a session
                  recording that `egopose replay` turns into the same records
  --vmc HOST:PORT send each record's avatar frame over VMC (OSC over UDP; VMC's port is
                  39539; docs/output.md)
  --jsonl TARGET  write each record as a JSON line: a FILE, or udp:HOST:PORT
  --bvh FILE      write the avatar as a BVH motion file, one frame per record
  --duration S    stop after S seconds (default: until SIGINT / SIGTERM or the frames end)
  --no-health     no health line each second";

/// The options shared by `run` and `record capture`: config file and source overrides.
#[derive(Debug, Default)]
pub struct SourceArgs {
    /// `--config`.
    pub config: Option<PathBuf>,
    /// `--camera`, `--imu`, `--vo`, in order.
    pub over: Vec<(&'static str, String)>,
    /// `--imu-dev`.
    pub imu_dev: Option<String>,
}

impl SourceArgs {
    /// The long options this takes.
    pub const NAMES: [&'static str; 5] = ["config", "camera", "imu", "vo", "imu-dev"];

    /// Takes `--name value`.
    pub fn set(&mut self, name: &str, value: String) {
        match name {
            "config" => self.config = Some(value.into()),
            "imu-dev" => self.imu_dev = Some(value),
            "camera" => self.over.push(("camera", value)),
            "imu" => self.over.push(("imu", value)),
            _ => self.over.push(("vo", value)),
        }
    }

    /// The configuration these give.
    pub fn config(&self) -> Result<Config> {
        config_of(self.config.as_ref(), &self.over)
    }
}

/// The configuration: the file (or the defaults) with the command line's sources on top.
pub fn config_of(path: Option<&PathBuf>, over: &[(&'static str, String)]) -> Result<Config> {
    let mut c = match path {
        Some(p) => Config::read(p).map_err(anyhow::Error::msg)?,
        None => Config::default(),
    };
    for (role, spec) in over {
        match *role {
            "camera" => c.camera.source = spec.clone(),
            "imu" => c.imu.source = spec.clone(),
            _ => c.vo.source = spec.clone(),
        }
    }
    c.check().map_err(|e| anyhow::anyhow!("--{e}"))?;
    Ok(c)
}

/// SIGINT and SIGTERM set the returned flag.
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing a signal handler")?;
    }
    Ok(stop)
}

/// Runs `egopose run`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut src = SourceArgs::default();
    let mut out = PathBuf::from("poses.csv");
    let (mut record, mut duration, mut health) = (None, None, true);
    let (mut vmc, mut jsonl, mut bvh) = (None, None, None);
    while let Some(arg) = p.next()? {
        match arg {
            Long(n) if SourceArgs::NAMES.contains(&n) => {
                let n = n.to_string();
                src.set(&n, p.value()?.string()?);
            }
            Long("out") => out = p.value()?.into(),
            Long("record") => record = Some(PathBuf::from(p.value()?)),
            Long("duration") => {
                let s: f64 = p.value()?.parse()?;
                if !(s.is_finite() && s > 0.0) {
                    bail!("--duration {s}: must be a positive number of seconds");
                }
                duration = Some(s);
            }
            Long("no-health") => health = false,
            Long("vmc") => vmc = Some(p.value()?.string()?),
            Long("jsonl") => jsonl = Some(p.value()?.string()?),
            Long("bvh") => bvh = Some(PathBuf::from(p.value()?)),
            Long("help") | Short('h') => {
                println!("{USAGE}");
                return Ok(());
            }
            _ => bail!("{}\n{USAGE}", arg.unexpected()),
        }
    }
    let cfg = src.config()?;
    let stop = stop_flag()?;
    let o = RunOptions {
        config: cfg,
        imu_dev: src.imu_dev,
        out: Some(out.clone()),
        record: record.clone(),
        duration_s: duration,
        health,
        vmc,
        jsonl,
        bvh,
    };
    let s = board::run(&o, &stop)?;
    let c = &s.outcome;
    let [t, co, i] = s.statuses;
    println!(
        "egopose run: {} frames -> {} records ({}) in {:.1} s ({:.1} frames/s): tracked {t}, coasting {co}, invalid {i}",
        c.frames,
        c.records,
        out.display(),
        s.wall_s,
        c.frames as f64 / s.wall_s.max(1e-9)
    );
    println!(
        "  inputs: IMU {} (captured {}, dropped {}, device errors {}), VO {} (captured {}, dropped {}, rejected {}, errors {}); camera errors {}{}",
        c.imu_samples,
        s.imu[0],
        s.imu[1],
        s.imu[3],
        c.vo_poses,
        s.vo[0],
        s.vo[1],
        s.vo[2],
        s.vo[3],
        c.frame_errors,
        if c.stopped { "; stopped" } else { "" }
    );
    println!("  {}", s.latency);
    if let Some(v) = &s.vmc {
        println!("  {v}");
    }
    if let Some(r) = record {
        println!(
            "  recording: {} (egopose replay {} --out poses.csv gives these records)",
            r.display(),
            r.display()
        );
    }
    Ok(())
}

//! `egopose sim`: a recorded session from a mocap clip ([`egopose::tools::session`] does the
//! work; this file parses and prints). `--dataset DIR` writes the local model's training set
//! instead (see `docs/dataset.md`).
use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Result, bail};
use egopose::tools::mocap::ImportOptions;
use egopose::tools::session::{SimOptions, default_clip, write_session};
use egopose::tools::sim::imu::TriadNoise;
use egopose::tools::sim::sensors::SensorConfig;

const USAGE: &str = "\
usage: egopose sim [CLIP] [options]
  CLIP                  BVH or DeepMimic JSON (default: the bundled CMU 131_01 walk)
  --out FILE            the recording (default out/sim/session.mcap)
  --seed N              seed of everything random (default 1)
  --duration S          simulate at most S seconds of the clip
  --fps F               camera frame rate (default 25)
  --imu-rate HZ         IMU rate (default 400)
  --size S              frame side in pixels (default 256)
  --calib FILE          calibration (default: the shipped EgoWholeMocap 01_12)
  --source-fps F        the clip's true rate, when its header is wrong
  --nominal-subject     the nominal body instead of one drawn from the seed
  --sensor S            basic (default) or module: the frames through a camera module drawn
                        from the seed (auto-exposure, gain-dependent noise, motion blur, rolling
                        shutter, edge blur; docs/dataset.md); IMU, VO and ground truth unchanged
  --no-frames           write IMU, VO and ground truth only
  --no-imu-noise        an ideal IMU (no white noise, bias or bias walk)
  --no-vo-errors        an ideal VO (metric scale in the world frame, no drift, noise, latency or loss)
  --no-vo-loss          VO never loses tracking

usage: egopose sim --dataset DIR CLIP... [--seed N] [--side S] [--frames-per-clip K] ...
  writes the local model's training set (docs/dataset.md); the options of `egopose render dataset`";

/// Runs `egopose sim`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    // `--dataset DIR CLIP...`: the local model's training set instead of a recording, written by
    // the renderer's dataset writer (`egopose render dataset`, options there).
    if let Some(i) = args.iter().position(|a| a == "--dataset") {
        let Some(dir) = args
            .get(i + 1)
            .filter(|d| !d.to_string_lossy().starts_with('-'))
            .cloned()
        else {
            bail!("--dataset needs a directory\n{USAGE}");
        };
        let mut rest: Vec<OsString> = vec!["--out".into(), dir];
        rest.extend(args[..i].iter().chain(&args[i + 2..]).cloned());
        return super::render::dataset_cmd(rest);
    }
    let mut clip_path = None;
    let mut out = PathBuf::from("out/sim/session.mcap");
    let mut seed = 1u64;
    let mut duration_s = f64::INFINITY;
    let mut size = 256u32;
    let mut calib_path: Option<PathBuf> = None;
    let mut opts = ImportOptions {
        fps: 120.0,
        ..ImportOptions::default()
    };
    let mut config = SensorConfig::default();
    let (mut frames_on, mut nominal_subject, mut module) = (true, false, false);
    let mut p = lexopt::Parser::from_args(args);
    while let Some(arg) = p.next()? {
        match arg {
            Value(v) if clip_path.is_none() => clip_path = Some(PathBuf::from(v)),
            Long("out") => out = p.value()?.into(),
            Long("seed") => seed = p.value()?.parse()?,
            Long("duration") => duration_s = p.value()?.parse()?,
            Long("fps") => config.frame_fps = p.value()?.parse()?,
            Long("imu-rate") => config.imu.rate_hz = p.value()?.parse()?,
            Long("size") => size = p.value()?.parse()?,
            Long("calib") => calib_path = Some(p.value()?.into()),
            Long("source-fps") => opts.source_fps = Some(p.value()?.parse()?),
            Long("nominal-subject") => nominal_subject = true,
            Long("no-frames") => frames_on = false,
            Long("sensor") => {
                module = match p.value()?.to_string_lossy().as_ref() {
                    "basic" => false,
                    "module" => true,
                    other => bail!("--sensor must be `basic` or `module`, got {other:?}"),
                }
            }
            Long("no-imu-noise") => {
                config.imu.gyro = TriadNoise::ZERO;
                config.imu.accel = TriadNoise::ZERO;
            }
            Long("no-vo-errors") => config.vo = egopose::tools::sim::vo::VoConfig::ideal(),
            Long("no-vo-loss") => config.vo.loss_mean_interval_s = None,
            Long("help") | Short('h') => {
                println!("{USAGE}");
                return Ok(());
            }
            _ => bail!("{}\n{USAGE}", arg.unexpected()),
        }
    }
    if !(8..=4096).contains(&size) {
        bail!("--size {size}: the frame side must be 8..4096 pixels");
    }
    let opts_all = SimOptions {
        clip: clip_path.unwrap_or_else(default_clip),
        out,
        seed,
        duration_s,
        size,
        calib: calib_path,
        import: opts,
        sensors: config,
        frames: frames_on,
        nominal_subject,
        module,
    };
    let summary = write_session(&opts_all)?;
    println!("{summary}");
    Ok(())
}

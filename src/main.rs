//! The `egopose` command line: the std edge of the firmware for hosts (evaluation, data import,
//! recordings, visual checks). Each subcommand lives in `src/cli/<name>.rs` and exposes
//! `run(args) -> anyhow::Result<()>`.
use std::ffi::OsString;
use std::process::ExitCode;

mod cli;

const USAGE: &str = "\
egopose: egocentric full-body pose in a metric world frame

usage: egopose <command> [options]      (egopose <command> --help for its options)

device commands:
  run           the pipeline live: V4L2 camera, IIO IMU, UDP VO (or recordings), pose CSV, tee
  replay        the pipeline over a recording, as on the device: pose CSV, trajectories
  record        capture the sensors; inspect, check and benchmark recordings (capture, info, dump, bench)
  calib         check calibration files (calib check PATH...)
  help          print this text
";

#[cfg(feature = "tools")]
const TOOLS_USAGE: &str = "
tool commands (no command runs `demo`):
  demo          the main job on the bundled data (calibration, mocap, recording, metrics, PNGs)
  overlay       draw the mean skeleton through a calibration onto fisheye JPEGs
  eval          metrics of a pose CSV against ground truth (Global/PA/BA-MPJPE, jitter, skate)
  mean3d        read GlobalEgoMocap's mean3D.mat and check it against the skeleton constants
  fuse          IMU + VO fusion over a recording: metric camera trajectory, scale and its errors
  sim           a recorded session (frames, IMU, VO, ground truth) from a mocap clip
  soak          a recording looped to a long session with random faults: ledger and RSS checks
  mocap         import BVH / DeepMimic mocap to 15-joint world poses and a camera path
  imu           IMU noise tools (imu allan: Allan deviation of real or simulated static runs)
  render        simulated fisheye views: contact sheet, real-vs-sim comparison, training set
  prior         export the motion priors' training windows (prior windows --out DIR)
  solve         evaluate the motion-prior segment solver on noisy validation clips (solve eval)
  local         the local pose CNN in tract: test-split metrics, overlays on real frames
";
#[cfg(not(feature = "tools"))]
const TOOLS_USAGE: &str = "
(a device build: the tools (demo, sim, eval, ...) need feature `tools`)
";

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"))
        .format_timestamp(None)
        .init();
    if !egopose::device::heap::retain_freed_memory() {
        log::debug!(
            "heap: mallopt not available here; tract's per-frame tensors use the default policy"
        );
    }
    let mut args = std::env::args_os().skip(1);
    let cmd = args.next();
    let rest: Vec<OsString> = args.collect();
    let name = cmd.as_ref().map(|c| c.to_str().unwrap_or("\u{fffd}"));
    let result = match name {
        Some("help" | "--help" | "-h") => {
            print!("{USAGE}{TOOLS_USAGE}");
            Ok(())
        }
        Some("calib") => cli::calib::run(rest),
        Some("record") => cli::record::run(rest),
        Some("replay") => cli::replay::run(rest),
        Some("run") => cli::run::run(rest),
        other => tool(other, rest),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The tool commands (feature `tools`).
#[cfg(feature = "tools")]
fn tool(name: Option<&str>, rest: Vec<OsString>) -> anyhow::Result<()> {
    match name {
        None | Some("demo") => cli::tool::demo::run(rest),
        Some("overlay") => cli::tool::overlay::run(rest),
        Some("eval") => cli::tool::eval::run(rest),
        Some("mean3d") => cli::tool::mean3d::run(rest),
        Some("mocap") => cli::tool::mocap::run(rest),
        Some("sim") => cli::tool::sim::run(rest),
        Some("soak") => cli::tool::soak::run(rest),
        Some("fuse") => cli::tool::fuse::run(rest),
        Some("imu") => cli::tool::imu::run(rest),
        Some("render") => cli::tool::render::run(rest),
        Some("prior") => cli::tool::prior::run(rest),
        Some("solve") => cli::tool::solve::run(rest),
        Some("local") => cli::tool::local::run(rest),
        Some(other) => Err(anyhow::anyhow!(
            "unknown command {other:?}\n\n{USAGE}{TOOLS_USAGE}"
        )),
    }
}

/// A device build has no tools: no command prints the usage.
#[cfg(not(feature = "tools"))]
fn tool(name: Option<&str>, _rest: Vec<OsString>) -> anyhow::Result<()> {
    match name {
        None => {
            print!("{USAGE}{TOOLS_USAGE}");
            Ok(())
        }
        Some(other) => Err(anyhow::anyhow!(
            "unknown command {other:?}\n\n{USAGE}{TOOLS_USAGE}"
        )),
    }
}

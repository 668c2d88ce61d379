//! The device edge (std, on the board): what runs the core on a headset.
//!
//! - [`run`]: the one loop over the hal traits. `egopose replay` is this loop with a recording's
//!   sources and clock; the live loop (`egopose run`) uses the same function with device sources.
//! - [`sink`]: the [`crate::hal::PoseSink`]s the loop feeds: the pose CSV and TUM files (the
//!   MCAP recording writer of the hal is one too); the avatar feed's [`vmc`] sender,
//!   [`jsonl`] stream and [`bvh`] motion file, opened and finished together by [`avatar_out`].
//! - [`clock`]: the device's monotonic clock.
//! - [`board`]: the board's composition (`egopose run`, `egopose record capture`).
//! - [`live`]: the live sources (V4L2 camera, IIO and UDP capture threads and their bounded
//!   queues, recordings played in real time) and the recording tee; [`config`]: the board's
//!   TOML configuration.
//! - [`tract`]: the local pose CNN run by tract (load, check, run per frame).
//! - [`calib`]: calibration file loaders (the JSON of the MPI rigs, OCamCalib's text file).
//! - [`csv`], [`tum`]: the pose CSV of the evaluation contract and TUM trajectory files.
//! - [`session`]: the fusion settings a recording's metadata carries (extrinsic, IMU rate).
//! - [`settings`]: settings by name (`NAME=VALUE`) for the solver and the fusion.
//! - [`heap`]: the C heap policy the binary sets at start-up.
//! - [`latency`]: capture-to-send latency of the live run, a fixed histogram.
//!
//! A device build (`--no-default-features --features device`) links this module and the core,
//! and none of [`crate::tools`].
pub mod avatar_out;
pub mod board;
pub mod bvh;
pub mod calib;
pub mod clock;
pub mod config;
pub mod csv;
pub mod heap;
pub mod jsonl;
pub mod latency;
pub mod live;
pub mod run;
pub mod session;
pub mod settings;
pub mod sink;
pub mod tract;
pub mod tum;
pub mod vmc;

/// The resident set of this process now, KiB (`VmRSS` of `/proc/self/status`; `None` where
/// there is no such file).
pub fn current_rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Peak resident set of this process, KiB (`VmHWM` of `/proc/self/status`; `None` where there
/// is no such file).
pub fn peak_rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

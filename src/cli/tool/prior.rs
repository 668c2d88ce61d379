//! `egopose prior windows`: the motion priors' training windows
//! ([`egopose::tools::prior_windows`] does the work; this file parses and prints).

use anyhow::{Context, Result, bail};
use egopose::tools::prior_windows::{WindowOptions, export};
use std::ffi::OsString;
use std::path::PathBuf;

const USAGE: &str = "\
usage: egopose prior windows --out DIR [--seed N] [--data DIR] [--split FILE] [--stride N]
                             [--jitter-deg D] [--jitter-m M] [--yaw-deg D]

windows   imports every CMU, DeepMimic and ReActIdle clip of --data (default ../shared/data;
          never Bandai Namco) at 25 fps, cuts 10-frame windows (training stride --stride,
          default 2; validation stride 5), augments the training windows (mirror, camera-offset
          jitter, heading perturbation; seeded by --seed, default 1) and writes
          DIR/{train,val}_{local,global}.npy ([N, 10, 45] f32) and DIR/index.json. The validation
          clips are those of --split (default models/train/split.toml).
";

/// Entry point of `egopose prior`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let mut it = args.into_iter();
    let sub = it.next().and_then(|s| s.into_string().ok());
    let rest: Vec<OsString> = it.collect();
    match sub.as_deref() {
        Some("windows") => {
            println!("{}", export(&parse(rest)?)?);
            Ok(())
        }
        Some("--help" | "-h" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown prior command {other:?}\n\n{USAGE}"),
    }
}

fn parse(args: Vec<OsString>) -> Result<WindowOptions> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut out = None;
    let mut o = WindowOptions {
        out: PathBuf::new(),
        data: "../shared/data".into(),
        split: "models/train/split.toml".into(),
        seed: 1,
        stride: 2,
        jitter_deg: 2.0,
        jitter_m: 0.006,
        yaw_deg: 5.0,
    };
    while let Some(arg) = p.next()? {
        match arg {
            Long("out") => out = Some(PathBuf::from(p.value()?)),
            Long("data") => o.data = p.value()?.into(),
            Long("split") => o.split = p.value()?.into(),
            Long("seed") => o.seed = p.value()?.parse().context("--seed")?,
            Long("stride") => o.stride = p.value()?.parse().context("--stride")?,
            Long("jitter-deg") => o.jitter_deg = p.value()?.parse().context("--jitter-deg")?,
            Long("jitter-m") => o.jitter_m = p.value()?.parse().context("--jitter-m")?,
            Long("yaw-deg") => o.yaw_deg = p.value()?.parse().context("--yaw-deg")?,
            Long("help") | Short('h') => {
                print!("{USAGE}");
                std::process::exit(0);
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    o.out = out.with_context(|| format!("--out DIR is required\n\n{USAGE}"))?;
    if o.stride == 0 {
        bail!("--stride must be at least 1");
    }
    for (name, x) in [
        ("--jitter-deg", o.jitter_deg),
        ("--jitter-m", o.jitter_m),
        ("--yaw-deg", o.yaw_deg),
    ] {
        if !(x.is_finite() && x >= 0.0) {
            bail!("{name} must be a finite non-negative number, got {x}");
        }
    }
    Ok(o)
}

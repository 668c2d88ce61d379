//! `egopose solve eval`: the segment solver on noisy detections of the validation clips
//! ([`egopose::tools::eval::solve`] does the work; this file parses and prints).

use anyhow::{Context, Result, bail};
use egopose::device::settings::Settings;
use egopose::solve::Config;
use egopose::tools::eval::solve::{Part, SolveEvalOptions, evaluate};
use egopose::tools::sim::detector::NoisyConfig;
use std::ffi::OsString;

const USAGE: &str = "\
usage: egopose solve eval [--data ../shared/data] [--split models/train/split.toml]
                          [--part report|tune|all] [--seed 1] [--noise-m S] [--outliers P]
                          [--white-fraction W] [--tau-s T] [--smooth-sigma FRAMES]
                          [--iterations N] [--w-heatmap X] [--w-pose X] [--w-accel X]
                          [--w-bone X] [--w-latent X] [--w-keypoint X] [--ablations]

eval   runs the noisy detector (evaluation mode b) over the validation clips' camera-frame
       ground truth and prints PA-MPJPE, MPJPE and jitter of the noisy input, Gaussian smoothing (sigma 1 frame),
       the prior alone and the local solve (with --ablations: keypoint reprojection, no prior).
";

/// Entry point of `egopose solve`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let mut it = args.into_iter();
    let sub = it.next().and_then(|s| s.into_string().ok());
    let rest: Vec<OsString> = it.collect();
    match sub.as_deref() {
        Some("eval") => {
            let o = parse(rest)?;
            // The no-prior solver holds a 450 x 450 system (~4.3 MB): give it a roomy thread.
            let report = std::thread::Builder::new()
                .stack_size(256 << 20)
                .spawn(move || evaluate(&o).map(|r| (o, r)))
                .context("spawning the evaluation thread")?
                .join()
                .map_err(|_| anyhow::anyhow!("evaluation thread panicked"))?;
            let (o, r) = report?;
            println!(
                "egopose solve eval: {} clips ({:?} part of {}), {} frames, {} segments; noisy detector {:?}; seed {}",
                r.clips,
                o.part,
                o.split.display(),
                r.frames,
                r.frames / egopose::prior::T,
                o.noise,
                o.seed
            );
            println!("config: {:?}", o.cfg);
            print!("{r}");
            Ok(())
        }
        Some("--help" | "-h" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown solve command {other:?}\n\n{USAGE}"),
    }
}

fn parse(args: Vec<OsString>) -> Result<SolveEvalOptions> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut o = SolveEvalOptions {
        data: "../shared/data".into(),
        split: "models/train/split.toml".into(),
        part: Part::Report,
        seed: 1,
        noise: NoisyConfig::MO2CAP2,
        cfg: Config::DEFAULT,
        smooth_sigma_frames: 1.0,
        ablations: false,
    };
    while let Some(arg) = p.next()? {
        match arg {
            Long("data") => o.data = p.value()?.into(),
            Long("split") => o.split = p.value()?.into(),
            Long("part") => {
                let v: String = p.value()?.parse()?;
                o.part = Part::parse(&v)
                    .with_context(|| format!("--part must be report, tune or all, not {v:?}"))?;
            }
            Long("seed") => o.seed = p.value()?.parse()?,
            Long("noise-m") => o.noise.sigma_m = p.value()?.parse()?,
            Long("outliers") => o.noise.outlier_prob = p.value()?.parse()?,
            Long("white-fraction") => o.noise.white_fraction = p.value()?.parse()?,
            Long("tau-s") => o.noise.tau_s = p.value()?.parse()?,
            Long("smooth-sigma") => o.smooth_sigma_frames = p.value()?.parse()?,
            Long("iterations") => o.cfg.iterations = p.value()?.parse()?,
            Long(flag) if flag.starts_with("w-") => {
                let name = flag[2..].to_string();
                let v: String = p.value()?.parse()?;
                o.cfg.weights.set(&name, &v)?;
            }
            Long("ablations") => o.ablations = true,
            Long("help") | Short('h') => {
                print!("{USAGE}");
                std::process::exit(0);
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    if o.noise.checked().is_none() {
        bail!("--noise-m must be >= 0, --outliers and --white-fraction in [0, 1], --tau-s > 0");
    }
    Ok(o)
}

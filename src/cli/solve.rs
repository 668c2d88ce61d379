//! `egopose solve eval`: the local solver's effect on noisy detections of real motion, on the
//! motion priors' held-out validation clips.
//!
//! For every clip listed in the split (`models/train/split.toml`, `clip = "..."` lines, paths
//! under `--data`), imported at 25 fps with its fitted head camera, the camera-frame ground
//! truth goes frame by frame through the noisy detector of evaluation mode (b)
//! ([`egopose::sim::detector`]: 2D heatmaps and depths with occlusion-dependent, temporally
//! correlated error, heavier on the lower body; `--noise-m` its base σ, `--outliers` its outlier
//! probability), and its output is decoded as the pipeline decodes it
//! ([`egopose::local::Decoder`]): the detections `P̃` and the heatmaps of each 10-frame segment.
//! The raw rows' PA-MPJPE on these clips is what the detector's noise is calibrated on
//! (`--part all`, about 100 mm, like Mo2Cap2 in the paper).
//!
//! Rows: the noisy input, Gaussian smoothing of it over the whole clip (σ = 1 frame, the paper's
//! "+Smooth"), the prior's reconstruction alone (encoder mean → decoder, no iterations), the
//! full solve (heatmaps), and with `--ablations` the keypoint-reprojection and no-prior solves.
//! Metrics from [`egopose::metrics`]: PA-MPJPE, MPJPE (camera frame) and jitter (m/s²).
//!
//! Tuning vs reporting: `--part tune` uses the even-numbered clips of the split, `--part
//! report` (the default) the odd-numbered ones; weights were chosen on `tune` only.

use anyhow::{Context, Result, bail};
use egopose::camera::{Calibration, CropMap};
use egopose::hal::{Frame, PixelFormat};
use egopose::local::{Decoder, LocalPose};
use egopose::local::{HEATMAP_LEN, HEATMAP_SIDE, INPUT_SIDE, LocalModel, LocalOutput};
use egopose::metrics::{self, Pose};
use egopose::mocap::{ImportOptions, import_path};
use egopose::prior::{self, J, Segment, T};
use egopose::sim::detector::{NoisyConfig, NoisyDetector};
use egopose::skeleton::MEAN3D_CAM;
use egopose::solve::{Config, HeatmapView, NoPrior, Observation, Solver, Status, Weights};
use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Instant;

const USAGE: &str = "\
usage: egopose solve eval [--data ../shared/data] [--split models/train/split.toml]
                          [--part report|tune|all] [--seed 1] [--noise-m S] [--outliers P]
                          [--white-fraction W] [--tau-s T]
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
            std::thread::Builder::new()
                .stack_size(256 << 20)
                .spawn(move || eval(&o))
                .context("spawning the evaluation thread")?
                .join()
                .map_err(|_| anyhow::anyhow!("evaluation thread panicked"))?
        }
        Some("--help" | "-h" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown solve command {other:?}\n\n{USAGE}"),
    }
}

struct Opts {
    data: PathBuf,
    split: PathBuf,
    part: String,
    seed: u64,
    noise_m: f32,
    outliers: f32,
    white_fraction: f32,
    tau_s: f32,
    cfg: Config,
    ablations: bool,
}

fn parse(args: Vec<OsString>) -> Result<Opts> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut o = Opts {
        data: "../shared/data".into(),
        split: "models/train/split.toml".into(),
        part: "report".into(),
        seed: 1,
        noise_m: NoisyConfig::MO2CAP2.sigma_m,
        outliers: NoisyConfig::MO2CAP2.outlier_prob,
        white_fraction: NoisyConfig::MO2CAP2.white_fraction,
        tau_s: NoisyConfig::MO2CAP2.tau_s,
        cfg: Config::DEFAULT,
        ablations: false,
    };
    while let Some(arg) = p.next()? {
        let w = &mut o.cfg.weights;
        match arg {
            Long("data") => o.data = p.value()?.into(),
            Long("split") => o.split = p.value()?.into(),
            Long("part") => o.part = p.value()?.parse()?,
            Long("seed") => o.seed = p.value()?.parse()?,
            Long("noise-m") => o.noise_m = p.value()?.parse()?,
            Long("outliers") => o.outliers = p.value()?.parse()?,
            Long("white-fraction") => o.white_fraction = p.value()?.parse()?,
            Long("tau-s") => o.tau_s = p.value()?.parse()?,
            Long("iterations") => o.cfg.iterations = p.value()?.parse()?,
            Long(flag)
                if flag
                    .strip_prefix("w-")
                    .is_some_and(|n| Weights::NAMES.contains(&n)) =>
            {
                let name = flag[2..].to_string();
                let v = p.value()?.parse()?;
                if let Some(field) = w.field_mut(&name) {
                    *field = v;
                }
            }
            Long("ablations") => o.ablations = true,
            Long("help") | Short('h') => {
                print!("{USAGE}");
                std::process::exit(0);
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    if !["report", "tune", "all"].contains(&o.part.as_str()) {
        bail!("--part must be report, tune or all, not {:?}", o.part);
    }
    if !(o.noise_m.is_finite() && o.noise_m >= 0.0 && (0.0..=1.0).contains(&o.outliers)) {
        bail!("--noise-m must be >= 0 and --outliers in [0, 1]");
    }
    Ok(o)
}

/// The `clip = "..."` lines of the split file.
fn split_clips(path: &std::path::Path) -> Result<Vec<String>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut v = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if let Some(rest) = l.strip_prefix("clip") {
            let rest = rest.trim_start();
            let Some(val) = rest.strip_prefix('=') else {
                continue;
            };
            let val = val.trim();
            let inner = val
                .strip_prefix('"')
                .and_then(|s| s.strip_suffix('"'))
                .with_context(|| {
                    format!("{}:{}: clip value is not a string", path.display(), i + 1)
                })?;
            v.push(inner.to_string());
        }
    }
    if v.is_empty() {
        bail!("{}: no clip = \"...\" line", path.display());
    }
    Ok(v)
}

const SIDE: usize = HEATMAP_SIDE;

/// One segment's detections by the noisy detector (the pipeline's decoding of its output).
struct Noisy {
    detected: Segment,
    keypoints: [[[f32; 2]; J]; T],
    heatmaps: Vec<f32>,
}

/// Runs `det` over the 10 frames of `truth` (frame numbers from `first`), decoding each output
/// as the pipeline does; a joint of confidence 0 keeps its last decoded position (the standard
/// pose before any).
fn synthesize(
    truth: &Segment,
    first: u64,
    det: &mut NoisyDetector,
    calib: &Calibration,
    out: &mut LocalOutput,
    last: &mut [[f32; 3]; J],
) -> Result<Noisy> {
    let pixels = vec![0u8; INPUT_SIDE * INPUT_SIDE];
    let mut n = Noisy {
        detected: *truth,
        keypoints: [[[f32::NAN; 2]; J]; T],
        heatmaps: vec![0.0f32; T * HEATMAP_LEN],
    };
    let decoder = Decoder::new(calib);
    let mut pose = LocalPose::zeroed();
    for (t, truth_t) in truth.iter().enumerate() {
        let seq = first + t as u64;
        let t_ns = seq as i64 * (1e9 / prior::FPS) as i64;
        let s = INPUT_SIDE as u32;
        let frame = Frame::new_checked(seq, t_ns, s, s, s, PixelFormat::Grey8, &pixels)
            .expect("a full crop buffer");
        det.set_truth(seq, t_ns, truth_t);
        det.infer(&frame, out)
            .map_err(|e| anyhow::anyhow!("noisy detector, frame {seq}: {e}"))?;
        decoder
            .decode(out, &mut pose)
            .map_err(|e| anyhow::anyhow!("noisy detector, frame {seq}: {e}"))?;
        for (j, last_j) in last.iter_mut().enumerate() {
            if pose.confidence[j] > 0.0 {
                *last_j = pose.joints_cam[j];
                n.keypoints[t][j] = pose.pixels[j];
            }
            n.detected[t][j] = *last_j;
        }
        n.heatmaps[t * HEATMAP_LEN..(t + 1) * HEATMAP_LEN].copy_from_slice(&out.heatmaps);
    }
    Ok(n)
}

/// Gaussian smoothing over time, σ = 1 frame, kernel ±3 frames renormalised at the ends.
fn smooth(seq: &[Pose]) -> Vec<Pose> {
    let k: Vec<f32> = (-3i32..=3).map(|d| (-(d * d) as f32 / 2.0).exp()).collect();
    (0..seq.len())
        .map(|i| {
            let mut acc = [[0.0f32; 3]; J];
            let mut wsum = 0.0;
            for (o, w) in (-3i32..=3).zip(&k) {
                let idx = i as i32 + o;
                if idx < 0 || idx >= seq.len() as i32 {
                    continue;
                }
                wsum += w;
                for (a, p) in acc.iter_mut().zip(&seq[idx as usize]) {
                    for (x, v) in a.iter_mut().zip(p) {
                        *x += w * v;
                    }
                }
            }
            acc.map(|p| p.map(|v| v / wsum))
        })
        .collect()
}

struct Row {
    name: &'static str,
    seqs: Vec<Vec<Pose>>,
    time_s: f64,
    solves: usize,
    flagged: usize,
}

impl Row {
    fn new(name: &'static str) -> Row {
        Row {
            name,
            seqs: vec![],
            time_s: 0.0,
            solves: 0,
            flagged: 0,
        }
    }
}

fn eval(o: &Opts) -> Result<()> {
    let all = split_clips(&o.split)?;
    let clips: Vec<&String> = all
        .iter()
        .enumerate()
        .filter(|(i, _)| match o.part.as_str() {
            "tune" => i % 2 == 0,
            "report" => i % 2 == 1,
            _ => true,
        })
        .map(|(_, c)| c)
        .collect();
    let calib = Calibration::default_egowholemocap();
    let crop = CropMap::new(&calib, INPUT_SIDE as u32);
    let noise = NoisyConfig {
        sigma_m: o.noise_m,
        outlier_prob: o.outliers,
        white_fraction: o.white_fraction,
        tau_s: o.tau_s,
        ..NoisyConfig::MO2CAP2
    }
    .checked()
    .context("--noise-m, --outliers, --white-fraction or --tau-s out of range")?;
    let mut out_buf = Box::new(LocalOutput::zeroed());
    let mut local = Box::new(Solver::new(prior::LOCAL));
    let mut no_prior = o.ablations.then(|| Box::new(Solver::new(NoPrior)));
    let recon_cfg = Config {
        iterations: 0,
        ..o.cfg
    };
    let np_cfg = Config {
        weights: Weights {
            latent: 0.0,
            ..o.cfg.weights
        },
        ..o.cfg
    };
    let mut gt_rows: Vec<Vec<Pose>> = vec![];
    let mut rows = vec![
        Row::new("noisy input"),
        Row::new("+Smooth (Gaussian, sigma 1 frame)"),
        Row::new("prior only (decode(encode(input)))"),
        Row::new("solve: heatmaps (full)"),
    ];
    if o.ablations {
        rows.push(Row::new("solve: keypoint reprojection"));
        rows.push(Row::new("solve: no prior (450 unknowns)"));
    }
    let mut frames = 0usize;
    for (ci, file) in clips.iter().enumerate() {
        // One detector per clip (its correlated error starts afresh), seeded from the clip.
        let mut det = NoisyDetector::new(&calib, noise, o.seed.wrapping_mul(1_000_003) + ci as u64);
        let mut last = MEAN3D_CAM;
        let path = o.data.join(file);
        let opts = ImportOptions {
            source_fps: super::prior::source_fps_override(file),
            ..ImportOptions::default()
        };
        let clip = import_path(&path, &opts).map_err(|e| anyhow::anyhow!("{e}"))?;
        let n_seg = clip.frames.len() / T;
        if n_seg == 0 {
            log::warn!("{file}: shorter than one segment, left out");
            continue;
        }
        let mut gt = Vec::with_capacity(n_seg * T);
        let mut outs: Vec<Vec<Pose>> = vec![Vec::with_capacity(n_seg * T); rows.len()];
        for s in 0..n_seg {
            let truth: Segment = core::array::from_fn(|t| clip.frames[s * T + t].joints_cam);
            let noisy = synthesize(
                &truth,
                (s * T) as u64,
                &mut det,
                &calib,
                &mut out_buf,
                &mut last,
            )?;
            gt.extend_from_slice(&truth);
            outs[0].extend_from_slice(&noisy.detected);
            let maps = HeatmapView::new(&noisy.heatmaps, SIDE, crop)
                .map_err(|e| anyhow::anyhow!("heatmaps: {e:?}"))?;
            let obs_h = Observation::Heatmaps {
                calib: &calib,
                maps,
            };
            let mut out = [[[0.0f32; 3]; J]; T];
            let mut solve_into =
                |k: usize,
                 row: &mut Row,
                 out: &mut Segment,
                 f: &mut dyn FnMut(&mut Segment) -> Status| {
                    let t0 = Instant::now();
                    let st = f(out);
                    row.time_s += t0.elapsed().as_secs_f64();
                    row.solves += 1;
                    if st != Status::Solved {
                        row.flagged += 1;
                    }
                    outs[k].extend_from_slice(out);
                };
            solve_into(2, &mut rows[2], &mut out, &mut |out| {
                local.solve(&noisy.detected, &obs_h, &recon_cfg, out).status
            });
            solve_into(3, &mut rows[3], &mut out, &mut |out| {
                local.solve(&noisy.detected, &obs_h, &o.cfg, out).status
            });
            if let Some(np) = no_prior.as_mut() {
                let obs_k = Observation::Keypoints {
                    calib: &calib,
                    pixels: &noisy.keypoints,
                };
                solve_into(4, &mut rows[4], &mut out, &mut |out| {
                    local.solve(&noisy.detected, &obs_k, &o.cfg, out).status
                });
                solve_into(5, &mut rows[5], &mut out, &mut |out| {
                    np.solve(&noisy.detected, &obs_h, &np_cfg, out).status
                });
            }
        }
        outs[1] = smooth(&outs[0]);
        frames += gt.len();
        gt_rows.push(gt);
        for (r, seq) in rows.iter_mut().zip(outs) {
            r.seqs.push(seq);
        }
        log::info!("{file}: {n_seg} segments");
    }
    if frames == 0 {
        bail!("no segment in the selected clips");
    }
    let dt = 1.0 / prior::FPS;
    let metric = |seqs: &[Vec<Pose>]| -> Result<(f64, f64, f64)> {
        let (mut pa, mut mp, mut jit, mut nj) = (0.0, 0.0, 0.0, 0u64);
        for (s, g) in seqs.iter().zip(&gt_rows) {
            pa += metrics::pa_mpjpe(s, g).map_err(|e| anyhow::anyhow!("{e:?}"))? * s.len() as f64;
            mp += metrics::mpjpe(s, g).map_err(|e| anyhow::anyhow!("{e:?}"))? * s.len() as f64;
            let a = metrics::jitter(s, dt).map_err(|e| anyhow::anyhow!("{e:?}"))?;
            if let Some(m) = a.mean() {
                jit += m * a.count as f64;
                nj += a.count;
            }
        }
        let n = frames as f64;
        Ok((pa / n * 1e3, mp / n * 1e3, jit / nj.max(1) as f64))
    };
    println!(
        "egopose solve eval: {} clips ({} part of {}), {} frames, {} segments; noisy detector {:?}; seed {}",
        clips.len(),
        o.part,
        o.split.display(),
        frames,
        frames / T,
        noise,
        o.seed
    );
    println!("config: {:?}", o.cfg);
    let (_, _, gt_jit) = metric(&gt_rows)?;
    println!("| variant | PA-MPJPE mm | MPJPE mm | jitter m/s^2 | ms/segment | flagged |");
    println!("|---|---|---|---|---|---|");
    println!("| ground truth | 0 | 0 | {gt_jit:.2} | | |");
    for r in &rows {
        let (pa, mp, jit) = metric(&r.seqs)?;
        let ms = if r.solves > 0 {
            format!("{:.3}", r.time_s / r.solves as f64 * 1e3)
        } else {
            String::new()
        };
        println!(
            "| {} | {pa:.1} | {mp:.1} | {jit:.2} | {ms} | {} |",
            r.name, r.flagged
        );
    }
    Ok(())
}

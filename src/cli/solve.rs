//! `egopose solve eval`: the local solver's effect on noisy detections of real motion, on the
//! motion priors' held-out validation clips.
//!
//! For every clip listed in the split (`models/train/split.toml`, `clip = "..."` lines, paths
//! under `--data`), imported at 25 fps with its fitted head camera, each 10-frame segment of
//! camera-frame ground truth gets synthetic detector noise:
//! - 3D (the initial estimate `P̃`): Gaussian per axis, σ = `--noise-m` for the upper body and
//!   1.75 σ for the lower body (legs are far and often occluded in a head-mounted view); with
//!   probability `--outliers` a joint is instead off by 15-30 cm in a random direction;
//! - 2D (the heatmaps): the projection of truth plus an independent 3D error of σ/2 (2D
//!   detections are better than lifted depth), outliers 30-60 px off; each heatmap is a
//!   unit-peak Gaussian around it, σ = 1 + 2·(σ_joint / 5 cm) cells, growing with the noise
//!   (64 × 64 cells, crop S = 256, EgoWholeMocap's calibration).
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
use egopose::metrics::{self, Pose};
use egopose::mocap::{ImportOptions, import_path};
use egopose::prior::{self, J, Segment, T};
use egopose::skeleton::Joint;
use egopose::solve::{Config, HeatmapView, NoPrior, Observation, Solver, Status, Weights};
use glam::Vec3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Instant;

const USAGE: &str = "\
usage: egopose solve eval [--data ../shared/data] [--split models/train/split.toml]
                          [--part report|tune|all] [--seed 1] [--noise-m 0.04] [--outliers 0.03]
                          [--iterations 5] [--w-heatmap X] [--w-pose X] [--w-accel X]
                          [--w-bone X] [--w-latent X] [--w-keypoint X] [--ablations]

eval   adds synthetic detector noise to the validation clips' camera-frame ground truth and
       prints PA-MPJPE, MPJPE and jitter of the noisy input, Gaussian smoothing (sigma 1 frame),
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
    outliers: f64,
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
        noise_m: 0.04,
        outliers: 0.03,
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
            Long("iterations") => o.cfg.iterations = p.value()?.parse()?,
            Long("w-heatmap") => w.heatmap = p.value()?.parse()?,
            Long("w-keypoint") => w.keypoint = p.value()?.parse()?,
            Long("w-pose") => w.pose = p.value()?.parse()?,
            Long("w-accel") => w.accel = p.value()?.parse()?,
            Long("w-bone") => w.bone = p.value()?.parse()?,
            Long("w-latent") => w.latent = p.value()?.parse()?,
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

const SIDE: usize = 64;

struct Noisy {
    detected: Segment,
    keypoints: [[[f32; 2]; J]; T],
    heatmaps: Vec<f32>,
}

fn gauss(rng: &mut ChaCha8Rng) -> f32 {
    let v: f64 = StandardNormal.sample(rng);
    v as f32
}

fn random_dir(rng: &mut ChaCha8Rng) -> Vec3 {
    Vec3::new(gauss(rng), gauss(rng), gauss(rng)).normalize_or(Vec3::X)
}

fn synthesize(
    truth: &Segment,
    o: &Opts,
    calib: &Calibration,
    crop: CropMap,
    rng: &mut ChaCha8Rng,
) -> Noisy {
    let mut detected = *truth;
    let mut keypoints = [[[f32::NAN; 2]; J]; T];
    let mut heatmaps = vec![0.0f32; T * J * SIDE * SIDE];
    let view_crop = crop;
    for t in 0..T {
        for j in 0..J {
            let lower = Joint::ALL[j].is_lower_body();
            let sigma = o.noise_m * if lower { 1.75 } else { 1.0 };
            let p = Vec3::from(truth[t][j]);
            let e3 = if rng.random::<f64>() < o.outliers {
                random_dir(rng) * (0.15 + 0.15 * rng.random::<f32>())
            } else {
                Vec3::new(gauss(rng), gauss(rng), gauss(rng)) * sigma
            };
            detected[t][j] = (p + e3).to_array();
            let e2 = Vec3::new(gauss(rng), gauss(rng), gauss(rng)) * (0.5 * sigma);
            let Some(mut px) = calib.project(p + e2) else {
                continue;
            };
            if rng.random::<f64>() < o.outliers {
                let d = random_dir(rng);
                px += glam::Vec2::new(d.x, d.y).normalize_or(glam::Vec2::X)
                    * (30.0 + 30.0 * rng.random::<f32>());
            }
            keypoints[t][j] = px.to_array();
            let sig_cells = 1.0 + 2.0 * sigma / 0.05;
            let q = {
                let c = view_crop.to_crop(px);
                (c + glam::Vec2::splat(0.5)) * (SIDE as f32 / view_crop.side() as f32)
                    - glam::Vec2::splat(0.5)
            };
            let m = &mut heatmaps[(t * J + j) * SIDE * SIDE..(t * J + j + 1) * SIDE * SIDE];
            let r = (4.0 * sig_cells).ceil() as i32;
            let (cx, cy) = (q.x.round() as i32, q.y.round() as i32);
            for row in (cy - r).max(0)..(cy + r + 1).min(SIDE as i32) {
                for col in (cx - r).max(0)..(cx + r + 1).min(SIDE as i32) {
                    let d2 = (col as f32 - q.x).powi(2) + (row as f32 - q.y).powi(2);
                    m[row as usize * SIDE + col as usize] =
                        (-d2 / (2.0 * sig_cells * sig_cells)).exp();
                }
            }
        }
    }
    Noisy {
        detected,
        keypoints,
        heatmaps,
    }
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
    let crop = CropMap::new(&calib, 4 * SIDE as u32);
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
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
    for file in &clips {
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
            let noisy = synthesize(&truth, o, &calib, crop, &mut rng);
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
        "egopose solve eval: {} clips ({} part of {}), {} frames, {} segments; noise sigma {} m upper / {} m lower body, outliers {}; seed {}",
        clips.len(),
        o.part,
        o.split.display(),
        frames,
        frames / T,
        o.noise_m,
        o.noise_m * 1.75,
        o.outliers,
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

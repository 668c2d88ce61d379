//! `egopose local eval|overlay`: the local model (tract runner, preprocessing, decoding) on the
//! simulated test split and on real fisheye frames.
//!
//! **eval**: [`egopose::tools::eval::local`] (the work and its doc); this file parses and
//! prints.
//!
//! **overlay** runs the model on real JPEGs (`--images`, searched like `egopose overlay`) with
//! a given calibration and draws the decoded skeleton (right red, left blue, neck green; joint
//! discs sized by confidence) with the image circle, plus `<name>_input.png`: the 256 × 256
//! input the model saw, with the skeleton in crop coordinates.
#![allow(clippy::needless_range_loop)] // (frame, joint) index math over parallel arrays reads plainer

use anyhow::{Context, Result, bail};
use egopose::camera::Calibration;
use egopose::device::tract::{Precision, TractModel};
use egopose::hal::{Frame, PixelFormat};
use egopose::local::decode::{Decoder, LocalPose};
use egopose::local::preprocess::INPUT_LEN;
use egopose::local::{INPUT_SIDE, J, LocalModel, LocalOutput};
use egopose::skeleton::BONES;
use egopose::tools::eval::local::{self, LocalEvalOptions};
use egopose::tools::viz::{Canvas, colour, side_colour};
use glam::Vec2;
use std::ffi::OsString;
use std::path::PathBuf;

const USAGE: &str = "\
usage: egopose local eval --data DIR [--split test|val|train] [--precision f32|int8|both]
                          [--stride N] [--models DIR] [--split-file FILE] [--calib FILE]
       egopose local overlay --images PATH --calib FILE --out DIR [--precision f32|int8]
                          [--models DIR]
       egopose local time [--precision f32|int8|both] [--models DIR] [--runs N]

eval      PCK@10px (256 crop), median 2D error, MPJPE and PA-MPJPE of the lifted joints, depth
          MAE, per joint and per motion type, on a dataset of `egopose render dataset`; the test
          split is the clips of models/train/split.toml (as the training recipe); per band
          of the body's tilt from upright too when every shard has tilt_deg.npy
          (python3 models/train/tilt_labels.py --data DIR).
          --stride N evaluates every N-th frame of each shard (default 1).
overlay   draws the decoded skeleton on real fisheye JPEGs (PNG per image, plus the model input);
          a model with a visibility head draws the joints it calls hidden (P < 0.5) as rings
          and prints its P(visible) per joint.
time      tract alone, one thread: 3 warm-up runs, then --runs N (default 200) timed runs on
          the fixed input of egopose::device::tract::timing_input; one JSON line per precision
          (wall-clock per run: median, 10th and 90th percentile; thread CPU time per run over
          all the runs; ms).
          scripts/runtime_bench.py runs it beside onnxruntime on the same files.
--models DIR   load DIR/pose_f32.onnx and DIR/pose_int8.onnx (not checked against the manifest)
               instead of the embedded models.
";

/// Entry point of `egopose local`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let mut it = args.into_iter();
    match it.next().as_ref().and_then(|s| s.to_str()) {
        Some("eval") => eval(parse(it.collect())?),
        Some("overlay") => overlay(parse(it.collect())?),
        Some("time") => time(parse(it.collect())?),
        Some("-h" | "--help" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown `local` command {other:?}\n\n{USAGE}"),
    }
}

struct Opts {
    data: Option<PathBuf>,
    split: String,
    precisions: Vec<Precision>,
    stride: usize,
    models: Option<PathBuf>,
    split_file: PathBuf,
    calib: Option<PathBuf>,
    images: Option<PathBuf>,
    out: Option<PathBuf>,
    runs: usize,
}

fn parse(args: Vec<OsString>) -> Result<Opts> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut o = Opts {
        data: None,
        split: "test".into(),
        precisions: Precision::ALL.to_vec(),
        stride: 1,
        models: None,
        split_file: "models/train/split.toml".into(),
        calib: None,
        images: None,
        out: None,
        runs: 200,
    };
    while let Some(arg) = p.next()? {
        match arg {
            Long("data") => o.data = Some(p.value()?.into()),
            Long("split") => o.split = p.value()?.parse()?,
            Long("precision") => {
                let v: String = p.value()?.parse()?;
                o.precisions = match v.as_str() {
                    "both" => Precision::ALL.to_vec(),
                    one => vec![one.parse().map_err(anyhow::Error::msg)?],
                };
            }
            Long("stride") => o.stride = p.value()?.parse()?,
            Long("runs") => o.runs = p.value()?.parse()?,
            Long("models") => o.models = Some(p.value()?.into()),
            Long("split-file") => o.split_file = p.value()?.into(),
            Long("calib") => o.calib = Some(p.value()?.into()),
            Long("images") => o.images = Some(p.value()?.into()),
            Long("out") => o.out = Some(p.value()?.into()),
            Short('h') | Long("help") => {
                print!("{USAGE}");
                std::process::exit(0);
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    if !["test", "val", "train"].contains(&o.split.as_str()) {
        bail!("--split must be test, val or train, not {:?}", o.split);
    }
    if o.stride == 0 {
        bail!("--stride must be at least 1");
    }
    if o.runs == 0 {
        bail!("--runs must be at least 1");
    }
    Ok(o)
}

fn load_model(o: &Opts, precision: Precision, calib: &Calibration) -> Result<TractModel> {
    local::load_model(o.models.as_deref(), precision, calib)
}

fn eval(o: Opts) -> Result<()> {
    let data = o.data.clone().context("--data DIR is required")?;
    let calib = match &o.calib {
        Some(p) => crate::cli::calib::load_calibration(p)?,
        None => Calibration::default_egowholemocap(),
    };
    let report = local::evaluate(&LocalEvalOptions {
        data,
        split: o.split.clone(),
        split_file: o.split_file.clone(),
        precisions: o.precisions.clone(),
        stride: o.stride,
        models: o.models.clone(),
        calib,
    })?;
    print!("{report}");
    Ok(())
}

// ---------------------------------------------------------------- time

/// Nanoseconds this thread has run on a CPU (Linux schedstat), if readable.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// (median, 10th, 90th percentile) of `v`.
fn spread(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    (q(0.5), q(0.1), q(0.9))
}

fn time(o: Opts) -> Result<()> {
    let calib = Calibration::default_egowholemocap();
    let input = egopose::device::tract::timing_input();
    let mut out = Box::new(LocalOutput::zeroed());
    for &precision in &o.precisions {
        let mut model = load_model(&o, precision, &calib)?;
        let mut run = |m: &mut TractModel| {
            m.run_input(&input, &mut out)
                .map_err(|e| anyhow::anyhow!("{}: run failed: {e:?}", m.label()))
        };
        for _ in 0..3 {
            run(&mut model)?;
        }
        let mut wall = Vec::with_capacity(o.runs);
        let cpu0 = thread_cpu_ns();
        for _ in 0..o.runs {
            let t = std::time::Instant::now();
            run(&mut model)?;
            wall.push(t.elapsed().as_secs_f64() * 1e3);
        }
        // schedstat advances in scheduler ticks on some kernels (4 ms on the build VM), so CPU
        // time is only meaningful summed over all the runs.
        let cpu_mean = match (cpu0, thread_cpu_ns()) {
            (Some(a), Some(b)) => Some((b - a) as f64 * 1e-6 / o.runs as f64),
            _ => None,
        };
        let (m, lo, hi) = spread(&mut wall);
        println!(
            "{}",
            serde_json::json!({
                "runtime": "tract",
                "precision": precision.name(),
                "model": model.label(),
                "runs": o.runs,
                "wall_ms": {"median": m, "p10": lo, "p90": hi},
                "cpu_ms_mean": cpu_mean,
                "cpu": egopose::device::tract::cpu_features(),
            })
        );
    }
    Ok(())
}

// ---------------------------------------------------------------- overlay

/// Bones by side, joints as discs sized by confidence; a joint the model's visibility head
/// calls hidden (P(visible) < 0.5) is a ring.
fn draw_skeleton(
    canvas: &mut Canvas,
    px: &[[f32; 2]; J],
    conf: &[f32; J],
    visible: &[f32; J],
    scale: f32,
) {
    for &(a, b) in BONES.iter() {
        let col = if side_colour(b) == colour::GREEN {
            side_colour(a)
        } else {
            side_colour(b)
        };
        canvas.line(px[a], px[b], 2.0 * scale, col);
    }
    for j in 0..J {
        let r = scale * (2.0 + 6.0 * conf[j]);
        canvas.disc(px[j][0], px[j][1], r + scale, colour::WHITE);
        canvas.disc(px[j][0], px[j][1], r, side_colour(j));
        if visible[j] < 0.5 {
            canvas.disc(px[j][0], px[j][1], 0.5 * r, colour::BLACK);
        }
    }
}

fn overlay(o: Opts) -> Result<()> {
    let (Some(images), Some(calib_path), Some(out)) = (&o.images, &o.calib, &o.out) else {
        bail!("--images, --calib and --out are required\n\n{USAGE}");
    };
    let calib = crate::cli::calib::load_calibration(calib_path)?;
    let precision = *o.precisions.first().expect("one");
    if o.precisions.len() > 1 {
        log::info!("overlay uses one precision: {}", precision.name());
    }
    let files = super::overlay::find_jpegs(images)?;
    if files.is_empty() {
        bail!("no JPEG files found under {}", images.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // One runner per image geometry (the SceneEgo 1024 x 1024 crops shift the centre).
    let mut runners: Vec<(u32, u32, TractModel, Decoder, Calibration)> = Vec::new();
    let mut output = Box::new(LocalOutput::zeroed());
    let mut pose = LocalPose::zeroed();
    for (file, name) in files {
        let mut canvas = super::overlay::decode(&file)?;
        let (w, h) = (canvas.width(), canvas.height());
        let c = super::overlay::fit_to_image(&calib, w, h).with_context(|| {
            format!("{}: the calibration does not fit the image", file.display())
        })?;
        if !runners.iter().any(|r| (r.0, r.1) == (w, h)) {
            runners.push((w, h, load_model(&o, precision, &c)?, Decoder::new(&c), c));
        }
        let (_, _, model, decoder, c) = runners
            .iter_mut()
            .find(|r| (r.0, r.1) == (w, h))
            .expect("just added");
        // Luma (BT.601) of the RGB JPEG: the sensor's GREY8.
        let grey: Vec<u8> = canvas
            .rgb()
            .chunks_exact(3)
            .map(|p| {
                (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32).round() as u8
            })
            .collect();
        let frame = Frame::new_checked(0, 0, w, h, w, PixelFormat::Grey8, &grey)
            .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        let t0 = std::time::Instant::now();
        model
            .infer(&frame, &mut output)
            .with_context(|| format!("{}", file.display()))?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        decoder
            .decode(&output, &mut pose)
            .with_context(|| format!("{}", file.display()))?;

        // The sensor image with the circle and the skeleton.
        canvas.circle(c.centre().x, c.centre().y, c.radius(), 3.0, colour::YELLOW);
        draw_skeleton(
            &mut canvas,
            &pose.pixels,
            &pose.confidence,
            &pose.visibility,
            2.0,
        );
        let dst = out.join(format!("{name}.png"));
        canvas
            .write_png(&dst)
            .with_context(|| format!("writing {}", dst.display()))?;

        // What the model saw, 2x, with the skeleton in crop coordinates.
        let mut input = Box::new([0.0f32; INPUT_LEN]);
        model.preprocessor().run(&frame, &mut input)?;
        let k = 2u32;
        let side = INPUT_SIDE as u32 * k;
        let mut small = Canvas::new(side, side, colour::BLACK);
        for r in 0..side {
            for col in 0..side {
                let v = (input[(r / k) as usize * INPUT_SIDE + (col / k) as usize] * 255.0) as u8;
                small.put(col as i64, r as i64, [v, v, v]);
            }
        }
        let crop = model.preprocessor().crop_map();
        let mut cpx = [[0.0f32; 2]; J];
        for j in 0..J {
            let q = crop.to_crop(Vec2::from(pose.pixels[j]));
            cpx[j] = [(q.x + 0.5) * k as f32 - 0.5, (q.y + 0.5) * k as f32 - 0.5];
        }
        draw_skeleton(&mut small, &cpx, &pose.confidence, &pose.visibility, 1.0);
        let dst = out.join(format!("{name}_input.png"));
        small
            .write_png(&dst)
            .with_context(|| format!("writing {}", dst.display()))?;

        let mean_conf = pose.confidence.iter().sum::<f32>() / J as f32;
        let depth: Vec<String> = output.depth_m.iter().map(|d| format!("{d:.2}")).collect();
        println!(
            "{name}: {w}x{h}, {ms:.0} ms, mean confidence {mean_conf:.2} (min {:.2}, max {:.2}); \
             neck ({:.0}, {:.0}), r_toe ({:.0}, {:.0}), l_toe ({:.0}, {:.0}) px; depths [{}] m",
            pose.confidence
                .iter()
                .copied()
                .fold(f32::INFINITY, f32::min),
            pose.confidence.iter().copied().fold(0.0, f32::max),
            pose.pixels[0][0],
            pose.pixels[0][1],
            pose.pixels[10][0],
            pose.pixels[10][1],
            pose.pixels[14][0],
            pose.pixels[14][1],
            depth.join(", ")
        );
        if pose.visibility.iter().any(|&v| v != 1.0) {
            let vis: Vec<String> = (0..J)
                .map(|j| format!("{} {:.2}", egopose::skeleton::NAMES[j], pose.visibility[j]))
                .collect();
            println!(
                "  P(visible), the model's visibility head: {}",
                vis.join(", ")
            );
        }
    }
    Ok(())
}

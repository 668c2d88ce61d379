//! `egopose local eval|overlay`: the local model (tract runner, preprocessing, decoding) on the
//! simulated test split and on real fisheye frames.
//!
//! **eval** runs the embedded models (or `--models DIR`, unchecked) through the device path
//! (frame → [`Preprocessor`] → tract → [`Decoder`]) on a dataset written by `egopose render
//! dataset` (docs/dataset.md) and prints, per precision:
//! - **PCK@10 px**: share of joints whose decoded 2D joint is within 10 px of the truth in the
//!   256 × 256 model input (40 px in the 1280 × 1024 sensor for the shipped 1024 px circle; the
//!   lead's training recipe reports the same number), over joints whose truth projects
//!   (`joints_px` finite), and the median 2D error;
//! - **MPJPE** of the lifted 3D joints in the camera frame (no alignment: the camera frame is
//!   the one the pipeline uses) and **PA-MPJPE** (per-frame similarity Procrustes,
//!   [`egopose::metrics::pa_frame`]), over all 15 joints; the depth MAE;
//! - the same per joint and per motion type; and, with both precisions, int8 against f32.
//!
//! **Splits** are the training recipe's (models/train/train_local.py): a shard whose clip file
//! name is listed in `models/train/split.toml` is TEST; otherwise a shard the dataset marked
//! `val` is validation; the rest is training. **Motion type** of a test clip comes from its
//! `reason` line in split.toml, by the first keyword found in this order: idle; dance/salsa;
//! kick/karate/martial/cartwheel/handstand (kicks, martial arts, acrobatics); fall/getting
//! up (falls and getting up); playground/swing/climb; jump/leap/hop; walk/run/jog
//! (locomotion); wash (everyday arm motion); else other. The source folder (cmu_cc3, ...) is
//! printed as a second grouping.
//!
//! **overlay** runs the model on real JPEGs (`--images`, searched like `egopose overlay`) with
//! a given calibration and draws the decoded skeleton (right red, left blue, neck green; joint
//! discs sized by confidence) with the image circle, plus `<name>_input.png`: the 256 × 256
//! input the model saw, with the skeleton in crop coordinates.
#![allow(clippy::needless_range_loop)] // (frame, joint) index math over parallel arrays reads plainer

use anyhow::{Context, Result, bail};
use egopose::camera::Calibration;
use egopose::hal::{Frame, PixelFormat};
use egopose::local::decode::{Decoder, LocalPose};
use egopose::local::preprocess::INPUT_LEN;
use egopose::local::tract::{Precision, TractModel};
use egopose::local::{INPUT_SIDE, J, LocalModel, LocalOutput};
use egopose::skeleton::{BONES, NAMES};
use egopose::viz::{Canvas, Rgb, colour};
use glam::{DVec3, Vec2};
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

const USAGE: &str = "\
usage: egopose local eval --data DIR [--split test|val|train] [--precision f32|int8|both]
                          [--stride N] [--models DIR] [--split-file FILE] [--calib FILE]
       egopose local overlay --images PATH --calib FILE --out DIR [--precision f32|int8]
                          [--models DIR]

eval      PCK@10px (256 crop), median 2D error, MPJPE and PA-MPJPE of the lifted joints, depth
          MAE, per joint and per motion type, on a dataset of `egopose render dataset`; the test
          split is the clips of models/train/split.toml (as the training recipe).
          --stride N evaluates every N-th frame of each shard (default 1).
overlay   draws the decoded skeleton on real fisheye JPEGs (PNG per image, plus the model input).
--models DIR   load DIR/pose_f32.onnx and DIR/pose_int8.onnx (not checked against the manifest)
               instead of the embedded models.
";

/// Entry point of `egopose local`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let mut it = args.into_iter();
    match it.next().as_ref().and_then(|s| s.to_str()) {
        Some("eval") => eval(parse(it.collect())?),
        Some("overlay") => overlay(parse(it.collect())?),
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
    Ok(o)
}

fn load_model(o: &Opts, precision: Precision, calib: &Calibration) -> Result<TractModel> {
    let m = match &o.models {
        None => TractModel::from_embedded(precision, calib)?,
        Some(dir) => {
            let path = dir.join(Path::new(precision.model_path()).file_name().expect("name"));
            let bytes =
                std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            TractModel::from_onnx_bytes(&bytes, &path.display().to_string(), calib)?
        }
    };
    log::info!("loaded {}", m.label());
    Ok(m)
}

// ---------------------------------------------------------------- npy

struct Npy {
    shape: Vec<usize>,
    descr: String,
    data: Vec<u8>,
}

/// Reads a C-order `.npy` (v1/v2/v3) and checks its dtype and trailing shape.
fn read_npy(path: &Path, descr: &str, tail: &[usize]) -> Result<Npy> {
    let b = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let bad = |why: &str| anyhow::anyhow!("{}: not a usable .npy file: {why}", path.display());
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err(bad("no NUMPY magic"));
    }
    let (len, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes(b[8..12].try_into()?) as usize, 12),
        v => return Err(bad(&format!("version {v}"))),
    };
    let header = b
        .get(start..start + len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| bad("truncated header"))?;
    let value = |key: &str| -> Result<&str> {
        let i = header
            .find(key)
            .ok_or_else(|| bad(&format!("no {key} in the header")))?;
        Ok(header[i + key.len()..].trim_start_matches([':', ' ', '\'']))
    };
    if !value("'fortran_order'")?.starts_with("False") {
        return Err(bad("Fortran order"));
    }
    let d = value("'descr'")?;
    let d = &d[..d.find('\'').ok_or_else(|| bad("descr"))?];
    if d != descr {
        return Err(bad(&format!("dtype {d}, expected {descr}")));
    }
    let s = value("'shape'")?;
    let s = &s[1..s.find(')').ok_or_else(|| bad("shape"))?];
    let shape: Vec<usize> = s
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad("shape"))?;
    if shape.len() != tail.len() + 1 || shape[1..] != *tail {
        return Err(bad(&format!("shape {shape:?}, expected [N, {tail:?}]")));
    }
    let elem = if descr == "|u1" { 1 } else { 4 };
    let data = b[start + len..].to_vec();
    if data.len() != shape.iter().product::<usize>() * elem {
        return Err(bad("data length does not match the shape"));
    }
    Ok(Npy {
        shape,
        descr: d.to_string(),
        data,
    })
}

impl Npy {
    fn f32s(&self) -> Vec<f32> {
        debug_assert_eq!(self.descr, "<f4");
        self.data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }
}

// ---------------------------------------------------------------- split and motion types

struct TestClip {
    /// Path relative to shared/data, e.g. `cmu_jump/09_06.txt`.
    path: String,
    reason: String,
}

/// `clip = "..."` and the `reason = "..."` that follows it, in order.
fn split_file(path: &Path) -> Result<Vec<TestClip>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut v: Vec<TestClip> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        let Some((key, val)) = l.split_once('=') else {
            continue;
        };
        let key = key.trim();
        if key != "clip" && key != "reason" {
            continue;
        }
        let val = val.trim();
        let s = val
            .strip_prefix('"')
            .and_then(|s| s.strip_suffix('"'))
            .with_context(|| format!("{}:{}: {key} is not a string", path.display(), i + 1))?;
        if key == "clip" {
            v.push(TestClip {
                path: s.to_string(),
                reason: String::new(),
            });
        } else if let Some(last) = v.last_mut() {
            last.reason = s.to_string();
        }
    }
    if v.is_empty() {
        bail!("{}: no clip = \"...\" line", path.display());
    }
    Ok(v)
}

/// The motion type of a test clip, from its reason (module doc).
fn motion_type(reason: &str) -> &'static str {
    let r = reason.to_lowercase();
    let groups: [(&[&str], &str); 8] = [
        (&["idle"], "idle standing"),
        (&["dance", "salsa"], "dance"),
        (
            &["kick", "karate", "martial", "cartwheel", "handstand"],
            "kicks, martial arts, acrobatics",
        ),
        (&["fall", "getting up"], "falls, getting up"),
        (&["playground", "swing", "climb"], "playground"),
        (&["jump", "leap", "hop"], "jumps"),
        (&["walk", "run", "jog"], "locomotion"),
        (&["wash"], "everyday arm motion"),
    ];
    groups
        .iter()
        .find(|(keys, _)| keys.iter().any(|k| r.contains(k)))
        .map_or("other", |(_, name)| name)
}

fn file_name(p: &str) -> &str {
    p.rsplit('/').next().unwrap_or(p)
}

// ---------------------------------------------------------------- eval

#[derive(serde::Deserialize)]
struct Index {
    shards: Vec<Shard>,
}

#[derive(serde::Deserialize)]
struct Shard {
    dir: String,
    clip: String,
    split: String,
}

#[derive(serde::Deserialize)]
struct Meta {
    side: u32,
    calibration: MetaCalib,
}

#[derive(serde::Deserialize)]
struct MetaCalib {
    width: u32,
    height: u32,
    centre: [f64; 2],
    image_circle_radius: f64,
}

/// Per-joint sums of one group of frames.
#[derive(Clone, Default)]
struct Acc {
    frames: usize,
    /// PCK hits and joints with a projectable truth, per joint.
    hits: [usize; J],
    seen: [usize; J],
    err2d: Vec<f32>,
    mpjpe: [f64; J],
    pa: [f64; J],
    depth_abs: [f64; J],
}

impl Acc {
    fn total(a: &[f64; J]) -> f64 {
        a.iter().sum::<f64>()
    }
    fn pck(&self) -> f64 {
        100.0 * self.hits.iter().sum::<usize>() as f64
            / self.seen.iter().sum::<usize>().max(1) as f64
    }
    fn mm(&self, a: &[f64; J]) -> f64 {
        1e3 * Self::total(a) / (self.frames * J).max(1) as f64
    }
    fn median2d(&mut self) -> f64 {
        if self.err2d.is_empty() {
            return f64::NAN;
        }
        self.err2d.sort_by(f32::total_cmp);
        self.err2d[self.err2d.len() / 2] as f64
    }
}

const PCK_PX: f32 = 10.0;

struct Predictions {
    pixels_crop: Vec<[[f32; 2]; J]>,
    joints: Vec<[[f32; 3]; J]>,
}

fn eval(o: Opts) -> Result<()> {
    let data = o.data.clone().context("--data DIR is required")?;
    let calib = match &o.calib {
        Some(p) => super::calib::load_calibration(p)?,
        None => Calibration::default_egowholemocap(),
    };
    let index_path = data.join("dataset.json");
    let index: Index = serde_json::from_slice(
        &std::fs::read(&index_path).with_context(|| format!("reading {}", index_path.display()))?,
    )
    .with_context(|| format!("parsing {}", index_path.display()))?;
    let tests = split_file(&o.split_file)?;
    let test_of = |clip: &str| tests.iter().find(|t| file_name(&t.path) == clip);
    let split_of = |s: &Shard| {
        if test_of(&s.clip).is_some() {
            "test"
        } else if s.split == "val" {
            "val"
        } else {
            "train"
        }
    };
    let shards: Vec<&Shard> = index
        .shards
        .iter()
        .filter(|s| split_of(s) == o.split)
        .collect();
    if shards.is_empty() {
        bail!("{}: no {} shard", data.display(), o.split);
    }
    let crop = egopose::camera::CropMap::new(&calib, INPUT_SIDE as u32);
    let decoder = Decoder::new(&calib);

    // Labels and images, shard by shard (images are read again per precision: 64 KiB/frame).
    struct Labels {
        group: String,
        source: String,
        uv: Vec<[[f32; 2]; J]>,
        cam: Vec<[[f32; 3]; J]>,
        depth: Vec<[f32; J]>,
    }
    let mut labels = Vec::new();
    for s in &shards {
        let dir = data.join(&s.dir);
        let meta_path = dir.join("meta.json");
        let meta: Meta = serde_json::from_slice(
            &std::fs::read(&meta_path)
                .with_context(|| format!("reading {}", meta_path.display()))?,
        )
        .with_context(|| format!("parsing {}", meta_path.display()))?;
        let mc = &meta.calibration;
        let cp = calib.params();
        if meta.side != INPUT_SIDE as u32
            || (mc.width, mc.height) != (cp.width, cp.height)
            || (mc.centre[0] - cp.centre[0]).abs() > 1e-3
            || (mc.centre[1] - cp.centre[1]).abs() > 1e-3
            || (mc.image_circle_radius - cp.image_circle_radius).abs() > 1e-3
        {
            bail!(
                "{}: rendered at side {} with calibration {}x{} centre {:?} radius {}; this \
                 evaluation uses side {INPUT_SIDE} and {}x{} centre {:?} radius {} (--calib)",
                meta_path.display(),
                meta.side,
                mc.width,
                mc.height,
                mc.centre,
                mc.image_circle_radius,
                cp.width,
                cp.height,
                cp.centre,
                cp.image_circle_radius
            );
        }
        let uv = read_npy(&dir.join("joints_px.npy"), "<f4", &[J, 2])?.f32s();
        let cam = read_npy(&dir.join("joints_cam.npy"), "<f4", &[J, 3])?.f32s();
        let depth = read_npy(&dir.join("depth_m.npy"), "<f4", &[J])?.f32s();
        let n = depth.len() / J;
        let mut l = Labels {
            group: test_of(&s.clip).map_or_else(
                || "(not a test clip)".into(),
                |t| motion_type(&t.reason).into(),
            ),
            source: test_of(&s.clip).map_or_else(
                || "?".into(),
                |t| t.path.split('/').next().unwrap_or("?").to_string(),
            ),
            uv: Vec::new(),
            cam: Vec::new(),
            depth: Vec::new(),
        };
        for k in (0..n).step_by(o.stride) {
            let mut u = [[0.0f32; 2]; J];
            let mut c = [[0.0f32; 3]; J];
            let mut d = [0.0f32; J];
            for j in 0..J {
                u[j] = [uv[(k * J + j) * 2], uv[(k * J + j) * 2 + 1]];
                c[j] = [
                    cam[(k * J + j) * 3],
                    cam[(k * J + j) * 3 + 1],
                    cam[(k * J + j) * 3 + 2],
                ];
                d[j] = depth[k * J + j];
            }
            l.uv.push(u);
            l.cam.push(c);
            l.depth.push(d);
        }
        labels.push(l);
    }
    let frames: usize = labels.iter().map(|l| l.uv.len()).sum();
    println!(
        "local eval: {} split of {}: {} shards, {frames} frames (stride {}); PCK at {PCK_PX} px \
         of the {INPUT_SIDE} px input = {:.0} sensor px",
        o.split,
        data.display(),
        shards.len(),
        o.stride,
        PCK_PX / crop.scale()
    );

    let mut all_preds: BTreeMap<&'static str, Predictions> = BTreeMap::new();
    for &precision in &o.precisions {
        let mut model = load_model(&o, precision, &calib)?;
        let mut out = Box::new(LocalOutput::zeroed());
        let mut pose = LocalPose::zeroed();
        let mut preds = Predictions {
            pixels_crop: Vec::with_capacity(frames),
            joints: Vec::with_capacity(frames),
        };
        let bar = indicatif::ProgressBar::new(frames as u64);
        let t0 = std::time::Instant::now();
        for s in &shards {
            let path = data.join(&s.dir).join("images.npy");
            let images = read_npy(&path, "|u1", &[INPUT_SIDE, INPUT_SIDE])?;
            for k in (0..images.shape[0]).step_by(o.stride) {
                let img = &images.data[k * INPUT_LEN..(k + 1) * INPUT_LEN];
                let f = Frame::new_checked(
                    k as u64,
                    0,
                    INPUT_SIDE as u32,
                    INPUT_SIDE as u32,
                    INPUT_SIDE as u32,
                    PixelFormat::Grey8,
                    img,
                )
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                model
                    .infer(&f, &mut out)
                    .with_context(|| format!("{} frame {k}", path.display()))?;
                decoder
                    .decode(&out, &mut pose)
                    .with_context(|| format!("{} frame {k}", path.display()))?;
                let mut px = [[0.0f32; 2]; J];
                for j in 0..J {
                    px[j] = crop.to_crop(Vec2::from(pose.pixels[j])).to_array();
                }
                preds.pixels_crop.push(px);
                preds.joints.push(pose.joints_cam);
                bar.inc(1);
            }
        }
        bar.finish_and_clear();
        let ms = t0.elapsed().as_secs_f64() * 1e3 / frames as f64;

        let mut overall = Acc::default();
        let mut by_group: BTreeMap<String, Acc> = BTreeMap::new();
        let mut by_source: BTreeMap<String, Acc> = BTreeMap::new();
        let mut i = 0;
        for l in &labels {
            for k in 0..l.uv.len() {
                let mut a = Acc {
                    frames: 1,
                    ..Acc::default()
                };
                score(
                    &preds.pixels_crop[i],
                    &preds.joints[i],
                    &l.uv[k],
                    &l.cam[k],
                    &l.depth[k],
                    &mut a,
                )?;
                for acc in [
                    &mut overall,
                    by_group.entry(l.group.clone()).or_default(),
                    by_source.entry(l.source.clone()).or_default(),
                ] {
                    merge(acc, &a);
                }
                i += 1;
            }
        }
        println!(
            "\n== {} ({}; {ms:.1} ms/frame wall clock incl. preprocess + decode, this machine)",
            precision.name(),
            model.label()
        );
        let med = overall.median2d();
        println!(
            "overall: PCK@{PCK_PX}px {:.1} %, median 2D {:.2} px, MPJPE {:.1} mm, PA-MPJPE {:.1} mm, depth MAE {:.1} mm",
            overall.pck(),
            med,
            overall.mm(&overall.mpjpe),
            overall.mm(&overall.pa),
            overall.mm(&overall.depth_abs)
        );
        println!(
            "{:<12} {:>7} {:>9} {:>9} {:>9}",
            "joint", "PCK %", "MPJPE mm", "PA mm", "depth mm"
        );
        for j in 0..J {
            println!(
                "{:<12} {:>7.1} {:>9.1} {:>9.1} {:>9.1}",
                NAMES[j],
                100.0 * overall.hits[j] as f64 / overall.seen[j].max(1) as f64,
                1e3 * overall.mpjpe[j] / overall.frames as f64,
                1e3 * overall.pa[j] / overall.frames as f64,
                1e3 * overall.depth_abs[j] / overall.frames as f64
            );
        }
        for (title, groups) in [("motion type", &mut by_group), ("source", &mut by_source)] {
            println!(
                "{title:<32} {:>7} {:>7} {:>9} {:>9} {:>9}",
                "frames", "PCK %", "med px", "MPJPE mm", "PA mm"
            );
            for (name, a) in groups.iter_mut() {
                let med = a.median2d();
                println!(
                    "{name:<32} {:>7} {:>7.1} {:>9.2} {:>9.1} {:>9.1}",
                    a.frames,
                    a.pck(),
                    med,
                    a.mm(&a.mpjpe),
                    a.mm(&a.pa)
                );
            }
        }
        all_preds.insert(precision.name(), preds);
    }
    if let (Some(a), Some(b)) = (all_preds.get("f32"), all_preds.get("int8")) {
        let (mut dpx, mut d3, mut n) = (0.0f64, 0.0f64, 0usize);
        for (i, (pa, pb)) in a.pixels_crop.iter().zip(&b.pixels_crop).enumerate() {
            for j in 0..J {
                dpx += (Vec2::from(pa[j]) - Vec2::from(pb[j])).length() as f64;
                d3 += (DVec3::from(a.joints[i][j].map(f64::from))
                    - DVec3::from(b.joints[i][j].map(f64::from)))
                .length();
                n += 1;
            }
        }
        println!(
            "\nint8 vs f32: mean |2D difference| {:.2} px (256 input), mean |3D difference| {:.1} mm",
            dpx / n as f64,
            1e3 * d3 / n as f64
        );
    }
    Ok(())
}

fn merge(acc: &mut Acc, a: &Acc) {
    acc.frames += a.frames;
    for j in 0..J {
        acc.hits[j] += a.hits[j];
        acc.seen[j] += a.seen[j];
        acc.mpjpe[j] += a.mpjpe[j];
        acc.pa[j] += a.pa[j];
        acc.depth_abs[j] += a.depth_abs[j];
    }
    acc.err2d.extend_from_slice(&a.err2d);
}

/// Scores one frame into `a` (frames = 1).
fn score(
    px: &[[f32; 2]; J],
    joints: &[[f32; 3]; J],
    uv: &[[f32; 2]; J],
    cam: &[[f32; 3]; J],
    depth: &[f32; J],
    a: &mut Acc,
) -> Result<()> {
    let (t, _) = egopose::metrics::pa_frame(joints, cam, 0)
        .map_err(|e| anyhow::anyhow!("PA alignment: {e:?}"))?;
    for j in 0..J {
        if uv[j][0].is_finite() && uv[j][1].is_finite() {
            let e = (Vec2::from(px[j]) - Vec2::from(uv[j])).length();
            a.seen[j] += 1;
            a.hits[j] += (e < PCK_PX) as usize;
            a.err2d.push(e);
        }
        let p = DVec3::from(joints[j].map(f64::from));
        let g = DVec3::from(cam[j].map(f64::from));
        a.mpjpe[j] += (p - g).length();
        a.pa[j] += (t.apply(p) - g).length();
        a.depth_abs[j] += (p.length() - depth[j] as f64).abs();
    }
    Ok(())
}

// ---------------------------------------------------------------- overlay

fn side_colour(j: usize) -> Rgb {
    match NAMES[j].as_bytes().first() {
        Some(b'r') | Some(b'R') => colour::RED,
        Some(b'l') | Some(b'L') => colour::BLUE,
        _ => colour::GREEN,
    }
}

fn draw_skeleton(canvas: &mut Canvas, px: &[[f32; 2]; J], conf: &[f32; J], scale: f32) {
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
    }
}

fn overlay(o: Opts) -> Result<()> {
    let (Some(images), Some(calib_path), Some(out)) = (&o.images, &o.calib, &o.out) else {
        bail!("--images, --calib and --out are required\n\n{USAGE}");
    };
    let calib = super::calib::load_calibration(calib_path)?;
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
        let c = super::overlay::fit_to_image(&calib, w, h)
            .with_context(|| format!("{}: calibration does not fit the image", file.display()))?;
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
        draw_skeleton(&mut canvas, &pose.pixels, &pose.confidence, 2.0);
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
        draw_skeleton(&mut small, &cpx, &pose.confidence, 1.0);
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
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_test_clip_has_a_motion_type() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/train/split.toml");
        let clips = split_file(&path).unwrap();
        assert!(clips.len() >= 20);
        for c in &clips {
            assert!(!c.reason.is_empty(), "{}", c.path);
            assert_ne!(motion_type(&c.reason), "other", "{}: {}", c.path, c.reason);
        }
        assert_eq!(motion_type("salsa, subject 60 (1 of 5)"), "dance");
        assert_eq!(
            motion_type("soccer kick (subject 10)"),
            "kicks, martial arts, acrobatics"
        );
        assert_eq!(motion_type("run/jog (subject 9)"), "locomotion");
        assert_eq!(motion_type("something new"), "other");
    }

    #[test]
    fn npy_reader_checks_dtype_and_shape() {
        let dir = std::env::temp_dir().join(format!("egopose_local_npy_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        egopose::sim::dataset::write_npy(&p, "<f4", &[2, 15], &[0u8; 2 * 15 * 4]).unwrap();
        assert_eq!(read_npy(&p, "<f4", &[15]).unwrap().shape, vec![2, 15]);
        let e = read_npy(&p, "|u1", &[15]).err().unwrap().to_string();
        assert!(e.contains("dtype <f4, expected |u1"), "{e}");
        let e = read_npy(&p, "<f4", &[15, 2]).err().unwrap().to_string();
        assert!(e.contains("shape [2, 15]"), "{e}");
        std::fs::write(&p, b"not numpy").unwrap();
        assert!(read_npy(&p, "<f4", &[15]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

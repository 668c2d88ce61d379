//! The local model (tract runner, preprocessing, decoding) on the simulated test split
//! (`egopose local eval`).
//!
//! Runs the embedded models (or a folder of unchecked ones) through the device path
//! (frame → [`crate::local::Preprocessor`] → tract → [`Decoder`]) on a dataset written by
//! `egopose render dataset` (docs/dataset.md) and scores, per precision:
//! - **PCK@10 px**: share of joints whose decoded 2D joint is within 10 px of the truth in the
//!   256 × 256 model input (40 px in the 1280 × 1024 sensor for the shipped 1024 px circle),
//!   over joints whose truth projects (`joints_px` finite), and the median 2D error;
//! - **MPJPE** of the lifted 3D joints in the camera frame (no alignment: the camera frame is
//!   the one the pipeline uses) and **PA-MPJPE** (per-frame similarity Procrustes,
//!   [`crate::metrics::pa_frame`]), over all 15 joints; the depth MAE;
//! - the same per joint and per motion type; and, with both precisions, int8 against f32;
//! - **confidence by visibility** (where the dataset has `visibility.npy`): per visibility code
//!   (visible, hidden by the body, outside the image, hidden by a room object) the joints'
//!   mean and median confidence as the records carry it (the shipped calibration, or the raw
//!   peak for an unknown model), the share at 0.5 or more and the PCK; and how well confidence
//!   separates visible joints from hidden ones (codes 1 and 3): the area under the ROC curve,
//!   pooled and per joint (0.5: no better than chance, 1: every visible joint above every
//!   hidden one).
//!   For a model with a visibility head (`LocalOutput::visibility`) the same table again for
//!   its P(visible).
//!
//! **Splits** are the training recipe's (models/train/train_local.py): a shard whose clip file
//! name is listed in the split file ([`crate::tools::split`]) is TEST; otherwise a shard the
//! dataset marked `val` is validation; the rest is training. **Motion type** of a test clip
//! comes from its `reason` ([`crate::tools::split::SplitClip::motion_type`]); the source folder
//! (cmu_cc3, ...) is a second grouping.
#![allow(clippy::needless_range_loop)] // (frame, joint) index math over parallel arrays

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use glam::{DVec3, Vec2};

use crate::camera::{Calibration, CropMap};
use crate::device::tract::{Precision, TractModel};
use crate::hal::{Frame, PixelFormat};
use crate::local::preprocess::INPUT_LEN;
use crate::local::{Decoder, INPUT_SIDE, J, LocalModel, LocalOutput, LocalPose};
use crate::skeleton::NAMES;
use crate::tools::npy::{self, Dtype};
use crate::tools::split::Split;

/// The PCK threshold, pixels of the 256 input.
pub const PCK_PX: f32 = 10.0;

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct LocalEvalOptions {
    /// The dataset folder (`dataset.json` and its shards).
    pub data: PathBuf,
    /// `test`, `val` or `train`.
    pub split: String,
    /// The split file that says which clips are test clips.
    pub split_file: PathBuf,
    /// The precisions, in order.
    pub precisions: Vec<Precision>,
    /// Every N-th frame of each shard.
    pub stride: usize,
    /// A folder of `pose_f32.onnx` / `pose_int8.onnx` to load (unchecked) instead of the
    /// embedded models.
    pub models: Option<PathBuf>,
    /// The calibration the dataset was rendered with.
    pub calib: Calibration,
}

/// Loads the model of `precision`: the embedded one, or `models/<file>` unchecked.
pub fn load_model(
    models: Option<&Path>,
    precision: Precision,
    calib: &Calibration,
) -> Result<TractModel> {
    let m = match models {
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
    fn merge(&mut self, a: &Acc) {
        self.frames += a.frames;
        for j in 0..J {
            self.hits[j] += a.hits[j];
            self.seen[j] += a.seen[j];
            self.mpjpe[j] += a.mpjpe[j];
            self.pa[j] += a.pa[j];
            self.depth_abs[j] += a.depth_abs[j];
        }
        self.err2d.extend_from_slice(&a.err2d);
    }
    fn group(&mut self, name: &str) -> GroupScore {
        GroupScore {
            name: name.to_string(),
            frames: self.frames,
            pck: self.pck(),
            median_px: self.median2d(),
            mpjpe_mm: self.mm(&self.mpjpe),
            pa_mm: self.mm(&self.pa),
            depth_mm: self.mm(&self.depth_abs),
        }
    }
}

/// Scores of a group of frames.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupScore {
    /// The group (`overall`, a motion type, a source folder).
    pub name: String,
    /// Frames in it.
    pub frames: usize,
    /// PCK@[`PCK_PX`], %.
    pub pck: f64,
    /// Median 2D error, px of the 256 input.
    pub median_px: f64,
    /// MPJPE, mm.
    pub mpjpe_mm: f64,
    /// PA-MPJPE, mm.
    pub pa_mm: f64,
    /// Depth MAE, mm.
    pub depth_mm: f64,
}

/// One joint's scores.
#[derive(Clone, Debug, PartialEq)]
pub struct JointScore {
    /// PCK, %.
    pub pck: f64,
    /// MPJPE, mm.
    pub mpjpe_mm: f64,
    /// PA-MPJPE, mm.
    pub pa_mm: f64,
    /// Depth MAE, mm.
    pub depth_mm: f64,
}

/// Confidence and PCK of the joints with one visibility code.
#[derive(Clone, Debug, PartialEq)]
pub struct VisibilityScore {
    /// The code (docs/dataset.md).
    pub code: u8,
    /// Joints (frame x joint) with it.
    pub joints: usize,
    /// Mean confidence.
    pub mean_conf: f64,
    /// Median confidence.
    pub median_conf: f64,
    /// Share with confidence at least 0.5, %.
    pub share_half: f64,
    /// PCK of those whose truth projects, %.
    pub pck: f64,
}

/// What visibility code `c` means (docs/dataset.md).
pub fn visibility_name(c: u8) -> &'static str {
    match c {
        0 => "visible",
        1 => "hidden by the body",
        2 => "outside the image",
        3 => "hidden by a room object",
        _ => "?",
    }
}

/// Area under the ROC curve of `score` separating `pos` from `neg` (Mann-Whitney, ties
/// counted half); `None` when either is empty.
pub fn auroc(pos: &[f32], neg: &[f32]) -> Option<f64> {
    if pos.is_empty() || neg.is_empty() {
        return None;
    }
    let mut all: Vec<(f32, bool)> = pos
        .iter()
        .map(|&v| (v, true))
        .chain(neg.iter().map(|&v| (v, false)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Sum of the positives' ranks (1-based, ties averaged).
    let (mut rank_sum, mut i) = (0.0f64, 0usize);
    while i < all.len() {
        let mut k = i;
        while k < all.len() && all[k].0 == all[i].0 {
            k += 1;
        }
        let mid = (i + 1 + k) as f64 / 2.0;
        rank_sum += mid * all[i..k].iter().filter(|e| e.1).count() as f64;
        i = k;
    }
    let (np, nn) = (pos.len() as f64, neg.len() as f64);
    Some((rank_sum - np * (np + 1.0) / 2.0) / (np * nn))
}

/// How the confidence relates to visibility.
#[derive(Clone, Debug, PartialEq)]
pub struct VisibilityReport {
    /// Per code present, in code order.
    pub codes: Vec<VisibilityScore>,
    /// AUROC of confidence, visible (0) against hidden (1, 3), all joints pooled.
    pub auroc: Option<f64>,
    /// The same per joint.
    pub auroc_joint: Vec<Option<f64>>,
}

/// One precision's scores.
#[derive(Clone, Debug)]
pub struct PrecisionReport {
    /// Which model.
    pub precision: Precision,
    /// Its label (file, hash).
    pub label: String,
    /// Wall time per frame, preprocessing and decoding included, ms.
    pub ms_per_frame: f64,
    /// All frames.
    pub overall: GroupScore,
    /// Per joint, Mo2Cap2 order.
    pub joints: Vec<JointScore>,
    /// Per motion type.
    pub by_motion: Vec<GroupScore>,
    /// Per source folder.
    pub by_source: Vec<GroupScore>,
    /// Per band of the body's tilt from upright ([`TILT_BANDS`]), when every shard has
    /// `tilt_deg.npy` (`models/train/tilt_labels.py`); empty otherwise.
    pub by_tilt: Vec<GroupScore>,
    /// Confidence by visibility (`None`: the dataset has no visibility labels).
    pub visibility: Option<VisibilityReport>,
    /// The visibility head's P(visible) by visibility (`None`: no labels, or a model without a
    /// visibility head, whose every joint reads 1).
    pub visibility_head: Option<VisibilityReport>,
}

/// The evaluation's result.
#[derive(Clone, Debug)]
pub struct LocalEvalReport {
    /// The split evaluated.
    pub split: String,
    /// The dataset.
    pub data: PathBuf,
    /// Shards and frames scored.
    pub shards: usize,
    /// Frames scored.
    pub frames: usize,
    /// The frame stride.
    pub stride: usize,
    /// [`PCK_PX`] in sensor pixels.
    pub pck_sensor_px: f64,
    /// Per precision.
    pub precisions: Vec<PrecisionReport>,
    /// With both precisions: mean |2D difference| (px of the input) and |3D difference| (mm).
    pub int8_vs_f32: Option<(f64, f64)>,
}

impl fmt::Display for LocalEvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "local eval: {} split of {}: {} shards, {} frames (stride {}); PCK at {PCK_PX} px \
             of the {INPUT_SIDE} px input = {:.0} sensor px",
            self.split,
            self.data.display(),
            self.shards,
            self.frames,
            self.stride,
            self.pck_sensor_px
        )?;
        for p in &self.precisions {
            writeln!(
                f,
                "\n== {} ({}; {:.1} ms/frame wall clock incl. preprocess + decode, this machine)",
                p.precision.name(),
                p.label,
                p.ms_per_frame
            )?;
            let o = &p.overall;
            writeln!(
                f,
                "overall: PCK@{PCK_PX}px {:.1} %, median 2D {:.2} px, MPJPE {:.1} mm, PA-MPJPE {:.1} mm, depth MAE {:.1} mm",
                o.pck, o.median_px, o.mpjpe_mm, o.pa_mm, o.depth_mm
            )?;
            writeln!(
                f,
                "{:<12} {:>7} {:>9} {:>9} {:>9}",
                "joint", "PCK %", "MPJPE mm", "PA mm", "depth mm"
            )?;
            for (j, s) in p.joints.iter().enumerate() {
                writeln!(
                    f,
                    "{:<12} {:>7.1} {:>9.1} {:>9.1} {:>9.1}",
                    NAMES[j], s.pck, s.mpjpe_mm, s.pa_mm, s.depth_mm
                )?;
            }
            for (title, groups) in [
                ("motion type", &p.by_motion),
                ("source", &p.by_source),
                ("body tilt from upright", &p.by_tilt),
            ] {
                if groups.is_empty() {
                    continue;
                }
                writeln!(
                    f,
                    "{title:<32} {:>7} {:>7} {:>9} {:>9} {:>9}",
                    "frames", "PCK %", "med px", "MPJPE mm", "PA mm"
                )?;
                for g in groups {
                    writeln!(
                        f,
                        "{:<32} {:>7} {:>7.1} {:>9.2} {:>9.1} {:>9.1}",
                        g.name, g.frames, g.pck, g.median_px, g.mpjpe_mm, g.pa_mm
                    )?;
                }
            }
            for (v, what) in [
                (&p.visibility, "confidence"),
                (&p.visibility_head, "visibility head"),
            ] {
                let Some(v) = v else { continue };
                writeln!(
                    f,
                    "{:<32} {:>7} {:>9} {:>9} {:>9} {:>7}",
                    format!("visibility ({what})"),
                    "joints",
                    "mean",
                    "median",
                    ">= 0.5 %",
                    "PCK %"
                )?;
                for c in &v.codes {
                    writeln!(
                        f,
                        "{:<32} {:>7} {:>9.3} {:>9.3} {:>9.1} {:>7.1}",
                        format!("{} {}", c.code, visibility_name(c.code)),
                        c.joints,
                        c.mean_conf,
                        c.median_conf,
                        c.share_half,
                        c.pck
                    )?;
                }
                let show = |a: Option<f64>| a.map_or("n/a".to_string(), |a| format!("{a:.3}"));
                writeln!(
                    f,
                    "{what} separates visible from hidden joints: AUROC {} (0.5 = chance)",
                    show(v.auroc)
                )?;
                let per: Vec<String> = (0..J)
                    .map(|j| format!("{} {}", NAMES[j], show(v.auroc_joint[j])))
                    .collect();
                writeln!(f, "  per joint: {}", per.join(", "))?;
            }
        }
        if let Some((px, mm)) = self.int8_vs_f32 {
            writeln!(
                f,
                "\nint8 vs f32: mean |2D difference| {px:.2} px (256 input), mean |3D difference| {mm:.1} mm"
            )?;
        }
        Ok(())
    }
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
    let (t, _) = crate::metrics::pa_frame(joints, cam, 0)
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

/// Labels of one shard's scored frames.
struct Labels {
    group: String,
    source: String,
    uv: Vec<[[f32; 2]; J]>,
    cam: Vec<[[f32; 3]; J]>,
    depth: Vec<[f32; J]>,
    /// Visibility codes, when the shard has `visibility.npy`.
    vis: Option<Vec<[u8; J]>>,
    /// The body's tilt from upright (degrees), when the shard has `tilt_deg.npy`.
    tilt: Option<Vec<f32>>,
}

/// Bands of the body's tilt from upright (degrees, lower bound included) for the tilt
/// breakdown, as `scripts/tilt_breakdown.py` bins session frames: upright, leaning, lying,
/// past lying, upside down.
pub const TILT_BANDS: [(f32, f32); 5] = [
    (0.0, 20.0),
    (20.0, 45.0),
    (45.0, 90.0),
    (90.0, 135.0),
    (135.0, 180.5),
];

/// The name of the [`TILT_BANDS`] band that holds `deg` (sorting by name keeps the bands in
/// order), or `unknown tilt` for a label that is not an angle (NaN: a degenerate body).
fn tilt_band(deg: f32) -> String {
    match TILT_BANDS.iter().find(|&&(lo, hi)| deg >= lo && deg < hi) {
        Some(&(lo, hi)) => format!("{:03.0}-{:03.0} deg", lo, hi.min(180.0)),
        None => "unknown tilt".into(),
    }
}

struct Predictions {
    pixels_crop: Vec<[[f32; 2]; J]>,
    joints: Vec<[[f32; 3]; J]>,
    conf: Vec<[f32; J]>,
    /// The visibility head's P(visible) (1 without one).
    visible: Vec<[f32; J]>,
}

/// A per-joint score (`score[i][j]` for the i-th scored frame) by visibility code over every
/// frame (`None` unless every shard has labels), with the PCK of `preds`.
fn visibility_report(
    labels: &[Labels],
    preds: &Predictions,
    score: &[[f32; J]],
) -> Option<VisibilityReport> {
    let mut conf: BTreeMap<u8, Vec<f32>> = BTreeMap::new();
    let mut pck: BTreeMap<u8, (usize, usize)> = BTreeMap::new();
    let (mut vis_j, mut hid_j) = (vec![Vec::new(); J], vec![Vec::new(); J]);
    let mut i = 0;
    for l in labels {
        let v = l.vis.as_ref()?;
        for k in 0..l.uv.len() {
            for j in 0..J {
                let (c, code) = (score[i][j], v[k][j]);
                conf.entry(code).or_default().push(c);
                if l.uv[k][j][0].is_finite() && l.uv[k][j][1].is_finite() {
                    let e = (Vec2::from(preds.pixels_crop[i][j]) - Vec2::from(l.uv[k][j])).length();
                    let h = pck.entry(code).or_default();
                    h.0 += (e < PCK_PX) as usize;
                    h.1 += 1;
                }
                match code {
                    0 => vis_j[j].push(c),
                    1 | 3 => hid_j[j].push(c),
                    _ => {}
                }
            }
            i += 1;
        }
    }
    let codes = conf
        .iter_mut()
        .map(|(&code, c)| {
            c.sort_by(f32::total_cmp);
            let n = c.len();
            let (hits, seen) = pck.get(&code).copied().unwrap_or((0, 0));
            VisibilityScore {
                code,
                joints: n,
                mean_conf: c.iter().map(|&x| x as f64).sum::<f64>() / n as f64,
                median_conf: c[n / 2] as f64,
                share_half: 100.0 * c.iter().filter(|&&x| x >= 0.5).count() as f64 / n as f64,
                pck: 100.0 * hits as f64 / seen.max(1) as f64,
            }
        })
        .collect();
    let pooled_vis: Vec<f32> = vis_j.iter().flatten().copied().collect();
    let pooled_hid: Vec<f32> = hid_j.iter().flatten().copied().collect();
    Some(VisibilityReport {
        codes,
        auroc: auroc(&pooled_vis, &pooled_hid),
        auroc_joint: (0..J).map(|j| auroc(&vis_j[j], &hid_j[j])).collect(),
    })
}

/// Runs the evaluation (module doc).
pub fn evaluate(o: &LocalEvalOptions) -> Result<LocalEvalReport> {
    let calib = o.calib;
    let data = &o.data;
    let index_path = data.join("dataset.json");
    let index: Index = serde_json::from_slice(
        &std::fs::read(&index_path).with_context(|| format!("reading {}", index_path.display()))?,
    )
    .with_context(|| format!("parsing {}", index_path.display()))?;
    let tests = Split::read(&o.split_file)?;
    let test_of = |clip: &str| tests.val.iter().find(|t| t.file_name() == clip);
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
    let crop = CropMap::new(&calib, INPUT_SIDE as u32);
    let decoder = Decoder::new(&calib);

    // Labels and images, shard by shard (images are read again per precision: 64 KiB/frame).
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
        let uv = npy::read(&dir.join("joints_px.npy"), Dtype::F32, &[J, 2])?.f32s();
        let cam = npy::read(&dir.join("joints_cam.npy"), Dtype::F32, &[J, 3])?.f32s();
        let depth = npy::read(&dir.join("depth_m.npy"), Dtype::F32, &[J])?.f32s();
        let n = depth.len() / J;
        let vis_path = dir.join("visibility.npy");
        let vis = if vis_path.exists() {
            let v = npy::read(&vis_path, Dtype::U8, &[J])?;
            if v.data.len() != n * J {
                bail!(
                    "{}: {} frames, the shard's labels have {n}",
                    vis_path.display(),
                    v.data.len() / J
                );
            }
            Some(v.data)
        } else {
            None
        };
        let tilt_path = dir.join("tilt_deg.npy");
        let tilt = if tilt_path.exists() {
            let t = npy::read(&tilt_path, Dtype::F32, &[])
                .with_context(|| {
                    format!(
                        "{}: tilt labels (rerun models/train/tilt_labels.py)",
                        tilt_path.display()
                    )
                })?
                .f32s();
            if t.len() != n {
                bail!(
                    "{}: {} frames, the shard's labels have {n} (rerun models/train/tilt_labels.py)",
                    tilt_path.display(),
                    t.len()
                );
            }
            Some(t)
        } else {
            None
        };
        let mut l = Labels {
            group: test_of(&s.clip)
                .map_or_else(|| "(not a test clip)".into(), |t| t.motion_type().into()),
            source: test_of(&s.clip).map_or_else(
                || "?".into(),
                |t| t.clip.split('/').next().unwrap_or("?").to_string(),
            ),
            uv: Vec::new(),
            cam: Vec::new(),
            depth: Vec::new(),
            vis: vis.as_ref().map(|_| Vec::new()),
            tilt: tilt.as_ref().map(|_| Vec::new()),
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
            if let (Some(all), Some(v)) = (&vis, &mut l.vis) {
                let mut codes = [0u8; J];
                codes.copy_from_slice(&all[k * J..(k + 1) * J]);
                v.push(codes);
            }
            if let (Some(all), Some(t)) = (&tilt, &mut l.tilt) {
                t.push(all[k]);
            }
        }
        labels.push(l);
    }
    let frames: usize = labels.iter().map(|l| l.uv.len()).sum();
    let mut report = LocalEvalReport {
        split: o.split.clone(),
        data: data.clone(),
        shards: shards.len(),
        frames,
        stride: o.stride,
        pck_sensor_px: (PCK_PX / crop.scale()) as f64,
        precisions: Vec::new(),
        int8_vs_f32: None,
    };

    let mut all_preds: BTreeMap<&'static str, Predictions> = BTreeMap::new();
    for &precision in &o.precisions {
        let mut model = load_model(o.models.as_deref(), precision, &calib)?;
        let mut out = Box::new(LocalOutput::zeroed());
        let mut pose = LocalPose::zeroed();
        let mut preds = Predictions {
            pixels_crop: Vec::with_capacity(frames),
            joints: Vec::with_capacity(frames),
            conf: Vec::with_capacity(frames),
            visible: Vec::with_capacity(frames),
        };
        let bar = indicatif::ProgressBar::new(frames as u64);
        let t0 = std::time::Instant::now();
        for s in &shards {
            let path = data.join(&s.dir).join("images.npy");
            let images = npy::read(&path, Dtype::U8, &[INPUT_SIDE, INPUT_SIDE])?;
            for k in (0..images.shape[0]).step_by(o.stride) {
                let img = &images.data[k * INPUT_LEN..(k + 1) * INPUT_LEN];
                let side = INPUT_SIDE as u32;
                let f = Frame::new_checked(k as u64, 0, side, side, side, PixelFormat::Grey8, img)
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
                preds.conf.push(pose.confidence);
                preds.visible.push(pose.visibility);
                bar.inc(1);
            }
        }
        bar.finish_and_clear();
        let ms = t0.elapsed().as_secs_f64() * 1e3 / frames as f64;

        let mut overall = Acc::default();
        let mut by_group: BTreeMap<String, Acc> = BTreeMap::new();
        let mut by_source: BTreeMap<String, Acc> = BTreeMap::new();
        let mut by_tilt: BTreeMap<String, Acc> = BTreeMap::new();
        let tilt_all = labels.iter().all(|l| l.tilt.is_some());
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
                overall.merge(&a);
                by_group.entry(l.group.clone()).or_default().merge(&a);
                by_source.entry(l.source.clone()).or_default().merge(&a);
                if let (true, Some(t)) = (tilt_all, &l.tilt) {
                    by_tilt.entry(tilt_band(t[k])).or_default().merge(&a);
                }
                i += 1;
            }
        }
        let joints = (0..J)
            .map(|j| JointScore {
                pck: 100.0 * overall.hits[j] as f64 / overall.seen[j].max(1) as f64,
                mpjpe_mm: 1e3 * overall.mpjpe[j] / overall.frames as f64,
                pa_mm: 1e3 * overall.pa[j] / overall.frames as f64,
                depth_mm: 1e3 * overall.depth_abs[j] / overall.frames as f64,
            })
            .collect();
        let visibility = visibility_report(&labels, &preds, &preds.conf);
        let has_head = preds.visible.iter().flatten().any(|&v| v != 1.0);
        let visibility_head = has_head
            .then(|| visibility_report(&labels, &preds, &preds.visible))
            .flatten();
        report.precisions.push(PrecisionReport {
            precision,
            label: model.label().to_string(),
            ms_per_frame: ms,
            overall: overall.group("overall"),
            joints,
            by_motion: by_group.iter_mut().map(|(n, a)| a.group(n)).collect(),
            by_source: by_source.iter_mut().map(|(n, a)| a.group(n)).collect(),
            by_tilt: by_tilt.iter_mut().map(|(n, a)| a.group(n)).collect(),
            visibility,
            visibility_head,
        });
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
        report.int8_vs_f32 = Some((dpx / n as f64, 1e3 * d3 / n as f64));
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    #[test]
    fn auroc_ranks_with_ties_counted_half() {
        use super::auroc;
        assert_eq!(auroc(&[0.9, 0.8], &[0.1, 0.2]), Some(1.0));
        assert_eq!(auroc(&[0.1, 0.2], &[0.9, 0.8]), Some(0.0));
        assert_eq!(auroc(&[0.5, 0.5], &[0.5]), Some(0.5));
        // 3 of the 4 (pos, neg) pairs ordered right: 0.75.
        assert_eq!(auroc(&[0.3, 0.9], &[0.1, 0.5]), Some(0.75));
        assert_eq!(auroc(&[], &[0.1]), None);
    }

    #[test]
    fn tilt_bands_cover_upright_to_upside_down_in_order() {
        use super::tilt_band;
        assert_eq!(tilt_band(0.0), "000-020 deg");
        assert_eq!(tilt_band(19.99), "000-020 deg");
        assert_eq!(tilt_band(20.0), "020-045 deg");
        assert_eq!(tilt_band(90.0), "090-135 deg");
        assert_eq!(tilt_band(180.0), "135-180 deg");
        assert_eq!(tilt_band(f32::NAN), "unknown tilt");
        assert_eq!(tilt_band(-1.0), "unknown tilt");
        // The names sort in band order, so the report's BTreeMap lists them upright first.
        let mut names: Vec<String> = [170.0, 5.0, 100.0, 50.0, 30.0].map(tilt_band).into();
        names.sort();
        assert_eq!(
            names,
            [
                "000-020 deg",
                "020-045 deg",
                "045-090 deg",
                "090-135 deg",
                "135-180 deg"
            ]
        );
    }

    use crate::tools::split::Split;
    use std::path::Path;

    #[test]
    fn every_shipped_test_clip_has_a_motion_type() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/train/split.toml");
        let split = Split::read(&path).unwrap();
        assert!(split.val.len() >= 20);
        for c in &split.val {
            assert!(!c.reason.is_empty(), "{}", c.clip);
            assert_ne!(c.motion_type(), "other", "{}: {}", c.clip, c.reason);
        }
        let kind = |reason: &str| {
            crate::tools::split::SplitClip {
                clip: "x/y.bvh".into(),
                reason: reason.into(),
                role: crate::tools::split::Role::Report,
            }
            .motion_type()
        };
        assert_eq!(kind("salsa, subject 60 (1 of 5)"), "dance");
        assert_eq!(
            kind("soccer kick (subject 10)"),
            "kicks, martial arts, acrobatics"
        );
        assert_eq!(kind("run/jog (subject 9)"), "locomotion");
        assert_eq!(kind("something new"), "other");
    }
}

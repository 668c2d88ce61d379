//! The paper's table (std): every variant of one or more replayed runs scored against the
//! ground truth with [`super::report::evaluate`], each row's change against the raw baseline,
//! the paper's own numbers beside them, and the camera trajectory's error. What
//! `egopose eval --dir RUN ...` prints; the format is documented in `docs/eval.md`.
//!
//! ## A run
//! A run is one replayed clip: a directory (or the same files named one by one) holding
//! - `gt.csv`: the ground truth (pose CSV, [`crate::device::csv`]);
//! - one pose CSV per variant, named after it: `raw.csv`, `smooth.csv`, `no-local.csv`,
//!   `no-global.csv`, `full.csv` ([`ROWS`]; any subset, at least one);
//! - optionally `cam.txt` and `gt_cam.txt`: the fused and the true camera trajectories (TUM,
//!   [`crate::device::tum`]), and `vo.txt`: the raw VO trajectory in its own map.
//!
//! ## Policy
//! - **Common frames.** A frame is scored only if the ground truth and *every* row hold it with
//!   a status other than `invalid:*` (so all rows are scored on the same frames; a row cannot
//!   look better by declaring its hard frames invalid). The rest of the policy (windows of frame
//!   numbers, runs of consecutive frames for jitter and skate, the frame period) is
//!   [`super::report`]'s. With `include_invalid` every row of every file counts instead. Each
//!   row's status counts are those of its whole file.
//! - **Relative change** of a metric `m` of row `r`: `100 (m_r - m_raw) / m_raw` percent,
//!   negative is better (the paper's "-15.7 %").
//! - **Pooling several runs**: MPJPE-type metrics are means over frames, so the pooled value is
//!   the frame-weighted mean of the runs' values (exactly the metric over all frames of all
//!   runs); jitter is weighted by its samples and foot skate by its contact samples. Trajectory
//!   errors: the RMS pools as `sqrt(sum n_k rms_k^2 / sum n_k)` over matched poses, the
//!   percentage of path as the pose-weighted mean, and the scale errors as the worst run (the
//!   targets are per clip).
//! - **Camera trajectory**: `cam.txt` against `gt_cam.txt`, matched by time within
//!   `traj_tol_s`, after a yaw + translation alignment only (no scale; see
//!   [`crate::metrics::trajectory`]): RMS, and RMS as a percentage of the distance travelled. Scale: the
//!   yaw + translation + scale fit over the whole run and over `t >= t0 + scale_after_s`.
//!   RPE over `rpe_delta_s`. `vo.txt`, when given, is aligned by a full similarity (its map is
//!   neither metric nor gravity-aligned) and its best scale reported; a VO reset (new map)
//!   within the run makes that one similarity a poor fit, which its RMS shows.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use super::report::{EvalOptions, EvalReport, FrameErrors, evaluate, per_frame};
use crate::device::csv::{PoseRow, read_pose_csv};
use crate::device::tum::read_tum;
use crate::hal::TrackStatus;
use crate::metrics::trajectory::{self, Alignment, StampedPose, TrajOptions};

/// The table's rows: file stem and label, in the paper's order.
pub const ROWS: [(&str, &str); 5] = [
    ("raw", "local + VO (raw)"),
    ("smooth", "+ Gaussian smoothing"),
    ("no-local", "w/o local optim."),
    ("no-global", "w/o global optim."),
    ("full", "full method"),
];

/// The label of a row name (the name itself for rows outside [`ROWS`]).
pub fn label(name: &str) -> &str {
    ROWS.iter()
        .find(|(n, _)| *n == name)
        .map_or(name, |(_, l)| l)
}

/// One row of the paper's tables, mm.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct PaperRow {
    /// Row name ([`ROWS`]).
    pub name: &'static str,
    /// Global MPJPE, mm.
    pub global_mpjpe: f64,
    /// PA-MPJPE, mm.
    pub pa_mpjpe: f64,
    /// BA-MPJPE, mm.
    pub ba_mpjpe: f64,
}

/// The paper's numbers for Mo2Cap2 on its own test set (Wang et al., ICCV 2021, Table 1
/// "Mo2Cap2 + SLAM", "+ SLAM + Smooth", "+ Ours"; Table 2 ablations "w/o local optim.",
/// "w/o global optim.").
pub const PAPER: [PaperRow; 5] = [
    PaperRow {
        name: "raw",
        global_mpjpe: 141.8,
        pa_mpjpe: 102.3,
        ba_mpjpe: 74.46,
    },
    PaperRow {
        name: "smooth",
        global_mpjpe: 135.5,
        pa_mpjpe: 96.37,
        ba_mpjpe: 70.84,
    },
    PaperRow {
        name: "no-local",
        global_mpjpe: 134.7,
        pa_mpjpe: 96.33,
        ba_mpjpe: 70.77,
    },
    PaperRow {
        name: "no-global",
        global_mpjpe: 123.1,
        pa_mpjpe: 84.99,
        ba_mpjpe: 64.10,
    },
    PaperRow {
        name: "full",
        global_mpjpe: 119.5,
        pa_mpjpe: 82.06,
        ba_mpjpe: 62.07,
    },
];

/// Options of the table.
#[derive(Clone, Copy, Debug)]
pub struct TableOptions {
    /// The per-row evaluation options (window, fps, include_invalid, contact).
    pub eval: EvalOptions,
    /// Time tolerance of the trajectory association, s.
    pub traj_tol_s: f64,
    /// The "scale after" fit starts this long after the first true pose, s.
    pub scale_after_s: f64,
    /// RPE time step, s.
    pub rpe_delta_s: f64,
}

impl Default for TableOptions {
    /// Window 100, 5 ms, 10 s, 1 s.
    fn default() -> Self {
        TableOptions {
            eval: EvalOptions::default(),
            traj_tol_s: 0.005,
            scale_after_s: 10.0,
            rpe_delta_s: 1.0,
        }
    }
}

/// The files of one run.
#[derive(Clone, Debug, Default)]
pub struct RunFiles {
    /// The run's name (its directory's name).
    pub name: String,
    /// Ground-truth pose CSV.
    pub gt: PathBuf,
    /// `(row name, pose CSV)`, in table order.
    pub rows: Vec<(String, PathBuf)>,
    /// Fused camera trajectory (TUM).
    pub traj: Option<PathBuf>,
    /// True camera trajectory (TUM).
    pub gt_traj: Option<PathBuf>,
    /// Raw VO trajectory in its own map (TUM).
    pub vo_traj: Option<PathBuf>,
}

impl RunFiles {
    /// The files of a run directory (see the module doc for the names).
    pub fn from_dir(dir: &Path) -> Result<RunFiles> {
        if !dir.is_dir() {
            bail!("{}: not a directory", dir.display());
        }
        let gt = dir.join("gt.csv");
        if !gt.is_file() {
            bail!("{}: no gt.csv (the ground truth pose CSV)", dir.display());
        }
        let rows: Vec<(String, PathBuf)> = ROWS
            .iter()
            .map(|(n, _)| (n.to_string(), dir.join(format!("{n}.csv"))))
            .filter(|(_, p)| p.is_file())
            .collect();
        if rows.is_empty() {
            bail!(
                "{}: no row file; expected one or more of raw.csv, smooth.csv, no-local.csv, \
                 no-global.csv, full.csv",
                dir.display()
            );
        }
        let some = |n: &str| Some(dir.join(n)).filter(|p| p.is_file());
        let name = dir
            .canonicalize()
            .ok()
            .and_then(|d| d.file_name().map(|s| s.to_string_lossy().into_owned()))
            .unwrap_or_else(|| dir.display().to_string());
        let files = RunFiles {
            name,
            gt,
            rows,
            traj: some("cam.txt"),
            gt_traj: some("gt_cam.txt"),
            vo_traj: some("vo.txt"),
        };
        files.check()?;
        Ok(files)
    }

    /// Checks that the trajectories come with their ground truth.
    pub fn check(&self) -> Result<()> {
        if (self.traj.is_some() || self.vo_traj.is_some()) && self.gt_traj.is_none() {
            bail!(
                "run {}: a camera trajectory (cam.txt / vo.txt) needs the true one (gt_cam.txt)",
                self.name
            );
        }
        Ok(())
    }
}

/// A run's files, read.
#[derive(Clone, Debug)]
pub struct RunData {
    /// Where they came from.
    pub files: RunFiles,
    /// Ground truth rows.
    pub gt: Vec<PoseRow>,
    /// `(row name, rows)`.
    pub rows: Vec<(String, Vec<PoseRow>)>,
    /// Fused camera trajectory.
    pub traj: Option<Vec<StampedPose>>,
    /// True camera trajectory.
    pub gt_traj: Option<Vec<StampedPose>>,
    /// Raw VO trajectory.
    pub vo_traj: Option<Vec<StampedPose>>,
}

impl RunData {
    /// Reads every file of the run.
    pub fn read(files: RunFiles) -> Result<RunData> {
        files.check()?;
        let gt = read_pose_csv(&files.gt)?;
        let mut rows = Vec::new();
        for (n, p) in &files.rows {
            rows.push((n.clone(), read_pose_csv(p)?));
        }
        let tum = |p: &Option<PathBuf>| -> Result<Option<Vec<StampedPose>>> {
            Ok(match p {
                Some(p) => Some(read_tum(p)?),
                None => None,
            })
        };
        Ok(RunData {
            traj: tum(&files.traj)?,
            gt_traj: tum(&files.gt_traj)?,
            vo_traj: tum(&files.vo_traj)?,
            files,
            gt,
            rows,
        })
    }

    /// The ground truth and each row restricted to the common frames of the policy (all rows
    /// as they are with `include_invalid`). Errors when the files do not hold the same frames.
    pub fn common(&self, include_invalid: bool) -> Result<(Vec<PoseRow>, Vec<Vec<PoseRow>>)> {
        let frames: Vec<u64> = self.gt.iter().map(|r| r.frame).collect();
        for ((n, rows), (_, path)) in self.rows.iter().zip(&self.files.rows) {
            let same =
                rows.len() == frames.len() && rows.iter().zip(&frames).all(|(r, f)| r.frame == *f);
            if !same {
                // evaluate() names the missing frames.
                evaluate(rows, &self.gt, &EvalOptions::default())
                    .with_context(|| format!("row {n} ({})", path.display()))?;
                bail!("row {n} ({}): frames differ from gt.csv", path.display());
            }
        }
        let invalid = |s: TrackStatus| matches!(s, TrackStatus::Invalid(_));
        let keep: Vec<bool> = (0..frames.len())
            .map(|k| {
                include_invalid
                    || !(invalid(self.gt[k].status)
                        || self.rows.iter().any(|(_, r)| invalid(r[k].status)))
            })
            .collect();
        let pick = |rows: &[PoseRow]| -> Vec<PoseRow> {
            rows.iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(r, _)| *r)
                .collect()
        };
        Ok((
            pick(&self.gt),
            self.rows.iter().map(|(_, r)| pick(r)).collect(),
        ))
    }
}

/// The metrics of one row (or of several runs pooled), mm and m/s^2.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct RowMetrics {
    /// Global MPJPE, mm.
    pub global_mpjpe: f64,
    /// Global MPJPE, windows aligned rigidly (no scale), mm.
    pub global_rigid_mpjpe: f64,
    /// PA-MPJPE, mm.
    pub pa_mpjpe: f64,
    /// BA-MPJPE, mm.
    pub ba_mpjpe: f64,
    /// MPJPE without alignment, mm.
    pub mpjpe: f64,
    /// Jitter of the prediction, m/s^2.
    pub jitter_m_s2: Option<f64>,
    /// Jitter of the ground truth over the same frames, m/s^2.
    pub jitter_gt_m_s2: Option<f64>,
    /// Foot skate of the prediction, mm per frame.
    pub foot_skate_mm: Option<f64>,
    /// Foot skate of the ground truth over the same samples, mm per frame.
    pub foot_skate_gt_mm: Option<f64>,
    /// Frames evaluated (weight of the MPJPE-type metrics).
    pub frames: usize,
    /// Jitter samples (its weight).
    pub jitter_samples: u64,
    /// Foot contact samples (the weight of foot skate).
    pub contact_samples: u64,
}

impl From<&EvalReport> for RowMetrics {
    fn from(r: &EvalReport) -> Self {
        RowMetrics {
            global_mpjpe: r.global_mpjpe,
            global_rigid_mpjpe: r.global_rigid_mpjpe,
            pa_mpjpe: r.pa_mpjpe,
            ba_mpjpe: r.ba_mpjpe,
            mpjpe: r.mpjpe,
            jitter_m_s2: r.jitter_pred_m_s2,
            jitter_gt_m_s2: r.jitter_gt_m_s2,
            foot_skate_mm: r.foot_skate_pred_mm,
            foot_skate_gt_mm: r.foot_skate_gt_mm,
            frames: r.frames_evaluated,
            jitter_samples: r.jitter_samples,
            contact_samples: r.foot_contact_samples,
        }
    }
}

fn wmean<I: Iterator<Item = (f64, f64)>>(it: I) -> Option<f64> {
    let (mut s, mut w) = (0.0, 0.0);
    for (x, k) in it {
        s += x * k;
        w += k;
    }
    (w > 0.0).then(|| s / w)
}

impl RowMetrics {
    /// Pools several runs' metrics of one row (weights: see the module doc).
    pub fn pool(parts: &[RowMetrics]) -> Option<RowMetrics> {
        let frames: usize = parts.iter().map(|m| m.frames).sum();
        if frames == 0 {
            return None;
        }
        let by_frames = |f: fn(&RowMetrics) -> f64| {
            wmean(parts.iter().map(|m| (f(m), m.frames as f64))).unwrap_or(f64::NAN)
        };
        let by = |f: fn(&RowMetrics) -> Option<f64>, w: fn(&RowMetrics) -> u64| {
            wmean(parts.iter().filter_map(|m| f(m).map(|x| (x, w(m) as f64))))
        };
        Some(RowMetrics {
            global_mpjpe: by_frames(|m| m.global_mpjpe),
            global_rigid_mpjpe: by_frames(|m| m.global_rigid_mpjpe),
            pa_mpjpe: by_frames(|m| m.pa_mpjpe),
            ba_mpjpe: by_frames(|m| m.ba_mpjpe),
            mpjpe: by_frames(|m| m.mpjpe),
            jitter_m_s2: by(|m| m.jitter_m_s2, |m| m.jitter_samples),
            jitter_gt_m_s2: by(|m| m.jitter_gt_m_s2, |m| m.jitter_samples),
            foot_skate_mm: by(|m| m.foot_skate_mm, |m| m.contact_samples),
            foot_skate_gt_mm: by(|m| m.foot_skate_gt_mm, |m| m.contact_samples),
            frames,
            jitter_samples: parts.iter().map(|m| m.jitter_samples).sum(),
            contact_samples: parts.iter().map(|m| m.contact_samples).sum(),
        })
    }
}

/// Percent change of `x` against `base` (`None` when either is missing or the base is 0).
pub fn rel_pct(x: Option<f64>, base: Option<f64>) -> Option<f64> {
    match (x, base) {
        (Some(x), Some(b)) if b != 0.0 && x.is_finite() && b.is_finite() => {
            Some(100.0 * (x - b) / b)
        }
        _ => None,
    }
}

/// Each metric's change against the raw row, percent.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Relative {
    /// Global MPJPE.
    pub global_mpjpe_pct: Option<f64>,
    /// PA-MPJPE.
    pub pa_mpjpe_pct: Option<f64>,
    /// BA-MPJPE.
    pub ba_mpjpe_pct: Option<f64>,
    /// MPJPE without alignment.
    pub mpjpe_pct: Option<f64>,
    /// Jitter.
    pub jitter_pct: Option<f64>,
    /// Foot skate.
    pub foot_skate_pct: Option<f64>,
}

impl Relative {
    /// `m` against `base`.
    pub fn of(m: &RowMetrics, base: &RowMetrics) -> Relative {
        Relative {
            global_mpjpe_pct: rel_pct(Some(m.global_mpjpe), Some(base.global_mpjpe)),
            pa_mpjpe_pct: rel_pct(Some(m.pa_mpjpe), Some(base.pa_mpjpe)),
            ba_mpjpe_pct: rel_pct(Some(m.ba_mpjpe), Some(base.ba_mpjpe)),
            mpjpe_pct: rel_pct(Some(m.mpjpe), Some(base.mpjpe)),
            jitter_pct: rel_pct(m.jitter_m_s2, base.jitter_m_s2),
            foot_skate_pct: rel_pct(m.foot_skate_mm, base.foot_skate_mm),
        }
    }
}

/// One row of a run's table.
#[derive(Clone, Debug, Serialize)]
pub struct RowResult {
    /// Row name (file stem).
    pub name: String,
    /// Its label.
    pub label: String,
    /// The metrics.
    pub metrics: RowMetrics,
    /// Against the raw row (`None` without a raw row).
    pub vs_raw: Option<Relative>,
    /// The full report of [`evaluate`] on the common frames.
    pub report: EvalReport,
    /// Status counts of the whole file.
    pub status_counts: std::collections::BTreeMap<String, usize>,
}

/// The fused camera trajectory's errors.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct TrajResult {
    /// Poses in `cam.txt`.
    pub poses: usize,
    /// Poses in `gt_cam.txt`.
    pub gt_poses: usize,
    /// Matched pairs.
    pub pairs: usize,
    /// Ground-truth path over the matched poses, m.
    pub path_length_m: f64,
    /// Duration of the matched poses, s.
    pub duration_s: f64,
    /// Yaw + translation alignment: RMS, m.
    pub ate_rms_m: f64,
    /// Its mean, m.
    pub ate_mean_m: f64,
    /// Its maximum, m.
    pub ate_max_m: f64,
    /// The last matched pose's error, m.
    pub ate_final_m: f64,
    /// RMS as a percentage of the path.
    pub ate_pct_of_path: Option<f64>,
    /// The heading the alignment removed, degrees.
    pub yaw_deg: f64,
    /// Trajectory scale (estimate length per true metre) over the whole run.
    pub scale: f64,
    /// `100 (scale - 1)`.
    pub scale_error_pct: f64,
    /// Start of the "after" scale fit, s after the first true pose.
    pub scale_after_s: f64,
    /// Trajectory scale over `t >= t0 + scale_after_s` (`None` if too few poses there).
    pub scale_after: Option<f64>,
    /// `100 (scale_after - 1)`.
    pub scale_after_error_pct: Option<f64>,
    /// RPE step, s.
    pub rpe_delta_s: f64,
    /// RPE translation RMS, m (`None` if the run is shorter than the step).
    pub rpe_trans_rms_m: Option<f64>,
    /// RPE mean rotation error, degrees.
    pub rpe_rot_mean_deg: Option<f64>,
    /// Mean true distance over the RPE step, m.
    pub rpe_gt_step_m: Option<f64>,
}

/// The raw VO trajectory against the truth after a similarity alignment.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct VoResult {
    /// Matched pairs.
    pub pairs: usize,
    /// The VO's best scale, map units per true metre.
    pub scale: f64,
    /// RMS after the similarity alignment, m.
    pub ate_rms_m: f64,
    /// As a percentage of the path.
    pub ate_pct_of_path: Option<f64>,
}

fn traj_err(what: &str, e: trajectory::TrajError) -> anyhow::Error {
    anyhow::anyhow!("{what}: {e}")
}

/// The trajectory errors of `est` against `gt` (see the module doc).
pub fn traj_result(
    est: &[StampedPose],
    gt: &[StampedPose],
    opt: &TableOptions,
) -> Result<TrajResult> {
    let base = TrajOptions {
        tol_s: opt.traj_tol_s,
        alignment: Alignment::YawTranslation,
        skip_s: 0.0,
    };
    let a = trajectory::ate(est, gt, &base).map_err(|e| traj_err("cam.txt vs gt_cam.txt", e))?;
    let scaled = TrajOptions {
        alignment: Alignment::YawTranslationScale,
        ..base
    };
    let s = trajectory::ate(est, gt, &scaled).map_err(|e| traj_err("scale of cam.txt", e))?;
    let after = trajectory::ate(
        est,
        gt,
        &TrajOptions {
            skip_s: opt.scale_after_s,
            ..scaled
        },
    )
    .ok()
    .map(|a| a.trajectory_scale());
    let rpe = trajectory::rpe(est, gt, opt.traj_tol_s, opt.rpe_delta_s).ok();
    let r = a.alignment.rotation;
    Ok(TrajResult {
        poses: est.len(),
        gt_poses: gt.len(),
        pairs: a.pairs,
        path_length_m: a.path_length_m,
        duration_s: a.duration_s,
        ate_rms_m: a.rms_m,
        ate_mean_m: a.mean_m,
        ate_max_m: a.max_m,
        ate_final_m: a.final_m,
        ate_pct_of_path: a.rms_pct_of_path(),
        yaw_deg: r.x_axis.y.atan2(r.x_axis.x).to_degrees(),
        scale: s.trajectory_scale(),
        scale_error_pct: 100.0 * (s.trajectory_scale() - 1.0),
        scale_after_s: opt.scale_after_s,
        scale_after: after,
        scale_after_error_pct: after.map(|s| 100.0 * (s - 1.0)),
        rpe_delta_s: opt.rpe_delta_s,
        rpe_trans_rms_m: rpe.map(|r| r.trans_rms_m),
        rpe_rot_mean_deg: rpe.map(|r| r.rot_mean_rad.to_degrees()),
        rpe_gt_step_m: rpe.map(|r| r.gt_step_mean_m),
    })
}

/// The VO trajectory's similarity-aligned error.
pub fn vo_result(vo: &[StampedPose], gt: &[StampedPose], opt: &TableOptions) -> Result<VoResult> {
    let a = trajectory::ate(
        vo,
        gt,
        &TrajOptions {
            tol_s: opt.traj_tol_s,
            alignment: Alignment::Similarity,
            skip_s: 0.0,
        },
    )
    .map_err(|e| traj_err("vo.txt vs gt_cam.txt", e))?;
    Ok(VoResult {
        pairs: a.pairs,
        scale: a.trajectory_scale(),
        ate_rms_m: a.rms_m,
        ate_pct_of_path: a.rms_pct_of_path(),
    })
}

/// One run's table.
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    /// The run's name.
    pub name: String,
    /// Rows in the ground truth.
    pub frames_total: usize,
    /// Frames every row was scored on.
    pub frames_common: usize,
    /// The rows.
    pub rows: Vec<RowResult>,
    /// The fused trajectory, if given.
    pub traj: Option<TrajResult>,
    /// The VO trajectory, if given.
    pub vo: Option<VoResult>,
}

/// Scores one run.
pub fn evaluate_run(run: &RunData, opt: &TableOptions) -> Result<RunResult> {
    let (gt, rows) = run.common(opt.eval.include_invalid)?;
    if gt.is_empty() {
        bail!(
            "run {}: no frame is valid in the ground truth and in every row",
            run.files.name
        );
    }
    let mut out = Vec::new();
    for (((name, full), rows), (_, path)) in run.rows.iter().zip(&rows).zip(&run.files.rows) {
        let report = evaluate(rows, &gt, &opt.eval)
            .with_context(|| format!("run {}: row {name} ({})", run.files.name, path.display()))?;
        let mut counts = std::collections::BTreeMap::new();
        for r in full {
            *counts
                .entry(crate::device::csv::status_str(r.status))
                .or_insert(0) += 1;
        }
        out.push(RowResult {
            name: name.clone(),
            label: label(name).to_string(),
            metrics: RowMetrics::from(&report),
            vs_raw: None,
            report,
            status_counts: counts,
        });
    }
    set_relative(&mut out);
    let traj = match (&run.traj, &run.gt_traj) {
        (Some(e), Some(g)) => {
            Some(traj_result(e, g, opt).with_context(|| format!("run {}", run.files.name))?)
        }
        _ => None,
    };
    let vo = match (&run.vo_traj, &run.gt_traj) {
        (Some(e), Some(g)) => {
            Some(vo_result(e, g, opt).with_context(|| format!("run {}", run.files.name))?)
        }
        _ => None,
    };
    Ok(RunResult {
        name: run.files.name.clone(),
        frames_total: run.gt.len(),
        frames_common: gt.len(),
        rows: out,
        traj,
        vo,
    })
}

fn set_relative(rows: &mut [RowResult]) {
    let base = rows.iter().find(|r| r.name == "raw").map(|r| r.metrics);
    for r in rows.iter_mut() {
        r.vs_raw = base.map(|b| Relative::of(&r.metrics, &b));
    }
}

/// Several runs pooled.
#[derive(Clone, Debug, Serialize)]
pub struct Pooled {
    /// The runs pooled.
    pub runs: Vec<String>,
    /// `(name, label, metrics, vs raw)` of each row present in every run, in table order.
    pub rows: Vec<PooledRow>,
    /// Trajectory errors pooled (runs with a trajectory).
    pub traj: Option<PooledTraj>,
}

/// One pooled row.
#[derive(Clone, Debug, Serialize)]
pub struct PooledRow {
    /// Row name.
    pub name: String,
    /// Its label.
    pub label: String,
    /// Pooled metrics.
    pub metrics: RowMetrics,
    /// Against the pooled raw row.
    pub vs_raw: Option<Relative>,
}

/// Trajectory errors pooled over runs.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct PooledTraj {
    /// Runs with a trajectory.
    pub runs: usize,
    /// Matched poses over all runs.
    pub pairs: usize,
    /// `sqrt(sum n rms^2 / sum n)`, m.
    pub ate_rms_m: f64,
    /// Pose-weighted mean of the runs' percentages of path.
    pub ate_pct_of_path: Option<f64>,
    /// The worst run's percentage of path.
    pub ate_pct_of_path_worst: Option<f64>,
    /// The worst run's |scale error|, percent.
    pub scale_error_pct_worst: f64,
    /// The worst run's |scale error after|, percent.
    pub scale_after_error_pct_worst: Option<f64>,
}

/// Pools runs (see the module doc); `None` for fewer than two runs.
pub fn pool(runs: &[RunResult]) -> Option<Pooled> {
    if runs.len() < 2 {
        return None;
    }
    let mut rows = Vec::new();
    for r in &runs[0].rows {
        let parts: Option<Vec<RowMetrics>> = runs
            .iter()
            .map(|run| {
                run.rows
                    .iter()
                    .find(|x| x.name == r.name)
                    .map(|x| x.metrics)
            })
            .collect();
        if let Some(m) = parts.as_deref().and_then(RowMetrics::pool) {
            rows.push(PooledRow {
                name: r.name.clone(),
                label: r.label.clone(),
                metrics: m,
                vs_raw: None,
            });
        }
    }
    let base = rows.iter().find(|r| r.name == "raw").map(|r| r.metrics);
    for r in rows.iter_mut() {
        r.vs_raw = base.map(|b| Relative::of(&r.metrics, &b));
    }
    let t: Vec<&TrajResult> = runs.iter().filter_map(|r| r.traj.as_ref()).collect();
    let traj = (!t.is_empty()).then(|| {
        let n: usize = t.iter().map(|x| x.pairs).sum();
        let worst = |f: fn(&TrajResult) -> Option<f64>| {
            t.iter().filter_map(|x| f(x)).map(f64::abs).reduce(f64::max)
        };
        PooledTraj {
            runs: t.len(),
            pairs: n,
            ate_rms_m: (t
                .iter()
                .map(|x| x.pairs as f64 * x.ate_rms_m * x.ate_rms_m)
                .sum::<f64>()
                / n as f64)
                .sqrt(),
            ate_pct_of_path: wmean(
                t.iter()
                    .filter_map(|x| x.ate_pct_of_path.map(|p| (p, x.pairs as f64))),
            ),
            ate_pct_of_path_worst: worst(|x| x.ate_pct_of_path),
            scale_error_pct_worst: worst(|x| Some(x.scale_error_pct)).unwrap_or(0.0),
            scale_after_error_pct_worst: worst(|x| x.scale_after_error_pct),
        }
    });
    Some(Pooled {
        runs: runs.iter().map(|r| r.name.clone()).collect(),
        rows,
        traj,
    })
}

/// One target of the issue, checked.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Target {
    /// What is checked.
    pub what: String,
    /// The measured value.
    pub value: f64,
    /// The bound.
    pub bound: f64,
    /// Whether `value <= bound` (or `<` for "better than").
    pub pass: bool,
}

/// The targets: full vs raw at least the paper's gains, full better than smooth on every
/// metric, trajectory error <= 5 % of the path and scale error <= 3 % after `scale_after_s`.
/// Checked on whatever rows and trajectories are present.
pub fn targets(rows: &[(String, RowMetrics)], traj: Option<(f64, Option<f64>)>) -> Vec<Target> {
    let get = |n: &str| rows.iter().find(|(x, _)| x == n).map(|(_, m)| *m);
    let mut out = Vec::new();
    if let (Some(raw), Some(full)) = (get("raw"), get("full")) {
        let rel = Relative::of(&full, &raw);
        for (what, v, b) in [
            ("full vs raw, Global MPJPE %", rel.global_mpjpe_pct, -15.7),
            ("full vs raw, PA-MPJPE %", rel.pa_mpjpe_pct, -19.8),
            ("full vs raw, BA-MPJPE %", rel.ba_mpjpe_pct, -16.6),
        ] {
            if let Some(v) = v {
                out.push(Target {
                    what: what.into(),
                    value: v,
                    bound: b,
                    pass: v <= b,
                });
            }
        }
    }
    if let (Some(smooth), Some(full)) = (get("smooth"), get("full")) {
        let pairs = [
            (
                "Global MPJPE",
                Some(full.global_mpjpe),
                Some(smooth.global_mpjpe),
            ),
            ("PA-MPJPE", Some(full.pa_mpjpe), Some(smooth.pa_mpjpe)),
            ("BA-MPJPE", Some(full.ba_mpjpe), Some(smooth.ba_mpjpe)),
            ("jitter", full.jitter_m_s2, smooth.jitter_m_s2),
            ("foot skate", full.foot_skate_mm, smooth.foot_skate_mm),
        ];
        for (what, f, s) in pairs {
            if let (Some(f), Some(s)) = (f, s) {
                out.push(Target {
                    what: format!("full < smooth, {what}"),
                    value: f,
                    bound: s,
                    pass: f < s,
                });
            }
        }
    }
    if let Some((pct, scale_after)) = traj {
        out.push(Target {
            what: "camera trajectory RMS, % of path (yaw+translation aligned)".into(),
            value: pct,
            bound: 5.0,
            pass: pct <= 5.0,
        });
        if let Some(s) = scale_after {
            out.push(Target {
                what: "|scale error| after the first seconds, %".into(),
                value: s.abs(),
                bound: 3.0,
                pass: s.abs() <= 3.0,
            });
        }
    }
    out
}

/// Everything `egopose eval --dir ... --json` prints.
#[derive(Clone, Debug, Serialize)]
pub struct Table {
    /// Each run.
    pub runs: Vec<RunResult>,
    /// All runs pooled (two or more runs).
    pub pooled: Option<Pooled>,
    /// The paper's rows.
    pub paper: Vec<PaperRow>,
    /// The targets, on the pooled rows (or the one run).
    pub targets: Vec<Target>,
    /// Global MPJPE window, frames.
    pub window_frames: usize,
    /// Whether invalid rows were scored.
    pub include_invalid: bool,
}

/// Scores the runs and pools them.
pub fn build(runs: &[RunData], opt: &TableOptions) -> Result<Table> {
    let results: Vec<RunResult> = runs
        .iter()
        .map(|r| evaluate_run(r, opt))
        .collect::<Result<_>>()?;
    let pooled = pool(&results);
    let targets = match &pooled {
        Some(p) => targets(
            &p.rows
                .iter()
                .map(|r| (r.name.clone(), r.metrics))
                .collect::<Vec<_>>(),
            p.traj.and_then(|t| {
                t.ate_pct_of_path_worst
                    .map(|w| (w, t.scale_after_error_pct_worst))
            }),
        ),
        None => {
            let r = &results[0];
            targets(
                &r.rows
                    .iter()
                    .map(|x| (x.name.clone(), x.metrics))
                    .collect::<Vec<_>>(),
                r.traj
                    .and_then(|t| t.ate_pct_of_path.map(|p| (p, t.scale_after_error_pct))),
            )
        }
    };
    Ok(Table {
        runs: results,
        pooled,
        paper: PAPER.to_vec(),
        targets,
        window_frames: opt.eval.window,
        include_invalid: opt.eval.include_invalid,
    })
}

fn num(x: Option<f64>, prec: usize) -> String {
    x.filter(|v| v.is_finite())
        .map_or("n/a".into(), |v| format!("{v:.prec$}"))
}

fn pct(x: Option<f64>) -> String {
    x.filter(|v| v.is_finite())
        .map_or("--".into(), |v| format!("{v:+.1}%"))
}

/// The rows as text (the metric table), one line per row plus a header and the truth's floor.
fn rows_text(out: &mut String, rows: &[(String, RowMetrics, Option<Relative>)], window: usize) {
    use std::fmt::Write as _;
    let _ = writeln!(
        out,
        "{:<24}{:>16}{:>16}{:>16}{:>9}{:>16}{:>16}{:>7}",
        "",
        format!("Global({window})"),
        "PA-MPJPE",
        "BA-MPJPE",
        "MPJPE",
        "jitter",
        "foot skate",
        ""
    );
    let _ = writeln!(
        out,
        "{:<24}{:>16}{:>16}{:>16}{:>9}{:>16}{:>16}{:>7}",
        "row",
        "mm  vs raw",
        "mm  vs raw",
        "mm  vs raw",
        "mm",
        "m/s^2  vs raw",
        "mm/fr  vs raw",
        "frames"
    );
    for (name, m, rel) in rows {
        // The baseline's change against itself is left blank.
        let r = rel.as_ref().filter(|_| name != "raw");
        let cell =
            |v: Option<f64>, p: usize, d: Option<f64>| format!("{:>8}{:>8}", num(v, p), pct(d));
        let _ = writeln!(
            out,
            "{:<24}{}{}{}{:>9}{}{}{:>7}",
            label(name),
            cell(Some(m.global_mpjpe), 1, r.and_then(|r| r.global_mpjpe_pct)),
            cell(Some(m.pa_mpjpe), 1, r.and_then(|r| r.pa_mpjpe_pct)),
            cell(Some(m.ba_mpjpe), 1, r.and_then(|r| r.ba_mpjpe_pct)),
            num(Some(m.mpjpe), 1),
            cell(m.jitter_m_s2, 2, r.and_then(|r| r.jitter_pct)),
            cell(m.foot_skate_mm, 2, r.and_then(|r| r.foot_skate_pct)),
            m.frames
        );
    }
    if let Some((_, m, _)) = rows.first() {
        let _ = writeln!(
            out,
            "{:<24}{:>16}{:>16}{:>16}{:>9}{:>8}{:>8}{:>8}{:>8}",
            "(ground truth)",
            "",
            "",
            "",
            "",
            num(m.jitter_gt_m_s2, 2),
            "",
            num(m.foot_skate_gt_mm, 2),
            ""
        );
    }
}

/// The trajectory block of the text alone.
pub fn text_traj(t: &TrajResult, vo: Option<&VoResult>) -> String {
    let mut s = String::new();
    traj_text(&mut s, t, vo);
    s
}

fn traj_text(out: &mut String, t: &TrajResult, vo: Option<&VoResult>) {
    use std::fmt::Write as _;
    let _ = writeln!(
        out,
        "camera trajectory: {} of {} fused poses matched to {} true ones; path {:.2} m over {:.1} s",
        t.pairs, t.poses, t.gt_poses, t.path_length_m, t.duration_s
    );
    let _ = writeln!(
        out,
        "  fused, yaw+translation aligned (no scale): RMS {:.3} m = {} % of path; mean {:.3}, max \
         {:.3}, final {:.3} m; yaw removed {:.1} deg",
        t.ate_rms_m,
        num(t.ate_pct_of_path, 2),
        t.ate_mean_m,
        t.ate_max_m,
        t.ate_final_m,
        t.yaw_deg
    );
    let _ = writeln!(
        out,
        "  fused scale: {:.4} ({:+.2} %) over the run; {} ({} %) after {:.0} s",
        t.scale,
        t.scale_error_pct,
        num(t.scale_after, 4),
        t.scale_after_error_pct
            .map_or("n/a".into(), |v| format!("{v:+.2}")),
        t.scale_after_s
    );
    if let (Some(rms), Some(rot), Some(step)) =
        (t.rpe_trans_rms_m, t.rpe_rot_mean_deg, t.rpe_gt_step_m)
    {
        let _ = writeln!(
            out,
            "  fused RPE over {:.1} s: translation RMS {:.3} m (true step {:.2} m), rotation {:.2} deg",
            t.rpe_delta_s, rms, step, rot
        );
    }
    if let Some(v) = vo {
        let _ = writeln!(
            out,
            "  raw VO, similarity aligned: scale {:.4} map units per m, RMS {:.3} m = {} % of path",
            v.scale,
            v.ate_rms_m,
            num(v.ate_pct_of_path, 2)
        );
    }
}

/// The whole table as text: per run, pooled, the paper, the targets.
pub fn text(t: &Table) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let policy = if t.include_invalid {
        "every row scored, invalid ones included"
    } else {
        "frames valid in the ground truth and in every row"
    };
    for r in &t.runs {
        let _ = writeln!(
            out,
            "run {}: {} frames, {} scored ({policy})",
            r.name, r.frames_total, r.frames_common
        );
        let rows: Vec<_> = r
            .rows
            .iter()
            .map(|x| (x.name.clone(), x.metrics, x.vs_raw))
            .collect();
        rows_text(&mut out, &rows, t.window_frames);
        for x in &r.rows {
            let counts: Vec<String> = x
                .status_counts
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            let _ = writeln!(out, "  {} status: {}", x.name, counts.join(", "));
        }
        if let Some(tr) = &r.traj {
            traj_text(&mut out, tr, r.vo.as_ref());
        } else if let Some(v) = &r.vo {
            let _ = writeln!(
                out,
                "raw VO, similarity aligned: scale {:.4}, RMS {:.3} m",
                v.scale, v.ate_rms_m
            );
        }
        out.push('\n');
    }
    if let Some(p) = &t.pooled {
        let _ = writeln!(
            out,
            "pooled over {} runs ({}), frame-weighted",
            p.runs.len(),
            p.runs.join(", ")
        );
        let rows: Vec<_> = p
            .rows
            .iter()
            .map(|x| (x.name.clone(), x.metrics, x.vs_raw))
            .collect();
        rows_text(&mut out, &rows, t.window_frames);
        if let Some(tr) = &p.traj {
            let _ = writeln!(
                out,
                "camera trajectory over {} runs: RMS {:.3} m, {} % of path (worst run {} %); worst \
                 |scale error| {:.2} %, after the start {} %",
                tr.runs,
                tr.ate_rms_m,
                num(tr.ate_pct_of_path, 2),
                num(tr.ate_pct_of_path_worst, 2),
                tr.scale_error_pct_worst,
                num(tr.scale_after_error_pct_worst, 2)
            );
        }
        out.push('\n');
    }
    let _ = writeln!(
        out,
        "paper (Wang et al. ICCV 2021, Mo2Cap2 on their test set; Tables 1 and 2), mm"
    );
    let _ = writeln!(
        out,
        "{:<24}{:>16}{:>16}{:>16}",
        "row", "Global  vs raw", "PA  vs raw", "BA  vs raw"
    );
    let raw = &PAPER[0];
    for p in &PAPER {
        let base = p.name != "raw";
        let cell = |v: f64, b: f64| {
            format!(
                "{:>8.2}{:>8}",
                v,
                pct(rel_pct(Some(v), Some(b)).filter(|_| base))
            )
        };
        let _ = writeln!(
            out,
            "{:<24}{}{}{}",
            label(p.name),
            cell(p.global_mpjpe, raw.global_mpjpe),
            cell(p.pa_mpjpe, raw.pa_mpjpe),
            cell(p.ba_mpjpe, raw.ba_mpjpe)
        );
    }
    if !t.targets.is_empty() {
        let scope = if t.pooled.is_some() {
            "pooled"
        } else {
            "this run"
        };
        let _ = writeln!(out, "\ntargets ({scope}; issue 6):");
        for g in &t.targets {
            let _ = writeln!(
                out,
                "  {:<4} {:<60} {:>9.3} (bound {:.3})",
                if g.pass { "PASS" } else { "FAIL" },
                g.what,
                g.value,
                g.bound
            );
        }
    }
    out
}

/// The per-frame errors of each row on the common frames (for the figure).
pub fn per_frame_rows(
    run: &RunData,
    opt: &TableOptions,
) -> Result<Vec<(String, Vec<FrameErrors>)>> {
    let (gt, rows) = run.common(opt.eval.include_invalid)?;
    run.rows
        .iter()
        .zip(&rows)
        .map(|((n, _), r)| Ok((n.clone(), per_frame(r, &gt, &opt.eval)?)))
        .collect()
}

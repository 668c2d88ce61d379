//! Evaluation of a recorded prediction against ground truth, both as pose-CSV rows (std): what
//! `egopose eval` prints.
//!
//! ## Policy
//! - Rows are matched by frame number; both files must hold the same frames (the error lists
//!   the frames missing on either side).
//! - **Which frames count.** A frame is evaluated when neither the prediction nor the ground
//!   truth is `invalid:*`; `tracked` and `coasting` predictions both count (a coasting pose is an
//!   output the avatar is meant to use). An invalid record's joints are filler by contract (the
//!   last pose repeated, or zeros before the first one): scoring them would measure the filler,
//!   and an all-zero pose has no Procrustes alignment at all. The counts by status are always
//!   reported, so what was left out is visible. `include_invalid` evaluates every row instead
//!   (and fails, naming the frame, if one has no alignment).
//! - **Global MPJPE windows** are blocks of `window` frame numbers counted from the first row
//!   (frames `first + k*window .. first + (k+1)*window`), so they stay tied to time when frames
//!   are left out; each window aligns the evaluated frames it holds, and the last, partial,
//!   block is a window of its own (see [`super`]). Windows without evaluated frames are skipped.
//! - **Jitter and foot skate** need consecutive frames: they run over each maximal run of
//!   evaluated frames with consecutive numbers, and the runs are merged sample-weighted.
//! - **Frame period**: `1 / fps` when given, otherwise the ground truth's mean frame period,
//!   `(t_last - t_first) / (frame_last - frame_first)`.

use std::collections::BTreeMap;

use anyhow::{Context, Result, bail};
use serde::Serialize;

use glam::DVec3;

use crate::device::csv::{PoseRow, status_str};
use crate::geometry::Align;
use crate::hal::TrackStatus;
use crate::metrics::{
    Accum, FootContact, FootSkate, MetricError, Pose, ba_mpjpe, foot_skate, global_window,
    global_window_with, jitter, mpjpe, pa_frame, pa_mpjpe, v,
};
use crate::skeleton::NUM_JOINTS;

/// Options of [`evaluate`].
#[derive(Clone, Copy, Debug)]
pub struct EvalOptions {
    /// Global MPJPE window, frames (the paper: 100).
    pub window: usize,
    /// Frame rate, if the `t_ns` column should not be used to derive the frame period.
    pub fps: Option<f64>,
    /// Evaluate invalid rows too.
    pub include_invalid: bool,
    /// Foot contact thresholds.
    pub contact: FootContact,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            window: 100,
            fps: None,
            include_invalid: false,
            contact: FootContact::default(),
        }
    }
}

/// The numbers `egopose eval` prints (errors in millimetres; `--json` prints this struct).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EvalReport {
    /// Global MPJPE, mm.
    pub global_mpjpe: f64,
    /// Global MPJPE with each window aligned rigidly (rotation and translation, no scale), mm.
    pub global_rigid_mpjpe: f64,
    /// PA-MPJPE, mm.
    pub pa_mpjpe: f64,
    /// BA-MPJPE, mm.
    pub ba_mpjpe: f64,
    /// MPJPE without alignment (world frame), mm.
    pub mpjpe: f64,
    /// Mean joint acceleration of the prediction, m/s^2 (None without 3 consecutive frames).
    pub jitter_pred_m_s2: Option<f64>,
    /// The same for the ground truth.
    pub jitter_gt_m_s2: Option<f64>,
    /// Number of jitter samples (15 joints per interior frame of each run of consecutive
    /// evaluated frames), the weight of this report's jitter when runs are pooled.
    pub jitter_samples: u64,
    /// Predicted foot joints' horizontal motion while the truth's foot is planted, mm per frame.
    pub foot_skate_pred_mm: Option<f64>,
    /// The truth's own horizontal foot motion over the same samples, mm per frame.
    pub foot_skate_gt_mm: Option<f64>,
    /// Number of (foot joint, frame pair) contact samples.
    pub foot_contact_samples: u64,
    /// Rows in each file.
    pub frames_total: usize,
    /// Frames that took part.
    pub frames_evaluated: usize,
    /// Whether invalid rows were evaluated.
    pub include_invalid: bool,
    /// Global MPJPE window length, frames.
    pub window_frames: usize,
    /// Windows evaluated.
    pub windows: usize,
    /// Evaluated frames in the last window.
    pub last_window_frames: usize,
    /// Frame period used, seconds.
    pub dt_s: f64,
    /// Prediction rows by status (`tracked`, `coasting`, `invalid:<reason>`).
    pub status_counts: BTreeMap<String, usize>,
    /// Ground-truth rows that are not `tracked`, by status.
    pub gt_status_counts: BTreeMap<String, usize>,
}

/// Describes a set of frame numbers briefly: the first few and the count.
fn list_frames(frames: &[u64]) -> String {
    let shown: Vec<String> = frames.iter().take(8).map(|f| f.to_string()).collect();
    let more = if frames.len() > 8 { ", ..." } else { "" };
    format!("{} frame(s): {}{more}", frames.len(), shown.join(", "))
}

/// Replaces the slice index in a metric error by the frame number it stands for.
fn relabel(e: MetricError, frames: &[u64]) -> MetricError {
    let f = |i: usize| frames.get(i).map_or(i, |&n| n as usize);
    match e {
        MetricError::NonFinite { side, frame, joint } => MetricError::NonFinite {
            side,
            frame: f(frame),
            joint,
        },
        MetricError::DegeneratePrediction { frame } => {
            MetricError::DegeneratePrediction { frame: f(frame) }
        }
        MetricError::ZeroLengthBone { side, frame, joint } => MetricError::ZeroLengthBone {
            side,
            frame: f(frame),
            joint,
        },
        other => other,
    }
}

fn is_invalid(s: TrackStatus) -> bool {
    matches!(s, TrackStatus::Invalid(_))
}

/// The frames of a prediction / ground-truth pair that take part, after the policy above.
struct Prepared {
    dt_s: f64,
    status_counts: BTreeMap<String, usize>,
    gt_status_counts: BTreeMap<String, usize>,
    /// Frame numbers of the evaluated rows.
    frames: Vec<u64>,
    /// Their `t_ns` (ground truth).
    t_ns: Vec<i64>,
    p: Vec<Pose>,
    g: Vec<Pose>,
    /// Frame number of the first ground-truth row (windows count from it).
    first: u64,
}

impl Prepared {
    fn ctx(&self) -> impl Fn(MetricError) -> anyhow::Error + '_ {
        |e: MetricError| anyhow::Error::msg(relabel(e, &self.frames).to_string())
    }

    /// The Global MPJPE windows as index ranges `start..end` into the evaluated frames.
    fn windows(&self, window: usize) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        let mut start = 0;
        while start < self.frames.len() {
            let block = (self.frames[start] - self.first) / window as u64;
            let mut end = start;
            while end < self.frames.len()
                && (self.frames[end] - self.first) / window as u64 == block
            {
                end += 1;
            }
            out.push((start, end));
            start = end;
        }
        out
    }
}

fn prepare(pred: &[PoseRow], gt: &[PoseRow], opt: &EvalOptions) -> Result<Prepared> {
    if opt.window == 0 {
        bail!("the Global MPJPE window must be at least 1 frame");
    }
    if gt.is_empty() {
        bail!("the ground truth has no rows");
    }
    // Match by frame number (rows are strictly increasing, as the CSV reader guarantees).
    let (mut only_pred, mut only_gt) = (Vec::new(), Vec::new());
    let (mut i, mut j) = (0, 0);
    while i < pred.len() || j < gt.len() {
        match (pred.get(i), gt.get(j)) {
            (Some(p), Some(g)) if p.frame == g.frame => {
                i += 1;
                j += 1;
            }
            (Some(p), Some(g)) if p.frame < g.frame => {
                only_pred.push(p.frame);
                i += 1;
            }
            (Some(p), None) => {
                only_pred.push(p.frame);
                i += 1;
            }
            (_, Some(g)) => {
                only_gt.push(g.frame);
                j += 1;
            }
            (None, None) => unreachable!(),
        }
    }
    if !only_pred.is_empty() || !only_gt.is_empty() {
        let mut msg = String::from("prediction and ground truth do not hold the same frames");
        if !only_gt.is_empty() {
            msg += &format!("; missing from the prediction: {}", list_frames(&only_gt));
        }
        if !only_pred.is_empty() {
            msg += &format!(
                "; missing from the ground truth: {}",
                list_frames(&only_pred)
            );
        }
        bail!(msg);
    }
    let t_mismatch = pred
        .iter()
        .zip(gt)
        .filter(|(p, g)| p.t_ns != g.t_ns)
        .count();
    if t_mismatch > 0 {
        log::warn!("{t_mismatch} frame(s) have different t_ns in prediction and ground truth");
    }

    let dt_s = match opt.fps {
        Some(fps) if fps.is_finite() && fps > 0.0 => 1.0 / fps,
        Some(fps) => bail!("--fps {fps} must be positive"),
        None => {
            let (a, b) = (&gt[0], &gt[gt.len() - 1]);
            let dt = if b.frame > a.frame {
                (b.t_ns - a.t_ns) as f64 / (b.frame - a.frame) as f64 / 1e9
            } else {
                0.0
            };
            if dt.is_nan() || dt <= 0.0 {
                bail!("cannot derive the frame period from the ground truth's t_ns; pass --fps");
            }
            dt
        }
    };

    let mut status_counts = BTreeMap::new();
    let mut gt_status_counts = BTreeMap::new();
    for (p, g) in pred.iter().zip(gt) {
        *status_counts.entry(status_str(p.status)).or_insert(0) += 1;
        if g.status != TrackStatus::Tracked {
            *gt_status_counts.entry(status_str(g.status)).or_insert(0) += 1;
        }
    }

    let keep: Vec<usize> = (0..gt.len())
        .filter(|&k| {
            opt.include_invalid || !(is_invalid(pred[k].status) || is_invalid(gt[k].status))
        })
        .collect();
    if keep.is_empty() {
        bail!("no frame to evaluate: every row is invalid in the prediction or the ground truth");
    }
    Ok(Prepared {
        dt_s,
        status_counts,
        gt_status_counts,
        frames: keep.iter().map(|&k| gt[k].frame).collect(),
        t_ns: keep.iter().map(|&k| gt[k].t_ns).collect(),
        p: keep.iter().map(|&k| pred[k].joints_world).collect(),
        g: keep.iter().map(|&k| gt[k].joints_world).collect(),
        first: gt[0].frame,
    })
}

/// Evaluates `pred` against `gt` (rows of two pose CSVs).
pub fn evaluate(pred: &[PoseRow], gt: &[PoseRow], opt: &EvalOptions) -> Result<EvalReport> {
    let prep = prepare(pred, gt, opt)?;
    let Prepared {
        dt_s,
        ref frames,
        ref p,
        ref g,
        ..
    } = prep;
    let ctx = prep.ctx();

    let mpjpe_m = mpjpe(p, g).map_err(&ctx).context("MPJPE")?;
    let pa_m = pa_mpjpe(p, g).map_err(&ctx).context("PA-MPJPE")?;
    let ba_m = ba_mpjpe(p, g).map_err(&ctx).context("BA-MPJPE")?;

    // Global MPJPE over blocks of frame numbers.
    let (mut sum, mut n, mut windows, mut last) = (0.0, 0usize, 0usize, 0usize);
    let mut sum_rigid = 0.0;
    for (start, end) in prep.windows(opt.window) {
        let (_, e) = global_window(&p[start..end], &g[start..end], start)
            .map_err(&ctx)
            .context("Global MPJPE")?;
        let (_, er) = global_window_with(&p[start..end], &g[start..end], start, Align::Rigid)
            .map_err(&ctx)
            .context("Global MPJPE, rigid")?;
        sum += e * (end - start) as f64;
        sum_rigid += er * (end - start) as f64;
        n += end - start;
        windows += 1;
        last = end - start;
    }

    // Jitter and foot skate over runs of consecutive frame numbers.
    let (mut jit_p, mut jit_g, mut skate) =
        (Accum::default(), Accum::default(), FootSkate::default());
    let mut start = 0;
    while start < frames.len() {
        let mut end = start + 1;
        while end < frames.len() && frames[end] == frames[end - 1] + 1 {
            end += 1;
        }
        let (rp, rg) = (&p[start..end], &g[start..end]);
        jit_p.merge(jitter(rp, dt_s).map_err(&ctx)?);
        jit_g.merge(jitter(rg, dt_s).map_err(&ctx)?);
        skate.merge(foot_skate(rp, rg, dt_s, &opt.contact).map_err(&ctx)?);
        start = end;
    }

    Ok(EvalReport {
        global_mpjpe: 1000.0 * sum / n as f64,
        global_rigid_mpjpe: 1000.0 * sum_rigid / n as f64,
        pa_mpjpe: 1000.0 * pa_m,
        ba_mpjpe: 1000.0 * ba_m,
        mpjpe: 1000.0 * mpjpe_m,
        jitter_pred_m_s2: jit_p.mean(),
        jitter_gt_m_s2: jit_g.mean(),
        jitter_samples: jit_p.count,
        foot_skate_pred_mm: skate.pred.mean().map(|x| 1000.0 * x),
        foot_skate_gt_mm: skate.gt.mean().map(|x| 1000.0 * x),
        foot_contact_samples: skate.pred.count,
        frames_total: gt.len(),
        frames_evaluated: frames.len(),
        include_invalid: opt.include_invalid,
        window_frames: opt.window,
        windows,
        last_window_frames: last,
        dt_s,
        status_counts: prep.status_counts.clone(),
        gt_status_counts: prep.gt_status_counts.clone(),
    })
}

/// One evaluated frame's errors (metres), for per-frame plots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameErrors {
    /// Frame number.
    pub frame: u64,
    /// Ground-truth time, ns.
    pub t_ns: i64,
    /// Mean joint error without alignment.
    pub mpjpe_m: f64,
    /// Mean joint error after this frame's own similarity alignment (its PA-MPJPE term).
    pub pa_m: f64,
    /// Mean joint error after its Global MPJPE window's alignment (its Global MPJPE term).
    pub global_m: f64,
}

/// The per-frame terms of MPJPE, PA-MPJPE and Global MPJPE over the frames [`evaluate`] uses
/// (same policy, same windows): their frame-weighted means are the report's numbers.
pub fn per_frame(pred: &[PoseRow], gt: &[PoseRow], opt: &EvalOptions) -> Result<Vec<FrameErrors>> {
    let prep = prepare(pred, gt, opt)?;
    let ctx = prep.ctx();
    let (p, g) = (&prep.p, &prep.g);
    let mut out = Vec::with_capacity(p.len());
    for (start, end) in prep.windows(opt.window) {
        let (t, _) = global_window(&p[start..end], &g[start..end], start)
            .map_err(&ctx)
            .context("Global MPJPE")?;
        for k in start..end {
            let err = |f: &dyn Fn(DVec3) -> DVec3| {
                p[k].iter()
                    .zip(&g[k])
                    .map(|(a, b)| (f(v(*a)) - v(*b)).length())
                    .sum::<f64>()
                    / NUM_JOINTS as f64
            };
            out.push(FrameErrors {
                frame: prep.frames[k],
                t_ns: prep.t_ns[k],
                mpjpe_m: err(&|x| x),
                pa_m: pa_frame(&p[k], &g[k], k).map_err(&ctx)?.1,
                global_m: err(&|x| t.apply(x)),
            });
        }
    }
    Ok(out)
}

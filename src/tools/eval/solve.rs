//! The local solver's effect on noisy detections of real motion (`egopose solve eval`), on the
//! motion priors' held-out validation clips.
//!
//! For every clip of the split ([`crate::tools::split`], paths under the data folder), imported
//! at 25 fps with its fitted head camera, the camera-frame ground truth goes frame by frame
//! through the noisy detector of evaluation mode (b) ([`crate::tools::sim::detector`]), and its
//! output is decoded and filled as the pipeline does it ([`crate::local::Decoder`],
//! [`crate::pipeline::segment::fill_missing`]): the detections `P̃` and the heatmaps of each
//! 10-frame segment. The raw row's PA-MPJPE on these clips is what the detector's noise is
//! calibrated on (part `all`, about 100 mm, like Mo2Cap2 in the paper).
//!
//! Rows: the noisy input, Gaussian smoothing of it over the whole clip
//! ([`crate::pipeline::smooth`], the paper's "+Smooth"), the prior's reconstruction alone
//! (encoder mean → decoder, no iterations), the full solve (heatmaps), and with ablations the
//! keypoint-reprojection and no-prior solves. Metrics from [`crate::metrics`]: PA-MPJPE, MPJPE
//! (camera frame) and jitter (m/s²).
//!
//! Tuning vs reporting: [`Part::Tune`] uses the split's `role = "tune"` clips,
//! [`Part::Report`] its `role = "report"` ones ([`crate::tools::split::Role`]). Until issue 17
//! the halves were the even- and odd-numbered clips; the report half then held 94_08, on which
//! the fusion's tilt prior had been tuned, so it moved to the tune clips.
#![allow(clippy::needless_range_loop)] // (frame, joint) index math over parallel arrays

use std::fmt;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::camera::{Calibration, CropMap};
use crate::hal::{Frame, PixelFormat};
use crate::local::{
    Decoder, HEATMAP_LEN, HEATMAP_SIDE, INPUT_SIDE, LocalModel, LocalOutput, LocalPose,
};
use crate::metrics::{self, Pose};
use crate::pipeline::segment::fill_missing;
use crate::pipeline::smooth;
use crate::prior::{self, J, Segment, T};
use crate::solve::{Config, HeatmapView, NoPrior, Observation, Solver, Status, Weights};
use crate::tools::mocap::{ImportOptions, import_path};
use crate::tools::prior_windows::source_fps_override;
use crate::tools::sim::detector::{NoisyConfig, NoisyDetector};
use crate::tools::split::Role;
use crate::tools::split::Split;
use crate::tools::truth::JointTruth;

/// Which clips of the split.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// The split's `tune` clips (weights are chosen on these).
    Tune,
    /// The split's `report` clips.
    Report,
    /// Every clip.
    All,
}

impl Part {
    /// `tune`, `report` or `all`.
    pub fn parse(s: &str) -> Option<Part> {
        match s {
            "tune" => Some(Part::Tune),
            "report" => Some(Part::Report),
            "all" => Some(Part::All),
            _ => None,
        }
    }

    fn takes(self, role: Role) -> bool {
        match self {
            Part::Tune => role == Role::Tune,
            Part::Report => role == Role::Report,
            Part::All => true,
        }
    }
}

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct SolveEvalOptions {
    /// The shared data folder the split's paths are relative to.
    pub data: PathBuf,
    /// The split file.
    pub split: PathBuf,
    /// Which of its clips.
    pub part: Part,
    /// Seed of the detector's noise.
    pub seed: u64,
    /// The detector's error model.
    pub noise: NoisyConfig,
    /// The local solve's settings.
    pub cfg: Config,
    /// Width of the +Smooth row's Gaussian, frames.
    pub smooth_sigma_frames: f32,
    /// Also the keypoint-reprojection and no-prior solves.
    pub ablations: bool,
}

/// One row's scores.
#[derive(Clone, Debug, PartialEq)]
pub struct RowScore {
    /// The row's name.
    pub name: String,
    /// PA-MPJPE, mm.
    pub pa_mm: f64,
    /// MPJPE in the camera frame, mm.
    pub mpjpe_mm: f64,
    /// Jitter, m/s².
    pub jitter: f64,
    /// Mean solve time per segment, ms (`None` for rows that do not solve).
    pub ms_per_segment: Option<f64>,
    /// Solves whose result was flagged.
    pub flagged: usize,
}

/// The evaluation's result.
#[derive(Clone, Debug)]
pub struct SolveEvalReport {
    /// Clips evaluated.
    pub clips: usize,
    /// Frames evaluated (whole segments only).
    pub frames: usize,
    /// Jitter of the ground truth, m/s².
    pub truth_jitter: f64,
    /// The rows, in table order.
    pub rows: Vec<RowScore>,
}

impl fmt::Display for SolveEvalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "| variant | PA-MPJPE mm | MPJPE mm | jitter m/s^2 | ms/segment | flagged |"
        )?;
        writeln!(f, "|---|---|---|---|---|---|")?;
        writeln!(f, "| ground truth | 0 | 0 | {:.2} | | |", self.truth_jitter)?;
        for r in &self.rows {
            let ms = r
                .ms_per_segment
                .map_or(String::new(), |m| format!("{m:.3}"));
            writeln!(
                f,
                "| {} | {:.1} | {:.1} | {:.2} | {ms} | {} |",
                r.name, r.pa_mm, r.mpjpe_mm, r.jitter, r.flagged
            )?;
        }
        Ok(())
    }
}

/// One segment's detections by the noisy detector (the pipeline's decoding of its output).
struct Noisy {
    detected: Segment,
    keypoints: [[[f32; 2]; J]; T],
    heatmaps: Vec<f32>,
}

/// Runs `det` over the 10 frames from `first` (it knows their truth), decoding each output as
/// the pipeline does and filling each missing joint from the segment as the pipeline does.
fn synthesize(
    first: u64,
    det: &mut NoisyDetector,
    decoder: &Decoder,
    out: &mut LocalOutput,
) -> Result<Noisy> {
    let pixels = vec![0u8; INPUT_SIDE * INPUT_SIDE];
    let mut raw: Segment = [[[f32::NAN; 3]; J]; T];
    let mut n = Noisy {
        detected: raw,
        keypoints: [[[f32::NAN; 2]; J]; T],
        heatmaps: vec![0.0f32; T * HEATMAP_LEN],
    };
    let mut pose = LocalPose::zeroed();
    for t in 0..T {
        let seq = first + t as u64;
        let t_ns = seq as i64 * (1e9 / prior::FPS) as i64;
        let s = INPUT_SIDE as u32;
        let frame = Frame::new_checked(seq, t_ns, s, s, s, PixelFormat::Grey8, &pixels)
            .expect("a full crop buffer");
        det.infer(&frame, out)
            .map_err(|e| anyhow::anyhow!("noisy detector, frame {seq}: {e}"))?;
        decoder
            .decode(out, &mut pose)
            .map_err(|e| anyhow::anyhow!("noisy detector, frame {seq}: {e}"))?;
        for j in 0..J {
            if pose.confidence[j] > 0.0 {
                raw[t][j] = pose.joints_cam[j];
                n.keypoints[t][j] = pose.pixels[j];
            }
        }
        n.heatmaps[t * HEATMAP_LEN..(t + 1) * HEATMAP_LEN].copy_from_slice(&out.heatmaps);
    }
    n.detected = fill_missing(&raw, |t, j| raw[t][j][0].is_finite()).0;
    Ok(n)
}

struct Row {
    name: String,
    seqs: Vec<Vec<Pose>>,
    time_s: f64,
    solves: usize,
    flagged: usize,
}

impl Row {
    fn new(name: impl Into<String>) -> Row {
        Row {
            name: name.into(),
            seqs: vec![],
            time_s: 0.0,
            solves: 0,
            flagged: 0,
        }
    }
}

/// Runs the evaluation (module doc). Needs a roomy stack for the no-prior ablation (its
/// solver holds a 450 x 450 system, ~4.3 MB): the CLI runs it on a 256 MiB thread.
pub fn evaluate(o: &SolveEvalOptions) -> Result<SolveEvalReport> {
    let split = Split::read(&o.split)?;
    let clips: Vec<&str> = split
        .val
        .iter()
        .filter(|c| o.part.takes(c.role))
        .map(|c| c.clip.as_str())
        .collect();
    let calib = Calibration::default_egowholemocap();
    let crop = CropMap::new(&calib, INPUT_SIDE as u32);
    let decoder = Decoder::new(&calib);
    let noise = o
        .noise
        .checked()
        .context("the detector's noise settings are out of range")?;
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
        Row::new(format!(
            "+Smooth (Gaussian, sigma {} frame)",
            o.smooth_sigma_frames
        )),
        Row::new("prior only (decode(encode(input)))"),
        Row::new("solve: heatmaps (full)"),
    ];
    if o.ablations {
        rows.push(Row::new("solve: keypoint reprojection"));
        rows.push(Row::new("solve: no prior (450 unknowns)"));
    }
    let mut frames = 0usize;
    for (ci, file) in clips.iter().enumerate() {
        let path = o.data.join(file);
        let opts = ImportOptions {
            source_fps: source_fps_override(file),
            ..ImportOptions::default()
        };
        let clip = import_path(&path, &opts).map_err(|e| anyhow::anyhow!("{e}"))?;
        let n_seg = clip.frames.len() / T;
        if n_seg == 0 {
            log::warn!("{file}: shorter than one segment, left out");
            continue;
        }
        // One detector per clip (its correlated error starts afresh), seeded from the clip.
        let truth = JointTruth::from_pairs(
            clip.frames
                .iter()
                .enumerate()
                .map(|(i, f)| (i as u64, f.joints_cam)),
        );
        let mut det = NoisyDetector::new(
            &calib,
            noise,
            o.seed.wrapping_mul(1_000_003) + ci as u64,
            truth,
        );
        let mut gt = Vec::with_capacity(n_seg * T);
        let mut outs: Vec<Vec<Pose>> = vec![Vec::with_capacity(n_seg * T); rows.len()];
        for s in 0..n_seg {
            let truth: Segment = core::array::from_fn(|t| clip.frames[s * T + t].joints_cam);
            let noisy = synthesize((s * T) as u64, &mut det, &decoder, &mut out_buf)?;
            gt.extend_from_slice(&truth);
            outs[0].extend_from_slice(&noisy.detected);
            let maps = HeatmapView::new(&noisy.heatmaps, HEATMAP_SIDE, crop)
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
        let mut smoothed = outs[0].clone();
        smooth::gaussian(&outs[0], &mut smoothed, o.smooth_sigma_frames, |_| true);
        outs[1] = smoothed;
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
    let (_, _, truth_jitter) = metric(&gt_rows)?;
    let mut scores = Vec::with_capacity(rows.len());
    for r in &rows {
        let (pa_mm, mpjpe_mm, jitter) = metric(&r.seqs)?;
        scores.push(RowScore {
            name: r.name.clone(),
            pa_mm,
            mpjpe_mm,
            jitter,
            ms_per_segment: (r.solves > 0).then(|| r.time_s / r.solves as f64 * 1e3),
            flagged: r.flagged,
        });
    }
    Ok(SolveEvalReport {
        clips: gt_rows.len(),
        frames,
        truth_jitter,
        rows: scores,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The solver on the bundled walk (a one-clip split of the test data): the solve and the
    /// smoothing both beat the noisy input, and the same seed gives the same table.
    #[test]
    fn the_solve_beats_the_noisy_input_on_the_bundled_walk() {
        let dir = std::env::temp_dir().join(format!("egopose-solve-eval-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let split = dir.join("split.toml");
        std::fs::write(
            &split,
            "[[val]]\nclip = \"cmu_131_01_bvh11.bvh\"\nreason = \"walk\"\nrole = \"report\"\n",
        )
        .unwrap();
        let o = SolveEvalOptions {
            data: std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mocap"),
            split,
            part: Part::All,
            seed: 1,
            noise: NoisyConfig::MO2CAP2,
            cfg: Config::DEFAULT,
            smooth_sigma_frames: 1.0,
            ablations: false,
        };
        let r = evaluate(&o).unwrap();
        assert_eq!(r.clips, 1);
        assert_eq!(r.frames % T, 0);
        let pa = |k: usize| r.rows[k].pa_mm;
        assert!(pa(1) < pa(0), "smoothing: {} vs {}", pa(1), pa(0));
        assert!(pa(3) < pa(1), "solve: {} vs smooth {}", pa(3), pa(1));
        assert!(r.rows[3].jitter < r.rows[0].jitter);
        let again = evaluate(&o).unwrap();
        assert_eq!(r.rows[3].pa_mm, again.rows[3].pa_mm);
        std::fs::remove_dir_all(&dir).ok();
    }
}

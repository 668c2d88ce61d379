//! `egopose eval PRED.csv GT.csv [--json] [--window N] [--fps F] [--include-invalid]`: the
//! paper's metrics of a recorded prediction against ground truth (pose CSVs). The policy (which
//! frames count, windows, frame period) is documented in `egopose::tools::eval::report`.
//!
//! `egopose eval --dir RUN [--dir RUN2 ...]` (or one run named file by file with `--gt`,
//! `--row NAME=FILE`, `--traj`, `--gt-traj`, `--vo-traj`): the paper's table over the variants
//! of each run, pooled over runs, with the camera trajectory's error and `--png` figures
//! (`egopose::tools::eval::table`, `egopose::tools::eval::figure`, `docs/eval.md`).

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use egopose::device::csv::read_pose_csv;
use egopose::device::tum::read_tum;
use egopose::tools::eval::figure::write_run_png;
use egopose::tools::eval::report::{EvalReport, evaluate};
use egopose::tools::eval::table::{self, RunData, RunFiles, TableOptions};

const HELP: &str = "\
usage: egopose eval PRED.csv GT.csv [--json] [--window N] [--fps F] [--include-invalid]
       egopose eval --dir RUN [--dir RUN ...] [--png PATH] [--json] [options]
       egopose eval --gt GT.csv --row NAME=FILE... [--traj CAM.txt --gt-traj GT_CAM.txt]
                    [--vo-traj VO.txt] [--name NAME] [--png PATH] [--json] [options]
       egopose eval --traj CAM.txt --gt-traj GT_CAM.txt [--json]

Global MPJPE, PA-MPJPE, BA-MPJPE and MPJPE (mm), jitter and foot skate of PRED against GT, both
pose CSVs (frame,t_ns,status,j0_x,...,j14_z; world frame, metres). Rows are matched by frame.
Frames whose status is invalid:* (in either file) are left out unless --include-invalid.

  --json             print one JSON object (keys global_mpjpe, global_rigid_mpjpe, pa_mpjpe,
                     ba_mpjpe, mpjpe in mm, and the rest of the table)
  --window N         Global MPJPE window in frames (default 100, as in the paper)
  --fps F            frame rate for jitter and foot skate (default: from GT's t_ns)
  --include-invalid  evaluate invalid rows too

The paper's table (docs/eval.md): a run directory holds gt.csv, any of raw.csv, smooth.csv,
no-local.csv, no-global.csv, full.csv, and optionally cam.txt + gt_cam.txt (fused and true
camera trajectories, TUM `t x y z qx qy qz qw`) and vo.txt (raw VO). Every row is scored on the
frames valid in the ground truth and in all rows; each row's change vs raw is shown, the
paper's numbers beside. Several --dir: each run, then all pooled (frame-weighted).

  --png PATH         one run: write its figure to PATH; several: PATH is a directory, one
                     RUN_NAME.png per run
  --tol S            trajectory time association tolerance, s (default 0.005)
  --scale-after S    the second scale fit starts S seconds in (default 10)
  --rpe-delta S      relative pose error step, s (default 1)
";

/// Runs `egopose eval`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut parser = lexopt::Parser::from_args(args);
    let mut files: Vec<PathBuf> = Vec::new();
    let mut json = false;
    let mut topt = TableOptions::default();
    let mut dirs: Vec<PathBuf> = Vec::new();
    let mut one = RunFiles {
        name: "run".into(),
        ..RunFiles::default()
    };
    let mut png: Option<PathBuf> = None;
    let opt = &mut topt.eval;
    let (mut topt_tol, mut topt_after, mut topt_rpe): (Option<f64>, Option<f64>, Option<f64>) =
        (None, None, None);
    while let Some(arg) = parser.next()? {
        match arg {
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Long("json") => json = true,
            Long("window") => {
                opt.window = parser
                    .value()?
                    .parse()
                    .context("--window takes a frame count")?
            }
            Long("fps") => opt.fps = Some(parser.value()?.parse().context("--fps takes a number")?),
            Long("include-invalid") => opt.include_invalid = true,
            Long("dir") => dirs.push(parser.value()?.into()),
            Long("gt") => one.gt = parser.value()?.into(),
            Long("row") => {
                let v = parser.value()?;
                let v = v.to_str().context("--row NAME=FILE must be UTF-8")?;
                let Some((name, file)) = v.split_once('=') else {
                    bail!("--row takes NAME=FILE (e.g. raw=out/raw.csv), got {v:?}");
                };
                if name.is_empty() || one.rows.iter().any(|(n, _)| n == name) {
                    bail!("--row {v:?}: the row name must be non-empty and unique");
                }
                one.rows.push((name.to_string(), file.into()));
            }
            Long("traj") => one.traj = Some(parser.value()?.into()),
            Long("gt-traj") => one.gt_traj = Some(parser.value()?.into()),
            Long("vo-traj") => one.vo_traj = Some(parser.value()?.into()),
            Long("name") => one.name = parser.value()?.string()?,
            Long("png") => png = Some(parser.value()?.into()),
            Long("tol") => topt_tol = Some(parser.value()?.parse().context("--tol takes seconds")?),
            Long("scale-after") => {
                topt_after = Some(
                    parser
                        .value()?
                        .parse()
                        .context("--scale-after takes seconds")?,
                )
            }
            Long("rpe-delta") => {
                topt_rpe = Some(
                    parser
                        .value()?
                        .parse()
                        .context("--rpe-delta takes seconds")?,
                )
            }
            Value(v) => files.push(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    if let Some(t) = topt_tol {
        topt.traj_tol_s = t;
    }
    if let Some(t) = topt_after {
        topt.scale_after_s = t;
    }
    if let Some(t) = topt_rpe {
        topt.rpe_delta_s = t;
    }
    let explicit = !one.gt.as_os_str().is_empty() || !one.rows.is_empty();
    if !dirs.is_empty() || explicit || one.traj.is_some() || one.gt_traj.is_some() {
        if !files.is_empty() {
            bail!(
                "PRED.csv GT.csv cannot be combined with --dir / --gt / --row / --traj\n\n{HELP}"
            );
        }
        return run_table(dirs, explicit.then_some(one.clone()), one, png, json, &topt);
    }
    let opt = &topt.eval;
    let [pred_path, gt_path] = files.as_slice() else {
        bail!("expected two files, PRED.csv and GT.csv\n\n{HELP}");
    };
    let pred = read_pose_csv(pred_path)?;
    let gt = read_pose_csv(gt_path)?;
    let report = evaluate(&pred, &gt, opt).with_context(|| {
        format!(
            "evaluating {} against {}",
            pred_path.display(),
            gt_path.display()
        )
    })?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(())
}

/// The table mode: runs from directories and/or one run named file by file; or, with only
/// `--traj` and `--gt-traj`, the trajectory's errors alone.
fn run_table(
    dirs: Vec<PathBuf>,
    explicit: Option<RunFiles>,
    traj_only: RunFiles,
    png: Option<PathBuf>,
    json: bool,
    opt: &TableOptions,
) -> Result<()> {
    let mut files = Vec::new();
    for d in &dirs {
        files.push(RunFiles::from_dir(d)?);
    }
    if let Some(one) = explicit {
        if one.gt.as_os_str().is_empty() {
            bail!("--row needs --gt GT.csv");
        }
        if one.rows.is_empty() {
            bail!("--gt needs at least one --row NAME=FILE");
        }
        files.push(one);
    }
    if files.is_empty() {
        // Trajectories only.
        let (Some(est), Some(gt)) = (&traj_only.traj, &traj_only.gt_traj) else {
            bail!("--traj and --gt-traj go together\n\n{HELP}");
        };
        let (e, g) = (read_tum(est)?, read_tum(gt)?);
        let t = table::traj_result(&e, &g, opt)?;
        let vo = match &traj_only.vo_traj {
            Some(v) => Some(table::vo_result(&read_tum(v)?, &g, opt)?),
            None => None,
        };
        if json {
            println!(
                "{}",
                serde_json::to_string_pretty(&serde_json::json!({ "traj": t, "vo": vo }))?
            );
        } else {
            print!("{}", table::text_traj(&t, vo.as_ref()));
        }
        return Ok(());
    }
    let runs: Vec<RunData> = files
        .into_iter()
        .map(RunData::read)
        .collect::<Result<_>>()?;
    let t = table::build(&runs, opt)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&t)?);
    } else {
        print!("{}", table::text(&t));
    }
    if let Some(png) = png {
        if runs.len() == 1 {
            write_run_png(&runs[0], &t.runs[0], opt, &png)?;
            log::info!("wrote {}", png.display());
        } else {
            std::fs::create_dir_all(&png).with_context(|| format!("creating {}", png.display()))?;
            for (run, res) in runs.iter().zip(&t.runs) {
                let p = png.join(format!("{}.png", res.name));
                write_run_png(run, res, opt, &p)?;
                log::info!("wrote {}", p.display());
            }
        }
    }
    Ok(())
}

fn opt(x: Option<f64>, prec: usize) -> String {
    x.map_or("n/a".into(), |v| format!("{v:.prec$}"))
}

/// Prints the evaluation table `egopose eval` shows.
pub fn print_table(r: &EvalReport) {
    let row = |name: &str, value: String| println!("{name:<30}{value:>15}");
    row("metric", "value".into());
    row(
        &format!("Global MPJPE (mm, {}-frame)", r.window_frames),
        format!("{:.2}", r.global_mpjpe),
    );
    row(
        "Global MPJPE, rigid (mm)",
        format!("{:.2}", r.global_rigid_mpjpe),
    );
    row("PA-MPJPE (mm)", format!("{:.2}", r.pa_mpjpe));
    row("BA-MPJPE (mm)", format!("{:.2}", r.ba_mpjpe));
    row("MPJPE, no alignment (mm)", format!("{:.2}", r.mpjpe));
    row(
        "jitter pred / GT (m/s^2)",
        format!(
            "{} / {}",
            opt(r.jitter_pred_m_s2, 2),
            opt(r.jitter_gt_m_s2, 2)
        ),
    );
    row(
        "foot skate pred / GT (mm/fr)",
        format!(
            "{} / {}",
            opt(r.foot_skate_pred_mm, 2),
            opt(r.foot_skate_gt_mm, 2)
        ),
    );
    println!("foot contact samples: {}", r.foot_contact_samples);
    println!(
        "frames: {} evaluated of {}{}; {} window(s), last holds {}; dt {:.6} s",
        r.frames_evaluated,
        r.frames_total,
        if r.include_invalid {
            " (invalid rows included)"
        } else {
            " (invalid rows left out)"
        },
        r.windows,
        r.last_window_frames,
        r.dt_s
    );
    let counts: Vec<String> = r
        .status_counts
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    println!("prediction status: {}", counts.join(", "));
    if !r.gt_status_counts.is_empty() {
        let counts: Vec<String> = r
            .gt_status_counts
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        println!("ground truth not tracked: {}", counts.join(", "));
    }
}

//! `egopose eval PRED.csv GT.csv [--json] [--window N] [--fps F] [--include-invalid]`: the
//! paper's metrics of a recorded prediction against ground truth (pose CSVs). The policy (which
//! frames count, windows, frame period) is documented in `egopose::metrics::report`.

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use egopose::csv::read_pose_csv;
use egopose::metrics::report::{EvalOptions, EvalReport, evaluate};

const HELP: &str = "\
usage: egopose eval PRED.csv GT.csv [--json] [--window N] [--fps F] [--include-invalid]

Global MPJPE, PA-MPJPE, BA-MPJPE and MPJPE (mm), jitter and foot skate of PRED against GT, both
pose CSVs (frame,t_ns,status,j0_x,...,j14_z; world frame, metres). Rows are matched by frame.
Frames whose status is invalid:* (in either file) are left out unless --include-invalid.

  --json             print one JSON object (keys global_mpjpe, pa_mpjpe, ba_mpjpe, mpjpe in mm,
                     and the rest of the table)
  --window N         Global MPJPE window in frames (default 100, as in the paper)
  --fps F            frame rate for jitter and foot skate (default: from GT's t_ns)
  --include-invalid  evaluate invalid rows too
";

/// Runs `egopose eval`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut parser = lexopt::Parser::from_args(args);
    let mut files: Vec<PathBuf> = Vec::new();
    let mut json = false;
    let mut opt = EvalOptions::default();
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
            Value(v) => files.push(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    let [pred_path, gt_path] = files.as_slice() else {
        bail!("expected two files, PRED.csv and GT.csv\n\n{HELP}");
    };
    let pred = read_pose_csv(pred_path)?;
    let gt = read_pose_csv(gt_path)?;
    let report = evaluate(&pred, &gt, &opt).with_context(|| {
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

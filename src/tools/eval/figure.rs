//! The PNG of one evaluated run (std): what `egopose eval --png` writes.
//!
//! Left, the trajectories seen from above (world x right, y up, metres, equal scale): the true
//! camera path (black), the fused one after its yaw + translation alignment (blue; no scale, so
//! a scale error shows as a path of the wrong size), and the raw VO after its similarity
//! alignment (orange; scaled by its best scale). Without camera trajectories the panel shows
//! the neck joint of the ground truth and of the raw and full rows instead. A green dot marks
//! the start.
//!
//! Right, per-frame errors over time on the common frames: each frame's PA-MPJPE term (top) and
//! its Global MPJPE term, the error after its window's alignment (bottom), in mm, for the raw
//! (red), smooth (grey) and full (green) rows (whichever are present), with each row's mean in
//! the legend.

use std::path::Path;

use anyhow::{Context, Result};

use super::table::{RunData, RunResult, TableOptions, label, per_frame_rows};
use crate::geometry::Similarity;
use crate::metrics::trajectory::{self, Alignment, StampedPose, TrajOptions};
use crate::tools::plot::{Axes, legend, text};
use crate::tools::viz::{Canvas, Rgb};

const BLACK: Rgb = [20, 20, 20];
const BLUE: Rgb = [40, 90, 230];
const ORANGE: Rgb = [240, 140, 20];
const RED: Rgb = [220, 40, 40];
const GREEN: Rgb = [20, 160, 60];
const GREY: Rgb = [150, 150, 150];
const PURPLE: Rgb = [150, 60, 200];
const TEAL: Rgb = [20, 160, 170];

fn row_colour(name: &str) -> Rgb {
    match name {
        "raw" => RED,
        "smooth" => GREY,
        "no-local" => PURPLE,
        "no-global" => TEAL,
        "full" => GREEN,
        _ => ORANGE,
    }
}

/// Figure size, pixels.
pub const WIDTH: u32 = 1400;
/// Figure height.
pub const HEIGHT: u32 = 720;

fn aligned(
    est: &[StampedPose],
    gt: &[StampedPose],
    kind: Alignment,
    tol_s: f64,
) -> Option<Vec<[f64; 2]>> {
    let t: Similarity = trajectory::align(
        est,
        gt,
        &TrajOptions {
            tol_s,
            alignment: kind,
            skip_s: 0.0,
        },
    )
    .ok()?;
    Some(
        est.iter()
            .map(|p| {
                let q = t.apply(p.p_world_cam);
                [q.x, q.y]
            })
            .collect(),
    )
}

/// Draws the figure of one run and writes it to `path`.
pub fn write_run_png(
    run: &RunData,
    result: &RunResult,
    opt: &TableOptions,
    path: &Path,
) -> Result<()> {
    let mut c = Canvas::new(WIDTH, HEIGHT, [255, 255, 255]);
    text(
        &mut c,
        20,
        10,
        &format!("egopose eval: run {}", result.name),
        2,
        BLACK,
    );

    // Left: the map.
    let mut paths: Vec<(String, Rgb, Vec<[f64; 2]>)> = Vec::new();
    match (&run.gt_traj, &run.traj) {
        (Some(gt), est) => {
            paths.push((
                "true camera".into(),
                BLACK,
                gt.iter()
                    .map(|p| [p.p_world_cam.x, p.p_world_cam.y])
                    .collect(),
            ));
            if let Some(v) = run
                .vo_traj
                .as_ref()
                .and_then(|vo| aligned(vo, gt, Alignment::Similarity, opt.traj_tol_s))
            {
                let s = result.vo.map_or(f64::NAN, |v| v.scale);
                paths.push((
                    format!("raw VO, similarity-aligned (scale {s:.3})"),
                    ORANGE,
                    v,
                ));
            }
            if let Some(f) = est
                .as_ref()
                .and_then(|e| aligned(e, gt, Alignment::YawTranslation, opt.traj_tol_s))
            {
                let label = match result.traj {
                    Some(t) => format!(
                        "fused, yaw+transl. aligned: RMS {:.2} m ({:.1} % of path)",
                        t.ate_rms_m,
                        t.ate_pct_of_path.unwrap_or(f64::NAN)
                    ),
                    None => "fused".into(),
                };
                paths.push((label, BLUE, f));
            }
        }
        (None, _) => {
            let neck = |rows: &[crate::device::csv::PoseRow]| -> Vec<[f64; 2]> {
                rows.iter()
                    .map(|r| [r.joints_world[0][0] as f64, r.joints_world[0][1] as f64])
                    .collect()
            };
            paths.push(("true neck".into(), BLACK, neck(&run.gt)));
            for (n, rows) in &run.rows {
                if n == "raw" || n == "full" {
                    paths.push((format!("{} neck", label(n)), row_colour(n), neck(rows)));
                }
            }
        }
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (_, _, pts) in &paths {
        for p in pts.iter().filter(|p| p[0].is_finite() && p[1].is_finite()) {
            x0 = x0.min(p[0]);
            x1 = x1.max(p[0]);
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let pad = 0.08 * (x1 - x0).max(y1 - y0).max(0.5);
    let map = Axes {
        left: 60.0,
        top: 90.0,
        width: 560.0,
        height: 560.0,
        x_min: x0 - pad,
        x_max: x1 + pad,
        y_min: y0 - pad,
        y_max: y1 + pad,
    }
    .equal_aspect();
    text(&mut c, 60, 50, "seen from above (world x, y)", 1, BLACK);
    map.draw_frame(&mut c, "m", "y m");
    for (_, col, pts) in &paths {
        map.polyline(&mut c, pts.iter().map(|p| (p[0], p[1])), 2.0, *col);
    }
    if let Some(p) = paths.first().and_then(|(_, _, p)| p.first()) {
        let [u, v] = map.px(p[0], p[1]);
        c.disc(u, v, 5.0, GREEN);
    }
    let entries: Vec<(&str, Rgb)> = paths.iter().map(|(l, c, _)| (l.as_str(), *c)).collect();
    legend(&mut c, 70, 664, &entries);

    // Right: per-frame errors.
    let series = per_frame_rows(run, opt).context("per-frame errors")?;
    let shown: Vec<&(String, Vec<super::report::FrameErrors>)> = series
        .iter()
        .filter(|(n, _)| matches!(n.as_str(), "raw" | "smooth" | "full"))
        .collect();
    let shown = if shown.is_empty() {
        series.iter().collect()
    } else {
        shown
    };
    let t0 = run.gt.first().map_or(0, |r| r.t_ns);
    type Pick = fn(&super::report::FrameErrors) -> f64;
    let panels: [(&str, Pick, f32); 2] = [
        ("PA-MPJPE per frame (mm)", |e| e.pa_m, 70.0),
        (
            "Global MPJPE term per frame (mm, error after its window's alignment)",
            |e| e.global_m,
            395.0,
        ),
    ];
    let t_max = shown
        .iter()
        .flat_map(|(_, s)| s.iter().map(|e| (e.t_ns - t0) as f64 * 1e-9))
        .fold(0.0, f64::max);
    for (title, pick, top) in panels {
        let y_max = shown
            .iter()
            .flat_map(|(_, s)| s.iter().map(|e| 1000.0 * pick(e)))
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        let ax = Axes {
            left: 720.0,
            top: top + 20.0,
            width: 650.0,
            height: 240.0,
            x_min: 0.0,
            x_max: t_max.max(1e-3),
            y_min: 0.0,
            y_max: (1.05 * y_max).max(1.0),
        };
        text(&mut c, 720, top as i64 - 10, title, 1, BLACK);
        ax.draw_frame(&mut c, "s", "mm");
        let mut entries = Vec::new();
        for (n, s) in &shown {
            let pts: Vec<(f64, f64)> = s
                .iter()
                .map(|e| ((e.t_ns - t0) as f64 * 1e-9, 1000.0 * pick(e)))
                .collect();
            let thick = if n == "smooth" { 1.0 } else { 1.5 };
            ax.polyline(&mut c, pts, thick, row_colour(n));
            let mean = s.iter().map(|e| 1000.0 * pick(e)).sum::<f64>() / s.len().max(1) as f64;
            entries.push((format!("{} (mean {mean:.1})", label(n)), row_colour(n)));
        }
        let e: Vec<(&str, Rgb)> = entries.iter().map(|(l, c)| (l.as_str(), *c)).collect();
        legend(&mut c, 1120, top as i64 + 26, &e);
    }
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}

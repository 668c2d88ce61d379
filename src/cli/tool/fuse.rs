//! `egopose fuse REC.mcap [--traj cam.txt] [--gt-traj gt.txt] [--png PNG]`: runs the
//! visual-inertial filter ([`egopose::fusion`]) over a recording's `/imu` and `/vo` in arrival
//! order, asks for the camera at every ground-truth frame once the stream has passed the
//! frame's time plus `--query-delay-ms`, and reports the trajectory error after a yaw and
//! translation alignment (no scale), the scale error against the VO's best-fit scale per map,
//! and the filter's counters. The extrinsic `T_cam_imu` comes from the session metadata
//! (`t_cam_imu`, see `docs/recording.md`).
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use egopose::device::session::fusion_config;
use egopose::device::settings::Settings;
use egopose::device::tum::write_pose;
use egopose::fusion::{CameraEstimate, FusionHealth};
use egopose::geometry::{Align, umeyama};
use egopose::hal::VoState;
use egopose::hal::recording::Recording;
use egopose::tools::eval::fusion::{replay, scale_error, trajectory_error, vo_map_scales};
use egopose::tools::viz::{Canvas, colour};
use glam::DVec3;

const HELP: &str = "\
usage: egopose fuse REC.mcap [--traj cam.txt] [--gt-traj gt.txt] [--png PNG] [--query-delay-ms MS]

Runs the IMU + VO filter over a recording (from `egopose sim`) and prints the fused camera
trajectory's error after a yaw+translation alignment (RMS m and % of distance travelled; no
scale alignment), the scale error at 5 s, 10 s and the end, and the filter's counters.

  --traj FILE         fused camera trajectory, TUM (t x y z qx qy qz qw, t in s)
  --gt-traj FILE      true camera trajectory, TUM
  --png FILE          top view: ground truth (white), VO at its best scale (yellow), fused (green)
  --set FIELD=VALUE   override a FusionConfig field (tuning), e.g. --set gate_chi2=40; repeatable
  --query-delay-ms MS ask for frame t when the stream reaches t + MS (default 50, the VO latency)
";

/// Runs `egopose fuse`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut parser = lexopt::Parser::from_args(args);
    let (mut rec_path, mut traj, mut gt_traj, mut png) = (None::<PathBuf>, None, None, None);
    let mut delay_ms = 50.0f64;
    let mut tune: Vec<String> = Vec::new();
    while let Some(arg) = parser.next()? {
        match arg {
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Long("traj") => traj = Some(PathBuf::from(parser.value()?)),
            Long("gt-traj") => gt_traj = Some(PathBuf::from(parser.value()?)),
            Long("png") => png = Some(PathBuf::from(parser.value()?)),
            Long("query-delay-ms") => {
                delay_ms = parser
                    .value()?
                    .parse()
                    .context("--query-delay-ms takes a number")?
            }
            Long("set") => tune.push(parser.value()?.string()?),
            Value(v) if rec_path.is_none() => rec_path = Some(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    let Some(rec_path) = rec_path else {
        bail!("expected a recording\n\n{HELP}");
    };
    let rec = Recording::open(&rec_path)?;
    if let Some(d) = rec.damage() {
        log::warn!(
            "{}: damaged, using the intact prefix: {d}",
            rec_path.display()
        );
    }
    let session = rec.session().cloned().unwrap_or_default();
    if !session.contains_key("t_cam_imu") {
        log::warn!(
            "{}: no t_cam_imu in the session metadata; using the simulator's default extrinsic",
            rec_path.display()
        );
    }
    let mut cfg =
        fusion_config(&session).map_err(|e| anyhow::anyhow!("{}: {e}", rec_path.display()))?;
    for kv in &tune {
        cfg.assign(kv).with_context(|| format!("--set {kv}"))?;
    }
    let gt = rec.ground_truth();
    if gt.is_empty() {
        bail!(
            "{}: no /ground_truth to evaluate against",
            rec_path.display()
        );
    }
    let vo: Vec<_> = rec
        .vo_received_ns()
        .iter()
        .copied()
        .zip(rec.vo().iter().copied())
        .collect();
    let frames: Vec<i64> = gt.iter().map(|g| g.t_ns).collect();
    let started = std::time::Instant::now();
    let (est, counters) = replay(
        &cfg,
        rec.imu(),
        &vo,
        &frames,
        (delay_ms * 1e6).round() as i64,
    );
    let run_s = started.elapsed().as_secs_f64();

    let v3 = |p: [f32; 3]| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let gt_p: Vec<DVec3> = gt.iter().map(|g| v3(g.p_world_cam)).collect();
    let est_p: Vec<Option<DVec3>> = est.iter().map(|e| e.map(|e| v3(e.p_world_cam))).collect();
    let te = trajectory_error(&est_p, &gt_p).context("fewer than two frames have an estimate")?;
    let gt_by_t: BTreeMap<i64, DVec3> = gt.iter().map(|g| (g.t_ns, v3(g.p_world_cam))).collect();
    let best_fit = vo_map_scales(rec.vo(), |t| gt_by_t.get(&t).copied());
    // The simulator's true scales when the metadata has them, else the VO's best fit.
    let (truths, truth_name) = match session.get("vo_true_scales") {
        Some(text) => (
            parse_scales(text).with_context(|| {
                format!("{}: metadata vo_true_scales {text:?}", rec_path.display())
            })?,
            "true scale (simulator)",
        ),
        None => (best_fit.clone(), "VO best-fit scale"),
    };
    let t0 = gt[0].t_ns;
    let secs = |t: i64| (t - t0) as f64 * 1e-9;
    let mut map_start: BTreeMap<u32, i64> = BTreeMap::new();
    for v in rec.vo().iter().filter(|v| v.state == VoState::Tracking) {
        map_start.entry(v.map_id).or_insert(v.t_ns);
    }

    let mut text = String::new();
    let dur = secs(gt[gt.len() - 1].t_ns);
    writeln!(
        text,
        "{}: {} frames, {:.2} s, {} IMU samples, {} VO poses, {} maps; filter {:.3} s ({:.1} us per IMU sample)",
        rec_path.display(),
        gt.len(),
        dur,
        rec.imu().len(),
        rec.vo().len(),
        truths.len(),
        run_s,
        1e6 * run_s / rec.imu().len().max(1) as f64
    )?;
    writeln!(
        text,
        "trajectory (yaw+translation aligned, no scale): RMS {:.3} m, max {:.3} m over {:.2} m travelled = {:.2} % ({} frames)",
        te.rms_m, te.max_m, te.path_m, te.rms_percent, te.frames
    )?;
    let at = |t_s: f64| -> Option<(f64, &CameraEstimate)> {
        let k = frames
            .iter()
            .position(|&t| secs(t) >= t_s - 1e-6)
            .unwrap_or(frames.len() - 1);
        let e = est[k].as_ref()?;
        Some((scale_error(e, &truths)?, e))
    };
    let mut line = format!("scale error (estimate / {truth_name} - 1):");
    for (name, t_s) in [("5 s", 5.0), ("10 s", 10.0), ("end", dur)] {
        if t_s > dur + 1e-6 {
            continue;
        }
        match at(t_s) {
            Some((err, e)) => write!(line, " {name} {:+.2} % (scale {:.4})", 100.0 * err, e.scale)?,
            None => write!(line, " {name} n/a")?,
        }
    }
    writeln!(text, "{line}")?;
    // Worst scale error once a map is 10 s old.
    let worst = est
        .iter()
        .zip(&frames)
        .filter_map(|(e, &t)| {
            let e = e.as_ref()?;
            let start = *map_start.get(&e.map_id?)?;
            ((t - start) as f64 * 1e-9 >= 10.0).then_some(scale_error(e, &truths)?)
        })
        .fold(None::<f64>, |m, x| {
            Some(m.map_or(x.abs(), |m| m.max(x.abs())))
        });
    match worst {
        Some(w) => writeln!(
            text,
            "worst |scale error| 10 s or more into a map: {:.2} %",
            100.0 * w
        )?,
        None => writeln!(
            text,
            "worst |scale error| 10 s or more into a map: n/a (no map that old)"
        )?,
    }
    let mut health = [0usize; 6];
    for e in &est {
        let k = match e.map(|e| e.health) {
            None => 0,
            Some(FusionHealth::Initialising) => 1,
            Some(FusionHealth::Tracking) => 2,
            Some(FusionHealth::ImuOnly) => 3,
            Some(FusionHealth::Lost) => 4,
            Some(FusionHealth::Recovering) => 5,
        };
        health[k] += 1;
    }
    writeln!(
        text,
        "health per frame: none {}, initialising {}, tracking {}, recovering {}, imu-only {}, lost {}",
        health[0], health[1], health[2], health[5], health[3], health[4]
    )?;
    if counters.vo_used > 0 {
        writeln!(
            text,
            "mean NIS of the VO poses used: {:.2} (6 for a consistent filter)",
            counters.nis_milli_sum as f64 * 1e-3 / counters.vo_used as f64
        )?;
    }
    writeln!(text, "counters: {counters:?}")?;
    print!("{text}");

    if let Some(p) = &traj {
        let rows = est
            .iter()
            .flatten()
            .map(|e| (e.t_ns, e.p_world_cam, e.q_world_cam));
        write_tum(p, rows)?;
    }
    if let Some(p) = &gt_traj {
        let rows = gt.iter().map(|g| (g.t_ns, g.p_world_cam, g.q_world_cam));
        write_tum(p, rows)?;
    }
    if let Some(p) = &png {
        // VO at its best similarity per map.
        let mut vo_world: Vec<Vec<DVec3>> = Vec::new();
        for (id, _) in &best_fit {
            let (src, dst): (Vec<DVec3>, Vec<DVec3>) = rec
                .vo()
                .iter()
                .filter(|v| v.map_id == *id && v.state == VoState::Tracking)
                .filter_map(|v| gt_by_t.get(&v.t_ns).map(|g| (v3(v.p_map_cam), *g)))
                .unzip();
            if let Ok(s) = umeyama(&src, &dst, Align::Similarity) {
                vo_world.push(src.iter().map(|p| s.apply(*p)).collect());
            }
        }
        let fused: Vec<DVec3> = est_p.iter().flatten().map(|p| te.align.apply(*p)).collect();
        draw_top_view(p, &gt_p, &vo_world, &fused)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// Parses `id:scale id:scale ...`.
pub fn parse_scales(text: &str) -> Result<Vec<(u32, f64)>> {
    text.split_whitespace()
        .map(|w| {
            let (id, s) = w
                .split_once(':')
                .with_context(|| format!("{w:?} is not id:scale"))?;
            Ok((
                id.parse()
                    .with_context(|| format!("{id:?} is not a map id"))?,
                s.parse()
                    .with_context(|| format!("{s:?} is not a number"))?,
            ))
        })
        .collect()
}

/// The camera poses `rows` (t_ns, position, quaternion) as a TUM file.
fn write_tum(path: &Path, rows: impl Iterator<Item = (i64, [f32; 3], [f32; 4])>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    for (t, p, q) in rows {
        write_pose(&mut w, t, p.map(f64::from), q.map(f64::from))?;
    }
    std::io::Write::flush(&mut w).with_context(|| format!("writing {}", path.display()))
}

fn draw_top_view(path: &Path, gt: &[DVec3], vo: &[Vec<DVec3>], fused: &[DVec3]) -> Result<()> {
    let all = gt.iter().chain(vo.iter().flatten()).chain(fused);
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in all {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let side = 800u32;
    let margin = 40.0;
    let span = (hi.x - lo.x).max(hi.y - lo.y).max(0.5);
    let k = (side as f64 - 2.0 * margin) / span;
    let uv = |p: &DVec3| -> [f32; 2] {
        [
            (margin + (p.x - lo.x) * k) as f32,
            (side as f64 - margin - (p.y - lo.y) * k) as f32,
        ]
    };
    let mut c = Canvas::new(side, side, [20, 20, 28]);
    // A 1 m grid.
    let mut g = lo.x.floor();
    while g <= hi.x + 1.0 {
        let u = (margin + (g - lo.x) * k) as f32;
        c.line([u, 0.0], [u, side as f32], 1.0, [45, 45, 60]);
        g += 1.0;
    }
    let mut g = lo.y.floor();
    while g <= hi.y + 1.0 {
        let v = (side as f64 - margin - (g - lo.y) * k) as f32;
        c.line([0.0, v], [side as f32, v], 1.0, [45, 45, 60]);
        g += 1.0;
    }
    let mut poly = |pts: &[DVec3], w: f32, col| {
        for p in pts.windows(2) {
            c.line(uv(&p[0]), uv(&p[1]), w, col);
        }
    };
    poly(gt, 3.0, colour::WHITE);
    for seg in vo {
        poly(seg, 1.5, colour::YELLOW);
    }
    poly(fused, 1.5, colour::GREEN);
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}

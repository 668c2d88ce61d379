//! The paper's table (`egopose::tools::eval::table`, `egopose eval --dir`): rows made from the
//! bundled CMU walk's ground truth with known perturbations give the known answers; the
//! common-frames policy, pooling and the trajectory block behave as documented; bad input is a
//! clear error.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use egopose::device::csv::{PoseRow, write_pose_csv};
use egopose::device::tum::write_tum;
use egopose::hal::{InvalidReason, TrackStatus};
use egopose::metrics::trajectory::StampedPose;
use egopose::tools::eval::report::{EvalOptions, evaluate};
use egopose::tools::eval::table::{self, RunData, RunFiles, TableOptions};
use egopose::tools::mocap::{Clip, ImportOptions, import_path};
use glam::{DQuat, DVec3};
use serde_json::Value;

fn walk() -> Clip {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mocap/cmu_131_01_bvh11.bvh");
    import_path(&p, &ImportOptions::default()).expect("bundled walk")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("egopose-evaltable-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn map(rows: &[PoseRow], f: impl Fn(usize, &[[f32; 3]; 15]) -> [[f32; 3]; 15]) -> Vec<PoseRow> {
    rows.iter()
        .enumerate()
        .map(|(k, r)| PoseRow {
            joints_world: f(k, &r.joints_world),
            ..*r
        })
        .collect()
}

/// Deterministic pseudo-noise in [-1, 1].
fn noise(k: usize, j: usize, a: usize) -> f32 {
    let x = (k as f32 * 12.9898 + j as f32 * 78.233 + a as f32 * 37.719).sin() * 43758.547;
    2.0 * (x - x.floor()) - 1.0
}

const OFFSET: [f32; 3] = [0.1, -0.2, 0.05];

/// raw: the truth shifted by a constant offset; smooth: scaled 1.1 about the neck per frame;
/// full: the truth itself; no-global: the truth plus 2 cm noise.
fn rows(gt: &[PoseRow]) -> Vec<(&'static str, Vec<PoseRow>)> {
    vec![
        (
            "raw",
            map(gt, |_, p| {
                p.map(|q| [q[0] + OFFSET[0], q[1] + OFFSET[1], q[2] + OFFSET[2]])
            }),
        ),
        (
            "smooth",
            map(gt, |_, p| {
                let n = p[0];
                p.map(|q| {
                    [
                        n[0] + 1.1 * (q[0] - n[0]),
                        n[1] + 1.1 * (q[1] - n[1]),
                        n[2] + 1.1 * (q[2] - n[2]),
                    ]
                })
            }),
        ),
        (
            "no-global",
            map(gt, |k, p| {
                let mut o = *p;
                for (j, q) in o.iter_mut().enumerate() {
                    for (a, c) in q.iter_mut().enumerate() {
                        *c += 0.02 * noise(k, j, a);
                    }
                }
                o
            }),
        ),
        ("full", gt.to_vec()),
    ]
}

fn write_run(dir: &Path, gt: &[PoseRow], rows: &[(&str, Vec<PoseRow>)]) {
    write_pose_csv(std::fs::File::create(dir.join("gt.csv")).unwrap(), gt).unwrap();
    for (n, r) in rows {
        write_pose_csv(
            std::fs::File::create(dir.join(format!("{n}.csv"))).unwrap(),
            r,
        )
        .unwrap();
    }
}

fn cam(clip: &Clip) -> Vec<StampedPose> {
    clip.frames
        .iter()
        .map(|f| StampedPose {
            t_s: f.t_s,
            p_world_cam: f.t_world_cam.translation,
            q_world_cam: f.t_world_cam.rotation,
        })
        .collect()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn known_perturbations_give_known_rows() {
    let clip = walk();
    let gt = clip.world_rows();
    let rows = rows(&gt);
    let dir = tmp("known");
    write_run(&dir, &gt, &rows);
    let run = RunData::read(RunFiles::from_dir(&dir).unwrap()).unwrap();
    // Rows come in the table's order, whatever order they were written in.
    let names: Vec<&str> = run.rows.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["raw", "smooth", "no-global", "full"]);
    let t = table::build(&[run], &TableOptions::default()).unwrap();
    let r = &t.runs[0];
    assert_eq!((r.frames_total, r.frames_common), (gt.len(), gt.len()));
    let get = |n: &str| r.rows.iter().find(|x| x.name == n).unwrap();
    let (raw, smooth, noisy, full) = (get("raw"), get("smooth"), get("no-global"), get("full"));
    // A constant offset: only the unaligned MPJPE sees it.
    let off = (OFFSET.iter().map(|x| (*x as f64).powi(2)).sum::<f64>()).sqrt() * 1000.0;
    assert!(close(raw.metrics.mpjpe, off, 1e-3), "{}", raw.metrics.mpjpe);
    for m in [
        raw.metrics.global_mpjpe,
        raw.metrics.pa_mpjpe,
        raw.metrics.ba_mpjpe,
    ] {
        assert!(m < 1e-3, "{m}");
    }
    // A per-frame scale about the neck: PA and BA remove it, one window's similarity cannot.
    assert!(smooth.metrics.pa_mpjpe < 1e-3 && smooth.metrics.ba_mpjpe < 1e-3);
    assert!(
        smooth.metrics.global_mpjpe > 5.0,
        "{}",
        smooth.metrics.global_mpjpe
    );
    // The truth scores zero; the truth's own jitter equals the ground-truth floor.
    assert!(full.metrics.global_mpjpe < 1e-6 && full.metrics.mpjpe < 1e-6);
    assert_eq!(full.metrics.jitter_m_s2, full.metrics.jitter_gt_m_s2);
    assert!(close(full.vs_raw.unwrap().mpjpe_pct.unwrap(), -100.0, 1e-6));
    // White noise of 2 cm per coordinate: PA about the noise's mean length, jitter far above.
    assert!(noisy.metrics.pa_mpjpe > 10.0 && noisy.metrics.pa_mpjpe < 25.0);
    let (jn, jf) = (
        noisy.metrics.jitter_m_s2.unwrap(),
        full.metrics.jitter_m_s2.unwrap(),
    );
    assert!(jn > 3.0 * jf, "jitter {jn} vs truth {jf}");
    // vs raw is 100 (m - m_raw) / m_raw.
    let want = 100.0 * (noisy.metrics.mpjpe - raw.metrics.mpjpe) / raw.metrics.mpjpe;
    assert!(close(noisy.vs_raw.unwrap().mpjpe_pct.unwrap(), want, 1e-9));
    // Each row's numbers are exactly `evaluate`'s on the same files.
    let direct = evaluate(&rows[2].1, &gt, &EvalOptions::default()).unwrap();
    assert_eq!(noisy.metrics.pa_mpjpe, direct.pa_mpjpe);
    assert_eq!(noisy.metrics.global_mpjpe, direct.global_mpjpe);
    // Targets: full vs raw cannot beat a raw row whose aligned errors are 0 (relative change
    // of 0 / 0 is undefined and left out), and full beats smooth on Global MPJPE.
    let g = t
        .targets
        .iter()
        .find(|x| x.what == "full < smooth, Global MPJPE")
        .unwrap();
    assert!(g.pass);
    let text = table::text(&t);
    for needle in [
        "local + VO (raw)",
        "w/o global optim.",
        "full method",
        "141.80",
        "119.50",
        "-15.7%",
        "-19.8%",
        "-16.6%",
        "(ground truth)",
    ] {
        assert!(text.contains(needle), "{needle} missing:\n{text}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn every_row_is_scored_on_the_common_valid_frames() {
    let gt = walk().world_rows();
    let mut rows = rows(&gt);
    // The smooth row declares frames 30..40 invalid, with all-zero filler (no alignment exists).
    for r in rows[1].1.iter_mut().skip(30).take(10) {
        r.status = TrackStatus::Invalid(InvalidReason::SolverRejected);
        r.joints_world = [[0.0; 3]; 15];
    }
    // The truth itself marks frame 0 as not yet valid.
    let mut gt2 = gt.clone();
    gt2[0].status = TrackStatus::Invalid(InvalidReason::WarmingUp);
    let dir = tmp("common");
    write_run(&dir, &gt2, &rows);
    let run = RunData::read(RunFiles::from_dir(&dir).unwrap()).unwrap();
    let t = table::build(&[run], &TableOptions::default()).unwrap();
    let r = &t.runs[0];
    assert_eq!(r.frames_common, gt.len() - 11);
    for x in &r.rows {
        assert_eq!(x.metrics.frames, gt.len() - 11, "{}", x.name);
    }
    // Status counts are the whole file's.
    assert_eq!(r.rows[1].status_counts["invalid:solver_rejected"], 10);
    // The raw row is still scored exactly as its valid frames alone would be.
    let keep: Vec<usize> = (1..gt.len()).filter(|k| !(30..40).contains(k)).collect();
    let pick = |v: &[PoseRow]| keep.iter().map(|&k| v[k]).collect::<Vec<_>>();
    let direct = evaluate(&pick(&rows[0].1), &pick(&gt), &EvalOptions::default()).unwrap();
    assert_eq!(r.rows[0].metrics.mpjpe, direct.mpjpe);
    assert_eq!(r.rows[0].metrics.jitter_samples, direct.jitter_samples);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn pooled_runs_equal_one_evaluation_over_all_frames() {
    let clip = walk();
    let gt = clip.world_rows();
    // Two clips: the first 100 frames and the next 100 (one whole window each).
    let (a, b) = (&gt[..100], &gt[100..200]);
    let (da, db) = (tmp("pool-a"), tmp("pool-b"));
    write_run(&da, a, &rows(a));
    write_run(&db, b, &rows(b));
    let runs = [
        RunData::read(RunFiles::from_dir(&da).unwrap()).unwrap(),
        RunData::read(RunFiles::from_dir(&db).unwrap()).unwrap(),
    ];
    let t = table::build(&runs, &TableOptions::default()).unwrap();
    let p = t.pooled.as_ref().unwrap();
    assert_eq!(p.rows.len(), 4);
    // The same frames as one file, the second clip's frame numbers moved 1000 on (a gap, so
    // jitter runs split at the seam, and windows stay whole since 1000 is a multiple of 100).
    let shift = |v: Vec<PoseRow>| -> Vec<PoseRow> {
        v.into_iter()
            .map(|mut r| {
                r.frame += 1000;
                r
            })
            .collect()
    };
    let gt_all: Vec<PoseRow> = a.iter().copied().chain(shift(b.to_vec())).collect();
    for (k, (name, ra)) in rows(a).into_iter().enumerate() {
        let rb = rows(b).swap_remove(k).1;
        let all: Vec<PoseRow> = ra.into_iter().chain(shift(rb)).collect();
        // The frame gap would skew the frame period derived from t_ns: give the clip's.
        let opt = EvalOptions {
            fps: Some(clip.fps),
            ..EvalOptions::default()
        };
        let want = evaluate(&all, &gt_all, &opt).unwrap();
        let got = &p.rows.iter().find(|x| x.name == name).unwrap().metrics;
        assert_eq!(got.frames, 200);
        for (g, w) in [
            (got.global_mpjpe, want.global_mpjpe),
            (got.pa_mpjpe, want.pa_mpjpe),
            (got.ba_mpjpe, want.ba_mpjpe),
            (got.mpjpe, want.mpjpe),
            (got.jitter_m_s2.unwrap(), want.jitter_pred_m_s2.unwrap()),
        ] {
            assert!(close(g, w, 1e-9 * w.abs().max(1.0)), "{name}: {g} vs {w}");
        }
        match (got.foot_skate_mm, want.foot_skate_pred_mm) {
            (Some(g), Some(w)) => assert!(close(g, w, 1e-9), "{name} skate {g} vs {w}"),
            (g, w) => assert_eq!(g, w),
        }
    }
    std::fs::remove_dir_all(&da).ok();
    std::fs::remove_dir_all(&db).ok();
}

fn eval(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_egopose"))
        .arg("eval")
        .args(args)
        .output()
        .expect("run egopose")
}

#[test]
fn cli_table_with_trajectories_json_and_png() {
    let clip = walk();
    let gt = clip.world_rows();
    let dir = tmp("cli");
    write_run(&dir, &gt, &rows(&gt));
    let truth = cam(&clip);
    // Fused: the true path turned 40 deg about z, moved, and 2 % too large.
    let q = DQuat::from_rotation_z(40f64.to_radians());
    let fused: Vec<StampedPose> = truth
        .iter()
        .map(|p| StampedPose {
            p_world_cam: 1.02 * (q * p.p_world_cam) + DVec3::new(3.0, -1.0, 0.2),
            q_world_cam: q * p.q_world_cam,
            ..*p
        })
        .collect();
    // VO: a map with scale 0.6 and a tilt (not gravity-aligned).
    let m = DQuat::from_rotation_x(0.3) * DQuat::from_rotation_z(-1.0);
    let vo: Vec<StampedPose> = truth
        .iter()
        .map(|p| StampedPose {
            p_world_cam: 0.6 * (m * p.p_world_cam),
            q_world_cam: m * p.q_world_cam,
            ..*p
        })
        .collect();
    for (f, t) in [("gt_cam.txt", &truth), ("cam.txt", &fused), ("vo.txt", &vo)] {
        write_tum(std::fs::File::create(dir.join(f)).unwrap(), t).unwrap();
    }
    let png = dir.join("run.png");
    let out = eval(&[
        "--dir".as_ref(),
        dir.as_os_str(),
        "--json".as_ref(),
        "--png".as_ref(),
        png.as_os_str(),
        "--scale-after".as_ref(),
        "2".as_ref(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let tr = &v["runs"][0]["traj"];
    assert!(close(tr["scale"].as_f64().unwrap(), 1.02, 1e-6), "{tr}");
    assert!(close(tr["scale_after"].as_f64().unwrap(), 1.02, 1e-6));
    assert!(close(tr["yaw_deg"].as_f64().unwrap(), -40.0, 1e-6), "{tr}");
    // Without scale alignment the 2 % shows: RMS = 2 % of the centred path's RMS radius.
    let mu = truth.iter().map(|p| p.p_world_cam).sum::<DVec3>() / truth.len() as f64;
    let r = (truth
        .iter()
        .map(|p| (p.p_world_cam - mu).length_squared())
        .sum::<f64>()
        / truth.len() as f64)
        .sqrt();
    let rms = tr["ate_rms_m"].as_f64().unwrap();
    assert!(close(rms, 0.02 * r, 1e-6), "{rms} vs {}", 0.02 * r);
    assert!(tr["ate_pct_of_path"].as_f64().unwrap() > 0.0);
    let vo = &v["runs"][0]["vo"];
    assert!(close(vo["scale"].as_f64().unwrap(), 0.6, 1e-9), "{vo}");
    assert!(vo["ate_rms_m"].as_f64().unwrap() < 1e-6);
    assert_eq!(v["paper"][0]["global_mpjpe"], 141.8);
    // The PNG is the documented size.
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let info = dec.read_info().unwrap();
    assert_eq!(
        (info.info().width, info.info().height),
        (
            egopose::tools::eval::figure::WIDTH,
            egopose::tools::eval::figure::HEIGHT
        )
    );
    // Text mode shows the trajectory block; the trajectory alone works too.
    let out = eval(&["--dir".as_ref(), dir.as_os_str()]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("fused scale: 1.0200 (+2.00 %)"), "{text}");
    assert!(
        text.contains("raw VO, similarity aligned: scale 0.6000"),
        "{text}"
    );
    let out = eval(&[
        "--traj".as_ref(),
        dir.join("cam.txt").as_os_str(),
        "--gt-traj".as_ref(),
        dir.join("gt_cam.txt").as_os_str(),
    ]);
    assert!(out.status.success());
    assert!(
        String::from_utf8(out.stdout)
            .unwrap()
            .contains("fused scale: 1.0200")
    );
    // The explicit form gives the same table as the directory.
    let f = |n: &str| dir.join(n).into_os_string();
    let args: Vec<std::ffi::OsString> = vec![
        "--gt".into(),
        f("gt.csv"),
        "--row".into(),
        format!("raw={}", dir.join("raw.csv").display()).into(),
        "--row".into(),
        format!("full={}", dir.join("full.csv").display()).into(),
        "--json".into(),
    ];
    let args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let out = eval(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        e["runs"][0]["rows"][0]["metrics"],
        v["runs"][0]["rows"][0]["metrics"]
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn cli_errors_name_what_is_wrong() {
    let dir = tmp("errors");
    let err = |args: &[&std::ffi::OsStr]| {
        let o = eval(args);
        assert!(!o.status.success());
        String::from_utf8(o.stderr).unwrap()
    };
    let e = err(&["--dir".as_ref(), dir.as_os_str()]);
    assert!(e.contains("no gt.csv"), "{e}");
    let gt = walk().world_rows();
    write_pose_csv(std::fs::File::create(dir.join("gt.csv")).unwrap(), &gt).unwrap();
    let e = err(&["--dir".as_ref(), dir.as_os_str()]);
    assert!(e.contains("no row file") && e.contains("raw.csv"), "{e}");
    // A row that lacks frames is named with the frames it lacks.
    write_pose_csv(
        std::fs::File::create(dir.join("full.csv")).unwrap(),
        &gt[..gt.len() - 3],
    )
    .unwrap();
    let e = err(&["--dir".as_ref(), dir.as_os_str()]);
    assert!(
        e.contains("row full") && e.contains("missing from the prediction: 3 frame(s)"),
        "{e}"
    );
    write_pose_csv(std::fs::File::create(dir.join("full.csv")).unwrap(), &gt).unwrap();
    // A fused trajectory without the truth's.
    std::fs::write(dir.join("cam.txt"), "0 0 0 0 0 0 0 1\n").unwrap();
    let e = err(&["--dir".as_ref(), dir.as_os_str()]);
    assert!(e.contains("gt_cam.txt"), "{e}");
    // A bad TUM line names file and line.
    std::fs::write(dir.join("gt_cam.txt"), "0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n").unwrap();
    let e = err(&["--dir".as_ref(), dir.as_os_str()]);
    assert!(e.contains("gt_cam.txt:2: 7 fields"), "{e}");
    let e = err(&["--row".as_ref(), "raw".as_ref()]);
    assert!(e.contains("NAME=FILE"), "{e}");
    let e = err(&["--row".as_ref(), "raw=x.csv".as_ref()]);
    assert!(e.contains("--gt"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

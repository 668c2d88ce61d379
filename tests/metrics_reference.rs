//! The metrics against an independent numpy implementation on fixed inputs.
//!
//! `tests/data/metrics/reference.py` (re-run: `python3 tests/data/metrics/reference.py`) builds a
//! seeded 130-frame sequence (a similarity-transformed frame, a mirrored frame, warming-up zeros,
//! a sequence gap, coasting), writes it as pose CSVs and computes every metric in float64 from
//! the f32 values, with its own SVD-based Umeyama (reflection handled by Umeyama's S). Here the
//! Rust code reads the same CSVs and must agree.
//!
//! Tolerance: `|rust - numpy| <= 1e-9 * |numpy| + 1e-12` (1e-12 m = 1 pm absolute floor, for the
//! near-zero PA error of the similarity-image frame). Both sides do the same f64 arithmetic on the
//! same f32 inputs; what differs is the SVD (nalgebra vs LAPACK) and summation order, a few ulp.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

use egopose::device::csv::{PoseRow, read_pose_csv, write_pose_csv};
use egopose::metrics::{
    self, FootContact, Pose, ba_mpjpe, foot_skate, global_mpjpe, jitter, mpjpe, pa_frame, pa_mpjpe,
};
use egopose::skeleton::MEAN3D_BONE_LENGTHS;
use egopose::tools::eval::report::{EvalOptions, evaluate};
use serde_json::Value;
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/metrics")
}

fn expected() -> Value {
    let text = std::fs::read_to_string(dir().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn rows(name: &str) -> Vec<PoseRow> {
    read_pose_csv(&dir().join(name)).unwrap()
}

#[track_caller]
fn close(what: &str, rust: f64, numpy: &Value) {
    let want = numpy
        .as_f64()
        .unwrap_or_else(|| panic!("{what}: {numpy} is not a number"));
    let tol = 1e-9 * want.abs() + 1e-12;
    assert!(
        (rust - want).abs() <= tol,
        "{what}: rust {rust:.17e} vs numpy {want:.17e} (diff {:.3e}, tol {tol:.3e})",
        (rust - want).abs()
    );
}

fn poses(rows: &[PoseRow]) -> Vec<Pose> {
    rows.iter().map(|r| r.joints_world).collect()
}

#[test]
fn the_standard_bone_lengths_are_the_same_bits() {
    let exp = expected();
    let lengths = exp["std_bone_lengths"].as_array().unwrap();
    assert_eq!(lengths.len(), MEAN3D_BONE_LENGTHS.len());
    for (s, &l) in lengths.iter().zip(&MEAN3D_BONE_LENGTHS) {
        let x: f32 = s.as_str().unwrap().parse().unwrap();
        assert_eq!(x.to_bits(), l.to_bits());
    }
}

#[test]
fn csv_files_read_back_and_rewrite_byte_identical() {
    // numpy's shortest f32 repr and Rust's Display are the same digits, so our writer
    // reproduces the reference's files exactly.
    for name in ["pred.csv", "gt.csv"] {
        let text = std::fs::read_to_string(dir().join(name)).unwrap();
        let r = rows(name);
        assert_eq!(r.len(), 130);
        let mut out = Vec::new();
        write_pose_csv(&mut out, &r).unwrap();
        assert!(
            String::from_utf8(out).unwrap() == text,
            "{name} differs after a rewrite"
        );
    }
}

#[test]
fn core_metrics_match_numpy() {
    let exp = expected();
    let core = &exp["core"];
    let first = core["first_frame"].as_u64().unwrap() as usize;
    let (pred, gt) = (poses(&rows("pred.csv")), poses(&rows("gt.csv")));
    let (p, g) = (&pred[first..], &gt[first..]);
    let dt = core["dt_s"].as_f64().unwrap();

    close("mpjpe", mpjpe(p, g).unwrap(), &core["mpjpe"]);
    close("pa_mpjpe", pa_mpjpe(p, g).unwrap(), &core["pa_mpjpe"]);
    close("ba_mpjpe", ba_mpjpe(p, g).unwrap(), &core["ba_mpjpe"]);
    close(
        "global w100",
        global_mpjpe(p, g, 100).unwrap(),
        &core["global_mpjpe_w100"],
    );
    close(
        "global w50",
        global_mpjpe(p, g, 50).unwrap(),
        &core["global_mpjpe_w50"],
    );
    let per_frame = core["pa_per_frame"].as_array().unwrap();
    assert_eq!(per_frame.len(), p.len());
    for (i, want) in per_frame.iter().enumerate() {
        let (_, e) = pa_frame(&p[i], &g[i], i).unwrap();
        close(&format!("PA frame {}", i + first), e, want);
    }
    // The special frames: 17 is an exact similarity image (only f32 rounding is left), 33 the
    // mirror image, which a rotation cannot undo.
    let pa17 = pa_frame(&pred[17], &gt[17], 17).unwrap().1;
    let pa33 = pa_frame(&pred[33], &gt[33], 33).unwrap().1;
    assert!(pa17 < 1e-6, "{pa17}");
    assert!(pa33 > 0.05, "{pa33}");

    let jp = jitter(p, dt).unwrap();
    assert_eq!(jp.count, core["jitter_samples"].as_u64().unwrap());
    close("jitter pred", jp.mean().unwrap(), &core["jitter_pred"]);
    close(
        "jitter gt",
        jitter(g, dt).unwrap().mean().unwrap(),
        &core["jitter_gt"],
    );
    let c = &exp["contact"];
    let contact = FootContact {
        ankle_height_m: c["ankle_height_m"].as_f64().unwrap(),
        toe_height_m: c["toe_height_m"].as_f64().unwrap(),
        max_speed_m_s: c["max_speed_m_s"].as_f64().unwrap(),
    };
    assert_eq!(contact, FootContact::default());
    let s = foot_skate(p, g, dt, &contact).unwrap();
    assert_eq!(s.pred.count, core["foot_contact_samples"].as_u64().unwrap());
    assert!(s.pred.count > 100, "the sequence must exercise contacts");
    close(
        "foot skate pred",
        s.pred.mean().unwrap(),
        &core["foot_skate_pred"],
    );
    close(
        "foot skate gt",
        s.gt.mean().unwrap(),
        &core["foot_skate_gt"],
    );
}

#[test]
fn eval_report_matches_numpy() {
    let exp = expected();
    let (pred, gt) = (rows("pred.csv"), rows("gt.csv"));
    for w in [100usize, 50] {
        let e = &exp["eval"][format!("w{w}")];
        let opt = EvalOptions {
            window: w,
            ..EvalOptions::default()
        };
        let r = evaluate(&pred, &gt, &opt).unwrap();
        close("global_mpjpe", r.global_mpjpe, &e["global_mpjpe"]);
        close("pa_mpjpe", r.pa_mpjpe, &e["pa_mpjpe"]);
        close("ba_mpjpe", r.ba_mpjpe, &e["ba_mpjpe"]);
        close("mpjpe", r.mpjpe, &e["mpjpe"]);
        close(
            "jitter pred",
            r.jitter_pred_m_s2.unwrap(),
            &e["jitter_pred_m_s2"],
        );
        close("jitter gt", r.jitter_gt_m_s2.unwrap(), &e["jitter_gt_m_s2"]);
        close(
            "skate pred",
            r.foot_skate_pred_mm.unwrap(),
            &e["foot_skate_pred_mm"],
        );
        close(
            "skate gt",
            r.foot_skate_gt_mm.unwrap(),
            &e["foot_skate_gt_mm"],
        );
        for (k, got) in [
            ("foot_contact_samples", r.foot_contact_samples as usize),
            ("frames_total", r.frames_total),
            ("frames_evaluated", r.frames_evaluated),
            ("windows", r.windows),
            ("last_window_frames", r.last_window_frames),
        ] {
            assert_eq!(got as u64, e[k].as_u64().unwrap(), "{k} (window {w})");
        }
        let counts: serde_json::Map<String, Value> = r
            .status_counts
            .iter()
            .map(|(k, v)| (k.clone(), Value::from(*v)))
            .collect();
        assert_eq!(Value::Object(counts), e["status_counts"]);
        assert!(r.gt_status_counts.is_empty());
        assert_eq!(r.dt_s, 0.04);
    }
    // Evaluating the invalid rows too fails on the all-zero warming-up pose, naming frame 0.
    let opt = EvalOptions {
        include_invalid: true,
        ..EvalOptions::default()
    };
    let err = format!("{:#}", evaluate(&pred, &gt, &opt).unwrap_err());
    assert!(
        err.contains("prediction frame 0: all joints coincide"),
        "{err}"
    );
    // The core functions on the same rows say the same, by slice index.
    let p = poses(&pred);
    assert_eq!(
        metrics::pa_mpjpe(&p, &poses(&gt)),
        Err(metrics::MetricError::DegeneratePrediction { frame: 0 })
    );
}

#[test]
fn invalid_ground_truth_rows_are_left_out_too() {
    use egopose::hal::{InvalidReason, TrackStatus};
    let (pred, mut gt) = (rows("pred.csv"), rows("gt.csv"));
    let base = evaluate(&pred, &gt, &EvalOptions::default()).unwrap();
    gt[60].status = TrackStatus::Invalid(InvalidReason::NoCameraPose);
    let r = evaluate(&pred, &gt, &EvalOptions::default()).unwrap();
    assert_eq!(r.frames_evaluated, base.frames_evaluated - 1);
    assert_eq!(r.gt_status_counts.get("invalid:no_camera_pose"), Some(&1));
    assert_ne!(r.pa_mpjpe, base.pa_mpjpe);
    // The run of consecutive frames splits at 60: the accelerations centred on frames 59, 60
    // and 61 drop out, so the jitter mean changes.
    assert_ne!(r.jitter_pred_m_s2, base.jitter_pred_m_s2);
    // PA-MPJPE recomputed by hand on the same subset of frames agrees exactly.
    let keep: Vec<usize> = (0..130)
        .filter(|&k| !matches!(pred[k].status, TrackStatus::Invalid(_)) && k != 60)
        .collect();
    let p: Vec<Pose> = keep.iter().map(|&k| pred[k].joints_world).collect();
    let g: Vec<Pose> = keep.iter().map(|&k| gt[k].joints_world).collect();
    assert_eq!(r.pa_mpjpe, 1000.0 * pa_mpjpe(&p, &g).unwrap());
}

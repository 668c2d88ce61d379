//! `egopose eval` as other tools use it: run the binary on the reference CSVs, parse `--json`,
//! compare with numpy's numbers (`tests/data/metrics/expected.json`); and its errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use egopose::device::csv::{PoseRow, read_pose_csv, write_pose_csv};
use serde_json::Value;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/metrics")
        .join(name)
}

fn eval(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_egopose"))
        .arg("eval")
        .args(args)
        .output()
        .expect("run egopose")
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(data("expected.json")).unwrap()).unwrap()
}

#[test]
fn json_output_matches_the_reference() {
    let (pred, gt) = (data("pred.csv"), data("gt.csv"));
    let exp = expected();
    for (w, extra) in [("w100", vec![]), ("w50", vec!["--window", "50"])] {
        let mut args = vec![pred.to_str().unwrap(), gt.to_str().unwrap(), "--json"];
        args.extend(extra);
        let out = eval(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got: Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON object");
        let want = &exp["eval"][w];
        for key in [
            "global_mpjpe",
            "pa_mpjpe",
            "ba_mpjpe",
            "mpjpe",
            "jitter_pred_m_s2",
            "foot_skate_pred_mm",
        ] {
            let (g, e) = (got[key].as_f64().unwrap(), want[key].as_f64().unwrap());
            assert!((g - e).abs() <= 1e-9 * e.abs(), "{w} {key}: {g} vs {e}");
        }
        for key in [
            "frames_evaluated",
            "windows",
            "last_window_frames",
            "status_counts",
        ] {
            assert_eq!(got[key], want[key], "{w} {key}");
        }
    }
}

#[test]
fn table_output_names_every_metric() {
    let out = eval(&[
        data("pred.csv").to_str().unwrap(),
        data("gt.csv").to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let exp = expected();
    let pa = exp["eval"]["w100"]["pa_mpjpe"].as_f64().unwrap();
    for needle in [
        "Global MPJPE (mm, 100-frame)",
        "PA-MPJPE (mm)",
        "BA-MPJPE (mm)",
        "MPJPE, no alignment (mm)",
        "jitter pred / GT",
        "foot skate pred / GT",
        "124 evaluated of 130",
        "invalid:warming_up 2",
        &format!("{pa:.2}"),
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
}

fn write(rows: &[PoseRow], name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    write_pose_csv(std::fs::File::create(&p).unwrap(), rows).unwrap();
    p
}

#[test]
fn mismatched_frames_and_bad_files_are_clear_errors() {
    let gt = read_pose_csv(&data("gt.csv")).unwrap();
    let pred = read_pose_csv(&data("pred.csv")).unwrap();
    let short: Vec<PoseRow> = gt
        .iter()
        .filter(|r| r.frame != 5 && r.frame != 9)
        .copied()
        .collect();
    let gt_short = write(&short, "metrics_eval_gt_short.csv");
    let out = eval(&[
        data("pred.csv").to_str().unwrap(),
        gt_short.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("missing from the ground truth: 2 frame(s): 5, 9"),
        "{err}"
    );
    // The other way round.
    let pred_short: Vec<PoseRow> = pred.iter().filter(|r| r.frame < 120).copied().collect();
    let p = write(&pred_short, "metrics_eval_pred_short.csv");
    let out = eval(&[p.to_str().unwrap(), data("gt.csv").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "missing from the prediction: 10 frame(s): 120, 121, 122, 123, 124, 125, 126, 127, ..."
        ),
        "{err}"
    );
    // A broken CSV names file, line and column.
    let bad = Path::new(env!("CARGO_TARGET_TMPDIR")).join("metrics_eval_bad.csv");
    let text = std::fs::read_to_string(data("gt.csv")).unwrap();
    let text = text.replacen("\n3,1120000000,tracked,", "\n3,1120000000,trakced,", 1);
    std::fs::write(&bad, text).unwrap();
    let out = eval(&[data("pred.csv").to_str().unwrap(), bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("metrics_eval_bad.csv:5: column 3 (status): status \"trakced\""),
        "{err}"
    );
    // Invalid rows included: the zero pose of frame 0 has no alignment.
    let out = eval(&[
        data("pred.csv").to_str().unwrap(),
        data("gt.csv").to_str().unwrap(),
        "--include-invalid",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("prediction frame 0: all joints coincide"),
        "{err}"
    );
    // Options.
    let out = eval(&[data("pred.csv").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected two files"));
    let out = eval(&[
        data("pred.csv").to_str().unwrap(),
        data("gt.csv").to_str().unwrap(),
        "--window",
        "0",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("window must be at least 1"));
}

#[test]
fn fps_overrides_the_time_column() {
    let (pred, gt) = (data("pred.csv"), data("gt.csv"));
    let run = |extra: &[&str]| -> Value {
        let mut args = vec![pred.to_str().unwrap(), gt.to_str().unwrap(), "--json"];
        args.extend(extra);
        serde_json::from_slice(&eval(&args).stdout).unwrap()
    };
    let base = run(&[]);
    let fast = run(&["--fps", "50"]);
    assert_eq!(base["dt_s"].as_f64(), Some(0.04));
    assert_eq!(fast["dt_s"].as_f64(), Some(0.02));
    // Acceleration scales with 1/dt^2: half the period, four times the jitter.
    let (a, b) = (
        base["jitter_pred_m_s2"].as_f64().unwrap(),
        fast["jitter_pred_m_s2"].as_f64().unwrap(),
    );
    assert!((b / a - 4.0).abs() < 1e-12);
    assert_eq!(base["pa_mpjpe"], fast["pa_mpjpe"]);
}

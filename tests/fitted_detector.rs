//! The fitted detector (`scripts/fitted_detector.py`, parameters `models/detector/
//! cnn_errors.json`): detections that err like the shipped CNN, drawn from a recording's truth
//! and replayed with `egopose replay --detections`. Run here as a researcher would, on the
//! bundled walk: the truth written as detections, the detector drawn from it (seeded, so
//! byte-identical on a rerun), and the file replayed through the pipeline with one record per
//! frame. The error model's largest effects must show in what it draws: larger errors on
//! unusual poses (the CNN is lost more often there, and then draws the mean pose) and on
//! joints the body hides.
#![cfg(feature = "tools")] // the tools build (simulator, evaluation)

use std::path::{Path, PathBuf};
use std::process::Command;

const J: usize = 15;

/// Runs `cmd` (named `what` in a failure) and gives its stdout.
fn run(cmd: &mut Command, what: &str) -> String {
    let o = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        o.status.success(),
        "{what} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn egopose(args: &[&str]) -> String {
    run(
        Command::new(env!("CARGO_BIN_EXE_egopose")).args(args),
        &format!("egopose {args:?}"),
    )
}

fn fitted(truth: &Path, seed: u64, out: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/fitted_detector.py");
    run(
        Command::new("python3")
            .arg(&script)
            .arg(truth)
            .args(["--seed", &seed.to_string(), "--out"])
            .arg(out),
        "python3 scripts/fitted_detector.py (needs numpy)",
    );
}

/// Rows of a detections file: per frame, per joint `[u, v, depth, conf]` (the optional
/// visibility columns after them, which `--write-detections` writes, are left out).
fn rows(path: &Path) -> Vec<[[f64; 4]; J]> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            assert!(
                v.len() == 2 + 4 * J || v.len() == 2 + 5 * J,
                "{} columns",
                v.len()
            );
            core::array::from_fn(|j| core::array::from_fn(|k| v[2 + 4 * j + k]))
        })
        .collect()
}

fn dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fitted_detector");
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_fitted_detector_draws_seeded_cnn_like_errors_that_the_pipeline_replays() {
    let d = dir();
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    egopose(&["sim", "--seed", "1", "--out", &p("walk.mcap")]);
    // The truth as detections: the noisy detector with no noise.
    egopose(&[
        "replay",
        &p("walk.mcap"),
        "--variant",
        "raw",
        "--detector",
        "noisy",
        "--noise-scale",
        "0",
        "--no-progress",
        "--out",
        &p("truth_poses.csv"),
        "--write-detections",
        &p("truth.csv"),
    ]);
    fitted(&d.join("truth.csv"), 1, &d.join("a.csv"));
    fitted(&d.join("truth.csv"), 1, &d.join("b.csv"));
    fitted(&d.join("truth.csv"), 2, &d.join("c.csv"));
    let a = std::fs::read(d.join("a.csv")).unwrap();
    assert_eq!(
        a,
        std::fs::read(d.join("b.csv")).unwrap(),
        "one seed, one file"
    );
    assert_ne!(
        a,
        std::fs::read(d.join("c.csv")).unwrap(),
        "another seed draws anew"
    );

    let truth = rows(&d.join("truth.csv"));
    let det = rows(&d.join("a.csv"));
    assert_eq!(truth.len(), det.len(), "one row per frame of the truth");
    // The CNN errs most on unusual poses (it is lost more often, and then draws the mean
    // pose): the model's 2D errors where a joint is far from the tune clips' mean pose (the
    // quarter of samples furthest, in the truth's spread per joint) against the nearest
    // quarter.
    let params: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("models/detector/cnn_errors.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let mu = &params["shrink"]["mean"];
    let spread = &params["bad"]["onset_by_departure"]["spread_px"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let mut by_departure: Vec<(f64, f64)> = vec![];
    for (t, e) in truth.iter().zip(&det) {
        for j in 0..J {
            if t[j][3] <= 0.0 {
                continue;
            }
            let du = (t[j][0] - f(&mu[j][0])) / f(&spread[j][0]);
            let dv = (t[j][1] - f(&mu[j][1])) / f(&spread[j][1]);
            let r = ((e[j][0] - t[j][0]).powi(2) + (e[j][1] - t[j][1]).powi(2)).sqrt();
            by_departure.push((du.hypot(dv), r));
        }
    }
    by_departure.sort_by(|a, b| a.0.total_cmp(&b.0));
    let q = by_departure.len() / 4;
    let mean = |s: &[(f64, f64)]| s.iter().map(|x| x.1).sum::<f64>() / s.len() as f64;
    let (near, far) = (mean(&by_departure[..q]), mean(&by_departure[3 * q..]));
    // Here 1.31 times; 0.92 with the pull and the departure-driven spells taken out of the
    // parameters; the CNN itself 3.9 times on this walk, one of its training clips.
    assert!(
        far > 1.15 * near,
        "mean 2D error far from the mean pose {far} px, near it {near} px"
    );
    // Hidden joints (a truth peak under 0.7) err more than visible ones, pooled over joints.
    let (mut hid, mut vis) = (vec![], vec![]);
    for (t, e) in truth.iter().zip(&det) {
        for j in 0..J {
            if t[j][3] <= 0.0 {
                assert_eq!(e[j][3], 0.0, "a joint outside the image circle is missing");
                continue;
            }
            assert!((0.01..=1.0).contains(&e[j][3]), "conf {}", e[j][3]);
            let r = ((e[j][0] - t[j][0]).powi(2) + (e[j][1] - t[j][1]).powi(2)).sqrt();
            if t[j][3] < 0.7 { &mut hid } else { &mut vis }.push(r);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    assert!(hid.len() > 50 && vis.len() > 50);
    let (mh, mv) = (median(&mut hid), median(&mut vis));
    assert!(
        mh > 1.3 * mv,
        "median 2D error hidden {mh} px, visible {mv} px"
    );

    // The pipeline replays the file: one record per frame, most of them tracked.
    let summary = egopose(&[
        "replay",
        &p("walk.mcap"),
        "--variant",
        "full",
        "--detections",
        &p("a.csv"),
        "--no-progress",
        "--out",
        &p("fitted_full.csv"),
    ]);
    let records = std::fs::read_to_string(d.join("fitted_full.csv")).unwrap();
    let statuses: Vec<&str> = records
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap())
        .collect();
    assert_eq!(statuses.len(), truth.len(), "{summary}");
    let tracked = statuses.iter().filter(|s| **s == "tracked").count();
    assert!(
        tracked * 10 > statuses.len() * 7,
        "{tracked} of {} tracked",
        statuses.len()
    );
}

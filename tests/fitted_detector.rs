//! The fitted detector (`scripts/fitted_detector.py`, parameters `models/detector/
//! cnn_errors.json`): detections that err like the shipped CNN, drawn from a recording's truth
//! and replayed with `egopose replay --detections`. Run here as a researcher would, on the
//! bundled walk: the truth written as detections, the detector drawn from it (seeded, so
//! byte-identical on a rerun), and the file replayed through the pipeline with one record per
//! frame. The error model's two largest effects must show in what it draws: the pull towards
//! the mean pose (the CNN's largest error) and the hidden joints' larger errors.
#![cfg(feature = "tools")] // the tools build (simulator, evaluation)

use std::path::{Path, PathBuf};
use std::process::Command;

const J: usize = 15;

fn egopose(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(args)
        .output()
        .expect("running egopose");
    assert!(
        o.status.success(),
        "egopose {args:?} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn fitted(truth: &Path, seed: u64, out: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/fitted_detector.py");
    let o = Command::new("python3")
        .arg(&script)
        .arg(truth)
        .args(["--seed", &seed.to_string(), "--out"])
        .arg(out)
        .output()
        .expect("python3 runs scripts/fitted_detector.py (needs numpy)");
    assert!(
        o.status.success(),
        "fitted_detector.py failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Rows of a detections file: per frame, per joint `[u, v, depth, conf]`.
fn rows(path: &Path) -> Vec<[[f64; 4]; J]> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 2 + 4 * J);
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
    // The pull towards the mean pose: the wrists' u error falls with the truth's departure
    // from its mean (the fitted slope is -0.3 to -0.5; drawn noise blurs it on one clip).
    for j in [3usize, 6] {
        let inside: Vec<usize> = (0..truth.len()).filter(|&i| truth[i][j][3] > 0.0).collect();
        let n = inside.len() as f64;
        let mean = inside.iter().map(|&i| truth[i][j][0]).sum::<f64>() / n;
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for &i in &inside {
            let x = truth[i][j][0] - mean;
            sxy += x * (det[i][j][0] - truth[i][j][0]);
            sxx += x * x;
        }
        let slope = sxy / sxx;
        assert!(
            slope < -0.1,
            "joint {j}: slope {slope} of the error on the pose"
        );
    }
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

//! The body-tilt labels of a rendered dataset (`models/train/tilt_labels.py`, issue 18 item 1)
//! and `egopose local eval`'s table by tilt band: a small dataset of a bundled walk is rendered,
//! labelled from the same mocap by the script (through `egopose mocap import`), and scored.
//! Needs python3 with numpy, as `tests/fitted_detector.rs` does (`.ci/run` installs it).
#![cfg(feature = "tools")] // the tools build (simulator, mocap import, local eval)
use std::path::{Path, PathBuf};
use std::process::Command;

use egopose::tools::npy::{self, Dtype};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_egopose"))
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("egopose_tilt_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn label(data: &Path) -> std::process::Output {
    Command::new("python3")
        .arg(root().join("models/train/tilt_labels.py"))
        .arg("--data")
        .arg(data)
        .arg("--clips-root")
        .arg(root().join("tests/data/mocap"))
        .arg("--egopose")
        .arg(env!("CARGO_BIN_EXE_egopose"))
        .output()
        .expect("python3 runs models/train/tilt_labels.py (needs numpy)")
}

fn eval(data: &Path) -> std::process::Output {
    bin()
        .args([
            "local",
            "eval",
            "--split",
            "val",
            "--precision",
            "f32",
            "--data",
        ])
        .arg(data)
        .output()
        .unwrap()
}

#[test]
fn a_walk_is_labelled_upright_and_local_eval_scores_it_by_tilt() {
    let data = tmp("walk");
    let o = bin()
        .args(["render", "dataset"])
        .arg(root().join("tests/data/mocap/humanoid3d_walk.txt"))
        .args([
            "--frames-per-clip",
            "4",
            "--seed",
            "3",
            "--val",
            "1",
            "--test",
            "0",
        ])
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let shard = data.join("humanoid3d_walk_v0");

    let o = label(&data);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("1 shards labelled, 0 kept"), "{out}");
    let tilt = npy::read(&shard.join("tilt_deg.npy"), Dtype::F32, &[])
        .unwrap()
        .f32s();
    assert_eq!(tilt.len(), 4);
    // A walk is upright: the hip-to-neck vector within a few degrees of world up.
    assert!(tilt.iter().all(|t| (0.0..20.0).contains(t)), "{tilt:?}");
    // A second run keeps the labels.
    let o = label(&data);
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 shards labelled, 1 kept"));

    // The evaluation adds the tilt table: all four frames in the upright band.
    let o = eval(&data);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = String::from_utf8_lossy(&o.stdout);
    let table = report
        .split("body tilt from upright")
        .nth(1)
        .unwrap_or_else(|| panic!("no tilt table:\n{report}"));
    let row = table.lines().nth(1).unwrap();
    assert!(row.starts_with("000-020 deg"), "{row}");
    assert_eq!(row.split_whitespace().nth(2), Some("4"), "{row}");

    // Labels that do not match the shard are an error that names the file and the fix.
    std::fs::copy(
        shard.join("depth_m.npy"),
        shard.join("tilt_deg.npy"), // 4 x 15 values, not 4
    )
    .unwrap();
    let o = eval(&data);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("tilt_deg.npy") && err.contains("tilt_labels.py"),
        "{err}"
    );
}

#[test]
fn a_clip_the_script_cannot_find_is_named() {
    let data = tmp("missing");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::write(
        data.join("dataset.json"),
        r#"{"shards": [{"dir": "x_v0", "clip": "no_such_clip.bvh", "variant": 0, "split": "val", "frames": 2}]}"#,
    )
    .unwrap();
    let o = label(&data);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no_such_clip.bvh"), "{err}");
}

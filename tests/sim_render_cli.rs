//! `egopose render` end to end: the contact sheet is a PNG of the right size, the dataset
//! command writes and then keeps its shards, and bad usage names what is wrong.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_egopose"))
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mocap")
        .join(name)
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("egopose_rcli_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn sheet_writes_a_grid_png() {
    let out = tmp("sheet");
    let png = out.join("sheet.png");
    let o = bin()
        .args(["render", "sheet"])
        .arg(data("humanoid3d_walk.txt"))
        .args(["--grid", "2", "--side", "64", "--scale", "1", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("4 frames of 32") && text.contains("visible"),
        "{text}"
    );
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let r = dec.read_info().unwrap();
    // 2 cells of 64 px plus 4 px gaps.
    assert_eq!((r.info().width, r.info().height), (2 * 68 + 4, 2 * 68 + 4));
    std::fs::remove_dir_all(&out).unwrap();
}

/// `--sensor module`: the sheet says which module and each frame's exposure.
#[test]
fn sheet_through_a_camera_module_reports_its_exposures() {
    let out = tmp("sheet_module");
    let png = out.join("sheet.png");
    let o = bin()
        .args(["render", "sheet"])
        .arg(data("humanoid3d_walk.txt"))
        .args([
            "--grid", "2", "--side", "64", "--scale", "1", "--sensor", "module", "--out",
        ])
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("camera module: Module {"), "{text}");
    assert_eq!(text.matches(" ms, gain ").count(), 4, "{text}");
    assert!(png.exists());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn dataset_writes_then_keeps_its_shards() {
    let out = tmp("ds");
    let run = || {
        bin()
            .args(["render", "dataset"])
            .arg(data("humanoid3d_run.txt"))
            .args([
                "--side",
                "32",
                "--frames-per-clip",
                "3",
                "--seed",
                "4",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("1 written, 0 already complete"));
    for f in [
        "images.npy",
        "joints_px.npy",
        "visibility.npy",
        "depth_m.npy",
        "joints_cam.npy",
        "frame_index.npy",
        "meta.json",
    ] {
        assert!(out.join("humanoid3d_run_v0").join(f).is_file(), "{f}");
    }
    let o = run();
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 written, 1 already complete"));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bench_reports_throughput() {
    let o = bin()
        .args(["render", "bench"])
        .arg(data("humanoid3d_walk.txt"))
        .args(["--frames", "6", "--threads", "2", "--side", "32"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.starts_with("6 frames of 32x32 on 2 thread(s)") && text.contains("frames/s"),
        "{text}"
    );
}

#[test]
fn bad_usage_names_the_problem() {
    let err = |args: &[&str]| {
        let o = bin().arg("render").args(args).output().unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    assert!(err(&[]).contains("sheet, compare or dataset"));
    assert!(err(&["paint"]).contains("unknown subcommand"));
    assert!(err(&["sheet", "x.bvh"]).contains("--out"));
    assert!(err(&["dataset", "--out", "/tmp/x"]).contains("at least one CLIP"));
    let walk = data("humanoid3d_walk.txt");
    let e = err(&[
        "dataset",
        walk.to_str().unwrap(),
        "--upright-past",
        "200",
        "--out",
        "/tmp/egopose_never_ds",
    ]);
    assert!(e.contains("--upright-past 200"), "{e}");
    assert!(err(&["sheet", "--side", "3", "x.bvh", "--out", "a.png"]).contains("--side"));
    let e = err(&["sheet", "x.bvh", "--sensor", "fancy", "--out", "a.png"]);
    assert!(e.contains("--sensor must be `basic` or `module`"), "{e}");
    let missing = err(&["sheet", "no_such.bvh", "--out", "/tmp/egopose_never.png"]);
    assert!(missing.contains("no_such.bvh"), "{missing}");
    assert!(
        err(&["compare", "--real", "/nonexistent.jpg", "--out", "a.png"])
            .contains("/nonexistent.jpg")
    );
}

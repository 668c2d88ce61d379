//! The README's main command (`egopose` with no arguments runs `demo`) works on a fresh clone:
//! it needs only the repository's own data, and every step it reports succeeds.
use std::process::Command;

#[test]
fn the_main_job_runs_on_the_bundled_data() {
    let out = std::env::temp_dir().join(format!("egopose-demo-{}", std::process::id()));
    let run = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(["demo", "--out"])
        .arg(&out)
        .output()
        .expect("run egopose demo");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "demo failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for step in [
        "[1/7]", "[2/7]", "[3/7]", "[4/7]", "[5/7]", "[6/7]", "[7/7]",
    ] {
        assert!(stdout.contains(step), "missing step {step}:\n{stdout}");
    }
    assert!(stdout.contains("bit-identical"));
    assert!(stdout.contains("byte-identical"));
    // The cross-rig table: the two retargets of one take agree to a few centimetres once aligned
    // (see tests/mocap_cross_rig.rs for why not better).
    let pa: f64 = stdout
        .lines()
        .find(|l| l.starts_with("PA-MPJPE (mm)"))
        .and_then(|l| l.split_whitespace().last())
        .and_then(|v| v.parse().ok())
        .expect("PA-MPJPE row");
    assert!(pa > 5.0 && pa < 60.0, "PA-MPJPE {pa} mm");
    for f in [
        "ground_truth.mcap",
        "cgspeed_01_01.csv",
        "cc3_01_01_aligned.csv",
        "camera_view.png",
        "trajectory_top.png",
        "session.mcap",
        "session_frames.png",
        "table/gt.csv",
        "table/raw.csv",
        "table/smooth.csv",
        "table/no-local.csv",
        "table/no-global.csv",
        "table/full.csv",
        "table/cam.txt",
        "table/gt_cam.txt",
        "table/eval.png",
    ] {
        let meta = std::fs::metadata(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(meta.len() > 0, "{f} is empty");
    }
    // The paper's table over the replayed variants: every row, the paper beside them.
    for row in [
        "local + VO (raw)",
        "+ Gaussian smoothing",
        "w/o local optim.",
        "w/o global optim.",
        "full method",
        "camera trajectory:",
        "paper (Wang et al.",
    ] {
        assert!(stdout.contains(row), "table row {row:?} missing:\n{stdout}");
    }
    std::fs::remove_dir_all(&out).ok();
}

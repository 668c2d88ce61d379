//! `egopose imu allan`: the Allan tool recovers the simulator's own model from a simulated
//! static run, and bad input names the file and the problem.

use std::process::Command;

fn egopose(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

#[test]
fn allan_of_a_simulated_static_run_finds_the_model_density() {
    let dir = std::env::temp_dir().join(format!("egopose_imu_cli_{}", std::process::id()));
    let png = dir.join("allan.png");
    let (ok, text) = egopose(&[
        "imu",
        "allan",
        "--simulate",
        "200",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    // Six axes, each with a white-noise estimate within a few % of the model.
    let lines: Vec<&str> = text.lines().filter(|l| l.contains("% vs model")).collect();
    assert_eq!(lines.len(), 6, "{text}");
    for l in lines {
        let pct: f64 = l
            .split(" (")
            .nth(1)
            .and_then(|s| s.split(" %").next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("no percentage in {l}"));
        assert!(pct.abs() <= 5.0, "{l}");
    }
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn allan_rejects_bad_input_naming_it() {
    let (ok, text) = egopose(&["imu", "allan", "/nonexistent/broad.mat"]);
    assert!(!ok && text.contains("/nonexistent/broad.mat"), "{text}");
    // A MAT file without the BROAD variables.
    let mat = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/metrics/scipy_plain.mat"
    );
    let (ok, text) = egopose(&["imu", "allan", mat]);
    assert!(
        !ok && text.contains("scipy_plain.mat") && text.contains("imu_gyr"),
        "{text}"
    );
    let (ok, text) = egopose(&["imu", "allan"]);
    assert!(!ok && text.contains("--simulate"), "{text}");
}

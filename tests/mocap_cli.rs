//! `egopose mocap import` writes the pose CSV, the camera-frame CSV and the TUM camera path.

use std::process::Command;

#[test]
fn import_writes_pose_csv_camera_csv_and_tum_trajectory() {
    let dir = std::env::temp_dir().join(format!("egopose_mocap_cli_{}", std::process::id()));
    let out = dir.join("walk.csv");
    let clip = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/mocap/humanoid3d_walk.txt"
    );
    let run = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(["mocap", "import", clip, "--fps", "25", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("rig DeepMimic") && stdout.contains("out 32 (25 fps"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 3 + 45);
    assert_eq!(&header[..4], &["frame", "t_ns", "status", "j0_x"]);
    assert_eq!(header[47], "j14_z");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 32);
    assert_eq!(rows[1][..3], ["1", "40000000", "tracked"]);
    // World frame, z up: the neck (j0) well above the floor, toes (j10, j14) near it.
    let neck_z: f64 = rows[0][5].parse().unwrap();
    let toe_z: f64 = rows[0][3 + 3 * 10 + 2].parse().unwrap();
    assert!(neck_z > 1.0 && toe_z.abs() < 0.15, "{neck_z} {toe_z}");
    let cam = std::fs::read_to_string(dir.join("walk.cam.csv")).unwrap();
    assert_eq!(cam.lines().count(), 33);
    let tum = std::fs::read_to_string(dir.join("walk.tum")).unwrap();
    let t: Vec<Vec<f64>> = tum
        .lines()
        .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(t.len(), 32);
    assert!(t.iter().all(|r| r.len() == 8));
    assert!((t[1][0] - 0.04).abs() < 1e-9);
    let qn = (t[0][4..8].iter().map(|x| x * x).sum::<f64>()).sqrt();
    assert!((qn - 1.0).abs() < 1e-6);
    std::fs::remove_dir_all(&dir).ok();
    // A bad clip fails with the file named.
    let bad = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/mocap/bad/zero_frames.bvh"
    );
    let run = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(["mocap", "import", bad])
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stdout).contains("zero_frames.bvh"));
}

//! The avatar outputs checked from outside: `egopose replay --vmc --jsonl --bvh` on a simulated
//! session. The VMC frames are received on 127.0.0.1 by `scripts/vmc_check.py` with
//! python-osc's parser, which checks every frame's messages, type tags and quaternions and runs
//! forward kinematics of the bones against the replay's pose CSV (limb directions within 1
//! degree, hip centre within 1 cm); the BVH file is read by `scripts/bvh_check.py` with bvhio,
//! whose forward kinematics is held to the same bounds; the JSON lines are parsed here.
//!
//! python-osc and bvhio are pinned and installed by `.ci/run`; where one is missing outside CI
//! the test says so and passes without checking (under CI, `CI` set, it fails instead).
#![cfg(feature = "tools")] // the session comes from the simulator

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

mod cli_support;
use cli_support::ok;

#[test]
fn python_osc_receives_one_checked_frame_per_record() {
    let has = |module: &str| {
        Command::new("python3")
            .args(["-c", &format!("import {module}")])
            .status()
            .is_ok_and(|s| s.success())
    };
    if !(has("pythonosc") && has("bvhio")) {
        assert!(
            std::env::var_os("CI").is_none(),
            "python-osc or bvhio is missing (pip install python-osc==1.10.2 bvhio==1.5.4, as .ci/run does)"
        );
        eprintln!(
            "SKIPPED: python-osc or bvhio is not installed (pip install python-osc==1.10.2 bvhio==1.5.4)"
        );
        return;
    }
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("avatar_vmc");
    std::fs::create_dir_all(&d).unwrap();
    let rec = d.join("walk.mcap");
    ok(&["sim", "--duration", "3", "--out", rec.to_str().unwrap()]);
    let csv = d.join("poses.csv");
    let jsonl = d.join("poses.jsonl");
    let bvh = d.join("walk.bvh");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/vmc_check.py");
    let mut check = Command::new("python3")
        .arg(&script)
        .args(["--csv", csv.to_str().unwrap()])
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3 runs scripts/vmc_check.py");
    let mut out = BufReader::new(check.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let port = line.trim().strip_prefix("port ").expect(&line).to_string();
    let replay = ok(&[
        "replay",
        rec.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
        "--detector",
        "noisy",
        "--vmc",
        &format!("127.0.0.1:{port}"),
        "--jsonl",
        jsonl.to_str().unwrap(),
        "--bvh",
        bvh.to_str().unwrap(),
        "--no-progress",
    ]);
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut out, &mut rest).unwrap();
    let status = check.wait().unwrap();
    assert!(status.success(), "{rest}\n(replay said: {replay})");
    assert!(rest.contains("vmc_check: OK: 76 frames"), "{rest}");
    // The JSON lines of the same replay: one object per CSV row, the same joints.
    let rows = egopose::device::csv::read_pose_csv(&csv).unwrap();
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let objs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(objs.len(), rows.len());
    for (o, r) in objs.iter().zip(&rows) {
        assert_eq!(o["seq"].as_u64(), Some(r.frame));
        for j in 0..15 {
            for a in 0..3 {
                let v = o["joints"][j][a].as_f64().unwrap() as f32;
                assert!((v - r.joints_world[j][a]).abs() < 1e-6, "{o}");
            }
        }
    }
    eprintln!("{rest}");
    // The BVH of the same replay, through bvhio.
    let out = Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bvh_check.py"))
        .args([
            "--bvh",
            bvh.to_str().unwrap(),
            "--csv",
            csv.to_str().unwrap(),
        ])
        .args(["--frame-time", "0.04"])
        .output()
        .expect("python3 runs scripts/bvh_check.py");
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(said.contains("bvh_check: OK: 76 frames"), "{said}");
    eprintln!("{said}");
}

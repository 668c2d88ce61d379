//! `egopose run` end to end without sensors: a simulated session played live as camera, IMU
//! and VO (`mcap:` sources, at the recording's own pace on the device's clock), its poses
//! written and every input teed into a recording; `egopose replay` of the tee gives the same
//! pose CSV, byte for byte. And `egopose record capture` from the same sources, and clear
//! errors for bad sources and config files.
#![cfg(feature = "tools")] // the session comes from the simulator

use std::path::{Path, PathBuf};
use std::process::Command;

use egopose::hal::recording::Recording;

mod cli_support;
use cli_support::{egopose, ok};

fn dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("live_run");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_live_run_from_a_recording_replays_to_the_same_records() {
    let d = dir();
    let rec = d.join("walk.mcap");
    ok(&["sim", "--duration", "4", "--out", s(&rec)]);
    let src = format!("mcap:{}", s(&rec));
    let (live_csv, tee) = (d.join("live.csv"), d.join("tee.mcap"));
    let live_jsonl = d.join("live.jsonl");
    let out = ok(&[
        "run",
        "--camera",
        &src,
        "--imu",
        &src,
        "--vo",
        &src,
        "--out",
        s(&live_csv),
        "--jsonl",
        s(&live_jsonl),
        "--record",
        s(&tee),
        "--no-health",
    ]);
    assert!(out.contains("101 frames -> 101 records"), "{out}");
    let t = Recording::open(&tee).unwrap();
    t.check().unwrap();
    assert_eq!(t.frame_count(), 101);
    assert!(t.imu().len() > 1500 && !t.vo().is_empty());
    assert_eq!(t.session().unwrap()["source"], "egopose run");
    // The precision `auto` kept is in the tee, and its replay runs that one.
    let kept = &t.session().unwrap()[egopose::device::tract::LOCAL_PRECISION_KEY];
    assert!(kept == "f32" || kept == "int8", "{kept}");
    // The replay of the tee: the same records, byte for byte.
    let replay_csv = d.join("replay.csv");
    ok(&["replay", s(&tee), "--out", s(&replay_csv), "--no-progress"]);
    let (a, b) = (
        std::fs::read(&live_csv).unwrap(),
        std::fs::read(&replay_csv).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    assert!(a == b, "the replay of the tee differs from the live run");
    let rows = egopose::device::csv::read_pose_csv(&live_csv).unwrap();
    assert_eq!(rows.len(), 101);
    // The JSON lines of the run carry the shipped model's visibility head: 0 in invalid
    // records, P(visible) in [0, 1] in valid ones, where it calls some joints hidden (a
    // downward camera sees the walk's legs only part of the time) and others plainly seen.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&live_jsonl)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 101);
    let mut valid = Vec::new();
    for l in &lines {
        let v: Vec<f64> = l["visibility"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(v.len(), 15, "{l}");
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{l}");
        if l["status"] == "invalid" {
            assert!(v.iter().all(|x| *x == 0.0), "{l}");
        } else {
            valid.extend(v);
        }
    }
    let hidden = valid.iter().filter(|v| **v < 0.5).count();
    let seen = valid.iter().filter(|v| **v > 0.9).count();
    assert!(
        hidden > valid.len() / 20 && seen > valid.len() / 5,
        "{hidden} joints below 0.5 and {seen} above 0.9 of {}",
        valid.len()
    );
    assert!(
        rows.iter()
            .filter(|r| r.status == egopose::hal::TrackStatus::Tracked)
            .count()
            > 50
    );

    // The sensors alone into a recording, for 1.5 s; VO from nowhere.
    let cap = d.join("capture.mcap");
    let out = ok(&[
        "record",
        "capture",
        "--camera",
        &src,
        "--imu",
        &src,
        "--vo",
        "none",
        "--duration",
        "1.5",
        "--out",
        s(&cap),
    ]);
    let c = Recording::open(&cap).unwrap();
    c.check().unwrap();
    assert!(
        (30..=45).contains(&c.frame_count()),
        "{out}: {} frames",
        c.frame_count()
    );
    assert!(c.vo().is_empty() && c.imu().len() > 400, "{out}");
}

#[test]
fn sigterm_ends_a_live_run_cleanly_with_nothing_lost() {
    let d = dir().join("sigterm");
    std::fs::create_dir_all(&d).unwrap();
    let rec = d.join("walk.mcap");
    ok(&["sim", "--duration", "6", "--out", s(&rec)]);
    let src = format!("mcap:{}", s(&rec));
    let (live_csv, tee) = (d.join("live.csv"), d.join("tee.mcap"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(["run", "--camera", &src, "--imu", &src, "--vo", &src])
        .args(["--out", s(&live_csv), "--record", s(&tee)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The 6 s session plays at its own pace: stop it after its first health line (a second
    // into the capture, whatever the model's load took).
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut health = String::new();
    while !health.starts_with("health") {
        health.clear();
        let n = std::io::BufRead::read_line(&mut err, &mut health).unwrap();
        assert!(n > 0, "the run ended before its first health line");
    }
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let o = child.wait_with_output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "a SIGTERM'd run must exit 0:\n{out}{rest}"
    );
    // Stopped before the end, and every frame it captured has its record.
    let t = Recording::open(&tee).unwrap();
    t.check().unwrap();
    let n = t.frame_count();
    assert!(n > 0 && n < 151, "{n} frames before the stop: {out}");
    let rows = egopose::device::csv::read_pose_csv(&live_csv).unwrap();
    assert_eq!(rows.len(), n, "{out}");
    assert!(out.contains(&format!("{n} frames -> {n} records")), "{out}");
    // The finished tee replays to the same records.
    let replay_csv = d.join("replay.csv");
    ok(&["replay", s(&tee), "--out", s(&replay_csv), "--no-progress"]);
    assert!(std::fs::read(&live_csv).unwrap() == std::fs::read(&replay_csv).unwrap());
}

/// A live run of a 2 s simulated walk under the board config `config`, in `dir()/name`: its
/// records' bytes and its tee.
fn tee_run(name: &str, config: &str) -> (PathBuf, Vec<u8>, PathBuf) {
    let d = dir().join(name);
    std::fs::create_dir_all(&d).unwrap();
    let rec = d.join("walk.mcap");
    ok(&["sim", "--duration", "2", "--out", s(&rec)]);
    let cfg = d.join("board.toml");
    std::fs::write(&cfg, config).unwrap();
    let src = format!("mcap:{}", s(&rec));
    let (live_csv, tee) = (d.join("live.csv"), d.join("tee.mcap"));
    #[rustfmt::skip]
    ok(&["run", "--config", s(&cfg), "--camera", &src, "--imu", &src, "--vo", &src,
         "--out", s(&live_csv), "--record", s(&tee), "--no-health"]);
    (d, std::fs::read(&live_csv).unwrap(), tee)
}

/// A board configured for int8 writes that into its tee, and the replay of the tee runs int8
/// too (by default it would run f32), so the records agree byte for byte.
#[test]
fn an_int8_live_run_replays_with_the_int8_model() {
    let (d, live, tee) = tee_run("int8", "[model]\nprecision = \"int8\"\n");
    let t = Recording::open(&tee).unwrap();
    assert_eq!(
        t.session().unwrap()[egopose::device::tract::LOCAL_PRECISION_KEY],
        "int8"
    );
    let (replay, replay_f32) = (d.join("replay.csv"), d.join("replay_f32.csv"));
    ok(&["replay", s(&tee), "--out", s(&replay), "--no-progress"]);
    assert!(
        live == std::fs::read(&replay).unwrap(),
        "the replay of an int8 tee differs"
    );
    // The other model gives other records: the check above can fail.
    #[rustfmt::skip]
    ok(&["replay", s(&tee), "--out", s(&replay_f32), "--no-progress", "--precision", "f32"]);
    assert!(live != std::fs::read(&replay_f32).unwrap());
}

/// A board configured with the wearer's bone lengths writes them into its tee, and the replay
/// of the tee holds the bone term to them, so the records agree byte for byte.
#[test]
fn a_wearers_bone_lengths_reach_the_solve_and_the_tee() {
    // A wearer 10 % larger than the standard body, as measured lengths.
    let own = egopose::skeleton::MEAN3D_BONE_LENGTHS.map(|l| (1.1 * l).to_string());
    let config = format!(
        "[model]\nprecision = \"f32\"\n[wearer]\nbone_lengths_m = [{}]\n",
        own.join(", ")
    );
    let (d, live, tee) = tee_run("wearer", &config);
    let t = Recording::open(&tee).unwrap();
    assert_eq!(
        t.session().unwrap()[egopose::device::session::WEARER_BONES_KEY],
        own.join(" ")
    );
    let (replay, other) = (d.join("replay.csv"), d.join("other.csv"));
    ok(&["replay", s(&tee), "--out", s(&replay), "--no-progress"]);
    assert!(
        live == std::fs::read(&replay).unwrap(),
        "the replay of the tee differs"
    );
    // Other lengths give other records, so the lengths were used.
    let standard = egopose::skeleton::MEAN3D_BONE_LENGTHS.map(|l| l.to_string());
    #[rustfmt::skip]
    ok(&["replay", s(&tee), "--out", s(&other), "--no-progress",
         "--bone-lengths", &standard.join(",")]);
    assert!(live != std::fs::read(&other).unwrap());
}

#[test]
fn bad_sources_and_configs_are_clear_errors() {
    let d = dir();
    let err = |args: &[&str]| {
        let o = egopose(args);
        assert!(!o.status.success(), "egopose {args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let e = err(&[
        "run",
        "--camera",
        "v4l:/dev/video-none",
        "--imu",
        "none",
        "--vo",
        "none",
    ]);
    assert!(e.contains("v4l:/dev/video-none: cannot open"), "{e}");
    let e = err(&["run", "--camera", "tcp:x"]);
    assert!(e.contains("camera source \"tcp:x\""), "{e}");
    let e = err(&[
        "run",
        "--camera",
        "mcap:/nonexistent.mcap",
        "--imu",
        "none",
        "--vo",
        "none",
    ]);
    assert!(e.contains("/nonexistent.mcap"), "{e}");
    let cfg = d.join("bad.toml");
    std::fs::write(
        &cfg,
        "[camera]\nsource = \"v4l:/dev/video0\"\nwidht = 640\n",
    )
    .unwrap();
    let e = err(&["run", "--config", s(&cfg)]);
    assert!(e.contains("bad.toml:3: unknown field `widht`"), "{e}");
    let e = err(&[
        "run",
        "--imu",
        "iio:/nonexistent/iio:device9",
        "--camera",
        "v4l:/dev/null",
    ]);
    assert!(e.contains("iio:device9") || e.contains("/dev/null"), "{e}");
    let e = err(&[
        "run",
        "--vo",
        "udp:no-such-host.invalid:5600",
        "--imu",
        "none",
        "--camera",
        "v4l:/dev/null",
    ]);
    assert!(e.contains("udp:no-such-host.invalid:5600"), "{e}");
}

//! `egopose replay` end to end: a short simulated session (`egopose sim` on the bundled walk),
//! a damaged copy of it (frames dropped, bad frames), replayed through the CLI: one CSV row
//! per captured frame or missing frame, the ground truth and TUM files, bit-identical output
//! on a second run, camera faults injected with `--faults`, and clear errors for bad arguments.

use egopose::device::csv::read_pose_csv;
use egopose::hal::recording::{Recording, RecordingWriter, SessionInfo};
use egopose::hal::{Frame, InvalidReason, PixelFormat, TrackStatus};
use std::path::{Path, PathBuf};

mod cli_support;
use cli_support::{egopose, ok};

fn out_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pipeline_cli");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Rewrites `src` to `dst` without the frames in `drop` and with an 8 x 8 frame for those in
/// `bad` (IMU, VO and ground truth kept).
fn damage(src: &Path, dst: &Path, drop: &[u64], bad: &[u64]) {
    let rec = Recording::open(src).unwrap();
    let calibration = rec.session().unwrap()["calibration"].clone();
    let info = SessionInfo {
        calibration,
        ..SessionInfo::default()
    };
    let mut w = RecordingWriter::create(dst, &info).unwrap();
    for s in rec.imu() {
        w.write_imu(s).unwrap();
    }
    for (v, at) in rec.vo().iter().zip(rec.vo_received_ns()) {
        w.write_vo_received(v, *at).unwrap();
    }
    let tiny = [0u8; 64];
    for f in rec.frames() {
        if drop.contains(&f.seq()) {
            continue;
        }
        if bad.contains(&f.seq()) {
            let b =
                Frame::new_checked(f.seq(), f.t_ns(), 8, 8, 8, PixelFormat::Grey8, &tiny).unwrap();
            w.write_frame(&b).unwrap();
        } else {
            w.write_frame(&f).unwrap();
        }
    }
    for g in rec.ground_truth() {
        w.write_ground_truth(g).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn replay_writes_one_row_per_frame_or_gap_and_repeats_bit_for_bit() {
    let d = out_dir();
    let rec = d.join("walk.mcap");
    ok(&[
        "sim",
        "--duration",
        "6",
        "--size",
        "256",
        "--out",
        rec.to_str().unwrap(),
    ]);
    let n_frames = Recording::open(&rec).unwrap().frame_count() as u64;
    assert!(n_frames >= 150);
    // Dropped: 2 frames (bridged in the ring), 12 (a flush and a gap run), and the first frame;
    // bad: two frames, one right after a gap.
    let drop: Vec<u64> = [0u64, 30, 31].into_iter().chain(60..72).collect();
    let bad = [72u64, 100];
    let damaged = d.join("damaged.mcap");
    damage(&rec, &damaged, &drop, &bad);

    let csv = |name: &str| d.join(name).to_str().unwrap().to_string();
    let args = |out: &str| {
        vec![
            "replay".to_string(),
            damaged.to_str().unwrap().into(),
            "--out".into(),
            csv(out),
            "--gt".into(),
            csv("gt.csv"),
            "--traj".into(),
            csv("cam.txt"),
            "--gt-traj".into(),
            csv("gt_cam.txt"),
            "--camera".into(),
            "truth".into(),
            "--detector".into(),
            "noisy".into(),
            "--no-progress".into(),
        ]
    };
    let a = args("full.csv");
    let stdout = ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(stdout.contains("ledger:"), "{stdout}");
    assert!(
        stdout.contains("frames/s") && stdout.contains("peak RSS"),
        "{stdout}"
    );

    let rows = read_pose_csv(&d.join("full.csv")).unwrap();
    // Frames 1.. (frame 0 was never captured, so the stream starts at 1).
    let expect: Vec<u64> = (1..n_frames).collect();
    assert_eq!(rows.iter().map(|r| r.frame).collect::<Vec<_>>(), expect);
    for r in &rows {
        let want = if drop.contains(&r.frame) {
            Some(TrackStatus::Invalid(InvalidReason::SequenceGap))
        } else if bad.contains(&r.frame) {
            Some(TrackStatus::Invalid(InvalidReason::BadFrame))
        } else {
            None
        };
        match want {
            Some(s) => assert_eq!(r.status, s, "frame {}", r.frame),
            None => assert_eq!(r.status, TrackStatus::Tracked, "frame {}", r.frame),
        }
    }
    // Ground truth: every frame of the session, same columns.
    let gt = read_pose_csv(&d.join("gt.csv")).unwrap();
    assert_eq!(gt.len() as u64, n_frames);
    // TUM: `t x y z qx qy qz qw`, unit quaternions, a line per record that had a camera pose:
    // the valid ones and the invalid ones inside the ring (the 2 bridged gap frames and the 2
    // bad frames), not the flushed gap run.
    let tum = std::fs::read_to_string(d.join("cam.txt")).unwrap();
    let lines: Vec<&str> = tum.lines().collect();
    let lifted = rows
        .iter()
        .filter(|r| !matches!(r.status, TrackStatus::Invalid(_)))
        .count();
    assert_eq!(lines.len(), lifted + 4);
    for l in &lines {
        let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 8);
        let qn = (v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]).sqrt();
        assert!((qn - 1.0).abs() < 1e-4);
    }
    let gt_tum = std::fs::read_to_string(d.join("gt_cam.txt")).unwrap();
    assert_eq!(gt_tum.lines().count() as u64, n_frames);
    assert!(gt_tum.starts_with("0.000000000 "));

    // The same replay again: the same bytes.
    let b = args("full_again.csv");
    ok(&b.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(
        std::fs::read(d.join("full.csv")).unwrap(),
        std::fs::read(d.join("full_again.csv")).unwrap()
    );
    // Another variant: same rows, other numbers.
    let mut r = args("raw.csv");
    r.extend(["--variant".into(), "raw".into()]);
    ok(&r.iter().map(String::as_str).collect::<Vec<_>>());
    let raw = read_pose_csv(&d.join("raw.csv")).unwrap();
    assert_eq!(raw.len(), rows.len());
    assert_ne!(
        std::fs::read(d.join("raw.csv")).unwrap(),
        std::fs::read(d.join("full.csv")).unwrap()
    );

    // The device's tracker (the fusion filter): the same ledger; the first frames have no
    // camera pose or coast while the scale converges.
    let mut f = args("fused.csv");
    f.retain(|a| a != "--camera" && a != "truth");
    let stdout = ok(&f.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(stdout.contains("camera fused"), "{stdout}");
    let fused = read_pose_csv(&d.join("fused.csv")).unwrap();
    assert_eq!(
        fused.iter().map(|r| r.frame).collect::<Vec<_>>(),
        rows.iter().map(|r| r.frame).collect::<Vec<_>>()
    );
    assert!(fused.iter().any(|r| r.status == TrackStatus::Tracked));

    // Camera faults injected on the clean session (`--faults`): one record per frame handed
    // out, duplicates answered at once as bad frames (a CSV that still reads), covered frames
    // `invalid:no_image`.
    let mut g = args("faults.csv");
    g[1] = rec.to_str().unwrap().into();
    g.extend([
        "--faults".into(),
        "dup@20,black@40+5,white@80+5,drop@120+3".into(),
    ]);
    let stdout = ok(&g.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        stdout.contains("dropped 3, duplicated 1, black 5, white 5, wrong size 0"),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("records {}", n_frames + 1)),
        "{stdout}"
    );
    let faulty = read_pose_csv(&d.join("faults.csv")).unwrap();
    assert_eq!(
        faulty.len() as u64,
        n_frames,
        "the duplicate's answer is not a frame"
    );
    for r in &faulty {
        let want = match r.frame {
            40..45 | 80..85 => TrackStatus::Invalid(InvalidReason::NoImage),
            120..123 => TrackStatus::Invalid(InvalidReason::SequenceGap),
            _ => TrackStatus::Tracked,
        };
        assert_eq!(r.status, want, "frame {}", r.frame);
    }
    let e = egopose(&[
        "replay",
        rec.to_str().unwrap(),
        "--out",
        &csv("x.csv"),
        "--faults",
        "smoke@3",
    ]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("unknown kind \"smoke\""));

    // Bad arguments name what is wrong.
    let refused = |option: &str, value: &str, says: &str| {
        let out = csv("x.csv");
        let e = egopose(&[
            "replay",
            damaged.to_str().unwrap(),
            "--out",
            &out,
            option,
            value,
        ]);
        assert!(!e.status.success(), "{option} {value}");
        let stderr = String::from_utf8_lossy(&e.stderr);
        assert!(stderr.contains(says), "{option} {value}: {stderr}");
    };
    refused("--variant", "best", "--variant \"best\"");
    refused(
        "--pose-weights",
        "peaks",
        "--pose-weights \"peaks\": expected confidence or visibility",
    );
    let e = egopose(&["replay", damaged.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("--out"));
    let e = egopose(&["replay", "/nonexistent.mcap", "--out", &csv("x.csv")]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("/nonexistent.mcap"));
}

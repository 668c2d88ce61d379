//! `egopose sim`: a mocap clip becomes a recording whose streams agree with each other, the same
//! seed gives the same bytes, and bad clips are refused with the file and the problem named.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use egopose::hal::PixelFormat;
use egopose::hal::recording::Recording;

fn sim(args: &[&str], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_egopose"))
        .arg("sim")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run egopose sim")
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("egopose-sim-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "sim failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn a_session_holds_consistent_streams_and_is_reproducible() {
    let (a, b, c) = (tmp("a.mcap"), tmp("b.mcap"), tmp("c.mcap"));
    ok(&sim(&["--duration", "1.2", "--seed", "7"], &a));
    ok(&sim(&["--duration", "1.2", "--seed", "7"], &b));
    ok(&sim(&["--duration", "1.2", "--seed", "8"], &c));
    let (ba, bb, bc) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert!(
        ba == bb,
        "the same seed must give a byte-identical recording"
    );
    assert!(ba != bc, "another seed must give another recording");

    let rec = Recording::open(&a).unwrap();
    rec.check().unwrap();
    // 1.2 s at 25 fps: frames 0..=30, one ground truth per frame.
    assert_eq!(rec.frame_count(), 31);
    assert_eq!(rec.ground_truth().len(), 31);
    for (k, (f, g)) in rec.frames().zip(rec.ground_truth()).enumerate() {
        assert_eq!((f.seq(), g.seq), (k as u64, k as u64));
        assert_eq!(f.t_ns(), g.t_ns);
        assert_eq!(
            (f.width(), f.height(), f.format()),
            (256, 256, PixelFormat::Grey8)
        );
        assert_eq!(f.t_ns(), k as i64 * 40_000_000);
    }
    // The frames are rendered images, not blanks: the image circle is lit, the corners black.
    let f = rec.frame(15).unwrap();
    let mean = f.data().iter().map(|&p| p as f64).sum::<f64>() / f.data().len() as f64;
    assert!(mean > 10.0, "mean grey {mean}");
    assert_eq!(f.data()[0], 0, "outside the image circle is black");
    // 400 Hz IMU over the span; VO once per frame, each delivered after its image.
    let imu = rec.imu();
    let span_s = (imu.last().unwrap().t_ns - imu[0].t_ns) as f64 * 1e-9;
    let rate = (imu.len() - 1) as f64 / span_s;
    assert!((rate - 400.0).abs() < 1.0, "IMU rate {rate}");
    assert_eq!(rec.vo().len(), 31);
    for (p, at) in rec.vo().iter().zip(rec.vo_received_ns()) {
        assert!(*at > p.t_ns, "VO pose of {} arrives at {at}", p.t_ns);
    }
    // The IMU sees gravity: the mean specific force over the clip is about 9.8 m/s^2.
    let mut mean_f = [0.0f64; 3];
    for s in imu {
        for (m, a) in mean_f.iter_mut().zip(s.accel_m_s2) {
            *m += a as f64 / imu.len() as f64;
        }
    }
    let g = mean_f.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!((g - 9.81).abs() < 0.5, "mean specific force {g}");
}

#[test]
fn a_module_session_changes_the_frames_and_nothing_else() {
    let (basic, m1, m2) = (
        tmp("basic7.mcap"),
        tmp("module7.mcap"),
        tmp("module7b.mcap"),
    );
    ok(&sim(&["--duration", "1.2", "--seed", "7"], &basic));
    let o = sim(
        &["--duration", "1.2", "--seed", "7", "--sensor", "module"],
        &m1,
    );
    ok(&o);
    ok(&sim(
        &["--duration", "1.2", "--seed", "7", "--sensor", "module"],
        &m2,
    ));
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(
        summary.contains("sensor module-v1: light") && summary.contains("exposure"),
        "{summary}"
    );
    assert!(
        std::fs::read(&m1).unwrap() == std::fs::read(&m2).unwrap(),
        "the same seed must give a byte-identical module session"
    );
    let (b, m) = (
        Recording::open(&basic).unwrap(),
        Recording::open(&m1).unwrap(),
    );
    m.check().unwrap();
    // The module draws from its own stream: IMU, VO and ground truth are the basic session's.
    assert_eq!(m.imu(), b.imu());
    assert_eq!(m.vo(), b.vo());
    assert_eq!(m.vo_received_ns(), b.vo_received_ns());
    assert_eq!(m.ground_truth(), b.ground_truth());
    // The session says how its frames were drawn; a basic one stays as it was.
    let meta = m.session().unwrap();
    assert_eq!(meta.get("sensor").map(String::as_str), Some("module-v1"));
    let settings: serde_json::Value = serde_json::from_str(&meta["sensor_module"]).unwrap();
    let light = settings["illuminance"].as_f64().unwrap();
    assert!((0.1..=1.5).contains(&light), "illuminance {light}");
    assert!(!b.session().unwrap().contains_key("sensor"));
    // Every frame is drawn again, at the same times and geometry, lit inside the circle.
    assert_eq!(m.frame_count(), b.frame_count());
    let mut differ = 0;
    for (fm, fb) in m.frames().zip(b.frames()) {
        assert_eq!(
            (fm.seq(), fm.t_ns(), fm.width(), fm.format()),
            (fb.seq(), fb.t_ns(), fb.width(), fb.format())
        );
        differ += usize::from(fm.data() != fb.data());
        let mean = fm.data().iter().map(|&p| p as f64).sum::<f64>() / fm.data().len() as f64;
        assert!(mean > 10.0, "frame {}: mean grey {mean}", fm.seq());
        assert_eq!(fm.data()[0], 0, "outside the image circle is black");
    }
    assert_eq!(
        differ,
        m.frame_count(),
        "every frame goes through the module"
    );
    let o = sim(
        &["--duration", "0.2", "--sensor", "fancy"],
        &tmp("fancy.mcap"),
    );
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("\"fancy\""));
    let o = sim(
        &["--duration", "0.2", "--sensor", "module", "--no-frames"],
        &tmp("noframes.mcap"),
    );
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--no-frames"));
}

#[test]
fn bad_clips_are_refused_naming_the_file_and_the_problem() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mocap/bad");
    let out = tmp("bad.mcap");
    for (file, problem) in [
        ("zero_frames.bvh", "zero frames"),
        ("nan_channel.bvh", "not finite"),
        ("unknown_channel.bvh", "unknown channel"),
        ("truncated_line.bvh", "expected 9"),
        ("missing_frames.bvh", "header says 3 frames"),
    ] {
        let o = sim(&[dir.join(file).to_str().unwrap()], &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{file} was accepted");
        assert!(err.contains(file) && err.contains(problem), "{file}: {err}");
    }
    // A skeleton without the joints a rig needs (a valid BVH of two joints).
    let missing = tmp("two_joints.bvh");
    std::fs::write(
        &missing,
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition \
         Zrotation Xrotation Yrotation\n  JOINT Spine\n  {\n    OFFSET 0 10 0\n    CHANNELS 3 \
         Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 10 0\n    }\n  }\n}\n\
         MOTION\nFrames: 2\nFrame Time: 0.0333333\n0 90 0 0 0 0 0 0 0\n0 90 0 0 0 0 0 0 0\n",
    )
    .unwrap();
    let o = sim(&[missing.to_str().unwrap()], &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("two_joints.bvh") && err.contains("joint"),
        "{err}"
    );
    assert!(!out.exists() || std::fs::metadata(&out).unwrap().len() == 0);
}

#[test]
fn dataset_mode_writes_the_training_set() {
    let dir = tmp("dataset");
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mocap/humanoid3d_walk.txt");
    let o = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(["sim", "--dataset"])
        .arg(&dir)
        .arg(&clip)
        .args(["--frames-per-clip", "3", "--seed", "4"])
        .output()
        .expect("run egopose sim --dataset");
    ok(&o);
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("dataset.json")).unwrap()).unwrap();
    assert!(index.to_string().contains("humanoid3d_walk"), "{index}");
    let images = std::fs::read(dir.join("humanoid3d_walk_v0/images.npy")).unwrap();
    // NPY header, then 3 frames of 256 x 256 bytes.
    assert!(images.starts_with(b"\x93NUMPY"));
    let header_len = u16::from_le_bytes([images[8], images[9]]) as usize;
    assert_eq!(images.len() - 10 - header_len, 3 * 256 * 256);
    let no_dir = sim(&["--dataset"], &tmp("unused.mcap"));
    assert!(!no_dir.status.success());
    assert!(String::from_utf8_lossy(&no_dir.stderr).contains("--dataset needs a directory"));
}

//! `egopose replay --detections`: any detector's output as the local model. A detector's
//! decoded output written as a detections file and read back through [`DetectionsModel`] gives
//! the pipeline the same joints: the raw variant's records match to float precision, and the
//! segment solves still run on the file's Gaussian heatmaps.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

mod pipeline_support;

use egopose::camera::Calibration;
use egopose::hal::{PoseRecord, TrackStatus};
use egopose::pipeline::{Config, Variant};
use egopose::tools::detections::{
    CaptureDetections, DetectionsModel, parse_detections, write_detections,
};
use pipeline_support::{Fate, ScriptedCamera, drive_model, long_truth, noisy_detector};

fn cfg(variant: Variant) -> Config {
    Config {
        variant,
        ..Config::DEFAULT
    }
}

#[test]
fn a_detectors_output_replayed_from_its_file_gives_the_same_records() {
    let gt = long_truth(120);
    let fate = |s: u64| if s == 50 { Fate::Dropped } else { Fate::Good };
    let calib = Calibration::default_egowholemocap();
    let capture = CaptureDetections::new(noisy_detector(&gt, 9, |_| true), &calib);
    let rows = std::rc::Rc::clone(&capture.rows);
    let direct = drive_model(
        &cfg(Variant::Raw),
        &gt,
        ScriptedCamera::plain(&gt),
        capture,
        fate,
    );
    let mut file = vec![];
    write_detections(&mut file, &rows.borrow()).unwrap();
    let rows = parse_detections(std::str::from_utf8(&file).unwrap(), "det.csv").unwrap();
    assert_eq!(rows.len(), 119, "one row per captured frame");
    let model = DetectionsModel::new(rows.clone(), &calib);
    let via_file = drive_model(
        &cfg(Variant::Raw),
        &gt,
        ScriptedCamera::plain(&gt),
        model,
        fate,
    );
    assert_eq!(direct.len(), via_file.len());
    let mut tracked = 0;
    for ((_, a), (_, b)) in direct.iter().zip(&via_file) {
        assert_eq!((a.seq, a.status), (b.seq, b.status));
        let d = worst(a, b);
        assert!(d < 1e-4, "seq {}: joints {d} m apart", a.seq);
        for j in 0..15 {
            assert!(
                (a.confidence[j] - b.confidence[j]).abs() < 1e-5,
                "seq {} joint {j}",
                a.seq
            );
        }
        tracked += usize::from(a.status == TrackStatus::Tracked);
    }
    assert!(tracked > 100, "{tracked}");

    // The full method runs on the file's heatmaps and stays close to the detector's own (its
    // heatmaps had the detector's widths, the file's have the CNN's training width).
    let a = drive_model(
        &cfg(Variant::Full),
        &gt,
        ScriptedCamera::plain(&gt),
        DetectionsModel::new(rows.clone(), &calib),
        fate,
    );
    assert_eq!(a.len(), direct.len());
    assert!(
        a.iter()
            .filter(|(_, r)| r.status == TrackStatus::Tracked)
            .count()
            > 100
    );

    // A frame the file has no row for is the model's failure, and nothing else is lost.
    let fewer: Vec<_> = rows.iter().copied().filter(|r| r.frame != 70).collect();
    let b = drive_model(
        &cfg(Variant::Raw),
        &gt,
        ScriptedCamera::plain(&gt),
        DetectionsModel::new(fewer, &calib),
        fate,
    );
    assert_eq!(b.len(), direct.len());
    let r70 = b.iter().find(|(_, r)| r.seq == 70).unwrap().1;
    assert_eq!(
        r70.status,
        TrackStatus::Invalid(egopose::hal::InvalidReason::ModelFailure)
    );
}

fn worst(a: &PoseRecord, b: &PoseRecord) -> f32 {
    a.joints_world
        .iter()
        .zip(&b.joints_world)
        .map(|(p, q)| glam::Vec3::from(*p).distance(glam::Vec3::from(*q)))
        .fold(0.0, f32::max)
}

#[test]
fn rows_that_do_not_fit_the_recording_are_named() {
    let calib = Calibration::default_egowholemocap();
    let text = |t1: i64| {
        let mut s = egopose::tools::detections::header();
        for (f, t) in [(0u64, 0i64), (1, t1)] {
            s.push_str(&format!("\n{f},{t}"));
            for _ in 0..15 {
                s.push_str(",640,512,0.4,0.8");
            }
        }
        s
    };
    let frames = || [(0u64, 0i64), (1, 40_000_000), (2, 80_000_000)].into_iter();
    let ok = DetectionsModel::new(
        parse_detections(&text(40_000_000), "d.csv").unwrap(),
        &calib,
    );
    assert_eq!(
        ok.check_frames(frames(), "d.csv").unwrap(),
        1,
        "frame 2 has no row"
    );
    let late = DetectionsModel::new(
        parse_detections(&text(41_000_000), "d.csv").unwrap(),
        &calib,
    );
    assert_eq!(
        late.check_frames(frames(), "d.csv")
            .unwrap_err()
            .to_string(),
        "d.csv:3: column 2 (t_ns): frame 1 is at t_ns 40000000 in the recording, not 41000000"
    );
    let short = || [(0u64, 0i64)].into_iter();
    assert_eq!(
        ok.check_frames(short(), "d.csv").unwrap_err().to_string(),
        "d.csv:3: column 1 (frame): frame 1 is not in the recording"
    );
}

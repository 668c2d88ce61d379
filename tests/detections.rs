//! `egopose replay --detections`: any detector's output as the local model. A detector's
//! decoded output written as a detections file and read back through [`DetectionsModel`] gives
//! the pipeline the same joints: the raw variant's records match to float precision, and the
//! segment solves still run on the file's Gaussian heatmaps.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

mod pipeline_support;

use egopose::camera::Calibration;
use egopose::hal::recording::GroundTruth;
use egopose::hal::{PoseRecord, TrackStatus};
use egopose::local::LocalModel;
use egopose::pipeline::{Config, Variant};
use egopose::tools::detections::{
    CaptureDetections, DetectionsModel, parse_detections, write_detections,
};
use pipeline_support::{Fate, ScriptedCamera, drive_model, long_truth, noisy_detector};

/// The pipeline's records for `gt` in `variant`, with `model` as the local model and the
/// truth's camera.
fn replay<M: LocalModel>(
    variant: Variant,
    gt: &[GroundTruth],
    model: M,
    fate: impl Fn(u64) -> Fate,
) -> Vec<(usize, PoseRecord)> {
    let cfg = Config {
        variant,
        ..Config::DEFAULT
    };
    drive_model(&cfg, gt, ScriptedCamera::plain(gt), model, fate)
}

#[test]
fn a_detectors_output_replayed_from_its_file_gives_the_same_records() {
    let gt = long_truth(120);
    let fate = |s: u64| if s == 50 { Fate::Dropped } else { Fate::Good };
    let calib = Calibration::default_egowholemocap();
    let capture = CaptureDetections::new(noisy_detector(&gt, 9, |_| true), &calib);
    let rows = std::rc::Rc::clone(&capture.rows);
    let direct = replay(Variant::Raw, &gt, capture, fate);
    let mut file = vec![];
    write_detections(&mut file, &rows.borrow()).unwrap();
    let rows = parse_detections(std::str::from_utf8(&file).unwrap(), "det.csv").unwrap();
    assert_eq!(rows.len(), 119, "one row per captured frame");
    let model = DetectionsModel::new(rows.clone(), &calib);
    let via_file = replay(Variant::Raw, &gt, model, fate);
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
    let a = replay(
        Variant::Full,
        &gt,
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

    // The file's visibility columns reach the records (the noisy detector wrote 1 for every
    // joint, as a model without a visibility head does).
    assert!(rows.iter().all(|r| r.visibility == [1.0; 15]));
    let mut seen: Vec<_> = rows.clone();
    let k = seen.iter().position(|r| r.frame == 60).unwrap();
    seen[k].visibility[3] = 0.2;
    let c = replay(Variant::Raw, &gt, DetectionsModel::new(seen, &calib), fate);
    let r60 = c.iter().find(|(_, r)| r.seq == 60).unwrap().1;
    assert_eq!(r60.status, TrackStatus::Tracked);
    assert_eq!(r60.visibility[3], 0.2);
    assert_eq!(r60.visibility[4], 1.0);

    // A frame the file has no row for is the model's failure, and nothing else is lost.
    let fewer: Vec<_> = rows.iter().copied().filter(|r| r.frame != 70).collect();
    let b = replay(Variant::Raw, &gt, DetectionsModel::new(fewer, &calib), fate);
    assert_eq!(b.len(), direct.len());
    let r70 = b.iter().find(|(_, r)| r.seq == 70).unwrap().1;
    assert_eq!(
        r70.status,
        TrackStatus::Invalid(egopose::hal::InvalidReason::ModelFailure)
    );
}

/// With the detector's own heatmaps (`--write-heatmaps` / `--heatmaps`, a `.npy` beside the CSV)
/// the full method, whose segment solves read the heatmaps, gives the detector's records again;
/// with Gaussians drawn at the CSV's joints it does not.
#[test]
fn a_detectors_heatmaps_replayed_from_npy_give_the_full_methods_records() {
    use egopose::local::{HEATMAP_SIDE, J};
    use egopose::tools::detections::HeatmapSink;
    use egopose::tools::npy::{F32RowWriter, F32Rows};
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("detections_npy");
    std::fs::create_dir_all(&dir).unwrap();
    let npy = dir.join("maps.npy");
    let tail = [J, HEATMAP_SIDE, HEATMAP_SIDE];
    let gt = long_truth(80);
    let calib = Calibration::default_egowholemocap();
    let capture = CaptureDetections::new(noisy_detector(&gt, 4, |_| true), &calib);
    let rows = std::rc::Rc::clone(&capture.rows);
    let maps = std::rc::Rc::clone(&capture.heatmaps);
    *maps.borrow_mut() = HeatmapSink {
        writer: Some(F32RowWriter::create(&npy, &tail).unwrap()),
        error: None,
    };
    let good = |_| Fate::Good;
    let direct = replay(Variant::Full, &gt, capture, good);
    let sink = maps.borrow_mut().writer.take().unwrap();
    assert_eq!(sink.finish().unwrap(), rows.borrow().len());
    let mut file = vec![];
    write_detections(&mut file, &rows.borrow()).unwrap();
    let rows = parse_detections(std::str::from_utf8(&file).unwrap(), "det.csv").unwrap();

    let with_maps = DetectionsModel::new(rows.clone(), &calib)
        .with_heatmaps(F32Rows::open(&npy, &tail).unwrap(), "maps.npy")
        .unwrap();
    let via_npy = replay(Variant::Full, &gt, with_maps, good);
    let drawn = replay(
        Variant::Full,
        &gt,
        DetectionsModel::new(rows.clone(), &calib),
        good,
    );
    assert_eq!(direct.len(), via_npy.len());
    let (mut npy_worst, mut drawn_worst) = (0.0f32, 0.0f32);
    for (((_, a), (_, b)), (_, c)) in direct.iter().zip(&via_npy).zip(&drawn) {
        assert_eq!((a.seq, a.status), (b.seq, b.status));
        npy_worst = npy_worst.max(worst(a, b));
        drawn_worst = drawn_worst.max(worst(a, c));
    }
    assert!(
        npy_worst < 1e-4,
        "with the detector's heatmaps: {npy_worst} m apart"
    );
    assert!(
        drawn_worst > 1e-3,
        "drawn Gaussians: {drawn_worst} m (the check can fail)"
    );

    // A heatmap file that does not fit the rows is named.
    let short = dir.join("short.npy");
    let mut w = F32RowWriter::create(&short, &tail).unwrap();
    w.push(&vec![0.0; J * HEATMAP_SIDE * HEATMAP_SIDE]).unwrap();
    w.finish().unwrap();
    let e = DetectionsModel::new(rows.clone(), &calib)
        .with_heatmaps(F32Rows::open(&short, &tail).unwrap(), "short.npy")
        .err()
        .unwrap();
    assert_eq!(
        e,
        format!(
            "short.npy: 1 heatmap rows for {} detection rows (one per row, in order)",
            rows.len()
        )
    );
    let e = F32Rows::open(&short, &[J, 32, 32])
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("shape [1, 15, 64, 64], expected [N, [15, 32, 32]]"),
        "{e}"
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

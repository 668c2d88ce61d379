//! The pipeline's contract over whole streams: the ledger (one record per captured frame or
//! missing frame, with the right status), the latency bound, determinism, and that each
//! variant does what its row of the table says on the bundled walk with the noisy detector.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

mod pipeline_support;

use egopose::hal::Frame;
use egopose::hal::{InvalidReason, PoseRecord, TrackStatus};
use egopose::local::confidence::KNOTS;
use egopose::local::{ConfidenceMap, J, LocalError, LocalModel, LocalOutput};
use egopose::metrics;
use egopose::pipeline::{B, Config, Variant};
use pipeline_support::{
    DT_NS, Fate, ScriptedCamera, drive, drive_model, long_truth, noisy_detector, walk_truth,
};

fn status_of(out: &[(usize, PoseRecord)], seq: u64) -> Vec<TrackStatus> {
    out.iter()
        .filter(|(_, o)| o.seq == seq)
        .map(|(_, o)| o.status)
        .collect()
}

#[test]
fn every_frame_and_every_gap_gets_exactly_one_record_with_its_reason() {
    let gt = long_truth(400);
    // Drops: 3 frames (bridged), exactly max_filled_gap = 5 (bridged), 6 (flush), 40 (flush),
    // and the very last frames; a bad frame right after a gap; model failures; the first
    // captured frame is not seq 0 either.
    let dropped = |s: u64| {
        s < 2
            || (50..53).contains(&s)
            || (100..105).contains(&s)
            || (150..156).contains(&s)
            || (200..240).contains(&s)
            || s >= 396
    };
    let fate = |s: u64| {
        if dropped(s) {
            Fate::Dropped
        } else if s == 105 || s == 300 || s == 301 {
            Fate::Bad
        } else if s == 120 || s == 310 {
            Fate::NoTruth
        } else {
            Fate::Good
        }
    };
    let tracker = ScriptedCamera {
        none_until_ns: 20 * DT_NS,
        coast_ns: (260 * DT_NS, 280 * DT_NS),
        lost_ns: (330 * DT_NS, 335 * DT_NS),
        ..ScriptedCamera::plain(&gt)
    };
    let out = drive(&Config::DEFAULT, &gt, tracker, 1, fate);
    // Ledger: captured frames 2..396 (394 of them, less the dropped ones) plus every missing
    // frame after the first captured one (3 + 5 + 6 + 40; the tail drops after the last frame
    // are invisible to a stream, as on the device).
    let captured = (2..396).filter(|s| !dropped(*s)).count();
    let gaps = 3 + 5 + 6 + 40;
    let got: std::collections::BTreeSet<u64> = out.iter().map(|(_, o)| o.seq).collect();
    let missing: Vec<u64> = (2..396).filter(|s| !got.contains(s)).collect();
    assert!(missing.is_empty(), "no record for {missing:?}");
    assert_eq!(out.len(), captured + gaps);
    // Exactly one record per seq 2..396, in sequence order.
    let seqs: Vec<u64> = out.iter().map(|(_, o)| o.seq).collect();
    assert_eq!(seqs, (2..396).collect::<Vec<_>>());
    let inv = TrackStatus::Invalid;
    for s in (50..53).chain(100..105).chain(150..156).chain(200..240) {
        assert_eq!(
            status_of(&out, s),
            [inv(InvalidReason::SequenceGap)],
            "seq {s}"
        );
    }
    for s in [105, 300, 301] {
        assert_eq!(
            status_of(&out, s),
            [inv(InvalidReason::BadFrame)],
            "seq {s}"
        );
    }
    for s in [120, 310] {
        assert_eq!(
            status_of(&out, s),
            [inv(InvalidReason::ModelFailure)],
            "seq {s}"
        );
    }
    for s in 2..20 {
        assert_eq!(
            status_of(&out, s),
            [inv(InvalidReason::NoCameraPose)],
            "seq {s}"
        );
    }
    for s in 330..335 {
        assert_eq!(
            status_of(&out, s),
            [inv(InvalidReason::NoCameraPose)],
            "seq {s}"
        );
    }
    for s in 260..280 {
        assert_eq!(status_of(&out, s), [TrackStatus::Coasting], "seq {s}");
    }
    for s in [20, 60, 106, 170, 259, 280, 320, 395] {
        assert_eq!(status_of(&out, s), [TrackStatus::Tracked], "seq {s}");
    }
    // Gap times sit between the frames around the gap; everything is finite.
    for (_, o) in &out {
        assert_eq!(o.t_ns, o.seq as i64 * DT_NS, "seq {}", o.seq);
        assert!(o.joints_world.iter().flatten().all(|v| v.is_finite()));
        match o.status {
            TrackStatus::Invalid(_) => assert!(o.confidence.iter().all(|c| *c == 0.0)),
            _ => assert!(o.confidence.iter().any(|c| *c > 0.0)),
        }
    }
    // Invalid records repeat the last valid pose (zeros before the first).
    let first = out.iter().find(|(_, o)| o.seq == 2).unwrap();
    assert!(first.1.joints_world.iter().flatten().all(|v| *v == 0.0));
    let before = out.iter().find(|(_, o)| o.seq == 299).unwrap().1;
    let bad = out.iter().find(|(_, o)| o.seq == 300).unwrap().1;
    assert_eq!(bad.joints_world, before.joints_world);
}

#[test]
fn a_duplicate_frame_is_answered_at_once_as_a_bad_frame() {
    use egopose::camera::Calibration;
    use egopose::hal::{Frame, PixelFormat};
    use egopose::local::INPUT_SIDE;
    use egopose::pipeline::{Inputs, Pipeline, heatmap_ring};
    let gt = walk_truth();
    let calib = Calibration::default_egowholemocap();
    let mut ring = heatmap_ring();
    let det = pipeline_support::noisy_detector(&gt, 1, |_| true);
    let mut pipe = Box::new(Pipeline::new(
        &Config::DEFAULT,
        &calib,
        det,
        ScriptedCamera::plain(&gt),
        &mut ring,
    ));
    let px = pipeline_support::scene_pixels();
    let s = INPUT_SIDE as u32;
    for (n, seq) in [0u64, 1, 2, 2, 1, 3].into_iter().enumerate() {
        let g = &gt[seq as usize];
        let f = Frame::new_checked(seq, g.t_ns, s, s, s, PixelFormat::Grey8, &px).unwrap();
        let o = pipe.step(
            g.t_ns,
            &Inputs {
                frame: Some(&f),
                ..Inputs::default()
            },
        );
        if n == 3 || n == 4 {
            assert_eq!(o.len(), 1);
            let r = o.iter().next().unwrap();
            assert_eq!(r.seq, seq);
            assert_eq!(r.status, TrackStatus::Invalid(InvalidReason::BadFrame));
        } else {
            assert!(o.is_empty());
        }
    }
    assert_eq!(pipe.finish(gt[3].t_ns).len(), 4);
    let c = pipe.counters();
    assert_eq!((c.frames, c.records, c.bad_frames), (6, 6, 2));
}

#[test]
fn records_come_out_within_the_documented_latency() {
    let gt = long_truth(120);
    for hop in [1, 3, 5, 10] {
        let cfg = Config {
            hop,
            ..Config::DEFAULT
        };
        let out = drive(&cfg, &gt, ScriptedCamera::plain(&gt), 1, |_| Fate::Good);
        assert_eq!(out.len(), gt.len());
        for (tick, o) in &out {
            let seq = o.seq as usize;
            // Frame `seq` is captured at tick `seq`; the first segment waits up to B - 1 frames,
            // later frames up to hop - 1; the stream's tail leaves with `finish`.
            let bound = if seq < B { B - 1 } else { hop - 1 };
            let waited = tick - seq;
            let tail = *tick == gt.len();
            assert!(
                waited <= bound || tail,
                "hop {hop}: seq {seq} waited {waited} ticks"
            );
            if !tail && seq >= B {
                assert!(waited <= bound);
            }
        }
        // With hop 1 every frame after the first segment comes out in its own tick.
        if hop == 1 {
            assert!(
                out.iter()
                    .filter(|(_, o)| o.seq >= B as u64)
                    .all(|(t, o)| *t == o.seq as usize)
            );
        }
    }
}

/// A frame whose timestamp goes backwards cannot be placed in time: `invalid:bad_frame` at the
/// time it should have had (records stay in time order), and the frames after it are tracked.
#[test]
fn a_timestamp_going_backwards_is_a_bad_frame() {
    let gt = long_truth(100);
    let fate = |s: u64| {
        if s == 40 || s == 41 {
            Fate::Backwards
        } else {
            Fate::Good
        }
    };
    let out = drive(&Config::DEFAULT, &gt, ScriptedCamera::plain(&gt), 1, fate);
    assert_eq!(out.len(), gt.len());
    for (_, o) in &out {
        let want = if o.seq == 40 || o.seq == 41 {
            TrackStatus::Invalid(InvalidReason::BadFrame)
        } else {
            TrackStatus::Tracked
        };
        assert_eq!(o.status, want, "seq {}", o.seq);
    }
    assert!(out.windows(2).all(|w| w[1].1.t_ns > w[0].1.t_ns));
    assert_eq!(out[40].1.t_ns, gt[40].t_ns);
}

#[test]
fn frames_that_show_nothing_are_never_tracked_and_the_rest_is_unharmed() {
    let gt = long_truth(150);
    let covered = |s: u64| (50..70).contains(&s);
    let fate = |s: u64| if covered(s) { Fate::Black } else { Fate::Good };
    let out = drive(&Config::DEFAULT, &gt, ScriptedCamera::plain(&gt), 1, fate);
    assert_eq!(out.len(), gt.len());
    for (_, o) in &out {
        if covered(o.seq) {
            assert_eq!(
                o.status,
                TrackStatus::Invalid(InvalidReason::NoImage),
                "seq {}",
                o.seq
            );
            assert_eq!(o.confidence, [0.0; 15]);
        } else {
            assert_eq!(o.status, TrackStatus::Tracked, "seq {}", o.seq);
        }
    }
    // The frames around the covered ones keep the clean run's accuracy (within 10 %).
    let clean = drive(&Config::DEFAULT, &gt, ScriptedCamera::plain(&gt), 1, |_| {
        Fate::Good
    });
    let pa = |v: &[(usize, PoseRecord)]| {
        let kept: Vec<_> = v.iter().filter(|(_, o)| !covered(o.seq)).collect();
        let pred: Vec<_> = kept.iter().map(|(_, o)| o.joints_world).collect();
        let truth: Vec<_> = kept
            .iter()
            .map(|(_, o)| gt[o.seq as usize].joints_world)
            .collect();
        metrics::pa_mpjpe(&pred, &truth).unwrap() * 1e3
    };
    let (with, without) = (pa(&out), pa(&clean));
    assert!(
        with < without * 1.1,
        "PA-MPJPE {with:.1} mm against {without:.1} clean"
    );
}

#[test]
fn with_prepad_no_frame_waits_for_the_ring_to_fill() {
    let gt = long_truth(120);
    // A gap longer than max_filled_gap resets the ring: prepad starts it again there.
    let fate = |s: u64| {
        if (60..70).contains(&s) {
            Fate::Dropped
        } else {
            Fate::Good
        }
    };
    for hop in [1, 5] {
        let cfg = Config {
            hop,
            prepad: true,
            ..Config::DEFAULT
        };
        let out = drive(&cfg, &gt, ScriptedCamera::plain(&gt), 1, fate);
        assert_eq!(
            out.len(),
            gt.len(),
            "hop {hop}: one record per frame or gap"
        );
        // The frame fed at each tick (the dropped ones are never fed).
        let fed = |tick: usize| if tick < 60 { tick } else { tick + 10 };
        for (tick, o) in &out {
            let (seq, tail) = (o.seq as usize, *tick == gt.len() - 10);
            if seq >= 60 - hop && seq < 70 || tail {
                // The gap's records, and the frames that waited when it reset the ring, come
                // out with the frame after it; the tail at finish.
                continue;
            }
            // The first frame of each run of the ring is solved at its own tick; every later
            // frame waits at most hop - 1.
            let waited = fed(*tick) - seq;
            assert!(waited < hop, "hop {hop}: seq {seq} waited {waited} ticks");
            if hop == 1 {
                assert_eq!(waited, 0, "seq {seq}");
            }
            if seq == 0 || seq == 70 {
                assert_eq!(waited, 0, "hop {hop}: the ring's first frame, seq {seq}");
            }
        }
        // Prepadded segments are solved like any other: the records are the truth's walk.
        let pa = {
            let valid: Vec<_> = out
                .iter()
                .filter(|(_, o)| o.status == TrackStatus::Tracked)
                .collect();
            let pred: Vec<_> = valid.iter().map(|(_, o)| o.joints_world).collect();
            let truth: Vec<_> = valid
                .iter()
                .map(|(_, o)| gt[o.seq as usize].joints_world)
                .collect();
            metrics::pa_mpjpe(&pred, &truth).unwrap() * 1e3
        };
        assert!(pa < 150.0, "hop {hop}: PA-MPJPE {pa:.1} mm");
    }
}

#[test]
fn same_inputs_same_bits_and_another_seed_differs() {
    let gt = long_truth(150);
    let fate = |s: u64| if s == 40 { Fate::Dropped } else { Fate::Good };
    let a = drive(&Config::DEFAULT, &gt, ScriptedCamera::plain(&gt), 3, fate);
    let b = drive(&Config::DEFAULT, &gt, ScriptedCamera::plain(&gt), 3, fate);
    let bits = |v: &[(usize, PoseRecord)]| -> Vec<u32> {
        v.iter()
            .flat_map(|(_, o)| o.joints_world.into_iter().flatten().map(f32::to_bits))
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    let c = drive(&Config::DEFAULT, &gt, ScriptedCamera::plain(&gt), 4, fate);
    assert_ne!(bits(&a), bits(&c));
}

/// PA-MPJPE (mm) of each variant's records against the truth, over the valid frames.
fn pa_mm(variant: Variant, gt: &[egopose::hal::recording::GroundTruth]) -> (f64, f64) {
    let cfg = Config {
        variant,
        ..Config::DEFAULT
    };
    let out = drive(&cfg, gt, ScriptedCamera::plain(gt), 1, |_| Fate::Good);
    let pred: Vec<_> = out.iter().map(|(_, o)| o.joints_world).collect();
    let truth: Vec<_> = gt.iter().map(|g| g.joints_world).collect();
    assert!(out.iter().all(|(_, o)| o.status == TrackStatus::Tracked));
    let pa = metrics::pa_mpjpe(&pred, &truth).unwrap() * 1e3;
    let jit = metrics::jitter(&pred, 0.04).unwrap().mean().unwrap();
    (pa, jit)
}

#[test]
fn each_variant_improves_on_raw_the_way_its_row_says() {
    let gt = walk_truth();
    let (raw, raw_j) = pa_mm(Variant::Raw, &gt);
    let (smooth, smooth_j) = pa_mm(Variant::Smooth, &gt);
    let (no_local, _) = pa_mm(Variant::NoLocal, &gt);
    let (no_global, _) = pa_mm(Variant::NoGlobal, &gt);
    let (full, full_j) = pa_mm(Variant::Full, &gt);
    println!(
        "PA-MPJPE mm: raw {raw:.1}, smooth {smooth:.1}, no-local {no_local:.1}, no-global {no_global:.1}, full {full:.1}; jitter raw {raw_j:.1} smooth {smooth_j:.1} full {full_j:.1}"
    );
    // The noisy detector is calibrated to ~100 mm on the validation clips; the walk is easier.
    assert!((50.0..150.0).contains(&raw), "raw {raw}");
    assert!(smooth < raw && smooth_j < raw_j);
    assert!(no_global < raw && full < raw, "local solve must help");
    assert!(full_j < raw_j);
}

/// The true camera whose position runs away like a diverged monocular scale (`p · (1 + 4 t²)`,
/// tens of metres per frame within seconds).
struct RunawayCamera(ScriptedCamera);

impl egopose::pipeline::CameraTracker for RunawayCamera {
    fn push_imu(&mut self, _: &egopose::hal::ImuSample) {}
    fn push_vo(&mut self, _: &egopose::hal::VoPose) {}
    fn camera_at(&self, t_ns: i64) -> Option<egopose::pipeline::CameraFix> {
        let mut c = self.0.camera_at(t_ns)?;
        let t = t_ns as f32 * 1e-9;
        for v in c.p_world_cam.iter_mut() {
            *v *= 1.0 + 4.0 * t * t + 100.0 * t;
        }
        Some(c)
    }
}

/// A camera path no head can make skips the global solve: the full method then emits exactly
/// the lifted local solve (the no-global row), while on the true camera it does not.
#[test]
fn an_implausible_camera_path_skips_the_global_solve() {
    let gt = walk_truth();
    let run = |variant: Variant, runaway: bool| -> Vec<[[f32; 3]; 15]> {
        let cfg = Config {
            variant,
            ..Config::DEFAULT
        };
        let cam = ScriptedCamera::plain(&gt);
        let out = if runaway {
            drive(&cfg, &gt, RunawayCamera(cam), 1, |_| Fate::Good)
        } else {
            drive(&cfg, &gt, cam, 1, |_| Fate::Good)
        };
        out.iter().map(|(_, o)| o.joints_world).collect()
    };
    let (full, no_global) = (run(Variant::Full, true), run(Variant::NoGlobal, true));
    assert_eq!(full.len(), gt.len());
    assert_eq!(
        full, no_global,
        "runaway camera: the global solve must be skipped"
    );
    let (full, no_global) = (run(Variant::Full, false), run(Variant::NoGlobal, false));
    assert_ne!(full, no_global, "true camera: the global solve runs");
}

/// A model with a calibration: the noisy detector's output, `map` as its confidence map.
struct Calibrated<M> {
    inner: M,
    map: ConfidenceMap,
}

impl<M: LocalModel> LocalModel for Calibrated<M> {
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        self.inner.infer(frame, out)
    }
    fn confidence_map(&self) -> Option<&ConfidenceMap> {
        Some(&self.map)
    }
}

#[test]
fn records_carry_the_models_calibrated_confidence_and_nothing_else_changes() {
    let gt = long_truth(120);
    let fate = |s: u64| if s == 30 { Fate::Dropped } else { Fate::Good };
    // A steep map, a different one per joint: joint j maps raw x to (x^2 + j/100) / 1.2.
    let table: [[f32; KNOTS]; J] = core::array::from_fn(|j| {
        core::array::from_fn(|k| {
            let x = k as f32 / (KNOTS - 1) as f32;
            (x * x + j as f32 / 100.0) / 1.2
        })
    });
    let map = ConfidenceMap::new(table).unwrap();
    let raw = drive(&Config::DEFAULT, &gt, ScriptedCamera::plain(&gt), 5, fate);
    let det = noisy_detector(&gt, 5, |_| true);
    let cal = drive_model(
        &Config::DEFAULT,
        &gt,
        ScriptedCamera::plain(&gt),
        Calibrated { inner: det, map },
        fate,
    );
    assert_eq!(raw.len(), cal.len());
    let mut tracked = 0;
    for ((_, r), (_, c)) in raw.iter().zip(&cal) {
        assert_eq!(
            (r.seq, r.status, r.joints_world),
            (c.seq, c.status, c.joints_world)
        );
        for j in 0..J {
            let want = if matches!(r.status, TrackStatus::Invalid(_)) {
                0.0
            } else {
                map.apply(j, r.confidence[j])
            };
            assert!(
                (c.confidence[j] - want).abs() < 1e-6,
                "seq {} joint {j}",
                r.seq
            );
        }
        if r.status == TrackStatus::Tracked {
            tracked += 1;
            // The map moved the values (a test that could not fail would not).
            assert!(
                r.confidence
                    .iter()
                    .zip(&c.confidence)
                    .any(|(a, b)| (a - b).abs() > 0.01)
            );
        }
    }
    assert!(tracked > 80, "{tracked} tracked records");
}

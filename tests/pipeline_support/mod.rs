//! Shared by the pipeline tests: the bundled walk as per-frame ground truth, a scripted camera
//! tracker, and a driver that records at which tick each record came out.
#![allow(dead_code)]

use egopose::camera::Calibration;
use egopose::hal::recording::GroundTruth;
use egopose::hal::{Frame, ImuSample, PixelFormat, PoseRecord, VoPose};
use egopose::local::{INPUT_SIDE, LocalModel};
use egopose::pipeline::{
    CameraFix, CameraHealth, CameraTracker, Config, Inputs, Pipeline, heatmap_ring,
};
use egopose::tools::mocap::{ImportOptions, import_path};
use egopose::tools::sim::detector::{NoisyConfig, NoisyDetector};
use egopose::tools::truth::{JointTruth, TruthCamera, camera_frame_truth};
use std::path::Path;

/// Frame period of the tests, ns (25 fps).
pub const DT_NS: i64 = 40_000_000;

/// The bundled CMU 131_01 walk at 25 fps as ground truth records (seq = frame index).
pub fn walk_truth() -> Vec<GroundTruth> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mocap/cmu_131_01_bvh11.bvh");
    let clip = import_path(&path, &ImportOptions::default()).expect("bundled clip imports");
    clip.frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let q = f.t_world_cam.rotation.as_quat();
            let p = f.t_world_cam.translation.as_vec3();
            GroundTruth {
                seq: i as u64,
                t_ns: i as i64 * DT_NS,
                joints_world: f.joints_world,
                p_world_cam: p.to_array(),
                q_world_cam: q.to_array(),
            }
        })
        .collect()
}

/// `n` frames of truth: the walk played forward and backward (so it has no jump), seq and time
/// renumbered.
pub fn long_truth(n: usize) -> Vec<GroundTruth> {
    let w = walk_truth();
    let period = 2 * (w.len() - 1);
    (0..n)
        .map(|i| {
            let k = i % period;
            let src = if k < w.len() { k } else { period - k };
            GroundTruth {
                seq: i as u64,
                t_ns: i as i64 * DT_NS,
                ..w[src]
            }
        })
        .collect()
}

/// The true camera with a script: nothing before `none_until_ns`, coasting inside `coast_ns`,
/// lost inside `lost_ns`.
pub struct ScriptedCamera {
    pub truth: TruthCamera,
    pub none_until_ns: i64,
    pub coast_ns: (i64, i64),
    pub lost_ns: (i64, i64),
}

impl ScriptedCamera {
    pub fn plain(gt: &[GroundTruth]) -> ScriptedCamera {
        ScriptedCamera {
            truth: TruthCamera::new(gt),
            none_until_ns: i64::MIN,
            coast_ns: (0, 0),
            lost_ns: (0, 0),
        }
    }
}

impl CameraTracker for ScriptedCamera {
    fn push_imu(&mut self, _: &ImuSample) {}
    fn push_vo(&mut self, _: &VoPose) {}
    fn camera_at(&self, t_ns: i64) -> Option<CameraFix> {
        if t_ns < self.none_until_ns {
            return None;
        }
        let mut c = self.truth.camera_at(t_ns)?;
        if (self.coast_ns.0..self.coast_ns.1).contains(&t_ns) {
            c.health = CameraHealth::Coasting;
        }
        if (self.lost_ns.0..self.lost_ns.1).contains(&t_ns) {
            c.health = CameraHealth::Lost;
        }
        Some(c)
    }
}

/// The noisy detector (mode b, seed `seed`) that knows the truth of every frame of `gt` for
/// which `has_truth(seq)` (the others are model failures).
pub fn noisy_detector(
    gt: &[GroundTruth],
    seed: u64,
    has_truth: impl Fn(u64) -> bool,
) -> NoisyDetector {
    let calib = Calibration::default_egowholemocap();
    let truth = JointTruth::from_pairs(
        gt.iter()
            .filter(|g| has_truth(g.seq))
            .map(|g| (g.seq, camera_frame_truth(g))),
    );
    NoisyDetector::new(&calib, NoisyConfig::MO2CAP2, seed, truth)
}

/// What happens to a frame of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// Captured and fine.
    Good,
    /// Never captured (a sequence gap).
    Dropped,
    /// Captured with a wrong geometry (8 x 8).
    Bad,
    /// Captured, but the detector gets no truth for it (a model failure).
    NoTruth,
    /// Captured through a covered lens: every pixel black.
    Black,
    /// Captured with a timestamp 50 ms early, before the previous frame's (a driver's clock
    /// going backwards).
    Backwards,
}

/// Runs the pipeline over `gt` with `fate(seq)`, returning `(tick, output)` per record (the
/// tick of a frame is its index among captured frames; `finish` is one more tick).
pub fn drive<C: CameraTracker>(
    cfg: &Config,
    gt: &[GroundTruth],
    tracker: C,
    seed: u64,
    fate: impl Fn(u64) -> Fate,
) -> Vec<(usize, PoseRecord)> {
    let det = noisy_detector(gt, seed, |s| fate(s) != Fate::NoTruth);
    drive_model(cfg, gt, tracker, det, fate)
}

/// [`drive`] with any local model (`fate`'s `NoTruth` is then the model's business).
pub fn drive_model<C: CameraTracker, M: LocalModel>(
    cfg: &Config,
    gt: &[GroundTruth],
    tracker: C,
    det: M,
    fate: impl Fn(u64) -> Fate,
) -> Vec<(usize, PoseRecord)> {
    let calib = Calibration::default_egowholemocap();
    let mut ring = heatmap_ring();
    let mut pipe = Box::new(Pipeline::new(cfg, &calib, det, tracker, &mut ring));
    let px = scene_pixels();
    let black = vec![0u8; INPUT_SIDE * INPUT_SIDE];
    let s = INPUT_SIDE as u32;
    let mut out = vec![];
    let mut tick = 0;
    for g in gt {
        let f = fate(g.seq);
        if f == Fate::Dropped {
            continue;
        }
        let t_ns = if f == Fate::Backwards {
            g.t_ns - 50_000_000
        } else {
            g.t_ns
        };
        let frame = if f == Fate::Bad {
            Frame::new_checked(g.seq, g.t_ns, 8, 8, 8, PixelFormat::Grey8, &px[..64]).unwrap()
        } else if f == Fate::Black {
            Frame::new_checked(g.seq, g.t_ns, s, s, s, PixelFormat::Grey8, &black).unwrap()
        } else {
            Frame::new_checked(g.seq, t_ns, s, s, s, PixelFormat::Grey8, &px).unwrap()
        };
        let o = pipe.step(
            g.t_ns,
            &Inputs {
                frame: Some(&frame),
                ..Inputs::default()
            },
        );
        out.extend(o.iter().map(|r| (tick, r)));
        tick += 1;
    }
    let last = gt.last().map_or(0, |g| g.t_ns);
    out.extend(pipe.finish(last).iter().map(|r| (tick, r)));
    let c = pipe.counters();
    assert_eq!(c.overflowed, 0);
    assert_eq!(c.records as usize, out.len());
    out
}

/// Pixels of a frame that shows something (a gradient: the pipeline answers a frame of one
/// brightness `invalid:no_image` without asking the detector).
pub fn scene_pixels() -> Vec<u8> {
    (0..INPUT_SIDE * INPUT_SIDE)
        .map(|i| (i % INPUT_SIDE) as u8)
        .collect()
}

//! Replaying a recording through the pipeline exactly as the device runs it (std).
//!
//! The recording is the device: [`run`] takes frames from its [`FrameSource`], and for each one,
//! at `now` = the frame's time, polls the [`ImuSource`] and [`OdometrySource`] for everything
//! that had arrived by then (VO at its arrival time, so its latency is replayed), and calls
//! [`Pipeline::step`] once. IMU samples come in batches of at most [`IMU_BATCH`]; more (after a
//! long frame gap) go in extra frameless ticks first, as a device loop would drain its queue.
//! At the end of the file [`Pipeline::finish`] flushes the waiting frames.
//!
//! Also here: [`TruthCamera`], a [`CameraTracker`] that answers with the recording's
//! ground-truth camera (an oracle for isolating the pose error from the fusion's), and
//! [`camera_frame_truth`], the camera-frame joints the noisy detector is handed.

use super::{CameraHealth, CameraPose, CameraTracker, Counters, Inputs, Output, Pipeline};
use crate::hal::recording::{Recording, RecordingError};
use crate::hal::{Frame, FrameSource, GroundTruth, ImuSample, ImuSource, OdometrySource, VoPose};
use crate::local::LocalModel;
use glam::{DQuat, DVec3, Quat, Vec3};
use std::time::Instant;

/// Most IMU samples handed over in one tick.
pub const IMU_BATCH: usize = 64;
/// Most VO poses handed over in one tick.
pub const VO_BATCH: usize = 8;

/// What a replay produced.
#[derive(Clone, Debug, Default)]
pub struct ReplayResult {
    /// Every record, in emission (= sequence) order.
    pub records: Vec<Output>,
    /// The pipeline's tally at the end.
    pub counters: Counters,
    /// Frames read from the file.
    pub frames: usize,
    /// Wall time of each frame tick (`step` with a frame), ns.
    pub step_ns: Vec<u64>,
    /// Wall time of the whole replay, seconds.
    pub wall_s: f64,
}

/// Replays `rec` through `pipe` (module doc). `before` is called with the model and each frame
/// just before its tick (the noisy detector takes its truth there); `progress` after each frame
/// with the number of frames done.
pub fn run<M: LocalModel, C: CameraTracker>(
    rec: &Recording,
    pipe: &mut Pipeline<'_, M, C>,
    mut before: impl FnMut(&mut M, &Frame<'_>),
    mut progress: impl FnMut(usize),
) -> Result<ReplayResult, RecordingError> {
    let mut src = rec.replay();
    let mut res = ReplayResult {
        records: Vec::with_capacity(rec.frame_count() + 16),
        step_ns: Vec::with_capacity(rec.frame_count()),
        ..ReplayResult::default()
    };
    let started = Instant::now();
    let mut last_now = i64::MIN;
    loop {
        let mut tick_err = None;
        let got = src.frames.next_frame(|frame| {
            let now = frame.t_ns.max(last_now);
            last_now = now;
            let mut imu: heapless::Vec<ImuSample, IMU_BATCH> = heapless::Vec::new();
            let mut vo: heapless::Vec<VoPose, VO_BATCH> = heapless::Vec::new();
            loop {
                let (mut more_imu, mut more_vo) = (false, false);
                imu.clear();
                vo.clear();
                while !imu.is_full() {
                    match src.imu.poll_imu(now) {
                        Ok(Some(s)) => imu.push(s).expect("checked not full"),
                        Ok(None) => break,
                        Err(e) => {
                            tick_err = Some(e);
                            break;
                        }
                    }
                }
                more_imu |= imu.is_full();
                while !vo.is_full() {
                    match src.vo.poll_vo(now) {
                        Ok(Some(v)) => vo.push(v).expect("checked not full"),
                        Ok(None) => break,
                        Err(e) => {
                            tick_err = Some(e);
                            break;
                        }
                    }
                }
                more_vo |= vo.is_full();
                if !(more_imu || more_vo) || tick_err.is_some() {
                    break;
                }
                // A backlog: hand it over in a frameless tick, then keep draining.
                let o = pipe.step(
                    now,
                    &Inputs {
                        frame: None,
                        imu: &imu,
                        vo: &vo,
                    },
                );
                res.records.extend(o.iter());
            }
            before(pipe.model_mut(), frame);
            let t0 = Instant::now();
            let o = pipe.step(
                now,
                &Inputs {
                    frame: Some(frame),
                    imu: &imu,
                    vo: &vo,
                },
            );
            res.step_ns.push(t0.elapsed().as_nanos() as u64);
            res.records.extend(o.iter());
        });
        if let Some(e) = tick_err {
            return Err(e);
        }
        match got {
            Ok(Some(())) => {
                res.frames += 1;
                progress(res.frames);
            }
            Ok(None) => break,
            Err(e) => return Err(e),
        }
    }
    let o = pipe.finish(last_now);
    res.records.extend(o.iter());
    res.counters = *pipe.counters();
    res.wall_s = started.elapsed().as_secs_f64();
    Ok(res)
}

/// The camera-frame joints of a ground-truth record (`p_cam = T_cam_world · p_world`).
pub fn camera_frame_truth(gt: &GroundTruth) -> [[f32; 3]; crate::local::J] {
    let q = gt.q_world_cam.map(|v| v as f64);
    let p = gt.p_world_cam.map(|v| v as f64);
    crate::prior::window::camera_frame_joints(
        &gt.joints_world,
        DQuat::from_xyzw(q[0], q[1], q[2], q[3]).normalize(),
        DVec3::from_array(p),
    )
}

/// The recording's ground truth, indexed by frame sequence number.
#[derive(Clone, Debug)]
pub struct TruthIndex {
    gt: Vec<GroundTruth>,
}

impl TruthIndex {
    /// Indexes `gt` (sorted by `seq` here).
    pub fn new(gt: &[GroundTruth]) -> TruthIndex {
        let mut gt = gt.to_vec();
        gt.sort_by_key(|g| g.seq);
        TruthIndex { gt }
    }

    /// The truth of frame `seq`.
    pub fn get(&self, seq: u64) -> Option<&GroundTruth> {
        self.gt
            .binary_search_by_key(&seq, |g| g.seq)
            .ok()
            .map(|i| &self.gt[i])
    }

    /// All records, by `seq`.
    pub fn all(&self) -> &[GroundTruth] {
        &self.gt
    }
}

/// A [`CameraTracker`] that knows the true camera: the recording's ground-truth poses,
/// interpolated (linear position, spherical orientation) between frames; `None` outside them.
/// IMU and VO are ignored. An oracle for evaluation, not a device component.
#[derive(Clone, Debug)]
pub struct TruthCamera {
    /// Ground truth sorted by time.
    gt: Vec<GroundTruth>,
}

impl TruthCamera {
    /// The oracle over `gt`.
    pub fn new(gt: &[GroundTruth]) -> TruthCamera {
        let mut gt = gt.to_vec();
        gt.sort_by_key(|g| g.t_ns);
        TruthCamera { gt }
    }
}

impl CameraTracker for TruthCamera {
    fn push_imu(&mut self, _: &ImuSample) {}
    fn push_vo(&mut self, _: &VoPose) {}
    fn camera_at(&self, t_ns: i64) -> Option<CameraPose> {
        let i = self.gt.partition_point(|g| g.t_ns < t_ns);
        let pose = |g: &GroundTruth| (Vec3::from(g.p_world_cam), Quat::from_array(g.q_world_cam));
        let (p, q) = match (i.checked_sub(1).map(|k| &self.gt[k]), self.gt.get(i)) {
            (_, Some(b)) if b.t_ns == t_ns => pose(b),
            (Some(a), Some(b)) => {
                let s = ((t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64) as f32;
                let (pa, qa) = pose(a);
                let (pb, qb) = pose(b);
                (pa.lerp(pb, s), qa.normalize().slerp(qb.normalize(), s))
            }
            _ => return None,
        };
        Some(CameraPose {
            t_ns,
            p_world_cam: p.to_array(),
            q_world_cam: q.normalize().to_array(),
            health: CameraHealth::Tracking,
        })
    }
}

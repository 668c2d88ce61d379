//! The ground truth of simulated recordings, as the tools plug it into the device's loop through
//! the core's own traits: [`TruthCamera`] is a [`CameraTracker`] (an oracle camera, to isolate
//! the pose error from the fusion's), and [`JointTruth`] is what the noisy detector of
//! evaluation mode (b) ([`crate::tools::sim::detector::NoisyDetector`], a
//! [`crate::local::LocalModel`]) synthesises its output from. The pipeline never sees either
//! kind of truth.

use crate::hal::recording::GroundTruth;
use crate::hal::{ImuSample, VoPose};
use crate::local::J;
use crate::pipeline::{CameraFix, CameraHealth, CameraTracker};
use glam::{DQuat, DVec3, Quat, Vec3};

/// The camera-frame joints of a ground-truth record (`p_cam = T_cam_world · p_world`).
pub fn camera_frame_truth(gt: &GroundTruth) -> [[f32; 3]; J] {
    let q = gt.q_world_cam.map(|v| v as f64);
    let p = gt.p_world_cam.map(|v| v as f64);
    crate::prior::window::camera_frame_joints(
        &gt.joints_world,
        DQuat::from_xyzw(q[0], q[1], q[2], q[3]).normalize(),
        DVec3::from_array(p),
    )
}

/// Camera-frame joints by frame sequence number: what a detector would see, if it were perfect.
/// Made once at start-up; a lookup is a binary search (no heap).
#[derive(Clone, Debug, Default)]
pub struct JointTruth {
    by_seq: Vec<(u64, [[f32; 3]; J])>,
}

impl JointTruth {
    /// The camera-frame joints of every record of `gt` (a recording's ground truth).
    pub fn from_ground_truth(gt: &[GroundTruth]) -> JointTruth {
        Self::from_pairs(gt.iter().map(|g| (g.seq, camera_frame_truth(g))))
    }

    /// From `(seq, camera-frame joints)` pairs, any order; a repeated `seq` keeps the last.
    pub fn from_pairs(pairs: impl IntoIterator<Item = (u64, [[f32; 3]; J])>) -> JointTruth {
        let mut by_seq: Vec<_> = pairs.into_iter().collect();
        by_seq.reverse();
        by_seq.sort_by_key(|(s, _)| *s);
        by_seq.dedup_by_key(|(s, _)| *s);
        JointTruth { by_seq }
    }

    /// The joints of frame `seq`.
    pub fn get(&self, seq: u64) -> Option<&[[f32; 3]; J]> {
        self.by_seq
            .binary_search_by_key(&seq, |(s, _)| *s)
            .ok()
            .map(|i| &self.by_seq[i].1)
    }

    /// Frames known.
    pub fn len(&self) -> usize {
        self.by_seq.len()
    }

    /// `true` when no frame is known.
    pub fn is_empty(&self) -> bool {
        self.by_seq.is_empty()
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
    fn camera_at(&self, t_ns: i64) -> Option<CameraFix> {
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
        Some(CameraFix {
            t_ns,
            p_world_cam: p.to_array(),
            q_world_cam: q.normalize().to_array(),
            health: CameraHealth::Tracking,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_truth_looks_up_by_seq_and_keeps_the_last_of_a_repeat() {
        let j = |x: f32| [[x, 0.0, 1.0]; J];
        let t = JointTruth::from_pairs([(5, j(5.0)), (1, j(1.0)), (5, j(6.0))]);
        assert_eq!(t.len(), 2);
        assert_eq!(t.get(5).unwrap()[0][0], 6.0);
        assert_eq!(t.get(1).unwrap()[0][0], 1.0);
        assert!(t.get(2).is_none());
    }
}

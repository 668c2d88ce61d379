//! Evaluation of the filter over recorded or simulated streams (std): the causal replay, the
//! yaw-and-translation alignment (never scale: the metric scale is what the filter must find)
//! and the scale error against the VO's best-fit scale.
use crate::fusion::{CameraEstimate, Fusion, FusionConfig, FusionCounters};
use crate::geometry::{Align, umeyama};
use crate::hal::{ImuSample, VoPose, VoState};
use glam::{DQuat, DVec3};

/// Replays IMU samples and VO poses in arrival order (IMU at its `t_ns`, VO at its given
/// arrival time; IMU first on a tie) and asks for the camera at each of `frames_t_ns` once the
/// stream has reached `t + query_delay_ns` (what a pipeline that waits for the frame's VO pose
/// would see). `vo` holds `(arrival_ns, pose)` in arrival order.
pub fn replay(
    cfg: &FusionConfig,
    imu: &[ImuSample],
    vo: &[(i64, VoPose)],
    frames_t_ns: &[i64],
    query_delay_ns: i64,
) -> (Vec<Option<CameraEstimate>>, FusionCounters) {
    let mut f = Fusion::new(cfg);
    let mut out = Vec::with_capacity(frames_t_ns.len());
    let (mut i, mut j) = (0usize, 0usize);
    loop {
        let t_imu = imu.get(i).map(|s| s.t_ns);
        let t_vo = vo.get(j).map(|v| v.0);
        let now = match (t_imu, t_vo) {
            (None, None) => break,
            (Some(a), None) => a,
            (None, Some(b)) => b,
            (Some(a), Some(b)) => a.min(b),
        };
        while out.len() < frames_t_ns.len() && frames_t_ns[out.len()] + query_delay_ns < now {
            out.push(f.camera_at(frames_t_ns[out.len()]));
        }
        if t_imu == Some(now) {
            f.push_imu(&imu[i]);
            i += 1;
        } else {
            f.push_vo(&vo[j].1);
            j += 1;
        }
    }
    while out.len() < frames_t_ns.len() {
        out.push(f.camera_at(frames_t_ns[out.len()]));
    }
    (out, f.counters())
}

/// `p -> Rz(yaw) p + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawTranslation {
    /// Rotation about world z, rad.
    pub yaw_rad: f64,
    /// Translation, m.
    pub translation: DVec3,
}

impl YawTranslation {
    /// Applies the transform.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        DQuat::from_rotation_z(self.yaw_rad) * p + self.translation
    }
}

/// The yaw and translation minimising `sum |gt_i - (Rz p_i + t)|^2` (closed form: centre both
/// sets, the yaw from the horizontal cross-covariance). `None` for fewer than two pairs.
pub fn align_yaw_translation(est: &[DVec3], gt: &[DVec3]) -> Option<YawTranslation> {
    if est.len() != gt.len() || est.len() < 2 {
        return None;
    }
    let n = est.len() as f64;
    let ce = est.iter().copied().sum::<DVec3>() / n;
    let cg = gt.iter().copied().sum::<DVec3>() / n;
    let (mut sc, mut ss) = (0.0, 0.0);
    for (e, g) in est.iter().zip(gt) {
        let (a, b) = (*e - ce, *g - cg);
        sc += a.x * b.x + a.y * b.y;
        ss += a.x * b.y - a.y * b.x;
    }
    let yaw = ss.atan2(sc);
    let t = cg - DQuat::from_rotation_z(yaw) * ce;
    Some(YawTranslation {
        yaw_rad: yaw,
        translation: t,
    })
}

/// Trajectory error after the yaw-and-translation alignment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryError {
    /// Frames compared (those with an estimate).
    pub frames: usize,
    /// RMS position error, m.
    pub rms_m: f64,
    /// Largest position error, m.
    pub max_m: f64,
    /// Ground-truth path length over the compared frames, m.
    pub path_m: f64,
    /// `rms_m / path_m` in percent.
    pub rms_percent: f64,
    /// The alignment used.
    pub align: YawTranslation,
}

/// The error of `est` against `gt` (same length, one per frame; frames without an estimate
/// are skipped).
pub fn trajectory_error(est: &[Option<DVec3>], gt: &[DVec3]) -> Option<TrajectoryError> {
    let (e, g): (Vec<DVec3>, Vec<DVec3>) = est
        .iter()
        .zip(gt)
        .filter_map(|(e, g)| e.map(|e| (e, *g)))
        .unzip();
    let align = align_yaw_translation(&e, &g)?;
    let (mut sum2, mut max) = (0.0f64, 0.0f64);
    for (a, b) in e.iter().zip(&g) {
        let d = (align.apply(*a) - *b).length();
        sum2 += d * d;
        max = max.max(d);
    }
    let path: f64 = g.windows(2).map(|w| (w[1] - w[0]).length()).sum();
    let rms = (sum2 / e.len() as f64).sqrt();
    Some(TrajectoryError {
        frames: e.len(),
        rms_m: rms,
        max_m: max,
        path_m: path,
        rms_percent: 100.0 * rms / path.max(1e-9),
        align,
    })
}

/// The best-fit scale (metres per map unit) of each VO map: a similarity from the map's
/// tracked positions to the true camera positions at the same image times. `gt_at(t_ns)` gives
/// the true camera position at an image time. Maps with fewer than 3 tracked poses or no
/// spread are left out. Sorted by map id.
pub fn vo_map_scales(vo: &[VoPose], gt_at: impl Fn(i64) -> Option<DVec3>) -> Vec<(u32, f64)> {
    let mut ids: Vec<u32> = vo.iter().map(|v| v.map_id).collect();
    ids.sort_unstable();
    ids.dedup();
    let mut out = Vec::new();
    for id in ids {
        let (src, dst): (Vec<DVec3>, Vec<DVec3>) = vo
            .iter()
            .filter(|v| v.map_id == id && v.state == VoState::Tracking)
            .filter_map(|v| {
                let p = v.p_map_cam;
                gt_at(v.t_ns).map(|g| (DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64), g))
            })
            .unzip();
        if let Ok(s) = umeyama(&src, &dst, Align::Similarity) {
            out.push((id, s.scale));
        }
    }
    out
}

/// Relative scale error of an estimate, `scale / truth - 1`, against the per-map truths.
pub fn scale_error(est: &CameraEstimate, truths: &[(u32, f64)]) -> Option<f64> {
    let id = est.map_id?;
    let (_, s) = truths.iter().find(|(m, _)| *m == id)?;
    Some(est.scale as f64 / s - 1.0)
}

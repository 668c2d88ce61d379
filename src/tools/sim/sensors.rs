//! The sensor side of a simulated session: the trajectory of a clip, its IMU stream, its VO
//! stream, the frame times and the ground-truth camera pose at each frame, all from one seed.
//!
//! ## Clocks
//! The trajectory's time `t_s` runs from the clip's first frame. The device clock (`t_ns`) is
//! `t0_ns + round((t_s - start) * 1e9)` ([`SensorConfig::t0_ns`]). Frame `k` is at
//! `start + k / frame_fps`; its ground truth is [`Trajectory::pose_at`] there (the same spline
//! the IMU and VO are sampled from, see [`super::trajectory`]).
//!
//! ## Seeds
//! Every random stream is a ChaCha8 generator keyed by the session seed, on its own ChaCha
//! *stream* (the 64-bit stream id of the cipher): [`STREAM_IMU`], [`STREAM_VO`]. The streams are
//! independent of one another, and turning one sensor's noise up or off leaves the other's
//! draws unchanged. Other parts of the simulator take other ids ([`stream_rng`]).
use super::imu::{self, ImuConfig, ImuStream};
use super::trajectory::{Trajectory, TrajectoryError};
use super::vo::{self, VoConfig, VoMeasurement};
use crate::hal::recording::GroundTruth;
use crate::skeleton::NUM_JOINTS;
use crate::tools::mocap::Clip;
use crate::tools::mocap::rig::RigidPose;
use glam::DVec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// ChaCha stream id of the IMU noise.
pub const STREAM_IMU: u64 = 1;
/// ChaCha stream id of the VO model.
pub const STREAM_VO: u64 = 2;

/// The generator of one random stream of a session: ChaCha8 keyed by `seed`
/// (`seed_from_u64`), on cipher stream `stream`.
pub fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Why a sensor simulation cannot run.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorError {
    /// What was wrong, naming the clip or the configuration field.
    pub message: String,
}

impl core::fmt::Display for SensorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for SensorError {}

impl From<TrajectoryError> for SensorError {
    fn from(e: TrajectoryError) -> Self {
        SensorError {
            message: e.to_string(),
        }
    }
}

/// Configuration of the sensors of a session.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorConfig {
    /// The IMU model.
    pub imu: ImuConfig,
    /// The VO model.
    pub vo: VoConfig,
    /// Camera frame rate, fps (default 25, the motion prior's rate).
    pub frame_fps: f64,
    /// Device-clock time of the session start, ns (default 0).
    pub t0_ns: i64,
    /// Knot rate of the trajectory built from a clip, Hz (default 100).
    pub knot_hz: f64,
    /// Smoothing of the trajectory built from a clip, s; `None` (default): one source frame
    /// period, at least 10 ms (10 ms for 120 Hz mocap, 33 ms for 30 Hz clips; see
    /// [`super::trajectory`] for the measurements behind it).
    pub smoothing_s: Option<f64>,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            imu: ImuConfig::default(),
            vo: VoConfig::default(),
            frame_fps: crate::tools::mocap::DEFAULT_FPS,
            t0_ns: 0,
            knot_hz: super::trajectory::DEFAULT_KNOT_HZ,
            smoothing_s: None,
        }
    }
}

/// The default trajectory smoothing for a source captured at `source_fps`: one source frame
/// period, at least [`super::trajectory::DEFAULT_SMOOTHING_S`].
pub fn auto_smoothing_s(source_fps: f64) -> f64 {
    let floor = super::trajectory::DEFAULT_SMOOTHING_S;
    if source_fps > 0.0 && source_fps.is_finite() {
        (1.0 / source_fps).max(floor)
    } else {
        floor
    }
}

/// The clip's world joints at time `t_s`, linearly interpolated between its frames (clamped to
/// the clip). Joints move slowly compared with the camera's rotation, and the clip is imported
/// at 100 Hz or more, so linear interpolation is well within the mocap's own accuracy.
pub fn joints_world_at(clip: &Clip, t_s: f64) -> [[f32; 3]; NUM_JOINTS] {
    let f = &clip.frames;
    if f.is_empty() {
        return [[0.0; 3]; NUM_JOINTS];
    }
    let k = f.partition_point(|fr| fr.t_s <= t_s);
    if k == 0 {
        return f[0].joints_world;
    }
    if k == f.len() {
        return f[k - 1].joints_world;
    }
    let (a, b) = (&f[k - 1], &f[k]);
    let w = ((t_s - a.t_s) / (b.t_s - a.t_s)) as f32;
    core::array::from_fn(|j| {
        core::array::from_fn(|c| {
            a.joints_world[j][c] + w * (b.joints_world[j][c] - a.joints_world[j][c])
        })
    })
}

/// One camera frame's time and ground-truth camera pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameTruth {
    /// Frame index from 0 (the recording's `seq`).
    pub seq: u64,
    /// Trajectory time, s.
    pub t_s: f64,
    /// Device-clock time (mid-exposure), ns.
    pub t_ns: i64,
    /// `T_world_cam` from the trajectory.
    pub t_world_cam: RigidPose,
}

/// The simulated sensors of one session.
#[derive(Clone, Debug)]
pub struct SensorSim {
    /// The camera trajectory.
    pub trajectory: Trajectory,
    /// The configuration used.
    pub config: SensorConfig,
    /// The IMU samples (time order) and their true biases.
    pub imu: ImuStream,
    /// The VO outputs, one per frame, in image-time order (delivery times are non-decreasing).
    pub vo: Vec<VoMeasurement>,
    /// Frame times and ground-truth camera poses.
    pub frames: Vec<FrameTruth>,
}

impl SensorSim {
    /// Simulates the sensors over a clip. Import the clip at its source rate (or at 100-120 Hz);
    /// the trajectory's knots and smoothing are [`SensorConfig::knot_hz`] and
    /// [`SensorConfig::smoothing_s`], and the clip's rate does not set the camera's.
    pub fn new(clip: &Clip, config: &SensorConfig, seed: u64) -> Result<SensorSim, SensorError> {
        let sigma = config
            .smoothing_s
            .unwrap_or_else(|| auto_smoothing_s(clip.source_fps));
        let traj = Trajectory::from_clip_smoothed(clip, config.knot_hz, sigma)?;
        SensorSim::from_trajectory(traj, config, seed).map_err(|e| SensorError {
            message: format!("{}: {}", clip.name, e.message),
        })
    }

    /// Simulates the sensors over a trajectory.
    pub fn from_trajectory(
        trajectory: Trajectory,
        config: &SensorConfig,
        seed: u64,
    ) -> Result<SensorSim, SensorError> {
        let bad = |m: String| SensorError { message: m };
        config.imu.validate().map_err(bad)?;
        config.vo.validate().map_err(bad)?;
        if !(config.frame_fps > 0.0 && config.frame_fps.is_finite()) {
            return Err(bad(format!(
                "frame_fps {} is not positive",
                config.frame_fps
            )));
        }
        let start = trajectory.start_s();
        let n_frames = (trajectory.duration_s() * config.frame_fps + 1e-9).floor() as u64 + 1;
        let frames: Vec<FrameTruth> = (0..n_frames)
            .map(|k| {
                let rel = k as f64 / config.frame_fps;
                FrameTruth {
                    seq: k,
                    t_s: start + rel,
                    t_ns: config.t0_ns + (rel * 1e9).round() as i64,
                    t_world_cam: trajectory.rigid_pose_at(start + rel),
                }
            })
            .collect();
        let imu = imu::simulate(
            &trajectory,
            &config.imu,
            config.t0_ns,
            stream_rng(seed, STREAM_IMU),
        );
        let times: Vec<(f64, i64)> = frames.iter().map(|f| (f.t_s, f.t_ns)).collect();
        let vo = vo::simulate(&trajectory, &config.vo, &times, stream_rng(seed, STREAM_VO));
        Ok(SensorSim {
            trajectory,
            config: *config,
            imu,
            vo,
            frames,
        })
    }

    /// Device-clock time of trajectory time `t_s`, ns.
    pub fn t_ns_at(&self, t_s: f64) -> i64 {
        self.config.t0_ns + ((t_s - self.trajectory.start_s()) * 1e9).round() as i64
    }

    /// Trajectory time of device-clock time `t_ns`, s.
    pub fn t_s_at(&self, t_ns: i64) -> f64 {
        self.trajectory.start_s() + (t_ns - self.config.t0_ns) as f64 * 1e-9
    }

    /// The ground-truth camera pose `T_world_cam` at device time `t_ns`.
    pub fn ground_truth_at(&self, t_ns: i64) -> RigidPose {
        self.trajectory.rigid_pose_at(self.t_s_at(t_ns))
    }

    /// The ground-truth record of frame `seq`: the camera from the trajectory, the joints
    /// interpolated from `clip` at the frame time ([`joints_world_at`]). `None` past the last
    /// frame.
    pub fn ground_truth(&self, clip: &Clip, seq: u64) -> Option<GroundTruth> {
        let f = self.frames.get(seq as usize)?;
        let p = f.t_world_cam;
        Some(GroundTruth {
            seq: f.seq,
            t_ns: f.t_ns,
            joints_world: joints_world_at(clip, f.t_s),
            p_world_cam: p.translation.as_vec3().to_array(),
            q_world_cam: p.rotation.as_quat().to_array(),
        })
    }

    /// The joints of `clip` at frame `seq`, in the frame's camera (`T_cam_world` from the
    /// trajectory): what the renderer should draw and label. `None` past the last frame.
    pub fn joints_cam(&self, clip: &Clip, seq: u64) -> Option<[[f32; 3]; NUM_JOINTS]> {
        let f = self.frames.get(seq as usize)?;
        let t_cam_world = f.t_world_cam.inverse();
        Some(joints_world_at(clip, f.t_s).map(|j| {
            let p = DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64);
            t_cam_world.apply(p).as_vec3().to_array()
        }))
    }

    /// The VO outputs in delivery order, as the pipeline would receive them: pairs of
    /// (delivery time, pose). Same order as [`SensorSim::vo`] (delivery times never decrease).
    pub fn vo_deliveries(&self) -> impl Iterator<Item = (i64, &crate::hal::VoPose)> {
        self.vo.iter().map(|m| (m.delivered_ns, &m.pose))
    }
}

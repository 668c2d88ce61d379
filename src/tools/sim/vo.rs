//! Monocular visual odometry as the pipeline would receive it: camera poses at frame rate in
//! the VO's own map, with an unknown scale, a drifting frame, pose noise, latency and tracking
//! loss with resets. Sampled from the same [`Trajectory`] as the IMU and the ground truth.
//!
//! ## The map frame (what a monocular VO can know)
//! A monocular VO fixes its map when it initialises: ORB-SLAM and DSO put the origin and axes
//! at the first keyframe's camera and normalise the scene depth, so the map is the world up to
//! an arbitrary *similarity*. The simulator does the same: at (re)initialisation at time `t_a`,
//! `T_map_cam(t_a) = identity`, i.e. `p_map = s R_world_cam(t_a)^T (p_world - p_world_cam(t_a))`,
//! with a scale `s` (map units per metre) drawn log-uniformly from
//! [`VoConfig::scale_range`]. The map's origin and yaw are therefore wherever the head was, and
//! its gravity direction is the camera's at that instant (about +z_cam tilted by the head
//! pitch): gravity is *not* known to the VO; the fusion must find it from the IMU.
//!
//! ## Drift
//! Between consecutive tracked frames the VO's idea of the world slips by a small rigid motion
//! `D`, accumulated (a random walk, as odometry errors add up), so the VO reports
//! `T_map_cam = S_map_world * D * T_world_cam`:
//! - **yaw**: a rotation about the world vertical through the camera's (drifted) position, with
//!   standard deviation [`VoConfig::yaw_walk_rad_per_sqrt_s`] `* sqrt(dt)` per step. About the
//!   camera, not the world origin, so a yaw error bends the path from here on (as in odometry)
//!   instead of swinging the whole map about a far-away point;
//! - **position**: a step `e * dl` for a path step of length `dl`, where the drift rate `e`
//!   (metres of error per metre travelled, a 3-vector in the world) is a random process *over
//!   distance*: Ornstein-Uhlenbeck with stationary standard deviation
//!   [`VoConfig::position_drift_rate`] per axis and correlation length
//!   [`VoConfig::position_drift_corr_m`], drawn afresh at each (re)initialisation. So the
//!   position error grows like `rate * L` over paths shorter than the correlation length (the
//!   "1 % of distance" of VO benchmarks), like `rate * sqrt(2 corr L)` beyond, not at all when
//!   the camera is still, and it is smooth from frame to frame (a white step per frame would
//!   make the VO's frame-to-frame motion far noisier than a real VO's). Per axis, after a path
//!   `L`: `Var = 2 rate^2 corr^2 (L / corr - 1 + exp(-L / corr))`.
//!
//! Scale drift, roll/pitch drift and loop closure are not modelled (documented limits).
//!
//! ## Noise, latency, loss
//! - per-frame pose noise (white, on top of the drift): position
//!   [`VoConfig::position_noise_m`] per axis (metres, scaled into the map), rotation
//!   [`VoConfig::rotation_noise_rad`] per axis, a right perturbation in the camera frame;
//! - latency: the pose for the image at `t` is *delivered* at `t + latency + U(0, jitter)`
//!   ([`VoMeasurement::delivered_ns`], kept non-decreasing); `VoPose::t_ns` is the image time;
//! - start-up: the first map exists only after [`VoConfig::init_s`] of the session; frames
//!   before it are `Lost` (pose fields zero, identity quaternion);
//! - tracking loss: a Poisson process with mean interval [`VoConfig::loss_mean_interval_s`]
//!   (`None` turns it off) counted from each (re)initialisation; a loss lasts a uniform time in
//!   [`VoConfig::loss_duration_s`], during which frames are `Lost` and repeat the last valid
//!   pose with the old `map_id`; the first frame after it re-initialises: `map_id + 1`, a new
//!   scale, a new anchor and zero drift (the map is not relocalised to the old one).
//!
//! Randomness: one ChaCha8 stream (see [`super::sensors::stream_rng`]), drawn in a fixed order.
use super::trajectory::{Trajectory, exp_so3};
use crate::hal::{VoPose, VoState};
use glam::{DQuat, DVec3};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, Exp, StandardNormal};

/// The visual-odometry model (defaults documented in `docs/sensors.md`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoConfig {
    /// Anchor the map at the camera on (re)initialisation (true, realistic) or use the world
    /// itself as the map (false; with scale range (1, 1) an ideal, metric VO for debugging).
    pub map_from_camera: bool,
    /// Range of the map scale (map units per metre), drawn log-uniformly; default (0.5, 2).
    pub scale_range: (f64, f64),
    /// Position drift rate, m of error per m of path, stationary standard deviation per axis;
    /// default 0.01.
    pub position_drift_rate: f64,
    /// Correlation length of the drift rate, m of path; default 10.
    pub position_drift_corr_m: f64,
    /// Yaw random walk, rad per sqrt(s); default 0.2 deg/sqrt(s).
    pub yaw_walk_rad_per_sqrt_s: f64,
    /// White position noise per frame, m per axis; default 2 mm.
    pub position_noise_m: f64,
    /// White rotation noise per frame, rad per axis; default 0.1 deg.
    pub rotation_noise_rad: f64,
    /// Delivery latency, s; default 35 ms.
    pub latency_s: f64,
    /// Extra delivery delay, uniform in [0, jitter], s; default 5 ms.
    pub latency_jitter_s: f64,
    /// Time from the session start to the first map, s; default 0.5.
    pub init_s: f64,
    /// Mean time between tracking losses, s (`None`: never lost); default 60.
    pub loss_mean_interval_s: Option<f64>,
    /// Range of a loss's duration, s, uniform; default (0.5, 2).
    pub loss_duration_s: (f64, f64),
}

impl Default for VoConfig {
    fn default() -> Self {
        VoConfig {
            map_from_camera: true,
            scale_range: (0.5, 2.0),
            position_drift_rate: 0.01,
            position_drift_corr_m: 10.0,
            yaw_walk_rad_per_sqrt_s: 0.2f64.to_radians(),
            position_noise_m: 0.002,
            rotation_noise_rad: 0.1f64.to_radians(),
            latency_s: 0.035,
            latency_jitter_s: 0.005,
            init_s: 0.5,
            loss_mean_interval_s: Some(60.0),
            loss_duration_s: (0.5, 2.0),
        }
    }
}

impl VoConfig {
    /// A perfect VO: the map is the world (scale 1), no drift, noise, latency, start-up delay or
    /// loss.
    pub fn ideal() -> VoConfig {
        VoConfig {
            map_from_camera: false,
            scale_range: (1.0, 1.0),
            position_drift_rate: 0.0,
            position_drift_corr_m: 10.0,
            yaw_walk_rad_per_sqrt_s: 0.0,
            position_noise_m: 0.0,
            rotation_noise_rad: 0.0,
            latency_s: 0.0,
            latency_jitter_s: 0.0,
            init_s: 0.0,
            loss_mean_interval_s: None,
            loss_duration_s: (0.0, 0.0),
        }
    }

    /// Checks the figures; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let (s0, s1) = self.scale_range;
        if !(s0 > 0.0 && s1 >= s0 && s1.is_finite()) {
            return Err(format!(
                "vo scale_range ({s0}, {s1}) must satisfy 0 < min <= max"
            ));
        }
        for (field, v) in [
            ("position_drift_rate", self.position_drift_rate),
            ("yaw_walk_rad_per_sqrt_s", self.yaw_walk_rad_per_sqrt_s),
            ("position_noise_m", self.position_noise_m),
            ("rotation_noise_rad", self.rotation_noise_rad),
            ("latency_s", self.latency_s),
            ("latency_jitter_s", self.latency_jitter_s),
            ("init_s", self.init_s),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("vo {field} {v} is not >= 0"));
            }
        }
        if !(self.position_drift_corr_m > 0.0 && self.position_drift_corr_m.is_finite()) {
            return Err(format!(
                "vo position_drift_corr_m {} is not positive",
                self.position_drift_corr_m
            ));
        }
        if let Some(m) = self.loss_mean_interval_s
            && !(m > 0.0 && m.is_finite())
        {
            return Err(format!("vo loss_mean_interval_s {m} is not positive"));
        }
        let (d0, d1) = self.loss_duration_s;
        if !(d0 >= 0.0 && d1 >= d0 && d1.is_finite()) {
            return Err(format!(
                "vo loss_duration_s ({d0}, {d1}) must satisfy 0 <= min <= max"
            ));
        }
        Ok(())
    }
}

/// The map's relation to the world at one frame (truth, for evaluation):
/// `p_map = scale * (rotation * p_world + translation)`, drift included.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapFromWorld {
    /// Map units per metre.
    pub scale: f64,
    /// Rotation world -> map.
    pub rotation: DQuat,
    /// Translation, metres (applied before the scale).
    pub translation: DVec3,
}

impl MapFromWorld {
    /// Maps a world point into the map.
    pub fn apply(&self, p_world: DVec3) -> DVec3 {
        self.scale * (self.rotation * p_world + self.translation)
    }
}

/// One VO output and what the simulator knows about it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoMeasurement {
    /// The pose as the VO reports it (`t_ns` = image time).
    pub pose: VoPose,
    /// When the pose becomes available to the pipeline, ns on the device clock.
    pub delivered_ns: i64,
    /// The map's true relation to the world at this frame (`None` before the first map).
    pub map_from_world: Option<MapFromWorld>,
}

/// Rigid drift `p -> rotation * p + translation` (world to drifted world).
#[derive(Clone, Copy, Debug)]
struct Drift {
    rotation: DQuat,
    translation: DVec3,
}

impl Drift {
    const NONE: Drift = Drift {
        rotation: DQuat::IDENTITY,
        translation: DVec3::ZERO,
    };
}

/// The current map: similarity from the drifted world, and the drift.
#[derive(Clone, Copy, Debug)]
struct Map {
    id: u32,
    scale: f64,
    /// Rotation drifted-world -> map (before scale).
    q_map_w: DQuat,
    /// `p_map = scale * (q_map_w * p_w' + t_map_w)`.
    t_map_w: DVec3,
    drift: Drift,
    /// Position drift rate, m per m of path (world axes).
    drift_rate: DVec3,
    /// Position of the camera at the previous tracked frame (true world), for the path length.
    last_p_world: DVec3,
    last_t_s: f64,
}

fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

fn normal3<R: Rng + ?Sized>(rng: &mut R) -> DVec3 {
    DVec3::new(normal(rng), normal(rng), normal(rng))
}

fn uniform<R: Rng + ?Sized>(rng: &mut R, (a, b): (f64, f64)) -> f64 {
    a + (b - a) * rng.random::<f64>()
}

fn to_pose(t_ns: i64, p: DVec3, q: DQuat, map_id: u32, state: VoState) -> VoPose {
    VoPose {
        t_ns,
        p_map_cam: p.as_vec3().to_array(),
        q_map_cam: q.as_quat().to_array(),
        map_id,
        state,
    }
}

/// Simulates the VO at the given frames: `frames` holds `(t_s, t_ns)` pairs, `t_s` on the
/// trajectory's clock and `t_ns` the image time on the device clock, in time order.
pub fn simulate<R: Rng>(
    traj: &Trajectory,
    config: &VoConfig,
    frames: &[(f64, i64)],
    mut rng: R,
) -> Vec<VoMeasurement> {
    let mut out = Vec::with_capacity(frames.len());
    let start_s = traj.start_s();
    let mut map: Option<Map> = None;
    let mut next_id = 0u32;
    // Lost until this trajectory time; starts with the initialisation delay.
    let mut lost_until_s = start_s + config.init_s;
    let mut lost = true;
    let mut next_loss_s = f64::INFINITY;
    let mut last_valid: Option<(DVec3, DQuat)> = None;
    let mut last_delivered = i64::MIN;
    let loss_gap = |rng: &mut R| match config.loss_mean_interval_s {
        Some(m) => Exp::new(1.0 / m).expect("positive rate").sample(rng),
        None => f64::INFINITY,
    };
    for &(t_s, t_ns) in frames {
        let delay = config.latency_s + uniform(&mut rng, (0.0, config.latency_jitter_s));
        let delivered_ns = (t_ns + (delay * 1e9).round() as i64).max(last_delivered);
        last_delivered = delivered_ns;
        if !lost && t_s >= next_loss_s {
            lost = true;
            lost_until_s = t_s + uniform(&mut rng, config.loss_duration_s);
        }
        if lost && t_s >= lost_until_s {
            // (Re)initialise: a new map anchored at this camera.
            lost = false;
            let (p, q) = traj.pose_at(t_s);
            let (l0, l1) = config.scale_range;
            let scale = (l0.ln() + (l1.ln() - l0.ln()) * rng.random::<f64>()).exp();
            let (q_map_w, t_map_w) = if config.map_from_camera {
                let qi = q.inverse();
                (qi, -(qi * p))
            } else {
                (DQuat::IDENTITY, DVec3::ZERO)
            };
            let drift_rate = normal3(&mut rng) * config.position_drift_rate;
            map = Some(Map {
                id: next_id,
                scale,
                q_map_w,
                t_map_w,
                drift: Drift::NONE,
                drift_rate,
                last_p_world: p,
                last_t_s: t_s,
            });
            next_id += 1;
            next_loss_s = t_s + loss_gap(&mut rng);
        }
        let m = match (&mut map, lost) {
            (Some(m), false) => m,
            (m, _) => {
                let (p, q) = last_valid.unwrap_or((DVec3::ZERO, DQuat::IDENTITY));
                let id = m.as_ref().map_or(0, |m| m.id);
                out.push(VoMeasurement {
                    pose: to_pose(t_ns, p, q, id, VoState::Lost),
                    delivered_ns,
                    map_from_world: m.as_ref().map(map_from_world),
                });
                continue;
            }
        };
        let (p, q) = traj.pose_at(t_s);
        // Drift step since the previous tracked frame (none on the anchor frame itself).
        let dt = t_s - m.last_t_s;
        let path = (p - m.last_p_world).length();
        let dpsi = normal(&mut rng) * config.yaw_walk_rad_per_sqrt_s * dt.max(0.0).sqrt();
        // Ornstein-Uhlenbeck step of the drift rate over the path step (exact discretisation).
        let decay = (-path / config.position_drift_corr_m).exp();
        let kick = normal3(&mut rng) * (config.position_drift_rate * (1.0 - decay * decay).sqrt());
        let dp = m.drift_rate * path;
        m.drift_rate = m.drift_rate * decay + kick;
        if dt > 0.0 {
            let rz = DQuat::from_rotation_z(dpsi);
            let d = m.drift;
            let centre = d.rotation * p + d.translation;
            m.drift = Drift {
                rotation: (rz * d.rotation).normalize(),
                translation: rz * (d.translation - centre) + centre + dp,
            };
        }
        m.last_p_world = p;
        m.last_t_s = t_s;
        let d = m.drift;
        let p_w = d.rotation * p + d.translation;
        let q_w = d.rotation * q;
        let mut p_map = m.scale * (m.q_map_w * p_w + m.t_map_w);
        let mut q_map = (m.q_map_w * q_w).normalize();
        let np = normal3(&mut rng) * config.position_noise_m;
        let nr = normal3(&mut rng) * config.rotation_noise_rad;
        if dt > 0.0 {
            p_map += m.scale * np;
            q_map = (q_map * exp_so3(nr)).normalize();
        }
        last_valid = Some((p_map, q_map));
        out.push(VoMeasurement {
            pose: to_pose(t_ns, p_map, q_map, m.id, VoState::Tracking),
            delivered_ns,
            map_from_world: Some(map_from_world(m)),
        });
    }
    out
}

fn map_from_world(m: &Map) -> MapFromWorld {
    MapFromWorld {
        scale: m.scale,
        rotation: (m.q_map_w * m.drift.rotation).normalize(),
        translation: m.q_map_w * m.drift.translation + m.t_map_w,
    }
}

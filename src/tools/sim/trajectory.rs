//! The continuous-time camera trajectory `T_world_cam(t)` every simulated sensor is sampled from.
//!
//! **One trajectory, three consumers.** The IMU ([`super::imu`]), the visual odometry
//! ([`super::vo`]) and the frames' ground-truth camera pose all evaluate this same spline: the
//! ground truth of frame `k` is [`Trajectory::pose_at`] at that frame's time, *not* the clip's
//! raw `T_world_cam` sample. So the three streams are mutually consistent to rounding: the IMU
//! integrates to the ground-truth path, and the VO's errors are exactly the ones the VO model
//! put in.
//!
//! ## Representation
//! A *uniform cubic B-spline* with knot spacing `dt` (the clip's frame period):
//! - **position**: `p(t) = sum_j B_j(u) c_{i-1+j}`, the usual matrix form with the blending
//!   matrix `M = 1/6 [[1,4,1,0],[-3,0,3,0],[3,-6,3,0],[-1,3,-3,1]]`;
//! - **rotation**: the *cumulative* cubic B-spline on SO(3) (Kim, Kim and Shin, SIGGRAPH 1995),
//!   `R(t) = R_{i-1} prod_{j=1..3} Exp(Bc_j(u) d_j)`, `d_j = Log(R_{i+j-2}^-1 R_{i+j-1})`,
//!   with the cumulative basis `Bc(u) = C [1 u u^2 u^3]`,
//!   `C = 1/6 [[6,0,0,0],[5,3,-3,1],[1,3,3,-2],[0,0,0,1]]`.
//!
//! Here `t` lies in `[t_i, t_{i+1})` and `u = (t - t_i) / dt`. Both parts are C2 (twice
//! continuously differentiable), so the acceleration and angular rate an IMU reads exist
//! everywhere and are continuous.
//!
//! ## Derivatives (all analytic)
//! - velocity and acceleration: the derivatives of the position basis, over `dt` and `dt^2`;
//! - body angular velocity, by the recursion of Sommer, Usenko, Schubert, Demmel and Cremers
//!   (CVPR 2020, "Efficient derivative computation for cumulative B-splines on Lie groups"):
//!   with `A_j = Exp(Bc_j d_j)`, `w_0 = 0`, `w_j = A_j^T w_{j-1} + Bc_j' d_j`;
//! - body angular acceleration, the derivative of that recursion:
//!   `a_j = A_j^T a_{j-1} + (A_j^T w_{j-1}) x (Bc_j' d_j) + Bc_j'' d_j`
//!   (derivation: `d/dt A_j^T = -[Bc_j' d_j]x A_j^T`, because `d_j` commutes with `A_j`).
//!
//! Body rates are in the camera frame: `w_cam = R^T dR/dt` as a vector, so the world-frame rate
//! is `R w_cam`, and the world angular acceleration is `R dw_cam/dt` (the `w x w` term
//! vanishes). The tests check every derivative against central finite differences.
//!
//! ## Control points and time span
//! Clips are built with [`Trajectory::from_clip`] (defaults [`DEFAULT_KNOT_HZ`] and
//! [`DEFAULT_SMOOTHING_S`]) or [`Trajectory::from_clip_smoothed`]: knots every `1 / knot_hz`
//! seconds, each control point the Gaussian-weighted mean of the clip's camera poses around it.
//! The spline is therefore an *approximating*, low-passed one, deliberately: solved mocap has
//! frame-to-frame jitter (and the importer's resampling leaves slope kinks at source frames)
//! that double differentiation turns into accelerations of 100-400 m/s^2, far from what a
//! head-worn IMU measures. Measured on the bundled clips, imported at their source rate, with
//! 100 Hz knots (`|a|` over the clip, rms / max; the largest deviation of the spline from the
//! clip's own camera samples):
//!
//! | clip | smoothing | `|a|` rms / max, m/s^2 | deviation, mm / deg |
//! |---|---|---|---|
//! | `cmu_131_01_bvh11` (start, walk, stop; 120 Hz) | none (50 Hz knots) | 13.6 / 59.2 | 16.8 / 2.6 |
//! | `cmu_131_01_bvh11` | 10 ms | 5.5 / 19.0 | 4.2 / 0.5 |
//! | `cmu_01_01_cgspeed_10s` (jumps; 120 Hz) | 10 ms | 9.0 / 34.7 | 6.3 / 2.4 |
//! | `humanoid3d_walk` (30 Hz) | 10 ms | 100.7 / 418 | 1.4 / 0.3 |
//! | `humanoid3d_walk` | 30 ms | 6.2 / 22.7 | 21.5 / 4.2 |
//!
//! So 10 ms suits 120 Hz mocap, while 30 Hz sources need about 30 ms. Because the ground truth is
//! the spline, the deviation from the clip's samples is not an error of the simulation: the
//! renderer must place the camera at [`Trajectory::pose_at`] (and compute camera-frame joints
//! from it), not at the clip's `T_world_cam`.
//!
//! One extra control point is extrapolated at each end (linearly in position, geodesically in
//! rotation), so the spline is defined from the first to the last knot and equals the first and
//! last control points there. Evaluation clamps `t` to that span. Everything is f64.
use crate::tools::mocap::Clip;
use crate::tools::mocap::rig::RigidPose;
use glam::{DQuat, DVec3};

/// Default knot rate, Hz (see the module doc).
pub const DEFAULT_KNOT_HZ: f64 = 100.0;
/// Default smoothing (Gaussian standard deviation), s: right for 100-120 Hz mocap.
pub const DEFAULT_SMOOTHING_S: f64 = 0.01;

/// Why a trajectory cannot be built.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryError {
    /// The clip (its name) or `"poses"` for raw input.
    pub source: String,
    /// What was wrong.
    pub message: String,
}

impl core::fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}: {}", self.source, self.message)
    }
}

impl std::error::Error for TrajectoryError {}

/// The full kinematic state of the camera at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kinematics {
    /// Camera position in the world, m.
    pub p_world_cam: DVec3,
    /// Camera orientation in the world (`R_world_cam`).
    pub q_world_cam: DQuat,
    /// Velocity of the camera centre in the world, m/s.
    pub v_world: DVec3,
    /// Acceleration of the camera centre in the world (gravity not included), m/s^2.
    pub a_world: DVec3,
    /// Angular velocity of the camera frame, expressed in the camera frame, rad/s.
    pub w_cam: DVec3,
    /// Angular acceleration, expressed in the camera frame, rad/s^2.
    pub dw_cam: DVec3,
}

/// A C2 camera trajectory: uniform cubic B-spline in position, cumulative cubic B-spline on
/// SO(3) in rotation (see the module doc).
#[derive(Clone, Debug)]
pub struct Trajectory {
    /// Time of the first sample (control point 1), s.
    t0_s: f64,
    /// Knot spacing, s.
    dt_s: f64,
    /// Position control points, with one extrapolated point at each end.
    pos: Vec<DVec3>,
    /// Rotation control points, with one extrapolated point at each end.
    rot: Vec<DQuat>,
    /// `d_k = Log(rot[k]^-1 rot[k+1])`, one per consecutive pair.
    delta: Vec<DVec3>,
}

/// The exponential map of SO(3) as a unit quaternion: rotation by `|phi|` about `phi`.
pub fn exp_so3(phi: DVec3) -> DQuat {
    let theta = phi.length();
    let half = 0.5 * theta;
    // sin(theta/2)/theta by its series near 0 (the quotient loses digits there).
    let k = if theta < 1e-6 {
        0.5 - theta * theta / 48.0
    } else {
        half.sin() / theta
    };
    DQuat::from_xyzw(k * phi.x, k * phi.y, k * phi.z, half.cos()).normalize()
}

/// The logarithm of SO(3) (inverse of [`exp_so3`]): the rotation vector, angle in `[0, pi]`.
pub fn log_so3(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let n = v.length();
    if n < 1e-9 {
        // angle = 2 atan2(n, w) ~ 2 n / w: the vector part scaled by 2 / w.
        return v * (2.0 / q.w);
    }
    v * (2.0 * n.atan2(q.w) / n)
}

/// The cumulative basis `Bc_1..3` (index 1..3; `Bc_0 = 1`) and its first and second
/// derivatives with respect to `u`.
fn cumulative_basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let (u2, u3) = (u * u, u * u * u);
    let b = [
        1.0,
        (5.0 + 3.0 * u - 3.0 * u2 + u3) / 6.0,
        (1.0 + 3.0 * u + 3.0 * u2 - 2.0 * u3) / 6.0,
        u3 / 6.0,
    ];
    let db = [
        0.0,
        (3.0 - 6.0 * u + 3.0 * u2) / 6.0,
        (3.0 + 6.0 * u - 6.0 * u2) / 6.0,
        3.0 * u2 / 6.0,
    ];
    let ddb = [0.0, (-6.0 + 6.0 * u) / 6.0, (6.0 - 12.0 * u) / 6.0, u];
    (b, db, ddb)
}

/// The (non-cumulative) uniform cubic basis and its derivatives in `u`.
fn position_basis(u: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let (u2, u3) = (u * u, u * u * u);
    let one = 1.0 - u;
    let b = [
        one * one * one / 6.0,
        (4.0 - 6.0 * u2 + 3.0 * u3) / 6.0,
        (1.0 + 3.0 * u + 3.0 * u2 - 3.0 * u3) / 6.0,
        u3 / 6.0,
    ];
    let db = [
        -one * one / 2.0,
        (-12.0 * u + 9.0 * u2) / 6.0,
        (3.0 + 6.0 * u - 9.0 * u2) / 6.0,
        u2 / 2.0,
    ];
    let ddb = [one, -2.0 + 3.0 * u, 1.0 - 3.0 * u, u];
    (b, db, ddb)
}

impl Trajectory {
    /// The trajectory of a clip's camera with the default knots and smoothing
    /// ([`DEFAULT_KNOT_HZ`], [`DEFAULT_SMOOTHING_S`]).
    pub fn from_clip(clip: &Clip) -> Result<Trajectory, TrajectoryError> {
        Trajectory::from_clip_smoothed(clip, DEFAULT_KNOT_HZ, DEFAULT_SMOOTHING_S)
    }

    /// The trajectory through a clip's per-frame `T_world_cam`, low-passed: knots every
    /// `1 / knot_hz` seconds from the first frame, each control point the Gaussian-weighted mean
    /// (standard deviation `sigma_s`, cut at 3 sigma, renormalised at the ends) of the frames
    /// around it: positions averaged directly, rotations in the tangent space of the nearest
    /// frame's rotation. See the module doc for why.
    pub fn from_clip_smoothed(
        clip: &Clip,
        knot_hz: f64,
        sigma_s: f64,
    ) -> Result<Trajectory, TrajectoryError> {
        let err = |m: String| TrajectoryError {
            source: clip.name.clone(),
            message: m,
        };
        if !(knot_hz > 0.0 && knot_hz.is_finite() && sigma_s >= 0.0 && sigma_s.is_finite()) {
            return Err(err(format!(
                "knot rate {knot_hz} Hz / smoothing {sigma_s} s must be positive / >= 0"
            )));
        }
        let f = &clip.frames;
        if f.len() < 2 {
            return Err(err(format!(
                "a trajectory needs at least 2 frames, the clip has {}",
                f.len()
            )));
        }
        for (k, w) in f.windows(2).enumerate() {
            if w[1].t_s <= w[0].t_s || w[1].t_s.is_nan() {
                return Err(err(format!(
                    "frame times do not increase at frame {}: {} s then {} s",
                    k + 1,
                    w[0].t_s,
                    w[1].t_s
                )));
            }
        }
        for (k, fr) in f.iter().enumerate() {
            let p = fr.t_world_cam;
            if !(p.translation.is_finite() && p.rotation.is_finite()) {
                return Err(err(format!("frame {k}: camera pose is not finite: {p:?}")));
            }
        }
        let t0 = f[0].t_s;
        let span = f[f.len() - 1].t_s - t0;
        let dt = 1.0 / knot_hz;
        let n = ((span / dt + 1e-9).floor() as usize + 1).max(2);
        let dt = if n == 2 && span < dt { span } else { dt };
        let mut poses = Vec::with_capacity(n);
        let mut lo = 0usize;
        for j in 0..n {
            let tj = t0 + j as f64 * dt;
            let reach = 3.0 * sigma_s;
            while lo + 1 < f.len() && f[lo].t_s < tj - reach {
                lo += 1;
            }
            // The nearest frame: the reference for the rotation mean (and the only one at sigma 0).
            let mut near = lo;
            while near + 1 < f.len() && (f[near + 1].t_s - tj).abs() <= (f[near].t_s - tj).abs() {
                near += 1;
            }
            let q_ref = f[near].t_world_cam.rotation.normalize();
            let (mut wsum, mut psum, mut rsum) = (0.0, DVec3::ZERO, DVec3::ZERO);
            if sigma_s > 0.0 {
                let mut k = lo;
                while k < f.len() && f[k].t_s <= tj + reach {
                    let x = (f[k].t_s - tj) / sigma_s;
                    let w = (-0.5 * x * x).exp();
                    let p = f[k].t_world_cam;
                    wsum += w;
                    psum += w * p.translation;
                    rsum += w * log_so3(q_ref.inverse() * p.rotation.normalize());
                    k += 1;
                }
            }
            poses.push(if wsum > 0.0 {
                RigidPose {
                    rotation: (q_ref * exp_so3(rsum / wsum)).normalize(),
                    translation: psum / wsum,
                }
            } else {
                RigidPose {
                    rotation: q_ref,
                    translation: f[near].t_world_cam.translation,
                }
            });
        }
        Trajectory::from_poses(t0, dt, &poses).map_err(|e| err(e.message))
    }

    /// The trajectory through poses sampled every `dt_s` seconds from `t0_s`.
    pub fn from_poses(
        t0_s: f64,
        dt_s: f64,
        poses: &[RigidPose],
    ) -> Result<Trajectory, TrajectoryError> {
        let err = |m: String| TrajectoryError {
            source: "poses".into(),
            message: m,
        };
        if poses.len() < 2 {
            return Err(err(format!(
                "a trajectory needs at least 2 poses, got {}",
                poses.len()
            )));
        }
        if !(dt_s > 0.0 && dt_s.is_finite() && t0_s.is_finite()) {
            return Err(err(format!(
                "sample spacing {dt_s} s / start {t0_s} s is not a positive finite time"
            )));
        }
        for (k, p) in poses.iter().enumerate() {
            let q = p.rotation;
            let finite = p.translation.is_finite() && q.is_finite();
            if !finite || (q.length() - 1.0).abs() > 1e-6 {
                return Err(err(format!(
                    "pose {k} is not finite or its quaternion is not unit: {p:?}"
                )));
            }
        }
        let n = poses.len();
        let mut pos = Vec::with_capacity(n + 2);
        let mut rot = Vec::with_capacity(n + 2);
        pos.push(2.0 * poses[0].translation - poses[1].translation);
        let q0 = poses[0].rotation.normalize();
        let q1 = poses[1].rotation.normalize();
        rot.push(q0 * exp_so3(-log_so3(q0.inverse() * q1)));
        for p in poses {
            pos.push(p.translation);
            rot.push(p.rotation.normalize());
        }
        pos.push(2.0 * poses[n - 1].translation - poses[n - 2].translation);
        let qa = poses[n - 2].rotation.normalize();
        let qb = poses[n - 1].rotation.normalize();
        rot.push(qb * exp_so3(log_so3(qa.inverse() * qb)));
        let delta = rot
            .windows(2)
            .map(|w| log_so3(w[0].inverse() * w[1]))
            .collect();
        Ok(Trajectory {
            t0_s,
            dt_s,
            pos,
            rot,
            delta,
        })
    }

    /// A trajectory that stays at one pose over `[t0_s, t0_s + duration_s]` (tests, static
    /// calibration runs).
    pub fn constant(pose: RigidPose, t0_s: f64, duration_s: f64) -> Trajectory {
        let n = 2.max((duration_s / 0.1).ceil() as usize + 1);
        let dt = (duration_s / (n - 1) as f64).max(1e-3);
        Trajectory::from_poses(t0_s, dt, &vec![pose; n]).expect("a finite unit pose")
    }

    /// Start of the span, s.
    pub fn start_s(&self) -> f64 {
        self.t0_s
    }

    /// End of the span, s.
    pub fn end_s(&self) -> f64 {
        self.t0_s + (self.pos.len() - 3) as f64 * self.dt_s
    }

    /// Length of the span, s.
    pub fn duration_s(&self) -> f64 {
        self.end_s() - self.t0_s
    }

    /// Knot spacing, s.
    pub fn knot_spacing_s(&self) -> f64 {
        self.dt_s
    }

    /// The segment index `i` (control points `i..i+4` in the padded arrays) and `u` in [0, 1].
    fn segment(&self, t_s: f64) -> (usize, f64) {
        let segs = self.pos.len() - 3;
        let x = ((t_s - self.t0_s) / self.dt_s).clamp(0.0, segs as f64);
        let i = (x.floor() as usize).min(segs - 1);
        (i, x - i as f64)
    }

    /// The camera pose `(p_world_cam, q_world_cam)` at `t_s` (clamped to the span). This is the
    /// frames' ground truth.
    pub fn pose_at(&self, t_s: f64) -> (DVec3, DQuat) {
        let (i, u) = self.segment(t_s);
        let (b, _, _) = position_basis(u);
        let p = (0..4).fold(DVec3::ZERO, |acc, j| acc + b[j] * self.pos[i + j]);
        let (bc, _, _) = cumulative_basis(u);
        let mut q = self.rot[i];
        for (b, d) in bc[1..].iter().zip(&self.delta[i..i + 3]) {
            q *= exp_so3(*b * *d);
        }
        (p, q.normalize())
    }

    /// The pose at `t_s` as a [`RigidPose`] (`T_world_cam`).
    pub fn rigid_pose_at(&self, t_s: f64) -> RigidPose {
        let (p, q) = self.pose_at(t_s);
        RigidPose {
            rotation: q,
            translation: p,
        }
    }

    /// Velocity of the camera centre in the world at `t_s`, m/s.
    pub fn velocity(&self, t_s: f64) -> DVec3 {
        let (i, u) = self.segment(t_s);
        let (_, db, _) = position_basis(u);
        (0..4).fold(DVec3::ZERO, |acc, j| acc + db[j] * self.pos[i + j]) / self.dt_s
    }

    /// Acceleration of the camera centre in the world at `t_s` (no gravity), m/s^2.
    pub fn acceleration_world(&self, t_s: f64) -> DVec3 {
        let (i, u) = self.segment(t_s);
        let (_, _, ddb) = position_basis(u);
        (0..4).fold(DVec3::ZERO, |acc, j| acc + ddb[j] * self.pos[i + j]) / (self.dt_s * self.dt_s)
    }

    /// Angular velocity of the camera, in the camera frame, at `t_s`, rad/s.
    pub fn angular_velocity_body(&self, t_s: f64) -> DVec3 {
        self.rotation_derivatives(t_s).1
    }

    /// Angular acceleration of the camera, in the camera frame, at `t_s`, rad/s^2.
    pub fn angular_acceleration_body(&self, t_s: f64) -> DVec3 {
        self.rotation_derivatives(t_s).2
    }

    /// Rotation, body rate and body angular acceleration by the recursion of the module doc.
    fn rotation_derivatives(&self, t_s: f64) -> (DQuat, DVec3, DVec3) {
        let (i, u) = self.segment(t_s);
        let (bc, dbc, ddbc) = cumulative_basis(u);
        let mut q = self.rot[i];
        let mut w = DVec3::ZERO;
        let mut dw = DVec3::ZERO;
        for j in 1..4 {
            let d = self.delta[i + j - 1];
            let a = exp_so3(bc[j] * d);
            let a_inv = a.inverse();
            let w_prev_rot = a_inv * w;
            let wd = dbc[j] * d;
            dw = a_inv * dw + w_prev_rot.cross(wd) + ddbc[j] * d;
            w = w_prev_rot + wd;
            q *= a;
        }
        let s = 1.0 / self.dt_s;
        (q.normalize(), w * s, dw * (s * s))
    }

    /// Everything at `t_s`, in one evaluation of the rotation recursion.
    pub fn kinematics(&self, t_s: f64) -> Kinematics {
        let (q, w, dw) = self.rotation_derivatives(t_s);
        let (i, u) = self.segment(t_s);
        let (b, db, ddb) = position_basis(u);
        let sum = |c: &[f64; 4]| (0..4).fold(DVec3::ZERO, |acc, j| acc + c[j] * self.pos[i + j]);
        Kinematics {
            p_world_cam: sum(&b),
            q_world_cam: q,
            v_world: sum(&db) / self.dt_s,
            a_world: sum(&ddb) / (self.dt_s * self.dt_s),
            w_cam: w,
            dw_cam: dw,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip_and_small_angles() {
        for phi in [
            DVec3::ZERO,
            DVec3::new(1e-12, -2e-12, 0.0),
            DVec3::new(1e-7, 0.0, 3e-7),
            DVec3::new(0.3, -1.2, 0.4),
            DVec3::new(0.0, 3.1, 0.0),
        ] {
            let back = log_so3(exp_so3(phi));
            assert!((back - phi).length() < 1e-12, "{phi} -> {back}");
        }
        // Log picks the short way round: a quaternion with w < 0 is the same rotation.
        let q = exp_so3(DVec3::new(0.0, 0.0, 0.5));
        assert!((log_so3(-q) - DVec3::new(0.0, 0.0, 0.5)).length() < 1e-12);
    }

    #[test]
    fn bases_sum_to_one_and_match_each_other() {
        for u in [0.0, 0.25, 0.5, 0.999, 1.0] {
            let (b, db, ddb) = position_basis(u);
            assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-15);
            assert!(db.iter().sum::<f64>().abs() < 1e-15);
            assert!(ddb.iter().sum::<f64>().abs() < 1e-15);
            // Cumulative basis j = sum of the plain basis from j on.
            let (bc, dbc, _) = cumulative_basis(u);
            for j in 1..4 {
                let tail: f64 = b[j..].iter().sum();
                let dtail: f64 = db[j..].iter().sum();
                assert!((bc[j] - tail).abs() < 1e-15 && (dbc[j] - dtail).abs() < 1e-15);
            }
        }
    }
}

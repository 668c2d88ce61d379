//! The head-mounted IMU: specific force and angular rate in the IMU frame, from the camera
//! [`Trajectory`], with white noise, bias random walk and a turn-on bias.
//!
//! ## Frames and the ideal measurement
//! The IMU is rigidly mounted beside the camera: `T_cam_imu` ([`ImuConfig::t_cam_imu`]), by
//! default [`default_t_cam_imu`], 3 cm to the camera's right with its axes permuted (x_imu =
//! -y_cam, y_imu = -x_cam, z_imu = -z_cam), as a chip soldered on the headset board would be, so
//! that a frame mix-up shows. With the camera's kinematics from the trajectory (`R = R_world_cam`,
//! body rate `w` and angular acceleration `dw` in the camera frame) and the lever arm
//! `l = p_cam_imu`:
//! - the IMU's acceleration, in the camera frame: `R^T a_cam + dw x l + w x (w x l)` (the
//!   tangential and centripetal terms of a rigid body; `a_cam` is the camera centre's world
//!   acceleration);
//! - specific force `f_imu = R_imu_cam (R^T (a_cam - g_world) + dw x l + w x (w x l))` with
//!   `g_world = (0, 0, -g)`: at rest the accelerometer reads `+g` along world *up* (the
//!   reaction of the support), expressed in the IMU frame;
//! - angular rate `w_imu = R_imu_cam w` (every point of a rigid body turns at the same rate).
//!
//! ## Noise model (discrete time, the Kalibr / IMU-noise-model convention)
//! Per axis, at sample `k` with period `dt = 1 / rate`:
//! `y_k = y_true,k + b_k + n_k`, `n_k ~ N(0, sigma_c^2 / dt)` (white noise of density
//! `sigma_c`), `b_{k+1} = b_k + sigma_b sqrt(dt) w_k`, `w_k ~ N(0, 1)` (bias random walk of
//! density `sigma_b`), and `b_0 ~ N(0, sigma_0^2)`, the turn-on bias drawn once per session.
//! All draws come from one ChaCha8 stream (see [`super::sensors::stream_rng`]) in a fixed order
//! (turn-on biases gyro xyz then accel xyz; then per sample gyro white, accel white, gyro walk,
//! accel walk, xyz each), so a seed reproduces a stream bit for bit.
//!
//! The default figures ([`ImuConfig::default`]) are those of the TDK InvenSense ICM-42688-P
//! (datasheet DS-000347 rev. 1.7): noise densities from its features list, turn-on biases from
//! its initial zero-rate / zero-g tolerances; its datasheet gives no bias-stability or random-walk
//! figure, so those are typical consumer-MEMS values, checked against a real IMU's Allan
//! deviation with `egopose imu allan` (see `docs/sensors.md` for the table and the findings).
//!
//! Not modelled (documented limits): scale-factor and axis-misalignment errors, g-sensitivity,
//! temperature drift, the on-chip anti-alias filter, quantisation beyond the f32 output,
//! saturation (+-16 g, +-2000 dps are far above head motion) and clock jitter.
use super::trajectory::{Kinematics, Trajectory};
use crate::hal::ImuSample;
use crate::tools::mocap::rig::RigidPose;
use glam::{DMat3, DQuat, DVec3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Standard gravity, m/s^2.
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// Noise of one sensor triad (same figures on all three axes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriadNoise {
    /// White-noise density `sigma_c`: rad/s/sqrt(Hz) (gyro) or m/s^2/sqrt(Hz) (accel).
    pub white_density: f64,
    /// Bias random-walk density `sigma_b`: rad/s^2/sqrt(Hz) or m/s^3/sqrt(Hz).
    pub bias_walk_density: f64,
    /// Standard deviation of the turn-on bias, per axis: rad/s or m/s^2.
    pub turn_on_sigma: f64,
}

impl TriadNoise {
    /// No noise at all.
    pub const ZERO: TriadNoise = TriadNoise {
        white_density: 0.0,
        bias_walk_density: 0.0,
        turn_on_sigma: 0.0,
    };

    /// The Allan deviation this model predicts at averaging time `tau_s` (white noise and bias
    /// random walk; the turn-on bias is a constant and does not show):
    /// `sqrt(sigma_c^2 / tau + sigma_b^2 tau / 3)`.
    pub fn allan_deviation(&self, tau_s: f64) -> f64 {
        (self.white_density.powi(2) / tau_s + self.bias_walk_density.powi(2) * tau_s / 3.0).sqrt()
    }
}

/// ICM-42688-P gyroscope rate noise spectral density: 2.8 mdps/sqrt(Hz) (datasheet features).
pub const ICM42688P_GYRO_DENSITY_RAD_S: f64 = 2.8e-3 * core::f64::consts::PI / 180.0;
/// ICM-42688-P accelerometer noise spectral density: 70 ug/sqrt(Hz) (datasheet features).
pub const ICM42688P_ACCEL_DENSITY_M_S2: f64 = 70e-6 * STANDARD_GRAVITY;
/// ICM-42688-P gyroscope zero-rate output, initial tolerance (board level): +-0.5 dps, used as
/// one standard deviation of the turn-on bias (the noise figures are from the datasheet's
/// features list; this tolerance is from its specification table as recalled, not re-checked
/// against the PDF here, see `docs/sensors.md`).
pub const ICM42688P_GYRO_TURN_ON_RAD_S: f64 = 0.5 * core::f64::consts::PI / 180.0;
/// ICM-42688-P accelerometer zero-g output, initial tolerance (board level): +-20 mg, used as
/// one standard deviation of the turn-on bias.
pub const ICM42688P_ACCEL_TURN_ON_M_S2: f64 = 20e-3 * STANDARD_GRAVITY;
/// Gyroscope bias random walk, rad/s^2/sqrt(Hz): not in the datasheet; a typical consumer-MEMS
/// figure (see `docs/sensors.md`).
pub const TYPICAL_GYRO_BIAS_WALK: f64 = 2.0e-5;
/// Accelerometer bias random walk, m/s^3/sqrt(Hz): not in the datasheet; a typical
/// consumer-MEMS figure (see `docs/sensors.md`).
pub const TYPICAL_ACCEL_BIAS_WALK: f64 = 3.0e-4;

/// The default camera-to-IMU extrinsic `T_cam_imu`: the IMU 3 cm to the camera's right (+x),
/// 1 cm towards the wearer (+y), 0.5 cm along the optical axis, with axes x_imu = -y_cam,
/// y_imu = -x_cam, z_imu = -z_cam.
pub fn default_t_cam_imu() -> RigidPose {
    // Columns: the IMU axes in camera coordinates.
    let r = DMat3::from_cols(
        DVec3::new(0.0, -1.0, 0.0),
        DVec3::new(-1.0, 0.0, 0.0),
        DVec3::new(0.0, 0.0, -1.0),
    );
    RigidPose {
        rotation: DQuat::from_mat3(&r).normalize(),
        translation: DVec3::new(0.03, 0.01, 0.005),
    }
}

/// The IMU model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuConfig {
    /// Output data rate, Hz (default 400).
    pub rate_hz: f64,
    /// The IMU in the camera frame, `T_cam_imu` (default [`default_t_cam_imu`]).
    pub t_cam_imu: RigidPose,
    /// Magnitude of gravity, m/s^2 (default [`STANDARD_GRAVITY`]).
    pub gravity_m_s2: f64,
    /// Gyroscope noise (default ICM-42688-P).
    pub gyro: TriadNoise,
    /// Accelerometer noise (default ICM-42688-P).
    pub accel: TriadNoise,
}

impl Default for ImuConfig {
    fn default() -> Self {
        ImuConfig {
            rate_hz: 400.0,
            t_cam_imu: default_t_cam_imu(),
            gravity_m_s2: STANDARD_GRAVITY,
            gyro: TriadNoise {
                white_density: ICM42688P_GYRO_DENSITY_RAD_S,
                bias_walk_density: TYPICAL_GYRO_BIAS_WALK,
                turn_on_sigma: ICM42688P_GYRO_TURN_ON_RAD_S,
            },
            accel: TriadNoise {
                white_density: ICM42688P_ACCEL_DENSITY_M_S2,
                bias_walk_density: TYPICAL_ACCEL_BIAS_WALK,
                turn_on_sigma: ICM42688P_ACCEL_TURN_ON_M_S2,
            },
        }
    }
}

impl ImuConfig {
    /// The same model without any noise (ideal measurements).
    pub fn noise_free(&self) -> ImuConfig {
        ImuConfig {
            gyro: TriadNoise::ZERO,
            accel: TriadNoise::ZERO,
            ..*self
        }
    }

    /// Checks the figures; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.rate_hz > 0.0 && self.rate_hz.is_finite()) {
            return Err(format!("imu rate_hz {} is not positive", self.rate_hz));
        }
        if !(self.gravity_m_s2 >= 0.0 && self.gravity_m_s2.is_finite()) {
            return Err(format!("imu gravity {} is not >= 0", self.gravity_m_s2));
        }
        for (name, t) in [("gyro", &self.gyro), ("accel", &self.accel)] {
            for (field, v) in [
                ("white_density", t.white_density),
                ("bias_walk_density", t.bias_walk_density),
                ("turn_on_sigma", t.turn_on_sigma),
            ] {
                if !(v >= 0.0 && v.is_finite()) {
                    return Err(format!("imu {name}.{field} {v} is not >= 0"));
                }
            }
        }
        let r = self.t_cam_imu;
        if !(r.translation.is_finite() && (r.rotation.length() - 1.0).abs() < 1e-6) {
            return Err(format!("imu t_cam_imu {r:?} is not a finite rigid pose"));
        }
        Ok(())
    }
}

/// An ideal (noise-free) IMU reading, f64, IMU frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuReading {
    /// Angular rate, rad/s.
    pub gyro: DVec3,
    /// Specific force, m/s^2.
    pub accel: DVec3,
}

/// The ideal reading of an IMU at `t_cam_imu` on a camera with these kinematics.
pub fn ideal_reading(k: &Kinematics, t_cam_imu: &RigidPose, gravity_m_s2: f64) -> ImuReading {
    let l = t_cam_imu.translation;
    let q_imu_cam = t_cam_imu.rotation.inverse();
    let g_world = DVec3::new(0.0, 0.0, -gravity_m_s2);
    let (w, dw) = (k.w_cam, k.dw_cam);
    let f_cam = k.q_world_cam.inverse() * (k.a_world - g_world) + dw.cross(l) + w.cross(w.cross(l));
    ImuReading {
        gyro: q_imu_cam * w,
        accel: q_imu_cam * f_cam,
    }
}

/// The true biases at one sample (what an estimator should find), IMU frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuBias {
    /// Gyroscope bias, rad/s.
    pub gyro: DVec3,
    /// Accelerometer bias, m/s^2.
    pub accel: DVec3,
}

fn normal3<R: Rng + ?Sized>(rng: &mut R) -> DVec3 {
    let mut n = || -> f64 { StandardNormal.sample(rng) };
    DVec3::new(n(), n(), n())
}

/// The noise state of one IMU over a session: its biases and its random stream.
#[derive(Clone, Debug)]
pub struct ImuNoise<R> {
    rng: R,
    gyro: TriadNoise,
    accel: TriadNoise,
    dt_s: f64,
    bias: ImuBias,
}

impl<R: Rng> ImuNoise<R> {
    /// Draws the turn-on biases and starts the walk.
    pub fn new(config: &ImuConfig, mut rng: R) -> ImuNoise<R> {
        let bias = ImuBias {
            gyro: normal3(&mut rng) * config.gyro.turn_on_sigma,
            accel: normal3(&mut rng) * config.accel.turn_on_sigma,
        };
        ImuNoise {
            rng,
            gyro: config.gyro,
            accel: config.accel,
            dt_s: 1.0 / config.rate_hz,
            bias,
        }
    }

    /// The biases that apply to the next sample.
    pub fn bias(&self) -> ImuBias {
        self.bias
    }

    /// Corrupts one ideal reading and steps the bias walk.
    pub fn apply(&mut self, ideal: &ImuReading) -> ImuReading {
        let sq = self.dt_s.sqrt();
        let nw_g = normal3(&mut self.rng) * (self.gyro.white_density / sq);
        let nw_a = normal3(&mut self.rng) * (self.accel.white_density / sq);
        let out = ImuReading {
            gyro: ideal.gyro + self.bias.gyro + nw_g,
            accel: ideal.accel + self.bias.accel + nw_a,
        };
        self.bias.gyro += normal3(&mut self.rng) * (self.gyro.bias_walk_density * sq);
        self.bias.accel += normal3(&mut self.rng) * (self.accel.bias_walk_density * sq);
        out
    }
}

/// A simulated IMU stream and its truth.
#[derive(Clone, Debug, Default)]
pub struct ImuStream {
    /// The samples, in time order.
    pub samples: Vec<ImuSample>,
    /// The true bias behind each sample (same index).
    pub bias: Vec<ImuBias>,
}

/// Time of IMU sample `k` from the session start, s (`k / rate`).
pub fn sample_time_s(k: u64, rate_hz: f64) -> f64 {
    k as f64 / rate_hz
}

/// Simulates the IMU over the whole trajectory: sample `k` at trajectory time
/// `start_s + k / rate` (while within the span), stamped `t0_ns + round(k * 1e9 / rate)` on the
/// device clock.
pub fn simulate<R: Rng>(traj: &Trajectory, config: &ImuConfig, t0_ns: i64, rng: R) -> ImuStream {
    let mut noise = ImuNoise::new(config, rng);
    let n = (traj.duration_s() * config.rate_hz + 1e-9).floor() as u64 + 1;
    let mut out = ImuStream {
        samples: Vec::with_capacity(n as usize),
        bias: Vec::with_capacity(n as usize),
    };
    for k in 0..n {
        let t_s = sample_time_s(k, config.rate_hz);
        let kin = traj.kinematics(traj.start_s() + t_s);
        let ideal = ideal_reading(&kin, &config.t_cam_imu, config.gravity_m_s2);
        out.bias.push(noise.bias());
        let m = noise.apply(&ideal);
        out.samples.push(ImuSample {
            t_ns: t0_ns + (t_s * 1e9).round() as i64,
            gyro_rad_s: m.gyro.as_vec3().to_array(),
            accel_m_s2: m.accel.as_vec3().to_array(),
        });
    }
    out
}

/// Averaging factors `m` for an Allan deviation of `n` samples: about `per_decade` per decade
/// from 1 to `n / min_clusters` (fewer clusters make the estimate too uncertain), no repeats.
pub fn allan_factors(n: usize, per_decade: usize, min_clusters: usize) -> Vec<usize> {
    let max_m = n / min_clusters.max(2);
    let mut out: Vec<usize> = Vec::new();
    let mut e = 0.0;
    loop {
        let m = 10f64.powf(e / per_decade.max(1) as f64).round() as usize;
        if m > max_m {
            break;
        }
        if out.last() != Some(&m) {
            out.push(m);
        }
        e += 1.0;
    }
    out
}

/// The overlapping Allan deviation of a rate signal `y` sampled every `tau0_s`, at the
/// averaging times `m * tau0_s` for each `m` in `factors` (IEEE Std 952 / 1554):
/// with the integral `theta_j = tau0 * sum_{k<j} y_k`,
/// `sigma^2(tau) = sum_j (theta_{j+2m} - 2 theta_{j+m} + theta_j)^2 / (2 tau^2 (N + 1 - 2m))`.
/// Returns `(tau_s, adev)` pairs; factors with `2m > N` are skipped.
pub fn allan_deviation(y: &[f64], tau0_s: f64, factors: &[usize]) -> Vec<(f64, f64)> {
    let mut theta = Vec::with_capacity(y.len() + 1);
    theta.push(0.0);
    // Kahan-compensated running sum: long static runs would lose digits otherwise.
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for &v in y {
        let t = v * tau0_s - c;
        let n = s + t;
        c = (n - s) - t;
        s = n;
        theta.push(s);
    }
    let nt = theta.len();
    factors
        .iter()
        .filter(|&&m| m > 0 && 2 * m < nt)
        .map(|&m| {
            let terms = nt - 2 * m;
            let sum: f64 = (0..terms)
                .map(|j| {
                    let d = theta[j + 2 * m] - 2.0 * theta[j + m] + theta[j];
                    d * d
                })
                .sum();
            let tau = m as f64 * tau0_s;
            (tau, (sum / (2.0 * tau * tau * terms as f64)).sqrt())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_extrinsic_is_a_proper_rotation_with_the_stated_axes() {
        let t = default_t_cam_imu();
        let r = DMat3::from_quat(t.rotation);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        assert!((t.rotation * DVec3::X - DVec3::new(0.0, -1.0, 0.0)).length() < 1e-12);
        assert!((t.rotation * DVec3::Y - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
        assert!((t.rotation * DVec3::Z - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
    }

    #[test]
    fn allan_deviation_of_a_constant_is_zero_and_of_a_ramp_is_known() {
        let ones = vec![1.0; 1000];
        for (_, a) in allan_deviation(&ones, 0.01, &[1, 10, 100]) {
            assert!(a < 1e-12);
        }
        // A rate ramp y_k = c k: theta_j = tau0 c j (j - 1) / 2, so every second difference
        // at lag m is tau0 c m^2 and sigma = c m / sqrt(2) (here tau0 = 1 s, so m = tau).
        let c = 0.5;
        let ramp: Vec<f64> = (0..1000).map(|k| c * k as f64).collect();
        for (tau, a) in allan_deviation(&ramp, 1.0, &[1, 4, 50]) {
            assert!((a - c * tau / 2f64.sqrt()).abs() < 1e-9, "tau {tau}: {a}");
        }
        // Factors too large for the data are skipped.
        assert_eq!(allan_deviation(&ones, 1.0, &[500, 501]).len(), 1);
    }

    #[test]
    fn allan_factors_are_log_spaced_and_capped() {
        let f = allan_factors(10_000, 10, 10);
        assert_eq!(f[0], 1);
        assert_eq!(*f.last().unwrap(), 1000);
        assert!(f.windows(2).all(|w| w[1] > w[0]));
        assert!(allan_factors(5, 10, 10).is_empty());
    }
}

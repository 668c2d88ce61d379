//! Visual-inertial fusion: an error-state Kalman filter (ESKF) that turns the headset's IMU and
//! its monocular visual odometry into a metric, gravity-aligned camera pose.
//!
//! A monocular VO gives the camera's motion in a map of its own: unknown scale, unknown gravity
//! direction, a drifting origin and yaw, and a fresh map (new scale, new origin) after each
//! tracking loss. The IMU gives metric accelerations and gravity but drifts within seconds. The
//! filter estimates the IMU's state and, as extra states, the similarity that maps the current
//! VO map into the world, so that the VO's scale, gravity direction and drift come out of the
//! filter instead of from ground truth (the paper took scale from the ground truth).
//!
//! ## State (nominal, f64)
//! - `p`, `v`: the IMU's position and velocity in the world, m and m/s;
//! - `q`: `q_world_imu`;
//! - `b_g`, `b_a`: gyro and accelerometer biases, IMU frame, rad/s and m/s^2;
//! - the VO map in the world: `q_world_map`, `p_world_map` (m) and the scale `s`, metres per
//!   map unit, so that `p_world = s * R_world_map * p_map + p_world_map`. The scale is linear,
//!   not `ln s`: with the position residual written in the world (below) the model is then
//!   linear in `s`, and the estimate does not depend on the prior (a log-scale, map-unit
//!   residual locked in 1-3 % errors, up to 39 % for a prior 2.6x off, in the EKF's first
//!   linearisations).
//!
//! ## Error state (22)
//! `[dp, dv, dtheta, db_g, db_a, dtheta_m, dp_m, ds]`. `dtheta` is a right (IMU-frame)
//! perturbation, `R = R_hat Exp(dtheta)`; `dtheta_m` a left (world-frame) one,
//! `R_world_map = Exp(dtheta_m) R_hat`; the others are additive. After each update the error
//! is injected into the nominal state and reset to zero (the reset Jacobian is taken as the
//! identity, as is usual for small corrections).
//!
//! ## Propagation
//! Per IMU sample, trapezoidal: the mean of the previous and current bias-corrected readings
//! over the interval, the rotation integrated exactly for that rate, the world acceleration
//! evaluated at the interval's mid rotation, `g = (0, 0, -g)`. The covariance goes through the
//! discrete Jacobian `F = I + A dt` with white accelerometer and gyro noise (the datasheet
//! densities) and bias random walks. The VO map's states get the VO model's drift as process
//! noise: a yaw random walk about the **camera's** current position (which moves `p_world_map`
//! too: a yaw of the map about the camera, as odometry drifts), a position random walk whose
//! variance grows with the distance travelled, and small walks on the map's tilt and scale.
//!
//! ## Measurement model
//! A VO pose `(p_map_cam, q_map_cam)` is predicted from the state through `T_imu_cam` (the
//! inverse of the extrinsic [`FusionConfig::q_cam_imu`] / [`FusionConfig::p_cam_imu`]):
//! the position as the implicit measurement `g = p_world_cam - (s R_world_map p_map_cam +
//! p_world_map) = 0` (world, metres, so its noise is the VO's metric noise), the rotation as
//! `R_map_cam = R_world_map^T R_world_cam` with the residual `Log(R_pred^T R_meas)` (camera
//! frame). Update: Cholesky of the 6x6 innovation covariance,
//! Joseph-form covariance update, all f64.
//!
//! ## Gating, resets, faults
//! - **Gating**: a pose whose squared Mahalanobis distance (its NIS) exceeds
//!   [`FusionConfig::gate_chi2`] is rejected and counted (`vo_rejected`).
//! - **A run of rejections** ([`FusionConfig::reanchor_after_rejections`] in a row in one map)
//!   means that the VO or the IMU went wrong, and the filter asks which: if the VO's own
//!   motion from the run's first pose to now agrees with the filter's (within
//!   [`FusionConfig::jump_rot_tol_rad`] and [`FusionConfig::jump_pos_tol_m`]), the VO jumped
//!   (a relocalisation it did not announce) and the map is re-anchored at the current state,
//!   keeping its scale (`vo_reanchors`); otherwise the IMU's integration is wrong and the
//!   navigation states are reset from the VO (below).
//! - **VO resets**: a new `map_id` is a new map: its pose, yaw and scale are unrelated to the
//!   old one. The map states are re-anchored from the current IMU state (state augmentation
//!   with the proper cross-covariance: the new map is as uncertain as the camera pose it is
//!   anchored to) and the scale goes back to its prior. The camera estimate does not jump:
//!   the IMU states are untouched and the first pose of the new map has zero innovation by
//!   construction; the scale re-converges from the motion (`vo_resets`).
//! - `Lost` VO poses are counted (`vo_lost`) and ignored; non-finite ones too (`vo_invalid`).
//! - **IMU faults**: a non-finite sample (`imu_non_finite`), an implausible one (beyond
//!   +-32 g or +-40 rad/s, `imu_out_of_range`) and one not later than the previous accepted
//!   one (`imu_out_of_order`) are dropped; a step longer than
//!   [`FusionConfig::imu_gap_periods`] nominal periods is counted (`imu_gaps`) and bridged.
//!   A reading at the rail of the sensor's range ([`FusionConfig::accel_full_scale_m_s2`],
//!   [`FusionConfig::gyro_full_scale_rad_s`]) is counted (`imu_saturated`) and used: nothing
//!   better is known, but the true motion was larger.
//!   A non-finite filter state (never seen; a guard) restarts the filter (`filter_resets`).
//! - **Unmeasured motion → navigation reset.** A step longer than
//!   [`FusionConfig::imu_reset_gap_s`] or a saturated reading marks the interval ending at that
//!   sample as unmeasured; a state propagated over it carries the mark. The next VO pose of
//!   the current map then resets the navigation states from the VO instead of updating them
//!   (`nav_resets`): attitude and position from the pose through the map (which stays: the VO
//!   did not fail), velocity from the map's previous pose when it is at most 0.25 s old (else
//!   zero with the start-up prior), fresh covariances uncorrelated with the map, the biases'
//!   covariance back to its turn-on value. Updating instead would have linearised about a
//!   state metres and tens of degrees off: the gate rejected the VO, the map was re-anchored
//!   at the wrong state, and the records said `tracked` while 0.2-1.1 m off (issue 16).
//! - **Consistency** (PX4 EKF2's innovation test ratios, over a window): once the map's scale
//!   is known, the mean NIS of the last [`NIS_WINDOW`] poses used above
//!   [`FusionConfig::nis_alarm_mean`] is an inconsistency (`nis_alarms`): a bias that jumped
//!   shows as innovations each small enough for the gate but too large together. The biases'
//!   covariance goes back to its turn-on value, so the filter re-learns them, and `Tracking`
//!   must be earned again. The clean filter's mean NIS is about 1.6 (the VO's noise is
//!   inflated, see [`FusionConfig::default`]; `egopose replay` prints it).

//! ## Aligning a new map (start-up)
//! At start-up the filter knows neither the wearer's velocity (prior 0 +- 1 m/s; a session may
//! start mid-stride) nor the map's scale (prior 1 +- 70 %), and its first VO updates linearise
//! about both. Usually that converges; on some starts it does not: the scale estimate runs
//! onto its positivity floor within a few poses and the gate then rejects the VO for good
//! (karate 135_03, 21-267 % of the path). So a map that begins while the velocity is still
//! unknown ([`FusionConfig::align_velocity_sigma_m_s`]) also gets a **visual-inertial
//! alignment**, in the manner of VINS-Mono's initialisation but linear and tiny. The filter
//! state just before the map was anchored is kept, with the map's first poses (up to
//! [`ALIGN_MAX`]). From [`FusionConfig::align_min_poses`] poses on, the snapshot is
//! dead-reckoned through the window's IMU samples (the filter's own propagation, no VO) and a
//! 7-unknown linear least-squares problem is solved:
//!
//! `s R_wm (z_k - z_0) - dv t_k - da t_k^2 / 2 = c_k - c_0`,
//!
//! where `z_k` are the VO positions, `c_k` the dead-reckoned camera positions, `t_k` the time
//! since the first pose, `R_wm` the anchor rotation, and the unknowns the scale `s`, the
//! velocity correction `dv` and a constant world acceleration error `da` (what a tilt or
//! accelerometer-bias error does to the gravity-compensated acceleration). `dv` and `da` get
//! weak priors. The scale's standard deviation comes from the fit's residuals.
//!
//! If the scale is known to [`FusionConfig::align_rel_sigma`], or the filter is failing on
//! the map (a pose gated out, or the scale at its floor), the map is **re-run from its first
//! pose**. The snapshot gets the fitted velocity and the tilt implied by `da`, the map is
//! anchored with the fitted scale (the usual prior width around it), and the window's poses go
//! through the ordinary update. The filter then starts from a linearisation point that agrees
//! with the data. A confident fit ends the window; a failure-triggered one leaves it open,
//! so a later, better fit can re-run the map again. A window that fills without either
//! changes nothing.
//!
//! Measured on training clips (`egopose fuse`, docs/fusion.md): the karate starts that lost
//! the scale go to 2.0-3.5 % of the path. Nothing gets worse: a VO reset of a converged filter
//! is not aligned (its velocity is known), and the reset test's step bound holds. The re-run
//! costs about one IMU step per buffered sample, at most once per triggering pose.
//!
//! ## Latency: a lagging filter and a re-propagated front
//! VO poses arrive tens of milliseconds after their image time. The filter proper (the
//! **core**: nominal state and covariance) is kept at the image time of the last VO pose
//! used; the IMU samples since then stay in a fixed ring ([`IMU_HISTORY`] samples, 2.56 s at
//! 400 Hz). A VO pose with image time `t` advances the core to exactly `t` (interpolating the
//! IMU reading at `t`), updates it there, and re-propagates a copy (the **front**) through the
//! buffered samples to the newest one, rewriting the output history from `t` on. Every IMU
//! sample propagates the front (state and covariance) and records the camera estimate at that
//! sample. So an update is applied at the time it was measured, and everything after it sees
//! it: the delayed-measurement problem solved exactly, at the cost of re-propagating about a
//! latency's worth of samples (~16) per VO pose. When no VO comes, the core is advanced so it
//! never lags the front by more than [`FusionConfig::max_vo_delay_s`]; a VO pose older than
//! the core is counted (`vo_late`) and dropped, and one newer than the newest IMU sample
//! waits (up to [`VO_PENDING`] poses) until the IMU has passed it.
//!
//! [`Fusion::camera_at`] interpolates the output history (linear position, slerp rotation) at
//! any time from the first estimate to the newest IMU sample, and extrapolates at constant
//! velocity and rate up to [`FusionConfig::max_extrapolation_s`] beyond it.
//!
//! ## Gauge
//! Yaw and the origin are unobservable from IMU and VO. They are fixed at initialisation: the
//! first [`FusionConfig::init_samples`] accelerometer samples (0.5 s at 400 Hz, about a step
//! of a walk, so the gait's accelerations largely cancel) are averaged for gravity, each
//! rotated by the integrated gyro into one frame first (the head turns meanwhile). Before that
//! there is no estimate (health none; the VO poses meanwhile are counted late). The world
//! origin is the camera's position at the end of that average, world +z is up (against the mean specific force),
//! and world +x is the horizontal direction of the camera's +x axis (the wearer's right), so
//! world +y is roughly the wearer's forward. The yaw is given a tiny initial variance and
//! drifts afterwards only as gyro and VO yaw drift allow; evaluations align yaw and translation
//! (never scale).
//!
//! ## Health
//! In the manner of ORB-SLAM3's OK / RECENTLY_LOST / LOST, with hysteresis:
//! - [`FusionHealth::Initialising`] until a VO map is anchored and its scale's standard
//!   deviation is below [`FusionConfig::scale_converged_rel_sigma`];
//! - [`FusionHealth::ImuOnly`] (coasting) when no VO pose was used within
//!   [`FusionConfig::coast_after_s`], or the IMU's motion is unmeasured since the last one (a
//!   long gap, saturation: the reset is pending);
//! - [`FusionHealth::Lost`] after [`FusionConfig::lost_after_s`] without VO;
//! - [`FusionHealth::Recovering`] after a navigation reset, a consistency alarm, a run of
//!   rejections or a coast, until [`FusionConfig::recover_poses`] VO poses in a row have been
//!   used: `Tracking` is earned, so the status does not flap between `tracked` and
//!   `coasting` while the filter re-converges;
//! - [`FusionHealth::Tracking`] otherwise.
//!
//! [`Fusion::camera_at`] between two estimates takes the worse of their healths: a time inside
//! an IMU gap is an interpolation of nothing measured.

//! ## Memory and determinism
//! [`Fusion`] is a fixed-size value (155,880 bytes, printed by `cargo test --test fusion_alloc
//! -- --nocapture`: the IMU ring and its unmeasured flags, the output ring, three filter states with their 22x22 f64
//! covariances, the alignment window); nothing allocates, the alignment included. Plain f64 arithmetic in a fixed order: the same inputs
//! give bit-identical outputs.
//!
//! ## Tuning and measured numbers
//! See [`FusionConfig::default`] for the figures and their sources; the measured accuracy is
//! in `docs/fusion.md` (`egopose fuse`).

mod eskf;

pub use eskf::{ALIGN_MAX, IMU_HISTORY, NIS_WINDOW, VO_PENDING};

use crate::hal::{ImuSample, VoPose};
use eskf::Core;

/// Standard gravity, m/s^2 (the simulator's figure).
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// Filter configuration: sensor noise, priors, gating, the camera-IMU extrinsic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FusionConfig {
    /// Nominal IMU rate, Hz (gap detection).
    pub imu_rate_hz: f64,
    /// Gravity magnitude, m/s^2.
    pub gravity_m_s2: f64,
    /// Rotation of `T_cam_imu` (the IMU in the camera frame), `[x, y, z, w]`.
    pub q_cam_imu: [f64; 4],
    /// Translation of `T_cam_imu`: the IMU's position in the camera frame, m.
    pub p_cam_imu: [f64; 3],
    /// Gyro white-noise density, rad/s/sqrt(Hz).
    pub gyro_noise_density: f64,
    /// Accelerometer white-noise density, m/s^2/sqrt(Hz).
    pub accel_noise_density: f64,
    /// Gyro bias random walk, rad/s^2/sqrt(Hz).
    pub gyro_bias_walk: f64,
    /// Accelerometer bias random walk, m/s^3/sqrt(Hz).
    pub accel_bias_walk: f64,
    /// Initial gyro bias standard deviation per axis, rad/s.
    pub gyro_bias_sigma0: f64,
    /// Initial accelerometer bias standard deviation per axis, m/s^2.
    pub accel_bias_sigma0: f64,
    /// Accelerometer samples averaged (gyro-compensated) to find gravity at start-up. 200
    /// (0.5 s): on 3 s walks 40 samples (0.1 s, tilted by the stride's accelerations) gave
    /// 2-82 % of the path, 200 gave 0.7-5.3 % (with the alignment; docs/fusion.md).
    pub init_samples: u32,
    /// Initial velocity standard deviation per axis, m/s (the wearer may already be walking).
    pub init_velocity_sigma_m_s: f64,
    /// Initial tilt (roll, pitch) standard deviation, rad (the mean specific force of a moving
    /// head is not exactly gravity). 0.5 rad: a dancing or fighting head accelerates by several
    /// m/s² while the start-up average is taken, and a tilt error outside the prior made every
    /// VO pose fail the gate for good (validation clips of dance, karate and playground
    /// climbing: 3,500-8,100 % trajectory error at 0.1 rad, 0.7-1.9 % at 0.5; walks unchanged
    /// within 0.4 points, `egopose fuse REC --set init_tilt_sigma_rad=X`).
    pub init_tilt_sigma_rad: f64,
    /// Initial yaw standard deviation, rad: the gauge, tiny.
    pub init_yaw_sigma_rad: f64,
    /// VO position noise per axis, metres (converted to map units by the scale estimate).
    pub vo_position_sigma_m: f64,
    /// VO rotation noise per axis, rad.
    pub vo_rotation_sigma_rad: f64,
    /// VO map yaw random walk about the camera, rad/sqrt(s).
    pub vo_yaw_walk_rad_per_sqrt_s: f64,
    /// VO map tilt random walk, rad/sqrt(s) (the VO model has none; a small floor).
    pub vo_tilt_walk_rad_per_sqrt_s: f64,
    /// VO map position drift, m^2 of variance per metre travelled.
    pub vo_drift_m2_per_m: f64,
    /// VO map position random-walk floor, m/sqrt(s) (drift while standing).
    pub vo_position_walk_m_per_sqrt_s: f64,
    /// Prior of a new map's scale, metres per map unit.
    pub scale_prior: f64,
    /// Standard deviation of a new map's scale, relative to [`FusionConfig::scale_prior`].
    pub scale_prior_rel_sigma: f64,
    /// Random walk of the scale, relative, 1/sqrt(s).
    pub scale_walk_rel_per_sqrt_s: f64,
    /// Gate: squared Mahalanobis distance of a 6-D VO innovation above which a pose is rejected
    /// (chi-square with 6 degrees of freedom: 22.5 is p = 0.001).
    pub gate_chi2: f64,
    /// Consecutive rejections in one map after which the map is re-anchored.
    pub reanchor_after_rejections: u32,
    /// The core never lags the newest IMU sample by more than this, s; older VO is dropped.
    pub max_vo_delay_s: f64,
    /// An IMU step longer than this many nominal periods is a gap.
    pub imu_gap_periods: f64,
    /// Health becomes `ImuOnly` this long after the last VO pose used, s.
    pub coast_after_s: f64,
    /// Health becomes `Lost` this long after the last VO pose used, s.
    pub lost_after_s: f64,
    /// Health leaves `Initialising` when the scale's relative standard deviation is below this.
    pub scale_converged_rel_sigma: f64,
    /// Poses of a new map before its visual-inertial alignment is tried (0: never align;
    /// see the module doc, "Aligning a new map").
    pub align_min_poses: u32,
    /// The alignment is applied once its scale's relative standard deviation is below this
    /// (or when its window of [`ALIGN_MAX`] poses is full).
    pub align_rel_sigma: f64,
    /// A new map is aligned only if the filter's velocity standard deviation (largest axis)
    /// at its first pose is above this, m/s: at start-up or after long coasting, not after a
    /// VO reset of a converged filter (which the filter handles without a jump).
    pub align_velocity_sigma_m_s: f64,
    /// [`Fusion::camera_at`] extrapolates at most this far beyond the newest IMU sample, s.
    pub max_extrapolation_s: f64,
    /// The accelerometer's full scale, m/s^2 (a reading at its rail is saturated).
    pub accel_full_scale_m_s2: f64,
    /// The gyro's full scale, rad/s.
    pub gyro_full_scale_rad_s: f64,
    /// A reading whose magnitude on any axis is at least this fraction of the full scale is
    /// saturated: the true value may be anywhere beyond it.
    pub saturation_fraction: f64,
    /// An IMU step longer than this, s, makes the navigation states (position, velocity,
    /// attitude) untrustworthy: the next VO pose resets them (module doc, "Health").
    pub imu_reset_gap_s: f64,
    /// The consistency check: a mean NIS over the last [`NIS_WINDOW`] VO poses above this
    /// (6 is a consistent filter's) is an inconsistency: the biases' covariance is inflated
    /// back to its turn-on value and `Tracking` must be earned again.
    pub nis_alarm_mean: f64,
    /// VO poses used in a row after a reset, a coast or an inconsistency before the health is
    /// `Tracking` again (hysteresis: 10 is 0.4 s at 25 Hz).
    pub recover_poses: u32,
    /// After [`FusionConfig::reanchor_after_rejections`] rejections, the VO's motion over the
    /// rejected run agrees with the filter's to within this rotation, rad, and
    /// [`FusionConfig::jump_pos_tol_m`]: the VO jumped (the map is re-anchored); otherwise
    /// the IMU is wrong (the navigation states are reset from the VO).
    pub jump_rot_tol_rad: f64,
    /// The position tolerance of that test, m (plus 5 % of the distance moved).
    pub jump_pos_tol_m: f64,
}

/// ICM-42688-P gyroscope noise density, 2.8 mdps/sqrt(Hz) (the simulator's figure).
pub const ICM42688P_GYRO_DENSITY_RAD_S: f64 = 2.8e-3 * core::f64::consts::PI / 180.0;
/// ICM-42688-P accelerometer noise density, 70 ug/sqrt(Hz).
pub const ICM42688P_ACCEL_DENSITY_M_S2: f64 = 70e-6 * STANDARD_GRAVITY;

impl Default for FusionConfig {
    /// The simulator's sensors (`sim::imu::ImuConfig::default`, `sim::vo::VoConfig::default`):
    /// the ICM-42688-P's densities and turn-on tolerances, the typical bias walks, the default
    /// `T_cam_imu`, and the VO's noise and drift, each inflated where the filter's model is
    /// simpler than the sensor's (noted per field). `tests/fusion.rs` checks that the base
    /// figures equal the simulator's.
    fn default() -> Self {
        let h = core::f64::consts::FRAC_1_SQRT_2;
        FusionConfig {
            imu_rate_hz: 400.0,
            gravity_m_s2: STANDARD_GRAVITY,
            // x_imu = -y_cam, y_imu = -x_cam, z_imu = -z_cam: a half turn about (1, -1, 0).
            q_cam_imu: [h, -h, 0.0, 0.0],
            p_cam_imu: [0.03, 0.01, 0.005],
            // Datasheet densities x2: the trapezoidal integration and the f32 samples add a
            // little, and an over-confident IMU makes the filter reject good VO.
            gyro_noise_density: 2.0 * ICM42688P_GYRO_DENSITY_RAD_S,
            accel_noise_density: 2.0 * ICM42688P_ACCEL_DENSITY_M_S2,
            gyro_bias_walk: 2.0e-5,
            accel_bias_walk: 3.0e-4,
            // Turn-on tolerances +-0.5 dps, +-20 mg, as 1.5 sigma margins.
            gyro_bias_sigma0: 0.75 * core::f64::consts::PI / 180.0,
            accel_bias_sigma0: 30e-3 * STANDARD_GRAVITY,
            init_samples: 200,
            init_velocity_sigma_m_s: 1.0,
            init_tilt_sigma_rad: 0.5,
            init_yaw_sigma_rad: 1e-3,
            // VO white noise 2 mm / 0.1 deg; doubled (the drift is correlated, not white).
            vo_position_sigma_m: 0.004,
            vo_rotation_sigma_rad: 0.2 * core::f64::consts::PI / 180.0,
            vo_yaw_walk_rad_per_sqrt_s: 0.3 * core::f64::consts::PI / 180.0,
            vo_tilt_walk_rad_per_sqrt_s: 0.02 * core::f64::consts::PI / 180.0,
            // The VO's drift is 1 %/m correlated over 10 m, which a random walk fits badly: a
            // walk loose enough for it lets the map soak up motion the scale should explain
            // (scale errors of -2 to -6 % at 1e-3 m^2/m). Tuned on 8 seeds of the CMU 131_01
            // walk: 3e-5 gives |scale error| < 0.3 % (see docs/fusion.md).
            vo_drift_m2_per_m: 3e-5,
            vo_position_walk_m_per_sqrt_s: 1e-3,
            scale_prior: 1.0,
            // The VO's scale is anywhere in (0.5, 2) map units per metre.
            scale_prior_rel_sigma: 0.7,
            scale_walk_rel_per_sqrt_s: 1e-4,
            gate_chi2: 30.0,
            reanchor_after_rejections: 10,
            max_vo_delay_s: 0.5,
            imu_gap_periods: 2.5,
            coast_after_s: 0.3,
            lost_after_s: 3.0,
            // 12 %: tracked from 1.04-1.52 s after the start instead of 1.56-2.28 s (3 %) on 8
            // tune runs (walk 131_02, dance 94_04 and 60_01, karate 135_03, punch 002_05,
            // playground 001_14), Global MPJPE over the tracked frames -0.9 to +1.6 mm;
            // 20 % cost up to 2.7 mm (`egopose replay --fusion-set`, docs/reliability.md).
            scale_converged_rel_sigma: 0.12,
            align_min_poses: 8,
            align_rel_sigma: 0.05,
            align_velocity_sigma_m_s: 0.2,
            max_extrapolation_s: 0.05,
            // ICM-42688-P at its widest ranges.
            accel_full_scale_m_s2: 16.0 * STANDARD_GRAVITY,
            gyro_full_scale_rad_s: 2000.0 * core::f64::consts::PI / 180.0,
            saturation_fraction: 0.98,
            // 20 periods: a 50 ms hold of the last reading mid-stride is a velocity error of
            // up to ~0.25 m/s, more than the filter's covariance step models.
            imu_reset_gap_s: 0.05,
            nis_alarm_mean: 6.0,
            recover_poses: 10,
            // 4 sigma of two VO poses' relative rotation (0.1 deg each) and a few of their
            // relative position (2 mm each) plus the filter's drift over 0.4 s.
            jump_rot_tol_rad: 0.01,
            jump_pos_tol_m: 0.03,
        }
    }
}

/// How far the output can be trusted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FusionHealth {
    /// Gravity found, but no VO map yet or its scale not yet converged: pose and scale are
    /// rough.
    Initialising,
    /// VO poses are being used.
    Tracking,
    /// VO lost or gated out for a while: coasting on the IMU.
    ImuOnly,
    /// No VO for long: the position is unreliable.
    Lost,
    /// VO is used again after a fault (a reset, a coast, an inconsistency), but tracking is not
    /// yet earned ([`FusionConfig::recover_poses`] poses in a row).
    Recovering,
}

/// The fused camera pose at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CameraEstimate {
    /// The time asked for, ns.
    pub t_ns: i64,
    /// Camera position in the world, m.
    pub p_world_cam: [f32; 3],
    /// `q_world_cam`, `[x, y, z, w]`.
    pub q_world_cam: [f32; 4],
    /// The current VO map's scale, metres per VO unit (the prior before any map).
    pub scale: f32,
    /// Variances of the camera position, world x y z, m^2.
    pub cov_p_m2: [f32; 3],
    /// Variances of the camera orientation error about world x, y (tilt) and z (yaw), rad^2.
    pub cov_theta_rad2: [f32; 3],
    /// Health of the estimate.
    pub health: FusionHealth,
    /// The VO map the scale belongs to (`None` before the first map).
    pub map_id: Option<u32>,
}

/// What the filter has seen and done; every fault is counted, none panics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FusionCounters {
    /// IMU samples accepted.
    pub imu_samples: u64,
    /// Steps between accepted IMU samples longer than the gap threshold.
    pub imu_gaps: u64,
    /// IMU samples not later than the previous accepted one (dropped).
    pub imu_out_of_order: u64,
    /// IMU samples with a NaN or infinite value (dropped).
    pub imu_non_finite: u64,
    /// IMU samples beyond +-32 g or +-40 rad/s (dropped).
    pub imu_out_of_range: u64,
    /// VO poses received.
    pub vo_received: u64,
    /// VO poses used in an update.
    pub vo_used: u64,
    /// VO poses rejected by the innovation gate.
    pub vo_rejected: u64,
    /// VO poses in state `Lost` (ignored).
    pub vo_lost: u64,
    /// VO poses with non-finite values or a non-unit quaternion (ignored).
    pub vo_invalid: u64,
    /// VO poses older than the filter's lag window, out of order, or before initialisation
    /// (dropped).
    pub vo_late: u64,
    /// VO poses dropped because the pending queue (VO ahead of the IMU) was full.
    pub vo_dropped: u64,
    /// New VO maps (`map_id` changes, the first map included).
    pub vo_resets: u64,
    /// Maps re-anchored after repeated gate rejections (an unannounced VO jump).
    pub vo_reanchors: u64,
    /// New maps re-run from their first pose after the visual-inertial alignment.
    pub vo_alignments: u64,
    /// Filter restarts after a non-finite state.
    pub filter_resets: u64,
    /// IMU samples at the rail of their range (used, but the navigation states are reset
    /// from the next VO pose).
    pub imu_saturated: u64,
    /// Navigation states reset from a VO pose (after a long IMU gap, a saturated reading, or
    /// a run of rejections the VO's own motion does not explain).
    pub nav_resets: u64,
    /// Consistency alarms: the mean NIS over a window above [`FusionConfig::nis_alarm_mean`].
    pub nis_alarms: u64,
    /// Sum of the NIS of the VO poses used, times 1000 (their mean: a consistent filter's is
    /// 6).
    pub nis_milli_sum: u64,
}

/// The fusion filter: feed IMU samples and VO poses in arrival order, ask for the camera pose
/// at any recent time. Fixed size, no heap (see the module doc).
#[derive(Clone)]
pub struct Fusion {
    core: Core,
}

impl Fusion {
    /// A filter with this configuration, waiting for its first IMU samples.
    pub fn new(cfg: &FusionConfig) -> Fusion {
        Fusion {
            core: Core::new(cfg),
        }
    }

    /// One IMU sample, in arrival order. Faults are counted, never panic.
    pub fn push_imu(&mut self, s: &ImuSample) {
        self.core.push_imu(s);
    }

    /// One VO pose, in arrival order (`t_ns` is the image time, earlier than its arrival).
    pub fn push_vo(&mut self, vo: &VoPose) {
        self.core.push_vo(vo);
    }

    /// The camera estimate at `t_ns`: any time from the first estimate up to the newest IMU
    /// sample (plus [`FusionConfig::max_extrapolation_s`]) within the last [`IMU_HISTORY`]
    /// samples. `None` before initialisation or outside that window.
    pub fn camera_at(&self, t_ns: i64) -> Option<CameraEstimate> {
        self.core.camera_at(t_ns)
    }

    /// The counters so far.
    pub fn counters(&self) -> FusionCounters {
        self.core.counters
    }

    /// Whether gravity has been found and estimates are available.
    pub fn is_initialised(&self) -> bool {
        self.core.is_initialised()
    }

    /// Time of the newest accepted IMU sample, ns.
    pub fn newest_imu_ns(&self) -> Option<i64> {
        self.core.newest_imu_ns()
    }

    /// The current estimates of the gyro and accelerometer biases (IMU frame) at the newest
    /// sample, rad/s and m/s^2.
    pub fn biases(&self) -> Option<([f64; 3], [f64; 3])> {
        self.core.biases()
    }

    /// The current gravity direction in the IMU frame (unit, pointing down) at the newest
    /// sample: what the filter believes `R_world_imu^T (0, 0, -1)` is.
    pub fn gravity_in_imu(&self) -> Option<[f64; 3]> {
        self.core.gravity_in_imu()
    }
}

//! The camera module: what a real fisheye module adds to the basic sensor of
//! [`super::scene::Sensor`] (issue 18, item 2), for `--sensor module`.
//!
//! The basic sensor draws every frame as an instant, all rows at once, at a fixed gain. A real
//! module does not:
//! - **Auto-exposure.** It meters the frame and sets the exposure time, and beyond the longest
//!   exposure it allows, the analogue gain, so that the mean signal reaches its target. A dim
//!   room therefore gets a long exposure (more motion blur) and then a high gain (more noise).
//! - **Gain-dependent noise.** Shot noise follows the collected signal and a part of the read
//!   noise comes before the analogue gain, so both grow with the gain: the variance of a pixel
//!   of (gained, linear) value `v` is `σ_read² (1 - p + p g²) + g k_shot v`, with the basic
//!   sensor's `σ_read` and `k_shot` and `p` = [`super::render::PRE_GAIN_READ`]; at `g = 1` it is
//!   the basic sensor's.
//! - **Motion blur.** Each row integrates the scene over the exposure time: the average of
//!   `K` sub-exposures at evenly spread times, the body and the camera moved to each.
//! - **Rolling shutter.** The rows are read one after the other over the readout time, so each
//!   row sees the scene at its own time; drawn in [`BANDS`] bands of rows, each at its band's
//!   middle time.
//! - **Blur towards the edge of the circle.** A fisheye is sharpest at its centre: the image is
//!   mixed with a 5-tap binomial blur of itself by `edge_blur · r⁴`.
//!
//! A frame's time, the one its labels are for, is the middle of the exposure of the crop's middle
//! row; so the labels are exactly those the basic sensor gives for the same frame.
//!
//! The ranges below are set by hand to cover common modules (rolling-shutter CMOS with a 5-30 ms
//! readout, or a global shutter; indoor exposures up to a 33 ms frame period; analogue gains up to 2-8x), not
//! fitted to a particular module: no real module's raw data is in `../shared/data`.
//!
//! The settings come from their own stream ([`Stream::Module`]), so a scene's subject, room and
//! basic sensor are those of the same seed without the module.
use super::{Stream, rng};
use crate::skeleton::NUM_JOINTS;
use crate::tools::mocap::Clip;
use crate::tools::mocap::rig::RigidPose;
use glam::DVec3;
use rand::RngExt;

/// Bands of rows drawn at their own time under a rolling shutter.
pub const BANDS: usize = 8;

/// The exposure the basic sensor's brightness stands for, seconds: a module frame exposed for
/// this long at illuminance 1 and gain 1 collects the basic sensor's signal (before its gain).
pub const REFERENCE_EXPOSURE_S: f32 = 0.008;

/// The shortest exposure the auto-exposure sets, seconds.
pub const MIN_EXPOSURE_S: f32 = 0.0001;

/// The longest time between two sub-exposures of the motion blur, seconds; at most
/// [`MAX_SUBFRAMES`] of them.
pub const SUBFRAME_STEP_S: f32 = 0.004;

/// The most sub-exposures of one frame.
pub const MAX_SUBFRAMES: usize = 6;

/// A camera module's settings (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Module {
    /// The scene's light relative to the basic sensor's rooms (1 = as bright).
    pub illuminance: f32,
    /// The auto-exposure's target: the mean linear signal inside the image circle.
    pub ae_target: f32,
    /// The longest exposure the auto-exposure uses before it raises the gain, seconds.
    pub max_exposure_s: f32,
    /// The highest analogue gain.
    pub max_gain: f32,
    /// Time from reading the crop's first row to its last, seconds; 0 is a global shutter.
    pub readout_s: f32,
    /// Blur towards the edge: the weight of the blurred image at the circle's rim (`r⁴` law).
    pub edge_blur: f32,
}

impl Module {
    /// A module with no effect of its own beyond the auto-exposure: global shutter, no edge blur,
    /// exposures short enough for no motion blur to show (at most one sub-exposure).
    pub fn still() -> Module {
        Module {
            illuminance: 1.0,
            ae_target: 0.2,
            max_exposure_s: SUBFRAME_STEP_S,
            max_gain: 16.0,
            readout_s: 0.0,
            edge_blur: 0.0,
        }
    }

    /// Samples the settings of clip `clip_id`'s module from `seed`.
    pub fn sample(seed: u64, clip_id: u64) -> Module {
        let mut r = rng(seed, clip_id, 0, Stream::Module);
        // Log-uniform light, 0.1-1.5 of the basic rooms': a dim corridor to a bright office.
        let illuminance = (r.random_range(0.1f32.ln()..1.5f32.ln())).exp();
        let ae_target = r.random_range(0.12..0.3);
        let max_exposure_s = r.random_range(0.008..0.033);
        let max_gain = r.random_range(2.0..8.0);
        let readout_s = if r.random_bool(0.25) {
            0.0
        } else {
            r.random_range(0.005..0.03)
        };
        let edge_blur = r.random_range(0.2..1.0);
        Module {
            illuminance,
            ae_target,
            max_exposure_s,
            max_gain,
            readout_s,
            edge_blur,
        }
    }

    /// The settings as JSON, as a dataset shard's `meta.json` `module` and a session's
    /// `sensor_module` metadata hold them.
    pub fn settings_json(&self) -> serde_json::Value {
        serde_json::json!({
            "illuminance": self.illuminance,
            "ae_target": self.ae_target,
            "max_exposure_s": self.max_exposure_s,
            "max_gain": self.max_gain,
            "readout_s": self.readout_s,
            "edge_blur": self.edge_blur,
        })
    }

    /// What the auto-exposure sets for a frame whose metered mean is `metered` at the
    /// reference exposure, illuminance 1 and gain 1: the exposure first, then the gain.
    pub fn expose(&self, metered: f32) -> Exposure {
        let need = if metered > 0.0 {
            self.ae_target / (metered * self.illuminance)
        } else {
            f32::INFINITY
        };
        let exposure_s = (need * REFERENCE_EXPOSURE_S).clamp(MIN_EXPOSURE_S, self.max_exposure_s);
        let gain = (need * REFERENCE_EXPOSURE_S / exposure_s).clamp(1.0, self.max_gain);
        Exposure {
            exposure_s,
            gain,
            signal_scale: self.illuminance * exposure_s / REFERENCE_EXPOSURE_S * gain,
        }
    }

    /// The sub-exposures of a frame exposed for `exposure_s`.
    pub fn subframes(exposure_s: f32) -> usize {
        ((exposure_s / SUBFRAME_STEP_S).ceil() as usize).clamp(1, MAX_SUBFRAMES)
    }

    /// The time of sub-exposure `k` of `subframes` in row band `band` of [`BANDS`] (or of the
    /// only band under a global shutter), relative to the frame's time, seconds.
    pub fn time_of(&self, exposure_s: f32, subframes: usize, k: usize, band: usize) -> f32 {
        let bands = self.bands();
        let row = self.readout_s * ((band as f32 + 0.5) / bands as f32 - 0.5);
        row + exposure_s * ((k as f32 + 0.5) / subframes as f32 - 0.5)
    }

    /// Row bands drawn at their own time: [`BANDS`] under a rolling shutter, else 1.
    pub fn bands(&self) -> usize {
        if self.readout_s > 0.0 { BANDS } else { 1 }
    }
}

/// What the auto-exposure chose for one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    /// Exposure time, seconds.
    pub exposure_s: f32,
    /// Analogue gain (1 or more).
    pub gain: f32,
    /// The factor from the basic sensor's linear signal at gain 1 to this frame's.
    pub signal_scale: f32,
}

/// The pose of a clip between its frames: joints and camera at time `frame f + dt_s`,
/// interpolated linearly (the camera's rotation by slerp) and held at the clip's ends. Panics on
/// a clip without frames, which the import never gives.
pub fn clip_pose_at(clip: &Clip, f: usize, dt_s: f32) -> ([[f32; 3]; NUM_JOINTS], RigidPose) {
    let n = clip.frames.len();
    let x = (f as f64 + dt_s as f64 * clip.fps).clamp(0.0, (n - 1) as f64);
    let i = (x.floor() as usize).min(n - 1);
    let (a, b) = (&clip.frames[i], &clip.frames[(i + 1).min(n - 1)]);
    let w = (x - i as f64) as f32;
    let mut joints = a.joints_world;
    for (p, q) in joints.iter_mut().zip(&b.joints_world) {
        for (u, v) in p.iter_mut().zip(q) {
            *u += (v - *u) * w;
        }
    }
    let cam = RigidPose {
        rotation: a
            .t_world_cam
            .rotation
            .slerp(b.t_world_cam.rotation, w as f64),
        translation: a
            .t_world_cam
            .translation
            .lerp(b.t_world_cam.translation, w as f64),
    };
    (joints, cam)
}

/// The pose at `dt` of a frame whose recorded pose `(raw_joints, raw_cam)` was changed into
/// `(joints, cam)` (limb mixing, the upright diagnostic): the recorded motion from the frame to
/// `dt`, `(raw_joints_dt, raw_cam_dt)`, carried over. The change is taken as the rigid motion
/// `T = cam · raw_cam⁻¹` plus a per-joint offset, so each joint moves as its recorded one does
/// (exact for a rigid change such as the upright turn; a mixed limb moves as the clip's own).
pub fn carry_motion(
    joints: &[[f32; 3]; NUM_JOINTS],
    cam: &RigidPose,
    raw_joints: &[[f32; 3]; NUM_JOINTS],
    raw_cam: &RigidPose,
    raw_joints_dt: &[[f32; 3]; NUM_JOINTS],
    raw_cam_dt: &RigidPose,
) -> ([[f32; 3]; NUM_JOINTS], RigidPose) {
    let t = cam.mul(&raw_cam.inverse());
    let v = |p: &[f32; 3]| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let mut out = *joints;
    for ((o, r0), r1) in out.iter_mut().zip(raw_joints).zip(raw_joints_dt) {
        let d = t.rotation * (v(r1) - v(r0));
        for (u, dv) in o.iter_mut().zip([d.x, d.y, d.z]) {
            *u += dv as f32;
        }
    }
    let cam_dt = t.mul(raw_cam_dt);
    (out, cam_dt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exposure_comes_first_then_the_gain() {
        let m = Module {
            illuminance: 1.0,
            ae_target: 0.2,
            max_exposure_s: 0.02,
            max_gain: 8.0,
            readout_s: 0.0,
            edge_blur: 0.0,
        };
        // Metered 0.2 at the reference: the reference exposure, gain 1.
        let e = m.expose(0.2);
        assert!((e.exposure_s - REFERENCE_EXPOSURE_S).abs() < 1e-7);
        assert_eq!(e.gain, 1.0);
        assert!((e.signal_scale - 1.0).abs() < 1e-6);
        // A bright frame: shorter exposure, still gain 1.
        let e = m.expose(0.8);
        assert!((e.exposure_s - 0.002).abs() < 1e-7 && e.gain == 1.0);
        // Ten times dimmer: the longest exposure (20 ms, 2.5x), then 4x of gain.
        let dim = Module {
            illuminance: 0.1,
            ..m
        };
        let e = dim.expose(0.2);
        assert!((e.exposure_s - 0.02).abs() < 1e-7);
        assert!((e.gain - 4.0).abs() < 1e-5, "{e:?}");
        assert!((e.signal_scale - 1.0).abs() < 1e-5);
        // Darker still: the gain stops at its maximum and the frame stays dark.
        let e = Module {
            illuminance: 0.01,
            ..m
        }
        .expose(0.2);
        assert_eq!(e.gain, 8.0);
        assert!(e.signal_scale < 0.5);
        // A black frame: the longest exposure and the highest gain, not a NaN.
        let e = m.expose(0.0);
        assert!(e.exposure_s == 0.02 && e.gain == 8.0);
    }

    #[test]
    fn sub_exposures_span_the_exposure_and_bands_the_readout() {
        let m = Module {
            readout_s: 0.016,
            ..Module::still()
        };
        assert_eq!(Module::subframes(0.0001), 1);
        assert_eq!(Module::subframes(0.01), 3);
        assert_eq!(Module::subframes(1.0), MAX_SUBFRAMES);
        let k = Module::subframes(0.01);
        // Symmetric about the frame's time: the first and last sub-exposures of the first and
        // last bands.
        let first = m.time_of(0.01, k, 0, 0);
        let last = m.time_of(0.01, k, k - 1, BANDS - 1);
        assert!((first + last).abs() < 1e-7);
        assert!((last - first - (0.016 * 7.0 / 8.0 + 0.01 * 2.0 / 3.0)).abs() < 1e-6);
        // A global shutter has one band, every row at the same times.
        assert_eq!(Module::still().bands(), 1);
        assert_eq!(m.bands(), BANDS);
    }

    #[test]
    fn sampled_modules_are_reproducible_and_in_range() {
        let mut global = 0;
        for c in 0..200u64 {
            let m = Module::sample(3, c);
            assert_eq!(m, Module::sample(3, c));
            assert!((0.1..1.5).contains(&m.illuminance));
            assert!((0.008..0.033).contains(&m.max_exposure_s));
            assert!(m.readout_s == 0.0 || (0.005..0.03).contains(&m.readout_s));
            global += (m.readout_s == 0.0) as usize;
        }
        assert!(
            (30..75).contains(&global),
            "{global} global shutters of 200"
        );
        assert_ne!(Module::sample(3, 1), Module::sample(4, 1));
    }
}

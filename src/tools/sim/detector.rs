//! A local pose "model" synthesised from ground truth: the noisy detector of evaluation mode (b).
//!
//! The paper's baseline is Mo2Cap2's detector on real footage (PA-MPJPE about 100 mm on its
//! dataset). To evaluate the rest of the method without that network, [`NoisyDetector`]
//! implements [`LocalModel`] from the frame's ground-truth camera-frame joints (a
//! [`JointTruth`] table given at construction and looked up by the frame's sequence number) and
//! writes what a detector would: 15 heatmaps and 15 joint depths ([`LocalOutput`], the ONNX
//! contract). Its error model:
//!
//! - **2D and depth separately.** Each heatmap is a unit-peak Gaussian around the projection of
//!   `p + e₂` (a lateral 3D error), and the depth is `|p| + e_d`. 2D detection is the better
//!   half of a real detector, so `σ₂ = 0.5 σ` and `σ_d = σ` for a joint's noise level `σ`
//!   (the decoded 3D joint `ray(argmax) · depth` then errs mostly along the ray).
//! - **Per-joint noise level** `σ = sigma_m · (lower_body_gain for hips, knees, ankles, toes) ·
//!   (occluded_gain when the joint is hidden by the body)`. Occlusion is a geometric test on the
//!   truth itself ([`body_occlusion`]): the ray from the camera to the joint passing through a
//!   capsule of another body part (torso, arms, thighs, shins) before the joint. Legs are far
//!   from a head-mounted camera and often behind the torso or the other leg, so both gains
//!   make the lower body heavier, as in Mo2Cap2's per-joint errors.
//! - **Temporally correlated.** A real network errs alike on similar consecutive images: each
//!   error is `√(1 − w) ·` an AR(1) process with correlation time `tau_s` plus `√w ·` white
//!   noise (`w = white_fraction`). With white noise only, Gaussian smoothing would remove most
//!   of the error, which it does not on real detections (the paper's +Smooth row gains 6 %).
//! - **Outliers.** With probability `outlier_prob` (times `occluded_gain` when occluded) a
//!   joint's detection is off by 15-30 cm (3D) for that frame (a limb swap, a wrong blob).
//! - **Heatmaps spread where uncertain**: Gaussian width `σ_cells = 1 + 2 · σ / 5 cm`, peak 1
//!   (0.6 when occluded, so the solver's reprojection term trusts it less); a joint that does
//!   not project gets an empty map (no image evidence) and its depth.
//!
//! `sigma_m` was calibrated with `egopose solve eval --data ../shared/data --part all` (all 25
//! validation clips of `models/train/split.toml`, 8430 frames; walking among them: cmu_cc3
//! 003_02, DeepMimic jog, cmu_jump 09_06 and 16_38) so that the raw detections' PA-MPJPE is
//! about 100 mm, like Mo2Cap2 + SLAM in the paper: σ = 4.5 cm gave 77.6 mm, σ = 6 cm
//! ([`NoisyConfig::MO2CAP2`]) gives noisy 100.3, +Smooth 82.0, prior only 65.3, local solve
//! 55.5 mm PA-MPJPE. Smoothing gains 18 % here against the paper's 6 %: the detector's errors
//! are still less correlated in time than a real network's (a smaller `white_fraction` or a
//! longer `tau_s` would close that; not tuned yet).
//!
//! Easier than the real CNN (issue 17): with it the method removes about three times the error
//! it removes from the shipped CNN's output. `scripts/fitted_detector.py` (mode b',
//! `docs/fitted_detector.md`) is a model fitted to the CNN's own errors: a pull towards the mean
//! pose, errors correlated across joints, bad spells, left/right swaps, and peaks that come from
//! the drawn error, not the truth.
//!
//! Deterministic: one ChaCha8 stream from the seed, drawn in a fixed order per frame (all
//! joints, every draw taken whether used or not), so a replay is bit-identical. No heap after
//! [`NoisyDetector::new`], so the pipeline's zero-allocation test covers it.

use crate::camera::{Calibration, CropMap};
use crate::hal::{Frame, PixelFormat};
use crate::local::{HEATMAP_SIDE, INPUT_SIDE, J, LocalError, LocalModel, LocalOutput};
use crate::skeleton::Joint;
use crate::tools::truth::JointTruth;
use glam::{Vec2, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The error model's parameters (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoisyConfig {
    /// Base 3D noise level `σ` of a visible upper-body joint, metres.
    pub sigma_m: f32,
    /// Factor on `σ` for the lower body.
    pub lower_body_gain: f32,
    /// Factor on `σ` (and on the outlier probability) for a joint occluded by the body.
    pub occluded_gain: f32,
    /// Correlation time of the correlated part, seconds.
    pub tau_s: f32,
    /// Share of the error variance that is white (frame to frame independent), in `[0, 1]`.
    pub white_fraction: f32,
    /// Probability per joint and frame of an outlier (visible joints).
    pub outlier_prob: f32,
}

impl NoisyConfig {
    /// Calibrated to a raw PA-MPJPE of about 100 mm on the validation clips (module doc).
    pub const MO2CAP2: NoisyConfig = NoisyConfig {
        sigma_m: 0.06,
        lower_body_gain: 1.6,
        occluded_gain: 1.5,
        tau_s: 0.3,
        white_fraction: 0.35,
        outlier_prob: 0.02,
    };

    /// `None` when a parameter is out of range (negative, non-finite, a fraction outside
    /// `[0, 1]`); otherwise the config.
    pub fn checked(self) -> Option<NoisyConfig> {
        let pos = |v: f32| v.is_finite() && v >= 0.0;
        let frac = |v: f32| (0.0..=1.0).contains(&v);
        (pos(self.sigma_m)
            && pos(self.lower_body_gain)
            && pos(self.occluded_gain)
            && self.tau_s.is_finite()
            && self.tau_s > 0.0
            && frac(self.white_fraction)
            && frac(self.outlier_prob))
        .then_some(self)
    }
}

impl Default for NoisyConfig {
    fn default() -> Self {
        Self::MO2CAP2
    }
}

/// The ground truth of the frame being inferred.
#[derive(Clone, Copy, Debug)]
struct Truth {
    t_ns: i64,
    joints_cam: [[f32; 3]; J],
}

/// The noisy detector (module doc). Owns its RNG and the correlated error state.
#[derive(Clone, Debug)]
pub struct NoisyDetector {
    cfg: NoisyConfig,
    calib: Calibration,
    crop: CropMap,
    rng: ChaCha8Rng,
    truth: JointTruth,
    /// Correlated parts: lateral 3D error (unit variance per axis) and depth error, per joint.
    state_lat: [Vec3; J],
    state_depth: [f32; J],
    last_t_ns: Option<i64>,
    /// Frames inferred.
    frames: u64,
}

impl NoisyDetector {
    /// A detector for frames of `calib`'s camera at the model's input side
    /// ([`INPUT_SIDE`]), seeded with `seed`, that knows the camera-frame joints of the frames in
    /// `truth` (a frame it has no truth for is a runtime failure, `invalid:model_failure`).
    pub fn new(
        calib: &Calibration,
        cfg: NoisyConfig,
        seed: u64,
        truth: JointTruth,
    ) -> NoisyDetector {
        NoisyDetector {
            cfg,
            calib: *calib,
            crop: CropMap::new(calib, INPUT_SIDE as u32),
            rng: ChaCha8Rng::seed_from_u64(seed),
            truth,
            state_lat: [Vec3::ZERO; J],
            state_depth: [0.0; J],
            last_t_ns: None,
            frames: 0,
        }
    }

    /// The error model.
    pub fn config(&self) -> &NoisyConfig {
        &self.cfg
    }

    /// The crop geometry its heatmaps are in.
    pub fn crop(&self) -> CropMap {
        self.crop
    }

    /// Frames inferred so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    fn gauss(&mut self) -> f32 {
        let v: f64 = StandardNormal.sample(&mut self.rng);
        v as f32
    }

    fn gauss3(&mut self) -> Vec3 {
        Vec3::new(self.gauss(), self.gauss(), self.gauss())
    }

    /// Synthesises one frame's output from `truth` into `out`.
    #[allow(clippy::needless_range_loop)] // j indexes five per-joint arrays
    fn synthesize(&mut self, truth: &Truth, out: &mut LocalOutput) {
        let c = self.cfg;
        // AR(1) coefficient over the time since the previous frame (a gap decorrelates more).
        let dt_s = self
            .last_t_ns
            .map_or(f32::INFINITY, |t| (truth.t_ns - t) as f32 * 1e-9)
            .max(0.0);
        let rho = libm::expf(-dt_s / c.tau_s);
        let innov = libm::sqrtf((1.0 - rho * rho).max(0.0));
        self.last_t_ns = Some(truth.t_ns);
        let occluded = body_occlusion(&truth.joints_cam);
        let (w_white, w_corr) = (
            libm::sqrtf(c.white_fraction),
            libm::sqrtf(1.0 - c.white_fraction),
        );
        out.heatmaps.fill(0.0);
        // What a joint's visibility does to it is in its heatmap's peak (the model's own
        // error process), as for a CNN without a visibility head.
        out.visibility = [1.0; J];
        for j in 0..J {
            // Every draw is taken for every joint, in a fixed order: the stream's position
            // never depends on the data.
            let n_lat = self.gauss3();
            let n_depth = self.gauss();
            let white_lat = self.gauss3();
            let white_depth = self.gauss();
            let u_outlier: f32 = self.rng.random();
            let dir_outlier = self.gauss3();
            let mag_outlier: f32 = self.rng.random();
            self.state_lat[j] = rho * self.state_lat[j] + innov * n_lat;
            self.state_depth[j] = rho * self.state_depth[j] + innov * n_depth;

            let lower = Joint::ALL[j].is_lower_body();
            let occ = occluded[j];
            let sigma = c.sigma_m
                * if lower { c.lower_body_gain } else { 1.0 }
                * if occ { c.occluded_gain } else { 1.0 };
            let p = Vec3::from(truth.joints_cam[j]);
            let mut e2 = 0.5 * sigma * (w_corr * self.state_lat[j] + w_white * white_lat);
            let mut ed = sigma * (w_corr * self.state_depth[j] + w_white * white_depth);
            let p_out = c.outlier_prob * if occ { c.occluded_gain } else { 1.0 };
            if u_outlier < p_out {
                let off = dir_outlier.normalize_or(Vec3::X) * (0.15 + 0.15 * mag_outlier);
                let radial = p.normalize_or(Vec3::Z);
                ed += off.dot(radial);
                e2 += off - off.dot(radial) * radial;
            }
            out.depth_m[j] = (p.length() + ed).max(0.05);
            let Some(px) = self.calib.project(p + e2) else {
                continue;
            };
            if !self.calib.is_inside_image_circle(px) {
                continue;
            }
            let q = self.crop.to_crop(px);
            let k = HEATMAP_SIDE as f32 / INPUT_SIDE as f32;
            let h = (q + Vec2::splat(0.5)) * k - Vec2::splat(0.5);
            let sig_cells = 1.0 + 2.0 * sigma / 0.05;
            let peak = if occ { 0.6 } else { 1.0 };
            let start = j * HEATMAP_SIDE * HEATMAP_SIDE;
            splat_gaussian(
                &mut out.heatmaps[start..start + HEATMAP_SIDE * HEATMAP_SIDE],
                h,
                sig_cells,
                peak,
            );
        }
    }
}

/// Adds a Gaussian of width `sigma` cells and height `peak` at heatmap coordinates `c` to a
/// `HEATMAP_SIDE²` map (±4σ support).
fn splat_gaussian(map: &mut [f32], c: Vec2, sigma: f32, peak: f32) {
    let w = HEATMAP_SIDE as i32;
    let r = libm::ceilf(4.0 * sigma) as i32;
    let (cx, cy) = (libm::roundf(c.x) as i32, libm::roundf(c.y) as i32);
    let inv = 1.0 / (2.0 * sigma * sigma);
    for row in (cy - r).max(0)..(cy + r + 1).min(w) {
        let dy = row as f32 - c.y;
        for col in (cx - r).max(0)..(cx + r + 1).min(w) {
            let dx = col as f32 - c.x;
            map[(row * w + col) as usize] = peak * libm::expf(-(dx * dx + dy * dy) * inv);
        }
    }
}

impl LocalModel for NoisyDetector {
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        // The same frames the real model accepts: the crop, GREY8 (a `Frame`'s bytes always
        // fit its geometry).
        if frame.width() != INPUT_SIDE as u32
            || frame.height() != INPUT_SIDE as u32
            || frame.format() != PixelFormat::Grey8
            || frame.is_corrupt()
        {
            return Err(LocalError::BadFrame {
                width: frame.width(),
                height: frame.height(),
                format: frame.format().code(),
            });
        }
        // Without this frame's truth there is nothing to synthesise from: a runtime failure.
        let Some(joints_cam) = self.truth.get(frame.seq()).copied() else {
            return Err(LocalError::Runtime);
        };
        let truth = Truth {
            t_ns: frame.t_ns(),
            joints_cam,
        };
        if !truth.joints_cam.iter().flatten().all(|v| v.is_finite()) {
            return Err(LocalError::NonFinite);
        }
        self.synthesize(&truth, out);
        self.frames += 1;
        Ok(())
    }
}

/// Radii of the body capsules of the occlusion test, metres (a slim adult).
const TORSO_R: f32 = 0.13;
const UPPER_ARM_R: f32 = 0.045;
const FOREARM_R: f32 = 0.035;
const THIGH_R: f32 = 0.07;
const SHIN_R: f32 = 0.05;

/// Which joints the body hides from the camera (at the camera-frame origin): the segment from
/// the camera to joint `j` passes within a capsule's radius of another part's axis, before
/// reaching `j` (less the part's radius). A joint's own limbs and the torso for the neck,
/// shoulders and hips (which sit on it) do not count.
pub fn body_occlusion(joints_cam: &[[f32; 3]; J]) -> [bool; J] {
    use Joint::*;
    let p = |k: Joint| Vec3::from(joints_cam[k as usize]);
    let hip_mid = 0.5 * (p(RHip) + p(LHip));
    // (a, b, radius, joints that belong to the part)
    let parts: [(Vec3, Vec3, f32, &[Joint]); 9] = [
        (
            p(Neck),
            hip_mid,
            TORSO_R,
            &[Neck, RShoulder, LShoulder, RHip, LHip],
        ),
        (p(RShoulder), p(RElbow), UPPER_ARM_R, &[RShoulder, RElbow]),
        (p(RElbow), p(RWrist), FOREARM_R, &[RElbow, RWrist]),
        (p(LShoulder), p(LElbow), UPPER_ARM_R, &[LShoulder, LElbow]),
        (p(LElbow), p(LWrist), FOREARM_R, &[LElbow, LWrist]),
        (p(RHip), p(RKnee), THIGH_R, &[RHip, RKnee]),
        (p(RKnee), p(RAnkle), SHIN_R, &[RKnee, RAnkle]),
        (p(LHip), p(LKnee), THIGH_R, &[LHip, LKnee]),
        (p(LKnee), p(LAnkle), SHIN_R, &[LKnee, LAnkle]),
    ];
    let mut out = [false; J];
    for (j, o) in out.iter_mut().enumerate() {
        let target = Vec3::from(joints_cam[j]);
        let d = target.length();
        if !target.is_finite() || d < 1e-3 {
            continue;
        }
        for &(a, b, r, own) in &parts {
            if own.iter().any(|k| *k as usize == j) {
                continue;
            }
            // The ray stops short of the joint by the radius so that touching parts do not hide it.
            let end = target * ((d - r).max(0.0) / d);
            let (dist, s_ray) = segment_distance(Vec3::ZERO, end, a, b);
            if dist < r && s_ray > 0.0 {
                *o = true;
                break;
            }
        }
    }
    out
}

/// Shortest distance between segments `[p0, p1]` and `[q0, q1]`, and the parameter along the
/// first one (0..1) of the closest point (Ericson, Real-Time Collision Detection, 5.1.9). Also
/// the limb-mixing check of [`super::mix`].
pub fn segment_distance(p0: Vec3, p1: Vec3, q0: Vec3, q1: Vec3) -> (f32, f32) {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    let (s, t);
    if a <= 1e-12 && e <= 1e-12 {
        return ((p0 - q0).length(), 0.0);
    }
    if a <= 1e-12 {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= 1e-12 {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let s0 = if denom > 1e-12 {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            } else {
                t = t0;
                s = s0;
            }
        }
    }
    (((p0 + d1 * s) - (q0 + d2 * t)).length(), s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::MEAN3D_CAM;

    fn frame(seq: u64, data: &[u8]) -> Frame<'_> {
        let s = INPUT_SIDE as u32;
        Frame::new_checked(
            seq,
            seq as i64 * 40_000_000,
            s,
            s,
            s,
            PixelFormat::Grey8,
            data,
        )
        .unwrap()
    }

    #[test]
    fn occlusion_test_sees_a_leg_behind_the_other_and_not_an_open_view() {
        // Straight down the camera axis: a point right behind another joint's capsule is hidden.
        let mut j = MEAN3D_CAM;
        // Nothing crosses the rays of the standard pose's upper body.
        let occ = body_occlusion(&j);
        assert!(!occ[Joint::Neck as usize] && !occ[Joint::RShoulder as usize]);
        // Put the left ankle exactly behind the right knee as seen from the camera.
        let knee = Vec3::from(j[Joint::RKnee as usize]);
        j[Joint::LAnkle as usize] = (knee * 1.4).to_array();
        let occ = body_occlusion(&j);
        assert!(occ[Joint::LAnkle as usize]);
        // Segment distance: crossing segments meet; parallel ones keep their offset.
        let (d, s) = segment_distance(
            Vec3::new(-1.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, -1.0, 0.5),
            Vec3::new(0.0, 1.0, 0.5),
        );
        assert!((d - 0.5).abs() < 1e-6 && (s - 0.5).abs() < 1e-6);
        let (d, _) = segment_distance(Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Y + Vec3::X);
        assert!((d - 1.0).abs() < 1e-6);
    }

    #[test]
    fn heatmaps_peak_near_the_truth_and_spread_with_the_noise() {
        let calib = Calibration::default_egowholemocap();
        let px = vec![0u8; INPUT_SIDE * INPUT_SIDE];
        let mut out = Box::new(LocalOutput::zeroed());
        let exact = NoisyConfig {
            sigma_m: 0.0,
            outlier_prob: 0.0,
            ..NoisyConfig::MO2CAP2
        };
        let truth = || JointTruth::from_pairs([(0, MEAN3D_CAM)]);
        let mut d = NoisyDetector::new(&calib, exact, 1, truth());
        d.infer(&frame(0, &px), &mut out).unwrap();
        let crop = d.crop();
        for (j, p) in MEAN3D_CAM.iter().enumerate() {
            let q = crop.to_crop(calib.project(Vec3::from(*p)).unwrap());
            let h = (q + 0.5) * (HEATMAP_SIDE as f32 / INPUT_SIDE as f32) - 0.5;
            let m = out.map(j);
            let (i, v) = m
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .unwrap();
            let (col, row) = ((i % HEATMAP_SIDE) as f32, (i / HEATMAP_SIDE) as f32);
            assert!(
                (col - h.x).abs() <= 0.5 && (row - h.y).abs() <= 0.5,
                "joint {j}"
            );
            assert!(*v > 0.5);
            assert!((out.depth_m[j] - Vec3::from(*p).length()).abs() < 1e-6);
        }
        // Noisier joints get wider maps: count the cells above half the peak.
        let width = |o: &LocalOutput, j: usize| {
            let m = o.map(j);
            let peak = m.iter().cloned().fold(0.0, f32::max);
            m.iter().filter(|v| **v > 0.5 * peak).count()
        };
        let narrow = width(&out, Joint::LToe as usize);
        let mut d = NoisyDetector::new(&calib, NoisyConfig::MO2CAP2, 1, truth());
        d.infer(&frame(0, &px), &mut out).unwrap();
        assert!(width(&out, Joint::LToe as usize) > 4 * narrow);
        // The lower body is noisier, so its map is wider than the neck's.
        assert!(width(&out, Joint::LToe as usize) > width(&out, Joint::Neck as usize));
    }

    #[test]
    fn wrong_frame_or_missing_truth_is_an_error_and_runs_repeat() {
        let calib = Calibration::default_egowholemocap();
        let px = vec![0u8; INPUT_SIDE * INPUT_SIDE];
        let mut out = Box::new(LocalOutput::zeroed());
        let truth = JointTruth::from_pairs([(3, MEAN3D_CAM), (5, MEAN3D_CAM)]);
        let mut d = NoisyDetector::new(&calib, NoisyConfig::MO2CAP2, 7, truth);
        // Frames it has no truth for.
        assert_eq!(d.infer(&frame(0, &px), &mut out), Err(LocalError::Runtime));
        assert_eq!(d.infer(&frame(4, &px), &mut out), Err(LocalError::Runtime));
        d.infer(&frame(3, &px), &mut out).unwrap();
        // A frame of the wrong size.
        let small = Frame::new_checked(5, 0, 8, 8, 8, PixelFormat::Grey8, &px[..64]).unwrap();
        assert!(matches!(
            d.infer(&small, &mut out),
            Err(LocalError::BadFrame { width: 8, .. })
        ));
        // Same seed, same outputs; another seed, other outputs.
        let run = |seed: u64| {
            let truth = JointTruth::from_pairs((0..5).map(|k| (k, MEAN3D_CAM)));
            let mut d = NoisyDetector::new(&calib, NoisyConfig::MO2CAP2, seed, truth);
            let mut o = Box::new(LocalOutput::zeroed());
            let mut depths = vec![];
            for k in 0..5 {
                d.infer(&frame(k, &px), &mut o).unwrap();
                depths.extend_from_slice(&o.depth_m);
            }
            depths
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
        // Range checks.
        assert!(NoisyConfig::MO2CAP2.checked().is_some());
        let bad = NoisyConfig {
            white_fraction: 1.5,
            ..NoisyConfig::MO2CAP2
        };
        assert!(bad.checked().is_none());
    }
}

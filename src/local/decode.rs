//! Decoding: the model's heatmaps and depths to 2D joints (image pixels), a per-joint
//! confidence, and 3D joints in the camera frame. No heap, no allocation.
//!
//! # Peak and subpixel refinement
//!
//! Per joint: the arg-max cell `(c, r)` of its `W × W` map (first one in row-major order on a
//! tie), then one offset per axis from the three cells through the peak, `v₋, v₀, v₊`:
//! - all three positive: the vertex of the parabola through their logarithms, `½ (ln v₋ −
//!   ln v₊) / (ln v₋ − 2 ln v₀ + ln v₊)`. A sampled Gaussian's logarithm is exactly a parabola,
//!   so this recovers a Gaussian target's centre exactly, whatever its width (the training
//!   targets are Gaussians);
//! - otherwise (a non-positive neighbour): the vertex of the parabola through the values;
//! - at the map's border (a neighbour missing) or with no curvature: no offset on that axis.
//!
//! The offset is clamped to `±½` cell (the arg-max cell holds the true maximum of any
//! unimodal peak). Heatmap coordinates `h` map to crop coordinates `q = (h + ½)·S/W − ½` (cell
//! `c` covers crop pixels `4c .. 4c + 4`, [`crate::solve::heatmap`]) and to image pixels by
//! [`CropMap::to_image`].
//!
//! # Confidence
//!
//! `confidence[j]` = the peak cell's value clamped to `[0, 1]`. The model regresses Gaussian
//! targets of height 1 centred on visible and body-occluded joints, so its peak height is its
//! own estimate of how sure it is that the joint is there; a joint outside the image (no target)
//! should give a flat, low map. A joint whose depth is not positive gets confidence 0 (its 3D
//! point is meaningless).
//!
//! `visibility[j]` is a second, separate answer: the model's P(joint in sight), from an optional
//! visibility head (`LocalOutput::visibility`; 1 for a model without one), clamped to `[0, 1]`.
//! It is not folded into the confidence, because the two answer different questions: on the
//! validation shards a joint hidden by the body is still within 10 px 79 % of the time, and the
//! product of peak and P(visible) ranks right against wrong joints worse than the peak alone
//! (AUROC 0.755 against 0.838; `models/train/README.md`, "Visibility head").
//!
//! # Lift
//!
//! `p_cam = unproject(pixel) · depth`: the depth output is the distance from the camera centre
//! `|p_cam|` (not z), and the unprojection is a unit ray, so the lift is exact. A peak whose
//! pixel falls outside the image circle (the crop's corners) is pulled radially onto the circle
//! (just inside it) first, where the calibration is valid; `pixels` reports that pulled pixel,
//! so `pixels` and `joints_cam` always agree.
use crate::camera::{Calibration, CropMap};
use glam::Vec2;

use super::{HEATMAP_SIDE, INPUT_SIDE, J, LocalError, LocalOutput};

/// One frame's decoded local pose (camera frame, metres; image pixels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalPose {
    /// Joints in the camera frame, metres (`unproject(pixel) · depth`).
    pub joints_cam: [[f32; 3]; J],
    /// Joints in image pixels `(u, v)` of the calibration's sensor.
    pub pixels: [[f32; 2]; J],
    /// Per-joint confidence in `[0, 1]` (module doc).
    pub confidence: [f32; J],
    /// Per-joint P(visible) in `[0, 1]` from the model's visibility head; 1 where it has none
    /// (module doc, Confidence).
    pub visibility: [f32; J],
}

impl LocalPose {
    /// All zeros.
    pub const fn zeroed() -> LocalPose {
        LocalPose {
            joints_cam: [[0.0; 3]; J],
            pixels: [[0.0; 2]; J],
            confidence: [0.0; J],
            visibility: [1.0; J],
        }
    }
}

/// A heatmap's refined peak.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peak {
    /// Heatmap coordinates `(x, y)` = (column, row), cell centres at integers.
    pub at: Vec2,
    /// The arg-max cell's value.
    pub value: f32,
}

/// Subpixel offset of the peak from the centre cell along one axis (module doc).
fn offset(minus: Option<f32>, centre: f32, plus: Option<f32>) -> f32 {
    let (Some(a), Some(c)) = (minus, plus) else {
        return 0.0;
    };
    let b = centre;
    let (num, den) = if a > 0.0 && b > 0.0 && c > 0.0 {
        let (la, lb, lc) = (libm::logf(a), libm::logf(b), libm::logf(c));
        (0.5 * (la - lc), la - 2.0 * lb + lc)
    } else {
        (0.5 * (a - c), a - 2.0 * b + c)
    };
    if den < 0.0 && den.is_finite() {
        (num / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// The refined peak of one `side × side` map (row-major). `None` when the map is empty or has
/// a non-finite value.
pub fn peak(map: &[f32], side: usize) -> Option<Peak> {
    if side == 0 || map.len() != side * side {
        return None;
    }
    let mut best = 0usize;
    let mut best_v = f32::NEG_INFINITY;
    for (i, &v) in map.iter().enumerate() {
        if !v.is_finite() {
            return None;
        }
        if v > best_v {
            best_v = v;
            best = i;
        }
    }
    let (r, c) = (best / side, best % side);
    let at = |rr: usize, cc: usize| map[rr * side + cc];
    let dx = offset(
        (c > 0).then(|| at(r, c - 1)),
        best_v,
        (c + 1 < side).then(|| at(r, c + 1)),
    );
    let dy = offset(
        (r > 0).then(|| at(r - 1, c)),
        best_v,
        (r + 1 < side).then(|| at(r + 1, c)),
    );
    Some(Peak {
        at: Vec2::new(c as f32 + dx, r as f32 + dy),
        value: best_v,
    })
}

/// Heatmap coordinates → crop (model input) coordinates.
pub fn heatmap_to_crop(h: Vec2) -> Vec2 {
    let k = INPUT_SIDE as f32 / HEATMAP_SIDE as f32;
    (h + Vec2::splat(0.5)) * k - Vec2::splat(0.5)
}

/// Crop coordinates → heatmap coordinates (the inverse of [`heatmap_to_crop`]).
pub fn crop_to_heatmap(q: Vec2) -> Vec2 {
    let k = HEATMAP_SIDE as f32 / INPUT_SIDE as f32;
    (q + Vec2::splat(0.5)) * k - Vec2::splat(0.5)
}

/// Decodes model outputs for one calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decoder {
    calib: Calibration,
    crop: CropMap,
}

impl Decoder {
    /// A decoder for outputs made from `calib`'s crop at [`INPUT_SIDE`].
    pub fn new(calib: &Calibration) -> Decoder {
        Decoder {
            calib: *calib,
            crop: CropMap::new(calib, INPUT_SIDE as u32),
        }
    }

    /// The crop geometry the heatmaps refer to.
    pub fn crop_map(&self) -> CropMap {
        self.crop
    }

    /// Decodes `out` into `pose` (every field). [`LocalError::NonFinite`] when a heatmap cell,
    /// a depth or a visibility is NaN or infinite (`pose` is then unspecified).
    pub fn decode(&self, out: &LocalOutput, pose: &mut LocalPose) -> Result<(), LocalError> {
        for j in 0..J {
            let p = peak(out.map(j), HEATMAP_SIDE).ok_or(LocalError::NonFinite)?;
            let depth = out.depth_m[j];
            if !depth.is_finite() || !out.visibility[j].is_finite() {
                return Err(LocalError::NonFinite);
            }
            let mut pixel = self.crop.to_image(heatmap_to_crop(p.at));
            let centre = self.calib.centre();
            if !self.calib.is_inside_image_circle(pixel) {
                let d = pixel - centre;
                pixel = centre + d * (self.calib.radius() * (1.0 - 1e-4) / d.length());
            }
            let ray = self.calib.unproject(pixel).unwrap_or(glam::Vec3::Z);
            pose.pixels[j] = pixel.to_array();
            pose.visibility[j] = out.visibility[j].clamp(0.0, 1.0);
            pose.joints_cam[j] = (ray * depth).to_array();
            pose.confidence[j] = if depth > 0.0 {
                p.value.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_is_exact_for_a_sampled_gaussian_and_a_parabola() {
        let g = |x: f32| libm::expf(-(x - 0.3) * (x - 0.3) / (2.0 * 1.7 * 1.7));
        assert!((offset(Some(g(-1.0)), g(0.0), Some(g(1.0))) - 0.3).abs() < 1e-5);
        let p = |x: f32| 1.0 - (x + 0.2) * (x + 0.2);
        // p(1) < 0: the parabola through the values is used, and is exact for a parabola.
        assert!(p(1.0) < 0.0);
        assert!((offset(Some(p(-1.0)), p(0.0), Some(p(1.0))) + 0.2).abs() < 1e-6);
    }

    #[test]
    fn offset_degenerate_cases_give_no_offset() {
        assert_eq!(offset(None, 1.0, Some(0.5)), 0.0);
        assert_eq!(offset(Some(0.5), 1.0, None), 0.0);
        assert_eq!(offset(Some(1.0), 1.0, Some(1.0)), 0.0); // flat
        assert_eq!(offset(Some(0.0), 0.0, Some(0.0)), 0.0);
        // A plateau of two equal cells: the peak is half way.
        assert!((offset(Some(0.2), 1.0, Some(1.0)) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn heatmap_and_crop_coordinates_invert() {
        for q in [Vec2::ZERO, Vec2::new(255.0, 17.3), Vec2::new(128.0, 128.0)] {
            assert!((heatmap_to_crop(crop_to_heatmap(q)) - q).length() < 1e-4);
        }
        // Cell 0 covers crop pixels 0..4: its centre is crop 1.5.
        assert_eq!(heatmap_to_crop(Vec2::ZERO), Vec2::splat(1.5));
    }

    #[test]
    fn peak_rejects_bad_maps() {
        assert_eq!(peak(&[], 0), None);
        assert_eq!(peak(&[1.0; 3], 2), None);
        assert_eq!(peak(&[0.0, f32::NAN, 0.0, 0.0], 2), None);
        let p = peak(&[0.0, 0.0, 0.0, 2.0], 2).unwrap();
        assert_eq!(p.value, 2.0);
    }
}

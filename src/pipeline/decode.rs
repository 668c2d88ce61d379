//! Heatmaps and depths to a camera-frame pose: what the pipeline lifts from a [`LocalOutput`].
//!
//! Per joint: the heatmap's argmax cell, refined to sub-cell precision by a 1D parabola through
//! the peak and its two neighbours on each axis (exact for a sampled Gaussian's log, close for
//! its value near the peak); heatmap cell `h` to crop pixel `q = (h + 0.5) · S/W − 0.5`, to the
//! image pixel by [`CropMap::to_image`], to the unit ray by [`Calibration::unproject`], times
//! the joint's depth (`|p_cam|`). Confidence is the peak value clamped to `[0, 1]` (the model
//! is trained on unit-peak Gaussians). A joint whose map is empty (no positive cell), whose
//! pixel does not unproject or whose depth is not positive gets NaN coordinates and
//! confidence 0: the caller decides what stands in for it.

use crate::camera::{Calibration, CropMap};
use crate::local::{HEATMAP_SIDE, J, LocalOutput};
use glam::{Vec2, Vec3};

/// One frame's decoded local pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalPose {
    /// Joints in the camera frame, metres (NaN where not decodable).
    pub joints_cam: [[f32; 3]; J],
    /// Image pixels of the joints (NaN where not decodable).
    pub pixels: [[f32; 2]; J],
    /// Peak heatmap value per joint, `[0, 1]`.
    pub confidence: [f32; J],
}

/// Decodes `out` of a model whose crop is `crop` (module doc).
pub fn decode(out: &LocalOutput, calib: &Calibration, crop: &CropMap) -> LocalPose {
    let mut pose = LocalPose {
        joints_cam: [[f32::NAN; 3]; J],
        pixels: [[f32::NAN; 2]; J],
        confidence: [0.0; J],
    };
    let w = HEATMAP_SIDE;
    let k = crop.side() as f32 / w as f32;
    for j in 0..J {
        let m = out.map(j);
        let (mut best, mut bi) = (0.0f32, usize::MAX);
        for (i, &v) in m.iter().enumerate() {
            if v > best {
                best = v;
                bi = i;
            }
        }
        if bi == usize::MAX || !best.is_finite() {
            continue;
        }
        let (col, row) = (bi % w, bi / w);
        let at = |c: usize, r: usize| m[r * w + c];
        let off = |lo: f32, mid: f32, hi: f32| {
            let den = lo - 2.0 * mid + hi;
            if den < 0.0 {
                (0.5 * (lo - hi) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        };
        let dx = if col > 0 && col + 1 < w {
            off(at(col - 1, row), best, at(col + 1, row))
        } else {
            0.0
        };
        let dy = if row > 0 && row + 1 < w {
            off(at(col, row - 1), best, at(col, row + 1))
        } else {
            0.0
        };
        let h = Vec2::new(col as f32 + dx, row as f32 + dy);
        let q = (h + Vec2::splat(0.5)) * k - Vec2::splat(0.5);
        let px = crop.to_image(q);
        let depth = out.depth_m[j];
        let Some(ray) = calib.unproject(px) else {
            continue;
        };
        if !(depth.is_finite() && depth > 0.0) {
            continue;
        }
        pose.pixels[j] = px.to_array();
        pose.joints_cam[j] = (ray * depth).to_array();
        pose.confidence[j] = best.min(1.0);
    }
    pose
}

/// `true` when joint `j` of `pose` was decoded.
pub fn is_decoded(pose: &LocalPose, j: usize) -> bool {
    Vec3::from(pose.joints_cam[j]).is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::local::INPUT_SIDE;

    #[test]
    fn a_sampled_gaussian_decodes_to_its_centre_and_depth() {
        let calib = Calibration::default_egowholemocap();
        let crop = CropMap::new(&calib, INPUT_SIDE as u32);
        let mut out = Box::new(LocalOutput::zeroed());
        let p = Vec3::new(0.1, 0.3, 0.6);
        let px = calib.project(p).unwrap();
        let q = crop.to_crop(px);
        let h = (q + 0.5) * (HEATMAP_SIDE as f32 / INPUT_SIDE as f32) - 0.5;
        let w = HEATMAP_SIDE;
        for r in 0..w {
            for c in 0..w {
                let d2 = (c as f32 - h.x).powi(2) + (r as f32 - h.y).powi(2);
                out.heatmaps[3 * w * w + r * w + c] = (-d2 / (2.0 * 2.0 * 2.0)).exp();
            }
        }
        out.depth_m[3] = p.length();
        let pose = decode(&out, &calib, &crop);
        let got = Vec3::from(pose.joints_cam[3]);
        // A parabola on a Gaussian's value: within 0.1 cell ≈ 4 px at 1/4 resolution... in 3D,
        // well under a centimetre at 0.7 m.
        assert!((got - p).length() < 0.01, "{got} vs {p}");
        assert!((pose.confidence[3] - 1.0).abs() < 0.05);
        // Every other map is empty: not decoded.
        assert!(!is_decoded(&pose, 0) && pose.confidence[0] == 0.0);
        // A zero depth is not decodable either.
        out.depth_m[3] = 0.0;
        assert!(!is_decoded(&decode(&out, &calib, &crop), 3));
    }
}

//! Borrowed heatmaps of one segment and their bilinear sampling with gradient.
//!
//! Layout: the local model's output `15 × W × W` per frame (W = S/4), the segment's `T` frames
//! back to back: `data[((t·J + j)·W + row)·W + col]`, f32, borrowed (never copied).
//!
//! Geometry: heatmap pixel centres sit at integer coordinates (like image and crop pixels, see
//! [`crate::camera`]); heatmap cell `(col, row)` covers crop pixels `4·col .. 4·col + 4` for
//! `W = S/4`, so `h = (q + 0.5) · W/S − 0.5` for a crop coordinate `q`, and
//! `∂h/∂pixel = CropMap::scale() · W/S` (a scalar; the map is a scale and a shift).
//! Bilinear interpolation between the four neighbouring centres; values outside the grid are 0.

use crate::camera::CropMap;
use glam::Vec2;

use crate::prior::{J, T};

/// Why a heatmap slice cannot be used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeatmapError {
    /// `data.len()` is not `T · J · side²` (or `side` is 0).
    BadLength {
        /// Elements given.
        found: usize,
        /// Elements expected.
        expected: usize,
    },
}

/// The heatmaps of one segment, borrowed, with the crop geometry that maps image pixels to them.
#[derive(Clone, Copy, Debug)]
pub struct HeatmapView<'a> {
    data: &'a [f32],
    side: usize,
    crop: CropMap,
    /// Heatmap cells per image pixel.
    scale: f32,
}

impl<'a> HeatmapView<'a> {
    /// Wraps `data` (layout in the module doc) of `side × side` heatmaps made from `crop`.
    pub fn new(data: &'a [f32], side: usize, crop: CropMap) -> Result<Self, HeatmapError> {
        let expected = T * J * side * side;
        if side == 0 || data.len() != expected {
            return Err(HeatmapError::BadLength {
                found: data.len(),
                expected,
            });
        }
        Ok(HeatmapView {
            data,
            side,
            crop,
            scale: crop.scale() * side as f32 / crop.side() as f32,
        })
    }

    /// Heatmap side `W`.
    pub fn side(&self) -> usize {
        self.side
    }

    /// The map from image pixels to crop coordinates.
    pub fn crop(&self) -> CropMap {
        self.crop
    }

    /// Heatmap cells per image pixel (`∂h/∂pixel`).
    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// Heatmap coordinates of image pixel `pixel`.
    pub fn to_heatmap(&self, pixel: Vec2) -> Vec2 {
        let q = self.crop.to_crop(pixel);
        let k = self.side as f32 / self.crop.side() as f32;
        (q + Vec2::splat(0.5)) * k - Vec2::splat(0.5)
    }

    /// One joint's heatmap of one frame.
    pub fn map(&self, t: usize, j: usize) -> &'a [f32] {
        let n = self.side * self.side;
        let i = (t * J + j) * n;
        &self.data[i..i + n]
    }

    /// `true` when joint `j`'s heatmap in frame `t` has a non-zero value (early exit; a real
    /// network's map is non-zero from its first cell).
    pub fn is_nonzero(&self, t: usize, j: usize) -> bool {
        self.map(t, j).iter().any(|&v| v != 0.0)
    }
}

/// Bilinear value and gradient `(h, ∂h/∂x, ∂h/∂y)` of a `side × side` map at heatmap
/// coordinates `p` (x = column, y = row); 0 outside. `None` when a sampled value is not finite.
pub fn bilinear(map: &[f32], side: usize, p: Vec2) -> Option<(f32, f32, f32)> {
    if !p.is_finite() {
        return None;
    }
    let x0f = libm::floorf(p.x);
    let y0f = libm::floorf(p.y);
    let (fx, fy) = (p.x - x0f, p.y - y0f);
    let s = side as f32;
    // Far outside: zero without casting huge floats.
    if x0f < -1.0 || y0f < -1.0 || x0f >= s || y0f >= s {
        return Some((0.0, 0.0, 0.0));
    }
    let (x0, y0) = (x0f as i32, y0f as i32);
    let at = |x: i32, y: i32| -> f32 {
        if x < 0 || y < 0 || x >= side as i32 || y >= side as i32 {
            0.0
        } else {
            map[y as usize * side + x as usize]
        }
    };
    let (h00, h10, h01, h11) = (
        at(x0, y0),
        at(x0 + 1, y0),
        at(x0, y0 + 1),
        at(x0 + 1, y0 + 1),
    );
    if !(h00.is_finite() && h10.is_finite() && h01.is_finite() && h11.is_finite()) {
        return None;
    }
    let top = h00 + fx * (h10 - h00);
    let bottom = h01 + fx * (h11 - h01);
    let h = top + fy * (bottom - top);
    let dx = (1.0 - fy) * (h10 - h00) + fy * (h11 - h01);
    let dy = bottom - top;
    Some((h, dx, dy))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(side: usize) -> [f32; 16] {
        let mut m = [0.0; 16];
        for r in 0..side {
            for c in 0..side {
                m[r * side + c] = 0.5 + 2.0 * c as f32 - 3.0 * r as f32;
            }
        }
        m
    }

    #[test]
    fn bilinear_is_exact_on_a_plane_inside_and_zero_far_outside() {
        let m = ramp(4);
        let (h, dx, dy) = bilinear(&m, 4, Vec2::new(1.25, 2.5)).unwrap();
        assert!((h - (0.5 + 2.5 - 7.5)).abs() < 1e-6);
        assert!((dx - 2.0).abs() < 1e-6 && (dy + 3.0).abs() < 1e-6);
        assert_eq!(bilinear(&m, 4, Vec2::new(-5.0, 1.0)), Some((0.0, 0.0, 0.0)));
        assert_eq!(bilinear(&m, 4, Vec2::new(1.0, 1e30)), Some((0.0, 0.0, 0.0)));
        assert_eq!(bilinear(&m, 4, Vec2::new(f32::NAN, 1.0)), None);
    }

    #[test]
    fn bilinear_fades_to_zero_across_the_border() {
        let m = [1.0f32; 16];
        // Half a cell outside the last centre: half of the value.
        let (h, dx, _) = bilinear(&m, 4, Vec2::new(3.5, 1.0)).unwrap();
        assert!((h - 0.5).abs() < 1e-6 && (dx + 1.0).abs() < 1e-6);
        let (h, _, dy) = bilinear(&m, 4, Vec2::new(1.0, -0.25)).unwrap();
        assert!((h - 0.75).abs() < 1e-6 && (dy - 1.0).abs() < 1e-6);
    }

    #[test]
    fn nan_in_a_sampled_cell_is_reported() {
        let mut m = [1.0f32; 16];
        m[5] = f32::NAN; // (col 1, row 1)
        assert_eq!(bilinear(&m, 4, Vec2::new(0.5, 0.5)), None);
        assert!(bilinear(&m, 4, Vec2::new(2.5, 2.5)).is_some());
    }
}

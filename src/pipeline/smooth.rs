//! Gaussian smoothing of a pose sequence over time: the paper's "+Smooth" baseline. One
//! implementation for the pipeline's [`super::Variant::Smooth`] row (over a segment) and for
//! the tools that smooth whole clips.
//!
//! Each output frame is the weighted mean of the input frames within `±⌈3σ⌉` frames, weights
//! `exp(−d² / 2σ²)` renormalised over the frames that exist and that `use_t` admits; a frame
//! with none in reach keeps its value. No heap; `out` may be as long as `seq`.

use super::Pose;
use crate::hal::NUM_JOINTS;

/// The kernel's half-width, frames, for width `sigma_frames` (at least 1).
pub fn radius(sigma_frames: f32) -> usize {
    (libm::ceilf(3.0 * sigma_frames) as usize).max(1)
}

/// Smooths `seq` into `out` (same length) with a Gaussian of `sigma_frames` frames over the
/// frames `use_t` admits (module doc). A non-positive or non-finite sigma copies `seq`.
///
/// Panics if `out` is shorter than `seq`.
pub fn gaussian(seq: &[Pose], out: &mut [Pose], sigma_frames: f32, use_t: impl Fn(usize) -> bool) {
    let out = &mut out[..seq.len()];
    out.copy_from_slice(seq);
    if !(sigma_frames.is_finite() && sigma_frames > 0.0) {
        return;
    }
    let r = radius(sigma_frames) as i64;
    let two_var = 2.0 * sigma_frames * sigma_frames;
    for (t, o) in out.iter_mut().enumerate() {
        let mut acc = [[0.0f32; 3]; NUM_JOINTS];
        let mut wsum = 0.0f32;
        for d in -r..=r {
            let s = t as i64 + d;
            if s < 0 || s >= seq.len() as i64 || !use_t(s as usize) {
                continue;
            }
            let w = libm::expf(-((d * d) as f32) / two_var);
            wsum += w;
            for (a, p) in acc.iter_mut().zip(&seq[s as usize]) {
                for (x, v) in a.iter_mut().zip(p) {
                    *x += w * v;
                }
            }
        }
        if wsum > 0.0 {
            *o = acc.map(|p| p.map(|v| v / wsum));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(n: usize) -> [Pose; 12] {
        core::array::from_fn(|t| [[t as f32 * (t < n) as u8 as f32, 1.0, -2.0]; NUM_JOINTS])
    }

    #[test]
    fn a_linear_ramp_keeps_its_interior_and_constants_stay() {
        let seq = ramp(12);
        let mut out = [[[0.0; 3]; NUM_JOINTS]; 12];
        gaussian(&seq, &mut out, 1.0, |_| true);
        for t in 3..9 {
            // A symmetric kernel leaves a linear ramp where the whole kernel fits.
            assert!(
                (out[t][4][0] - t as f32).abs() < 1e-5,
                "{t}: {}",
                out[t][4][0]
            );
            assert_eq!(out[t][0][1], 1.0);
            assert_eq!(out[t][14][2], -2.0);
        }
        // At the ends the kernel is cut and renormalised: pulled inwards.
        assert!(out[0][0][0] > 0.0 && out[11][0][0] < 11.0);
    }

    #[test]
    fn excluded_frames_do_not_contribute_and_zero_sigma_copies() {
        let mut seq = ramp(12);
        seq[5] = [[1000.0; 3]; NUM_JOINTS];
        let mut out = [[[0.0; 3]; NUM_JOINTS]; 12];
        gaussian(&seq, &mut out, 1.0, |t| t != 5);
        assert!(out[4][0][0] < 10.0 && out[6][0][0] < 10.0);
        // A frame with no admitted frame in reach keeps its value (sigma 0.2: radius 1).
        gaussian(&seq, &mut out, 0.2, |t| !(4..=6).contains(&t));
        assert_eq!(out[5], seq[5]);
        gaussian(&seq, &mut out, 0.0, |_| true);
        assert_eq!(out, seq);
        assert_eq!(radius(1.0), 3);
        assert_eq!(radius(1.5), 5);
    }
}

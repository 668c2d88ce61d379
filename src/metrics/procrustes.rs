//! Similarity Procrustes over many points without buffering them (Global MPJPE windows): a thin
//! layer over [`crate::geometry::umeyama_pairs`].

use crate::geometry::{Align, AlignError, Similarity, umeyama_pairs};
use glam::DVec3;

use super::{Pose, v};

/// The least-squares similarity `T` minimising `sum |dst_i - T(src_i)|^2` over the pairs
/// `(src_i, dst_i)` the iterator yields (Umeyama 1991, proper rotation). The iterator is walked
/// twice. Errors: fewer than 3 pairs, non-finite points, or all source points coincident.
pub fn fit_similarity_points<I>(pairs: I) -> Result<Similarity, AlignError>
where
    I: Iterator<Item = (DVec3, DVec3)> + Clone,
{
    umeyama_pairs(pairs, Align::Similarity)
}

/// The one similarity that best maps all joints of all `pred` frames onto the matching `gt`
/// joints (the alignment of a Global MPJPE window). Lengths must match (extra frames of the
/// longer slice are ignored; [`super::global_window`] checks them).
pub fn fit_similarity_frames(pred: &[Pose], gt: &[Pose]) -> Result<Similarity, AlignError> {
    fit_frames(pred, gt, Align::Similarity)
}

/// [`fit_similarity_frames`] with the alignment `align` (rigid: no scale, scale 1).
pub fn fit_frames(pred: &[Pose], gt: &[Pose], align: Align) -> Result<Similarity, AlignError> {
    let pairs = pred
        .iter()
        .zip(gt)
        .flat_map(|(p, g)| p.iter().zip(g.iter()).map(|(a, b)| (v(*a), v(*b))));
    umeyama_pairs(pairs, align)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Align, umeyama};
    use glam::DQuat;

    fn points(k: usize, seed: f64) -> impl Iterator<Item = DVec3> + Clone {
        (0..k).map(move |i| {
            let x = i as f64 + seed;
            DVec3::new(
                libm::sin(1.3 * x),
                libm::cos(0.7 * x + 0.2) * 0.5,
                libm::sin(2.9 * x + 1.0) * 0.3 + 1.0,
            )
        })
    }

    #[test]
    fn matches_geometry_umeyama() {
        let q = DQuat::from_axis_angle(DVec3::new(0.2, -0.9, 0.4).normalize(), 2.0);
        let src: [DVec3; 40] = {
            let mut a = [DVec3::ZERO; 40];
            for (o, p) in a.iter_mut().zip(points(40, 0.0)) {
                *o = p;
            }
            a
        };
        let mut dst = [DVec3::ZERO; 40];
        for (i, (o, n)) in dst.iter_mut().zip(points(40, 7.0)).enumerate() {
            // A noisy similarity image of the source (mirrored below for the second pass).
            *o = 1.4 * (q * src[i]) + DVec3::new(0.5, 0.1, -2.0) + n * 0.05;
        }
        for flip in [false, true] {
            let dst = if flip {
                dst.map(|p| DVec3::new(-p.x, p.y, p.z))
            } else {
                dst
            };
            let a = umeyama(&src, &dst, Align::Similarity).unwrap();
            let b = fit_similarity_points(src.iter().copied().zip(dst.iter().copied())).unwrap();
            assert!((a.scale - b.scale).abs() < 1e-12);
            assert!(a.rotation.abs_diff_eq(b.rotation, 1e-12));
            assert!(a.translation.abs_diff_eq(b.translation, 1e-12));
            assert!((b.rotation.determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn rejects_what_umeyama_rejects() {
        let two = [(DVec3::ZERO, DVec3::ONE), (DVec3::ONE, DVec3::ZERO)];
        assert_eq!(
            fit_similarity_points(two.iter().copied()),
            Err(AlignError::BadCount)
        );
        let same = [(DVec3::ONE, DVec3::X); 5];
        assert_eq!(
            fit_similarity_points(same.iter().copied()),
            Err(AlignError::Degenerate)
        );
        let nan = [
            (DVec3::ONE, DVec3::X),
            (DVec3::ZERO, DVec3::NAN),
            (DVec3::Y, DVec3::Z),
        ];
        assert_eq!(
            fit_similarity_points(nan.iter().copied()),
            Err(AlignError::NonFinite)
        );
    }
}

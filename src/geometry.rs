//! Small fixed-size geometry shared by the layers: rigid and similarity alignment of point sets
//! (Umeyama 1991), in f64.
//!
//! Used by the metrics (PA-MPJPE, Global MPJPE), the head-to-camera fit of the mocap import and
//! trajectory alignment. No heap: inputs are slices or iterators, the 3x3 SVD is nalgebra's
//! static one.

use glam::{DMat3, DVec3};
use nalgebra::{Matrix3, Vector3};

/// `p -> scale * rotation * p + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// Uniform scale (1 for a rigid transform).
    pub scale: f64,
    /// A proper rotation (determinant +1).
    pub rotation: DMat3,
    /// Translation, applied after scale and rotation.
    pub translation: DVec3,
}

impl Similarity {
    /// The identity transform.
    pub const IDENTITY: Similarity = Similarity {
        scale: 1.0,
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// Applies the transform to a point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }
}

/// Why an alignment could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AlignError {
    /// The two sets differ in size, or hold fewer than three points.
    BadCount,
    /// A coordinate is NaN or infinite.
    NonFinite,
    /// All source points coincide (no spread, so no rotation or scale is defined).
    Degenerate,
}

/// What [`umeyama`] estimates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Align {
    /// Rotation and translation (Kabsch).
    Rigid,
    /// Rotation, translation and one uniform scale (Umeyama).
    Similarity,
}

/// The least-squares transform `T` minimising `sum |dst_i - T(src_i)|^2` (Umeyama, "Least-squares
/// estimation of transformation parameters between two point patterns", PAMI 1991).
///
/// The rotation is always proper: when the best orthogonal fit is a reflection, the smallest
/// singular direction is flipped (Umeyama's S matrix), so mirrored inputs give the best
/// rotation, not a reflection.
pub fn umeyama(src: &[DVec3], dst: &[DVec3], align: Align) -> Result<Similarity, AlignError> {
    if src.len() != dst.len() {
        return Err(AlignError::BadCount);
    }
    umeyama_pairs(src.iter().copied().zip(dst.iter().copied()), align)
}

/// [`umeyama`] over the pairs `(src_i, dst_i)` an iterator yields, without buffering them (a
/// Global MPJPE window holds 1500 joint pairs, which the no-heap core would otherwise copy into
/// a large fixed stack buffer). The estimate needs only the two means, the cross-covariance and
/// the source variance, so the iterator is walked twice: the means first, then the centred sums.
pub fn umeyama_pairs<I>(pairs: I, align: Align) -> Result<Similarity, AlignError>
where
    I: Iterator<Item = (DVec3, DVec3)> + Clone,
{
    let mut n = 0usize;
    let (mut sum_s, mut sum_d) = (DVec3::ZERO, DVec3::ZERO);
    for (s, d) in pairs.clone() {
        if !s.is_finite() || !d.is_finite() {
            return Err(AlignError::NonFinite);
        }
        n += 1;
        sum_s += s;
        sum_d += d;
    }
    if n < 3 {
        return Err(AlignError::BadCount);
    }
    let inv_n = 1.0 / n as f64;
    let (mu_s, mu_d) = (sum_s * inv_n, sum_d * inv_n);
    let mut cov = Matrix3::<f64>::zeros();
    let mut var_s = 0.0;
    for (s, d) in pairs {
        let (a, b) = (s - mu_s, d - mu_d);
        cov += Vector3::new(b.x, b.y, b.z) * Vector3::new(a.x, a.y, a.z).transpose();
        var_s += a.length_squared();
    }
    cov *= inv_n;
    var_s *= inv_n;
    // No spread relative to the position: rotation and scale are undefined.
    if var_s <= f64::EPSILON * mu_s.length_squared().max(1e-300) || var_s == 0.0 {
        return Err(AlignError::Degenerate);
    }
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(AlignError::Degenerate);
    };
    let d = svd.singular_values;
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        // Umeyama's S: flip the smallest singular direction (nalgebra leaves them unsorted).
        let mut k = 0;
        for i in 1..3 {
            if d[i] < d[k] {
                k = i;
            }
        }
        s[k] = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&s) * v_t;
    let scale = match align {
        Align::Rigid => 1.0,
        Align::Similarity => d.dot(&s) / var_s,
    };
    let rotation = DMat3::from_cols(
        DVec3::new(r[(0, 0)], r[(1, 0)], r[(2, 0)]),
        DVec3::new(r[(0, 1)], r[(1, 1)], r[(2, 1)]),
        DVec3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]),
    );
    let translation = mu_d - scale * (rotation * mu_s);
    Ok(Similarity {
        scale,
        rotation,
        translation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn cloud() -> [DVec3; 6] {
        [
            DVec3::new(0.1, 0.2, 0.3),
            DVec3::new(-0.4, 0.25, 0.9),
            DVec3::new(0.7, -0.3, 0.1),
            DVec3::new(0.0, 0.8, -0.2),
            DVec3::new(-0.6, -0.5, 0.4),
            DVec3::new(0.3, 0.1, -0.7),
        ]
    }

    #[test]
    fn recovers_a_known_similarity() {
        let q = DQuat::from_axis_angle(DVec3::new(1.0, -2.0, 0.5).normalize(), 2.4);
        let truth = Similarity {
            scale: 1.7,
            rotation: DMat3::from_quat(q),
            translation: DVec3::new(0.3, -1.2, 4.0),
        };
        let src = cloud();
        let dst = src.map(|p| truth.apply(p));
        let est = umeyama(&src, &dst, Align::Similarity).unwrap();
        assert!((est.scale - 1.7).abs() < 1e-12);
        assert!(est.rotation.abs_diff_eq(truth.rotation, 1e-12));
        assert!(est.translation.abs_diff_eq(truth.translation, 1e-12));
        let rigid = umeyama(&src, &dst, Align::Rigid).unwrap();
        assert_eq!(rigid.scale, 1.0);
        assert!(rigid.rotation.abs_diff_eq(truth.rotation, 1e-12));
    }

    #[test]
    fn rotation_by_pi_is_recovered() {
        let truth = DMat3::from_quat(DQuat::from_axis_angle(DVec3::Z, core::f64::consts::PI));
        let src = cloud();
        let dst = src.map(|p| truth * p);
        let est = umeyama(&src, &dst, Align::Rigid).unwrap();
        assert!(est.rotation.abs_diff_eq(truth, 1e-12));
    }

    #[test]
    fn a_mirror_image_gives_a_proper_rotation() {
        let src = cloud();
        let dst = src.map(|p| DVec3::new(-p.x, p.y, p.z));
        let est = umeyama(&src, &dst, Align::Similarity).unwrap();
        assert!((est.rotation.determinant() - 1.0).abs() < 1e-12);
        // The fit is a rotation, so it cannot reproduce the mirror exactly...
        let err: f64 = src
            .iter()
            .zip(&dst)
            .map(|(s, d)| (est.apply(*s) - *d).length_squared())
            .sum();
        assert!(err > 1e-3);
        // ...and no random proper rotation does better (Umeyama's optimality with S).
        for k in 0..50 {
            let q = DQuat::from_euler(glam::EulerRot::XYZ, k as f64 * 0.37, k as f64 * 1.1, 0.3);
            let r = DMat3::from_quat(q);
            let e = |s: f64| -> f64 {
                let mu_s = src.iter().copied().sum::<DVec3>() / 6.0;
                let mu_d = dst.iter().copied().sum::<DVec3>() / 6.0;
                src.iter()
                    .zip(&dst)
                    .map(|(a, b)| (s * (r * (*a - mu_s)) + mu_d - *b).length_squared())
                    .sum()
            };
            assert!(e(est.scale) >= err - 1e-12);
        }
    }

    #[test]
    fn bad_input_is_an_error_not_nan() {
        let src = cloud();
        assert_eq!(
            umeyama(&src[..2], &src[..2], Align::Rigid),
            Err(AlignError::BadCount)
        );
        assert_eq!(
            umeyama(&src, &src[..5], Align::Rigid),
            Err(AlignError::BadCount)
        );
        let mut bad = src;
        bad[2].y = f64::NAN;
        assert_eq!(
            umeyama(&bad, &src, Align::Rigid),
            Err(AlignError::NonFinite)
        );
        let same = [DVec3::ONE; 4];
        assert_eq!(
            umeyama(&same, &same, Align::Similarity),
            Err(AlignError::Degenerate)
        );
    }
}

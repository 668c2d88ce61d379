//! Fixed-size Cholesky factorisation and solve of the `D × D` normal equations (f64).
//!
//! Hand-written over `[[f64; D]; D]` so that it works for any const `D` (nalgebra's static
//! matrices would need a type-level size per model) and allocates nothing. A non-positive
//! pivot (or a non-finite one) is a value, not a panic: [`factor`] returns `false` and the
//! caller raises the damping.

/// Factors `a = L Lᵀ` in place (lower triangle of `l`; `a`'s upper triangle is not read).
/// Returns `false` when a pivot is not positive and finite (matrix not positive definite).
pub fn factor<const D: usize>(a: &[[f64; D]; D], l: &mut [[f64; D]; D]) -> bool {
    for i in 0..D {
        for j in 0..=i {
            let mut s = a[i][j];
            let (li, lj) = (&l[i], &l[j]);
            for k in 0..j {
                s -= li[k] * lj[k];
            }
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return false;
                }
                l[i][i] = libm::sqrt(s);
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    true
}

/// Solves `L Lᵀ x = b` with the factor from [`factor`]; `b` is overwritten by `x`.
pub fn solve<const D: usize>(l: &[[f64; D]; D], b: &mut [f64; D]) {
    for i in 0..D {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * b[k];
        }
        b[i] = s / l[i][i];
    }
    for i in (0..D).rev() {
        let mut s = b[i];
        for k in i + 1..D {
            s -= l[k][i] * b[k];
        }
        b[i] = s / l[i][i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_known_spd_system() {
        // A = M Mᵀ + I for a fixed M; x chosen, b = A x.
        let m = [[1.0, 2.0, 0.5], [-1.0, 0.3, 2.0], [0.0, 1.0, -1.5]];
        let mut a = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] =
                    (0..3).map(|k| m[i][k] * m[j][k]).sum::<f64>() + if i == j { 1.0 } else { 0.0 };
            }
        }
        let x = [0.7, -1.2, 3.0];
        let mut b = [0.0; 3];
        for i in 0..3 {
            b[i] = (0..3).map(|k| a[i][k] * x[k]).sum();
        }
        let mut l = [[0.0; 3]; 3];
        assert!(factor(&a, &mut l));
        solve(&l, &mut b);
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-12, "{b:?}");
        }
    }

    #[test]
    fn rejects_indefinite_singular_and_nan() {
        let mut l = [[0.0; 2]; 2];
        assert!(!factor(&[[1.0, 2.0], [2.0, 1.0]], &mut l)); // eigenvalues 3, -1
        assert!(!factor(&[[1.0, 1.0], [1.0, 1.0]], &mut l)); // singular
        assert!(!factor(&[[f64::NAN, 0.0], [0.0, 1.0]], &mut l));
        assert!(!factor(&[[0.0; 2]; 2], &mut l));
    }
}

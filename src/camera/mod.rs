//! The OCam/Scaramuzza fisheye camera model: projection with its analytic Jacobian,
//! unprojection, validation, and the crop geometry of the local model's input.
//!
//! # Conventions (decided here, checked on real frames with `egopose overlay`)
//!
//! **Camera frame (egopose):** right-handed, +z along the optical axis (down the body on a
//! head-mounted rig), +x to the wearer's right, +y towards the wearer's body, so that
//! [`crate::skeleton::MEAN3D_CAM`] is expressed in it.
//!
//! **Pixels:** `u` = column, `v` = row, continuous, the centre of pixel `(col, row)` at the
//! integer coordinates (OCamCalib's "C convention, starting from 0"). `+x` maps to `+u` (right),
//! `+y` maps to `+v` (down in the image). With the egopose frame this puts the body (y > 0) in the
//! lower half of the image and the wearer's right side on the image's right; the overlays of
//! `mean3D` on the real frames confirm it (feet near the centre, shoulders at the lower edge).
//!
//! **The polynomials.** OCamCalib's native camera looks along its −z axis, with x along image
//! rows and y along columns: `cam2world` (`polynomialC2W`, OCamCalib `ss`, lowest degree first)
//! gives the ray `(x_o, y_o, C2W(ρ))` with `C2W(0) < 0`; `world2cam` (`polynomialW2C`, `invpol`)
//! gives `ρ = W2C(θ)` with `θ = atan(z_o / ‖(x_o, y_o)‖)`, which is `−π/2` on the optical axis.
//! egopose's frame is OCam's with `x = y_o`, `y = x_o`, `z = −z_o` (a proper rotation: two axes
//! swapped, one flipped), which is also what the GlobalEgoMocap code does (ray `(x, y, −z)`,
//! `u = cx + ρ x/r`). In egopose terms, with `α = atan2(‖(x, y)‖, z)` the angle from the axis:
//!
//! ```text
//! project:   ρ = W2C(α − π/2),  (m_u, m_v) = ρ · (x, y) / ‖(x, y)‖
//! unproject: (m_u, m_v) from the pixel, ρ = ‖(m_u, m_v)‖,  ray ∝ (m_u, m_v, −C2W(ρ))
//! ```
//!
//! W2C is re-expanded once (in f64) around the axis, `P(α) = W2C(α − π/2) = Σ b_k α^k`, so that
//! `ρ / r = (P(α)/α) · (α/r)` is evaluated without the 0/0 at the axis, and the Jacobian is
//! finite and exact there (its limit). `b_0 = W2C(−π/2)` is a fitting residual (≤ 0.008 px in
//! every shipped file); it is checked to be below [`MAX_ROUNDTRIP_ERROR_PX`] and then set to zero,
//! so the optical axis maps exactly to the centre.
//!
//! **Centre.** JSON files give `(cx, cy)` = (column, row): `intrinsic[0][2]`, `intrinsic[1][2]`
//! (MPI files) or `image_center` (EgoRear, same order). OCamCalib's text file writes the centre
//! row first and the size height first; its loader swaps both.
//!
//! **Affine.** OCamCalib's `[c d; e 1]` maps `(x_o, y_o)` (row, column components) to pixels:
//! `row = c x_o + d y_o + yc_row`, `col = e x_o + y_o + xc_col`. In egopose pixel order that is
//!
//! ```text
//! u = cx + m_u + e · m_v,    v = cy + d · m_u + c · m_v
//! ```
//!
//! It is applied, in OCamCalib's order, to every file, because the JSON files are exports of
//! OCamCalib results (their `[c, d, e]` is OCamCalib's triple). The GlobalEgoMocap code ignores
//! it; the difference is at most 0.26 px inside the image circle for every file (`egopose calib
//! check` prints it), far below a keypoint's error, so neither choice can be told apart on real
//! images. A test checks the order against OCamCalib's `world2cam` formula with a deliberately
//! skewed affine. EgoWholeMocap's `01_12` file carries both a stale `affine` array (GlobalEgoMocap's) and
//! its own `c`, `d`, `e` keys: the separate keys win (see `device::calib`).
//!
//! # Domain of validity
//!
//! The polynomials are fitted to calibration points inside the image circle only; outside it
//! they diverge (EgoWholeMocap's W2C misses its C2W by 3.3 px at the image corners). The domain is
//! the image circle of `imageCircleRadius` around the centre (for OCamCalib text files, which
//! have no circle, the disc reaching the farthest image corner). Because the model is radial,
//! clipping the circle to the image does not shorten the radial range checked (every file's circle
//! stays inside the image horizontally). In model space the pixel circle is the disc of radius
//! `ρ_max = R / σ_min(A)`; [`Calibration::new`] checks on `[0, ρ_max]`:
//! the inverse pair round-trips to < [`MAX_ROUNDTRIP_ERROR_PX`], C2W's ray angle grows with `ρ`,
//! and W2C grows with the angle. The field of view is `α_max`, the ray angle at `ρ_max` (it may
//! exceed 90°: EgoWholeMocap's is 112°). [`Calibration::project`] returns `None` beyond `α_max`
//! (behind the camera or outside the field of view) and [`Calibration::unproject`] returns `None`
//! outside `ρ_max`.
//!
//! # Precision
//!
//! The device-facing API is f32 (glam `Vec3`/`Vec2`); the model is evaluated in f64 inside.
//! Measured (unit test `f32_axis_basis_would_spend_the_error_budget`): in the axis-centred basis
//! EgoWholeMocap's W2C has terms up to 9e5 px at the circle's edge, and f32 Horner misses the f64
//! value by 0.10 px there, twice the whole round-trip budget; the file's own θ basis is fine in
//! f32 (1e-4 px) but has the 0/0 at the axis. In f64 the axis basis costs < 1e-9 px, so f64
//! inside is the simple, exact choice (the board's application core has a double-precision FPU).
//! The `_f64` variants serve the validation, tools and tests.

use core::fmt;
use glam::{DVec2, DVec3, Vec2, Vec3};

/// Most coefficients a polynomial may have (OCamCalib files use 5..=15).
pub const MAX_COEFFS: usize = 20;

/// The largest pixel round-trip error (unproject then project) a calibration may have inside
/// its image circle; [`Calibration::new`] rejects a calibration above it.
pub const MAX_ROUNDTRIP_ERROR_PX: f64 = 0.05;

/// Radii sampled by the validation on `[0, ρ_max]`.
const VALIDATION_SAMPLES: usize = 4096;

/// Below this `r / z` the `atan(t)/t` factor and its derivative use their series.
const SERIES_T: f64 = 0.05;

/// The 2×3 Jacobian of a pixel with respect to a camera-frame point: row 0 is `∂u/∂p_cam`,
/// row 1 is `∂v/∂p_cam`, in pixels per metre.
pub type Jacobian2x3 = [Vec3; 2];

/// Polynomial coefficients, lowest degree first, in a fixed-capacity array (no heap).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Poly {
    coeffs: [f64; MAX_COEFFS],
    len: usize,
}

impl Poly {
    /// Copies `c` (lowest degree first); `None` if it has more than [`MAX_COEFFS`] entries.
    pub const fn from_slice(c: &[f64]) -> Option<Poly> {
        if c.len() > MAX_COEFFS {
            return None;
        }
        let mut coeffs = [0.0; MAX_COEFFS];
        let mut i = 0;
        while i < c.len() {
            coeffs[i] = c[i];
            i += 1;
        }
        Some(Poly {
            coeffs,
            len: c.len(),
        })
    }

    /// The coefficients, lowest degree first.
    pub fn coeffs(&self) -> &[f64] {
        &self.coeffs[..self.len]
    }

    /// Number of coefficients.
    pub const fn len(&self) -> usize {
        self.len
    }

    /// True when there are no coefficients.
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Value at `x` (Horner).
    pub fn eval(&self, x: f64) -> f64 {
        self.coeffs().iter().rev().fold(0.0, |acc, &a| acc * x + a)
    }

    /// Value and first derivative at `x` (Horner).
    pub fn eval_d(&self, x: f64) -> (f64, f64) {
        let mut p = 0.0;
        let mut dp = 0.0;
        for &a in self.coeffs().iter().rev() {
            dp = dp * x + p;
            p = p * x + a;
        }
        (p, dp)
    }

    /// The coefficients of `q(x) = p(x + s)` (Taylor shift by repeated synthetic division).
    fn shifted(&self, s: f64) -> Poly {
        let mut out = *self;
        let n = self.len;
        for k in 0..n {
            for j in (k..n.saturating_sub(1)).rev() {
                out.coeffs[j] += s * out.coeffs[j + 1];
            }
        }
        out
    }
}

/// The raw numbers of a calibration, as files give them (after the loader's reordering).
///
/// Plain data, const-constructible: see [`EGOWHOLEMOCAP_01_12`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationParams {
    /// Image width in pixels (columns).
    pub width: u32,
    /// Image height in pixels (rows).
    pub height: u32,
    /// Distortion centre `(cx, cy)` = (column, row), pixels.
    pub centre: [f64; 2],
    /// Radius of the image circle (the domain of the polynomials), pixels.
    pub image_circle_radius: f64,
    /// `polynomialC2W` (OCamCalib `ss`): pixel radius → OCam z (negative), lowest degree first.
    pub c2w: Poly,
    /// `polynomialW2C` (OCamCalib `invpol`): OCam angle θ → pixel radius, lowest degree first.
    pub w2c: Poly,
    /// OCamCalib affine `[c, d, e]` (see the module doc for the order it is applied in).
    pub affine: [f64; 3],
}

/// A field of [`CalibrationParams`], as named in the calibration files.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Field {
    /// `polynomialC2W`.
    PolynomialC2W,
    /// `polynomialW2C`.
    PolynomialW2C,
    /// The image centre (`intrinsic[0][2]`, `intrinsic[1][2]` or `image_center`).
    Centre,
    /// The affine `[c, d, e]`.
    Affine,
    /// `size`.
    Size,
    /// `imageCircleRadius`.
    ImageCircleRadius,
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Field::PolynomialC2W => "polynomialC2W",
            Field::PolynomialW2C => "polynomialW2C",
            Field::Centre => "image centre",
            Field::Affine => "affine",
            Field::Size => "size",
            Field::ImageCircleRadius => "imageCircleRadius",
        })
    }
}

/// Why a calibration was rejected; the message names the field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CalibError {
    /// A polynomial has more coefficients than [`MAX_COEFFS`].
    TooManyCoefficients {
        /// Which polynomial.
        field: Field,
        /// How many it has.
        len: usize,
    },
    /// A polynomial has fewer coefficients than the model needs.
    TooFewCoefficients {
        /// Which polynomial.
        field: Field,
        /// How many it has.
        len: usize,
        /// How many it needs at least.
        min: usize,
    },
    /// A number is NaN or infinite.
    NotFinite {
        /// Which field.
        field: Field,
        /// Index inside the field.
        index: usize,
    },
    /// A size or radius is zero or negative.
    NotPositive {
        /// Which field.
        field: Field,
    },
    /// The centre is not inside the image.
    CentreOutsideImage {
        /// Centre column.
        cx: f64,
        /// Centre row.
        cy: f64,
    },
    /// `polynomialC2W[0]` is not negative (OCam cameras look along −z).
    C2wNotNegative {
        /// The value found.
        c2w0: f64,
    },
    /// The affine matrix is singular or mirrors the image (`c − d e ≤ 0`).
    SingularAffine {
        /// `c − d e`.
        det: f64,
    },
    /// `W2C(−π/2)`, the radius of the optical axis, is not ~0.
    AxisNotAtCentre {
        /// `W2C(−π/2)` in pixels.
        rho_px: f64,
    },
    /// A polynomial is not monotonic inside the image circle.
    NotMonotonic {
        /// Which polynomial.
        field: Field,
        /// Pixel radius where it turns.
        radius_px: f64,
    },
    /// Unproject then project misses by more than [`MAX_ROUNDTRIP_ERROR_PX`].
    NotInverse {
        /// Largest round-trip error, pixels.
        max_error_px: f64,
        /// Radius where it occurs, pixels.
        radius_px: f64,
    },
}

impl fmt::Display for CalibError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            CalibError::TooManyCoefficients { field, len } => {
                write!(f, "{field} has {len} coefficients, more than {MAX_COEFFS}")
            }
            CalibError::TooFewCoefficients { field, len, min } => {
                write!(f, "{field} has {len} coefficients, needs at least {min}")
            }
            CalibError::NotFinite { field, index } => write!(f, "{field}[{index}] is not finite"),
            CalibError::NotPositive { field } => write!(f, "{field} must be positive"),
            CalibError::CentreOutsideImage { cx, cy } => {
                write!(f, "image centre ({cx}, {cy}) is outside the image")
            }
            CalibError::C2wNotNegative { c2w0 } => write!(
                f,
                "polynomialC2W[0] = {c2w0} must be negative (OCam camera looks along -z)"
            ),
            CalibError::SingularAffine { det } => {
                write!(
                    f,
                    "affine [c, d, e] is singular or mirrors: c - d*e = {det}"
                )
            }
            CalibError::AxisNotAtCentre { rho_px } => write!(
                f,
                "polynomialW2C does not map the optical axis to the centre: W2C(-pi/2) = {rho_px} px"
            ),
            CalibError::NotMonotonic { field, radius_px } => write!(
                f,
                "{field} is not monotonic inside the image circle (turns at radius {radius_px:.1} px)"
            ),
            CalibError::NotInverse {
                max_error_px,
                radius_px,
            } => write!(
                f,
                "polynomials do not invert each other: max round-trip error {max_error_px:.4} px at radius {radius_px:.1} px"
            ),
        }
    }
}

/// A validated fisheye calibration: project, unproject and the Jacobian (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    params: CalibrationParams,
    /// W2C re-expanded around the axis: `P(α) = W2C(α − π/2)`, with `b_0` set to 0.
    w2c_alpha: Poly,
    /// `P(α)/α`: the coefficients of `P` shifted down by one degree.
    w2c_over_alpha: Poly,
    /// Model-space radius of the image circle (`R / σ_min(A)`).
    rho_max: f64,
    /// Ray angle from the axis at `rho_max`, radians.
    alpha_max: f64,
    /// Largest round-trip error measured by the validation, pixels, and where.
    roundtrip_px: f64,
    roundtrip_radius_px: f64,
    /// `W2C(−π/2)` before it was zeroed.
    axis_residual_px: f64,
}

/// Projection of one point: the pixel and its Jacobian (f64, for tools and tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectionF64 {
    /// Pixel `(u, v)`.
    pub pixel: DVec2,
    /// Rows `∂u/∂p`, `∂v/∂p`.
    pub jacobian: [DVec3; 2],
}

impl Calibration {
    /// Validates `params` (see the module doc) and builds the model, or says which field is wrong.
    pub fn new(params: &CalibrationParams) -> Result<Calibration, CalibError> {
        let p = *params;
        // Shapes and finiteness.
        for (field, poly, min) in [
            (Field::PolynomialC2W, &p.c2w, 1),
            (Field::PolynomialW2C, &p.w2c, 2),
        ] {
            if poly.len() < min {
                return Err(CalibError::TooFewCoefficients {
                    field,
                    len: poly.len(),
                    min,
                });
            }
            if let Some(index) = poly.coeffs().iter().position(|a| !a.is_finite()) {
                return Err(CalibError::NotFinite { field, index });
            }
        }
        if let Some(index) = p.centre.iter().position(|a| !a.is_finite()) {
            return Err(CalibError::NotFinite {
                field: Field::Centre,
                index,
            });
        }
        if let Some(index) = p.affine.iter().position(|a| !a.is_finite()) {
            return Err(CalibError::NotFinite {
                field: Field::Affine,
                index,
            });
        }
        if !p.image_circle_radius.is_finite() {
            return Err(CalibError::NotFinite {
                field: Field::ImageCircleRadius,
                index: 0,
            });
        }
        if p.width == 0 || p.height == 0 {
            return Err(CalibError::NotPositive { field: Field::Size });
        }
        if p.image_circle_radius <= 0.0 {
            return Err(CalibError::NotPositive {
                field: Field::ImageCircleRadius,
            });
        }
        let [cx, cy] = p.centre;
        if !(0.0..=p.width as f64).contains(&cx) || !(0.0..=p.height as f64).contains(&cy) {
            return Err(CalibError::CentreOutsideImage { cx, cy });
        }
        let c2w0 = p.c2w.coeffs()[0];
        if c2w0 >= 0.0 {
            return Err(CalibError::C2wNotNegative { c2w0 });
        }
        let [c, d, e] = p.affine;
        let det = c - d * e;
        if det <= 0.0 {
            return Err(CalibError::SingularAffine { det });
        }

        // W2C around the axis.
        let mut w2c_alpha = p.w2c.shifted(-core::f64::consts::FRAC_PI_2);
        let axis_residual_px = w2c_alpha.coeffs[0];
        if axis_residual_px.abs() > MAX_ROUNDTRIP_ERROR_PX {
            return Err(CalibError::AxisNotAtCentre {
                rho_px: axis_residual_px,
            });
        }
        w2c_alpha.coeffs[0] = 0.0;
        let w2c_over_alpha = Poly::from_slice(&w2c_alpha.coeffs()[1..]).expect("shorter");

        // Pixel-space circle radius R -> model radius: |A^-1 q| <= |q| / sigma_min(A), with
        // A = [[1, e], [d, c]] acting on (m_u, m_v).
        let fro2 = 1.0 + e * e + d * d + c * c;
        let sigma_min =
            libm::sqrt(0.5 * (fro2 - libm::sqrt((fro2 * fro2 - 4.0 * det * det).max(0.0))));
        let sigma_max =
            libm::sqrt(0.5 * (fro2 + libm::sqrt((fro2 * fro2 - 4.0 * det * det).max(0.0))));
        let rho_max = p.image_circle_radius / sigma_min;

        // Dense radial check on [0, rho_max]: monotonic C2W angle, monotonic W2C, round trip.
        let mut prev_alpha = -1.0;
        let mut prev_rho_back = -1.0;
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..=VALIDATION_SAMPLES {
            let rho = rho_max * i as f64 / VALIDATION_SAMPLES as f64;
            let alpha = libm::atan2(rho, -p.c2w.eval(rho));
            if alpha <= prev_alpha {
                return Err(CalibError::NotMonotonic {
                    field: Field::PolynomialC2W,
                    radius_px: rho,
                });
            }
            let rho_back = w2c_alpha.eval(alpha);
            if rho_back <= prev_rho_back {
                return Err(CalibError::NotMonotonic {
                    field: Field::PolynomialW2C,
                    radius_px: rho,
                });
            }
            // Pixel error: the radial miss of the model as built (b_0 zeroed) mapped through A,
            // which stretches it by at most sigma_max.
            let err_px = (rho_back - rho).abs() * sigma_max;
            if err_px > worst.0 {
                worst = (err_px, rho);
            }
            prev_alpha = alpha;
            prev_rho_back = rho_back;
        }
        if worst.0 > MAX_ROUNDTRIP_ERROR_PX {
            return Err(CalibError::NotInverse {
                max_error_px: worst.0,
                radius_px: worst.1,
            });
        }
        Ok(Calibration {
            params: p,
            w2c_alpha,
            w2c_over_alpha,
            rho_max,
            alpha_max: prev_alpha,
            roundtrip_px: worst.0,
            roundtrip_radius_px: worst.1,
            axis_residual_px,
        })
    }

    /// This calibration for an image of `width` x `height`: itself when the sizes match, or
    /// the centre crop of a wider sensor image of the same height (the SceneEgo 1024 x 1024
    /// frames of a 1280 x 1024 rig: the principal point moves left by half the cut). `None`
    /// when the image is neither.
    pub fn fit_to_image(&self, width: u32, height: u32) -> Option<Calibration> {
        let p = self.params;
        if (p.width, p.height) == (width, height) {
            return Some(*self);
        }
        if p.height == height && width < p.width && (p.width - width).is_multiple_of(2) {
            let mut q = p;
            q.width = width;
            q.centre[0] -= ((p.width - width) / 2) as f64;
            return Calibration::new(&q).ok();
        }
        None
    }

    /// The shipped default: EgoWholeMocap's `fisheye.calibration_01_12.json` (Apache-2.0), from
    /// the const data [`EGOWHOLEMOCAP_01_12`] (no_std; validated here, no heap).
    pub fn default_egowholemocap() -> Calibration {
        Calibration::new(&EGOWHOLEMOCAP_01_12).expect("shipped calibration is valid (tested)")
    }

    /// The numbers this calibration was built from.
    pub fn params(&self) -> &CalibrationParams {
        &self.params
    }

    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.params.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.params.height
    }

    /// Distortion centre `(u, v)` = (column, row), pixels.
    pub fn centre(&self) -> Vec2 {
        Vec2::new(self.params.centre[0] as f32, self.params.centre[1] as f32)
    }

    /// Image circle radius, pixels.
    pub fn radius(&self) -> f32 {
        self.params.image_circle_radius as f32
    }

    /// Largest angle from the optical axis that projects inside the image circle, radians.
    pub fn max_angle_rad(&self) -> f64 {
        self.alpha_max
    }

    /// Full field of view (twice [`Self::max_angle_rad`]), degrees.
    pub fn field_of_view_deg(&self) -> f64 {
        2.0 * self.alpha_max.to_degrees()
    }

    /// Largest unproject→project error found by the validation (pixels) and its radius (pixels).
    pub fn validated_roundtrip_px(&self) -> (f64, f64) {
        (self.roundtrip_px, self.roundtrip_radius_px)
    }

    /// `W2C(−π/2)` of the file (pixels), zeroed in the model so the axis maps to the centre.
    pub fn axis_residual_px(&self) -> f64 {
        self.axis_residual_px
    }

    /// True when pixel `(u, v)` lies inside (or on) the image circle.
    pub fn is_inside_image_circle(&self, pixel: Vec2) -> bool {
        (pixel - self.centre()).length_squared() <= self.radius() * self.radius()
    }

    /// Pixel of camera-frame point `p_cam`, or `None` when it is the origin, not finite, or
    /// further than the field of view from the axis (behind the camera included).
    pub fn project(&self, p_cam: Vec3) -> Option<Vec2> {
        self.project_f64(p_cam.as_dvec3())
            .map(|q| q.pixel.as_vec2())
    }

    /// [`Self::project`] with the 2×3 Jacobian of the pixel with respect to `p_cam` (the
    /// solver's per-joint call). Exact at the optical axis (the limit).
    pub fn project_with_jacobian(&self, p_cam: Vec3) -> Option<(Vec2, Jacobian2x3)> {
        self.project_f64(p_cam.as_dvec3()).map(|q| {
            (
                q.pixel.as_vec2(),
                [q.jacobian[0].as_vec3(), q.jacobian[1].as_vec3()],
            )
        })
    }

    /// Unit ray (camera frame) through pixel `(u, v)`, or `None` outside the image circle's
    /// model domain or for a non-finite pixel.
    pub fn unproject(&self, pixel: Vec2) -> Option<Vec3> {
        self.unproject_f64(pixel.as_dvec2()).map(|r| r.as_vec3())
    }

    /// f64 projection with Jacobian (see [`Self::project_with_jacobian`]).
    pub fn project_f64(&self, p: DVec3) -> Option<ProjectionF64> {
        if !p.is_finite() || p == DVec3::ZERO {
            return None;
        }
        let (x, y, z) = (p.x, p.y, p.z);
        let r2 = x * x + y * y;
        let r = libm::sqrt(r2);
        let alpha = libm::atan2(r, z);
        // A nanoradian of slack so that the circle's own edge, unprojected, projects back.
        if alpha > self.alpha_max + 1e-9 {
            return None;
        }
        let n2 = r2 + z * z;
        // h = alpha / r and dh/dr; series in t = r / z near the axis (0/0 there).
        let (h, h_r) = if z > 0.0 && r < SERIES_T * z {
            let t = r / z;
            let t2 = t * t;
            let f = 1.0 + t2 * (-1.0 / 3.0 + t2 * (1.0 / 5.0 + t2 * (-1.0 / 7.0 + t2 / 9.0)));
            let fp = t * (-2.0 / 3.0 + t2 * (4.0 / 5.0 + t2 * (-6.0 / 7.0 + t2 * 8.0 / 9.0)));
            (f / z, fp / (z * z))
        } else if r > 0.0 {
            (alpha / r, (z * r / n2 - alpha) / r2)
        } else {
            return None;
        };
        let h_z = -1.0 / n2;
        let alpha_r = z / n2;
        let alpha_z = -r / n2;
        let (q, q_a) = self.w2c_over_alpha.eval_d(alpha);
        // s = rho / r = Q(alpha) * h.
        let s = q * h;
        let s_r = q_a * alpha_r * h + q * h_r;
        let s_z = q_a * alpha_z * h + q * h_z;
        let (ux, uy) = if r > 0.0 { (x / r, y / r) } else { (0.0, 0.0) };
        let mu = x * s;
        let mv = y * s;
        let jm_u = DVec3::new(s + x * s_r * ux, x * s_r * uy, x * s_z);
        let jm_v = DVec3::new(y * s_r * ux, s + y * s_r * uy, y * s_z);
        let [c, d, e] = self.params.affine;
        let [cx, cy] = self.params.centre;
        Some(ProjectionF64 {
            pixel: DVec2::new(cx + mu + e * mv, cy + d * mu + c * mv),
            jacobian: [jm_u + e * jm_v, d * jm_u + c * jm_v],
        })
    }

    /// f64 unprojection (see [`Self::unproject`]).
    pub fn unproject_f64(&self, pixel: DVec2) -> Option<DVec3> {
        if !pixel.is_finite() {
            return None;
        }
        let [c, d, e] = self.params.affine;
        let [cx, cy] = self.params.centre;
        let du = pixel.x - cx;
        let dv = pixel.y - cy;
        let det = c - d * e;
        let mu = (c * du - e * dv) / det;
        let mv = (dv - d * du) / det;
        let rho = libm::sqrt(mu * mu + mv * mv);
        if rho > self.rho_max * (1.0 + 1e-12) {
            return None;
        }
        let ray = DVec3::new(mu, mv, -self.params.c2w.eval(rho));
        Some(ray / ray.length())
    }

    /// The angle-to-radius polynomial in the axis basis, `P(α) = W2C(α − π/2)` with `b_0 = 0`.
    pub fn w2c_alpha(&self) -> &Poly {
        &self.w2c_alpha
    }
}

/// The map between image pixels and the local model's input crop: the square of side
/// `2 R` centred on the distortion centre (the image circle's bounding square), scaled to
/// `S × S`.
///
/// `crop = (pixel − (centre − (R, R))) · S / (2 R)`, both in continuous coordinates with the
/// same origin convention (a crop pixel `q` samples the image at [`CropMap::to_image`]`(q)`), so
/// the centre maps to `(S/2, S/2)` and the circle to the inscribed circle of radius `S/2`.
/// Preprocessing must resample with this same map; the inverse is exact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropMap {
    origin: Vec2,
    scale: f32,
    side: u32,
}

impl CropMap {
    /// The crop of `calib`'s image circle resized to `side × side`.
    pub fn new(calib: &Calibration, side: u32) -> CropMap {
        let r = calib.radius();
        CropMap {
            origin: calib.centre() - Vec2::splat(r),
            scale: side as f32 / (2.0 * r),
            side,
        }
    }

    /// Crop side `S` in crop pixels.
    pub fn side(&self) -> u32 {
        self.side
    }

    /// Crop pixels per image pixel (`S / 2R`); also `∂crop/∂pixel`, for chaining Jacobians.
    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// Image pixel of the crop's `(0, 0)`: `centre − (R, R)`.
    pub fn origin(&self) -> Vec2 {
        self.origin
    }

    /// Image pixel → crop coordinates.
    pub fn to_crop(&self, pixel: Vec2) -> Vec2 {
        (pixel - self.origin) * self.scale
    }

    /// Crop coordinates → image pixel.
    pub fn to_image(&self, crop: Vec2) -> Vec2 {
        crop / self.scale + self.origin
    }
}

const fn poly(c: &[f64]) -> Poly {
    match Poly::from_slice(c) {
        Some(p) => p,
        None => panic!("too many coefficients"),
    }
}

/// EgoWholeMocap's `fisheye.calibration_01_12.json` (Apache-2.0), as const data: the numbers
/// the JSON loader reads from `models/calib/egowholemocap_01_12.json` (a test checks they are
/// identical). The affine is the file's `c`, `d`, `e` keys (its `affine` array is a stale copy of
/// GlobalEgoMocap's; see the module doc).
pub const EGOWHOLEMOCAP_01_12: CalibrationParams = CalibrationParams {
    width: 1280,
    height: 1024,
    centre: [614.668874, 527.479001],
    image_circle_radius: 512.0,
    c2w: poly(&[
        -291.630265369031,
        0.0,
        0.000939403451257915,
        1.43256517403295e-06,
        -3.96336085821908e-09,
        7.18976101563156e-12,
        4.60670380923631e-15,
    ]),
    w2c: poly(&[
        432.369530, 215.266504, -44.714138, 36.138109, 19.152423, -19.063185, 10.143698, 15.609481,
        -9.845174, -4.933322, 5.333398, 0.984883, -1.098085, 0.171683, 0.203421,
    ]),
    affine: [
        0.999679022443621,
        -3.408_673_842_834_45e-4,
        -2.833547330408846e-04,
    ],
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taylor_shift_matches_direct_evaluation() {
        let p = poly(&[1.0, -2.0, 0.5, 3.0, -0.25]);
        let q = p.shifted(-1.3);
        for x in [-2.0, -0.1, 0.0, 0.7, 2.5] {
            assert!((q.eval(x) - p.eval(x - 1.3)).abs() < 1e-12);
        }
    }

    #[test]
    fn horner_derivative() {
        let p = poly(&[1.0, -2.0, 0.5, 3.0]);
        let (v, dv) = p.eval_d(0.8);
        assert!((v - p.eval(0.8)).abs() < 1e-15);
        assert!((dv - (-2.0 + 2.0 * 0.5 * 0.8 + 3.0 * 3.0 * 0.64)).abs() < 1e-12);
    }

    /// The measurement behind "f64 inside" (module doc, Precision).
    #[test]
    fn f32_axis_basis_would_spend_the_error_budget() {
        let c = Calibration::default_egowholemocap();
        let f32_horner = |p: &Poly, x: f64| {
            p.coeffs()
                .iter()
                .rev()
                .fold(0.0f32, |acc, &a| acc * x as f32 + a as f32) as f64
        };
        let (mut err_alpha, mut err_theta) = (0.0f64, 0.0f64);
        for i in 0..=2000 {
            let alpha = c.max_angle_rad() * i as f64 / 2000.0;
            let exact = c.w2c_alpha().eval(alpha);
            err_alpha = err_alpha.max((f32_horner(c.w2c_alpha(), alpha) - exact).abs());
            let theta = alpha - core::f64::consts::FRAC_PI_2;
            let w2c = &c.params().w2c;
            err_theta = err_theta.max((f32_horner(w2c, theta) - w2c.eval(theta)).abs());
        }
        assert!(
            err_alpha > MAX_ROUNDTRIP_ERROR_PX,
            "f32 axis basis: {err_alpha} px"
        );
        assert!(err_theta < 1e-3, "f32 theta basis: {err_theta} px");
    }

    #[test]
    fn too_many_coefficients_is_refused() {
        assert!(Poly::from_slice(&[1.0; MAX_COEFFS]).is_some());
        assert!(Poly::from_slice(&[1.0; MAX_COEFFS + 1]).is_none());
    }
}

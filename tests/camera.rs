//! The fisheye model against its contract: round trips over the whole image circle of every
//! bundled calibration, the analytic Jacobian against finite differences at the hard cases,
//! the conventions against OCamCalib's own formulas, and rejection of malformed files.
use egopose::camera::{
    CalibError, Calibration, CalibrationParams, CropMap, EGOWHOLEMOCAP_01_12, Field, Poly,
};
use egopose::device::calib::{self, Format};
use egopose::skeleton::{Joint, MEAN3D_CAM};
use glam::{DVec2, DVec3, Vec2, Vec3};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/camera")
        .join(name)
}

const BUNDLED: [&str; 6] = [
    "egowholemocap_01_12.json",
    "egorear_camera_back_left.json",
    "egorear_camera_back_right.json",
    "egorear_camera_front_left.json",
    "egorear_camera_front_right.json",
    "ocamcalib_calib_results_fisheye.txt",
];

fn bundled() -> Vec<(String, Calibration)> {
    BUNDLED
        .iter()
        .map(|n| {
            let f = calib::load(&data(n)).unwrap_or_else(|e| panic!("{e}"));
            (n.to_string(), f.calibration)
        })
        .collect()
}

/// Pixels over the whole image circle: the centre, tiny radii, a dense radial grid and the
/// edge itself, at 120 angles.
fn circle_pixels(c: &Calibration) -> Vec<DVec2> {
    let [cx, cy] = c.params().centre;
    let r_max = c.params().image_circle_radius;
    let mut radii = vec![0.0, 1e-9, 1e-6, 1e-3, 0.1, 0.5];
    radii.extend((1..=500).map(|i| r_max * i as f64 / 500.0));
    radii.push(r_max * (1.0 - 1e-9));
    let mut out = vec![DVec2::new(cx, cy)];
    for k in 0..120 {
        let a = k as f64 * core::f64::consts::TAU / 120.0;
        for &r in &radii {
            out.push(DVec2::new(cx + r * a.cos(), cy + r * a.sin()));
        }
    }
    out
}

#[test]
fn every_bundled_calibration_round_trips_over_the_whole_image_circle() {
    for (name, c) in bundled() {
        let mut worst = (0.0f64, DVec2::ZERO);
        let mut worst_f32 = 0.0f32;
        for px in circle_pixels(&c) {
            let ray = c
                .unproject_f64(px)
                .unwrap_or_else(|| panic!("{name}: no ray at {px}"));
            assert!((ray.length() - 1.0).abs() < 1e-12);
            let back = c
                .project_f64(ray)
                .unwrap_or_else(|| panic!("{name}: ray of {px} does not project"))
                .pixel;
            let e = (back - px).length();
            if e > worst.0 {
                worst = (e, px);
            }
            // The device-facing f32 API meets the same target.
            let pf = px.as_vec2();
            // Rounding to f32 may push a pixel on the edge just outside the circle.
            if (pf.as_dvec2() - DVec2::from(c.params().centre)).length()
                > c.params().image_circle_radius - 1e-3
            {
                continue;
            }
            let back32 = c.project(c.unproject(pf).unwrap()).unwrap();
            worst_f32 = worst_f32.max((back32 - pf).length());
        }
        assert!(
            worst.0 < 0.05,
            "{name}: round trip {} px at {}",
            worst.0,
            worst.1
        );
        assert!(worst_f32 < 0.05, "{name}: f32 round trip {worst_f32} px");
        // The validation's own measurement agrees with the dense 2D sampling.
        assert!(c.validated_roundtrip_px().0 < 0.05);
    }
}

#[test]
fn points_project_and_unproject_back_to_their_direction() {
    for (name, c) in bundled() {
        let mut seed = 7u64;
        for _ in 0..2000 {
            let alpha = c.max_angle_rad() * rand01(&mut seed);
            let phi = core::f64::consts::TAU * rand01(&mut seed);
            let depth = 0.05 + 10.0 * rand01(&mut seed);
            let dir = DVec3::new(
                alpha.sin() * phi.cos(),
                alpha.sin() * phi.sin(),
                alpha.cos(),
            );
            let px = c.project_f64(dir * depth).unwrap().pixel;
            let ray = c.unproject_f64(px).unwrap();
            // 1e-4 rad is about 0.03 px for these lenses (~300 px/rad).
            assert!(
                ray.angle_between(dir) < 1e-4,
                "{name}: alpha {alpha} phi {phi}"
            );
        }
    }
}

fn rand01(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

fn fd_jacobian(c: &Calibration, p: DVec3) -> [DVec3; 2] {
    let h = 1e-6 * p.length().max(1e-3);
    let mut rows = [DVec3::ZERO; 2];
    for k in 0..3 {
        let mut d = DVec3::ZERO;
        d[k] = h;
        let a = c.project_f64(p + d).expect("p + h projects").pixel;
        let b = c.project_f64(p - d).expect("p - h projects").pixel;
        let g = (a - b) / (2.0 * h);
        rows[0][k] = g.x;
        rows[1][k] = g.y;
    }
    rows
}

fn assert_jacobian(name: &str, c: &Calibration, p: DVec3) {
    let j = c.project_f64(p).unwrap().jacobian;
    let f = fd_jacobian(c, p);
    for r in 0..2 {
        assert!(j[r].is_finite(), "{name}: non-finite Jacobian at {p}");
        let rel = (j[r] - f[r]).length() / j[r].length();
        assert!(
            rel < 1e-3,
            "{name}: row {r} at {p}: analytic {} vs fd {} (rel {rel})",
            j[r],
            f[r]
        );
    }
}

#[test]
fn jacobian_matches_finite_differences_at_the_hard_cases() {
    for (name, c) in bundled() {
        let amax = c.max_angle_rad();
        let mut points = vec![
            // On the optical axis and just off it (the 0/0 of rho / r).
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(1e-12, 0.0, 1.0),
            DVec3::new(0.0, -1e-9, 0.3),
            DVec3::new(1e-6, 2e-6, 2.0),
            DVec3::new(-1e-4, 3e-5, 1.0),
            // Both sides of the series switch (r / z = 0.05).
            DVec3::new(0.05 * (1.0 - 1e-7), 0.0, 1.0),
            DVec3::new(0.05 * (1.0 + 1e-7), 0.0, 1.0),
            DVec3::new(0.0, 0.05, 1.0),
        ];
        // At the circle's edge (just inside the field of view), at several azimuths.
        for k in 0..8 {
            let phi = k as f64 * core::f64::consts::FRAC_PI_4 + 0.1;
            let a = amax * (1.0 - 1e-4);
            points.push(DVec3::new(
                a.sin() * phi.cos(),
                a.sin() * phi.sin(),
                a.cos(),
            ));
        }
        // 90 degrees off axis (z = 0) where the fisheye sees that far.
        if amax > core::f64::consts::FRAC_PI_2 + 1e-3 {
            points.push(DVec3::new(0.3, -0.4, 0.0));
        }
        // Random directions at depths from 5 cm to 20 m.
        let mut seed = 99u64;
        for _ in 0..300 {
            let a = amax * (1.0 - 1e-4) * rand01(&mut seed);
            let phi = core::f64::consts::TAU * rand01(&mut seed);
            let depth = 0.05 * 400f64.powf(rand01(&mut seed));
            points.push(depth * DVec3::new(a.sin() * phi.cos(), a.sin() * phi.sin(), a.cos()));
        }
        for p in points {
            assert_jacobian(&name, &c, p);
        }
    }
}

#[test]
fn optical_axis_maps_to_the_centre_with_the_limit_jacobian() {
    let c = Calibration::default_egowholemocap();
    for z in [0.01, 1.0, 30.0] {
        let q = c.project_f64(DVec3::new(0.0, 0.0, z)).unwrap();
        assert_eq!(q.pixel, DVec2::from(c.params().centre));
        // Limit: d rho / d alpha at the axis (b1) over the depth, through the affine.
        let b1 = c.w2c_alpha().coeffs()[1];
        let [cc, d, e] = c.params().affine;
        let exp_u = DVec3::new(b1 / z, e * b1 / z, 0.0);
        let exp_v = DVec3::new(d * b1 / z, cc * b1 / z, 0.0);
        assert!((q.jacobian[0] - exp_u).length() < 1e-9 * exp_u.length());
        assert!((q.jacobian[1] - exp_v).length() < 1e-9 * exp_v.length());
    }
    // The f32 API agrees and has no NaN on the axis.
    let (px, j) = c.project_with_jacobian(Vec3::new(0.0, 0.0, 1.0)).unwrap();
    assert_eq!(px, c.centre());
    assert!(j.iter().all(|r| r.is_finite()));
    // The f32 centre is the f64 one rounded (~1e-5 px), hence not exactly the axis.
    assert!(c.unproject(c.centre()).unwrap().angle_between(Vec3::Z) < 1e-6);
    assert_eq!(
        c.unproject_f64(DVec2::from(c.params().centre)),
        Some(DVec3::Z)
    );
}

#[test]
fn f32_api_is_the_f64_model_rounded() {
    let c = Calibration::default_egowholemocap();
    for p in MEAN3D_CAM {
        let p = Vec3::from(p);
        let (px, j) = c.project_with_jacobian(p).unwrap();
        let q = c.project_f64(p.as_dvec3()).unwrap();
        assert_eq!(px, q.pixel.as_vec2());
        assert_eq!(j, [q.jacobian[0].as_vec3(), q.jacobian[1].as_vec3()]);
        assert_eq!(c.project(p), Some(px));
    }
}

#[test]
fn outside_the_field_of_view_is_reported_not_garbage() {
    for (name, c) in bundled() {
        let amax = c.max_angle_rad();
        let a = amax + 1e-3;
        assert!(
            c.project(Vec3::new(a.sin() as f32, 0.0, a.cos() as f32))
                .is_none(),
            "{name}"
        );
        assert!(c.project(Vec3::new(0.0, 0.0, -1.0)).is_none(), "{name}");
        assert!(c.project(Vec3::ZERO).is_none());
        assert!(c.project(Vec3::new(f32::NAN, 0.0, 1.0)).is_none());
        assert!(c.project(Vec3::new(0.0, 0.0, f32::INFINITY)).is_none());
        // Just inside projects inside the image circle (to within the round-trip error).
        let a = amax * (1.0 - 1e-6);
        let px = c
            .project(Vec3::new(0.0, a.sin() as f32, a.cos() as f32))
            .unwrap();
        assert!((px - c.centre()).length() <= c.radius() * 1.001, "{name}");
        // Pixels outside the circle have no ray; the image corner (0, 0) is outside for every
        // bundled JSON file, and the OCam text's disc ends at the farthest corner.
        let r = c.radius() * 1.01;
        assert!(
            c.unproject(c.centre() + Vec2::new(r, 0.0)).is_none(),
            "{name}"
        );
        assert!(c.unproject(Vec2::new(f32::NAN, 1.0)).is_none());
        assert!(!c.is_inside_image_circle(c.centre() + Vec2::new(0.0, r)));
        assert!(c.is_inside_image_circle(c.centre() + Vec2::new(0.0, c.radius() * 0.99)));
    }
}

/// OCamCalib's own `world2cam` (its C reference, in its own frame: x along rows, y along
/// columns, looking along -z; the result is (row, column)), written out here independently.
fn ocam_world2cam(
    invpol: &[f64],
    xc_row: f64,
    yc_col: f64,
    cde: [f64; 3],
    p: [f64; 3],
) -> [f64; 2] {
    let norm = (p[0] * p[0] + p[1] * p[1]).sqrt();
    let theta = (p[2] / norm).atan();
    let rho: f64 = invpol
        .iter()
        .enumerate()
        .map(|(i, a)| a * theta.powi(i as i32))
        .sum();
    let (x, y) = (p[0] / norm * rho, p[1] / norm * rho);
    let [c, d, e] = cde;
    [x * c + y * d + xc_row, x * e + y + yc_col]
}

#[test]
fn conventions_match_ocamcalib_world2cam_including_the_affine_order() {
    let txt = calib::load(&data("ocamcalib_calib_results_fisheye.txt")).unwrap();
    let egowhole = Calibration::default_egowholemocap();
    // A strongly skewed affine makes a wrong order visible (tens of pixels).
    let mut skewed = EGOWHOLEMOCAP_01_12;
    skewed.affine = [1.02, 0.03, -0.04];
    let skewed = Calibration::new(&skewed).unwrap();
    for c in [txt.calibration, egowhole, skewed] {
        let prm = c.params();
        let mut seed = 5u64;
        for _ in 0..500 {
            let a = c.max_angle_rad() * (0.02 + 0.97 * rand01(&mut seed));
            let phi = core::f64::consts::TAU * rand01(&mut seed);
            let p = DVec3::new(a.sin() * phi.cos(), a.sin() * phi.sin(), a.cos()) * 2.0;
            let ours = c.project_f64(p).unwrap().pixel;
            // egopose -> OCam frame: x_o = y, y_o = x, z_o = -z.
            let [row, col] = ocam_world2cam(
                prm.w2c.coeffs(),
                prm.centre[1],
                prm.centre[0],
                prm.affine,
                [p.y, p.x, -p.z],
            );
            // Equal up to the zeroed axis residual W2C(-pi/2) (< 0.01 px here).
            let tol = c.axis_residual_px().abs() * 1.1 + 1e-9;
            assert!((ours.x - col).abs() <= tol, "u {} vs col {col}", ours.x);
            assert!((ours.y - row).abs() <= tol, "v {} vs row {row}", ours.y);
        }
    }
}

#[test]
fn ocamcalib_text_is_read_row_then_column_and_height_then_width() {
    let f = calib::load(&data("ocamcalib_calib_results_fisheye.txt")).unwrap();
    assert_eq!(f.format, Format::OcamTxt);
    let p = f.calibration.params();
    assert_eq!((p.width, p.height), (1024, 768));
    // The file's centre line is "381.777786 505.480427" (row, column).
    assert_eq!(p.centre, [505.480427, 381.777786]);
    assert_eq!(
        p.c2w.coeffs(),
        &[-5.517655e2, 0.0, 8.372454e-4, -6.474789e-7, 1.235631e-9]
    );
    assert_eq!(p.w2c.len(), 8);
    assert_eq!(p.w2c.coeffs()[0], 730.949123);
    assert_eq!(p.w2c.coeffs()[7], -42.961956);
    assert_eq!(p.affine, [1.0, 0.0, 0.0]);
    // No circle in the format: the disc reaches the farthest corner, here (1024, 768).
    let far = (1024.0f64 - 505.480427).hypot(768.0 - 381.777786);
    assert!((p.image_circle_radius - far).abs() < 1e-9);
    assert!(f.calibration.unproject(Vec2::new(1023.0, 767.0)).is_some());
}

#[test]
fn json_variants_read_the_centre_from_intrinsic_or_image_center() {
    let w = calib::load(&data("egowholemocap_01_12.json")).unwrap();
    assert_eq!(w.format, Format::JsonIntrinsic);
    assert_eq!(w.name, "new_calibration");
    assert_eq!(w.calibration.params().centre, [614.668874, 527.479001]);
    assert_eq!(
        (w.calibration.width(), w.calibration.height()),
        (1280, 1024)
    );
    // The separate c, d, e keys win over the stale `affine` array.
    assert_eq!(
        w.calibration.params().affine,
        [
            0.999679022443621,
            -3.408_673_842_834_45e-4,
            -2.833547330408846e-04
        ]
    );
    let r = calib::load(&data("egorear_camera_front_left.json")).unwrap();
    assert_eq!(r.format, Format::JsonImageCenter);
    assert_eq!(r.calibration.params().centre, [426.391953, 442.934625]);
    assert_eq!(
        r.calibration.params().affine,
        [1.000199, -0.000043, -0.000066]
    );
    assert_eq!(r.calibration.radius(), 436.0);
}

#[test]
fn shipped_default_is_the_apache_file_and_equals_the_const_data() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped = std::fs::read(root.join("models/calib/egowholemocap_01_12.json")).unwrap();
    let copy = std::fs::read(data("egowholemocap_01_12.json")).unwrap();
    assert_eq!(shipped, copy);
    assert_eq!(shipped, calib::EGOWHOLEMOCAP_01_12_JSON.as_bytes());
    let parsed = Calibration::default_egowholemocap_from_json();
    assert_eq!(*parsed.params(), EGOWHOLEMOCAP_01_12);
    assert_eq!(parsed, Calibration::default_egowholemocap());
}

#[test]
fn mean_skeleton_lands_where_the_real_frames_show_the_body() {
    // The visual check of `egopose overlay`, as numbers: feet near the centre, the shoulders
    // and neck in the lower half (about 0.45 R below the centre, where the real frames show
    // them; the chin is at the lower edge), the wearer's right on the image's right.
    let c = Calibration::default_egowholemocap();
    let px = |j: Joint| c.project(Vec3::from(MEAN3D_CAM[j.index()])).unwrap();
    let (ctr, r) = (c.centre(), c.radius());
    for toe in [Joint::RToe, Joint::LToe] {
        assert!(
            (px(toe) - ctr).length() < 0.25 * r,
            "{toe:?} at {}",
            px(toe)
        );
    }
    for s in [Joint::RShoulder, Joint::LShoulder, Joint::Neck] {
        assert!(
            px(s).y > ctr.y + 0.4 * r && px(s).y < ctr.y + 0.6 * r,
            "{s:?} at {}",
            px(s)
        );
        assert!(c.is_inside_image_circle(px(s)));
    }
    assert!(px(Joint::RShoulder).x > ctr.x + 0.1 * r);
    assert!(px(Joint::LShoulder).x < ctr.x - 0.1 * r);
}

#[test]
fn crop_map_takes_the_circle_to_the_inscribed_circle_of_the_crop() {
    let c = Calibration::default_egowholemocap();
    let m = CropMap::new(&c, 256);
    assert_eq!(m.side(), 256);
    assert!((m.scale() - 256.0 / 1024.0).abs() < 1e-7);
    assert!((m.to_crop(c.centre()) - Vec2::splat(128.0)).length() < 1e-4);
    let edge = c.centre() + Vec2::new(c.radius(), 0.0);
    assert!((m.to_crop(edge) - Vec2::new(256.0, 128.0)).length() < 1e-4);
    let top = c.centre() - Vec2::new(0.0, c.radius());
    assert!((m.to_crop(top) - Vec2::new(128.0, 0.0)).length() < 1e-4);
    assert!((m.to_image(Vec2::ZERO) - m.origin()).length() < 1e-4);
    for p in [
        Vec2::new(0.0, 0.0),
        Vec2::new(613.2, 901.7),
        Vec2::new(1279.0, 1023.0),
    ] {
        assert!((m.to_image(m.to_crop(p)) - p).length() < 1e-3);
    }
}

// ---- rejection of malformed calibrations ----

fn egowhole_json() -> serde_json::Value {
    serde_json::from_str(calib::EGOWHOLEMOCAP_01_12_JSON).unwrap()
}

fn parse(v: &serde_json::Value) -> Result<calib::CalibFile, calib::LoadError> {
    calib::parse_json(&v.to_string(), Path::new("bad.json"))
}

fn rejected(v: &serde_json::Value) -> String {
    let e = parse(v).expect_err("should be rejected");
    let msg = e.to_string();
    assert!(msg.starts_with("bad.json: "), "{msg}");
    msg
}

#[test]
fn non_finite_numbers_are_rejected_naming_the_field_and_index() {
    let mut p = EGOWHOLEMOCAP_01_12;
    let mut w = p.w2c.coeffs().to_vec();
    w[3] = f64::NAN;
    p.w2c = Poly::from_slice(&w).unwrap();
    let e = Calibration::new(&p).unwrap_err();
    assert_eq!(
        e,
        CalibError::NotFinite {
            field: Field::PolynomialW2C,
            index: 3
        }
    );
    assert_eq!(e.to_string(), "polynomialW2C[3] is not finite");
    let mut p = EGOWHOLEMOCAP_01_12;
    p.centre[1] = f64::INFINITY;
    assert_eq!(
        Calibration::new(&p).unwrap_err().to_string(),
        "image centre[1] is not finite"
    );
    let mut p = EGOWHOLEMOCAP_01_12;
    p.affine[2] = f64::NAN;
    assert!(matches!(
        Calibration::new(&p),
        Err(CalibError::NotFinite {
            field: Field::Affine,
            index: 2
        })
    ));
    // JSON has no NaN: a non-number or an overflowing literal is refused by the loader.
    let mut v = egowhole_json();
    v["polynomialC2W"][2] = serde_json::json!("x");
    assert!(rejected(&v).contains("`polynomialC2W[2]`: expected a number"));
    let text = calib::EGOWHOLEMOCAP_01_12_JSON.replace("432.369530", "1e400");
    assert!(calib::parse_json(&text, Path::new("bad.json")).is_err());
}

#[test]
fn missing_keys_and_bad_lengths_are_rejected_naming_the_field() {
    for k in [
        "polynomialC2W",
        "polynomialW2C",
        "size",
        "imageCircleRadius",
    ] {
        let mut v = egowhole_json();
        v.as_object_mut().unwrap().remove(k);
        assert!(
            rejected(&v).contains(&format!("missing field `{k}`")),
            "{k}"
        );
    }
    let mut v = egowhole_json();
    v.as_object_mut().unwrap().remove("intrinsic");
    assert!(rejected(&v).contains("no image centre"));
    let mut v = egowhole_json();
    v["polynomialW2C"] = serde_json::json!(vec![1.0; 21]);
    assert!(rejected(&v).contains("polynomialW2C has 21 coefficients, more than 20"));
    let mut v = egowhole_json();
    v["polynomialW2C"] = serde_json::json!([1.0]);
    assert!(rejected(&v).contains("polynomialW2C has 1 coefficients, needs at least 2"));
    let mut v = egowhole_json();
    v["size"] = serde_json::json!([1280, 1024, 3]);
    assert!(rejected(&v).contains("field `size`"));
    let mut v = egowhole_json();
    v["size"] = serde_json::json!([1280.5, 1024]);
    assert!(rejected(&v).contains("size[0]"));
    let mut v = egowhole_json();
    for k in ["c", "d", "e"] {
        v.as_object_mut().unwrap().remove(k);
    }
    v["affine"] = serde_json::json!([1.0, 0.0]);
    assert!(rejected(&v).contains("field `affine`"));
    let mut v = egowhole_json();
    v.as_object_mut().unwrap().remove("d");
    assert!(rejected(&v).contains("`c`, `d`, `e` (the affine) must be given together"));
    let mut v = egowhole_json();
    v["e"] = serde_json::json!("0.1");
    assert!(rejected(&v).contains("field `e`: expected a number"));
    let mut v = egowhole_json();
    v["image_center"] = serde_json::json!([600.0, 500.0]);
    assert!(rejected(&v).contains("disagree"));
    assert!(
        calib::parse_json("[1, 2]", Path::new("bad.json"))
            .unwrap_err()
            .to_string()
            .contains("expected a JSON object")
    );
}

#[test]
fn inconsistent_geometry_is_rejected_naming_the_field() {
    // Centre outside the image.
    let mut v = egowhole_json();
    v["intrinsic"][0][2] = serde_json::json!(2000.0);
    assert!(rejected(&v).contains("image centre (2000, 527.479001) is outside the image"));
    // C2W looking the wrong way.
    let mut v = egowhole_json();
    v["polynomialC2W"][0] = serde_json::json!(291.6);
    assert!(rejected(&v).contains("polynomialC2W[0] = 291.6 must be negative"));
    // Zero radius, zero size, mirroring affine.
    let mut v = egowhole_json();
    v["imageCircleRadius"] = serde_json::json!(0.0);
    assert!(rejected(&v).contains("imageCircleRadius must be positive"));
    let mut v = egowhole_json();
    v["size"] = serde_json::json!([0, 1024]);
    assert!(rejected(&v).contains("size must be positive"));
    let mut v = egowhole_json();
    v["c"] = serde_json::json!(-1.0);
    assert!(rejected(&v).contains("affine [c, d, e] is singular or mirrors"));
}

#[test]
fn polynomials_that_do_not_invert_each_other_are_rejected() {
    // A perturbed W2C (scaled by 1.001: the axis still maps to the centre) misses its C2W by
    // half a pixel at the edge.
    let mut v = egowhole_json();
    let w2c: Vec<f64> = calib::load(&data("egowholemocap_01_12.json"))
        .unwrap()
        .calibration
        .params()
        .w2c
        .coeffs()
        .iter()
        .map(|a| a * 1.001)
        .collect();
    v["polynomialW2C"] = serde_json::json!(w2c);
    let e = parse(&v).unwrap_err();
    match e.invalid {
        Some(CalibError::NotInverse {
            max_error_px,
            radius_px,
        }) => {
            assert!(
                max_error_px > 0.3 && radius_px > 400.0,
                "{max_error_px} at {radius_px}"
            );
        }
        other => panic!("expected NotInverse, got {other:?}"),
    }
    assert!(
        e.to_string()
            .contains("polynomials do not invert each other: max round-trip error")
    );
    // A W2C that does not vanish on the axis (constant term off by 0.2 px).
    let mut v = egowhole_json();
    v["polynomialW2C"][0] = serde_json::json!(432.369530 + 0.2);
    assert!(rejected(&v).contains("does not map the optical axis to the centre"));
    // A circle larger than where the pair is valid (EgoWholeMocap's misses by 3 px at the
    // corners): the validation finds the radius where it breaks.
    let mut v = egowhole_json();
    v["imageCircleRadius"] = serde_json::json!(840.0);
    assert!(rejected(&v).contains("do not invert each other"));
    // A C2W whose ray angle turns back inside the circle.
    let mut v = egowhole_json();
    v["polynomialC2W"][3] = serde_json::json!(-2e-6);
    let msg = rejected(&v);
    assert!(
        msg.contains("polynomialC2W is not monotonic") || msg.contains("do not invert"),
        "{msg}"
    );
}

#[test]
fn malformed_ocamcalib_text_is_rejected_naming_the_line() {
    let good = std::fs::read_to_string(data("ocamcalib_calib_results_fisheye.txt")).unwrap();
    let path = Path::new("bad.txt");
    let bad_len = good.replace("5 -5.517655e+002", "6 -5.517655e+002");
    let msg = calib::parse_ocam_txt(&bad_len, path)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("bad.txt: line 3 (pol"), "{msg}");
    assert!(
        msg.contains("length 6 does not match the 5 coefficients"),
        "{msg}"
    );
    let bad_num = good.replace("381.777786", "381.7x");
    let msg = calib::parse_ocam_txt(&bad_num, path)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("line 11 (centre (row column)): \"381.7x\" is not a number"),
        "{msg}"
    );
    let truncated: String = good.lines().take(15).map(|l| format!("{l}\n")).collect();
    let msg = calib::parse_ocam_txt(&truncated, path)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("missing line: image size"), "{msg}");
    let extra = format!("{good}\n1 2 3\n");
    assert!(
        calib::parse_ocam_txt(&extra, path)
            .unwrap_err()
            .to_string()
            .contains("unexpected data")
    );
    let centre_outside = good.replace("381.777786 505.480427", "505.480427 1100.0");
    let msg = calib::parse_ocam_txt(&centre_outside, path)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("image centre (1100, 505.480427) is outside the image"),
        "{msg}"
    );
}

#[test]
fn calibration_params_can_be_rebuilt_for_a_cropped_image() {
    // A 1024-wide crop of the 1280-wide frame (128 px off each side) moves cx by -128; the
    // same ray lands 128 px further left.
    let full = Calibration::default_egowholemocap();
    let mut p: CalibrationParams = *full.params();
    p.width = 1024;
    p.centre[0] -= 128.0;
    let crop = Calibration::new(&p).unwrap();
    let x = Vec3::new(0.1, 0.2, 1.0);
    let d = full.project(x).unwrap() - crop.project(x).unwrap();
    assert!((d - Vec2::new(128.0, 0.0)).length() < 1e-3);
}

#[test]
fn a_quadratic_w2c_perturbation_is_caught_at_the_axis() {
    // 1% on W2C's quadratic term moves W2C(-pi/2) by 1.1 px: the axis no longer maps to the
    // centre, and that is the first thing the validation reports.
    let mut v = egowhole_json();
    v["polynomialW2C"][2] = serde_json::json!(-44.714138 * 1.01);
    assert!(matches!(
        parse(&v).unwrap_err().invalid,
        Some(CalibError::AxisNotAtCentre { rho_px }) if (rho_px + 1.0966).abs() < 1e-3
    ));
}

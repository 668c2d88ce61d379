//! `egopose calib check PATH...`: load each calibration file (JSON or OCamCalib `.txt`), print
//! its model summary, the measured round-trip error over the image circle, the field of view and
//! the size of the affine correction; rejected files print the reason and their raw radial
//! round-trip error. Exits with an error when any file is rejected.
use anyhow::{Context, bail};
use egopose::camera::{Calibration, CalibrationParams};
use egopose::device::calib::{self, Format};
use glam::DVec2;
use std::ffi::OsString;
use std::path::PathBuf;

const HELP: &str = "\
usage: egopose calib check PATH...

Loads each calibration (JSON: GlobalEgoMocap/SceneEgo/EgoWholeMocap/EgoRear; .txt: OCamCalib
calib_results) and prints its summary, round-trip error (px) and field of view.
";

/// Entry point of `egopose calib`.
pub fn run(args: Vec<OsString>) -> anyhow::Result<()> {
    use lexopt::prelude::*;
    let mut parser = lexopt::Parser::from_args(args);
    let mut sub: Option<String> = None;
    let mut paths: Vec<PathBuf> = Vec::new();
    while let Some(arg) = parser.next()? {
        match arg {
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Value(v) if sub.is_none() => sub = Some(v.string()?),
            Value(v) => paths.push(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    match sub.as_deref() {
        Some("check") => {}
        Some(other) => bail!("unknown calib subcommand {other:?}\n\n{HELP}"),
        None => bail!("missing subcommand\n\n{HELP}"),
    }
    if paths.is_empty() {
        bail!("no calibration files given\n\n{HELP}");
    }
    let mut rejected = 0;
    for path in &paths {
        println!("{}", path.display());
        match calib::load(path) {
            Ok(f) => report(&f.name, f.format, &f.calibration),
            Err(e) => {
                rejected += 1;
                println!("  REJECTED: {}", e.message);
                if let Ok((_, _, p)) = calib::load_params(path) {
                    let (err, at) = raw_radial_roundtrip(&p);
                    println!(
                        "  raw radial round trip (no validation): max {err:.4} px at radius {at:.1} px"
                    );
                }
            }
        }
    }
    if rejected > 0 {
        bail!("{rejected} of {} calibration files rejected", paths.len());
    }
    Ok(())
}

fn report(name: &str, format: Format, c: &Calibration) {
    let p = c.params();
    println!(
        "  name {name:?}, {format:?}, {}x{} px, centre (u {:.3}, v {:.3}), circle radius {:.1} px",
        p.width, p.height, p.centre[0], p.centre[1], p.image_circle_radius
    );
    println!(
        "  C2W {} coeffs, W2C {} coeffs, affine [c d e] = [{:.6} {:.6} {:.6}], W2C(-pi/2) = {:+.4} px",
        p.c2w.len(),
        p.w2c.len(),
        p.affine[0],
        p.affine[1],
        p.affine[2],
        c.axis_residual_px()
    );
    let (dense, dense_at, affine_px) = dense_check(c);
    let (val, val_at) = c.validated_roundtrip_px();
    println!(
        "  round trip unproject->project over the circle: max {dense:.4} px at radius {dense_at:.1} px \
         (dense 2D, f64); validation (radial): {val:.4} px at {val_at:.1} px"
    );
    println!(
        "  field of view {:.1} deg (max angle from axis {:.1} deg); affine moves pixels by up to {affine_px:.3} px",
        c.field_of_view_deg(),
        c.max_angle_rad().to_degrees()
    );
}

/// Max unproject->project error over a dense polar grid of the image circle, and the largest
/// change the affine makes to a projected pixel (versus ignoring it, as the GlobalEgoMocap code
/// does).
fn dense_check(c: &Calibration) -> (f64, f64, f64) {
    let p = c.params();
    let centre = DVec2::from(p.centre);
    let mut no_affine = *p;
    no_affine.affine = [1.0, 0.0, 0.0];
    let plain = Calibration::new(&no_affine).ok();
    let mut worst = (0.0f64, 0.0f64);
    let mut affine_px = 0.0f64;
    for k in 0..360 {
        let a = (k as f64).to_radians();
        for i in 0..=1000 {
            let r = p.image_circle_radius * i as f64 / 1000.0;
            let px = centre + r * DVec2::new(a.cos(), a.sin());
            let Some(ray) = c.unproject_f64(px) else {
                continue;
            };
            let Some(q) = c.project_f64(ray) else {
                continue;
            };
            let e = (q.pixel - px).length();
            if e > worst.0 {
                worst = (e, r);
            }
            if let Some(q0) = plain.as_ref().and_then(|pc| pc.project_f64(ray)) {
                affine_px = affine_px.max((q0.pixel - q.pixel).length());
            }
        }
    }
    (worst.0, worst.1, affine_px)
}

/// |W2C(angle(C2W(rho))) - rho| on [0, R] straight from the file's polynomials.
fn raw_radial_roundtrip(p: &CalibrationParams) -> (f64, f64) {
    let mut worst = (0.0f64, 0.0f64);
    for i in 0..=4000 {
        let rho = p.image_circle_radius * i as f64 / 4000.0;
        // OCam's angle: atan(z_o / rho) with z_o = C2W(rho) (-pi/2 on the axis).
        let theta = p.c2w.eval(rho).atan2(rho);
        let back = p.w2c.eval(theta);
        let e = (back - rho).abs();
        if e.is_finite() && e > worst.0 {
            worst = (e, rho);
        }
    }
    worst
}

/// Loads a calibration for the other subcommands, with file context.
pub fn load_calibration(path: &std::path::Path) -> anyhow::Result<Calibration> {
    Ok(calib::load(path)
        .with_context(|| "loading calibration".to_string())?
        .calibration)
}

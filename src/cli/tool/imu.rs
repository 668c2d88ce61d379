//! `egopose imu allan`: the Allan deviation of a real or simulated static IMU run beside the
//! simulator's noise model ([`egopose::tools::eval::allan`] does the work and has the doc; this
//! file parses and prints).

use anyhow::{Result, bail};
use egopose::tools::eval::allan::{
    Curve, Segment, broad_segments, estimate, plot, simulated_segment,
};
use egopose::tools::sim::imu::{self, ImuConfig, allan_deviation, allan_factors};
use std::ffi::OsString;
use std::path::PathBuf;

const USAGE: &str = "\
usage: egopose imu allan FILE.mat [--out out/allan.png] [--min-static 10]
       egopose imu allan --simulate SECONDS [--out out/allan_sim.png]

allan   overlapping Allan deviation of the static segments of a BROAD IMU recording
        (imu_gyr rad/s, imu_acc m/s^2, movement mask, sampling_rate), or of a simulated static
        run of the default IMU model (--simulate); prints the white-noise density, the bias
        floor and the random walk per axis beside the simulator's default model (ICM-42688-P),
        and plots the longest segment with the model (--out).
";

/// Entry point of `egopose imu`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let mut it = args.into_iter();
    let sub = it.next().and_then(|s| s.into_string().ok());
    let rest: Vec<OsString> = it.collect();
    match sub.as_deref() {
        Some("allan") => allan(rest),
        Some("--help" | "-h" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown imu command {other:?}\n\n{USAGE}"),
    }
}

fn allan(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut file: Option<PathBuf> = None;
    let mut out: Option<PathBuf> = None;
    let mut min_static_s = 10.0;
    let mut simulate: Option<f64> = None;
    while let Some(arg) = p.next()? {
        match arg {
            Long("out") => out = Some(p.value()?.into()),
            Long("min-static") => min_static_s = p.value()?.parse()?,
            Long("simulate") => simulate = Some(p.value()?.parse()?),
            Long("help") | Short('h') => {
                print!("{USAGE}");
                return Ok(());
            }
            Value(v) if file.is_none() => file = Some(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    let model = ImuConfig::default();
    let segments = match (&file, simulate) {
        (Some(f), None) => broad_segments(f, min_static_s)?,
        (None, Some(s)) => vec![simulated_segment(&model, s)?],
        _ => bail!("give one BROAD .mat file or --simulate SECONDS\n\n{USAGE}"),
    };
    println!(
        "model (simulator default, TDK ICM-42688-P): gyro N {:.3e} rad/s/sqrt(Hz) ({:.2} mdps/sqrt(Hz)), walk {:.1e} rad/s^2/sqrt(Hz); accel N {:.3e} m/s^2/sqrt(Hz) ({:.0} ug/sqrt(Hz)), walk {:.1e} m/s^3/sqrt(Hz)",
        model.gyro.white_density,
        model.gyro.white_density.to_degrees() * 1e3,
        model.gyro.bias_walk_density,
        model.accel.white_density,
        model.accel.white_density / imu::STANDARD_GRAVITY * 1e6,
        model.accel.bias_walk_density
    );
    let mut longest: Option<(&Segment, Vec<Curve>)> = None;
    for seg in &segments {
        let n = seg.gyro[0].len();
        let tau0 = 1.0 / seg.rate_hz;
        let mut factors = allan_factors(n, 10, 9);
        // tau = 1 s exactly, when it fits.
        let m1 = seg.rate_hz.round() as usize;
        if 9 * m1 <= n && !factors.contains(&m1) {
            factors.push(m1);
            factors.sort_unstable();
        }
        println!(
            "\n{}: {n} samples = {:.1} s at {:.3} Hz; longest averaging time {:.2} s (>= 9 clusters)",
            seg.label,
            n as f64 * tau0,
            seg.rate_hz,
            factors.last().copied().unwrap_or(0) as f64 * tau0
        );
        let mut curves = Vec::new();
        for (kind, data, unit, m) in [
            ("gyro ", &seg.gyro, "rad/s", &model.gyro),
            ("accel", &seg.accel, "m/s^2", &model.accel),
        ] {
            for (axis, y) in data.iter().enumerate() {
                let mean = y.iter().sum::<f64>() / y.len() as f64;
                let adev = allan_deviation(y, tau0, &factors);
                let e = estimate(&adev);
                println!(
                    "  {kind} {}: mean {mean:+.4e} {unit}; N {} ({:+.0} % vs model), ADEV(1 s) {}, lowest {} at {:.2} s -> B <= {}, random walk {}",
                    ["x", "y", "z"][axis],
                    sci(e.white),
                    (e.white / m.white_density - 1.0) * 100.0,
                    e.at_1s.map_or("n/a".into(), sci),
                    sci(e.floor),
                    e.floor_tau,
                    sci(e.floor / 0.664),
                    e.walk.map_or("not reached".into(), sci)
                );
                curves.push(adev);
            }
        }
        if longest.as_ref().is_none_or(|(s, _)| s.gyro[0].len() < n) {
            longest = Some((seg, curves));
        }
    }
    if let (Some(path), Some((seg, curves))) = (out, longest) {
        plot(&path, seg.rate_hz, &curves, &model.gyro, &model.accel)?;
        println!(
            "\nwrote {} ({}): log-log, gyro top (1e-7..1e-1 rad/s), accel bottom (1e-6..1e0 m/s^2), tau 1e{}..1e3 s, grid lines at decades, brighter line at tau = 1 s; axes x/y/z red/green/blue, model white",
            path.display(),
            seg.label,
            (1.0 / seg.rate_hz).log10().floor()
        );
    }
    Ok(())
}

fn sci(x: f64) -> String {
    format!("{x:.3e}")
}

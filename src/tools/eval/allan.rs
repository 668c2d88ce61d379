//! Allan deviation (`egopose imu allan`): computes the overlapping Allan deviation of the
//! static segments of a real IMU recording (BROAD MAT files) or of a simulated static run, and
//! compares it with the simulator's default model (ICM-42688-P, see [`crate::tools::sim::imu`]).
//!
//! Static segments of a BROAD file: runs of `movement == 0` of at least `--min-static` seconds,
//! trimmed by 1 s at both ends (the mask is set by hand around the motion; the trim keeps the
//! hand-off out). BROAD trials rest at the start and the end, 25-40 s each.
//!
//! Estimates per axis: the white-noise density `N` as the mean of `sigma(tau) sqrt(tau)` over
//! the averaging times whose local log-log slope is within 0.1 of -1/2 (the -1/2 line read at
//! tau = 1 s), `sigma(1 s)` itself, the bias-instability floor `B = min sigma / 0.664` (IEEE
//! Std 952, flicker floor) and, when the curve turns up (slope > +0.3 at its end), a rate random
//! walk `K = sigma(tau) sqrt(3 / tau)` there.
//!
//! The plot (`--out`, PNG): log-log, two panels (gyro top, accel bottom), decade grid lines;
//! the three axes in red, green and blue, the default model in white; x from the sample period
//! to 1000 s, y over six decades (the decades are printed on stdout).

use crate::tools::matv5::read_mat_file;
use crate::tools::sim::imu::{self, ImuConfig, TriadNoise};
use crate::tools::sim::sensors::stream_rng;
use crate::tools::sim::trajectory::Trajectory;
use crate::tools::viz::{Canvas, Rgb, colour};
use anyhow::{Context, Result, bail};
use std::path::Path;

/// One static stretch: rates per axis, the sample rate and where it lies in the file.
pub struct Segment {
    /// What it is (file and time span).
    pub label: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Angular rate per axis, rad/s.
    pub gyro: [Vec<f64>; 3],
    /// Specific force per axis, m/s^2.
    pub accel: [Vec<f64>; 3],
}

/// An Allan curve: `(tau_s, adev)` pairs.
pub type Curve = Vec<(f64, f64)>;

/// The noise terms read off one Allan curve (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// White-noise density `N` (the -1/2 line at tau = 1 s), unit/sqrt(Hz).
    pub white: f64,
    /// `sigma(1 s)`, when the curve has that averaging time.
    pub at_1s: Option<f64>,
    /// The curve's lowest value.
    pub floor: f64,
    /// Where it is, s.
    pub floor_tau: f64,
    /// Rate random walk `K`, when the curve turns up at its end.
    pub walk: Option<f64>,
}

/// The noise terms read off an Allan curve (see the module doc).
pub fn estimate(adev: &[(f64, f64)]) -> Estimate {
    let slope = |i: usize| {
        let (a, b) = (adev[i.saturating_sub(1)], adev[(i + 1).min(adev.len() - 1)]);
        (b.1.ln() - a.1.ln()) / (b.0.ln() - a.0.ln())
    };
    let white: Vec<f64> = (0..adev.len())
        .filter(|&i| (slope(i) + 0.5).abs() < 0.1)
        .map(|i| adev[i].1 * adev[i].0.sqrt())
        .collect();
    let white = if white.is_empty() {
        adev.first().map_or(f64::NAN, |a| a.1 * a.0.sqrt())
    } else {
        white.iter().sum::<f64>() / white.len() as f64
    };
    let (floor_tau, floor) = adev
        .iter()
        .copied()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((f64::NAN, f64::NAN));
    let at_1s = adev.iter().find(|a| (a.0 - 1.0).abs() < 0.01).map(|a| a.1);
    let last = adev.len().saturating_sub(1);
    let walk =
        (adev.len() > 3 && slope(last) > 0.3).then(|| adev[last].1 * (3.0 / adev[last].0).sqrt());
    Estimate {
        white,
        at_1s,
        floor,
        floor_tau,
        walk,
    }
}

/// The static segments of a BROAD recording.
pub fn broad_segments(path: &Path, min_static_s: f64) -> Result<Vec<Segment>> {
    let mat = read_mat_file(path).with_context(|| format!("reading {}", path.display()))?;
    let name = path.display();
    let get = |v: &str| {
        mat.get(v).with_context(|| {
            format!("{name}: no numeric variable {v:?} (a BROAD file has imu_gyr, imu_acc, movement, sampling_rate)")
        })
    };
    let (gyr, acc, mv, sr) = (
        get("imu_gyr")?,
        get("imu_acc")?,
        get("movement")?,
        get("sampling_rate")?,
    );
    let n = gyr.dims[0];
    if gyr.dims != [n, 3] || acc.dims != [n, 3] {
        bail!(
            "{name}: imu_gyr is {} and imu_acc {}, expected N x 3 both",
            gyr.describe(),
            acc.describe()
        );
    }
    if mv.numel() != n {
        bail!(
            "{name}: movement has {} elements, imu_gyr {n} rows",
            mv.numel()
        );
    }
    let rate = sr.real.first().copied().unwrap_or(f64::NAN);
    if !(rate > 0.0 && rate.is_finite()) {
        bail!("{name}: sampling_rate {rate} is not a positive rate");
    }
    let trim = rate.round() as usize;
    let mut segs = Vec::new();
    let mut k = 0;
    while k < n {
        if mv.real[k] != 0.0 {
            k += 1;
            continue;
        }
        let start = k;
        while k < n && mv.real[k] == 0.0 {
            k += 1;
        }
        let (a, b) = (start + trim, k.saturating_sub(trim));
        if b > a && (b - a) as f64 / rate >= min_static_s {
            let col = |v: &crate::tools::matv5::MatVar, c: usize| -> Result<Vec<f64>> {
                let y: Vec<f64> = (a..b).map(|i| v.real[i + n * c]).collect();
                if let Some(i) = y.iter().position(|x| !x.is_finite()) {
                    bail!("{name}: {} row {} column {c} is not finite", v.name, a + i);
                }
                Ok(y)
            };
            segs.push(Segment {
                label: format!(
                    "{} static {:.1}-{:.1} s",
                    path.file_name().map_or("".into(), |f| f.to_string_lossy()),
                    a as f64 / rate,
                    b as f64 / rate
                ),
                rate_hz: rate,
                gyro: [col(gyr, 0)?, col(gyr, 1)?, col(gyr, 2)?],
                accel: [col(acc, 0)?, col(acc, 1)?, col(acc, 2)?],
            });
        }
    }
    if segs.is_empty() {
        bail!("{name}: no static segment (movement == 0) of at least {min_static_s} s");
    }
    Ok(segs)
}

/// A static run of the default model (camera pitched, so gravity is on all IMU axes).
pub fn simulated_segment(model: &ImuConfig, seconds: f64) -> Result<Segment> {
    if !(1.0..=1e5).contains(&seconds) {
        bail!("--simulate {seconds}: give 1 to 100000 seconds");
    }
    let pose = crate::tools::mocap::rig::RigidPose {
        rotation: glam::DQuat::from_rotation_x(2.0),
        translation: glam::DVec3::ZERO,
    };
    let s = imu::simulate(
        &Trajectory::constant(pose, 0.0, seconds),
        model,
        0,
        stream_rng(0, crate::tools::sim::sensors::STREAM_IMU),
    );
    let axis = |f: &dyn Fn(&crate::hal::ImuSample) -> f32| -> Vec<f64> {
        s.samples.iter().map(|m| f(m) as f64).collect()
    };
    Ok(Segment {
        label: format!("simulated static run, {seconds} s, seed 0"),
        rate_hz: model.rate_hz,
        gyro: [
            axis(&|m| m.gyro_rad_s[0]),
            axis(&|m| m.gyro_rad_s[1]),
            axis(&|m| m.gyro_rad_s[2]),
        ],
        accel: [
            axis(&|m| m.accel_m_s2[0]),
            axis(&|m| m.accel_m_s2[1]),
            axis(&|m| m.accel_m_s2[2]),
        ],
    })
}

/// The log-log plot of the module doc.
pub fn plot(
    path: &Path,
    rate_hz: f64,
    curves: &[Curve],
    gyro: &TriadNoise,
    accel: &TriadNoise,
) -> Result<()> {
    let (w, h) = (900u32, 900u32);
    let mut c = Canvas::new(w, h, [20, 20, 28]);
    let x_lo = (1.0 / rate_hz).log10().floor();
    let x_hi = 3.0;
    let panel_h = h as f32 / 2.0;
    let margin = 40.0f32;
    let colours: [Rgb; 3] = [colour::RED, colour::GREEN, colour::BLUE];
    for (panel, (y_lo, model)) in [(-7.0, gyro), (-6.0, accel)].into_iter().enumerate() {
        let y_hi = y_lo + 6.0;
        let top = panel as f32 * panel_h;
        let to_px = |tau: f64, s: f64| -> [f32; 2] {
            let fx = (tau.log10() - x_lo) / (x_hi - x_lo);
            let fy = (s.log10() - y_lo) / (y_hi - y_lo);
            [
                margin + fx as f32 * (w as f32 - 2.0 * margin),
                top + panel_h - margin - fy as f32 * (panel_h - 2.0 * margin),
            ]
        };
        let grid: Rgb = [70, 70, 80];
        let mut d = x_lo;
        while d <= x_hi + 1e-9 {
            let tau = 10f64.powf(d);
            c.line(
                to_px(tau, 10f64.powf(y_lo)),
                to_px(tau, 10f64.powf(y_hi)),
                1.0,
                grid,
            );
            d += 1.0;
        }
        for e in 0..=6 {
            let s = 10f64.powf(y_lo + e as f64);
            c.line(to_px(10f64.powf(x_lo), s), to_px(1e3, s), 1.0, grid);
        }
        // tau = 1 s, where the -1/2 line gives the density: a brighter line.
        c.line(
            to_px(1.0, 10f64.powf(y_lo)),
            to_px(1.0, 10f64.powf(y_hi)),
            1.0,
            [120, 120, 140],
        );
        let pts: Vec<[f32; 2]> = (0..=200)
            .map(|i| {
                let tau = 10f64.powf(x_lo + (x_hi - x_lo) * i as f64 / 200.0);
                to_px(tau, model.allan_deviation(tau))
            })
            .collect();
        for p in pts.windows(2) {
            c.line(p[0], p[1], 2.0, colour::WHITE);
        }
        for (axis, col) in colours.iter().enumerate() {
            let Some(curve) = curves.get(panel * 3 + axis) else {
                continue;
            };
            let pts: Vec<[f32; 2]> = curve
                .iter()
                .filter(|p| p.1 > 0.0)
                .map(|&(t, s)| to_px(t, s))
                .collect();
            for p in pts.windows(2) {
                c.line(p[0], p[1], 2.0, *col);
            }
        }
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_reads_white_noise_and_walk_off_a_model_curve() {
        let m = TriadNoise {
            white_density: 1e-3,
            bias_walk_density: 1e-5,
            turn_on_sigma: 0.0,
        };
        let curve = |n: usize| -> Curve {
            (0..n)
                .map(|i| {
                    let tau = 10f64.powf(-2.0 + i as f64 / 10.0);
                    (tau, m.allan_deviation(tau))
                })
                .collect()
        };
        // Up to 79 s: still on the way down, no walk to read.
        let e = estimate(&curve(40));
        assert!((e.white / 1e-3 - 1.0).abs() < 0.02, "{}", e.white);
        assert!(e.walk.is_none());
        // Up to 8e6 s: the minimum where N^2 / tau = K^2 tau / 3 (tau = sqrt(3) N / K = 173 s),
        // then the +1/2 slope gives K.
        let long = curve(90);
        let e = estimate(&long);
        assert!((e.floor_tau / 173.2).ln().abs() < 0.15, "{}", e.floor_tau);
        let k = estimate(&long).walk.expect("turned up");
        assert!((k / 1e-5 - 1.0).abs() < 0.05, "{k}");
    }
}

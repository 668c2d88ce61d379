//! `egopose mean3d PATH [--var NAME]`: reads GlobalEgoMocap's `mean3D.mat` (3 x 15 double,
//! millimetres, camera frame) with the MAT v5 reader, prints the 15 joints in metres and the 14
//! bone lengths, and checks them against `skeleton::MEAN3D_CAM` and
//! `skeleton::MEAN3D_BONE_LENGTHS`. Fails (non-zero exit) when a value differs by more than
//! 1e-6 m. The file is an unlicensed academic release: use it from `../shared`, never commit it.

use std::ffi::OsString;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use egopose::skeleton::{BONES, MEAN3D_BONE_LENGTHS, MEAN3D_CAM, NAMES, NUM_JOINTS};
use egopose::tools::matv5::read_mat_file;

const HELP: &str = "\
usage: egopose mean3d PATH/mean3D.mat [--var NAME]

Prints the mean pose of the file (metres) and its bone lengths, and checks them against the
skeleton constants (tolerance 1e-6 m). --var picks the variable (default mean3D).
";

/// Largest difference to the constants that passes, metres.
const TOLERANCE_M: f64 = 1e-6;

/// Runs `egopose mean3d`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut parser = lexopt::Parser::from_args(args);
    let mut path: Option<PathBuf> = None;
    let mut var = String::from("mean3D");
    while let Some(arg) = parser.next()? {
        match arg {
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Long("var") => var = parser.value()?.string()?,
            Value(v) if path.is_none() => path = Some(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    let Some(path) = path else {
        bail!("expected the path of mean3D.mat\n\n{HELP}");
    };
    let file = read_mat_file(&path)?;
    let names: Vec<String> = file
        .variables
        .iter()
        .map(|v| format!("{} ({})", v.name, v.describe()))
        .chain(
            file.skipped
                .iter()
                .map(|s| format!("{} ({}, skipped)", s.name, s.class)),
        )
        .collect();
    println!("{}: {}", path.display(), file.header_text);
    println!("variables: {}", names.join(", "));
    let m = file
        .get(&var)
        .with_context(|| format!("{}: no numeric variable '{var}'", path.display()))?;
    if m.dims != [3, NUM_JOINTS] || m.imag.is_some() {
        bail!(
            "{}: '{var}' is {}, expected 3x{NUM_JOINTS} real",
            path.display(),
            m.describe()
        );
    }
    // Column j holds joint j in millimetres.
    let joints: Vec<[f64; 3]> = (0..NUM_JOINTS)
        .map(|j| core::array::from_fn(|a| m.get2(a, j).expect("dims checked") / 1000.0))
        .collect();
    let mut max_joint = 0.0f64;
    println!("joint         x (m)       y (m)       z (m)     |diff| to MEAN3D_CAM");
    for (j, p) in joints.iter().enumerate() {
        let d = (0..3)
            .map(|a| (p[a] - MEAN3D_CAM[j][a] as f64).abs())
            .fold(0.0, f64::max);
        max_joint = max_joint.max(d);
        println!(
            "{:<11} {:>11.6} {:>11.6} {:>11.6}   {d:.2e}",
            NAMES[j], p[0], p[1], p[2]
        );
    }
    let mut max_bone = 0.0f64;
    println!("bone                        length (m)  |diff| to MEAN3D_BONE_LENGTHS");
    for (b, &(pa, ch)) in BONES.iter().enumerate() {
        let l = (0..3)
            .map(|a| (joints[ch][a] - joints[pa][a]).powi(2))
            .sum::<f64>()
            .sqrt();
        let d = (l - MEAN3D_BONE_LENGTHS[b] as f64).abs();
        max_bone = max_bone.max(d);
        println!(
            "{:<27} {l:>10.6}  {d:.2e}",
            format!("{} -> {}", NAMES[pa], NAMES[ch])
        );
    }
    println!(
        "max |diff|: joints {max_joint:.3e} m, bones {max_bone:.3e} m (tolerance {TOLERANCE_M:e} m)"
    );
    if max_joint > TOLERANCE_M || max_bone > TOLERANCE_M {
        bail!("{} does not match the skeleton constants", path.display());
    }
    println!("OK: the file matches skeleton::MEAN3D_CAM and MEAN3D_BONE_LENGTHS");
    Ok(())
}

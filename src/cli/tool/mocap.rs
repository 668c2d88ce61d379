//! `egopose mocap`: import real motion capture (BVH, DeepMimic) to the pose CSV and a camera
//! trajectory, and fit the head-to-camera offset.

use anyhow::{Context, Result, bail};
use egopose::skeleton::{Joint, MEAN3D_CAM, NUM_JOINTS};
use egopose::tools::mocap::head_camera::{fit_head_camera, mean_pose_in_head};
use egopose::tools::mocap::{Clip, ImportOptions, import_path, rig};
use glam::DVec3;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

const USAGE: &str = "\
usage: egopose mocap import CLIP... [--fps 25] [--source-fps N] [--units-m U] [--keep-tpose]
                            [--out out/x.csv]
       egopose mocap fit-camera CLIP [--from S] [--to S] [--fps 25] [--source-fps N]

import      reads BVH (.bvh) or DeepMimic JSON clips, maps them to the 15 Mo2Cap2 joints,
            resamples to --fps, puts them in the z-up world (metres, floor at z = 0) and prints
            a summary per clip. With one CLIP and --out X.csv it writes X.csv (pose CSV: world
            joints), X.cam.csv (the same columns, joints in the camera frame) and X.tum
            (camera trajectory, TUM: t x y z qx qy qz qw, seconds).
fit-camera  fits T_head_cam on the frames between --from and --to seconds (default: the
            whole clip) so that their mean pose seen by the camera matches mean3D; prints the
            constant and the residuals.
";

/// Entry point of `egopose mocap`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let mut it = args.into_iter();
    let sub = it.next().and_then(|s| s.into_string().ok());
    let rest: Vec<OsString> = it.collect();
    match sub.as_deref() {
        Some("import") => import(rest),
        Some("fit-camera") => fit_camera(rest),
        Some("--help" | "-h" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown mocap command {other:?}\n\n{USAGE}"),
    }
}

struct Common {
    clips: Vec<PathBuf>,
    opts: ImportOptions,
    out: Option<PathBuf>,
    from_s: f64,
    to_s: f64,
}

fn parse(args: Vec<OsString>) -> Result<Common> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut c = Common {
        clips: vec![],
        opts: ImportOptions::default(),
        out: None,
        from_s: 0.0,
        to_s: f64::INFINITY,
    };
    while let Some(arg) = p.next()? {
        match arg {
            Long("fps") => c.opts.fps = p.value()?.parse()?,
            Long("source-fps") => c.opts.source_fps = Some(p.value()?.parse()?),
            Long("units-m") => c.opts.units_m = Some(p.value()?.parse()?),
            Long("keep-tpose") => c.opts.drop_tpose = false,
            Long("out") => c.out = Some(p.value()?.into()),
            Long("from") => c.from_s = p.value()?.parse()?,
            Long("to") => c.to_s = p.value()?.parse()?,
            Long("help") | Short('h') => {
                print!("{USAGE}");
                std::process::exit(0);
            }
            Value(v) => c.clips.push(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    if c.clips.is_empty() {
        bail!("no CLIP given\n\n{USAGE}");
    }
    if c.opts.fps.is_nan() || c.opts.fps <= 0.0 {
        bail!("--fps must be positive");
    }
    Ok(c)
}

fn import(args: Vec<OsString>) -> Result<()> {
    let c = parse(args)?;
    if c.out.is_some() && c.clips.len() != 1 {
        bail!("--out needs exactly one CLIP");
    }
    let mut failed = 0;
    for path in &c.clips {
        match import_path(path, &c.opts) {
            Ok(clip) => {
                println!("{}", summary(&clip));
                if let Some(out) = &c.out {
                    write_outputs(&clip, out)?;
                }
            }
            Err(e) => {
                failed += 1;
                println!("FAIL {e}");
            }
        }
    }
    if failed > 0 {
        bail!("{failed} of {} clip(s) failed", c.clips.len());
    }
    Ok(())
}

fn summary(clip: &Clip) -> String {
    let neck_above_shoulders = median(clip.frames.iter().map(|f| {
        let j = &f.joints_world;
        j[Joint::Neck as usize][2] as f64
            - 0.5 * (j[Joint::RShoulder as usize][2] + j[Joint::LShoulder as usize][2]) as f64
    }));
    let width = |a: Joint, b: Joint| {
        median(clip.frames.iter().map(|f| {
            let j = &f.joints_world;
            DVec3::from_array(j[a as usize].map(f64::from))
                .distance(DVec3::from_array(j[b as usize].map(f64::from)))
        }))
    };
    let cam = mean_pose_in_head(clip, 0..clip.frames.len())
        .map(|h| h.map(|p| clip.t_head_cam.inverse().apply(p)));
    let cam_y = |j: Joint| cam.map_or(f64::NAN, |c| c[j as usize].y);
    let mpjpe_mean3d = cam.map_or(f64::NAN, |c| {
        c.iter()
            .zip(MEAN3D_CAM)
            .map(|(a, b)| a.distance(DVec3::from_array(b.map(f64::from))))
            .sum::<f64>()
            / NUM_JOINTS as f64
            * 1e3
    });
    format!(
        "{}: rig {:?}, frames in {} ({:.2} fps{}) out {} ({:.0} fps, {:.2} s), units {} m, \
         floor offset {:+.3} m, head pivot height {:.3} m (p90 {:.3} m), neck height {:.3} m (neck {:+.3} m \
         above shoulders, neck-shoulder {:.3} m, shoulders {:.3} m, hips {:.3} m apart), camera height {:.3} m (head R0 from the {}); mean pose in camera: neck y {:.3} \
         m, toes y {:.3}/{:.3} m, {:.0} mm from mean3D",
        clip.name,
        clip.rig,
        clip.source_frames,
        clip.source_fps,
        if clip.dropped_tpose {
            ", T-pose dropped"
        } else {
            ""
        },
        clip.frames.len(),
        clip.fps,
        clip.frames.last().map_or(0.0, |f| f.t_s),
        clip.units_m,
        clip.floor_offset_m,
        clip.median_head_height_m(),
        clip.standing_head_height_m(),
        clip.median_neck_height_m(),
        neck_above_shoulders,
        0.5 * (width(Joint::Neck, Joint::RShoulder) + width(Joint::Neck, Joint::LShoulder)),
        width(Joint::RShoulder, Joint::LShoulder),
        width(Joint::RHip, Joint::LHip),
        clip.median_camera_height_m(),
        if clip.head_r0_from_rest {
            "rest pose"
        } else {
            "clip"
        },
        cam_y(Joint::Neck),
        cam_y(Joint::RToe),
        cam_y(Joint::LToe),
        mpjpe_mean3d,
    )
}

fn median(it: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = it.collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn with_suffix(out: &Path, suffix: &str) -> PathBuf {
    let stem = out.with_extension("");
    PathBuf::from(format!("{}{suffix}", stem.display()))
}

fn write_outputs(clip: &Clip, out: &Path) -> Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let create = |path: &Path| -> Result<std::io::BufWriter<std::fs::File>> {
        let f =
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(std::io::BufWriter::new(f))
    };
    egopose::device::csv::write_pose_csv(create(out)?, &clip.world_rows())
        .with_context(|| format!("writing {}", out.display()))?;
    let cam_path = with_suffix(out, ".cam.csv");
    egopose::device::csv::write_pose_csv(create(&cam_path)?, &clip.camera_rows())
        .with_context(|| format!("writing {}", cam_path.display()))?;
    let tum_path = with_suffix(out, ".tum");
    clip.write_tum(create(&tum_path)?)
        .with_context(|| format!("writing {}", tum_path.display()))?;
    println!(
        "wrote {}, {}, {}",
        out.display(),
        cam_path.display(),
        tum_path.display()
    );
    Ok(())
}

fn fit_camera(args: Vec<OsString>) -> Result<()> {
    let c = parse(args)?;
    if c.clips.len() != 1 {
        bail!("fit-camera takes one CLIP");
    }
    let clip = import_path(&c.clips[0], &c.opts)?;
    let k0 = (c.from_s * clip.fps).round().max(0.0) as usize;
    let k1 = if c.to_s.is_finite() {
        ((c.to_s * clip.fps).round() as usize + 1).min(clip.frames.len())
    } else {
        clip.frames.len()
    };
    let fit = fit_head_camera(&clip, k0..k1).map_err(|e| anyhow::anyhow!("{}: {e}", clip.name))?;
    let q = fit.t_head_cam.rotation;
    let t = fit.t_head_cam.translation;
    println!("{}", summary(&clip));
    println!(
        "fit on frames {k0}..{k1} ({} frames): MPJPE to mean3D {:.1} mm (rigid Umeyama over all \
         15 joints: {:.1} mm), similarity scale {:.3}",
        fit.frames, fit.mpjpe_mm, fit.rigid_mpjpe_mm, fit.scale
    );
    let spec = rig::spec(clip.rig);
    println!("t_head_cam for {:?} ({}):", clip.rig, spec.name);
    println!(
        "    t_head_cam: pose([{:.6}, {:.6}, {:.6}, {:.6}], [{:.4}, {:.4}, {:.4}]),",
        q.x, q.y, q.z, q.w, t.x, t.y, t.z
    );
    let (axis, angle) =
        (fit.t_head_cam.rotation * rig::t_head_cam_initial().rotation.inverse()).to_axis_angle();
    println!(
        "rotation differs from the starting value by {:.1} deg about ({:.2}, {:.2}, {:.2})",
        angle.to_degrees(),
        axis.x,
        axis.y,
        axis.z
    );
    for j in Joint::ALL {
        let p = fit.mean_cam[j as usize];
        let m = MEAN3D_CAM[j as usize];
        println!(
            "  {:<11} cam ({:+.3}, {:+.3}, {:+.3})  mean3D ({:+.3}, {:+.3}, {:+.3})  {:.0} mm",
            j.name(),
            p.x,
            p.y,
            p.z,
            m[0],
            m[1],
            m[2],
            p.distance(DVec3::from_array(m.map(f64::from))) * 1e3
        );
    }
    Ok(())
}

//! `egopose demo`: the README's main job, on the data built into the repository.
//!
//! What the firmware can do end to end today (the foundation: camera model, skeleton, real
//! mocap import, metrics, recordings), shown on one bundled CMU take (01_01, first 10 s) that
//! exists in two independent retargets (cgspeed BVH and the CC3 rig):
//! 1. the shipped calibration is loaded and validated (round trip over the image circle);
//! 2. both files are imported to 15-joint world trajectories at 25 fps with the head-mounted
//!    camera's pose, and the body is projected through the fisheye (how much of it the camera
//!    sees, where the feet land);
//! 3. the ground truth is written to an MCAP session recording, read back and compared bit for
//!    bit;
//! 4. the CC3 retarget is scored against the cgspeed one with the paper's metrics (after one
//!    rigid alignment of the whole trajectory, since the two rigs use different world origins):
//!    the size of the cross-rig disagreement every later accuracy claim sits on top of;
//! 5. PNGs: the projected skeletons on the fisheye image circle, and the trajectories from above;
//! 6. a simulated session of the bundled CMU 131_01 walk (rendered fisheye frames, 400 Hz IMU,
//!    monocular VO, ground truth) is written twice from one seed and compared byte for byte,
//!    with a contact sheet of its frames;
//! 7. that session replayed through the firmware's pipeline once per row of the paper's table
//!    (raw, smooth, no-local, no-global, full; the noisy detector, mode b, and the camera the
//!    replay provides), written as a run directory (`table/`, docs/eval.md), scored with the
//!    table of `egopose eval --dir` and drawn (`table/eval.png`).
//!
//! Later stages (simulated frames, local model, priors, fusion) extend this job as they land.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use egopose::camera::Calibration;
use egopose::device::csv::PoseRow;
use egopose::geometry::{Align, umeyama};
use egopose::hal::recording::GroundTruth;
use egopose::hal::recording::{Recording, RecordingWriter, SessionInfo};
use egopose::skeleton::{BONES, FEET, Joint};
use egopose::tools::eval::figure::write_run_png;
use egopose::tools::eval::report::{EvalOptions, evaluate};
use egopose::tools::eval::table::{self, RunData, RunFiles, TableOptions};
use egopose::tools::mocap::{Clip, ImportOptions, import_path};
use egopose::tools::viz::{Canvas, Rgb};
use glam::{DVec3, Vec3};

const USAGE: &str = "usage: egopose demo [--out DIR]   (default out/demo)";

/// The bundled clips (see tests/data/ATTRIBUTION.md).
fn bundled(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mocap")
        .join(name)
}

/// Runs the demo.
pub fn run(args: Vec<OsString>) -> Result<()> {
    use lexopt::prelude::*;
    let mut out = PathBuf::from("out/demo");
    let mut p = lexopt::Parser::from_args(args);
    while let Some(arg) = p.next()? {
        match arg {
            Long("out") => out = p.value()?.into(),
            Long("help") | Short('h') => {
                println!("{USAGE}");
                return Ok(());
            }
            _ => bail!("{}\n{USAGE}", arg.unexpected()),
        }
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;

    // 1. Calibration.
    let calib = Calibration::default_egowholemocap();
    let (rt_px, rt_radius) = calib.validated_roundtrip_px();
    println!(
        "[1/7] calibration: EgoWholeMocap 01_12 (shipped, models/calib/), {}x{}, centre ({:.1}, \
         {:.1}), image circle {:.0} px, field of view {:.1} deg; worst project/unproject round \
         trip {rt_px:.4} px (at radius {rt_radius:.0} px)",
        calib.width(),
        calib.height(),
        calib.centre().x,
        calib.centre().y,
        calib.radius(),
        calib.field_of_view_deg()
    );

    // 2. Mocap import and the camera's view.
    let opts = ImportOptions::default();
    let gt = import_path(&bundled("cmu_01_01_cgspeed_10s.bvh"), &opts)?;
    let cc3 = import_path(&bundled("cmu_001_01_cc3_10s.bvh"), &opts)?;
    println!("[2/7] imported CMU 01_01 twice at {} fps:", opts.fps);
    for clip in [&gt, &cc3] {
        let view = CameraView::of(clip, &calib);
        println!(
            "      {:<28} {:>4} frames, camera {:.2} m above the floor (median); {:.1} % of \
             joints inside the image circle, feet at {:.2} R from the centre, neck at {:.2} R",
            format!(
                "{} ({:?})",
                Path::new(&clip.name)
                    .file_name()
                    .map_or(clip.name.as_str().into(), |n| n.to_string_lossy()),
                clip.rig
            ),
            clip.frames.len(),
            clip.median_camera_height_m(),
            100.0 * view.inside_fraction,
            view.feet_radius,
            view.neck_radius
        );
    }

    // 3. Recording round trip.
    let rec_path = out.join("ground_truth.mcap");
    let truth = ground_truth(&gt);
    let mut info = SessionInfo {
        calibration: "egowholemocap_01_12".into(),
        ..SessionInfo::default()
    };
    info.extra.insert("clip".into(), gt.name.clone());
    let mut w = RecordingWriter::create(&rec_path, &info)?;
    for g in &truth {
        w.write_ground_truth(g)?;
    }
    w.finish()?;
    let rec = Recording::open(&rec_path)?;
    rec.check()?;
    ensure!(
        rec.ground_truth().len() == truth.len(),
        "recording holds {} ground-truth records, wrote {}",
        rec.ground_truth().len(),
        truth.len()
    );
    let identical = rec
        .ground_truth()
        .iter()
        .zip(&truth)
        .all(|(a, b)| bits_equal(a, b));
    ensure!(
        identical,
        "recording read back differs from what was written"
    );
    println!(
        "[3/7] wrote {} ({} ground-truth records, {} bytes) and read it back: bit-identical",
        rec_path.display(),
        truth.len(),
        std::fs::metadata(&rec_path)?.len()
    );

    // 4. Cross-rig agreement with the paper's metrics.
    let n = gt.frames.len().min(cc3.frames.len());
    let gt_rows = &gt.world_rows()[..n];
    let pred_rows = align_rigid(&cc3.world_rows()[..n], gt_rows)?;
    let write = |name: &str, rows: &[PoseRow]| -> Result<PathBuf> {
        let path = out.join(name);
        let f =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        egopose::device::csv::write_pose_csv(std::io::BufWriter::new(f), rows)?;
        Ok(path)
    };
    let gt_csv = write("cgspeed_01_01.csv", gt_rows)?;
    let pred_csv = write("cc3_01_01_aligned.csv", &pred_rows)?;
    let report = evaluate(&pred_rows, gt_rows, &EvalOptions::default())?;
    println!(
        "[4/7] CC3 retarget scored against cgspeed (same take, one rigid alignment; `egopose eval \
         {} {}` gives the same):",
        pred_csv.display(),
        gt_csv.display()
    );
    super::eval::print_table(&report);

    // 5. Pictures.
    let sheet = out.join("camera_view.png");
    contact_sheet(&calib, &gt, &cc3, &sheet)?;
    let top = out.join("trajectory_top.png");
    top_view(&gt, &pred_rows, &top)?;
    println!(
        "[5/7] wrote {} (skeletons through the fisheye: cgspeed red/blue, CC3 grey) and {} \
         (camera and neck paths from above)",
        sheet.display(),
        top.display()
    );

    // 6. A simulated session, twice from one seed.
    let walk = bundled("cmu_131_01_bvh11.bvh");
    let first = egopose::tools::session::SimOptions::new(walk.clone(), out.join("session.mcap"));
    let again = egopose::tools::session::SimOptions::new(walk, out.join("session_again.mcap"));
    let summary = egopose::tools::session::write_session(&first)?;
    egopose::tools::session::write_session(&again)?;
    let same = std::fs::read(&first.out)? == std::fs::read(&again.out)?;
    ensure!(same, "two simulations from seed {} differ", first.seed);
    std::fs::remove_file(&again.out).ok();
    let frames_png = out.join("session_frames.png");
    session_sheet(&Recording::open(&first.out)?, &frames_png)?;
    println!(
        "[6/7] simulated session (seed {}; a second run from the same seed is byte-identical), \
         frames in {}:\n{summary}",
        first.seed,
        frames_png.display()
    );

    // 7. The paper's table on the simulated walk, once per detector: (b) the noisy detector
    //    synthesised from the truth, (a) the shipped local CNN on the rendered frames.
    for (detector, dir, what) in [
        ("noisy", "table", "noisy detector (mode b)"),
        (
            "model",
            "table_model",
            "the shipped local CNN in tract, f32 (mode a)",
        ),
    ] {
        paper_table(&first.out, &out.join(dir), detector, what)?;
    }
    println!(
        "note: CMU 131_01 is a training clip (the motion priors and the CNN trained on it; the \
         fusion and the global solve's weights were tuned on it), so these tables show that the \
         pipeline works, not how well: the numbers on held-out report clips, over 3 seeds, are \
         in the README (Report clips; python3 scripts/report_table.py)"
    );
    Ok(())
}

/// Replays `rec` once per row of the paper's table with `detector` into `run_dir`, prints the
/// table and writes its PNG.
fn paper_table(rec: &Path, run_dir: &Path, detector: &str, what: &str) -> Result<()> {
    std::fs::create_dir_all(run_dir)?;
    let variants = ["raw", "smooth", "no-local", "no-global", "full"];
    println!(
        "[7/7] replaying {} once per row ({}), {what}:",
        rec.display(),
        variants.join(", ")
    );
    for v in variants {
        let mut args: Vec<OsString> = vec![
            rec.into(),
            "--out".into(),
            run_dir.join(format!("{v}.csv")).into(),
            "--variant".into(),
            v.into(),
            "--detector".into(),
            detector.into(),
            "--no-progress".into(),
        ];
        if v == "raw" {
            for (flag, file) in [
                ("--gt", "gt.csv"),
                ("--traj", "cam.txt"),
                ("--gt-traj", "gt_cam.txt"),
            ] {
                args.push(flag.into());
                args.push(run_dir.join(file).into());
            }
        }
        crate::cli::replay::run(args).with_context(|| format!("replaying variant {v}"))?;
    }
    let topt = TableOptions::default();
    let runs = [RunData::read(RunFiles::from_dir(run_dir)?)?];
    let t = table::build(&runs, &topt)?;
    print!("{}", table::text(&t));
    let png = run_dir.join("eval.png");
    write_run_png(&runs[0], &t.runs[0], &topt, &png)?;
    println!(
        "wrote {} (the same table: `egopose eval --dir {}`)",
        png.display(),
        run_dir.display()
    );
    Ok(())
}

/// Eight frames of a recording side by side.
fn session_sheet(rec: &Recording, path: &Path) -> Result<()> {
    let n = rec.frame_count();
    ensure!(n > 0, "the session has no frames");
    let first = rec.frame(0).expect("frame 0");
    let (w, h) = (first.width(), first.height());
    let (cols, rows) = (4u32, 2u32);
    let mut c = Canvas::new(w * cols, h * rows, [0, 0, 0]);
    for k in 0..(cols * rows) {
        let f = rec
            .frame((k as usize * (n - 1)) / (cols * rows - 1) as usize)
            .expect("index below the count");
        for y in 0..f.height().min(h) {
            for (x, &g) in f.row(y).iter().enumerate().take(w as usize) {
                c.put(
                    i64::from(k % cols * w) + x as i64,
                    i64::from(k / cols * h + y),
                    [g, g, g],
                );
            }
        }
    }
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}

/// How the head-mounted camera sees a clip.
struct CameraView {
    inside_fraction: f64,
    feet_radius: f64,
    neck_radius: f64,
}

impl CameraView {
    fn of(clip: &Clip, calib: &Calibration) -> CameraView {
        let (mut inside, mut total) = (0usize, 0usize);
        let (mut feet, mut nfeet, mut neck, mut nneck) = (0.0, 0usize, 0.0, 0usize);
        let r = f64::from(calib.radius());
        for f in &clip.frames {
            for (j, p) in f.joints_cam.iter().enumerate() {
                total += 1;
                let Some(px) = calib.project(Vec3::from_array(*p)) else {
                    continue;
                };
                if !calib.is_inside_image_circle(px) {
                    continue;
                }
                inside += 1;
                let rho = f64::from((px - calib.centre()).length()) / r;
                if FEET.contains(&j) {
                    feet += rho;
                    nfeet += 1;
                } else if j == Joint::Neck as usize {
                    neck += rho;
                    nneck += 1;
                }
            }
        }
        CameraView {
            inside_fraction: inside as f64 / total.max(1) as f64,
            feet_radius: feet / nfeet.max(1) as f64,
            neck_radius: neck / nneck.max(1) as f64,
        }
    }
}

fn ground_truth(clip: &Clip) -> Vec<GroundTruth> {
    clip.frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let (p, q) = (f.t_world_cam.translation, f.t_world_cam.rotation);
            GroundTruth {
                seq: k as u64,
                t_ns: (f.t_s * 1e9).round() as i64,
                joints_world: f.joints_world,
                p_world_cam: [p.x as f32, p.y as f32, p.z as f32],
                q_world_cam: [q.x as f32, q.y as f32, q.z as f32, q.w as f32],
            }
        })
        .collect()
}

fn bits_equal(a: &GroundTruth, b: &GroundTruth) -> bool {
    let bits = |g: &GroundTruth| -> Vec<u32> {
        let mut v: Vec<u32> = g
            .joints_world
            .iter()
            .flatten()
            .map(|x| x.to_bits())
            .collect();
        v.extend(
            g.p_world_cam
                .iter()
                .chain(&g.q_world_cam)
                .map(|x| x.to_bits()),
        );
        v
    };
    a.seq == b.seq && a.t_ns == b.t_ns && bits(a) == bits(b)
}

/// `pred` moved by the one rigid transform that best fits all its joints onto `gt`.
fn align_rigid(pred: &[PoseRow], gt: &[PoseRow]) -> Result<Vec<PoseRow>> {
    let pts = |rows: &[PoseRow]| -> Vec<DVec3> {
        rows.iter()
            .flat_map(|r| {
                r.joints_world
                    .iter()
                    .map(|p| DVec3::from_array(p.map(f64::from)))
            })
            .collect()
    };
    let t = umeyama(&pts(pred), &pts(gt), Align::Rigid)
        .map_err(|e| anyhow::anyhow!("aligning the two retargets: {e:?}"))?;
    Ok(pred
        .iter()
        .map(|r| {
            let mut out = *r;
            for p in &mut out.joints_world {
                let q = t.apply(DVec3::from_array(p.map(f64::from)));
                *p = [q.x as f32, q.y as f32, q.z as f32];
            }
            out
        })
        .collect())
}

const RIGHT: Rgb = [230, 60, 50];
const LEFT: Rgb = [60, 120, 240];
const OTHER: Rgb = [150, 150, 150];

fn bone_colour(child: usize) -> Rgb {
    let name = Joint::ALL[child].name();
    if name.starts_with("r_") { RIGHT } else { LEFT }
}

/// Eight frames through the fisheye, each a quarter-size image with its image circle.
fn contact_sheet(calib: &Calibration, a: &Clip, b: &Clip, path: &Path) -> Result<()> {
    const S: f32 = 0.25;
    let (tw, th) = (
        (calib.width() as f32 * S) as u32,
        (calib.height() as f32 * S) as u32,
    );
    let (cols, rows) = (4u32, 2u32);
    let mut c = Canvas::new(tw * cols, th * rows, [0, 0, 0]);
    let n = a.frames.len().min(b.frames.len());
    for k in 0..(cols * rows) {
        let idx = (k as usize * (n - 1)) / (cols * rows - 1) as usize;
        let (ox, oy) = ((k % cols * tw) as f32, (k / cols * th) as f32);
        let centre = calib.centre() * S;
        c.circle(
            ox + centre.x,
            oy + centre.y,
            calib.radius() * S,
            1.0,
            [200, 180, 40],
        );
        for (clip, colour) in [(b, Some(OTHER)), (a, None)] {
            let f = &clip.frames[idx];
            let px: Vec<Option<[f32; 2]>> = f
                .joints_cam
                .iter()
                .map(|p| {
                    calib
                        .project(Vec3::from_array(*p))
                        .filter(|q| calib.is_inside_image_circle(*q))
                        .map(|q| [ox + q.x * S, oy + q.y * S])
                })
                .collect();
            for &(p, ch) in &BONES {
                if let (Some(u), Some(v)) = (px[p], px[ch]) {
                    c.line(u, v, 1.5, colour.unwrap_or_else(|| bone_colour(ch)));
                }
            }
            for q in px.iter().flatten() {
                c.disc(q[0], q[1], 2.0, colour.unwrap_or([255, 255, 255]));
            }
        }
    }
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}

/// Camera and neck paths from above (x right, y up in the picture), both retargets.
fn top_view(gt: &Clip, pred: &[PoseRow], path: &Path) -> Result<()> {
    let cam: Vec<[f64; 2]> = gt
        .frames
        .iter()
        .map(|f| [f.t_world_cam.translation.x, f.t_world_cam.translation.y])
        .collect();
    let neck = |rows: &[PoseRow]| -> Vec<[f64; 2]> {
        rows.iter()
            .map(|r| {
                let p = r.joints_world[Joint::Neck as usize];
                [f64::from(p[0]), f64::from(p[1])]
            })
            .collect()
    };
    let gt_neck = neck(&gt.world_rows());
    let pred_neck = neck(pred);
    let all: Vec<&[f64; 2]> = cam.iter().chain(&gt_neck).chain(&pred_neck).collect();
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for p in &all {
        for i in 0..2 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(0.5) * 1.1;
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    const W: u32 = 640;
    let mut c = Canvas::new(W, W, [255, 255, 255]);
    let map = |p: &[f64; 2]| -> [f32; 2] {
        [
            ((p[0] - mid[0]) / span * f64::from(W) + f64::from(W) / 2.0) as f32,
            (f64::from(W) / 2.0 - (p[1] - mid[1]) / span * f64::from(W)) as f32,
        ]
    };
    // A 1 m scale bar.
    let bar = (f64::from(W) / span) as f32;
    c.line(
        [20.0, W as f32 - 20.0],
        [20.0 + bar, W as f32 - 20.0],
        2.0,
        [0, 0, 0],
    );
    for (pts, colour) in [
        (&pred_neck, OTHER),
        (&gt_neck, [40, 160, 60]),
        (&cam, [230, 60, 50]),
    ] {
        for w in pts.windows(2) {
            c.line(map(&w[0]), map(&w[1]), 2.0, colour);
        }
    }
    if let Some(p) = cam.first() {
        let q = map(p);
        c.disc(q[0], q[1], 5.0, [0, 0, 0]);
    }
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}

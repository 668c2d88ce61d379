//! `egopose render`: the renderer's visual checks and the training-set writer.
//!
//! - `render sheet CLIP --out PNG`: a contact sheet (4 x 4 by default) of frames rendered from a
//!   mocap clip, each with its ground-truth joints drawn on it, coloured by visibility (green
//!   visible, yellow occluded by the body, magenta occluded by a room object, red outside the
//!   image circle, drawn where it falls on the canvas), with the bones in thin cyan.
//! - `render compare --real JPG --calib FILE --out PNG`: the real frame's image-circle crop
//!   resized to S x S (grey, bilinear, with the same [`CropMap`] the model's preprocessing uses)
//!   beside a render of the standing mean pose (`MEAN3D_CAM`) through the same calibration, and
//!   the render's part ids in false colour (room grey).
//! - `render bench CLIP`: renderer throughput in frames per second of wall time and per CPU
//!   second (a shared machine's other jobs slow the wall clock, not the CPU time).
//! - `render dataset CLIP... --out DIR`: the training set of [`egopose::tools::sim::dataset`]
//!   (documented in `docs/dataset.md`), with a progress bar; resumable.
use anyhow::{Context, bail};
use egopose::camera::{Calibration, CropMap};
use egopose::skeleton::{BONES, MEAN3D_CAM};
use egopose::tools::mocap::{ImportOptions, import_path};
use egopose::tools::sim::dataset::{self, DatasetConfig};
use egopose::tools::sim::mesh::BodyMesh;
use egopose::tools::sim::module::{Exposure, Module, clip_pose_at};
use egopose::tools::sim::render::{
    Aux, FrameLabels, ID_OUTSIDE, ID_ROOM, Renderer, SIDE, Visibility, standing_pose_from_cam,
};
use egopose::tools::sim::scene::Scene;
use egopose::tools::viz::{Canvas, Rgb, colour};
use glam::Vec2;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

const HELP: &str = "\
usage: egopose render <sheet|compare|dataset> [options]

  render sheet CLIP --out PNG [--seed N] [--grid G] [--side S] [--calib FILE] [--scale K]
      G x G frames (default 4) evenly spread over CLIP (BVH or DeepMimic JSON), rendered with
      the scene of (seed, clip), joints drawn by visibility: green visible, yellow occluded by
      the body, magenta occluded by an object, red outside the image circle.
  render compare --real JPG --calib FILE --out PNG [--seed N] [--side S] [--scale K]
      the real frame's circle crop (grey, S x S) beside a render of the standing mean pose
      through the same calibration (nominal subject, clean sensor; --sensor module: through
      a sampled camera module instead).
  render dataset CLIP... --out DIR [--seed N] [--frames-per-clip K] [--variants V]
                 [--side S] [--calib FILE] [--threads T] [--val F] [--test F]
                 [--mix-limbs F [--held-out SPLIT]] [--desks F] [--body B] [--upright-past DEG]
                 [--sensor S]
      the local model's training set (docs/dataset.md): one shard per clip and variant;
      shards already complete are kept, so an interrupted run resumes. --mix-limbs F takes
      limbs from other training clips' frames in a share F of the training frames (new
      bodies from the same motion); donors never come from the val or test split nor from
      the clips of SPLIT (default models/train/split.toml), and those shards are not mixed.
      --desks F puts a desk in front of the wearer in a share F of every shard's frames, so
      that room objects hide the legs (visibility code 3).
      --body mesh draws the skinned MakeHuman body instead of capsules (meta.json and
      dataset.json then say body makehuman-hm08).
      --upright-past DEG (a diagnostic) turns each frame whose body is more than DEG from
      upright upright about its hips, camera and all: the same body and labels in a room
      the right way up (the labels' tilt, tilt_labels.py, stays the recorded one).
      --sensor module draws every frame through a camera module sampled per shard (meta.json
      and dataset.json then say sensor module-v1; each shard adds exposure.npy, the frames'
      exposure in seconds and analogue gain); the labels stay the basic sensor's.

  render bench CLIP [--frames N] [--threads T] [--seed N] [--side S]
      renders N frames (default 400) of CLIP on T threads (default 1), each with its own
      renderer, and prints frames/s of wall time and per CPU-second of the process (from
      /proc/self/stat; on a shared machine the CPU figure is the one other jobs do not skew).

  --calib FILE   calibration (default: the shipped EgoWholeMocap 01_12)
  --side S       crop side in pixels (default 256)
  --seed N       seed (default 0)
  --scale K      integer zoom of the PNG (default 2 for sheet, 2 for compare)
  --body B       capsules (default) or mesh: the skinned MakeHuman body (src/tools/sim/mesh.rs)
  --sensor S     basic (default) or module: a camera module's auto-exposure, gain-dependent
                 noise, motion blur, rolling shutter and edge blur (src/tools/sim/module.rs),
                 sampled per clip (sheet, dataset, bench; compare uses a still module)
";

/// Entry point of `egopose render`.
pub fn run(args: Vec<OsString>) -> anyhow::Result<()> {
    let mut it = args.into_iter();
    let Some(sub) = it.next() else {
        bail!("render: which one? sheet, compare or dataset\n\n{HELP}");
    };
    let rest: Vec<OsString> = it.collect();
    match sub.to_str() {
        Some("sheet") => sheet(rest),
        Some("compare") => compare(rest),
        Some("dataset") => dataset_cmd(rest),
        Some("bench") => bench(rest),
        Some("-h" | "--help" | "help") => {
            print!("{HELP}");
            Ok(())
        }
        _ => bail!("render: unknown subcommand {sub:?}\n\n{HELP}"),
    }
}

/// Options shared by the subcommands.
struct Common {
    calib: Calibration,
    side: u32,
    seed: u64,
    scale: u32,
    out: Option<PathBuf>,
    /// `--body mesh`: the skinned MakeHuman body instead of capsules.
    mesh: bool,
    /// `--sensor module`: through a camera module (auto-exposure, motion blur, rolling
    /// shutter, edge blur) instead of the basic sensor.
    module: bool,
}

impl Common {
    fn new() -> Common {
        Common {
            calib: Calibration::default_egowholemocap(),
            side: SIDE,
            seed: 0,
            scale: 2,
            out: None,
            mesh: false,
            module: false,
        }
    }

    /// A renderer for `calib` at side `side`, with the body `--body` asked for.
    fn renderer(&self, calib: &Calibration, side: u32) -> anyhow::Result<Renderer> {
        let r = Renderer::new(calib, side);
        Ok(if self.mesh {
            r.with_mesh(BodyMesh::shared()?)
        } else {
            r
        })
    }

    /// Whether `--name` is one of the common options.
    fn is_common(name: &str) -> bool {
        matches!(
            name,
            "calib" | "side" | "seed" | "scale" | "out" | "body" | "sensor"
        )
    }

    /// Reads the value of common option `--name`.
    fn take(&mut self, name: &str, p: &mut lexopt::Parser) -> anyhow::Result<()> {
        use lexopt::prelude::*;
        match name {
            "calib" => {
                let path: PathBuf = p.value()?.into();
                self.calib = crate::cli::calib::load_calibration(&path)
                    .with_context(|| format!("--calib {}", path.display()))?;
            }
            "side" => {
                self.side = p.value()?.parse()?;
                if !(16..=2048).contains(&self.side) {
                    bail!("--side must be within 16..=2048, got {}", self.side);
                }
            }
            "seed" => self.seed = p.value()?.parse()?,
            "scale" => {
                self.scale = p.value()?.parse()?;
                if !(1..=8).contains(&self.scale) {
                    bail!("--scale must be within 1..=8, got {}", self.scale);
                }
            }
            "out" => self.out = Some(p.value()?.into()),
            "body" => {
                self.mesh = match p.value()?.to_str() {
                    Some("mesh") => true,
                    Some("capsules") => false,
                    other => bail!("--body must be `capsules` or `mesh`, got {other:?}"),
                }
            }
            "sensor" => {
                self.module = match p.value()?.to_str() {
                    Some("module") => true,
                    Some("basic") => false,
                    other => bail!("--sensor must be `basic` or `module`, got {other:?}"),
                }
            }
            other => bail!("--{other} is not a common option"),
        }
        Ok(())
    }
}

fn vis_colour(v: Visibility) -> Rgb {
    match v {
        Visibility::Visible => colour::GREEN,
        Visibility::OccludedByBody => colour::YELLOW,
        Visibility::OccludedByScene => colour::MAGENTA,
        Visibility::OutsideImage => colour::RED,
    }
}

/// Draws the labels (scaled by `k`, offset by `(ox, oy)`) onto `canvas`.
fn draw_labels(canvas: &mut Canvas, l: &FrameLabels, k: f32, ox: f32, oy: f32) {
    // Pixel centres are at integers in crop coordinates; on a k-times canvas the centre of
    // crop pixel c is at k c + (k - 1) / 2.
    let at = |p: [f32; 2]| {
        [
            ox + k * p[0] + 0.5 * (k - 1.0),
            oy + k * p[1] + 0.5 * (k - 1.0),
        ]
    };
    for &(a, b) in BONES.iter() {
        let (pa, pb) = (l.joints_px[a], l.joints_px[b]);
        if pa.iter().chain(pb.iter()).all(|x| x.is_finite()) {
            canvas.line(at(pa), at(pb), 1.0, colour::CYAN);
        }
    }
    for (j, p) in l.joints_px.iter().enumerate() {
        if p.iter().all(|x| x.is_finite()) {
            let q = at(*p);
            canvas.disc(q[0], q[1], 2.5 + 0.5 * k, colour::BLACK);
            canvas.disc(q[0], q[1], 1.5 + 0.5 * k, vis_colour(l.visibility[j]));
        }
    }
}

/// Copies a grey `side x side` image into `canvas` at `(x0, y0)`, zoomed `k` times.
fn blit_grey(canvas: &mut Canvas, grey: &[u8], side: u32, k: u32, x0: u32, y0: u32) {
    for row in 0..side * k {
        for col in 0..side * k {
            let g = grey[((row / k) * side + col / k) as usize];
            canvas.put((x0 + col) as i64, (y0 + row) as i64, [g, g, g]);
        }
    }
}

fn sheet(args: Vec<OsString>) -> anyhow::Result<()> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut c = Common::new();
    let mut clip_path: Option<PathBuf> = None;
    let mut grid: u32 = 4;
    while let Some(arg) = p.next()? {
        match arg {
            Long(n) if Common::is_common(n) => {
                let n = n.to_string();
                c.take(&n, &mut p)?;
            }
            Long("grid") => {
                grid = p.value()?.parse()?;
                if !(1..=16).contains(&grid) {
                    bail!("--grid must be within 1..=16, got {grid}");
                }
            }
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Value(v) if clip_path.is_none() => clip_path = Some(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    let (Some(clip_path), Some(out)) = (clip_path, c.out.clone()) else {
        bail!("render sheet needs CLIP and --out PNG\n\n{HELP}");
    };
    let clip =
        import_path(&clip_path, &ImportOptions::default()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let scene = Scene::for_clip(c.seed, &clip, 0);
    let module = c.module.then(|| Module::sample(c.seed, scene.clip_id));
    if let Some(m) = &module {
        println!("camera module: {m:?}");
    }
    let mut r = c.renderer(&c.calib, c.side)?;
    let (s, k) = (c.side, c.scale);
    let gap = 4;
    let cell = s * k + gap;
    let mut canvas = Canvas::new(grid * cell + gap, grid * cell + gap, [40, 40, 60]);
    let mut grey = vec![0u8; (s * s) as usize];
    let n = clip.frames.len();
    let count = (grid * grid) as usize;
    let mut counts = [0usize; 4];
    for i in 0..count.min(n) {
        let f = ((2 * i + 1) * n) / (2 * count.min(n));
        let (labels, exposure) =
            render_clip_frame(&mut r, &scene, module.as_ref(), &clip, f, &mut grey)?;
        if let Some(e) = exposure {
            println!(
                "frame {f}: exposure {:.1} ms, gain {:.2}",
                e.exposure_s * 1e3,
                e.gain
            );
        }
        for v in labels.visibility {
            counts[v.code() as usize] += 1;
        }
        let (x0, y0) = (
            gap + (i as u32 % grid) * cell,
            gap + (i as u32 / grid) * cell,
        );
        blit_grey(&mut canvas, &grey, s, k, x0, y0);
        draw_labels(&mut canvas, &labels, k as f32, x0 as f32, y0 as f32);
    }
    write_png(&canvas, &out)?;
    println!(
        "{}: {} frames of {} -> {} (joints: {} visible, {} occluded by body, {} outside, {} occluded by objects)",
        clip.name,
        count.min(n),
        n,
        out.display(),
        counts[0],
        counts[1],
        counts[2],
        counts[3]
    );
    Ok(())
}

/// Renders frame `f` of `clip`: through `module` when given (with the clip's motion around the
/// frame), else with the basic sensor.
fn render_clip_frame(
    r: &mut Renderer,
    scene: &Scene,
    module: Option<&Module>,
    clip: &egopose::tools::mocap::Clip,
    f: usize,
    grey: &mut [u8],
) -> anyhow::Result<(FrameLabels, Option<Exposure>)> {
    let fr = &clip.frames[f];
    Ok(match module {
        Some(m) => {
            let mut pose_at = |dt: f32| clip_pose_at(clip, f, dt);
            let (l, e) = r.render_module(scene, m, &mut pose_at, f as u64, grey)?;
            (l, Some(e))
        }
        None => (
            r.render(scene, &fr.joints_world, &fr.t_world_cam, f as u64, grey)?,
            None,
        ),
    })
}

fn write_png(canvas: &Canvas, out: &Path) -> anyhow::Result<()> {
    if let Some(d) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    canvas
        .write_png(out)
        .with_context(|| format!("writing {}", out.display()))
}

/// Decodes a JPEG to grey (BT.601 luma).
fn decode_grey(path: &Path) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut dec = jpeg_decoder::Decoder::new(std::io::BufReader::new(f));
    let px = dec
        .decode()
        .with_context(|| format!("decoding {}", path.display()))?;
    let info = dec
        .info()
        .with_context(|| format!("{}: JPEG without header", path.display()))?;
    let (w, h) = (info.width as u32, info.height as u32);
    let grey = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => px
            .chunks_exact(3)
            .map(|c| {
                (0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32).round() as u8
            })
            .collect(),
        jpeg_decoder::PixelFormat::L8 => px,
        other => bail!(
            "{}: unsupported JPEG pixel format {other:?}",
            path.display()
        ),
    };
    if grey.len() != (w * h) as usize {
        bail!("{}: decoded size mismatch", path.display());
    }
    Ok((w, h, grey))
}

/// The calibration as it applies to a `w x h` image: itself, or shifted for a symmetric
/// horizontal centre crop (SceneEgo's 1024 x 1024 frames of the 1280 x 1024 sensor).
/// The image-circle crop of a grey image, `side x side`, bilinear through `CropMap`, black
/// outside the circle.
fn crop_grey(calib: &Calibration, w: u32, h: u32, grey: &[u8], side: u32) -> Vec<u8> {
    let cm = CropMap::new(calib, side);
    let mut out = vec![0u8; (side * side) as usize];
    let get = |c: i64, r: i64| -> f32 {
        if c < 0 || r < 0 || c >= w as i64 || r >= h as i64 {
            0.0
        } else {
            grey[(r as u32 * w + c as u32) as usize] as f32
        }
    };
    for row in 0..side {
        for col in 0..side {
            let px = cm.to_image(Vec2::new(col as f32, row as f32));
            if !calib.is_inside_image_circle(px) {
                continue;
            }
            // Box-filter the footprint of a crop pixel (several image pixels wide) with a
            // 3 x 3 grid of bilinear samples, so the reduction does not alias.
            let step = 1.0 / cm.scale() / 3.0;
            let mut acc = 0.0;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (u, v) = (px.x + dx as f32 * step, px.y + dy as f32 * step);
                    let (u0, v0) = (u.floor(), v.floor());
                    let (fu, fv) = (u - u0, v - v0);
                    let (c0, r0) = (u0 as i64, v0 as i64);
                    acc += (1.0 - fu) * (1.0 - fv) * get(c0, r0)
                        + fu * (1.0 - fv) * get(c0 + 1, r0)
                        + (1.0 - fu) * fv * get(c0, r0 + 1)
                        + fu * fv * get(c0 + 1, r0 + 1);
                }
            }
            out[(row * side + col) as usize] = (acc / 9.0).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

fn compare(args: Vec<OsString>) -> anyhow::Result<()> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut c = Common::new();
    let mut real: Option<PathBuf> = None;
    while let Some(arg) = p.next()? {
        match arg {
            Long(n) if Common::is_common(n) => {
                let n = n.to_string();
                c.take(&n, &mut p)?;
            }
            Long("real") => real = Some(p.value()?.into()),
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    let (Some(real), Some(out)) = (real, c.out.clone()) else {
        bail!("render compare needs --real JPG and --out PNG\n\n{HELP}");
    };
    let (w, h, grey) = decode_grey(&real)?;
    let calib = super::overlay::fit_to_image(&c.calib, w, h)
        .with_context(|| format!("{}: calibration does not fit the image", real.display()))?;
    let (s, k) = (c.side, c.scale);
    let real_crop = crop_grey(&calib, w, h, &grey, s);
    let mut r = c.renderer(&calib, s)?;
    let (joints_world, t_world_cam) = standing_pose_from_cam(&MEAN3D_CAM);
    let scene = Scene::nominal(c.seed);
    let mut sim = vec![0u8; (s * s) as usize];
    let mut ids = vec![0u8; (s * s) as usize];
    let labels = r.render_aux(
        &scene,
        &joints_world,
        &t_world_cam,
        0,
        &mut sim,
        Aux {
            ids: Some(&mut ids),
            depth_m: None,
        },
    )?;
    if c.module {
        // The still mean pose through a sampled module: its exposure, noise and edge blur (a
        // still body and camera show no motion blur or rolling shutter).
        let m = Module::sample(c.seed, scene.clip_id);
        let mut pose_at = |_dt: f32| (joints_world, t_world_cam);
        let (_, e) = r.render_module(&scene, &m, &mut pose_at, 0, &mut sim)?;
        println!(
            "camera module {m:?}: exposure {:.1} ms, gain {:.2}",
            e.exposure_s * 1e3,
            e.gain
        );
    }
    let gap = 4;
    let mut canvas = Canvas::new(3 * s * k + 4 * gap, s * k + 2 * gap, [40, 40, 60]);
    blit_grey(&mut canvas, &real_crop, s, k, gap, gap);
    blit_grey(&mut canvas, &sim, s, k, 2 * gap + s * k, gap);
    // The part ids, false colour (room grey, outside black).
    for row in 0..s * k {
        for col in 0..s * k {
            let id = ids[((row / k) * s + col / k) as usize];
            let c = match id {
                ID_ROOM => [90, 90, 90],
                ID_OUTSIDE => [0, 0, 0],
                _ => {
                    let h = (id as u32).wrapping_mul(2_654_435_761);
                    [
                        (h >> 24) as u8 | 64,
                        (h >> 16) as u8 | 64,
                        (h >> 8) as u8 | 64,
                    ]
                }
            };
            canvas.put((3 * gap + 2 * s * k + col) as i64, (gap + row) as i64, c);
        }
    }
    draw_labels(
        &mut canvas,
        &labels,
        k as f32,
        (2 * gap + s * k) as f32,
        gap as f32,
    );
    write_png(&canvas, &out)?;
    println!(
        "{} (real, left) beside the standing mean pose (render, right) -> {}",
        real.display(),
        out.display()
    );
    Ok(())
}

/// `render dataset` (also reached as `egopose sim --dataset DIR`).
pub fn dataset_cmd(args: Vec<OsString>) -> anyhow::Result<()> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut c = Common::new();
    let mut cfg = DatasetConfig::default();
    let mut clips: Vec<PathBuf> = Vec::new();
    let mut held_out_file: Option<PathBuf> = None;
    while let Some(arg) = p.next()? {
        match arg {
            Long(n) if Common::is_common(n) => {
                let n = n.to_string();
                c.take(&n, &mut p)?;
            }
            Long("frames-per-clip") => cfg.frames_per_clip = p.value()?.parse()?,
            Long("variants") => cfg.variants = p.value()?.parse()?,
            Long("threads") => cfg.threads = p.value()?.parse()?,
            Long("val") => cfg.val_fraction = p.value()?.parse()?,
            Long("test") => cfg.test_fraction = p.value()?.parse()?,
            Long("mix-limbs") => cfg.mix_limbs = p.value()?.parse()?,
            Long("desks") => cfg.desks = p.value()?.parse()?,
            Long("upright-past") => cfg.upright_past_deg = Some(p.value()?.parse()?),
            Long("held-out") => held_out_file = Some(PathBuf::from(p.value()?)),
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Value(v) => clips.push(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    let Some(out) = c.out.clone() else {
        bail!("render dataset needs --out DIR\n\n{HELP}");
    };
    if clips.is_empty() {
        bail!("render dataset needs at least one CLIP\n\n{HELP}");
    }
    cfg.seed = c.seed;
    cfg.side = c.side;
    cfg.calib = c.calib;
    cfg.body_mesh = c.mesh;
    cfg.module = c.module;
    // The held-out clips: read whenever mixing, so no held-out pose can reach a training frame.
    let held_out: Vec<String> = if cfg.mix_limbs > 0.0 {
        let f = held_out_file.unwrap_or_else(|| PathBuf::from("models/train/split.toml"));
        let split = egopose::tools::split::Split::read(&f)
            .map_err(|e| anyhow::anyhow!("--mix-limbs needs the held-out clips: {e}"))?;
        split.clips().map(str::to_string).collect()
    } else if held_out_file.is_some() {
        bail!("--held-out only matters with --mix-limbs");
    } else {
        Vec::new()
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:30!} [{bar:30}] {pos}/{len} frames {per_sec} eta {eta}",
        )?
        .progress_chars("=> "),
    );
    let t0 = std::time::Instant::now();
    let shards = dataset::write_dataset(
        &clips,
        &out,
        &cfg,
        &held_out,
        &mut |name, frames| {
            bar.inc_length(frames as u64);
            bar.set_message(name.rsplit(['/', '\\']).next().unwrap_or(name).to_string());
        },
        &|| bar.inc(1),
    )?;
    bar.finish_and_clear();
    let (mut written, mut kept, mut frames) = (0, 0, 0);
    for s in &shards {
        if s.skipped {
            kept += 1;
        } else {
            written += 1;
            frames += s.frames;
        }
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{}: {} shards ({written} written, {kept} already complete), {frames} frames rendered in {dt:.1} s ({:.0} frames/s, {} threads)",
        out.display(),
        shards.len(),
        frames as f64 / dt.max(1e-9),
        cfg.threads
    );
    Ok(())
}

/// CPU time of this process (all threads), seconds, from `/proc/self/stat` (user + system, in
/// clock ticks of 100 Hz, the Linux `USER_HZ`); `None` where there is no such file.
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name.
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn bench(args: Vec<OsString>) -> anyhow::Result<()> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut c = Common::new();
    let mut clip_path: Option<PathBuf> = None;
    let (mut frames, mut threads) = (400usize, 1usize);
    while let Some(arg) = p.next()? {
        match arg {
            Long(n) if Common::is_common(n) => {
                let n = n.to_string();
                c.take(&n, &mut p)?;
            }
            Long("frames") => frames = p.value()?.parse()?,
            Long("threads") => {
                threads = p.value()?.parse()?;
                if !(1..=64).contains(&threads) {
                    bail!("--threads must be within 1..=64, got {threads}");
                }
            }
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Value(v) if clip_path.is_none() => clip_path = Some(v.into()),
            _ => return Err(arg.unexpected().into()),
        }
    }
    let Some(clip_path) = clip_path else {
        bail!("render bench needs CLIP\n\n{HELP}");
    };
    let clip =
        import_path(&clip_path, &ImportOptions::default()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let scene = Scene::for_clip(c.seed, &clip, 0);
    let module = c.module.then(|| Module::sample(c.seed, scene.clip_id));
    let proto = c.renderer(&c.calib, c.side)?;
    let n = clip.frames.len();
    let s2 = (c.side * c.side) as usize;
    let cpu0 = process_cpu_s();
    let t0 = std::time::Instant::now();
    std::thread::scope(|sc| -> anyhow::Result<()> {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let mut r = proto.clone();
                let (clip, scene, module) = (&clip, &scene, &module);
                sc.spawn(move || -> anyhow::Result<()> {
                    let mut grey = vec![0u8; s2];
                    for k in (t..frames).step_by(threads) {
                        let f = (k * 7) % n;
                        render_clip_frame(&mut r, scene, module.as_ref(), clip, f, &mut grey)?;
                    }
                    Ok(())
                })
            })
            .collect();
        for h in handles {
            h.join()
                .map_err(|_| anyhow::anyhow!("a thread panicked"))??;
        }
        Ok(())
    })?;
    let wall = t0.elapsed().as_secs_f64();
    let cpu = process_cpu_s().zip(cpu0).map(|(a, b)| a - b);
    print!(
        "{} frames of {}x{} on {threads} thread(s): {wall:.2} s wall, {:.0} frames/s",
        frames,
        c.side,
        c.side,
        frames as f64 / wall
    );
    match cpu {
        Some(cpu) if cpu > 0.0 => println!(
            "; {cpu:.2} CPU-s, {:.0} frames per CPU-second ({:.0} frames/s on {threads} free core(s))",
            frames as f64 / cpu,
            frames as f64 / cpu * threads as f64
        ),
        _ => println!(),
    }
    Ok(())
}

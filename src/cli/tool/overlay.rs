//! `egopose overlay --images PATH --calib FILE --out DIR`: draws, on each real fisheye JPEG,
//! the calibration's image circle (yellow), the 90°-off-axis circle (magenta, where the
//! fisheye sees it), the centre (cyan cross) and the mean skeleton `MEAN3D_CAM` projected
//! through the calibration (wearer's right side red, left side blue, neck green), and writes
//! one PNG per image. A visual check of the camera conventions: axes, centre order, image flip.
//!
//! `--images` is a JPEG file or a directory; a directory is searched recursively for `.jpg`
//! files in folders named `imgs` (the layout of `shared/data/ego_images/`). An image narrower
//! than the calibration but as tall is taken as a symmetric centre crop (SceneEgo's 1024x1024
//! frames, 128 px cut from each side of 1280x1024): cx shifts by minus half the difference.
use anyhow::{Context, bail};
use egopose::camera::Calibration;
use egopose::skeleton::{BONES, Joint, MEAN3D_CAM, NUM_JOINTS};
use egopose::tools::viz::{Canvas, Rgb, colour, side_colour};
use glam::Vec3;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

const HELP: &str = "\
usage: egopose overlay --images PATH --calib FILE --out DIR [--no-skeleton] [--rectify F]

Projects the mean skeleton (skeleton::MEAN3D_CAM) through the calibration onto each JPEG
(PATH: a file, or a directory searched for */imgs/*.jpg) and writes DIR/<name>.png with the
image circle, the 90-degree circle, the centre and the skeleton (right red, left blue).
--no-skeleton  draw only the circles and the centre (for non-egocentric images)
--rectify F    also write DIR/<name>_rectified.png: a 1024x1024 pinhole view along the optical
               axis with focal length F px, resampled through unproject/project; straight
               lines in the world must come out straight if the model's conventions are right
";

/// Entry point of `egopose overlay`.
pub fn run(args: Vec<OsString>) -> anyhow::Result<()> {
    use lexopt::prelude::*;
    let mut parser = lexopt::Parser::from_args(args);
    let (mut images, mut calib, mut out) = (None::<PathBuf>, None::<PathBuf>, None::<PathBuf>);
    let mut skeleton = true;
    let mut rectify: Option<f32> = None;
    while let Some(arg) = parser.next()? {
        match arg {
            Short('h') | Long("help") => {
                print!("{HELP}");
                return Ok(());
            }
            Long("images") => images = Some(parser.value()?.into()),
            Long("calib") => calib = Some(parser.value()?.into()),
            Long("out") => out = Some(parser.value()?.into()),
            Long("no-skeleton") => skeleton = false,
            Long("rectify") => {
                let f: f32 = parser.value()?.parse()?;
                if !(f.is_finite() && f > 0.0) {
                    bail!("--rectify: focal length must be positive, got {f}");
                }
                rectify = Some(f);
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    let (Some(images), Some(calib_path), Some(out)) = (images, calib, out) else {
        bail!("--images, --calib and --out are required\n\n{HELP}");
    };
    let calib = crate::cli::calib::load_calibration(&calib_path)?;
    let files = find_jpegs(&images)?;
    if files.is_empty() {
        bail!("no JPEG files found under {}", images.display());
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    for (file, name) in files {
        let canvas = decode(&file)?;
        let c = fit_to_image(&calib, canvas.width(), canvas.height())
            .with_context(|| format!("{}: calibration does not fit the image", file.display()))?;
        if let Some(f) = rectify {
            let dst = out.join(format!("{name}_rectified.png"));
            rectified(&canvas, &c, f, 1024)
                .write_png(&dst)
                .with_context(|| format!("writing {}", dst.display()))?;
        }
        let mut canvas = canvas;
        let summary = draw(&mut canvas, &c, skeleton);
        let dst = out.join(format!("{name}.png"));
        canvas
            .write_png(&dst)
            .with_context(|| format!("writing {}", dst.display()))?;
        println!("{} -> {} ({summary})", file.display(), dst.display());
    }
    Ok(())
}

/// JPEGs to draw on, each with an output name made of its path below the root.
pub(crate) fn find_jpegs(root: &Path) -> anyhow::Result<Vec<(PathBuf, String)>> {
    if root.is_file() {
        let stem = root
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "image".into());
        return Ok(vec![(root.to_path_buf(), stem)]);
    }
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let rd = std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))?;
        for entry in rd {
            let p = entry?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p
                .extension()
                .is_some_and(|x| x.eq_ignore_ascii_case("jpg") || x.eq_ignore_ascii_case("jpeg"))
                && p.parent()
                    .and_then(|d| d.file_name())
                    .is_some_and(|n| n == "imgs")
            {
                let rel = p.strip_prefix(root).unwrap_or(&p).with_extension("");
                let name = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .filter(|c| c != "imgs")
                    .collect::<Vec<_>>()
                    .join("_");
                out.push((p, name));
            }
        }
    }
    out.sort();
    Ok(out)
}

pub(crate) fn decode(path: &Path) -> anyhow::Result<Canvas> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut dec = jpeg_decoder::Decoder::new(std::io::BufReader::new(f));
    let px = dec
        .decode()
        .with_context(|| format!("decoding {}", path.display()))?;
    let info = dec.info().context("JPEG without header")?;
    let (w, h) = (info.width as u32, info.height as u32);
    let canvas = match info.pixel_format {
        jpeg_decoder::PixelFormat::RGB24 => Canvas::from_rgb(w, h, px),
        jpeg_decoder::PixelFormat::L8 => Canvas::from_grey(w, h, &px),
        other => bail!(
            "{}: unsupported JPEG pixel format {other:?}",
            path.display()
        ),
    };
    canvas.with_context(|| format!("{}: decoded size mismatch", path.display()))
}

/// The calibration as it applies to a `w x h` image: itself, or shifted for a symmetric
/// horizontal centre crop.
/// `calib` for an image of `w` x `h`: itself, or the centre crop of a wider sensor image
/// (the SceneEgo 1024 x 1024 frames of a 1280 x 1024 calibration).
pub(crate) fn fit_to_image(calib: &Calibration, w: u32, h: u32) -> anyhow::Result<Calibration> {
    let p = calib.params();
    let fitted = calib
        .fit_to_image(w, h)
        .with_context(|| format!("image is {w}x{h}, calibration {}x{}", p.width, p.height))?;
    if (p.width, p.height) != (w, h) {
        log::info!(
            "{w}x{h} image: centre crop of the {}x{} calibration, cx -= {}",
            p.width,
            p.height,
            (p.width - w) / 2
        );
    }
    Ok(fitted)
}

/// Draws circle, centre and skeleton; returns a one-line summary of where key joints landed.
fn draw(canvas: &mut Canvas, c: &Calibration, skeleton: bool) -> String {
    let (ctr, r) = (c.centre(), c.radius());
    canvas.circle(ctr.x, ctr.y, r, 3.0, colour::YELLOW);
    if c.max_angle_rad() > core::f64::consts::FRAC_PI_2 {
        let a = core::f32::consts::FRAC_PI_2;
        if let Some(p) = c.project(Vec3::new(a.sin(), 0.0, a.cos())) {
            canvas.circle(ctr.x, ctr.y, (p - ctr).length(), 2.0, colour::MAGENTA);
        }
    }
    canvas.cross(ctr.x, ctr.y, 20.0, 3.0, colour::CYAN);
    if !skeleton {
        return format!("centre ({:.1}, {:.1})", ctr.x, ctr.y);
    }
    let px: Vec<Option<glam::Vec2>> = (0..NUM_JOINTS)
        .map(|j| c.project(Vec3::from(MEAN3D_CAM[j])))
        .collect();
    for &(a, b) in BONES.iter() {
        if let (Some(pa), Some(pb)) = (px[a], px[b]) {
            let col = if side_colour(b) == colour::GREEN {
                side_colour(a)
            } else {
                side_colour(b)
            };
            canvas.line(pa.to_array(), pb.to_array(), 5.0, col);
        }
    }
    for (j, p) in px.iter().enumerate() {
        if let Some(p) = p {
            canvas.disc(p.x, p.y, 8.0, colour::WHITE);
            canvas.disc(p.x, p.y, 5.0, side_colour(j));
        }
    }
    let at = |j: Joint| {
        px[j.index()]
            .map(|p| format!("{} ({:.0}, {:.0})", j.name(), p.x, p.y))
            .unwrap_or_else(|| format!("{} not visible", j.name()))
    };
    format!(
        "centre ({:.1}, {:.1}); {}; {}; {}; {}",
        ctr.x,
        ctr.y,
        at(Joint::Neck),
        at(Joint::RShoulder),
        at(Joint::LShoulder),
        at(Joint::RToe)
    )
}

/// A pinhole view along the optical axis (focal `f` px, `side` x `side`, principal point in the
/// middle): each output pixel's ray is projected into the fisheye image and sampled bilinearly.
fn rectified(src: &Canvas, c: &Calibration, f: f32, side: u32) -> Canvas {
    let mut out = Canvas::new(side, side, colour::BLACK);
    let half = side as f32 / 2.0;
    for row in 0..side {
        for col in 0..side {
            let ray = Vec3::new(col as f32 - half, row as f32 - half, f);
            let Some(p) = c.project(ray) else { continue };
            if let Some(rgb) = bilinear(src, p.x, p.y) {
                out.put(col as i64, row as i64, rgb);
            }
        }
    }
    out
}

fn bilinear(src: &Canvas, u: f32, v: f32) -> Option<Rgb> {
    let (u0, v0) = (u.floor(), v.floor());
    let (fu, fv) = (u - u0, v - v0);
    let (c0, r0) = (u0 as i64, v0 as i64);
    let q = [
        src.get(c0, r0)?,
        src.get(c0 + 1, r0)?,
        src.get(c0, r0 + 1)?,
        src.get(c0 + 1, r0 + 1)?,
    ];
    let w = [
        (1.0 - fu) * (1.0 - fv),
        fu * (1.0 - fv),
        (1.0 - fu) * fv,
        fu * fv,
    ];
    let mut out = [0u8; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let x: f32 = (0..4).map(|i| w[i] * q[i][k] as f32).sum();
        *o = x.round().clamp(0.0, 255.0) as u8;
    }
    Some(out)
}

//! `egopose prior windows`: cut the motion priors' training and validation windows from the
//! permissively licensed mocap in shared/data and write them as `.npy` arrays.
//!
//! **Sources** (every clip of each, 149 in all; never Bandai Namco, which is non-commercial):
//! `cmu_cc3` (21), `cmu_raw/bvh11` 131_01..03 (the fairmotion 01_01 is cmu_cc3's 001_01 on
//! another rig, `scaled_131_01` a rescaled copy of 131_01, and `npybvh/example.bvh` an unnamed
//! 75-frame take of unknown rate: all left out), `cmu_daz` (23; 60_*/61_* are 60 fps takes with
//! a 120 fps header: `--source-fps 60`), `cmu_jump` (78; 88_06/08/09 are stored at twice their
//! speed: source fps 15), `deepmimic` (17), `reactidle` (7, idle standing, header rate 24 fps).
//! Each is imported by [`egopose::mocap::import_path`] at 25 fps.
//!
//! **Split**: the clips of `models/train/split.toml` are validation, whole; the rest training.
//!
//! **Windows**: 10 consecutive frames, starting every `--stride` frames (default 2) in training
//! clips, and every 5 frames in validation clips; ReActIdle's training stride is 3x the stride
//! (13.5 min of near-still standing would otherwise be a third of the set). Each window comes in
//! both forms of [`egopose::prior::window`], local and global, row k of one file pairing with
//! row k of the other.
//!
//! **Augmentation** (training only; validation windows are the clips as they are): every
//! training window is written twice, as recorded and left-right mirrored; each copy gets its own
//! camera offset (T_head_cam * delta, delta a rotation with N(0, `--jitter-deg`) per axis,
//! default 2 deg, and a translation with N(0, `--jitter-m`) per axis, default 6 mm, i.e. about
//! 1 cm in all) applied to both forms, and its global form a heading perturbation uniform in
//! +-`--yaw-deg` (default 5 deg). No yaw augmentation beyond that: the global frame removes yaw.
//! The random stream is ChaCha8 seeded by `--seed`, drawn in clip order, so the output is a pure
//! function of the data and the seed.
//!
//! **Output** in `--out DIR`: `{train,val}_{local,global}.npy` (NPY v1, little-endian f32,
//! shape `[N, 10, 45]`, written by hand: a header and the raw data) and `index.json` (options,
//! and per clip: source, licence, split, frames, first window row and window count).

use anyhow::{Context, Result, bail};
use egopose::mocap::{ImportOptions, import_path};
use egopose::prior::window::{
    self, C, Pose, T, Window, camera_frame_joints, global_window, local_window, mirror_global,
    mirror_local, offset_camera, rotate_yaw,
};
use glam::{DQuat, DVec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};

const USAGE: &str = "\
usage: egopose prior windows --out DIR [--seed N] [--data DIR] [--split FILE] [--stride N]
                             [--jitter-deg D] [--jitter-m M] [--yaw-deg D]

windows   imports every CMU, DeepMimic and ReActIdle clip of --data (default ../shared/data;
          never Bandai Namco) at 25 fps, cuts 10-frame windows (training stride --stride,
          default 2; validation stride 5), augments the training windows (mirror, camera-offset
          jitter, heading perturbation; seeded by --seed, default 1) and writes
          DIR/{train,val}_{local,global}.npy ([N, 10, 45] f32) and DIR/index.json. The validation
          clips are those of --split (default models/train/split.toml).
";

/// Validation stride, frames.
const VAL_STRIDE: usize = 5;

/// One source folder.
struct Source {
    /// Folder (relative to the data root) and the files taken from it.
    name: &'static str,
    /// Files: relative paths under the data root.
    files: fn(&Path) -> Result<Vec<String>>,
    licence: &'static str,
    /// True source rate of a file when its header is wrong.
    source_fps: fn(&str) -> Option<f64>,
    /// Training stride multiplier.
    stride_factor: usize,
}

fn list(root: &Path, dir: &str, ext: &str) -> Result<Vec<String>> {
    let d = root.join(dir);
    let mut v: Vec<String> = std::fs::read_dir(&d)
        .with_context(|| format!("reading {}", d.display()))?
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(ext))
        .map(|n| format!("{dir}/{n}"))
        .collect();
    v.sort();
    if v.is_empty() {
        bail!("{}: no *{ext} file", d.display());
    }
    Ok(v)
}

/// The true source rate of `file` (a path relative to the data root, `folder/name`) when its
/// header is wrong, as the windows export applies it; other tools import the same clips with it.
pub fn source_fps_override(file: &str) -> Option<f64> {
    SOURCES
        .iter()
        .find(|s| {
            file.strip_prefix(s.name)
                .is_some_and(|rest| rest.starts_with('/'))
        })
        .and_then(|s| (s.source_fps)(file))
}

fn no_override(_: &str) -> Option<f64> {
    None
}

const SOURCES: &[Source] = &[
    Source {
        name: "cmu_cc3",
        files: |r| list(r, "cmu_cc3", ".bvh"),
        licence: "CMU (free incl. products, no resale)",
        source_fps: no_override,
        stride_factor: 1,
    },
    Source {
        name: "cmu_raw",
        files: |r| {
            Ok(["131_01", "131_02", "131_03"]
                .iter()
                .map(|t| format!("cmu_raw/bvh11/{t}.bvh"))
                .filter(|p| r.join(p).exists())
                .collect())
        },
        licence: "CMU; bvh11 repository MIT",
        source_fps: no_override,
        stride_factor: 1,
    },
    Source {
        name: "cmu_daz",
        files: |r| list(r, "cmu_daz", ".bvh"),
        licence: "CMU; acLSTM repository MIT",
        source_fps: |f| {
            let n = f.rsplit('/').next().unwrap_or(f);
            (n.starts_with("60_") || n.starts_with("61_")).then_some(60.0)
        },
        stride_factor: 1,
    },
    Source {
        name: "cmu_jump",
        files: |r| list(r, "cmu_jump", ".txt"),
        licence: "CMU; arpspoof/Jump retargeting MIT",
        source_fps: |f| {
            let n = f.rsplit('/').next().unwrap_or(f);
            ["88_06.txt", "88_08.txt", "88_09.txt"]
                .contains(&n)
                .then_some(15.0)
        },
        stride_factor: 1,
    },
    Source {
        name: "deepmimic",
        files: |r| list(r, "deepmimic/motions", ".txt"),
        licence: "MIT (DeepMimic)",
        source_fps: no_override,
        stride_factor: 1,
    },
    Source {
        name: "reactidle",
        files: |r| {
            let mut v = list(r, "reactidle/acted", ".bvh")?;
            v.extend(list(r, "reactidle/genuine", ".bvh")?);
            Ok(v)
        },
        licence: "MIT (ReActIdle dataset licence)",
        source_fps: no_override,
        stride_factor: 3,
    },
];

struct Opts {
    out: PathBuf,
    data: PathBuf,
    split: PathBuf,
    seed: u64,
    stride: usize,
    jitter_deg: f64,
    jitter_m: f64,
    yaw_deg: f64,
}

/// Entry point of `egopose prior`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let mut it = args.into_iter();
    let sub = it.next().and_then(|s| s.into_string().ok());
    let rest: Vec<OsString> = it.collect();
    match sub.as_deref() {
        Some("windows") => windows(parse(rest)?),
        Some("--help" | "-h" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown prior command {other:?}\n\n{USAGE}"),
    }
}

fn parse(args: Vec<OsString>) -> Result<Opts> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut out = None;
    let mut o = Opts {
        out: PathBuf::new(),
        data: "../shared/data".into(),
        split: "models/train/split.toml".into(),
        seed: 1,
        stride: 2,
        jitter_deg: 2.0,
        jitter_m: 0.006,
        yaw_deg: 5.0,
    };
    while let Some(arg) = p.next()? {
        match arg {
            Long("out") => out = Some(PathBuf::from(p.value()?)),
            Long("data") => o.data = p.value()?.into(),
            Long("split") => o.split = p.value()?.into(),
            Long("seed") => o.seed = p.value()?.parse().context("--seed")?,
            Long("stride") => o.stride = p.value()?.parse().context("--stride")?,
            Long("jitter-deg") => o.jitter_deg = p.value()?.parse().context("--jitter-deg")?,
            Long("jitter-m") => o.jitter_m = p.value()?.parse().context("--jitter-m")?,
            Long("yaw-deg") => o.yaw_deg = p.value()?.parse().context("--yaw-deg")?,
            Long("help") | Short('h') => {
                print!("{USAGE}");
                std::process::exit(0);
            }
            _ => return Err(arg.unexpected().into()),
        }
    }
    o.out = out.with_context(|| format!("--out DIR is required\n\n{USAGE}"))?;
    if o.stride == 0 {
        bail!("--stride must be at least 1");
    }
    for (name, x) in [
        ("--jitter-deg", o.jitter_deg),
        ("--jitter-m", o.jitter_m),
        ("--yaw-deg", o.yaw_deg),
    ] {
        if !(x.is_finite() && x >= 0.0) {
            bail!("{name} must be a finite non-negative number, got {x}");
        }
    }
    Ok(o)
}

/// The `clip = "..."` values of a split file, with their line numbers.
fn read_split(path: &Path) -> Result<Vec<(String, usize)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut clips: Vec<(String, usize)> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let l = line.trim();
        let Some(rest) = l.strip_prefix("clip") else {
            continue;
        };
        let rest = rest.trim_start();
        let Some(rest) = rest.strip_prefix('=') else {
            continue;
        };
        let v = rest.trim();
        let Some(v) = v.strip_prefix('"').and_then(|v| v.strip_suffix('"')) else {
            bail!(
                "{}:{}: clip value must be a double-quoted string",
                path.display(),
                k + 1
            );
        };
        if let Some((_, first)) = clips.iter().find(|(c, _)| c == v) {
            bail!(
                "{}:{}: clip {v} listed twice (first on line {first})",
                path.display(),
                k + 1
            );
        }
        clips.push((v.to_string(), k + 1));
    }
    if clips.is_empty() {
        bail!("{}: no clip = \"...\" line", path.display());
    }
    Ok(clips)
}

/// Window rows of one split, local and global, and the per-clip index.
#[derive(Default)]
struct Split {
    local: Vec<f32>,
    global: Vec<f32>,
    rows: usize,
}

impl Split {
    fn push(&mut self, l: &Window, g: &Window) {
        self.local.extend(l.iter().flatten());
        self.global.extend(g.iter().flatten());
        self.rows += 1;
    }
}

fn gaussian3(rng: &mut ChaCha8Rng, sigma: f64) -> DVec3 {
    let mut n = || rng.sample::<f64, _>(StandardNormal) * sigma;
    DVec3::new(n(), n(), n())
}

fn windows(o: Opts) -> Result<()> {
    if !o.data.is_dir() {
        bail!(
            "data folder {} not found (give --data, e.g. /work/shared/data)",
            o.data.display()
        );
    }
    let val_list = read_split(&o.split)?;
    let mut clips: Vec<(&Source, String)> = Vec::new();
    for s in SOURCES {
        for f in (s.files)(&o.data)? {
            clips.push((s, f));
        }
    }
    for (v, line) in &val_list {
        if !clips.iter().any(|(_, f)| f == v) {
            bail!(
                "{}:{line}: validation clip {v} is not one of the imported clips",
                o.split.display()
            );
        }
    }
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
    let (mut train, mut val) = (Split::default(), Split::default());
    let mut index = Vec::new();
    let bar = indicatif::ProgressBar::new(clips.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} clips, {elapsed} {msg}")
            .expect("valid progress template"),
    );
    let (mut frames_train, mut frames_val) = (0usize, 0usize);
    for (src, file) in &clips {
        bar.set_message(file.clone());
        let is_val = val_list.iter().any(|(v, _)| v == file);
        let opts = ImportOptions {
            source_fps: (src.source_fps)(file),
            ..ImportOptions::default()
        };
        let path = o.data.join(file);
        let clip = import_path(&path, &opts).map_err(|e| anyhow::anyhow!("{e}"))?;
        let n = clip.frames.len();
        let world: Vec<Pose> = clip.frames.iter().map(|f| f.joints_world).collect();
        let stride = if is_val {
            VAL_STRIDE
        } else {
            o.stride * src.stride_factor
        };
        let split = if is_val { &mut val } else { &mut train };
        let first = split.rows;
        let mut s = 0;
        while s + T <= n {
            let fr = &clip.frames[s..s + T];
            if is_val {
                let cam: Vec<Pose> = fr.iter().map(|f| f.joints_cam).collect();
                let c0 = fr[0].t_world_cam;
                let l = local_window(&cam).map_err(|e| anyhow::anyhow!("{file} frame {s}: {e}"))?;
                let g = global_window(&world[s..s + T], c0.rotation, c0.translation)
                    .map_err(|e| anyhow::anyhow!("{file} frame {s}: {e}"))?;
                split.push(&l, &g);
            } else {
                for mirrored in [false, true] {
                    let rot = gaussian3(&mut rng, o.jitter_deg.to_radians());
                    let dr = DQuat::from_scaled_axis(rot);
                    let dt = gaussian3(&mut rng, o.jitter_m);
                    let yaw = (rng.random::<f64>() * 2.0 - 1.0) * o.yaw_deg.to_radians();
                    let mut cam = [[[0.0f32; 3]; window::J]; T];
                    let mut cam0 = (DQuat::IDENTITY, DVec3::ZERO);
                    for (t, f) in fr.iter().enumerate() {
                        let (r, p) = offset_camera(
                            f.t_world_cam.rotation,
                            f.t_world_cam.translation,
                            dr,
                            dt,
                        );
                        if t == 0 {
                            cam0 = (r, p);
                        }
                        cam[t] = camera_frame_joints(&f.joints_world, r, p);
                    }
                    let l =
                        local_window(&cam).map_err(|e| anyhow::anyhow!("{file} frame {s}: {e}"))?;
                    let g = global_window(&world[s..s + T], cam0.0, cam0.1)
                        .map_err(|e| anyhow::anyhow!("{file} frame {s}: {e}"))?;
                    let g = rotate_yaw(&g, yaw);
                    if mirrored {
                        split.push(&mirror_local(&l), &mirror_global(&g));
                    } else {
                        split.push(&l, &g);
                    }
                }
            }
            s += stride;
        }
        if is_val {
            frames_val += n;
        } else {
            frames_train += n;
        }
        index.push(serde_json::json!({
            "clip": file,
            "source": src.name,
            "licence": src.licence,
            "split": if is_val { "val" } else { "train" },
            "frames": n,
            "source_fps": clip.source_fps,
            "first_row": first,
            "windows": split.rows - first,
        }));
        bar.inc(1);
    }
    bar.finish_with_message("imported");
    for (name, sp) in [("train", &train), ("val", &val)] {
        write_npy(
            &o.out.join(format!("{name}_local.npy")),
            &sp.local,
            [sp.rows, T, C],
        )?;
        write_npy(
            &o.out.join(format!("{name}_global.npy")),
            &sp.global,
            [sp.rows, T, C],
        )?;
    }
    let n_val = index.iter().filter(|c| c["split"] == "val").count();
    let summary = serde_json::json!({
        "format": "egopose-prior-windows-v1",
        "T": T, "J": window::J, "C": C, "fps": window::FPS,
        "layout": "[N][T][C] f32, feature 3*joint+axis, metres; local = camera frame, global = egopose::prior::window::global_frame of the first (jittered) camera",
        "seed": o.seed,
        "stride_train": o.stride,
        "stride_val": VAL_STRIDE,
        "augment": {
            "mirror": "every training window twice: as recorded and mirrored",
            "jitter_deg_sigma_per_axis": o.jitter_deg,
            "jitter_m_sigma_per_axis": o.jitter_m,
            "heading_perturbation_deg_uniform": o.yaw_deg,
        },
        "data": o.data.display().to_string(),
        "split_file": o.split.display().to_string(),
        "clips_train": index.len() - n_val,
        "clips_val": n_val,
        "frames_train": frames_train,
        "frames_val": frames_val,
        "windows_train": train.rows,
        "windows_val": val.rows,
        "clips": index,
    });
    let idx = o.out.join("index.json");
    std::fs::write(&idx, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", idx.display()))?;
    println!(
        "{} train clips ({} frames) -> {} windows, {} val clips ({} frames) -> {} windows; wrote {}",
        index.len() - n_val,
        frames_train,
        train.rows,
        n_val,
        frames_val,
        val.rows,
        o.out.display()
    );
    Ok(())
}

/// NPY v1.0 header for a little-endian f32 C-order array, padded so that the data starts at a
/// multiple of 64 bytes (the format's alignment).
fn npy_header(shape: [usize; 3]) -> Vec<u8> {
    let dict = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, {}), }}",
        shape[0], shape[1], shape[2]
    );
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut h = Vec::with_capacity(unpadded + pad);
    h.extend_from_slice(b"\x93NUMPY\x01\x00");
    h.extend_from_slice(&((dict.len() + pad + 1) as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    h
}

fn write_npy(path: &Path, data: &[f32], shape: [usize; 3]) -> Result<()> {
    assert_eq!(data.len(), shape.iter().product::<usize>());
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    w.write_all(&npy_header(shape))?;
    for x in data {
        w.write_all(&x.to_le_bytes())?;
    }
    w.flush()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_parsable() {
        for shape in [[0, 10, 45], [123456, 10, 45]] {
            let h = npy_header(shape);
            assert_eq!(h.len() % 64, 0);
            assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
            let len = u16::from_le_bytes([h[8], h[9]]) as usize;
            assert_eq!(10 + len, h.len());
            let text = std::str::from_utf8(&h[10..]).unwrap();
            assert!(text.ends_with('\n'));
            assert!(text.contains(&format!("'shape': ({}, 10, 45)", shape[0])));
        }
    }

    #[test]
    fn source_rate_overrides_are_found_by_folder() {
        assert_eq!(source_fps_override("cmu_daz/60_01.bvh"), Some(60.0));
        assert_eq!(source_fps_override("cmu_daz/94_04.bvh"), None);
        assert_eq!(source_fps_override("cmu_jump/88_06.txt"), Some(15.0));
        assert_eq!(source_fps_override("cmu_jump/02_01.txt"), None);
        assert_eq!(source_fps_override("elsewhere/60_01.bvh"), None);
    }

    #[test]
    fn split_file_errors_name_the_line() {
        let dir = std::env::temp_dir().join(format!("egopose-split-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("split.toml");
        std::fs::write(&p, "[[val]]\nclip = \"a/b.bvh\"\nreason = \"x\"\n").unwrap();
        assert_eq!(read_split(&p).unwrap(), vec![("a/b.bvh".to_string(), 2)]);
        std::fs::write(&p, "clip = \"a\"\n\nclip = \"a\"\n").unwrap();
        let e = read_split(&p).unwrap_err().to_string();
        assert!(e.contains(":3:") && e.contains("twice"), "{e}");
        std::fs::write(&p, "clip = a\n").unwrap();
        assert!(read_split(&p).unwrap_err().to_string().contains(":1:"));
        std::fs::write(&p, "# nothing\n").unwrap();
        assert!(read_split(&p).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_repository_split_names_only_permissive_sources() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/train/split.toml");
        let clips = read_split(&p).unwrap();
        assert!(clips.len() >= 20);
        for (c, line) in clips {
            assert!(
                SOURCES
                    .iter()
                    .any(|s| c.starts_with(&format!("{}/", s.name))),
                "line {line}: {c}"
            );
            assert!(!c.contains("bandai"), "line {line}: {c}");
        }
    }
}

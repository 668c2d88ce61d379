//! The motion priors' training and validation windows (`egopose prior windows`): cut from the
//! permissively licensed mocap in the shared data folder and written as `.npy` arrays.
//!
//! **Sources** (every clip of each, 149 in all; never Bandai Namco, which is non-commercial):
//! `cmu_cc3` (21), `cmu_raw/bvh11` 131_01..03 (the fairmotion 01_01 is cmu_cc3's 001_01 on
//! another rig, `scaled_131_01` a rescaled copy of 131_01, and `npybvh/example.bvh` an unnamed
//! 75-frame take of unknown rate: all left out), `cmu_daz` (23; 60_*/61_* are 60 fps takes with
//! a 120 fps header: `--source-fps 60`), `cmu_jump` (78; 88_06/08/09 are stored at twice their
//! speed: source fps 15), `deepmimic` (17), `reactidle` (7, idle standing, header rate 24 fps).
//! Each is imported by [`crate::tools::mocap::import_path`] at 25 fps.
//!
//! **Split**: the clips of `models/train/split.toml` ([`crate::tools::split`]) are validation,
//! whole; the rest training.
//!
//! **Windows**: 10 consecutive frames, starting every `--stride` frames (default 2) in training
//! clips, and every 5 frames in validation clips; ReActIdle's training stride is 3x the stride
//! (13.5 min of near-still standing would otherwise be a third of the set). Each window comes in
//! both forms of [`crate::prior::window`], local and global, row k of one file pairing with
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
//! shape `[N, 10, 45]`, [`crate::tools::npy`]) and `index.json` (options,
//! and per clip: source, licence, split, frames, first window row and window count).

use crate::prior::window::{
    self, C, Pose, T, Window, camera_frame_joints, global_window, local_window, mirror_global,
    mirror_local, offset_camera, rotate_yaw,
};
use crate::tools::mocap::{ImportOptions, import_path};
use crate::tools::npy;
use crate::tools::split::Split;
use anyhow::{Context, Result, bail};
use glam::{DQuat, DVec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::path::{Path, PathBuf};

/// Validation stride, frames.
pub const VAL_STRIDE: usize = 5;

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

/// What `egopose prior windows` does, as options.
#[derive(Clone, Debug)]
pub struct WindowOptions {
    /// Output folder.
    pub out: PathBuf,
    /// The shared data folder.
    pub data: PathBuf,
    /// The split file.
    pub split: PathBuf,
    /// Seed of the augmentation.
    pub seed: u64,
    /// Training window stride, frames.
    pub stride: usize,
    /// Camera-offset rotation jitter, degrees (per axis, standard deviation).
    pub jitter_deg: f64,
    /// Camera-offset translation jitter, metres (per axis, standard deviation).
    pub jitter_m: f64,
    /// Heading perturbation of the global windows, degrees (uniform, +-).
    pub yaw_deg: f64,
}

/// Window rows of one split, local and global, and the per-clip index.
#[derive(Default)]
struct Rows {
    local: Vec<f32>,
    global: Vec<f32>,
    rows: usize,
}

impl Rows {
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

/// Writes the windows of `o` (module doc) and says what it wrote.
pub fn export(o: &WindowOptions) -> Result<String> {
    if !o.data.is_dir() {
        bail!(
            "data folder {} not found (give --data, e.g. /work/shared/data)",
            o.data.display()
        );
    }
    let val_list = Split::read(&o.split)?;
    let mut clips: Vec<(&Source, String)> = Vec::new();
    for s in SOURCES {
        for f in (s.files)(&o.data)? {
            clips.push((s, f));
        }
    }
    for v in val_list.clips() {
        if !clips.iter().any(|(_, f)| f == v) {
            bail!(
                "{}: validation clip {v} is not one of the imported clips",
                o.split.display()
            );
        }
    }
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
    let (mut train, mut val) = (Rows::default(), Rows::default());
    let mut index = Vec::new();
    let bar = indicatif::ProgressBar::new(clips.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} clips, {elapsed} {msg}")
            .expect("valid progress template"),
    );
    let (mut frames_train, mut frames_val) = (0usize, 0usize);
    for (src, file) in &clips {
        bar.set_message(file.clone());
        let is_val = val_list.clips().any(|v| v == file);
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
        npy::write_f32(
            &o.out.join(format!("{name}_local.npy")),
            &sp.local,
            &[sp.rows, T, C],
        )?;
        npy::write_f32(
            &o.out.join(format!("{name}_global.npy")),
            &sp.global,
            &[sp.rows, T, C],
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
    Ok(format!(
        "{} train clips ({} frames) -> {} windows, {} val clips ({} frames) -> {} windows; wrote {}",
        index.len() - n_val,
        frames_train,
        train.rows,
        n_val,
        frames_val,
        val.rows,
        o.out.display()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_rate_overrides_are_found_by_folder() {
        assert_eq!(source_fps_override("cmu_daz/60_01.bvh"), Some(60.0));
        assert_eq!(source_fps_override("cmu_daz/94_04.bvh"), None);
        assert_eq!(source_fps_override("cmu_jump/88_06.txt"), Some(15.0));
        assert_eq!(source_fps_override("cmu_jump/02_01.txt"), None);
        assert_eq!(source_fps_override("elsewhere/60_01.bvh"), None);
    }

    #[test]
    fn the_repository_split_names_only_permissive_sources() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/train/split.toml");
        let clips = Split::read(&p).unwrap();
        assert!(clips.val.len() >= 20);
        for (line, c) in clips.clips().enumerate() {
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

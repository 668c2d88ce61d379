//! The local model's training set: rendered frames and their labels, one shard of `.npy` files
//! per clip and variant, readable with nothing but `numpy.load`. The format is documented in
//! `docs/dataset.md`; the essentials:
//!
//! ```text
//! DIR/dataset.json                  index: format version, seed, side, joints, shards + splits
//! DIR/<shard>/images.npy            uint8   (K, S, S)   GREY8 crops
//! DIR/<shard>/joints_px.npy         float32 (K, 15, 2)  crop pixels (u column, v row), NaN if
//!                                                       the joint does not project
//! DIR/<shard>/visibility.npy        uint8   (K, 15)     0 visible, 1 occluded by the body,
//!                                                       2 outside the image, 3 occluded by an object
//! DIR/<shard>/depth_m.npy           float32 (K, 15)     distance from the camera centre, metres
//! DIR/<shard>/joints_cam.npy        float32 (K, 15, 3)  camera frame, metres
//! DIR/<shard>/frame_index.npy       int32   (K,)        frame of the imported clip (25 fps)
//! DIR/<shard>/mixed.npy             uint8   (K,)        limbs taken from other clips (bit l
//!                                                       for mix::LIMBS[l]); only in the
//!                                                       training shards of a mixed set
//! DIR/<shard>/meta.json             written last: a shard is complete iff it exists and matches
//! ```
//!
//! **Determinism and resuming.** A shard's content depends only on (clip file name, variant,
//! seed, side, frames per clip, calibration, format version): the scene comes from
//! `(seed, clip id of the shard)` and each frame's noise from its frame index (see
//! [`super`]), whatever the number of threads. `meta.json` is written after the arrays, so an
//! interrupted shard lacks it and is rewritten on the next run; complete shards whose
//! `meta.json` matches the request are skipped.
//!
//! **Splits** are by clip, from the clip id alone (not the seed), so a clip stays in the same
//! split across seeds and variants: `u = (clip_id >> 11) / 2^53`; test if `u < test`, val if
//! `u < test + val`, else train.
use super::clip_id;
use super::mesh::BodyMesh;
use super::mix::{LimbPool, lowest_z};
use super::module::{Module, carry_motion, clip_pose_at};
use super::occluder::desk;
use super::render::{FrameLabels, Renderer};
use super::scene::Scene;
use crate::camera::Calibration;
use crate::skeleton::{NAMES, NUM_JOINTS};
use crate::tools::mocap::rig::RigidPose;
use crate::tools::mocap::{Clip, ImportOptions, import_path};
use crate::tools::npy::{self, Dtype};
use std::path::{Path, PathBuf};

/// Version of the on-disk format (bump on any change of layout or meaning).
pub const FORMAT_VERSION: u32 = 1;

/// The `body` of `meta.json` and `dataset.json` when the body is the skinned mesh.
pub const BODY_MESH_NAME: &str = "makehuman-hm08";

/// The `sensor` of `meta.json` and `dataset.json` when frames are drawn through a camera
/// module ([`super::module`]); without it the basic sensor.
pub const SENSOR_MODULE_NAME: &str = "module-v1";

/// What to write.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DatasetConfig {
    /// Seed of every random choice.
    pub seed: u64,
    /// Crop side `S`, pixels.
    pub side: u32,
    /// Frames per shard (evenly spread over the clip; all frames if the clip is shorter).
    pub frames_per_clip: usize,
    /// Renderings of each clip with different subjects, rooms and sensors.
    pub variants: u32,
    /// Rendering threads.
    pub threads: usize,
    /// Fraction of clips in the validation split.
    pub val_fraction: f64,
    /// Fraction of clips in the test split.
    pub test_fraction: f64,
    /// The camera.
    pub calib: Calibration,
    /// Fraction of the training shards' frames whose limbs are taken from other training clips
    /// ([`super::mix`]); 0 (the default) renders every frame as recorded.
    pub mix_limbs: f32,
    /// Fraction of every shard's frames (all splits: a desk is part of the scene, not an
    /// augmentation) that get a desk in front of the wearer ([`super::occluder`]); 0 (the
    /// default): none.
    pub desks: f32,
    /// Draw the body as the skinned MakeHuman mesh ([`super::mesh`]) instead of capsules.
    pub body_mesh: bool,
    /// A diagnostic (issue 17/18: is the CNN's error on upside-down bodies the body or the
    /// room?): a frame whose body is more than this many degrees from upright is rotated
    /// upright about its hips, the camera with it ([`upright`]), so that the camera sees the
    /// same body, the same labels, in a room the right way up. `None` (the default): as
    /// recorded.
    pub upright_past_deg: Option<f32>,
    /// Draw through a camera module ([`super::module`]: auto-exposure, gain-dependent noise,
    /// motion blur, rolling shutter, edge blur) sampled per shard; `false` (the default): the
    /// basic sensor.
    pub module: bool,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            seed: 0,
            side: super::render::SIDE,
            frames_per_clip: 100,
            variants: 1,
            threads: 2,
            val_fraction: 0.1,
            test_fraction: 0.1,
            calib: Calibration::default_egowholemocap(),
            mix_limbs: 0.0,
            desks: 0.0,
            body_mesh: false,
            upright_past_deg: None,
            module: false,
        }
    }
}

/// A split of the clips.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// Training.
    Train,
    /// Validation.
    Val,
    /// Test.
    Test,
}

impl Split {
    /// Its name in the files.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// The split of a clip (see the module doc).
pub fn split_of(clip_name: &str, val_fraction: f64, test_fraction: f64) -> Split {
    let u = (clip_id(clip_name) >> 11) as f64 / (1u64 << 53) as f64;
    if u < test_fraction {
        Split::Test
    } else if u < test_fraction + val_fraction {
        Split::Val
    } else {
        Split::Train
    }
}

/// The clip id of variant `variant` of a clip: the clip's id for variant 0, else mixed with the
/// variant (so `egopose render sheet` shows variant 0 of a dataset's clip).
pub fn variant_clip_id(clip_name: &str, variant: u32) -> u64 {
    clip_id(clip_name) ^ (variant as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

/// The `k` frames a shard takes of an `n`-frame clip: frame `floor((2i + 1) n / 2k)` for
/// `i < k` (evenly spread, centred), or every frame when `k >= n`.
pub fn frame_indices(n: usize, k: usize) -> Vec<usize> {
    if k >= n {
        return (0..n).collect();
    }
    (0..k).map(|i| ((2 * i + 1) * n) / (2 * k)).collect()
}

fn f32_bytes(v: impl Iterator<Item = f32>) -> Vec<u8> {
    v.flat_map(f32::to_le_bytes).collect()
}

/// The result of one shard.
#[derive(Clone, Debug, PartialEq)]
pub struct ShardInfo {
    /// Directory name below the dataset directory.
    pub dir: String,
    /// The clip's file name.
    pub clip: String,
    /// The variant.
    pub variant: u32,
    /// The split.
    pub split: Split,
    /// Frames written.
    pub frames: usize,
    /// Whether it was already complete and kept.
    pub skipped: bool,
}

/// The shard directory name of a clip's variant: the file stem with characters other than
/// ASCII letters, digits, `-` and `_` replaced by `_`, then `_v<variant>`.
pub fn shard_name(clip_name: &str, variant: u32) -> String {
    let base = clip_name.rsplit(['/', '\\']).next().unwrap_or(clip_name);
    let stem = base.rsplit_once('.').map(|(s, _)| s).unwrap_or(base);
    let clean: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{clean}_v{variant}")
}

fn base_name(name: &str) -> &str {
    name.rsplit(['/', '\\']).next().unwrap_or(name)
}

/// The `meta.json` a complete shard of this request has.
fn meta_json(
    clip: &Clip,
    variant: u32,
    cfg: &DatasetConfig,
    split: Split,
    frames: usize,
    pool: Option<&LimbPool>,
) -> serde_json::Value {
    let p = cfg.calib.params();
    let mut meta = serde_json::json!({
        "format_version": FORMAT_VERSION,
        "clip": base_name(&clip.name),
        "clip_id": format!("{:016x}", variant_clip_id(&clip.name, variant)),
        "variant": variant,
        "seed": cfg.seed,
        "side": cfg.side,
        "frames_per_clip": cfg.frames_per_clip,
        "frames": frames,
        "clip_frames": clip.frames.len(),
        "fps": clip.fps,
        "split": split.name(),
        "calibration": {
            "width": p.width,
            "height": p.height,
            "centre": p.centre,
            "image_circle_radius": p.image_circle_radius,
        },
    });
    // Only a mixed shard names the mix, so unmixed shards of a mixed set match (and are kept
    // from) a set made without it.
    if let Some(pool) = pool {
        meta["mix_limbs"] = serde_json::json!(cfg.mix_limbs);
        meta["mix_pool"] = serde_json::json!(format!("{:016x}", pool.fingerprint()));
    }
    // Likewise: a set without desks keeps the meta (and the shards) of one made before them.
    if cfg.desks > 0.0 {
        meta["desks"] = serde_json::json!(cfg.desks);
    }
    // And a capsule body is the default that older metas do not name.
    if cfg.body_mesh {
        meta["body"] = serde_json::json!(BODY_MESH_NAME);
    }
    if let Some(deg) = cfg.upright_past_deg {
        meta["upright_past_deg"] = serde_json::json!(deg);
    }
    if cfg.module {
        let m = Module::sample(cfg.seed, variant_clip_id(&clip.name, variant));
        meta["sensor"] = serde_json::json!(SENSOR_MODULE_NAME);
        meta["module"] = m.settings_json();
    }
    meta
}

/// The body's tilt from upright (degrees): the hip-to-neck vector of world joints `j` (z up)
/// against up; 0 standing, 90 lying, 180 upside down (as `models/train/tilt_labels.py`).
pub fn tilt_deg(j: &[[f32; 3]; NUM_JOINTS]) -> f64 {
    let (neck, hips) = body_axis(j);
    tilt_of(neck - hips)
}

/// The angle (degrees) between `up` (not necessarily unit) and world up.
fn tilt_of(up: glam::DVec3) -> f64 {
    (up.z / up.length()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The neck and the hips' centre, world frame (f64).
fn body_axis(j: &[[f32; 3]; NUM_JOINTS]) -> (glam::DVec3, glam::DVec3) {
    use crate::skeleton::Joint;
    let p = |k: Joint| glam::Vec3::from(j[k as usize]).as_dvec3();
    (p(Joint::Neck), (p(Joint::RHip) + p(Joint::LHip)) / 2.0)
}

/// A frame's body and camera rotated together about the hips' centre so that the hip-to-neck
/// vector points up (the shortest rotation), then moved vertically so that the lowest joint is
/// as high as before, as limb mixing does (hands on the floor become feet on it; a body in the
/// air stays in the air). The camera-frame joints are unchanged (to rounding): only the world
/// around the body, the room, the floor and the light, turns. `None` when the body is within
/// `past_deg` of upright, or its hip-to-neck vector is degenerate.
pub fn upright(
    j: &[[f32; 3]; NUM_JOINTS],
    cam: &RigidPose,
    past_deg: f32,
) -> Option<([[f32; 3]; NUM_JOINTS], RigidPose)> {
    use glam::{DQuat, DVec3, Vec3};
    let (neck, hips) = body_axis(j);
    let axis = (neck - hips).try_normalize()?;
    if tilt_of(neck - hips) <= past_deg as f64 {
        return None;
    }
    // from_rotation_arc handles the antiparallel case (a body exactly upside down).
    let r = DQuat::from_rotation_arc(axis, DVec3::Z);
    let turn = |p: DVec3| hips + r * (p - hips);
    let before = j.map(Vec3::from);
    let turned = before.map(|p| turn(p.as_dvec3()).as_vec3());
    let lift = lowest_z(&before) - lowest_z(&turned);
    let cam = RigidPose {
        rotation: (r * cam.rotation).normalize(),
        translation: turn(cam.translation) + DVec3::Z * lift as f64,
    };
    Some((turned.map(|p| [p.x, p.y, p.z + lift]), cam))
}

/// Renders and writes one shard of `clip` (variant `variant`) under `out`, unless a complete
/// shard of the same request is there. With `pool`, a `cfg.mix_limbs` share of its frames take
/// limbs from the pool's clips ([`super::mix`]). `on_frame` is called once per frame rendered
/// (from the rendering threads).
pub fn write_shard(
    out: &Path,
    clip: &Clip,
    variant: u32,
    cfg: &DatasetConfig,
    pool: Option<&LimbPool>,
    on_frame: &(dyn Fn() + Sync),
) -> anyhow::Result<ShardInfo> {
    use anyhow::Context;
    let dir_name = shard_name(&clip.name, variant);
    let dir = out.join(&dir_name);
    let split = split_of(base_name(&clip.name), cfg.val_fraction, cfg.test_fraction);
    let idx = frame_indices(clip.frames.len(), cfg.frames_per_clip);
    let pool = pool.filter(|_| cfg.mix_limbs > 0.0);
    let meta = meta_json(clip, variant, cfg, split, idx.len(), pool);
    let meta_path = dir.join("meta.json");
    let info = ShardInfo {
        dir: dir_name,
        clip: base_name(&clip.name).to_string(),
        variant,
        split,
        frames: idx.len(),
        skipped: false,
    };
    if let Ok(text) = std::fs::read_to_string(&meta_path)
        && serde_json::from_str::<serde_json::Value>(&text)
            .ok()
            .as_ref()
            == Some(&meta)
    {
        return Ok(ShardInfo {
            skipped: true,
            ..info
        });
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // An earlier, different or interrupted shard: its meta goes first.
    let _ = std::fs::remove_file(&meta_path);
    let scene = Scene::for_clip(cfg.seed, clip, variant);
    let s2 = (cfg.side * cfg.side) as usize;
    let k = idx.len();
    let mut images = vec![0u8; k * s2];
    let mut labels: Vec<Option<FrameLabels>> = vec![None; k];
    let mut mixed = vec![0u8; k];
    let mut exposures = vec![[0.0f32; 2]; k];
    let module = cfg
        .module
        .then(|| Module::sample(cfg.seed, variant_clip_id(&clip.name, variant)));
    let shard_clip = variant_clip_id(&clip.name, variant);
    let threads = cfg.threads.clamp(1, 64);
    let per = k.div_ceil(threads).max(1);
    let mut proto = Renderer::new(&cfg.calib, cfg.side);
    if cfg.body_mesh {
        proto = proto.with_mesh(BodyMesh::shared()?);
    }
    std::thread::scope(|sc| -> anyhow::Result<()> {
        let mut handles = Vec::new();
        for ((((img_chunk, lab_chunk), mix_chunk), exp_chunk), idx_chunk) in images
            .chunks_mut(per * s2)
            .zip(labels.chunks_mut(per))
            .zip(mixed.chunks_mut(per))
            .zip(exposures.chunks_mut(per))
            .zip(idx.chunks(per))
        {
            let mut r = proto.clone();
            let scene = &scene;
            handles.push(sc.spawn(move || -> anyhow::Result<()> {
                for ((((img, lab), mix), exp), &f) in img_chunk
                    .chunks_mut(s2)
                    .zip(lab_chunk.iter_mut())
                    .zip(mix_chunk.iter_mut())
                    .zip(exp_chunk.iter_mut())
                    .zip(idx_chunk)
                {
                    let fr = &clip.frames[f];
                    let (mut joints, mut cam) = (fr.joints_world, fr.t_world_cam);
                    if let Some((j, c)) =
                        cfg.upright_past_deg.and_then(|d| upright(&joints, &cam, d))
                    {
                        (joints, cam) = (j, c);
                    }
                    if let Some(m) = pool.and_then(|p| {
                        p.mix(
                            &joints,
                            &clip.name,
                            cfg.seed,
                            shard_clip,
                            f as u64,
                            cfg.mix_limbs,
                        )
                    }) {
                        joints = m.joints_world;
                        cam.translation.z += m.lift_m as f64;
                        *mix = m.limbs;
                    }
                    let mut with_desk;
                    let mut scene = scene;
                    if let Some(d) = desk(
                        &joints,
                        cam.translation.z as f32,
                        cfg.seed,
                        shard_clip,
                        f as u64,
                        cfg.desks,
                    ) {
                        with_desk = *scene;
                        let room = &mut with_desk.room;
                        room.boxes[room.num_boxes] = d;
                        room.num_boxes += 1;
                        scene = &with_desk;
                    }
                    let l = if let Some(m) = &module {
                        // The recorded motion around the frame, carried onto its (perhaps
                        // mixed or turned) pose.
                        let (raw_j, raw_c) = (fr.joints_world, fr.t_world_cam);
                        let mut pose_at = |dt: f32| {
                            if dt == 0.0 {
                                return (joints, cam);
                            }
                            let (jd, cd) = clip_pose_at(clip, f, dt);
                            carry_motion(&joints, &cam, &raw_j, &raw_c, &jd, &cd)
                        };
                        let (l, e) = r
                            .render_module(scene, m, &mut pose_at, f as u64, img)
                            .with_context(|| format!("{}: frame {f}", clip.name))?;
                        *exp = [e.exposure_s, e.gain];
                        l
                    } else {
                        r.render(scene, &joints, &cam, f as u64, img)
                            .with_context(|| format!("{}: frame {f}", clip.name))?
                    };
                    *lab = Some(l);
                    on_frame();
                }
                Ok(())
            }));
        }
        for h in handles {
            h.join()
                .map_err(|_| anyhow::anyhow!("a rendering thread panicked"))??;
        }
        Ok(())
    })?;
    let labels: Vec<FrameLabels> = labels.into_iter().map(|l| l.expect("rendered")).collect();
    let w = |name: &str, dtype: Dtype, shape: &[usize], data: &[u8]| {
        npy::write(&dir.join(name), dtype, shape, data)
    };
    let (s, j) = (cfg.side as usize, NUM_JOINTS);
    w("images.npy", Dtype::U8, &[k, s, s], &images)?;
    w(
        "joints_px.npy",
        Dtype::F32,
        &[k, j, 2],
        &f32_bytes(
            labels
                .iter()
                .flat_map(|l| l.joints_px.into_iter().flatten()),
        ),
    )?;
    let vis: Vec<u8> = labels
        .iter()
        .flat_map(|l| l.visibility.map(|v| v.code()))
        .collect();
    w("visibility.npy", Dtype::U8, &[k, j], &vis)?;
    w(
        "depth_m.npy",
        Dtype::F32,
        &[k, j],
        &f32_bytes(labels.iter().flat_map(|l| l.depth_m)),
    )?;
    w(
        "joints_cam.npy",
        Dtype::F32,
        &[k, j, 3],
        &f32_bytes(
            labels
                .iter()
                .flat_map(|l| l.joints_cam.into_iter().flatten()),
        ),
    )?;
    let fi: Vec<u8> = idx.iter().flat_map(|&f| (f as i32).to_le_bytes()).collect();
    w("frame_index.npy", Dtype::I32, &[k], &fi)?;
    if pool.is_some() {
        w("mixed.npy", Dtype::U8, &[k], &mixed)?;
    }
    if module.is_some() {
        w(
            "exposure.npy",
            Dtype::F32,
            &[k, 2],
            &f32_bytes(exposures.iter().flatten().copied()),
        )?;
    } else {
        // A module shard rewritten without it.
        let _ = std::fs::remove_file(dir.join("exposure.npy"));
    }
    let tmp = dir.join("meta.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&meta)? + "\n")
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &meta_path)
        .with_context(|| format!("renaming {} to meta.json", tmp.display()))?;
    Ok(info)
}

/// Imports each clip, writes its `variants` shards, then `dataset.json`. `on_frame` is called
/// per frame rendered; `on_clip` once a clip is imported, with its name and the number of
/// frames its shards will hold (for a progress bar).
///
/// With `cfg.mix_limbs > 0`, the training shards' frames may take limbs from the frames of
/// the *donor* clips: those in the training split that `held_out` (file names, e.g. the clips
/// of `models/train/split.toml`) does not name. Val, test and held-out shards are never mixed.
pub fn write_dataset(
    clips: &[PathBuf],
    out: &Path,
    cfg: &DatasetConfig,
    held_out: &[String],
    on_clip: &mut dyn FnMut(&str, usize),
    on_frame: &(dyn Fn() + Sync),
) -> anyhow::Result<Vec<ShardInfo>> {
    use anyhow::Context;
    if cfg.frames_per_clip == 0 {
        anyhow::bail!("frames per clip must be at least 1");
    }
    if cfg.variants == 0 {
        anyhow::bail!("variants must be at least 1");
    }
    if !(cfg.val_fraction >= 0.0 && cfg.test_fraction >= 0.0)
        || cfg.val_fraction + cfg.test_fraction > 1.0
    {
        anyhow::bail!(
            "val fraction {} and test fraction {} must be non-negative and sum to at most 1",
            cfg.val_fraction,
            cfg.test_fraction
        );
    }
    if !(0.0..=1.0).contains(&cfg.mix_limbs) {
        anyhow::bail!(
            "mix-limbs fraction {} must be between 0 and 1",
            cfg.mix_limbs
        );
    }
    if let Some(d) = cfg.upright_past_deg
        && !(0.0..=180.0).contains(&d)
    {
        anyhow::bail!("--upright-past {d} must be an angle between 0 and 180 degrees");
    }
    if !(0.0..=1.0).contains(&cfg.desks) {
        anyhow::bail!("desks fraction {} must be between 0 and 1", cfg.desks);
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut shards = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let import = |path: &PathBuf| -> anyhow::Result<Clip> {
        import_path(path, &ImportOptions::default()).map_err(|e| anyhow::anyhow!("{e}"))
    };
    let mixing = cfg.mix_limbs > 0.0;
    // Mixing needs every donor before the first shard; otherwise clips are imported one at a
    // time, so memory holds one clip.
    let all: Vec<Clip> = if mixing {
        clips.iter().map(import).collect::<anyhow::Result<_>>()?
    } else {
        Vec::new()
    };
    let trains = |c: &Clip| {
        let base = base_name(&c.name);
        split_of(base, cfg.val_fraction, cfg.test_fraction) == Split::Train
            && !held_out.iter().any(|h| base_name(h) == base)
    };
    let frames_of: Vec<Vec<[[f32; 3]; NUM_JOINTS]>> = all
        .iter()
        .map(|c| c.frames.iter().map(|f| f.joints_world).collect())
        .collect();
    let pool = LimbPool::new(
        all.iter()
            .zip(&frames_of)
            .filter(|(c, _)| trains(c))
            .map(|(c, f)| (base_name(&c.name), f.as_slice())),
    );
    if mixing && pool.is_empty() {
        anyhow::bail!(
            "mix-limbs: no training clip to take limbs from (all are val, test or held out)"
        );
    }
    for (i, path) in clips.iter().enumerate() {
        let owned;
        let clip = if mixing {
            &all[i]
        } else {
            owned = import(path)?;
            &owned
        };
        if !seen.insert(shard_name(&clip.name, 0)) {
            anyhow::bail!(
                "{}: another clip has the same file name; shards are named by it",
                path.display()
            );
        }
        let k = frame_indices(clip.frames.len(), cfg.frames_per_clip).len();
        on_clip(&clip.name, k * cfg.variants as usize);
        let shard_pool = (mixing && trains(clip)).then_some(&pool);
        for v in 0..cfg.variants {
            shards.push(write_shard(out, clip, v, cfg, shard_pool, on_frame)?);
        }
    }
    let mut index = serde_json::json!({
        "format_version": FORMAT_VERSION,
        "seed": cfg.seed,
        "side": cfg.side,
        "frames_per_clip": cfg.frames_per_clip,
        "variants": cfg.variants,
        "joints": NAMES,
        "visibility_codes": {"0": "visible", "1": "occluded_by_body", "2": "outside_image", "3": "occluded_by_object"},
        "shards": shards.iter().map(|s| serde_json::json!({
            "dir": s.dir, "clip": s.clip, "variant": s.variant, "split": s.split.name(), "frames": s.frames,
        })).collect::<Vec<_>>(),
    });
    if mixing {
        index["mix_limbs"] = serde_json::json!({
            "fraction": cfg.mix_limbs,
            "donor_clips": pool.clips(),
            "donor_frames": pool.len(),
            "pool": format!("{:016x}", pool.fingerprint()),
        });
    }
    if cfg.body_mesh {
        index["body"] = serde_json::json!(BODY_MESH_NAME);
    }
    if cfg.module {
        index["sensor"] = serde_json::json!(SENSOR_MODULE_NAME);
    }
    if cfg.desks > 0.0 {
        index["desks"] = serde_json::json!({"fraction": cfg.desks});
    }
    let p = out.join("dataset.json");
    std::fs::write(&p, serde_json::to_string_pretty(&index)? + "\n")
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(shards)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upright_turns_the_world_not_the_body_the_camera_sees() {
        use glam::{DQuat, DVec3, Vec3};
        // A standing body (mean3D-like proportions) and a camera at its head, then the same
        // turned 160 deg about a horizontal axis through the feet: a handstand-like frame.
        let mut stand = [[0.0f32; 3]; NUM_JOINTS];
        for (k, p) in stand.iter_mut().enumerate() {
            let side = if k < 7 { (k % 3) as f32 * 0.1 } else { -0.1 };
            *p = [side, 0.05 * (k % 2) as f32, 1.5 - 0.1 * k as f32];
        }
        let cam = RigidPose {
            rotation: DQuat::from_rotation_x(2.8),
            translation: DVec3::new(0.0, 0.1, 1.7),
        };
        let flip = DQuat::from_rotation_y(160f64.to_radians());
        let turn = |p: DVec3| flip * p + DVec3::new(0.0, 0.0, 1.8);
        let hand = stand.map(|p| turn(Vec3::from(p).as_dvec3()).as_vec3().to_array());
        let hand_cam = RigidPose {
            rotation: flip * cam.rotation,
            translation: turn(cam.translation),
        };
        let t = tilt_deg(&hand);
        assert!(t > 150.0 && tilt_deg(&stand) < 20.0, "{t}");
        assert!(upright(&hand, &hand_cam, t as f32 + 1.0).is_none());
        assert!(upright(&stand, &cam, 20.0).is_none());

        let (j, c) = upright(&hand, &hand_cam, 90.0).unwrap();
        assert!(tilt_deg(&j) < 0.01, "{}", tilt_deg(&j));
        // The camera sees the same body.
        let inv = (c.inverse(), hand_cam.inverse());
        for (a, b) in j.iter().zip(&hand) {
            let (pa, pb) = (
                inv.0.apply(Vec3::from(*a).as_dvec3()),
                inv.1.apply(Vec3::from(*b).as_dvec3()),
            );
            assert!((pa - pb).length() < 1e-5, "{pa} {pb}");
        }
        // The lowest joint stays as high as it was.
        let low = |js: &[[f32; 3]; NUM_JOINTS]| js.iter().map(|p| p[2]).fold(f32::MAX, f32::min);
        assert!((low(&j) - low(&hand)).abs() < 1e-5);
    }

    #[test]
    fn frame_indices_spread_and_cover() {
        assert_eq!(frame_indices(10, 5), vec![1, 3, 5, 7, 9]);
        assert_eq!(frame_indices(3, 5), vec![0, 1, 2]);
        assert_eq!(frame_indices(0, 5), Vec::<usize>::new());
        assert_eq!(frame_indices(100, 1), vec![50]);
    }

    #[test]
    fn splits_follow_the_fractions_and_ignore_directories() {
        let names: Vec<String> = (0..2000).map(|i| format!("clip_{i}.bvh")).collect();
        let count = |s: Split| names.iter().filter(|n| split_of(n, 0.1, 0.2) == s).count();
        let (test, val) = (count(Split::Test), count(Split::Val));
        assert!((test as f64 / 2000.0 - 0.2).abs() < 0.03, "{test}");
        assert!((val as f64 / 2000.0 - 0.1).abs() < 0.03, "{val}");
        assert_eq!(split_of("a/b/x.bvh", 0.1, 0.2), split_of("x.bvh", 0.1, 0.2));
        assert_eq!(split_of("x.bvh", 0.0, 0.0), Split::Train);
        assert_eq!(split_of("x.bvh", 0.0, 1.0), Split::Test);
    }

    #[test]
    fn shard_names_are_safe() {
        assert_eq!(shard_name("dir/cmu 01.01.bvh", 2), "cmu_01_01_v2");
        assert_eq!(shard_name("humanoid3d_walk.txt", 0), "humanoid3d_walk_v0");
    }
}

//! The training-set writer end to end: the `.npy` shards hold exactly what the renderer
//! renders, do not depend on the thread count, are kept when complete and rewritten when the
//! request changes, and a bad clip is refused by name.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
use egopose::camera::Calibration;
use egopose::tools::mocap::{ImportOptions, import_path};
use egopose::tools::sim::dataset::{
    DatasetConfig, frame_indices, shard_name, split_of, variant_clip_id, write_dataset,
};
use egopose::tools::sim::render::Renderer;
use egopose::tools::sim::scene::{Scene, trajectory_extent};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mocap")
        .join(name)
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("egopose_ds_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The header dict and the data of a `.npy` file.
fn npy(path: &Path) -> (String, Vec<u8>) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00", "{}", path.display());
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    (
        String::from_utf8(b[10..10 + hl].to_vec()).unwrap(),
        b[10 + hl..].to_vec(),
    )
}

/// Shard `shard` of sets `a` and `b` holds the same joints, pixels and depths.
fn assert_same_geometry(a: &Path, b: &Path, shard: &str) {
    for f in ["joints_px.npy", "joints_cam.npy", "depth_m.npy"] {
        assert_eq!(
            npy(&a.join(shard).join(f)),
            npy(&b.join(shard).join(f)),
            "{shard} {f}"
        );
    }
}

/// How many of shard `shard`'s images (`s2` pixels each) differ between sets `a` and `b`.
fn changed_frames(a: &Path, b: &Path, shard: &str, s2: usize) -> usize {
    let (_, ia) = npy(&a.join(shard).join("images.npy"));
    let (_, ib) = npy(&b.join(shard).join("images.npy"));
    ia.chunks(s2)
        .zip(ib.chunks(s2))
        .filter(|(x, y)| x != y)
        .count()
}

fn run(out: &Path, cfg: &DatasetConfig, clips: &[PathBuf]) -> (Vec<bool>, usize) {
    let frames = AtomicUsize::new(0);
    let shards = write_dataset(clips, out, cfg, &[], &mut |_, _| {}, &|| {
        frames.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    (
        shards.iter().map(|s| s.skipped).collect(),
        frames.into_inner(),
    )
}

#[test]
fn shards_hold_the_rendered_frames_and_resume() {
    let side = 64u32;
    let cfg = DatasetConfig {
        seed: 11,
        side,
        frames_per_clip: 5,
        variants: 2,
        threads: 2,
        ..DatasetConfig::default()
    };
    let clips = vec![data("humanoid3d_walk.txt"), data("humanoid3d_run.txt")];
    let out = tmp("a");
    let (skipped, frames) = run(&out, &cfg, &clips);
    assert_eq!(skipped, vec![false; 4]);
    assert_eq!(frames, 20);

    // The walk's variant 1, frame by frame, against a direct rendering.
    let clip = import_path(&clips[0], &ImportOptions::default()).unwrap();
    let dir = out.join(shard_name(&clip.name, 1));
    let (h, images) = npy(&dir.join("images.npy"));
    assert!(
        h.contains("'descr': '|u1'") && h.contains("'shape': (5, 64, 64)"),
        "{h}"
    );
    let (h, px) = npy(&dir.join("joints_px.npy"));
    assert!(h.contains("'<f4'") && h.contains("(5, 15, 2)"), "{h}");
    let (_, vis) = npy(&dir.join("visibility.npy"));
    let (_, depth) = npy(&dir.join("depth_m.npy"));
    let (h, fi) = npy(&dir.join("frame_index.npy"));
    assert!(h.contains("'<i4'") && h.contains("(5,)"), "{h}");
    let (lo, hi) = trajectory_extent(clip.frames.iter().map(|f| {
        let t = f.t_world_cam.translation;
        [t.x as f32, t.y as f32, t.z as f32]
    }));
    let scene = Scene::sample(11, variant_clip_id(&clip.name, 1), lo, hi);
    let mut r = Renderer::new(&Calibration::default_egowholemocap(), side);
    let mut g = vec![0u8; (side * side) as usize];
    let s2 = g.len();
    for (k, &f) in frame_indices(clip.frames.len(), 5).iter().enumerate() {
        let fr = &clip.frames[f];
        let l = r
            .render(&scene, &fr.joints_world, &fr.t_world_cam, f as u64, &mut g)
            .unwrap();
        assert_eq!(&images[k * s2..(k + 1) * s2], &g[..], "frame {f}");
        assert_eq!(
            i32::from_le_bytes(fi[4 * k..4 * k + 4].try_into().unwrap()),
            f as i32
        );
        for j in 0..15 {
            assert_eq!(vis[15 * k + j], l.visibility[j].code());
            let at =
                |b: &[u8], o: usize| f32::from_le_bytes(b[4 * o..4 * o + 4].try_into().unwrap());
            assert_eq!(at(&depth, 15 * k + j).to_bits(), l.depth_m[j].to_bits());
            assert_eq!(
                at(&px, 30 * k + 2 * j).to_bits(),
                l.joints_px[j][0].to_bits()
            );
        }
    }
    // Variants differ.
    let (_, v0) = npy(&out.join(shard_name(&clip.name, 0)).join("images.npy"));
    assert_ne!(v0, images);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    assert_eq!(
        meta["split"],
        split_of("humanoid3d_walk.txt", 0.1, 0.1).name()
    );
    assert_eq!(meta["frames"], 5);
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(index["shards"].as_array().unwrap().len(), 4);
    assert_eq!(index["joints"][10], "r_toe");

    // Again: everything kept, nothing rendered. An interrupted shard (no meta.json) is redone.
    assert_eq!(run(&out, &cfg, &clips), (vec![true; 4], 0));
    std::fs::remove_file(dir.join("meta.json")).unwrap();
    std::fs::write(dir.join("images.npy"), b"truncated").unwrap();
    assert_eq!(run(&out, &cfg, &clips), (vec![true, false, true, true], 5));
    assert_eq!(npy(&dir.join("images.npy")).1, images);

    // Another seed rewrites all; one thread writes the same bytes as two.
    let cfg1 = DatasetConfig { threads: 1, ..cfg };
    let out1 = tmp("b");
    run(&out1, &cfg1, &clips);
    for sub in ["humanoid3d_run_v0", "humanoid3d_walk_v1"] {
        for f in ["images.npy", "joints_cam.npy", "visibility.npy"] {
            assert_eq!(
                std::fs::read(out.join(sub).join(f)).unwrap(),
                std::fs::read(out1.join(sub).join(f)).unwrap(),
                "{sub}/{f}"
            );
        }
    }
    let cfg2 = DatasetConfig { seed: 12, ..cfg };
    assert_eq!(run(&out, &cfg2, &clips), (vec![false; 4], 20));
    assert_ne!(npy(&dir.join("images.npy")).1, images);
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::remove_dir_all(&out1).unwrap();
}

#[test]
fn bad_requests_are_refused_by_name() {
    let out = tmp("c");
    let cfg = DatasetConfig {
        side: 32,
        frames_per_clip: 2,
        ..DatasetConfig::default()
    };
    let bad = data("bad/zero_frames.bvh");
    let e = write_dataset(&[bad], &out, &cfg, &[], &mut |_, _| {}, &|| {}).unwrap_err();
    assert!(format!("{e:#}").contains("zero_frames.bvh"), "{e:#}");
    let missing = data("no_such_clip.bvh");
    let e = write_dataset(&[missing], &out, &cfg, &[], &mut |_, _| {}, &|| {}).unwrap_err();
    assert!(format!("{e:#}").contains("no_such_clip.bvh"), "{e:#}");
    let walk = data("humanoid3d_walk.txt");
    let e = write_dataset(
        &[walk.clone(), walk],
        &out,
        &cfg,
        &[],
        &mut |_, _| {},
        &|| {},
    )
    .unwrap_err();
    assert!(format!("{e:#}").contains("same file name"), "{e:#}");
    let zero = DatasetConfig {
        frames_per_clip: 0,
        ..cfg
    };
    assert!(write_dataset(&[], &out, &zero, &[], &mut |_, _| {}, &|| {}).is_err());
    let _ = std::fs::remove_dir_all(&out);
}

/// The `f32` values of a `.npy` file's data.
fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn mixed_limbs_keep_the_body_and_spare_held_out_clips() {
    use egopose::skeleton::BONES;
    let clips = vec![
        data("humanoid3d_walk.txt"),
        data("humanoid3d_run.txt"),
        data("cmu_135_03_daz_3s.bvh"),
        data("cmu_001_01_cc3_10s.bvh"),
    ];
    let held_out = vec!["cmu_daz/cmu_135_03_daz_3s.bvh".to_string()];
    let plain = DatasetConfig {
        seed: 5,
        side: 48,
        frames_per_clip: 6,
        variants: 1,
        val_fraction: 0.0,
        test_fraction: 0.0,
        ..DatasetConfig::default()
    };
    let mixed_cfg = DatasetConfig {
        mix_limbs: 1.0,
        ..plain
    };
    let (a, b) = (tmp("mix_plain"), tmp("mix"));
    let nothing = &mut |_: &str, _: usize| {};
    write_dataset(&clips, &a, &plain, &[], nothing, &|| {}).unwrap();
    write_dataset(&clips, &b, &mixed_cfg, &held_out, nothing, &|| {}).unwrap();
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(index["mix_limbs"]["donor_clips"], 3, "{index}");

    // The held-out clip's shard is the plain one, byte for byte, and says nothing of a mix.
    let ho = "cmu_135_03_daz_3s_v0";
    assert_eq!(
        std::fs::read(a.join(ho).join("images.npy")).unwrap(),
        std::fs::read(b.join(ho).join("images.npy")).unwrap()
    );
    assert!(!b.join(ho).join("mixed.npy").exists());

    let (mut frames, mut mixed_frames, mut moved) = (0, 0, 0);
    for shard in [
        "humanoid3d_walk_v0",
        "humanoid3d_run_v0",
        "cmu_001_01_cc3_10s_v0",
    ] {
        let (_, mask) = npy(&b.join(shard).join("mixed.npy"));
        let pj = f32s(&npy(&a.join(shard).join("joints_cam.npy")).1);
        let mj = f32s(&npy(&b.join(shard).join("joints_cam.npy")).1);
        for (k, &m) in mask.iter().enumerate() {
            frames += 1;
            let p = |v: &[f32], j: usize| glam::Vec3::from_slice(&v[45 * k + 3 * j..][..3]);
            // Every bone keeps the recorded body's length; the neck and the shoulders, which
            // never move, stay where the camera saw them (the camera rides with the body).
            for &(pa, ch) in BONES.iter() {
                let (lp, lm) = (
                    (p(&pj, ch) - p(&pj, pa)).length(),
                    (p(&mj, ch) - p(&mj, pa)).length(),
                );
                assert!(
                    (lp - lm).abs() < 1e-4,
                    "{shard} frame {k} bone {pa}-{ch}: {lp} vs {lm}"
                );
            }
            for j in [0, 1, 4, 7, 11] {
                assert!(
                    (p(&pj, j) - p(&mj, j)).length() < 1e-4,
                    "{shard} frame {k} joint {j}"
                );
            }
            if m != 0 {
                mixed_frames += 1;
                // A limb that came from a donor has moved (this rig's donors are other clips).
                let limb_tip = [3, 6, 10, 14];
                if (0..4).any(|l| {
                    m & (1 << l) != 0 && (p(&pj, limb_tip[l]) - p(&mj, limb_tip[l])).length() > 0.02
                }) {
                    moved += 1;
                }
            } else {
                assert_eq!(pj[45 * k..45 * k + 45], mj[45 * k..45 * k + 45]);
            }
        }
    }
    assert!(
        mixed_frames * 10 >= frames * 8,
        "{mixed_frames} of {frames} mixed at fraction 1"
    );
    assert!(
        moved * 10 >= mixed_frames * 8,
        "{moved} of {mixed_frames} moved a limb"
    );

    // A rerun keeps every shard; a mix fraction that differs rewrites the mixed ones only.
    let (skipped, _) = {
        let shards = write_dataset(&clips, &b, &mixed_cfg, &held_out, nothing, &|| {}).unwrap();
        (shards.iter().map(|s| s.skipped).collect::<Vec<_>>(), 0)
    };
    assert_eq!(skipped, vec![true; 4]);
    let half = DatasetConfig {
        mix_limbs: 0.5,
        ..mixed_cfg
    };
    let shards = write_dataset(&clips, &b, &half, &held_out, nothing, &|| {}).unwrap();
    assert_eq!(
        shards.iter().map(|s| s.skipped).collect::<Vec<_>>(),
        vec![false, false, true, false]
    );
    // A fraction outside [0, 1] is refused by name.
    let bad = DatasetConfig {
        mix_limbs: 1.5,
        ..plain
    };
    let e = write_dataset(&clips, &b, &bad, &held_out, nothing, &|| {}).unwrap_err();
    assert!(format!("{e:#}").contains("mix-limbs"), "{e:#}");
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}

#[test]
fn desks_hide_joints_without_moving_the_body() {
    let clips = vec![
        data("humanoid3d_walk.txt"),
        data("cmu_135_03_daz_3s.bvh"),
        data("cmu_001_01_cc3_10s.bvh"),
    ];
    let plain = DatasetConfig {
        seed: 3,
        side: 64,
        frames_per_clip: 8,
        variants: 1,
        val_fraction: 0.0,
        test_fraction: 0.0,
        ..DatasetConfig::default()
    };
    let desk_cfg = DatasetConfig {
        desks: 1.0,
        ..plain
    };
    let (a, b) = (tmp("desk_plain"), tmp("desk"));
    run(&a, &plain, &clips);
    run(&b, &desk_cfg, &clips);
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(index["desks"]["fraction"], 1.0, "{index}");
    let (mut behind, mut changed_images) = (0, 0);
    for shard in [
        "humanoid3d_walk_v0",
        "cmu_135_03_daz_3s_v0",
        "cmu_001_01_cc3_10s_v0",
    ] {
        let meta: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(b.join(shard).join("meta.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(meta["desks"], 1.0);
        // The body and its labels are the plain set's: a desk is scenery.
        assert_same_geometry(&a, &b, shard);
        let (_, vp) = npy(&a.join(shard).join("visibility.npy"));
        let (_, vd) = npy(&b.join(shard).join("visibility.npy"));
        assert!(!vp.contains(&3), "{shard}: the plain rooms hide no joint");
        for (p, d) in vp.iter().zip(&vd) {
            // Only a joint the plain frame showed can go behind the desk; hidden by the body
            // and outside the image stay as they were.
            match (p, d) {
                (0, 3) => behind += 1,
                (p, d) => assert_eq!(p, d, "{shard}"),
            }
        }
        changed_images += changed_frames(&a, &b, shard, 64 * 64);
    }
    assert!(behind >= 10, "{behind} joints behind a desk");
    assert!(
        changed_images >= 20,
        "{changed_images} of 24 frames show a desk"
    );

    // A rerun keeps every shard; no desks is the plain request again, so all are rewritten.
    let (skipped, _) = run(&b, &desk_cfg, &clips);
    assert_eq!(skipped, vec![true; 3]);
    let (skipped, _) = run(&b, &plain, &clips);
    assert_eq!(skipped, vec![false; 3]);
    assert_eq!(
        npy(&a.join("humanoid3d_walk_v0").join("images.npy")),
        npy(&b.join("humanoid3d_walk_v0").join("images.npy"))
    );
    let bad = DatasetConfig {
        desks: -0.1,
        ..plain
    };
    let e = write_dataset(&clips, &b, &bad, &[], &mut |_, _| {}, &|| {}).unwrap_err();
    assert!(format!("{e:#}").contains("desks"), "{e:#}");
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}

/// Two small sets of the same two clips, 6 frames each at 64 px: the plain request in the
/// first directory, the plain request changed by `change` in the second; with the second's
/// `dataset.json`, after checking that the plain index names neither a body nor a sensor.
fn plain_and_other(tag: &str, change: impl Fn(&mut DatasetConfig)) -> TwoSets {
    let clips = vec![data("humanoid3d_walk.txt"), data("cmu_135_03_daz_3s.bvh")];
    let plain = DatasetConfig {
        seed: 5,
        side: 64,
        frames_per_clip: 6,
        variants: 1,
        val_fraction: 0.0,
        test_fraction: 0.0,
        ..DatasetConfig::default()
    };
    let mut other = plain;
    change(&mut other);
    let (a, b) = (tmp(&format!("{tag}_plain")), tmp(tag));
    run(&a, &plain, &clips);
    run(&b, &other, &clips);
    let read = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("dataset.json")).unwrap()).unwrap()
    };
    let plain_index = read(&a);
    assert!(
        plain_index.get("body").is_none() && plain_index.get("sensor").is_none(),
        "{plain_index}"
    );
    let index = read(&b);
    (clips, plain, a, b, index)
}

/// What [`plain_and_other`] made: the clips, the plain request, the two directories and the
/// second set's index.
type TwoSets = (
    Vec<PathBuf>,
    DatasetConfig,
    PathBuf,
    PathBuf,
    serde_json::Value,
);

/// `body_mesh` (`render dataset --body mesh`): the shards say so and hold the skinned body's
/// images with the plain set's geometry (the same joints, pixels and depths; visibility from the
/// mesh), a rerun keeps them, and capsules again rewrite them to the plain bytes.
#[test]
fn the_mesh_body_is_recorded_and_its_shards_resume() {
    let (clips, plain, a, b, index) = plain_and_other("mesh", |c| c.body_mesh = true);
    let mesh = DatasetConfig {
        body_mesh: true,
        ..plain
    };
    assert_eq!(index["body"], "makehuman-hm08", "{index}");
    let mut changed = 0;
    for shard in ["humanoid3d_walk_v0", "cmu_135_03_daz_3s_v0"] {
        let meta: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(b.join(shard).join("meta.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(meta["body"], "makehuman-hm08");
        assert_same_geometry(&a, &b, shard);
        changed += changed_frames(&a, &b, shard, 64 * 64);
    }
    assert_eq!(changed, 12, "every frame shows the mesh");
    let (skipped, _) = run(&b, &mesh, &clips);
    assert_eq!(skipped, vec![true; 2]);
    let (skipped, _) = run(&b, &plain, &clips);
    assert_eq!(skipped, vec![false; 2]);
    assert_eq!(
        npy(&a.join("humanoid3d_walk_v0").join("images.npy")),
        npy(&b.join("humanoid3d_walk_v0").join("images.npy"))
    );
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}

/// `module` (`render dataset --sensor module`): the shards say so, record each frame's
/// exposure and gain, hold the plain set's labels (visibility included: the module changes the
/// image, not what it shows) with different images, and resume like any other request.
#[test]
fn the_camera_module_keeps_the_labels_and_records_the_exposure() {
    let (clips, plain, a, b, index) = plain_and_other("module", |c| c.module = true);
    let module = DatasetConfig {
        module: true,
        ..plain
    };
    assert_eq!(index["sensor"], "module-v1", "{index}");
    let mut changed = 0;
    for shard in ["humanoid3d_walk_v0", "cmu_135_03_daz_3s_v0"] {
        let meta: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(b.join(shard).join("meta.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(meta["sensor"], "module-v1");
        assert!(
            meta["module"]["readout_s"].as_f64().unwrap() >= 0.0,
            "{meta}"
        );
        assert_same_geometry(&a, &b, shard);
        assert_eq!(
            npy(&a.join(shard).join("visibility.npy")),
            npy(&b.join(shard).join("visibility.npy")),
            "{shard}"
        );
        assert!(!a.join(shard).join("exposure.npy").exists());
        let (header, e) = npy(&b.join(shard).join("exposure.npy"));
        assert!(header.contains("(6, 2)"), "{header}");
        for fr in e.chunks(8) {
            let exposure = f32::from_le_bytes(fr[0..4].try_into().unwrap());
            let gain = f32::from_le_bytes(fr[4..8].try_into().unwrap());
            let max_e = meta["module"]["max_exposure_s"].as_f64().unwrap() as f32;
            let max_g = meta["module"]["max_gain"].as_f64().unwrap() as f32;
            assert!(exposure > 0.0 && exposure <= max_e, "{exposure} s");
            assert!((1.0..=max_g).contains(&gain), "gain {gain}");
        }
        changed += changed_frames(&a, &b, shard, 64 * 64);
    }
    assert_eq!(changed, 12, "every frame goes through the module");
    let (skipped, _) = run(&b, &module, &clips);
    assert_eq!(skipped, vec![true; 2]);
    let (skipped, _) = run(&b, &plain, &clips);
    assert_eq!(skipped, vec![false; 2]);
    assert!(!b.join("cmu_135_03_daz_3s_v0/exposure.npy").exists());
    assert_eq!(
        npy(&a.join("cmu_135_03_daz_3s_v0").join("images.npy")),
        npy(&b.join("cmu_135_03_daz_3s_v0").join("images.npy"))
    );
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}

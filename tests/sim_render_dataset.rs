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

fn run(out: &Path, cfg: &DatasetConfig, clips: &[PathBuf]) -> (Vec<bool>, usize) {
    let frames = AtomicUsize::new(0);
    let shards = write_dataset(clips, out, cfg, &mut |_, _| {}, &|| {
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
    let e = write_dataset(&[bad], &out, &cfg, &mut |_, _| {}, &|| {}).unwrap_err();
    assert!(format!("{e:#}").contains("zero_frames.bvh"), "{e:#}");
    let missing = data("no_such_clip.bvh");
    let e = write_dataset(&[missing], &out, &cfg, &mut |_, _| {}, &|| {}).unwrap_err();
    assert!(format!("{e:#}").contains("no_such_clip.bvh"), "{e:#}");
    let walk = data("humanoid3d_walk.txt");
    let e = write_dataset(&[walk.clone(), walk], &out, &cfg, &mut |_, _| {}, &|| {}).unwrap_err();
    assert!(format!("{e:#}").contains("same file name"), "{e:#}");
    let zero = DatasetConfig {
        frames_per_clip: 0,
        ..cfg
    };
    assert!(write_dataset(&[], &out, &zero, &mut |_, _| {}, &|| {}).is_err());
    let _ = std::fs::remove_dir_all(&out);
}

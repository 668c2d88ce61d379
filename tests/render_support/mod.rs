//! Helpers shared by the renderer's tests: the bundled clips, their scenes, and a frame rendered
//! with its id and depth buffers.
#![allow(dead_code)] // each test binary uses a subset

use egopose::tools::mocap::{Clip, ImportOptions, import_path};
use egopose::tools::sim::clip_id;
use egopose::tools::sim::render::{Aux, FrameLabels, Renderer, SIDE};
use egopose::tools::sim::scene::{Scene, trajectory_extent};
use std::path::Path;

/// Crop side and pixel count of the renders.
pub const S: usize = SIDE as usize;
pub const N: usize = S * S;

/// `tests/data/mocap/<name>`, imported.
pub fn clip(name: &str) -> Clip {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mocap")
        .join(name);
    import_path(&p, &ImportOptions::default()).unwrap()
}

/// The scene of (seed, clip) around the clip's camera trajectory.
pub fn scene_for(c: &Clip, seed: u64) -> Scene {
    let (lo, hi) = trajectory_extent(c.frames.iter().map(|f| {
        let t = f.t_world_cam.translation;
        [t.x as f32, t.y as f32, t.z as f32]
    }));
    Scene::sample(seed, clip_id(&c.name), lo, hi)
}

/// A rendered frame with its buffers.
pub struct Frame {
    pub grey: Vec<u8>,
    pub ids: Vec<u8>,
    pub depth: Vec<f32>,
    pub labels: FrameLabels,
}

/// Renders frame `f` of `c` with all buffers.
pub fn render(r: &mut Renderer, scene: &Scene, c: &Clip, f: usize) -> Frame {
    let (mut grey, mut ids, mut depth) = (vec![0u8; N], vec![0u8; N], vec![0f32; N]);
    let fr = &c.frames[f];
    let labels = r
        .render_aux(
            scene,
            &fr.joints_world,
            &fr.t_world_cam,
            f as u64,
            &mut grey,
            Aux {
                ids: Some(&mut ids),
                depth_m: Some(&mut depth),
            },
        )
        .unwrap();
    Frame {
        grey,
        ids,
        depth,
        labels,
    }
}

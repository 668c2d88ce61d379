//! Renderer throughput at the model's input size (256 x 256), on a real clip (CMU 01_01, the
//! cgspeed BVH in tests/data), with the seed-0 scene: one thread rendering frames in turn, and
//! two threads each with its own renderer (frame-level parallelism, as the dataset writer does).
//! Run: `cargo bench --bench render`; frames/s = 1 / (time per frame) for one thread, and
//! 2 * 16 frames / (time per iteration) for two.
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use egopose::camera::Calibration;
use egopose::tools::mocap::{ImportOptions, import_path};
use egopose::tools::sim::clip_id;
use egopose::tools::sim::render::{Renderer, SIDE};
use egopose::tools::sim::scene::{Scene, trajectory_extent};
use std::hint::black_box;
use std::path::Path;

const FRAMES_PER_THREAD: usize = 16;

fn bench(c: &mut Criterion) {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mocap/cmu_01_01_cgspeed_10s.bvh");
    let clip = import_path(&path, &ImportOptions::default()).expect("bundled clip");
    let (lo, hi) = trajectory_extent(clip.frames.iter().map(|f| {
        let t = f.t_world_cam.translation;
        [t.x as f32, t.y as f32, t.z as f32]
    }));
    let scene = Scene::sample(0, clip_id(&clip.name), lo, hi);
    let calib = Calibration::default_egowholemocap();
    let proto = Renderer::new(&calib, SIDE);
    let n = clip.frames.len();
    let mut g = c.benchmark_group("render_256");
    g.throughput(Throughput::Elements(1));
    g.bench_function("one_thread", |b| {
        let mut r = proto.clone();
        let mut grey = vec![0u8; (SIDE * SIDE) as usize];
        let mut f = 0usize;
        b.iter(|| {
            let fr = &clip.frames[f % n];
            let l = r
                .render(
                    &scene,
                    &fr.joints_world,
                    &fr.t_world_cam,
                    f as u64,
                    &mut grey,
                )
                .unwrap();
            f += 7;
            black_box((&grey, l));
        });
    });
    g.throughput(Throughput::Elements(2 * FRAMES_PER_THREAD as u64));
    g.bench_function("two_threads_16_frames_each", |b| {
        let mut rs = [proto.clone(), proto.clone()];
        let mut bufs = [
            vec![0u8; (SIDE * SIDE) as usize],
            vec![0u8; (SIDE * SIDE) as usize],
        ];
        let mut start = 0usize;
        b.iter(|| {
            std::thread::scope(|s| {
                for (t, (r, grey)) in rs.iter_mut().zip(bufs.iter_mut()).enumerate() {
                    let (clip, scene) = (&clip, &scene);
                    s.spawn(move || {
                        for k in 0..FRAMES_PER_THREAD {
                            let f = (start + t * FRAMES_PER_THREAD + k) * 7 % n;
                            let fr = &clip.frames[f];
                            let l = r
                                .render(scene, &fr.joints_world, &fr.t_world_cam, f as u64, grey)
                                .unwrap();
                            black_box((&grey, l));
                        }
                    });
                }
            });
            start += 2 * FRAMES_PER_THREAD;
        });
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

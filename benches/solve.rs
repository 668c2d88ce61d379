//! One 10-frame segment through the prior and the solver, on one core:
//! `taskset -c 0 cargo bench --bench solve`.
//!
//! Measures encode, decode, the decoder Jacobian, a local solve (heatmaps, 64 × 64 per joint)
//! and a global solve with the shipped weights, and prints the solver's state size and the
//! FLOP count of the decoder Jacobian (divide by the measured time for GFLOP/s).
//!
//! The build machine is shared (load often several times its 2 cores), so wall-clock medians
//! include time spent waiting for a core. The bench therefore also prints the CPU time the
//! thread actually ran per call, from `/proc/thread-self/schedstat` (ns; Linux only), over a
//! fixed number of calls: that is the one-core cost.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use egopose::camera::{Calibration, CropMap};
use egopose::prior::net::{decoder_macs, jacobian_macs};
use egopose::prior::{self, C, J, Scratch, Segment, SeqVae, T};
use egopose::skeleton::MEAN3D_CAM;
use egopose::solve::{Config, HeatmapView, Observation, Solver};
use glam::Vec3;

const SIDE: usize = 64;

fn segment() -> Segment {
    let mut seg = [[[0.0f32; 3]; J]; T];
    for (t, f) in seg.iter_mut().enumerate() {
        for (j, p) in f.iter_mut().enumerate() {
            for a in 0..3 {
                let ph = (3 * j + a) as f32 * 0.7;
                p[a] = MEAN3D_CAM[j][a] + 0.04 * (0.35 * t as f32 + ph).sin();
            }
        }
    }
    seg
}

fn heatmaps(calib: &Calibration, crop: CropMap, seg: &Segment) -> Vec<f32> {
    let mut data = vec![0.0f32; T * J * SIDE * SIDE];
    let view = HeatmapView::new(&data, SIDE, crop).unwrap();
    let centres: Vec<_> = seg
        .iter()
        .flatten()
        .map(|p| view.to_heatmap(calib.project(Vec3::from(*p)).unwrap()))
        .collect();
    for (k, c) in centres.iter().enumerate() {
        for r in 0..SIDE {
            for col in 0..SIDE {
                let d2 = (col as f32 - c.x + 0.8).powi(2) + (r as f32 - c.y - 0.5).powi(2);
                data[k * SIDE * SIDE + r * SIDE + col] = (-d2 / 8.0).exp();
            }
        }
    }
    data
}

fn bench_vae<const H: usize, const D: usize>(c: &mut Criterion, name: &str, vae: SeqVae<'_, H, D>) {
    let seg = segment();
    let mut s = Box::new(Scratch::<H, D>::new());
    let mut out = [[[0.0f32; 3]; J]; T];
    let mut jac = Box::new([[[0.0f32; D]; C]; T]);
    let z = vae.encode(&seg, &mut s);
    c.bench_function(&format!("{name}/encode"), |b| {
        b.iter(|| vae.encode(black_box(&seg), &mut s))
    });
    c.bench_function(&format!("{name}/decode"), |b| {
        b.iter(|| vae.decode(black_box(&z), &mut s, &mut out))
    });
    c.bench_function(&format!("{name}/decode_with_jacobian"), |b| {
        b.iter(|| vae.decode_with_jacobian(black_box(&z), &mut s, &mut out, &mut jac))
    });
    println!(
        "{name}: H = {H}, D = {D}; decoder {} MAC, Jacobian {} MAC ({:.2} MFLOP); solver state {} bytes",
        decoder_macs(H, D),
        jacobian_macs(H, D),
        2.0 * jacobian_macs(H, D) as f64 * 1e-6,
        std::mem::size_of::<Solver<SeqVae<'static, H, D>, D>>()
    );
}

/// Nanoseconds this thread has run on a CPU (Linux schedstat), if available.
fn cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// CPU time per call of `f` over `n` calls, microseconds.
fn cpu_us(n: u32, mut f: impl FnMut()) -> Option<f64> {
    f();
    let t0 = cpu_ns()?;
    for _ in 0..n {
        f();
    }
    Some((cpu_ns()? - t0) as f64 / n as f64 * 1e-3)
}

fn benches(c: &mut Criterion) {
    bench_vae(c, "local", prior::LOCAL);
    bench_vae(c, "global", prior::GLOBAL);
    let calib = Calibration::default_egowholemocap();
    let crop = CropMap::new(&calib, 4 * SIDE as u32);
    let seg = segment();
    let maps = heatmaps(&calib, crop, &seg);
    let obs = Observation::Heatmaps {
        calib: &calib,
        maps: HeatmapView::new(&maps, SIDE, crop).unwrap(),
    };
    let cfg = Config::DEFAULT;
    let mut local = Box::new(Solver::new(prior::LOCAL));
    let mut global = Box::new(Solver::new(prior::GLOBAL));
    let mut out = [[[0.0f32; 3]; J]; T];
    let world = egopose::solve::from_canonical(&seg, 0.3, [0.5, 1.0, 1.6]);
    c.bench_function("solve/local", |b| {
        b.iter(|| local.solve(black_box(&seg), &obs, &cfg, &mut out))
    });
    // The pipeline's call: with each joint's confidence (the pose term weighed by it; the
    // default pose_floor 1 weighs every joint alike, so this times the extra work alone).
    let conf = [[0.8f32; J]; T];
    c.bench_function("solve/local, with confidences", |b| {
        b.iter(|| local.solve_weighted(black_box(&seg), Some(&conf), &obs, &cfg, &mut out))
    });
    // The pose term without its Cauchy reweighting (pose_robust 0, the default before it): the
    // default's extra work is the 150 weights, from the first linearisation's decode.
    let plain = Config {
        weights: egopose::solve::Weights {
            pose_robust: 0.0,
            ..Config::DEFAULT.weights
        },
        ..Config::DEFAULT
    };
    c.bench_function("solve/local, plain pose term", |b| {
        b.iter(|| local.solve(black_box(&seg), &obs, &plain, &mut out))
    });
    // A second Levenberg-Marquardt step in the local solve alone (README, "Report clips").
    let cfg2 = Config {
        iterations: 2,
        ..Config::DEFAULT
    };
    c.bench_function("solve/local, 2 iterations", |b| {
        b.iter(|| local.solve(black_box(&seg), &obs, &cfg2, &mut out))
    });
    c.bench_function("solve/global", |b| {
        b.iter(|| global.solve_global(black_box(&world), 0.3, [0.5, 1.0, 1.6], &cfg, &mut out))
    });
    c.bench_function("solve/local+global", |b| {
        b.iter(|| {
            local.solve(black_box(&seg), &obs, &cfg, &mut out);
            global.solve_global(black_box(&world), 0.3, [0.5, 1.0, 1.6], &cfg, &mut out)
        })
    });
    println!("iterations per solve: {}", cfg.iterations);
    let n = 2000;
    let mut zl = [0.0f32; prior::LOCAL_LATENT];
    let mut sl = Box::new(Scratch::new());
    let mut jl = Box::new([[[0.0f32; prior::LOCAL_LATENT]; C]; T]);
    let cpu = [
        (
            "local decode_with_jacobian",
            cpu_us(n, || {
                zl[0] += 1e-3;
                prior::LOCAL.decode_with_jacobian(black_box(&zl), &mut sl, &mut out, &mut jl)
            }),
        ),
        (
            "local solve",
            cpu_us(n, || {
                black_box(local.solve(black_box(&seg), &obs, &cfg, &mut out));
            }),
        ),
        (
            "global solve",
            cpu_us(n, || {
                black_box(global.solve_global(
                    black_box(&world),
                    0.3,
                    [0.5, 1.0, 1.6],
                    &cfg,
                    &mut out,
                ));
            }),
        ),
    ];
    for (name, us) in cpu {
        match us {
            Some(us) => println!("CPU time per call (schedstat, {n} calls): {name}: {us:.1} us"),
            None => println!("CPU time per call: /proc/thread-self/schedstat not readable"),
        }
    }
    let flop = 2.0 * jacobian_macs(prior::LOCAL_HIDDEN, prior::LOCAL_LATENT) as f64;
    if let Some((_, Some(us))) = cpu.first() {
        println!(
            "decoder Jacobian: {:.2} MFLOP in {us:.1} us CPU = {:.2} GFLOP/s",
            flop * 1e-6,
            flop / (us * 1e3)
        );
    }
}

criterion_group!(solve, benches);
criterion_main!(solve);

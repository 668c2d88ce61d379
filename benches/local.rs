//! The local model per frame on one core: `taskset -c 0 cargo bench --bench local`.
//!
//! Measures tract inference (f32 and int8, embedded models, single-threaded executor) on a
//! sensor-size GREY8 frame and on an already preprocessed input, each first with the C heap's
//! default policy and then with the one the firmware binary sets at start-up (`egopose::device::heap`), preprocessing alone (GREY8 sensor frame, YUYV sensor frame, S × S
//! crop frame) and decoding alone. Like `benches/solve.rs` it also prints the CPU time the thread
//! actually ran per call (`/proc/thread-self/schedstat`), which on the shared build machine is
//! the honest one-core cost where wall-clock medians include waiting for a core.
//!
//! `EGOPOSE_BENCH_F32=PATH` adds the same two tract rows for another f32 file (a training
//! candidate, e.g. `out/cand/s7_sep1/pose_f32.onnx`), run right after the embedded f32 model
//! with the same heap policy, so the two sit side by side in one run.
//!
//! The embedded f32 model also gets `release lowering` rows: the same file optimised with the
//! vendored tract-core's direct convolution off and run with its im2col packing off (lazy
//! im2col, the release's packing and a matrix product; vendor/tract-core/PATCHES.md), the
//! baseline those patches are measured against.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use egopose::camera::Calibration;
use egopose::device::tract::{Precision, TractModel};
use egopose::hal::{Frame, PixelFormat};
use egopose::local::decode::{Decoder, LocalPose};
use egopose::local::preprocess::{INPUT_LEN, Preprocessor};
use egopose::local::{LocalModel, LocalOutput};
use tract_onnx::tract_core::ops::cnn::conv::{set_plain_conv, set_plain_im2col};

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

fn report(name: &str, n: u32, us: Option<f64>) {
    match us {
        Some(us) => println!("CPU time per call (schedstat, {n} calls): {name}: {us:.1} us"),
        None => println!("CPU time per call: /proc/thread-self/schedstat not readable"),
    }
}

/// A deterministic textured frame (a smooth pattern plus hash noise).
fn grey_frame(w: usize, h: usize) -> Vec<u8> {
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let v = 110.0 + 60.0 * (x * 0.013).sin() * (y * 0.021).cos();
            (v as u32 ^ ((i as u32).wrapping_mul(2654435761) >> 28)) as u8
        })
        .collect()
}

fn benches(c: &mut Criterion) {
    let calib = Calibration::default_egowholemocap();
    let (w, h) = (calib.width() as usize, calib.height() as usize);
    let grey = grey_frame(w, h);
    let yuyv: Vec<u8> = grey.iter().flat_map(|&g| [g, 128]).collect();
    let crop = grey_frame(256, 256);
    let f_grey = Frame::new_checked(
        0,
        0,
        w as u32,
        h as u32,
        w as u32,
        PixelFormat::Grey8,
        &grey,
    )
    .unwrap();
    let f_yuyv = Frame::new_checked(
        0,
        0,
        w as u32,
        h as u32,
        2 * w as u32,
        PixelFormat::Yuyv,
        &yuyv,
    )
    .unwrap();
    let f_crop = Frame::new_checked(0, 0, 256, 256, 256, PixelFormat::Grey8, &crop).unwrap();

    let pre = Preprocessor::new(&calib).unwrap();
    let mut input = Box::new([0.0f32; INPUT_LEN]);
    for (name, f) in [
        ("preprocess GREY8 1280x1024", &f_grey),
        ("preprocess YUYV 1280x1024", &f_yuyv),
        ("preprocess GREY8 256x256 crop", &f_crop),
    ] {
        c.bench_function(name, |b| {
            b.iter(|| pre.run(black_box(f), &mut input).unwrap())
        });
        report(
            name,
            200,
            cpu_us(200, || {
                pre.run(black_box(f), &mut input).unwrap();
            }),
        );
    }

    // tract with the C heap as the process starts, then as the firmware binary sets it
    // (`egopose::device::heap`: freed blocks kept, so tract's per-run tensors reuse warm pages). The
    // policy cannot be undone in-process, so the default runs first; each row is printed with
    // its heap policy, and the ratio of the two is the effect of the start-up call.
    let mut out = Box::new(LocalOutput::zeroed());
    pre.run(&f_grey, &mut input).unwrap();
    let mut models: Vec<(String, TractModel)> = Precision::ALL
        .iter()
        .map(|&p| {
            let model = TractModel::from_embedded(p, &calib).unwrap();
            (p.name().to_string(), model)
        })
        .collect();
    // read while the plan is optimised, so this model keeps the release's lowering
    set_plain_conv(true);
    let release = TractModel::from_embedded(Precision::F32, &calib).unwrap();
    set_plain_conv(false);
    models.insert(1, ("f32 release lowering".to_string(), release));
    if let Some(path) = std::env::var_os("EGOPOSE_BENCH_F32") {
        // a candidate has no manifest entry: its bytes are loaded unchecked, as `local time
        // --models` does
        let path = std::path::PathBuf::from(path);
        let bytes = std::fs::read(&path)
            .unwrap_or_else(|e| panic!("EGOPOSE_BENCH_F32={}: {e}", path.display()));
        let label = path.display().to_string();
        let model = TractModel::from_onnx_bytes(&bytes, &label, &calib)
            .unwrap_or_else(|e| panic!("EGOPOSE_BENCH_F32={label}: {e}"));
        models.insert(1, (format!("f32 {label}"), model));
    }
    for heap_policy in ["default heap", "retained heap"] {
        if heap_policy == "retained heap" && !egopose::device::heap::retain_freed_memory() {
            println!(
                "heap policy: not available on this target; the retained rows repeat the default"
            );
        }
        for (p, model) in models.iter_mut() {
            let mut g = c.benchmark_group("tract");
            g.sample_size(20);
            // Both measures of one call: criterion's wall-clock median and the schedstat CPU
            // time per call.
            let mut time = |name: String, f: &mut dyn FnMut()| {
                g.bench_function(&name, |b| b.iter(&mut *f));
                report(&name, 20, cpu_us(20, &mut *f));
            };
            let release = p.ends_with("release lowering");
            set_plain_im2col(release);
            time(
                format!("infer {p} (preprocess + tract, GREY8 1280x1024, {heap_policy})"),
                &mut || model.infer(black_box(&f_grey), &mut out).unwrap(),
            );
            time(
                format!("run {p} (tract only, preprocessed input, {heap_policy})"),
                &mut || model.run_input(black_box(&input), &mut out).unwrap(),
            );
            set_plain_im2col(false);
            g.finish();
        }
    }

    let dec = Decoder::new(&calib);
    let mut pose = LocalPose::zeroed();
    c.bench_function("decode (15 peaks + lift)", |b| {
        b.iter(|| dec.decode(black_box(&out), &mut pose).unwrap())
    });
    report(
        "decode",
        1000,
        cpu_us(1000, || {
            dec.decode(black_box(&out), &mut pose).unwrap();
        }),
    );
}

criterion_group!(local, benches);
criterion_main!(local);

//! Preprocessing (GREY8 and YUYV sensor frames, crop frames) and decoding allocate nothing; the
//! tract run's own allocations are counted and printed (tract allocates its intermediate
//! tensors; that count is a measurement, asserted only to be sane and steady).
mod alloc_support;

mod local_support;

use alloc_support::count_bytes as count;
use egopose::camera::Calibration;
use egopose::device::tract::{Precision, TractModel};
use egopose::hal::PixelFormat;
use egopose::local::decode::{Decoder, LocalPose};
use egopose::local::preprocess::{INPUT_LEN, Preprocessor};
use egopose::local::{LocalModel, LocalOutput};
use local_support::{Lcg, to_yuyv};

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

use local_support::frame;

/// One test function: another test's set-up would allocate inside this one's windows.
#[test]
fn preprocess_and_decode_allocate_nothing_and_tract_runs_are_counted() {
    let calib = Calibration::default_egowholemocap();
    let pre = Preprocessor::new(&calib).unwrap();
    let dec = Decoder::new(&calib);
    let (w, h) = (calib.width() as usize, calib.height() as usize);
    let mut rng = Lcg(1);
    let grey: Vec<u8> = (0..w * h).map(|_| rng.byte()).collect();
    let yuyv = to_yuyv(&grey, w, h, 2 * w, &mut rng);
    let crop: Vec<u8> = grey[..256 * 256].to_vec();
    let mut input = Box::new([0.0f32; INPUT_LEN]);
    let mut out = Box::new(LocalOutput::zeroed());
    for (i, v) in out.heatmaps.iter_mut().enumerate() {
        *v = ((i * 7919) % 1000) as f32 / 1000.0;
    }
    out.depth_m = [1.0; 15];
    let mut pose = LocalPose::zeroed();

    // The counter sees an allocation (guards against a counter that never moves).
    let (_, (n, _)) = count(|| std::hint::black_box(vec![1u8; 10]));
    assert!(n >= 1);

    let frames = [
        frame(w as u32, h as u32, w as u32, PixelFormat::Grey8, &grey),
        frame(w as u32, h as u32, 2 * w as u32, PixelFormat::Yuyv, &yuyv),
        frame(256, 256, 256, PixelFormat::Grey8, &crop),
        frame(640, 480, 640, PixelFormat::Grey8, &grey), // a bad frame allocates nothing either
    ];
    let (_, (n, _)) = count(|| {
        for f in &frames {
            let _ = std::hint::black_box(pre.run(f, &mut input));
        }
        dec.decode(&out, &mut pose).unwrap();
    });
    assert_eq!(n, 0, "preprocess + decode allocated {n} times");

    for precision in Precision::ALL {
        let mut model = TractModel::from_embedded(precision, &calib).unwrap();
        let f = &frames[0];
        model.infer(f, &mut out).unwrap(); // warm-up
        let mut counts = Vec::new();
        for _ in 0..3 {
            let (r, c) = count(|| model.infer(f, &mut out));
            r.unwrap();
            counts.push(c);
        }
        println!(
            "tract {} per run (sensor GREY8 frame): {} allocations, {} bytes (runs: {counts:?})",
            precision.name(),
            counts[2].0,
            counts[2].1
        );
        // Sanity: steady from run to run (no growth), and well under a copy per MAC.
        assert_eq!(counts[1].0, counts[2].0, "{counts:?}");
        assert!(counts[2].1 < 64 << 20, "{counts:?}");
    }
}

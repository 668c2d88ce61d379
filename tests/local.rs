//! The local model's runner: parity of tract with the committed goldens (onnxruntime f32, the exact int8 graph), bad
//! frames and bad model files, preprocessing geometry and decoding (tests/data/local/).
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)
#![allow(clippy::needless_range_loop)] // (joint, row, col) index math reads plainer

mod local_support;
mod render_support;

use egopose::camera::{Calibration, CropMap};
use egopose::device::tract::{ModelError, Precision, TractModel};
use egopose::hal::{Frame, PixelFormat};
use egopose::local::decode::{Decoder, LocalPose, crop_to_heatmap, peak};
use egopose::local::preprocess::{Geometry, INPUT_LEN, Preprocessor};
use egopose::local::{HEATMAP_SIDE, INPUT_SIDE, J, LocalError, LocalModel, LocalOutput};
use glam::{Vec2, Vec3};
use local_support::{Lcg, data, npy, to_yuyv};

const S: usize = INPUT_SIDE;
const W: usize = HEATMAP_SIDE;

fn calib() -> Calibration {
    Calibration::default_egowholemocap()
}

use local_support::frame;

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[derive(serde::Deserialize)]
struct GoldenMeta {
    int8_heatmaps_step: f32,
    int8_depth_step: f32,
}

/// How the runner's outputs on the golden frames compare with one set of goldens.
struct GoldenDiff {
    worst_hm: f32,
    worst_d: f32,
    /// The visibility head's P(visible) against `golden_{name}_visibility.npy`.
    worst_vis: f32,
    /// Heatmap cells more than `tol` away.
    beyond: usize,
    cells: usize,
}

/// Runs the embedded `precision` model on the golden frames through the runner's frame path
/// (GREY8 crops) and compares with `golden_{name}_{heatmaps,depth,visibility}.npy`.
fn against_goldens(precision: Precision, name: &str, tol: f32) -> GoldenDiff {
    let input = npy(&data("golden_input.npy"));
    assert_eq!(&input.shape[1..], &[S, S]);
    let n = input.shape[0];
    let hm = npy(&data(&format!("golden_{name}_heatmaps.npy")));
    let dp = npy(&data(&format!("golden_{name}_depth.npy")));
    assert_eq!(hm.shape, vec![n, J, W, W]);
    assert_eq!(dp.shape, vec![n, J]);
    let vis = npy(&data(&format!("golden_{name}_visibility.npy")));
    assert_eq!(vis.shape, vec![n, J]);
    let (hm, dp, vis) = (hm.f32s(), dp.f32s(), vis.f32s());
    let mut model = TractModel::from_embedded(precision, &calib()).unwrap();
    let mut out = Box::new(LocalOutput::zeroed());
    let mut d = GoldenDiff {
        worst_hm: 0.0,
        worst_d: 0.0,
        worst_vis: 0.0,
        beyond: 0,
        cells: n * J * W * W,
    };
    for k in 0..n {
        let img = &input.data[k * S * S..(k + 1) * S * S];
        let f = frame(S as u32, S as u32, S as u32, PixelFormat::Grey8, img);
        model.infer(&f, &mut out).unwrap();
        let want = &hm[k * J * W * W..(k + 1) * J * W * W];
        d.worst_hm = d.worst_hm.max(max_abs(&out.heatmaps, want));
        d.beyond += out
            .heatmaps
            .iter()
            .zip(want)
            .filter(|(a, b)| (*a - *b).abs() > tol)
            .count();
        d.worst_d = d
            .worst_d
            .max(max_abs(&out.depth_m, &dp[k * J..(k + 1) * J]));
        d.worst_vis = d
            .worst_vis
            .max(max_abs(&out.visibility, &vis[k * J..(k + 1) * J]));
    }
    d
}

/// tract against the committed golden outputs: f32 against onnxruntime's within 1e-4
/// everywhere; int8 against the exact int8 graph's (`models/train/int8_parity.py`,
/// `exact_graph`) within one output quantization step on every heatmap cell and every depth
/// (the contract). Inputs go through the runner's own frame path (GREY8 crops).
///
/// The int8 goldens are the exact graph's, not onnxruntime's: on the s8-weight export
/// onnxruntime's x86 u8 x s8 kernel saturates on 38 cells of the first conv (up to 13 steps off
/// the exact answer), and the shipped u8-weight model before it gave the same goldens either way.
/// The int8 bound holds end to end only while no near-tie is rounded apart. Each layer agrees
/// within one step given the same input (`each_int8_layer_matches_the_exact_reference_within_one_step`),
/// but one cell rounded apart is amplified by the quantized layers after it. The
/// stage-3 model had four such cells in `down32` on golden frame 1 and ended up to 12 steps
/// apart on 0.9-1.9 % of the cells. The shipped model has none on the golden frames: tract and
/// the exact graph are bit-identical there. On 129 test frames (every 50th of each test shard)
/// they are apart on 5 frames, 88 cells beyond one step, at most 3 steps; onnxruntime is apart
/// from the exact graph on 91 of them, up to 52 steps (`python models/train/int8_parity.py
/// --data out/local_data`). If a retrained model fails here, that script shows the cells and
/// their values.
#[test]
fn tract_matches_the_golden_outputs() {
    let meta: GoldenMeta =
        serde_json::from_slice(&std::fs::read(data("golden.json")).unwrap()).unwrap();
    for precision in Precision::ALL {
        let p = precision.name();
        let (tol_hm, tol_d) = match precision {
            Precision::F32 => (1e-4, 1e-4),
            Precision::Int8 => (meta.int8_heatmaps_step, meta.int8_depth_step),
        };
        // A hair over one step: the goldens went through f32 in numpy.
        let d = against_goldens(precision, p, tol_hm * 1.01);
        let share = d.beyond as f64 / d.cells as f64;
        println!(
            "{p}: max |tract - golden| heatmaps {:.3e} (step or tol {tol_hm:.3e}; \
             {:.2} % of cells beyond it), depth {:.3e} m (tol {tol_d:.3e}), visibility {:.3e}",
            d.worst_hm,
            100.0 * share,
            d.worst_d,
            d.worst_vis
        );
        match precision {
            Precision::F32 => assert!(d.worst_hm <= tol_hm, "{p} heatmaps {}", d.worst_hm),
            Precision::Int8 => assert!(
                d.beyond == 0,
                "{p}: {} cells beyond one step ({:.2} %), up to {} (step {tol_hm})",
                d.beyond,
                100.0 * share,
                d.worst_hm
            ),
        }
        assert!(d.worst_d <= tol_d, "{p} depth {} > {tol_d}", d.worst_d);
        // P(visible) is a sigmoid of f32 sums in both precisions (int8: of the dequantized head
        // map, whose quantized values tract and the exact graph share), so only float rounding
        // separates tract from the goldens.
        assert!(d.worst_vis <= 1e-5, "{p} visibility {}", d.worst_vis);
    }
}

/// The crop path is exactly `grey / 255` for the simulator's crops (their zeros outside the
/// circle are where the mask is), so feeding frames is feeding the contract's input.
#[test]
fn crop_frames_are_grey_over_255_and_the_mask_is_the_renderers() {
    let c = calib();
    let pre = Preprocessor::new(&c).unwrap();
    let input = npy(&data("golden_input.npy"));
    let img = &input.data[..S * S];
    let mut out = Box::new([0.0f32; INPUT_LEN]);
    let f = frame(S as u32, S as u32, S as u32, PixelFormat::Grey8, img);
    assert_eq!(pre.run(&f, &mut out), Ok(Geometry::Crop));
    for i in 0..S * S {
        assert_eq!(out[i], img[i] as f32 / 255.0, "pixel {i}");
    }
    let renderer = egopose::tools::sim::render::Renderer::new(&c, S as u32);
    let mut inside = 0;
    for row in 0..S {
        for col in 0..S {
            let want = renderer.ray(col, row).is_some();
            assert_eq!(pre.is_inside(col, row), want, "({col}, {row})");
            inside += want as usize;
        }
    }
    // The circle is inscribed: about pi/4 of the square.
    let frac = inside as f32 / (S * S) as f32;
    assert!((frac - core::f32::consts::FRAC_PI_4).abs() < 0.01, "{frac}");
}

/// A sensor frame of a linear ramp: the area average of a linear function is its value at the
/// footprint's centre, so the input must be the ramp sampled at `to_image(q)` (away from the
/// sensor's edges, where taps are clamped), 0 outside the circle; YUYV (with random chroma and a
/// padded stride) gives bit-identical input.
#[test]
fn sensor_frames_resample_the_image_circle() {
    let c = calib();
    let pre = Preprocessor::new(&c).unwrap();
    let crop = CropMap::new(&c, S as u32);
    let (w, h) = (c.width() as usize, c.height() as usize);
    let ramp = |x: f32, y: f32| 20.0 + 0.15 * x + 0.05 * y;
    let mut grey = vec![0u8; w * h];
    // Integer ramp values need 0.15 * x exactly representable per pixel: use a float image
    // rounded, and compare with the rounded ramp's own area average bound (0.5 grey levels).
    for y in 0..h {
        for x in 0..w {
            grey[y * w + x] = ramp(x as f32, y as f32).round() as u8;
        }
    }
    let mut out = Box::new([0.0f32; INPUT_LEN]);
    let f = frame(w as u32, h as u32, w as u32, PixelFormat::Grey8, &grey);
    assert_eq!(pre.run(&f, &mut out), Ok(Geometry::Sensor));
    let mut worst = 0.0f32;
    for row in 0..S {
        for col in 0..S {
            let v = out[row * S + col];
            if !pre.is_inside(col, row) {
                assert_eq!(v, 0.0);
                continue;
            }
            let p = crop.to_image(Vec2::new(col as f32, row as f32));
            if p.y > h as f32 - 4.0 || p.y < 3.0 {
                continue; // clamped taps at the sensor's top and bottom rows
            }
            worst = worst.max((v * 255.0 - ramp(p.x, p.y)).abs());
        }
    }
    assert!(worst <= 0.51, "worst {worst} grey levels");

    let stride = 2 * w + 6;
    let yuyv = to_yuyv(&grey, w, h, stride, &mut Lcg(7));
    let mut out2 = Box::new([0.0f32; INPUT_LEN]);
    let f = frame(w as u32, h as u32, stride as u32, PixelFormat::Yuyv, &yuyv);
    assert_eq!(pre.run(&f, &mut out2), Ok(Geometry::Sensor));
    assert!(out.iter().zip(out2.iter()).all(|(a, b)| a == b));
}

/// The circle's bottom runs past the shipped sensor's last row: those input pixels repeat the
/// last row instead of going black, and a bright row below the sensor cannot exist.
#[test]
fn sensor_rows_past_the_edge_repeat_the_last_row() {
    let c = calib();
    let pre = Preprocessor::new(&c).unwrap();
    let crop = CropMap::new(&c, S as u32);
    let (w, h) = (c.width() as usize, c.height() as usize);
    let mut grey = vec![10u8; w * h];
    grey[(h - 1) * w..].fill(200);
    let mut out = Box::new([0.0f32; INPUT_LEN]);
    pre.run(
        &frame(w as u32, h as u32, w as u32, PixelFormat::Grey8, &grey),
        &mut out,
    )
    .unwrap();
    let col = S / 2;
    let last = (0..S).rev().find(|&r| pre.is_inside(col, r)).unwrap();
    let p = crop.to_image(Vec2::new(col as f32, last as f32));
    assert!(
        p.y > h as f32,
        "the circle's bottom row {last} is at image row {}",
        p.y
    );
    assert!((out[last * S + col] * 255.0 - 200.0).abs() < 1e-3);
    assert!((out[(S / 2) * S + col] * 255.0 - 10.0).abs() < 1e-3);
}

/// A frame of a size or format the model does not take is `BadFrame` naming the frame, from
/// the preprocessor and from the runner; nothing panics and the next good frame still runs.
/// Short buffers, bad strides and empty frames never reach the model: `Frame::new_checked`
/// refuses them.
#[test]
fn bad_frames_are_flagged() {
    let c = calib();
    let mut model = TractModel::from_embedded(Precision::F32, &c).unwrap();
    let mut out = Box::new(LocalOutput::zeroed());
    let big = vec![0u8; 1280 * 1024 * 2];
    let unsupported: Vec<(Frame<'_>, &str)> = vec![
        (frame(640, 480, 640, PixelFormat::Grey8, &big), "other size"),
        (
            frame(1280, 1023, 1280, PixelFormat::Grey8, &big),
            "one row short",
        ),
        (
            frame(255, 256, 255, PixelFormat::Grey8, &big),
            "not the crop size",
        ),
        (
            frame(512, 512, 512, PixelFormat::Grey8, &big),
            "another crop size",
        ),
    ];
    for (f, why) in &unsupported {
        let want = LocalError::BadFrame {
            width: f.width(),
            height: f.height(),
            format: f.format().code(),
        };
        assert_eq!(model.infer(f, &mut out), Err(want), "{why}");
        let msg = want.to_string();
        assert!(
            msg.contains(&format!("{} x {}", f.width(), f.height())),
            "{msg}"
        );
    }
    let inconsistent = [
        (
            1280,
            1024,
            1280,
            PixelFormat::Grey8,
            1280 * 1023,
            "short buffer",
        ),
        (
            1280,
            1024,
            1000,
            PixelFormat::Grey8,
            big.len(),
            "stride below a row",
        ),
        (
            1280,
            1024,
            1280,
            PixelFormat::Yuyv,
            big.len(),
            "YUYV stride of GREY8",
        ),
        (
            256,
            256,
            512,
            PixelFormat::Yuyv,
            512 * 255,
            "YUYV short buffer",
        ),
        (0, 0, 0, PixelFormat::Grey8, big.len(), "empty"),
    ];
    for (w, h, stride, format, len, why) in inconsistent {
        assert!(
            Frame::new_checked(0, 0, w, h, stride, format, &big[..len]).is_err(),
            "{why}"
        );
    }
    let ok = vec![0u8; 256 * 256];
    model
        .infer(&frame(256, 256, 256, PixelFormat::Grey8, &ok), &mut out)
        .unwrap();
    let yuyv = vec![128u8; 1280 * 1024 * 2];
    model
        .infer(&frame(1280, 1024, 2560, PixelFormat::Yuyv, &yuyv), &mut out)
        .unwrap();
}

fn load_err(bytes: &[u8], label: &str) -> ModelError {
    match TractModel::from_onnx_bytes(bytes, label, &calib()) {
        Ok(_) => panic!("{label} loaded"),
        Err(e) => e,
    }
}

/// Corrupt, truncated, wrong-contract, wrong-size and wrong-hash model files each give an
/// error naming the file and what is wrong.
#[test]
fn bad_model_files_are_clear_errors() {
    let good = Precision::F32.embedded_bytes();
    // Truncated in the middle of the weights.
    let e = load_err(&good[..good.len() / 2], "half.onnx");
    assert!(matches!(e, ModelError::Parse { .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with("half.onnx: not a readable ONNX model"),
        "{e}"
    );
    // Garbage.
    let mut rng = Lcg(3);
    let junk: Vec<u8> = (0..4096).map(|_| rng.byte()).collect();
    let e = load_err(&junk, "junk.onnx");
    assert!(matches!(e, ModelError::Parse { .. }), "{e}");
    // Empty.
    let e = load_err(&[], "empty.onnx");
    assert!(
        matches!(e, ModelError::Parse { .. } | ModelError::Contract { .. }),
        "{e}"
    );

    for (file, needle) in [
        (
            "wrong_heatmap_shape.onnx",
            "output \"heatmaps\" has shape [1, 15, 32, 32], expected [1, 15, 64, 64]",
        ),
        (
            "wrong_input_shape.onnx",
            "input \"image\" has shape [1, 3, 256, 256], expected [1, 1, 256, 256]",
        ),
        ("wrong_output_name.onnx", "no output named \"heatmaps\""),
        (
            "wrong_visibility_shape.onnx",
            "output \"visibility\" has shape [1, 14], expected [1, 15]",
        ),
        (
            "wrong_input_name.onnx",
            "input is named \"input\", expected \"image\"",
        ),
    ] {
        let bytes = std::fs::read(data(file)).unwrap();
        let e = load_err(&bytes, file);
        assert!(matches!(e, ModelError::Contract { .. }), "{file}: {e}");
        let msg = e.to_string();
        assert!(msg.starts_with(file) && msg.contains(needle), "{msg}");
    }

    // By path: the manifest's size, then its hash, then the file's existence.
    let dir = std::env::temp_dir().join(format!("egopose_local_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("pose_f32.onnx");
    std::fs::write(&p, &good[..good.len() - 1]).unwrap();
    let e = TractModel::from_path(&p, &calib()).unwrap_err();
    assert!(matches!(e, ModelError::WrongSize { .. }), "{e}");
    assert!(
        e.to_string().contains(&format!(
            "{} bytes, the manifest says {}",
            good.len() - 1,
            good.len()
        )),
        "{e}"
    );
    let mut flipped = good.to_vec();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x40; // a weight byte: still a valid ONNX file, caught by the hash only
    std::fs::write(&p, &flipped).unwrap();
    let e = TractModel::from_path(&p, &calib()).unwrap_err();
    assert!(matches!(e, ModelError::WrongHash { .. }), "{e}");
    assert!(
        e.to_string().contains("does not match the manifest's"),
        "{e}"
    );
    assert!(TractModel::from_onnx_bytes(&flipped, "flipped", &calib()).is_ok());
    let other = dir.join("my_model.onnx");
    std::fs::write(&other, good).unwrap();
    let e = TractModel::from_path(&other, &calib()).unwrap_err();
    assert!(matches!(e, ModelError::NotInManifest { .. }), "{e}");
    let e = TractModel::from_path(&dir.join("missing/pose_f32.onnx"), &calib()).unwrap_err();
    assert!(
        matches!(e, ModelError::Io { .. }) && e.to_string().contains("missing"),
        "{e}"
    );
    // The real file by path loads.
    std::fs::write(&p, good).unwrap();
    TractModel::from_path(&p, &calib()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A unit-peak Gaussian (the training target) of width `sigma` cells at heatmap point `at`.
fn gaussian(map: &mut [f32], at: Vec2, sigma: f32) {
    for r in 0..W {
        for c in 0..W {
            let d = Vec2::new(c as f32, r as f32) - at;
            map[r * W + c] = (-d.length_squared() / (2.0 * sigma * sigma)).exp();
        }
    }
}

/// The refined peak of sampled Gaussians is within 0.1 cell of the true centre, over random
/// subpixel positions and widths and at the hard cases: on a cell, half way between two cells,
/// one cell from the border.
#[test]
fn subpixel_peaks_of_gaussians_are_within_a_tenth_of_a_cell() {
    let mut map = vec![0.0f32; W * W];
    let mut rng = Lcg(11);
    let mut worst = 0.0f32;
    let mut centres: Vec<(Vec2, f32)> = vec![
        (Vec2::new(20.0, 30.0), 1.5),
        (Vec2::new(20.5, 30.5), 1.5),
        (Vec2::new(1.0, 1.0), 1.5),
        (Vec2::new(62.0, 1.3), 1.5),
        (Vec2::new(1.2, 62.0), 1.0),
        (Vec2::new(33.49, 40.51), 3.0),
    ];
    for _ in 0..200 {
        let at = Vec2::new(1.0 + 61.0 * rng.next_f32(), 1.0 + 61.0 * rng.next_f32());
        centres.push((at, 0.8 + 2.5 * rng.next_f32()));
    }
    for (at, sigma) in centres {
        gaussian(&mut map, at, sigma);
        let p = peak(&map, W).unwrap();
        let e = (p.at - at).length();
        worst = worst.max(e);
        assert!(
            e <= 0.1,
            "centre {at} sigma {sigma}: found {} ({e} cells)",
            p.at
        );
    }
    println!("worst subpixel error on Gaussians: {worst:.2e} cells");
    // Plain arg-max would be up to 0.71 cell off: the refinement is doing the work.
    gaussian(&mut map, Vec2::new(10.4, 10.4), 1.5);
    assert!((peak(&map, W).unwrap().at - Vec2::splat(10.4)).length() < 1e-3);
}

/// Heatmaps made from known camera-frame joints decode back to them: `pixels` within 0.01 px,
/// `joints_cam` within 1 mm, `|joints_cam| = depth`; confidence is the peak cell's height.
#[test]
fn decode_lifts_gaussian_heatmaps_back_to_the_joints() {
    let c = calib();
    let crop = CropMap::new(&c, S as u32);
    let dec = Decoder::new(&c);
    let mut out = Box::new(LocalOutput::zeroed());
    let mut rng = Lcg(5);
    let mut joints = [[0.0f32; 3]; J];
    let mut pixels = [Vec2::ZERO; J];
    for trial in 0..20 {
        for j in 0..J {
            // Random directions within 95 degrees of the axis, at 0.2..1.6 m.
            let (joint, px) = loop {
                let d = Vec3::new(
                    2.0 * rng.next_f32() - 1.0,
                    2.0 * rng.next_f32() - 1.0,
                    2.0 * rng.next_f32() - 0.6,
                );
                let Some(d) = d.try_normalize() else { continue };
                if d.z.acos().to_degrees() > 95.0 {
                    continue;
                }
                let p = d * (0.2 + 1.4 * rng.next_f32());
                let Some(px) = c.project(p) else { continue };
                let h = crop_to_heatmap(crop.to_crop(px));
                if h.min_element() < 1.0 || h.max_element() > (W - 2) as f32 {
                    continue;
                }
                break (p, px);
            };
            joints[j] = joint.to_array();
            pixels[j] = px;
            let h = crop_to_heatmap(crop.to_crop(px));
            let amp = 0.3 + 0.7 * (j as f32 / J as f32);
            let n = W * W;
            gaussian(&mut out.heatmaps[j * n..(j + 1) * n], h, 1.5);
            out.heatmaps[j * n..(j + 1) * n]
                .iter_mut()
                .for_each(|v| *v *= amp);
            out.depth_m[j] = joint.length();
        }
        let mut pose = LocalPose::zeroed();
        dec.decode(&out, &mut pose).unwrap();
        for j in 0..J {
            let got = Vec3::from(pose.joints_cam[j]);
            let want = Vec3::from(joints[j]);
            let e_px = (Vec2::from(pose.pixels[j]) - pixels[j]).length();
            assert!(e_px < 0.05, "trial {trial} joint {j}: {e_px} px");
            assert!(
                (got - want).length() < 1e-3,
                "trial {trial} joint {j}: {got} vs {want}"
            );
            assert!((got.length() - out.depth_m[j]).abs() < 1e-5);
            let amp = 0.3 + 0.7 * (j as f32 / J as f32);
            // The peak cell's value: the amplitude times the Gaussian at most 0.71 cell off.
            let conf = pose.confidence[j];
            assert!(conf <= amp + 1e-6 && conf >= 0.89 * amp, "{conf} vs {amp}");
        }
    }
}

/// Degenerate outputs: a peak in the crop's corner (outside the image circle) is pulled onto
/// the circle; a non-positive depth has confidence 0; a NaN is `NonFinite`.
#[test]
fn decode_handles_corners_bad_depths_and_nans() {
    let c = calib();
    let dec = Decoder::new(&c);
    let mut out = Box::new(LocalOutput::zeroed());
    let n = W * W;
    for j in 0..J {
        gaussian(
            &mut out.heatmaps[j * n..(j + 1) * n],
            Vec2::new(1.0, 1.0),
            1.5,
        );
        out.depth_m[j] = 1.0;
    }
    out.depth_m[3] = -0.5;
    out.depth_m[4] = 0.0;
    let mut pose = LocalPose::zeroed();
    dec.decode(&out, &mut pose).unwrap();
    let px = Vec2::from(pose.pixels[0]);
    let r = (px - c.centre()).length();
    assert!(
        r <= c.radius() && r > c.radius() - 0.5,
        "pulled to radius {r}"
    );
    assert!(c.unproject(px).is_some());
    assert!((Vec3::from(pose.joints_cam[0]).length() - 1.0).abs() < 1e-5);
    assert_eq!((pose.confidence[3], pose.confidence[4]), (0.0, 0.0));
    assert!(pose.confidence[0] > 0.9);
    // Heatmaps of 10 (an overconfident network) clamp to 1.
    out.heatmaps[..n].iter_mut().for_each(|v| *v *= 10.0);
    dec.decode(&out, &mut pose).unwrap();
    assert_eq!(pose.confidence[0], 1.0);
    out.heatmaps[n + 17] = f32::NAN;
    assert_eq!(dec.decode(&out, &mut pose), Err(LocalError::NonFinite));
    out.heatmaps[n + 17] = 0.0;
    out.depth_m[9] = f32::INFINITY;
    assert_eq!(dec.decode(&out, &mut pose), Err(LocalError::NonFinite));
    out.depth_m[9] = 1.0;
    // An empty map (all zero) or an all-negative one: confidence 0, the pipeline's "not
    // detected"; the other joints are untouched.
    out.heatmaps[2 * n..3 * n].fill(0.0);
    out.heatmaps[5 * n..6 * n].fill(-0.2);
    dec.decode(&out, &mut pose).unwrap();
    assert_eq!((pose.confidence[2], pose.confidence[5]), (0.0, 0.0));
    assert!(pose.confidence[6] > 0.9);
    // A visibility head's P(visible) is carried beside the confidence, clamped to [0, 1], and
    // leaves the confidence alone; a model without one reads 1; NaN is NonFinite.
    assert_eq!(pose.visibility, [1.0; J]);
    let before = pose.confidence;
    out.visibility[6] = 0.25;
    out.visibility[7] = 1.5;
    out.visibility[8] = -0.5;
    dec.decode(&out, &mut pose).unwrap();
    assert_eq!(pose.confidence, before);
    assert_eq!(&pose.visibility[6..9], &[0.25, 1.0, 0.0]);
    out.visibility[8] = f32::NAN;
    assert_eq!(dec.decode(&out, &mut pose), Err(LocalError::NonFinite));
}

/// The optional third output: found by name and copied (here `sigmoid(depth)`, a tiny graph of
/// `make_contract_cases.py`); a model without it says 1 for every joint. (The shipped model has
/// one: `tract_matches_the_golden_outputs` checks its values.)
#[test]
fn a_visibility_output_is_read_when_the_model_has_one() {
    let bytes = std::fs::read(data("with_visibility.onnx")).unwrap();
    let mut m = TractModel::from_onnx_bytes(&bytes, "with_visibility.onnx", &calib()).unwrap();
    let mut rng = Lcg(11);
    let img: Vec<u8> = (0..S * S).map(|_| rng.byte()).collect();
    let f = frame(S as u32, S as u32, S as u32, PixelFormat::Grey8, &img);
    let mut out = Box::new(LocalOutput::zeroed());
    m.infer(&f, &mut out).unwrap();
    for j in 0..J {
        let want = 1.0 / (1.0 + (-out.depth_m[j]).exp());
        assert!((out.visibility[j] - want).abs() < 1e-6, "joint {j}");
        assert!(out.visibility[j] < 0.99, "joint {j}: {}", out.visibility[j]);
    }
    let bytes = std::fs::read(data("without_visibility.onnx")).unwrap();
    let mut headless =
        TractModel::from_onnx_bytes(&bytes, "without_visibility.onnx", &calib()).unwrap();
    out.visibility = [0.5; J];
    headless.infer(&f, &mut out).unwrap();
    assert_eq!(out.visibility, [1.0; J]);
}

#[derive(serde::Deserialize)]
struct LayerGolden {
    node: String,
    input: String,
    output: String,
    input_shape: Vec<usize>,
    output_shape: Vec<usize>,
}

#[derive(serde::Deserialize)]
struct LayerMeta {
    int8_layers: Vec<LayerGolden>,
}

/// Every QLinearConv of the shipped int8 model, cut out of tract's own graph and fed the exact
/// int8 graph's uint8 input for it (golden frame 1, `tests/data/local/int8_layers/`), gives
/// the exact output within one quantization step, and differs on at most 1 % of the cells.
///
/// This is where the one-step contract can hold exactly. Neither runtime requantizes exactly:
/// onnxruntime multiplies by the real multiplier in f32, tract in fixed point, so a value
/// within about 1e-6 of a half can round either way (`models/train/int8_parity.py` prints each
/// such cell with its accumulator and exact value). End to end the quantized layers after such
/// a cell amplify its one step (`tract_matches_the_golden_outputs`). A runtime that rounds or
/// accumulates differently in general fails here, naming the layer.
#[test]
fn each_int8_layer_matches_the_exact_reference_within_one_step() {
    use tract_onnx::prelude::*;
    let meta: LayerMeta =
        serde_json::from_slice(&std::fs::read(data("golden.json")).unwrap()).unwrap();
    // 15 convolutions of the network and the visibility head's.
    assert_eq!(meta.int8_layers.len(), 16, "every QLinearConv has a golden");
    let model_path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/local/pose_int8.onnx");
    let full = tract_onnx::onnx().model_for_path(&model_path).unwrap();
    let layer_file = |t: &str| npy(&data(&format!("int8_layers/{t}.npy")));
    let (mut cells, mut differ) = (0usize, 0usize);
    for l in &meta.int8_layers {
        let x = layer_file(&l.input);
        let want = layer_file(&l.output);
        assert_eq!(x.shape, l.input_shape, "{}", l.input);
        assert_eq!(want.shape, l.output_shape, "{}", l.output);
        // tract cuts at nodes; the goldens name tensors (ONNX outputs, tract's outlet labels).
        let node_of = |t: &str| {
            let o = full
                .find_outlet_label(t)
                .unwrap_or_else(|| panic!("no tensor {t}"));
            full.node(o.node).name.clone()
        };
        let model = full
            .clone()
            .with_input_names([node_of(&l.input)])
            .unwrap()
            .with_outputs_by_name([node_of(&l.output)])
            .unwrap()
            .with_input_fact(0, u8::fact(&l.input_shape).into())
            .unwrap()
            .into_optimized()
            .unwrap()
            .into_runnable()
            .unwrap();
        let input = Tensor::from_shape(&l.input_shape, &x.data).unwrap();
        let out = model.run(tvec!(input.into())).unwrap();
        assert_eq!(
            out[0].datum_type().unquantized(),
            u8::datum_type(),
            "{}",
            l.node
        );
        let got = out[0].to_plain_array_view::<u8>().unwrap();
        let got = got.as_slice().unwrap();
        assert_eq!(got.len(), want.data.len(), "{}", l.node);
        let (mut worst, mut n) = (0u8, 0usize);
        for (a, b) in got.iter().zip(&want.data) {
            let d = a.abs_diff(*b);
            worst = worst.max(d);
            n += (d > 0) as usize;
        }
        println!(
            "{}: {n} of {} cells differ, by at most {worst} step(s)",
            l.node,
            got.len()
        );
        assert!(
            worst <= 1,
            "{}: {worst} steps from the exact answer",
            l.node
        );
        // Ties are rare: a runtime that rounds every requantization its own way differs on
        // about half the cells.
        assert!(
            n * 100 <= got.len(),
            "{}: {n} of {} cells differ",
            l.node,
            got.len()
        );
        cells += got.len();
        differ += n;
    }
    println!("all 15 layers: {differ} of {cells} cells differ by one step, none by more");
}

#[test]
fn rendered_frames_show_something_and_a_covered_lens_does_not() {
    use egopose::local::exposure::{MIN_SPREAD, shows_nothing, spread};
    let input = npy(&data("golden_input.npy"));
    for k in 0..input.shape[0] {
        let img = &input.data[k * S * S..(k + 1) * S * S];
        let f = frame(S as u32, S as u32, S as u32, PixelFormat::Grey8, img);
        let s = spread(&f).unwrap();
        assert!(s >= 10 * MIN_SPREAD, "golden frame {k} spans {s} levels");
        // The same frame under a hand over the lens: dark, a few levels of noise.
        let covered: Vec<u8> = img.iter().map(|p| 4 + p / 64).collect();
        let f = frame(S as u32, S as u32, S as u32, PixelFormat::Grey8, &covered);
        assert!(
            shows_nothing(&f),
            "covered frame {k} spans {:?}",
            spread(&f)
        );
    }
}

#[test]
fn the_shipped_models_are_calibrated_and_others_are_not() {
    // Both embedded exports find their table by SHA-256; the table is a calibration (checked
    // by ConfidenceMap::new on load) that never lowers a peak's meaning below 0 or above 1.
    for p in Precision::ALL {
        let m = TractModel::from_embedded(p, &calib()).unwrap();
        let map = m
            .confidence_map()
            .expect("the shipped model has a calibration");
        for j in 0..15 {
            let lo = map.apply(j, 0.05);
            let hi = map.apply(j, 1.0);
            assert!(
                lo <= hi && hi <= 1.0 && lo >= 0.0,
                "{p:?} joint {j}: {lo} .. {hi}"
            );
        }
        // A joint the model did not find stays at 0 whatever the table says.
        assert_eq!(map.apply(0, 0.0), 0.0);
    }
    // Any other model file (a retrained one) has no table until it is refitted.
    assert_eq!(
        egopose::device::tract::shipped_confidence_map(&"0".repeat(64)).unwrap(),
        None
    );
    let mut m = TractModel::from_embedded(Precision::F32, &calib()).unwrap();
    m.set_confidence_map(None);
    assert!(m.confidence_map().is_none());
}

/// The start-up choice of precision (`[model] precision = "auto"`, `replay --precision auto`):
/// int8 only when clearly faster, so the kept model is never much slower than the other.
#[test]
fn auto_precision_keeps_the_faster_model() {
    use egopose::device::tract::{
        INT8_MIN_SPEEDUP, PrecisionPolicy, faster_precision, load_embedded,
    };
    // The rule on its own: a near tie goes to f32, a 10x slower precision is never kept.
    assert_eq!(faster_precision(6.0, 60.0), Precision::F32);
    assert_eq!(faster_precision(60.0, 6.0), Precision::Int8);
    assert_eq!(faster_precision(6.0, 5.8), Precision::F32);
    assert_eq!(faster_precision(6.7, 6.0), Precision::Int8);
    assert_eq!("auto".parse(), Ok(PrecisionPolicy::Auto));
    assert_eq!("int8".parse(), Ok(PrecisionPolicy::Fixed(Precision::Int8)));
    assert_eq!(
        "fp16".parse::<PrecisionPolicy>(),
        Err("precision \"fp16\": expected auto, f32 or int8".to_string())
    );

    // The timed choice, on this machine: consistent with what it measured.
    let (mut model, choice) = load_embedded(PrecisionPolicy::Auto, &calib()).unwrap();
    let (f32_ms, int8_ms) = choice.timed_ms.expect("auto times both");
    assert!(
        f32_ms > 0.0 && int8_ms > 0.0 && choice.runs >= 1,
        "{choice:?}"
    );
    let (kept, other) = match choice.precision {
        Precision::F32 => (f32_ms, int8_ms),
        Precision::Int8 => (int8_ms, f32_ms),
    };
    assert!(kept <= other * INT8_MIN_SPEEDUP, "{choice}");
    assert!(
        model.label().ends_with(choice.precision.model_path()),
        "{} kept, {choice}",
        model.label()
    );
    let text = choice.to_string();
    assert!(
        text.contains("timed at start-up") && text.contains("median of"),
        "{text}"
    );
    // The kept model runs frames.
    let g = npy(&data("golden_input.npy"));
    let f = frame(
        S as u32,
        S as u32,
        S as u32,
        PixelFormat::Grey8,
        &g.data[..S * S],
    );
    let mut out = Box::new(LocalOutput::zeroed());
    model.infer(&f, &mut out).unwrap();
    assert!(out.is_finite());

    // A fixed policy times nothing.
    let (m, fixed) = load_embedded(PrecisionPolicy::Fixed(Precision::Int8), &calib()).unwrap();
    assert_eq!((fixed.precision, fixed.timed_ms), (Precision::Int8, None));
    assert!(m.label().ends_with("pose_int8.onnx"));
}

/// Hidden joints say so (issue 18, item 5): on frames the renderer draws, with its own
/// visibility labels, the shipped model's visibility head ranks the visible joints above the
/// ones the body hides. AUROC over every 4th frame of two bundled clips (a walk and an
/// everyday-motion clip; 5 scenes), both precisions; the validation split gives 0.91
/// (`models/train/README.md`, "Visibility head"), the heatmap's peak 0.73. The bound is loose
/// (0.8) for so few frames; a head that says nothing scores 0.5.
#[test]
fn the_visibility_head_tells_hidden_joints_from_visible_ones() {
    use egopose::tools::eval::local::auroc;
    use egopose::tools::sim::render::{Renderer, Visibility};
    use render_support::{clip, render, scene_for};
    let c = calib();
    for precision in Precision::ALL {
        let mut model = TractModel::from_embedded(precision, &c).unwrap();
        let mut renderer = Renderer::new(&c, S as u32);
        let mut out = Box::new(LocalOutput::zeroed());
        // P(visible) of every joint in plain view (pos) and of every joint the body hides (neg)
        let (mut pos, mut neg) = (Vec::new(), Vec::new());
        for (name, seed) in [
            ("cmu_01_01_cgspeed_10s.bvh", 3),
            ("cmu_135_03_daz_3s.bvh", 4),
        ] {
            let clip = clip(name);
            for k in (0..clip.frames.len()).step_by(4) {
                let scene = scene_for(&clip, seed + k as u64 / 60);
                let fr = render(&mut renderer, &scene, &clip, k);
                let f = frame(S as u32, S as u32, S as u32, PixelFormat::Grey8, &fr.grey);
                model.infer(&f, &mut out).unwrap();
                for j in 0..J {
                    match fr.labels.visibility[j] {
                        Visibility::Visible => pos.push(out.visibility[j]),
                        Visibility::OccludedByBody => neg.push(out.visibility[j]),
                        _ => {}
                    }
                }
            }
        }
        assert!(
            pos.len() > 200 && neg.len() > 100,
            "{} visible, {} hidden",
            pos.len(),
            neg.len()
        );
        let auroc = auroc(&pos, &neg).unwrap();
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        println!(
            "{}: {} visible joints (mean P(visible) {:.2}), {} hidden by the body ({:.2}): AUROC {auroc:.3}",
            precision.name(),
            pos.len(),
            mean(&pos),
            neg.len(),
            mean(&neg)
        );
        assert!(auroc > 0.8, "{}: AUROC {auroc}", precision.name());
    }
}

//! The patched tract-linalg stays patched (vendor/tract-linalg/PATCHES.md).
//!
//! tract-linalg 0.23.10's AVX2 int8 kernel mixed legacy-SSE instructions into VEX-256 code; on
//! the build machine's CPU each one cost an SSE/AVX transition, and the int8 pose model ran 48x
//! slower than f32. These tests fail if the build stops using the vendored copy, or if that
//! copy's kernel template (after an update, say) has legacy-SSE vector instructions again.
//! The copy's new inner loop for that kernel (two k steps per `vpmaddwd`) is checked against a
//! plain integer sum.
//!
//! The copy also leaves out the AMX kernels, which read past the end of their packed B input
//! (the int8 live run's SIGSEGV on an AMX Xeon); a test fails if a build links one in again.
//!
//! The vendored tract-core (vendor/tract-core/PATCHES.md) computes the f32 model's dense
//! convolutions straight from planes of their input (`ShiftConv`), and packs lazy im2col panels
//! of evenly spaced columns as fixed-size runs where a convolution still takes im2col; tests hold
//! the shipped f32 model's outputs bit for bit to the release's lowering and packing, check the
//! direct convolution against a plain sum on shapes the model does not have, and check that each
//! fast path ran.
use std::path::Path;

const KERNEL: &str = "vendor/tract-linalg/x86_64/fma/avx2_mmm_i32_8x8.S.j2";

/// `set_plain_im2col` and `set_plain_conv` are process-wide switches; the tests that flip them
/// (or optimise a float model, which reads `set_plain_conv`) take turns.
#[cfg(feature = "device")]
static IM2COL_SWITCH: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Instruction lines of an Intel-syntax assembly template that use an XMM or YMM register with a
/// mnemonic that is not VEX-encoded (`v...`): the legacy-SSE forms.
fn legacy_sse_lines(src: &str) -> Vec<(usize, String)> {
    let mut in_comment_block = false;
    let mut out = Vec::new();
    for (i, line) in src.lines().enumerate() {
        let t = line.trim();
        // Jinja comment blocks ({# ... #}) hold commented-out code.
        if t.starts_with("{#") {
            in_comment_block = !t.ends_with("#}");
            continue;
        }
        if in_comment_block {
            in_comment_block = !t.ends_with("#}");
            continue;
        }
        let code = t.split("//").next().unwrap_or("").trim();
        if code.is_empty() || code.starts_with('{') || code.ends_with(':') {
            continue;
        }
        let mut words = code.split_whitespace();
        let Some(mnemonic) = words.next() else {
            continue;
        };
        let operands: String = words.collect::<Vec<_>>().join(" ");
        let uses_vector = operands.contains("xmm") || operands.contains("ymm");
        if uses_vector && !mnemonic.starts_with('v') && !mnemonic.starts_with('.') {
            out.push((i + 1, code.to_string()));
        }
    }
    out
}

#[test]
fn avx2_int8_kernel_has_no_legacy_sse_instructions() {
    let src = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(KERNEL))
        .expect("the vendored kernel template");
    let bad = legacy_sse_lines(&src);
    assert!(
        bad.is_empty(),
        "{KERNEL} has legacy-SSE vector instructions (each costs an SSE/AVX transition): {bad:?}"
    );
    // The check itself finds what the release had.
    let release = "    movq            xmm8, qword ptr [rax]          // read 8 bytes\n\
                   {% for lane in range(0, 4) %}\n    pinsrd xmm10, eax, {{lane}}\n{% endfor %}\n\
                   {#\n    movq xmm9, rax\n#}\n    vmovq xmm9, rax\n";
    assert_eq!(
        legacy_sse_lines(release)
            .into_iter()
            .map(|(l, _)| l)
            .collect::<Vec<_>>(),
        vec![1, 3]
    );
}

#[test]
fn the_build_uses_the_vendored_tract_linalg_and_tract_core() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lock = std::fs::read_to_string(root.join("Cargo.lock")).expect("Cargo.lock");
    let manifest = std::fs::read_to_string(root.join("Cargo.toml")).expect("Cargo.toml");
    for krate in ["tract-linalg", "tract-core"] {
        let entry = lock
            .split("[[package]]")
            .find(|p| p.contains(&format!("name = \"{krate}\"")))
            .unwrap_or_else(|| panic!("{krate} in Cargo.lock"));
        // A path dependency has no `source` line; the registry's copy has one.
        assert!(
            !entry.contains("source ="),
            "Cargo.lock takes {krate} from a registry, not vendor/{krate}: {entry}"
        );
        assert!(manifest.contains(&format!("{krate} = {{ path = \"vendor/{krate}\" }}")));
    }
}

/// Whether tract runs its int8 products through `avx2_mmm_i32_8x8` here: an x86 with AVX2 and
/// no VNNI (with VNNI it picks the `vpdpbusd` kernels, which pack B as `PackedI8K4`).
#[cfg(feature = "device")]
fn avx2_int8_kernel_expected() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2")
        && !std::arch::is_x86_feature_detected!("avx512vnni")
        && !std::arch::is_x86_feature_detected!("avxvnni");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// One run's output bytes, and how far the patch's counter moved during it.
#[cfg(feature = "device")]
type PackedRun = (Vec<Vec<u8>>, usize);

/// The shipped model `file` in tract, optimised as the device does (input `1 x 1 x 256 x 256`)
/// with the direct convolution on or off (`set_plain_conv`, read while optimising), and the
/// number of nodes of each op name given in its optimised graph. The caller holds the switches'
/// turn.
#[cfg(feature = "device")]
fn optimised(
    file: &str,
    direct_conv: bool,
    count: &[&str],
) -> (
    std::sync::Arc<tract_onnx::prelude::TypedSimplePlan>,
    Vec<usize>,
) {
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::ops::cnn::conv::set_plain_conv;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    set_plain_conv(!direct_conv);
    let model = tract_onnx::onnx()
        .model_for_path(&path)
        .and_then(|m| m.with_input_fact(0, f32::fact([1, 1, 256, 256]).into()))
        .and_then(|m| m.into_optimized());
    set_plain_conv(false);
    let model = model.unwrap_or_else(|e| panic!("{file} in tract: {e}"));
    let counts = count
        .iter()
        .map(|op| {
            model
                .nodes()
                .iter()
                .filter(|n| n.op().name() == *op)
                .count()
        })
        .collect();
    let plan = TypedSimplePlan::new(model).expect("a runnable plan");
    (plan, counts)
}

/// One run of `plan` on the timing input: its output bytes, and how far `counter` moved.
#[cfg(feature = "device")]
fn run_counted(
    plan: &std::sync::Arc<tract_onnx::prelude::TypedSimplePlan>,
    counter: fn() -> usize,
) -> PackedRun {
    use tract_onnx::prelude::*;
    let pixels = egopose::device::tract::timing_input();
    let input = Tensor::from_shape(&[1, 1, 256, 256], &pixels[..])
        .unwrap()
        .into_tvalue();
    let before = counter();
    let out = plan.run(tvec![input]).expect("a tract run");
    let bytes: Vec<Vec<u8>> = out.iter().map(|t| t.as_bytes().to_vec()).collect();
    (bytes, counter() - before)
}

/// Runs the shipped model `file` on the timing input with the release's im2col packing
/// (`set_plain_im2col(true)`), then with the patch's, and gives both runs and the number of
/// eager `Im2col` nodes in tract's optimised graph. The model is optimised without the direct
/// convolution, so that its float convolutions take im2col.
#[cfg(feature = "device")]
fn both_packings(file: &str, counter: fn() -> usize) -> (PackedRun, PackedRun, usize) {
    use tract_onnx::tract_core::ops::cnn::conv::set_plain_im2col;
    let _turn = IM2COL_SWITCH.lock().unwrap_or_else(|e| e.into_inner());
    let (plan, counts) = optimised(file, false, &["Im2col"]);
    let run = |plain: bool| {
        set_plain_im2col(plain);
        run_counted(&plan, counter)
    };
    let release = run(true);
    let patched = run(false);
    set_plain_im2col(false);
    (release, patched, counts[0])
}

/// The direct convolution changes how the f32 model's dense convolutions are computed, never
/// what: the shipped f32 model gives the same bits as with the release's lowering (lazy im2col,
/// with the release's packing, and a matrix product), and on a CPU with AVX2 and FMA (and no
/// AVX-512, where codegen keeps tract's lowering) every one of its nine dense convolutions after
/// the first (3x3, stride 1 and 2, 128 to 8 px, 16 to 128
/// channels) ran direct. The first (one input channel) keeps tract's `DirectSpatialConv`.
#[cfg(feature = "device")]
#[test]
fn the_direct_conv_gives_the_release_bits() {
    use tract_onnx::tract_core::ops::cnn::conv::{ShiftConv, set_plain_im2col, shift_conv_evals};
    let _turn = IM2COL_SWITCH.lock().unwrap_or_else(|e| e.into_inner());
    let file = "models/local/pose_f32.onnx";
    let ops = ["ShiftConv", "LazyIm2col"];
    let (release, release_counts) = optimised(file, false, &ops);
    let (direct, direct_counts) = optimised(file, true, &ops);
    set_plain_im2col(true);
    let (release_bytes, release_evals) = run_counted(&release, shift_conv_evals);
    set_plain_im2col(false);
    let (direct_bytes, direct_evals) = run_counted(&direct, shift_conv_evals);
    println!("release lowering: {release_counts:?} of {ops:?}; direct: {direct_counts:?}");
    assert_eq!(release_counts[0], 0, "the plain lowering picked ShiftConv");
    assert_eq!(release_evals, 0, "the plain lowering ran ShiftConv");
    assert!(
        release_counts[1] >= 9,
        "the release lowering has {release_counts:?} of {ops:?}"
    );
    if ShiftConv::preferred() {
        assert_eq!(
            direct_counts,
            vec![9, 0],
            "{ops:?} with the direct convolution"
        );
        assert_eq!(
            direct_evals, 9,
            "ShiftConv ran {direct_evals} times in one run"
        );
    } else {
        assert_eq!(
            direct_counts[0], 0,
            "ShiftConv picked on a CPU without AVX2 and FMA, or with AVX-512"
        );
    }
    assert_eq!(
        release_bytes, direct_bytes,
        "the release's lowering and the direct convolution differ"
    );
}

/// The direct convolution against a plain sum in the release's order (channel, kernel row,
/// kernel column; FMA from zero; the bias after), bit for bit, on shapes the shipped model does
/// not have: stride 2 with odd input sizes, no padding along one axis, a 5x5 and a 1x2 kernel, output
/// rows of 8 to 32 points (the op needs a multiple of 8), 4 to 12 output channels (one to three
/// tiles), several k blocks, a bias of one value for all, and none.
#[cfg(feature = "device")]
#[test]
fn the_direct_conv_matches_a_plain_sum() {
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::ops::EvalOp;
    use tract_onnx::tract_core::ops::cnn::conv::ShiftConv;
    if !ShiftConv::supported() {
        return;
    }
    // c_in, h_in, w_in, oc, kh, kw, stride, pad top, pad left, bias values (0: none)
    let cases = [
        (3, 8, 8, 4, 3, 3, 1, 1, 1, 4),
        (5, 16, 16, 8, 3, 3, 2, 1, 1, 8),
        (2, 10, 24, 12, 3, 3, 1, 1, 1, 12),
        (4, 9, 17, 4, 3, 3, 2, 1, 1, 1),
        (1, 6, 9, 4, 1, 2, 1, 0, 0, 4),
        (3, 12, 14, 8, 5, 5, 1, 2, 2, 0),
        (2, 11, 33, 4, 3, 3, 2, 0, 1, 4),
        (7, 5, 64, 8, 3, 3, 1, 1, 1, 8),
        // k = 360 and 720: more than one k block, the sums resumed from the output
        (40, 6, 16, 4, 3, 3, 1, 1, 1, 4),
        (80, 7, 17, 8, 3, 3, 2, 1, 1, 0),
    ];
    for (c_in, h_in, w_in, oc, kh, kw, s, pt, pl, nb) in cases {
        let h_out = (h_in + 2 * pt - kh) / s + 1;
        let w_out = (w_in + 2 * pl - kw) / s + 1;
        let w_out = w_out - w_out % 8;
        let x: Vec<f32> = (0..c_in * h_in * w_in)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 7.0)
            .collect();
        let w: Vec<f32> = (0..oc * c_in * kh * kw)
            .map(|i| ((i * 53 % 89) as f32 - 44.0) / 13.0)
            .collect();
        let b: Vec<f32> = (0..nb).map(|i| i as f32 * 0.25 - 1.0).collect();
        let kernel = tensor1(&w).into_shape(&[oc, c_in, kh, kw]).unwrap();
        let bias = (nb > 0).then(|| tensor1(&b));
        let op = ShiftConv::new(
            [c_in, h_in, w_in],
            &kernel,
            bias.as_ref(),
            s,
            pt,
            pl,
            [h_out, w_out],
        )
        .unwrap()
        .unwrap_or_else(|| panic!("{c_in}, {h_in}x{w_in}, oc {oc}, {kh}x{kw}: not eligible"));
        let input = tensor1(&x).into_shape(&[1, c_in, h_in, w_in]).unwrap();
        let got = op
            .eval_out_of_plan(tvec!(input.into_tvalue()))
            .unwrap()
            .expect("a stateless op");
        let got = got[0].try_as_plain_ram().unwrap();
        let got = got.as_slice::<f32>().unwrap();
        let mut want = vec![0f32; oc * h_out * w_out];
        for m in 0..oc {
            for y in 0..h_out {
                for xo in 0..w_out {
                    let mut acc = 0f32;
                    for c in 0..c_in {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let r = (s * y + ky) as isize - pt as isize;
                                let col = (s * xo + kx) as isize - pl as isize;
                                let inside = (0..h_in as isize).contains(&r)
                                    && (0..w_in as isize).contains(&col);
                                let v = if inside {
                                    x[(c * h_in + r as usize) * w_in + col as usize]
                                } else {
                                    0.0
                                };
                                acc = w[((m * c_in + c) * kh + ky) * kw + kx].mul_add(v, acc);
                            }
                        }
                    }
                    let bias = match nb {
                        0 => None,
                        1 => Some(b[0]),
                        _ => Some(b[m]),
                    };
                    want[(m * h_out + y) * w_out + xo] = bias.map_or(acc, |b| acc + b);
                }
            }
        }
        let bits = |v: &[f32]| v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(got),
            bits(&want),
            "c_in {c_in}, {h_in}x{w_in}, oc {oc}, kernel {kh}x{kw}, stride {s}, pad {pt},{pl}"
        );
    }
}

/// The im2col patch changes how panels are packed, never what: the shipped f32 model (stride-1
/// and stride-2 3x3 convolutions at 128 to 8 px, full and partial panels, panels that cross an
/// output row) gives the same bits with the patch on and off, and the patch's path packed panels.
#[cfg(feature = "device")]
#[test]
fn the_im2col_patch_packs_the_release_bytes() {
    use tract_onnx::tract_core::ops::cnn::conv::even_run_panels;
    let ((release, release_panels), (patched, patched_panels), _) =
        both_packings("models/local/pose_f32.onnx", even_run_panels);
    assert_eq!(
        release_panels, 0,
        "the release packing ran the patch's path"
    );
    // The two 64 x 64 convolutions alone make 2 x 4,096 / r such panels, r the kernel's panel
    // width (6 for AVX2's 16x6, at most 16 on the CPUs tract has kernels for).
    assert!(
        patched_panels > 500,
        "the patch packed only {patched_panels} panels"
    );
    assert_eq!(
        release, patched,
        "the release's im2col packing and the patch's differ"
    );
}

/// The int8 model's convolutions pack their B operand eagerly; the vendored tract-core packs a
/// 2-D patch panel by panel (`panels_2d`, vendor/tract-core/PATCHES.md) instead of through the
/// k-outer writer. The shipped int8 model gives the same output bytes both ways, and where tract
/// runs the AVX2 int8 kernel every one of its eager im2col patches went panel-major (their output
/// widths, 128 to 16, are multiples of the kernel's 8 columns).
#[cfg(feature = "device")]
#[test]
fn the_panel_major_im2col_packs_the_writers_bytes() {
    use tract_onnx::tract_core::ops::cnn::conv::panel_major_im2col_patches;
    let ((writer, writer_patches), (panels, panel_patches), eager) =
        both_packings("models/local/pose_int8.onnx", panel_major_im2col_patches);
    println!("{panel_patches} of {eager} im2col patches went panel-major");
    assert_eq!(
        writer_patches, 0,
        "the writer path ran the panel-major code"
    );
    assert!(
        eager >= 10,
        "the int8 graph has only {eager} eager im2col nodes"
    );
    // Where tract packs for the AVX2 int8 kernel (`PackedFormat`, 8 columns), every patch
    // qualifies; the VNNI kernels' packing (`PackedI8K4`) keeps the release's writer.
    if avx2_int8_kernel_expected() {
        assert_eq!(
            panel_patches, eager,
            "not every eager im2col went panel-major"
        );
    }
    assert_eq!(
        writer, panels,
        "the writer's im2col and the panel-major one differ"
    );
}

/// tract-linalg 0.23.10's AMX kernels (`avx512amx_mmm_i32_8x8`, `_16x16`, `avx512amx_mmm_f32_16x16`)
/// load whole 64-K B tiles from panels padded only to 4 K (2 for bf16): for K % 64 != 0 the last
/// load of the last panel reads up to 960 bytes past the buffer, a SIGSEGV whenever the page after
/// it is unmapped (vendor/tract-linalg/PATCHES.md). The vendored build.rs does not assemble them;
/// upstream's does wherever the assembler knows AMX, which is every current binutils, so this
/// fails on any x86-64 build machine if the copy is replaced by an unpatched one.
#[cfg(feature = "device")]
#[test]
fn no_amx_kernel_is_built() {
    use tract_onnx::tract_core::internal::tract_linalg::mmm_routines;
    let built: Vec<String> = mmm_routines::declared()
        .map(|r| (r.make)())
        .filter(|k| k.built())
        .map(|k| k.name().to_string())
        .collect();
    assert!(!built.is_empty(), "tract-linalg builds no matmul kernels");
    let amx: Vec<&String> = built
        .iter()
        .filter(|n| n.starts_with("avx512amx"))
        .collect();
    assert!(
        amx.is_empty(),
        "AMX kernels are built into tract-linalg: {amx:?}"
    );
    // The int8 path keeps its other x86 kernels (the patched AVX2 one at least).
    #[cfg(target_arch = "x86_64")]
    assert!(
        built.iter().any(|n| n.starts_with("avx2_mmm_i32_8x8")),
        "the AVX2 int8 kernel is not built: {built:?}"
    );
}

/// The AVX2 int8 kernel's loop is the patch's own (two k steps per `vpmaddwd`, an odd last step
/// alone; PATCHES.md, "The vpmaddwd loop"), so its products are checked here against a plain
/// integer sum, not only through the model: i8 x i8 -> i32 matrix products in tract, every k
/// from 1 to 19 (odd and even, one pair and many), the model's k = 144 and 289, and m, n that
/// are and are not multiples of the 8 x 8 tile, with values at both ends of the i8 range.
/// Where tract picks `avx2_mmm_i32_8x8` (an x86 with AVX2, no VNNI) the test requires that it
/// ran it; elsewhere it checks whichever kernel tract picked.
#[cfg(feature = "device")]
#[test]
fn the_int8_kernel_gives_the_exact_integer_products() {
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::ops::einsum::EinSum;
    let expect_avx2 = avx2_int8_kernel_expected();
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let ks: Vec<usize> = (1..20).chain([144, 289]).collect();
    for &k in &ks {
        for (m, n) in [(8, 8), (16, 24), (13, 21), (1, 9), (9, 1)] {
            let mut a: Vec<i8> = (0..m * k).map(|_| next() as i8).collect();
            let b: Vec<i8> = (0..k * n).map(|_| next() as i8).collect();
            // The extremes: -128 * -128 twice is the largest pair sum vpmaddwd forms.
            a[0] = -128;
            a[m * k - 1] = 127;
            let mut model = TypedModel::default();
            let wa = model.add_source("a", i8::fact([m, k])).unwrap();
            let wb = model
                .add_const("b", Tensor::from_shape(&[k, n], &b).unwrap())
                .unwrap();
            let expr = "mk,kn->mn".parse().unwrap();
            let c = model
                .wire_node("mm", EinSum::new(expr, i32::datum_type()), &[wa, wb])
                .unwrap();
            model.select_output_outlets(&c).unwrap();
            let model = model.into_optimized().unwrap();
            let infos: Vec<String> = model
                .nodes()
                .iter()
                .flat_map(|node| node.op().info().unwrap_or_default())
                .collect();
            if expect_avx2 && m > 1 && n > 1 {
                assert!(
                    infos.iter().any(|s| s.contains("avx2_mmm_i32_8x8")),
                    "k {k}, {m} x {n}: tract did not pick the AVX2 int8 kernel: {infos:?}"
                );
            }
            let input = Tensor::from_shape(&[m, k], &a).unwrap();
            let out = model
                .into_runnable()
                .unwrap()
                .run(tvec![input.into_tvalue()])
                .unwrap();
            let got = out[0].to_plain_array_view::<i32>().unwrap();
            let got = got.as_slice().unwrap();
            for i in 0..m {
                for j in 0..n {
                    let want: i32 = (0..k)
                        .map(|p| a[i * k + p] as i32 * b[p * n + j] as i32)
                        .sum();
                    assert_eq!(got[i * n + j], want, "k {k}, {m} x {n}, cell ({i}, {j})");
                }
            }
        }
    }
}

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
//! The vendored tract-core (vendor/tract-core/PATCHES.md) packs lazy im2col panels of evenly
//! spaced columns as fixed-size runs; a test holds the shipped f32 model's outputs bit for bit to
//! those of the release's per-column gathers, and checks that the fast path ran.
use std::path::Path;

const KERNEL: &str = "vendor/tract-linalg/x86_64/fma/avx2_mmm_i32_8x8.S.j2";

/// `set_plain_im2col` is one process-wide switch; the tests that flip it take turns.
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

/// Runs the shipped model `file` on the timing input with the release's im2col packing
/// (`set_plain_im2col(true)`), then with the patch's, and gives both runs and the number of
/// eager `Im2col` nodes in tract's optimised graph.
#[cfg(feature = "device")]
fn both_packings(file: &str, counter: fn() -> usize) -> (PackedRun, PackedRun, usize) {
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::ops::cnn::conv::set_plain_im2col;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    let model = tract_onnx::onnx()
        .model_for_path(&path)
        .and_then(|m| m.with_input_fact(0, f32::fact([1, 1, 256, 256]).into()))
        .and_then(|m| m.into_optimized())
        .unwrap_or_else(|e| panic!("{file} in tract: {e}"));
    let eager = model
        .nodes()
        .iter()
        .filter(|n| n.op().name() == "Im2col")
        .count();
    let model = model.into_runnable().expect("a runnable plan");
    let pixels = egopose::device::tract::timing_input();
    let input = Tensor::from_shape(&[1, 1, 256, 256], &pixels[..])
        .unwrap()
        .into_tvalue();
    let _turn = IM2COL_SWITCH.lock().unwrap_or_else(|e| e.into_inner());
    let run = |plain: bool| {
        set_plain_im2col(plain);
        let before = counter();
        let out = model.run(tvec![input.clone()]).expect("a tract run");
        let bytes: Vec<Vec<u8>> = out.iter().map(|t| t.as_bytes().to_vec()).collect();
        (bytes, counter() - before)
    };
    let release = run(true);
    let patched = run(false);
    set_plain_im2col(false);
    (release, patched, eager)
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

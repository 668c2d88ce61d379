//! The patched tract-linalg stays patched (vendor/tract-linalg/PATCHES.md).
//!
//! tract-linalg 0.23.10's AVX2 int8 kernel mixed legacy-SSE instructions into VEX-256 code; on
//! the build machine's CPU each one cost an SSE/AVX transition, and the int8 pose model ran 48x
//! slower than f32. These tests fail if the build stops using the vendored copy, or if that
//! copy's kernel template (after an update, say) has legacy-SSE vector instructions again.
//!
//! The copy also leaves out the AMX kernels, which read past the end of their packed B input
//! (the int8 live run's SIGSEGV on an AMX Xeon); a test fails if a build links one in again.
use std::path::Path;

const KERNEL: &str = "vendor/tract-linalg/x86_64/fma/avx2_mmm_i32_8x8.S.j2";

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
fn the_build_uses_the_vendored_tract_linalg() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lock = std::fs::read_to_string(root.join("Cargo.lock")).expect("Cargo.lock");
    let entry = lock
        .split("[[package]]")
        .find(|p| p.contains("name = \"tract-linalg\""))
        .expect("tract-linalg in Cargo.lock");
    // A path dependency has no `source` line; the registry's copy has one.
    assert!(
        !entry.contains("source ="),
        "Cargo.lock takes tract-linalg from a registry, not vendor/tract-linalg: {entry}"
    );
    let manifest = std::fs::read_to_string(root.join("Cargo.toml")).expect("Cargo.toml");
    assert!(manifest.contains("tract-linalg = { path = \"vendor/tract-linalg\" }"));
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

//! The artifacts this build embeds, as checked by `build.rs` against `models/manifest.toml`
//! (size and SHA-256; Git LFS pointers rejected).

/// One checked artifact.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Artifact {
    /// Manifest name.
    pub name: &'static str,
    /// Path relative to `models/`.
    pub path: &'static str,
    /// What it is (`calibration`, `onnx`, `weights`).
    pub kind: &'static str,
    /// SHA-256 of the file, lowercase hex.
    pub sha256: &'static str,
    /// Size in bytes.
    pub bytes: u64,
}

include!(concat!(env!("OUT_DIR"), "/manifest.rs"));

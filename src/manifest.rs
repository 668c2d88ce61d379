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

/// The manifest entry called `name`, if this build has one.
pub fn artifact(name: &str) -> Option<&'static Artifact> {
    ARTIFACTS.iter().find(|a| a.name == name)
}

#[cfg(all(test, feature = "device"))]
mod tests {
    #[test]
    fn the_embedded_default_calibration_is_the_checked_artifact() {
        let a = super::artifact("calib_egowholemocap_01_12").expect("manifest entry");
        assert_eq!(a.kind, "calibration");
        let embedded = crate::device::calib::EGOWHOLEMOCAP_01_12_JSON;
        assert_eq!(embedded.len() as u64, a.bytes);
        assert!(a.path.ends_with("egowholemocap_01_12.json"));
    }
}

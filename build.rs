//! Build script: checks every artifact in `models/` against `models/manifest.toml` before the
//! firmware embeds it.
//!
//! For each `[[artifact]]` entry it reads the file, rejects Git LFS pointer files (a clone
//! without LFS would otherwise embed a 130-byte text stub as a model), checks the size and
//! SHA-256, and writes `$OUT_DIR/manifest.rs`: a table of what is embedded, so the binary can
//! report the artifacts it was built with. A mismatch fails the build with a message naming the
//! file; `models/train/` says how to regenerate an artifact and update its entry.
use std::fmt::Write as _;
use std::path::Path;

use sha2::{Digest, Sha256};

#[derive(serde::Deserialize)]
struct Manifest {
    #[serde(default)]
    artifact: Vec<Artifact>,
}

#[derive(serde::Deserialize)]
struct Artifact {
    name: String,
    path: String,
    kind: String,
    sha256: String,
    bytes: u64,
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=models/manifest.toml");
    let manifest_path = Path::new("models/manifest.toml");
    let text = std::fs::read_to_string(manifest_path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", manifest_path.display()));
    let manifest: Manifest = toml::from_str(&text)
        .unwrap_or_else(|e| panic!("{} is malformed: {e}", manifest_path.display()));

    let mut table =
        String::from("/// Artifacts checked by build.rs against models/manifest.toml.\n");
    table.push_str("pub const ARTIFACTS: &[Artifact] = &[\n");
    for a in &manifest.artifact {
        let path = Path::new("models").join(&a.path);
        println!("cargo:rerun-if-changed={}", path.display());
        let bytes = std::fs::read(&path).unwrap_or_else(|e| {
            panic!(
                "manifest artifact {:?}: cannot read {}: {e}",
                a.name,
                path.display()
            )
        });
        if bytes.starts_with(b"version https://git-lfs") {
            panic!(
                "{} is a Git LFS pointer, not the artifact: fetch it with `git lfs pull`",
                path.display()
            );
        }
        if bytes.len() as u64 != a.bytes {
            panic!(
                "{}: {} bytes on disk, manifest says {}",
                path.display(),
                bytes.len(),
                a.bytes
            );
        }
        let digest = Sha256::digest(&bytes);
        let hex = digest.iter().fold(String::new(), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        });
        if hex != a.sha256 {
            panic!(
                "{}: sha256 {hex} does not match the manifest's {} (regenerate the artifact or \
                 update models/manifest.toml with how it was made)",
                path.display(),
                a.sha256
            );
        }
        let _ = writeln!(
            table,
            "    Artifact {{ name: {:?}, path: {:?}, kind: {:?}, sha256: {:?}, bytes: {} }},",
            a.name, a.path, a.kind, a.sha256, a.bytes
        );
    }
    table.push_str("];\n");
    let out = Path::new(&std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("manifest.rs");
    std::fs::write(&out, table).unwrap_or_else(|e| panic!("cannot write {}: {e}", out.display()));
}

//! Build script: checks every artifact in `models/` against `models/manifest.toml` before the
//! firmware embeds it.
//!
//! For each `[[artifact]]` entry it reads the file, rejects Git LFS pointer files (a clone
//! without LFS would otherwise embed a 130-byte text stub as a model), checks the size and
//! SHA-256, and writes `$OUT_DIR/manifest.rs`: a table of what is embedded, so the binary can
//! report the artifacts it was built with. A mismatch fails the build with a message naming the
//! file; `models/train/` says how to regenerate an artifact and update its entry.
//!
//! Then it embeds the motion priors: `models/prior/{local,global}_vae.safetensors` are parsed
//! (safetensors: u64 LE header length, JSON header, raw LE data), checked against the prior
//! contract (metadata format/frame/T/J, every tensor name, dtype F32, shape from the metadata's
//! `latent` and `hidden`, finite values, positive `norm.std`), and written to
//! `$OUT_DIR/prior_weights.rs` as `f32::from_bits` constants (bit-exact) with the sizes
//! `LOCAL_LATENT`, `LOCAL_HIDDEN`, ... Only the tensors the device runs are embedded (the
//! encoder's log-variance head is training-only). A missing file, or one not listed in the
//! manifest, fails the build.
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
    let listed: Vec<String> = manifest.artifact.iter().map(|a| a.path.clone()).collect();
    prior::embed(&listed);
    let out = Path::new(&std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("manifest.rs");
    std::fs::write(&out, table).unwrap_or_else(|e| panic!("cannot write {}: {e}", out.display()));
}

/// Parsing, contract checks and code generation for the motion-prior weights.
mod prior {
    use std::collections::BTreeMap;
    use std::fmt::Write as _;
    use std::path::Path;

    const T: usize = 10;
    const J: usize = 15;
    const C: usize = 3 * J;
    const FRAMES: [&str; 2] = ["local", "global"];

    /// Tensors embedded, with their shapes in terms of (H, D); the second list is checked only.
    fn shapes(h: usize, d: usize) -> Vec<(&'static str, Vec<usize>, bool)> {
        vec![
            ("norm.mean", vec![C], true),
            ("norm.std", vec![C], true),
            ("enc.conv0.w", vec![h, C, 3], true),
            ("enc.conv0.b", vec![h], true),
            ("enc.conv1.w", vec![h, h, 3], true),
            ("enc.conv1.b", vec![h], true),
            ("enc.mu.w", vec![d, h * T], true),
            ("enc.mu.b", vec![d], true),
            ("enc.lin.w", vec![d, T * C], true),
            ("enc.logvar.w", vec![d, h * T], false),
            ("enc.logvar.b", vec![d], false),
            ("dec.fc.w", vec![h * T, d], true),
            ("dec.fc.b", vec![h * T], true),
            ("dec.conv0.w", vec![h, h, 3], true),
            ("dec.conv0.b", vec![h], true),
            ("dec.conv1.w", vec![C, h, 3], true),
            ("dec.conv1.b", vec![C], true),
            ("dec.lin.w", vec![T * C, d], true),
        ]
    }

    #[derive(serde::Deserialize)]
    struct TensorInfo {
        dtype: String,
        shape: Vec<usize>,
        data_offsets: [usize; 2],
    }

    fn field_name(tensor: &str) -> String {
        tensor.replace('.', "_")
    }

    pub fn embed(listed: &[String]) {
        let mut code = String::from(
            "// Generated by build.rs from models/prior/*_vae.safetensors. Do not edit.\n\
             use super::net::{SeqVae, Weights};\n\n\
             const fn bits<const N: usize>(b: [u32; N]) -> [f32; N] {\n\
             \x20   let mut o = [0.0f32; N];\n\
             \x20   let mut i = 0;\n\
             \x20   while i < N {\n\
             \x20       o[i] = f32::from_bits(b[i]);\n\
             \x20       i += 1;\n\
             \x20   }\n\
             \x20   o\n\
             }\n\n",
        );
        for frame in FRAMES {
            let rel = format!("prior/{frame}_vae.safetensors");
            let path = Path::new("models").join(&rel);
            println!("cargo:rerun-if-changed={}", path.display());
            if !path.exists() {
                panic!(
                    "{} is missing: the motion priors are trained by models/train/ (see its README)",
                    path.display()
                );
            }
            if !listed.contains(&rel) {
                panic!("{} is not listed in models/manifest.toml", path.display());
            }
            let bytes = std::fs::read(&path)
                .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
            emit(&mut code, frame, &path, &bytes);
        }
        let out = Path::new(&std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"))
            .join("prior_weights.rs");
        std::fs::write(&out, code)
            .unwrap_or_else(|e| panic!("cannot write {}: {e}", out.display()));
    }

    fn emit(code: &mut String, frame: &str, path: &Path, bytes: &[u8]) {
        let fail = |msg: String| -> ! { panic!("{}: {msg}", path.display()) };
        if bytes.len() < 8 {
            fail(format!(
                "{} bytes, too short for a safetensors header",
                bytes.len()
            ));
        }
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
        if n > bytes.len() - 8 {
            fail(format!("header length {n} runs past the end of the file"));
        }
        let header: BTreeMap<String, serde_json::Value> = serde_json::from_slice(&bytes[8..8 + n])
            .unwrap_or_else(|e| fail(format!("header is not JSON: {e}")));
        let data = &bytes[8 + n..];
        let meta: BTreeMap<String, String> = match header.get("__metadata__") {
            Some(m) => serde_json::from_value(m.clone())
                .unwrap_or_else(|e| fail(format!("__metadata__ is not a string map: {e}"))),
            None => fail("no __metadata__".into()),
        };
        let get = |k: &str| -> &str {
            meta.get(k)
                .map(String::as_str)
                .unwrap_or_else(|| fail(format!("__metadata__ has no {k:?}")))
        };
        let expect = |k: &str, v: &str| {
            if get(k) != v {
                fail(format!(
                    "__metadata__ {k:?} is {:?}, the contract says {v:?}",
                    get(k)
                ));
            }
        };
        expect("format", "egopose-seqvae-v2");
        expect("frame", frame);
        expect("T", "10");
        expect("J", "15");
        let parse = |k: &str| -> usize {
            get(k).parse().ok().filter(|v| *v > 0).unwrap_or_else(|| {
                fail(format!(
                    "__metadata__ {k:?} = {:?} is not a positive integer",
                    get(k)
                ))
            })
        };
        let (d, h) = (parse("latent"), parse("hidden"));
        let slope: f32 = get("leaky_slope")
            .parse()
            .ok()
            .filter(|v: &f32| v.is_finite() && *v >= 0.0 && *v < 1.0)
            .unwrap_or_else(|| {
                fail(format!(
                    "leaky_slope {:?} is not in [0, 1)",
                    get("leaky_slope")
                ))
            });
        let fps: f64 = get("fps").parse().unwrap_or(f64::NAN);
        if fps != 25.0 {
            fail(format!(
                "fps {:?}: the solver's acceleration term assumes 25",
                get("fps")
            ));
        }
        let expected = shapes(h, d);
        for name in header.keys().filter(|k| *k != "__metadata__") {
            if !expected.iter().any(|(n, _, _)| n == name) {
                fail(format!(
                    "unexpected tensor {name:?} (not in the prior contract)"
                ));
            }
        }
        let up = frame.to_uppercase();
        let _ = writeln!(
            code,
            "/// Latent size `D` of the {frame} VAE (metadata `latent`)."
        );
        let _ = writeln!(code, "pub const {up}_LATENT: usize = {d};");
        let _ = writeln!(
            code,
            "/// Hidden width `H` of the {frame} VAE (metadata `hidden`)."
        );
        let _ = writeln!(code, "pub const {up}_HIDDEN: usize = {h};");
        let _ = writeln!(
            code,
            "/// LeakyReLU slope of the {frame} VAE (metadata `leaky_slope`)."
        );
        let _ = writeln!(
            code,
            "pub const {up}_LEAKY_SLOPE: f32 = f32::from_bits({:#010x});",
            slope.to_bits()
        );
        for key in ["seed", "train_clips", "git_recipe"] {
            let v = meta.get(key).cloned().unwrap_or_default();
            let _ = writeln!(code, "/// Metadata `{key}` of the {frame} VAE.");
            let _ = writeln!(code, "pub const {up}_{}: &str = {v:?};", key.to_uppercase());
        }
        let mut fields = String::new();
        for (name, shape, embed) in &expected {
            let info: TensorInfo = match header.get(*name) {
                Some(v) => serde_json::from_value(v.clone())
                    .unwrap_or_else(|e| fail(format!("tensor {name:?}: bad header entry: {e}"))),
                None => fail(format!("missing tensor {name:?}")),
            };
            if info.dtype != "F32" {
                fail(format!(
                    "tensor {name:?} is {}, the contract says F32",
                    info.dtype
                ));
            }
            if info.shape != *shape {
                fail(format!(
                    "tensor {name:?} has shape {:?}, the contract says {shape:?} (H = {h}, D = {d})",
                    info.shape
                ));
            }
            let count: usize = shape.iter().product();
            let [b, e] = info.data_offsets;
            if b > e || e > data.len() || e - b != 4 * count {
                fail(format!(
                    "tensor {name:?}: data_offsets [{b}, {e}] do not hold {count} f32 in {} data bytes",
                    data.len()
                ));
            }
            let vals: Vec<f32> = data[b..e]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect();
            if let Some(i) = vals.iter().position(|v| !v.is_finite()) {
                fail(format!("tensor {name:?} element {i} is not finite"));
            }
            if *name == "norm.std"
                && let Some(i) = vals.iter().position(|v| *v <= 0.0)
            {
                fail(format!("norm.std[{i}] = {} is not positive", vals[i]));
            }
            if !embed {
                continue;
            }
            let ident = format!("{up}_{}", field_name(name).to_uppercase());
            let _ = write!(code, "static {ident}: [f32; {count}] = bits([");
            for (i, v) in vals.iter().enumerate() {
                if i % 8 == 0 {
                    code.push_str("\n   ");
                }
                let _ = write!(code, " {:#010x},", v.to_bits());
            }
            code.push_str("\n]);\n");
            let _ = writeln!(fields, "        {}: &{ident},", field_name(name));
        }
        let _ = writeln!(
            code,
            "/// The {frame} VAE over the embedded weights (sizes from the file's metadata).\n\
             pub static {up}: SeqVae<'static, {up}_HIDDEN, {up}_LATENT> = match SeqVae::new(Weights {{\n\
             {fields}        leaky_slope: {up}_LEAKY_SLOPE,\n\
             }}) {{\n\
             \x20   Ok(v) => v,\n\
             \x20   Err(_) => panic!(\"embedded {frame} VAE weights do not match their sizes\"),\n\
             }};\n"
        );
    }
}

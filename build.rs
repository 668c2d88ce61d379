//! Build script: later embeds the model artifacts from `models/` (checked against
//! `models/manifest.toml`); for now it only declares what it watches.
fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=models");
}

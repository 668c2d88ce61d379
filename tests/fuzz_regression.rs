//! Replays every committed fuzz input through its target's harness (`fuzz/harness.rs`, the same
//! code libFuzzer drives): the corpora in `fuzz/corpus/TARGET/` and every crash found, kept in
//! `fuzz/regressions/TARGET/`. Bounded time, stable toolchain; the fuzzing itself is
//! `cargo +nightly fuzz run TARGET` in `fuzz/` (docs/reliability.md, "Fuzzing").
#![cfg(feature = "tools")]

#[path = "../fuzz/harness.rs"]
mod harness;

use std::path::Path;

/// A target's harness.
type Harness = fn(&[u8]);

const TARGETS: &[(&str, Harness)] = &[
    ("calib", harness::calib),
    ("bvh", harness::bvh),
    ("deepmimic", harness::deepmimic),
    ("mcap", harness::mcap),
    ("wire", harness::wire),
    ("onnx", harness::onnx),
    ("config", harness::config),
    ("vo_datagram", harness::vo_datagram),
    ("iio", harness::iio),
    ("osc", harness::osc),
    ("text_inputs", harness::text_inputs),
];

fn inputs(dir: &Path) -> Vec<std::path::PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<_> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.is_file()
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    v.sort();
    v
}

#[test]
fn every_corpus_file_and_crash_replays_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut total = 0;
    for (name, run) in TARGETS {
        let corpus = inputs(&root.join("corpus").join(name));
        let crashes = inputs(&root.join("regressions").join(name));
        assert!(!corpus.is_empty(), "fuzz/corpus/{name} is empty");
        for p in corpus.iter().chain(&crashes) {
            let data = std::fs::read(p).unwrap();
            run(&data);
        }
        println!(
            "{name}: {} corpus inputs, {} crashes replayed",
            corpus.len(),
            crashes.len()
        );
        total += corpus.len() + crashes.len();
    }
    println!("{total} inputs");
}

/// The crashes fuzzing found, each answered by an error that names what was wrong.
#[test]
fn the_crashes_found_are_clear_errors() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions");
    // A Metadata record whose map key claims 2.3 GB: the mcap crate would have allocated it.
    for p in inputs(&root.join("mcap")) {
        let rec = egopose::hal::recording::Recording::from_bytes(std::fs::read(&p).unwrap());
        let msg = match rec {
            Ok(r) => r.damage().map(|d| d.to_string()).unwrap_or_default(),
            Err(e) => e.to_string(),
        };
        println!("{}: {msg}", p.display());
        assert!(msg.contains("claims"), "{}: {msg}", p.display());
    }
    // A graph output that no node produces (tract panicked indexing its name table), a Reduce
    // with an axis out of range (tract panicked in shape inference).
    let calib = egopose::camera::Calibration::default_egowholemocap();
    for p in inputs(&root.join("onnx")) {
        let bytes = std::fs::read(&p).unwrap();
        let Err(e) = egopose::device::tract::TractModel::from_onnx_bytes(&bytes, "crash", &calib)
        else {
            panic!("{}: a malformed model was accepted", p.display());
        };
        println!("{}: {e}", p.display());
    }
}

//! Golden replays, in the manner of PX4's change indication: the bundled session (`egopose sim`
//! of the bundled CMU 131_01 walk, seed 1: the demo's session) replayed through the device loop
//! must give exactly the records committed in `tests/data/golden/`. A change in output is a diff
//! someone must explain; `EGOPOSE_BLESS=1 cargo test --test golden_replay` rewrites the files
//! after such a change (and the commit says why).
//!
//! Three replays: the noisy detector (mode b) with the fused camera, full method and raw; the
//! shipped CNN in tract (f32, mode a) with the fused camera, full method. Every field of every
//! record is compared bit for bit: sequence, time, status, joints, confidences and the camera
//! pose the record was lifted with. The noisy replays are pure Rust and exact on any x86-64.
//! tract picks its matrix kernels at run time by CPU feature, so the CNN's records are exact only
//! on a CPU with the golden's features (`cpu` line of the file); elsewhere the statuses must
//! match and the joints agree within 1 mm.
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

use egopose::camera::Calibration;
use egopose::device::clock::MonotonicClock;
use egopose::device::run::{Device, run};
use egopose::device::sink::{Collect, SinkSet};
use egopose::device::tract::{Precision, TractModel};
use egopose::fusion::{Fusion, FusionConfig};
use egopose::hal::recording::Recording;
use egopose::hal::{PoseRecord, TrackStatus};
use egopose::local::LocalModel;
use egopose::pipeline::{Config, Pipeline, Variant, heatmap_ring};
use egopose::tools::sim::detector::{NoisyConfig, NoisyDetector};
use egopose::tools::truth::JointTruth;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden")
}

/// The demo's session: `egopose sim` of the bundled walk, seed 1, every frame.
fn session() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("golden_replay");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("walk.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(["sim", "--seed", "1", "--out", out.to_str().unwrap()])
        .output()
        .expect("running egopose sim");
    assert!(
        o.status.success(),
        "egopose sim failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// The CPU features tract's kernel choice depends on.
fn cpu_features() -> String {
    let mut f = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        for (name, on) in [
            ("avx2", std::arch::is_x86_feature_detected!("avx2")),
            ("fma", std::arch::is_x86_feature_detected!("fma")),
            ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
        ] {
            if on {
                f.push(name);
            }
        }
    }
    format!("{} {}", std::env::consts::ARCH, f.join(","))
}

fn status_text(s: TrackStatus) -> String {
    match s {
        TrackStatus::Tracked => "tracked".into(),
        TrackStatus::Coasting => "coasting".into(),
        TrackStatus::Invalid(r) => format!("invalid:{}", r.as_str()),
    }
}

/// One line per record: `seq t_ns status | 15 confidences | 45 joint coordinates | camera`
/// (`-` or `px py pz qx qy qz qw`), each f32 in its shortest round-trip decimal.
fn render(records: &[PoseRecord]) -> String {
    let mut s = String::new();
    for r in records {
        write!(s, "{} {} {} |", r.seq, r.t_ns, status_text(r.status)).unwrap();
        for c in r.confidence {
            write!(s, " {c}").unwrap();
        }
        s.push_str(" |");
        for v in r.joints_world.as_flattened() {
            write!(s, " {v}").unwrap();
        }
        s.push_str(" |");
        match r.camera {
            None => s.push_str(" -"),
            Some(c) => {
                for v in c.p_world_cam.iter().chain(&c.q_world_cam) {
                    write!(s, " {v}").unwrap();
                }
            }
        }
        s.push('\n');
    }
    s
}

#[derive(Debug, PartialEq)]
struct Line {
    head: String,
    values: Vec<f32>,
    has_camera: bool,
}

fn parse(text: &str) -> Vec<Line> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut parts = l.split(" | ");
            let head = parts.next().unwrap().trim_end_matches(" |").to_string();
            let mut values = Vec::new();
            let mut has_camera = true;
            for p in parts {
                for v in p.split_whitespace() {
                    if v == "-" {
                        has_camera = false;
                    } else {
                        values.push(v.parse::<f32>().unwrap());
                    }
                }
            }
            Line {
                head,
                values,
                has_camera,
            }
        })
        .collect()
}

/// Compares `got` with the golden file `name`, or writes it under `EGOPOSE_BLESS=1`. `exact`:
/// bit for bit; otherwise same heads and values within `tol`.
fn check(name: &str, got: &str, exact_on_any_cpu: bool) {
    let path = golden_dir().join(name);
    let cpu = cpu_features();
    if std::env::var_os("EGOPOSE_BLESS").is_some() {
        std::fs::create_dir_all(golden_dir()).unwrap();
        std::fs::write(&path, format!("# cpu {cpu}\n{got}")).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (EGOPOSE_BLESS=1 writes it)", path.display()));
    let golden_cpu = want
        .lines()
        .next()
        .and_then(|l| l.strip_prefix("# cpu "))
        .unwrap_or("");
    let exact = exact_on_any_cpu || golden_cpu == cpu;
    let (w, g) = (parse(&want), parse(got));
    assert_eq!(w.len(), g.len(), "{name}: record count");
    let mut worst = 0.0f32;
    for (k, (a, b)) in w.iter().zip(&g).enumerate() {
        assert_eq!(a.head, b.head, "{name}: record {k}: seq, time or status");
        assert_eq!(a.has_camera, b.has_camera, "{name}: record {k}: camera");
        assert_eq!(a.values.len(), b.values.len(), "{name}: record {k}");
        for (i, (x, y)) in a.values.iter().zip(&b.values).enumerate() {
            if exact {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "{name}: record {k} ({}), value {i}: golden {x}, now {y}",
                    a.head
                );
            } else {
                worst = worst.max((x - y).abs());
            }
        }
    }
    if !exact {
        eprintln!("{name}: golden from cpu {golden_cpu:?}, this is {cpu:?}: worst |diff| {worst}");
        assert!(worst <= 1e-3, "{name}: worst |diff| {worst} above 1 mm");
    }
}

/// The bundled session through the device's loop, every record collected.
fn replay<M: LocalModel>(rec: &Recording, cfg: &Config, model: M) -> Vec<PoseRecord> {
    let calib = Calibration::default_egowholemocap();
    let mut ring = heatmap_ring();
    let tracker = Fusion::new(&FusionConfig::default());
    let mut pipe = Box::new(Pipeline::new(cfg, &calib, model, tracker, &mut ring));
    let mut all = Collect::default();
    let mut sinks = SinkSet::new();
    sinks.add("records", &mut all);
    let out = run(
        &mut Device::from(rec.replay()),
        &mut pipe,
        &mut sinks,
        &MonotonicClock,
        &mut (),
    );
    assert_eq!(out.frame_fault, None);
    assert_eq!(out.records, pipe.counters().records);
    drop(sinks);
    all.0
}

fn run_noisy(rec: &Recording, variant: Variant) -> Vec<PoseRecord> {
    let calib = Calibration::default_egowholemocap();
    let truth = JointTruth::from_ground_truth(rec.ground_truth());
    let det = NoisyDetector::new(&calib, NoisyConfig::MO2CAP2, 1, truth);
    let cfg = Config {
        variant,
        ..Config::DEFAULT
    };
    replay(rec, &cfg, det)
}

fn run_model(rec: &Recording) -> Vec<PoseRecord> {
    let calib = Calibration::default_egowholemocap();
    let model = TractModel::from_embedded(Precision::F32, &calib).unwrap();
    replay(rec, &Config::DEFAULT, model)
}

#[test]
fn bundled_session_replays_to_the_golden_records() {
    let rec = Recording::open(session()).unwrap();
    assert_eq!(rec.frame_count(), 207);
    check(
        "noisy_fused_full.txt",
        &render(&run_noisy(&rec, Variant::Full)),
        true,
    );
    check(
        "noisy_fused_raw.txt",
        &render(&run_noisy(&rec, Variant::Raw)),
        true,
    );
    check("model_f32_fused_full.txt", &render(&run_model(&rec)), false);
}

//! `egopose replay REC.mcap --out poses.csv`: the firmware's pipeline over a recording, exactly
//! as on the device: the device's one loop ([`egopose::device::run`]) with the recording's
//! sources and clock.
//!
//! Writes the pose CSV (ARCHITECTURE.md format, one row per captured frame or missing frame),
//! optionally the recording's ground truth in the same format (`--gt`), and TUM trajectories
//! (`t x y z qx qy qz qw`, t in seconds) of the camera the pipeline used and of the true camera
//! (`--traj`, `--gt-traj`). `--variant` and `--detector` select the row of the paper's table,
//! so any outside tool can recompute it from the files. Prints the ledger (records = frames +
//! gaps), throughput, the per-frame `step` time distribution and the peak RSS. A damaged
//! recording (a file cut by a power loss) is replayed up to the damage: its records are
//! written, then the command says where the damage starts and exits with an error.
use std::cell::Cell;
use std::ffi::OsString;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use egopose::camera::Calibration;
use egopose::device::avatar_out::AvatarOutputs;
use egopose::device::clock::MonotonicClock;
use egopose::device::csv::{PoseRow, write_pose_csv};
use egopose::device::run::{Device, Observer, Outcome, run as run_loop};
use egopose::device::session::{fusion_config, pipeline_settings, wearer_bone_lengths};
use egopose::device::settings::Settings;
use egopose::device::sink::{CsvSink, SinkSet, TumSink};
use egopose::device::tract::{LOCAL_PRECISION_KEY, Precision, PrecisionPolicy, load_embedded};
use egopose::device::tum::write_pose;
use egopose::fusion::{Fusion, FusionConfig};
use egopose::hal::faults::{FaultCounts, FaultyFrames, FaultyImu, FaultyVo};
use egopose::hal::recording::Recording;
use egopose::hal::{Frame, PoseRecord, PoseSink, TrackStatus};
use egopose::local::LocalModel;
#[cfg(feature = "tools")]
use egopose::local::{HEATMAP_SIDE, J};
use egopose::pipeline::{CameraTracker, Config, Counters, Pipeline, Variant, heatmap_ring};
#[cfg(feature = "tools")]
use egopose::tools::detections::{
    CaptureDetections, DetectionsModel, read_detections, write_detections,
};
#[cfg(feature = "tools")]
use egopose::tools::sim::detector::{NoisyConfig, NoisyDetector};
#[cfg(feature = "tools")]
use egopose::tools::truth::{JointTruth, TruthCamera};

const USAGE: &str = "\
usage: egopose replay REC.mcap --out poses.csv [options]
  --out FILE           pose CSV of the pipeline's records (required)
  --gt FILE            also write the recording's ground truth as a pose CSV
  --traj FILE          TUM trajectory of the camera poses the pipeline lifted with
  --gt-traj FILE       TUM trajectory of the true camera
  --vmc HOST:PORT      also send each record's avatar frame over VMC (OSC over UDP; VMC's
                       port is 39539), at the recording's pace (docs/output.md)
  --jsonl TARGET       also write each record as a JSON line: a FILE, or udp:HOST:PORT
  --bvh FILE           also write the avatar as a BVH motion file, one frame per record
  --variant V          raw | smooth | no-local | no-global | full (default full)
  --smooth-sigma X     the smooth row's Gaussian width, frames (default 2, tuned; within a segment)
  --detector D         model (default): the shipped local CNN in tract on the recorded frames
                       (evaluation mode a); noisy: synthesised from the ground truth (mode b)
  --detections FILE    any detector's per-frame output as the local model: a CSV of
                       frame,t_ns,j0_u,j0_v,j0_depth,j0_conf,...,j14_conf (docs/detections.md)
  --heatmaps FILE      with --detections: the detector's heatmaps, a float32 .npy of shape
                       [rows, 15, 64, 64], decoded instead of Gaussians drawn at the CSV's joints
  --write-detections FILE
                       also write the local model's decoded output in that form (raw peaks)
  --write-heatmaps FILE
                       with --write-detections: also the model's heatmaps, in --heatmaps form
  --precision P        the model's precision: f32, int8, or auto (the faster on this CPU,
                       timed at start-up as the board does; the log says which). Default: the
                       one the live run used (a tee's local_precision), else f32, so tables
                       reproduce on any CPU
  --confidence C       calibrated (default): the records' per-joint confidence is the shipped
                       model's calibration (probability within 100 mm, models/local/
                       confidence.json); raw: the heatmap peak heights (to refit the map)
  --camera C           fused (default): the ESKF over the recording's IMU and VO, as on the
                       device; truth: the recording's true camera poses (an oracle)
  --hop N              frames between segment solves, 1..10 (default: the recording's
                       pipeline_hop, as the live run that recorded it used; else 5)
  --prepad, --no-prepad
                       start the segment ring with copies of its first frame, so that no
                       frame waits for the ring to fill (README, Latency; default: the
                       recording's pipeline_prepad, else off)
  --seed N             the noisy detector's seed (default 1)
  --noise-scale X      multiply the noisy detector's noise levels (default 1)
  --calib FILE         the calibration (default: the recording's, if it is the shipped one)
  --anchor             the global solve sees the overlap's emitted poses (measured worse; off)
  --global-w NAME=X    a weight of the global solve (pose, accel, bone, latent, pose_robust:
                       the pose term's Cauchy scale in metres, 0 for plain least squares,
                       default 0.2; units in egopose::solve), e.g. --global-w pose=4; repeatable
  --local-w NAME=X     the same for the local solve (also heatmap, and pose_floor: the share of
                       the pose weight a joint of confidence 0 keeps)
  --local-iterations N the local solve's Levenberg-Marquardt steps (default 1)
  --pose-weights W     confidence (default) | visibility: what weighs a joint's pose term in
                       the local solve when --local-w pose_floor is under 1 (the model's
                       P(visible) instead of its confidence; measured, not adopted)
  --bone-lengths L0,...,L13
                       hold the bone term to these lengths (metres, skeleton::BONES order: the
                       wearer's own) instead of each segment's mean (default: the recording's
                       wearer_bone_lengths, from the live run's [wearer] config, else none)
  --bone-lengths-in local|global|both
                       which solves --bone-lengths applies to (default both)
  --faults SPEC        inject faults, comma-separated: camera KIND@FRAME[+COUNT] (drop, dup,
                       black, white, size, back, stall, tjump) and drop~P; IMU
                       imu-gap|imu-sat|imu-nan|imu-inf|imu-order@S+S, gyro-bias@S:RAD_PER_S,
                       imu-skew@S:MS; VO vo-lost@S+S, vo-rate@S+S:HZ, vo-reset@S, vo-none
                       (seconds from the stream's start), e.g. black@100+10,imu-gap@6+1
                       (docs/reliability.md)
  --fault-seed N       seed of the random faults (default 1)
  --fusion-set NAME=X  override a filter setting (egopose::fusion::FusionConfig's field), e.g.
                       --fusion-set recover_poses=5; repeatable
  --no-progress        no progress bar";

struct Opts {
    rec: PathBuf,
    out: PathBuf,
    gt: Option<PathBuf>,
    traj: Option<PathBuf>,
    gt_traj: Option<PathBuf>,
    vmc: Option<String>,
    jsonl: Option<String>,
    bvh: Option<PathBuf>,
    variant: Variant,
    detector: String,
    /// `None`: the recording's `local_precision`, else f32.
    precision: Option<PrecisionPolicy>,
    /// `--confidence raw`: the model's raw peaks, no calibration.
    raw_confidence: bool,
    /// `--smooth-sigma X`.
    smooth_sigma: Option<f32>,
    /// `--detections FILE`: a detector's output as the local model.
    detections: Option<PathBuf>,
    /// `--write-detections FILE`.
    write_detections: Option<PathBuf>,
    /// `--heatmaps FILE` (with `--detections`).
    heatmaps: Option<PathBuf>,
    /// `--write-heatmaps FILE` (with `--write-detections`).
    write_heatmaps: Option<PathBuf>,
    camera: String,
    /// `--hop`, else the recording's `pipeline_hop`, else the default.
    hop: Option<usize>,
    /// `--prepad` / `--no-prepad`, else the recording's `pipeline_prepad`, else the default.
    prepad: Option<bool>,
    seed: u64,
    noise_scale: f32,
    calib: Option<PathBuf>,
    progress: bool,
    faults: egopose::hal::faults::FaultPlan,
    /// `--fusion-set NAME=X` overrides of the filter's settings.
    fusion_set: Vec<String>,
    fault_spec: String,
    fault_seed: u64,
    anchor: bool,
    global_w: egopose::solve::Weights,
    local_w: egopose::solve::Weights,
    local_iterations: Option<u32>,
    pose_weights_from_visibility: bool,
    bone_lengths: Option<[f32; egopose::skeleton::NUM_BONES]>,
    bone_lengths_in: (bool, bool),
}

/// The recording's frame period: the median spacing of its first 101 frames' times (the
/// pipeline's nominal period when it has fewer than two frames).
fn frame_period_ns(rec: &Recording) -> i64 {
    let t: Vec<i64> = rec.frames().take(101).map(|f| f.t_ns()).collect();
    let mut dt: Vec<i64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0)
        .collect();
    dt.sort_unstable();
    dt.get(dt.len() / 2)
        .copied()
        .unwrap_or(Config::DEFAULT.frame_period_ns)
}

fn parse(args: Vec<OsString>) -> Result<Option<Opts>> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args);
    let mut rec = None;
    let mut o = Opts {
        rec: PathBuf::new(),
        out: PathBuf::new(),
        gt: None,
        traj: None,
        gt_traj: None,
        vmc: None,
        jsonl: None,
        bvh: None,
        variant: Variant::Full,
        detector: "model".into(),
        precision: None,
        raw_confidence: false,
        smooth_sigma: None,
        detections: None,
        write_detections: None,
        heatmaps: None,
        write_heatmaps: None,
        camera: "fused".into(),
        hop: None,
        prepad: None,
        seed: 1,
        noise_scale: 1.0,
        calib: None,
        progress: true,
        faults: Default::default(),
        fusion_set: Vec::new(),
        fault_spec: String::new(),
        fault_seed: 1,
        anchor: false,
        global_w: Config::DEFAULT.global.weights,
        local_w: Config::DEFAULT.local.weights,
        local_iterations: None,
        pose_weights_from_visibility: false,
        bone_lengths: None,
        bone_lengths_in: (true, true),
    };
    let mut out = None;
    while let Some(arg) = p.next()? {
        match arg {
            Value(v) if rec.is_none() => rec = Some(PathBuf::from(v)),
            Long("out") => out = Some(PathBuf::from(p.value()?)),
            Long("gt") => o.gt = Some(p.value()?.into()),
            Long("traj") => o.traj = Some(p.value()?.into()),
            Long("gt-traj") => o.gt_traj = Some(p.value()?.into()),
            Long("vmc") => o.vmc = Some(p.value()?.string()?),
            Long("jsonl") => o.jsonl = Some(p.value()?.string()?),
            Long("bvh") => o.bvh = Some(p.value()?.into()),
            Long("variant") => {
                let v: String = p.value()?.parse()?;
                o.variant = Variant::parse(&v).with_context(|| {
                    format!("--variant {v:?}: expected raw, smooth, no-local, no-global or full")
                })?;
            }
            Long("detector") => o.detector = p.value()?.parse()?,
            Long("detections") => o.detections = Some(p.value()?.into()),
            Long("write-detections") => o.write_detections = Some(p.value()?.into()),
            Long("heatmaps") => o.heatmaps = Some(p.value()?.into()),
            Long("write-heatmaps") => o.write_heatmaps = Some(p.value()?.into()),
            Long("precision") => {
                o.precision = Some(
                    p.value()?
                        .to_string_lossy()
                        .parse()
                        .map_err(|e: String| anyhow::anyhow!("--{e}"))?,
                );
            }
            Long("confidence") => {
                o.raw_confidence = match p.value()?.to_string_lossy().as_ref() {
                    "calibrated" => false,
                    "raw" => true,
                    other => bail!("--confidence {other:?}: expected calibrated or raw"),
                }
            }
            Long("camera") => o.camera = p.value()?.parse()?,
            Long("hop") => o.hop = Some(p.value()?.parse()?),
            Long("prepad") => o.prepad = Some(true),
            Long("no-prepad") => o.prepad = Some(false),
            Long("faults") => o.fault_spec = p.value()?.string()?,
            Long("fault-seed") => o.fault_seed = p.value()?.parse()?,
            Long("seed") => o.seed = p.value()?.parse()?,
            Long("noise-scale") => o.noise_scale = p.value()?.parse()?,
            Long("calib") => o.calib = Some(p.value()?.into()),
            Long("no-progress") => o.progress = false,
            Long("anchor") => o.anchor = true,
            Long("smooth-sigma") => {
                let v: f32 = p.value()?.parse()?;
                if !(v.is_finite() && v > 0.0) {
                    bail!("--smooth-sigma {v}: must be a positive number of frames");
                }
                o.smooth_sigma = Some(v);
            }
            Long("global-w") => o.global_w.assign(&p.value()?.string()?)?,
            Long("local-w") => o.local_w.assign(&p.value()?.string()?)?,
            Long("pose-weights") => {
                o.pose_weights_from_visibility = match p.value()?.string()?.as_str() {
                    "confidence" => false,
                    "visibility" => true,
                    other => bail!("--pose-weights {other:?}: expected confidence or visibility"),
                }
            }
            Long("local-iterations") => o.local_iterations = Some(p.value()?.parse()?),
            Long("bone-lengths") => {
                let v: String = p.value()?.parse()?;
                o.bone_lengths = Some(parse_bone_lengths(&v)?);
            }
            Long("bone-lengths-in") => {
                let v: String = p.value()?.parse()?;
                o.bone_lengths_in = match v.as_str() {
                    "local" => (true, false),
                    "global" => (false, true),
                    "both" => (true, true),
                    _ => anyhow::bail!("--bone-lengths-in {v:?}: expected local, global or both"),
                };
            }
            Long("fusion-set") => o.fusion_set.push(p.value()?.string()?),
            Long("help") | Short('h') => {
                println!("{USAGE}");
                return Ok(None);
            }
            _ => bail!("{}\n{USAGE}", arg.unexpected()),
        }
    }
    o.rec = rec.with_context(|| format!("no recording given\n{USAGE}"))?;
    o.faults = egopose::hal::faults::FaultPlan::parse(&o.fault_spec, o.fault_seed)
        .map_err(|e| anyhow::anyhow!("--faults: {e}"))?;
    o.out = out.with_context(|| format!("--out FILE is required\n{USAGE}"))?;
    if let Some(h) = o.hop.filter(|h| !(1..=egopose::pipeline::B).contains(h)) {
        bail!("--hop {h}: must be 1..={}", egopose::pipeline::B);
    }
    if o.detector != "noisy" && o.detector != "model" {
        bail!("--detector {:?}: expected model or noisy", o.detector);
    }
    if o.camera != "truth" && o.camera != "fused" {
        bail!("--camera {:?}: expected fused or truth", o.camera);
    }
    if o.detections.is_some() {
        if o.detector != "model" {
            bail!("--detections replaces the detector: give it without --detector");
        }
        o.detector = "file".into();
    }
    if o.heatmaps.is_some() && o.detections.is_none() {
        bail!("--heatmaps goes with --detections (row i of each is the same frame)");
    }
    if o.write_heatmaps.is_some() && o.write_detections.is_none() {
        bail!("--write-heatmaps goes with --write-detections (row i of each is the same frame)");
    }
    if !cfg!(feature = "tools") && (o.detections.is_some() || o.write_detections.is_some()) {
        bail!(
            "--detections and --write-detections are evaluation tools: this is a device build \
             (build with feature `tools`)"
        );
    }
    if !cfg!(feature = "tools") && (o.detector == "noisy" || o.camera == "truth") {
        bail!(
            "--detector noisy and --camera truth are evaluation tools: this is a device build \
             (build with feature `tools`)"
        );
    }
    if !(o.noise_scale.is_finite() && o.noise_scale >= 0.0) {
        bail!("--noise-scale {}: must be >= 0", o.noise_scale);
    }
    Ok(Some(o))
}

/// Runs `egopose replay`.
pub fn run(args: Vec<OsString>) -> Result<()> {
    let Some(mut o) = parse(args)? else {
        return Ok(());
    };
    let rec = Recording::open(&o.rec).with_context(|| format!("opening {}", o.rec.display()))?;
    let calib = calibration(&rec, o.calib.as_deref(), &o.rec)?;
    if rec.ground_truth().is_empty() && (o.detector == "noisy" || o.camera == "truth") {
        bail!(
            "{}: no /ground_truth channel: the noisy detector and the truth camera need it",
            o.rec.display()
        );
    }
    let session = rec.session().cloned().unwrap_or_default();
    let mut fusion =
        fusion_config(&session).map_err(|e| anyhow::anyhow!("{}: {e}", o.rec.display()))?;
    for kv in &o.fusion_set {
        fusion
            .assign(kv)
            .with_context(|| format!("--fusion-set {kv}"))?;
    }
    let (hop, prepad) =
        pipeline_settings(&session).map_err(|e| anyhow::anyhow!("{}: {e}", o.rec.display()))?;
    o.hop = o.hop.or(hop);
    o.prepad = o.prepad.or(prepad);
    let bones =
        wearer_bone_lengths(&session).map_err(|e| anyhow::anyhow!("{}: {e}", o.rec.display()))?;
    o.bone_lengths = o.bone_lengths.or(bones);
    let cfg = Config {
        variant: o.variant,
        hop: o.hop.unwrap_or(Config::DEFAULT.hop),
        prepad: o.prepad.unwrap_or(Config::DEFAULT.prepad),
        anchor_emitted: o.anchor,
        smooth_sigma_frames: o
            .smooth_sigma
            .unwrap_or(Config::DEFAULT.smooth_sigma_frames),
        frame_period_ns: frame_period_ns(&rec),
        pose_weights_from_visibility: o.pose_weights_from_visibility,
        local: egopose::solve::Config {
            weights: o.local_w,
            iterations: o
                .local_iterations
                .unwrap_or(Config::DEFAULT.local.iterations),
            bone_lengths: o.bone_lengths.filter(|_| o.bone_lengths_in.0),
            ..Config::DEFAULT.local
        },
        global: egopose::solve::Config {
            weights: o.global_w,
            bone_lengths: o.bone_lengths.filter(|_| o.bone_lengths_in.1),
            ..Config::DEFAULT.global
        },
        ..Config::DEFAULT
    };
    let res = match o.detector.as_str() {
        #[cfg(feature = "tools")]
        "noisy" => {
            let base = NoisyConfig::MO2CAP2;
            let noisy = NoisyConfig {
                sigma_m: base.sigma_m * o.noise_scale,
                outlier_prob: (base.outlier_prob * o.noise_scale).min(1.0),
                ..base
            };
            let truth = JointTruth::from_ground_truth(rec.ground_truth());
            let detector = NoisyDetector::new(&calib, noisy, o.seed, truth);
            with_capture(&o, &rec, &calib, &cfg, &fusion, detector)?
        }
        #[cfg(feature = "tools")]
        "file" => {
            let path = o.detections.as_deref().expect("set with the detector");
            let rows = read_detections(path)?;
            let mut model = DetectionsModel::new(rows, &calib);
            if let Some(h) = &o.heatmaps {
                let maps = egopose::tools::npy::F32Rows::open(h, &[J, HEATMAP_SIDE, HEATMAP_SIDE])?;
                model = model
                    .with_heatmaps(maps, &h.display().to_string())
                    .map_err(anyhow::Error::msg)?;
            }
            let missing = model.check_frames(
                rec.frames().map(|f| (f.seq(), f.t_ns())),
                &path.display().to_string(),
            )?;
            eprintln!(
                "{}: detections for {} of {} frames (the others: invalid:model_failure)",
                path.display(),
                rec.frame_count().saturating_sub(missing),
                rec.frame_count()
            );
            with_capture(&o, &rec, &calib, &cfg, &fusion, model)?
        }
        _ => {
            let policy = match (o.precision, session.get(LOCAL_PRECISION_KEY)) {
                (Some(p), _) => p,
                (None, Some(name)) => {
                    let p: Precision = name.parse().map_err(|e: String| {
                        anyhow::anyhow!("{}: session {LOCAL_PRECISION_KEY}: {e}", o.rec.display())
                    })?;
                    log::info!(
                        "{}: the live run used the {} model; replaying with it (--precision to change)",
                        o.rec.display(),
                        p.name()
                    );
                    PrecisionPolicy::Fixed(p)
                }
                (None, None) => PrecisionPolicy::Fixed(Precision::F32),
            };
            let (mut model, _) =
                load_embedded(policy, &calib).context("loading the embedded local model")?;
            if o.raw_confidence {
                model.set_confidence_map(None);
                log::info!("--confidence raw: the records carry the heatmap peaks");
            }
            with_capture(&o, &rec, &calib, &cfg, &fusion, model)?
        }
    };
    if let Some(p) = &o.gt {
        let rows: Vec<PoseRow> = rec
            .ground_truth()
            .iter()
            .map(|g| PoseRow {
                frame: g.seq,
                t_ns: g.t_ns,
                status: TrackStatus::Tracked,
                joints_world: g.joints_world,
            })
            .collect();
        let mut rows = rows;
        rows.sort_by_key(|r| r.frame);
        let f = create(p)?;
        write_pose_csv(f, &rows).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &o.gt_traj {
        let mut w = create(p)?;
        let mut gt = rec.ground_truth().to_vec();
        gt.sort_by_key(|g| g.seq);
        for g in &gt {
            write_pose(
                &mut w,
                g.t_ns,
                g.p_world_cam.map(f64::from),
                g.q_world_cam.map(f64::from),
            )
            .with_context(|| format!("writing {}", p.display()))?;
        }
        w.flush()
            .with_context(|| format!("writing {}", p.display()))?;
    }
    println!("{}", summary(&o, &res));
    if let Some(f) = &res.outcome.frame_fault {
        bail!(
            "{}: the recording is damaged after {} frames; their {} records are in {} ({})",
            o.rec.display(),
            f.after_frames,
            res.outcome.records,
            o.out.display(),
            f.message
        );
    }
    Ok(())
}

/// What a replay produced.
struct Replayed {
    /// What the camera tracker saw and did (the filter's counters), if it says.
    camera: Option<String>,
    outcome: Outcome,
    counters: Counters,
    /// Compute time of each frame's tick, ns.
    step_ns: Vec<i64>,
    /// The camera faults injected (`--faults`).
    faults: FaultCounts,
    /// IMU samples dropped and changed, VO poses dropped and moved (`--faults`).
    sample_faults: ((u64, u64), (u64, u64)),
    /// Each record's wait from its frame's time to the tick that emitted it (replay clock), ns.
    wait_ns: Vec<i64>,
    wall_s: f64,
}

/// Times each record against the `now` of the tick that emitted it (the replay clock's, which
/// [`Progress`] notes as each frame goes in): the wait for its segment, without compute.
struct Waits {
    now: Rc<Cell<i64>>,
    wait_ns: Vec<i64>,
}

impl PoseSink for Waits {
    type Error = core::convert::Infallible;
    fn send(&mut self, r: &PoseRecord) -> Result<(), Self::Error> {
        self.wait_ns.push(self.now.get() - r.t_ns);
        Ok(())
    }
}

/// The replay's observer: each tick's time, and a progress line on stderr every 2 s.
struct Progress {
    step_ns: Vec<i64>,
    /// The `now` of the tick under way.
    now: Rc<Cell<i64>>,
    total: usize,
    show: bool,
    started: Instant,
    last_shown: Instant,
}

impl Observer for Progress {
    fn frame_in(&mut self, _frame: &Frame<'_>, now_ns: i64) {
        self.now.set(now_ns);
    }
    fn frame_done(&mut self, frames: u64, step_ns: i64) {
        self.step_ns.push(step_ns);
        if self.show && self.last_shown.elapsed().as_secs_f64() >= 2.0 {
            self.last_shown = Instant::now();
            let rate = frames as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
            let eta = (self.total as f64 - frames as f64).max(0.0) / rate.max(1e-9);
            eprint!(
                "\rreplay: {frames}/{} frames, {rate:.0} frames/s, eta {eta:.0} s ",
                self.total
            );
        }
    }
}

impl Progress {
    fn finish(&self) {
        if self.show && self.last_shown > self.started {
            eprint!("\r{:60}\r", "");
        }
    }
}

/// The camera tracker's line of the summary.
trait DescribeCamera {
    fn describe(&self) -> Option<String>;
}

impl DescribeCamera for Fusion {
    /// The filter's faults and what it did about them.
    fn describe(&self) -> Option<String> {
        let c = self.counters();
        Some(format!(
            "fusion: IMU samples {} (gaps {}, saturated {}, non-finite {}, out of range {}, out of order {}); VO used {} of {} (rejected {}, lost {}, invalid {}, late {}), mean NIS {:.2}; maps {}, re-anchored {}, aligned {}; navigation resets {}, consistency alarms {}, filter restarts {}",
            c.imu_samples,
            c.imu_gaps,
            c.imu_saturated,
            c.imu_non_finite,
            c.imu_out_of_range,
            c.imu_out_of_order,
            c.vo_used,
            c.vo_received,
            c.vo_rejected,
            c.vo_lost,
            c.vo_invalid,
            c.vo_late,
            c.nis_milli_sum as f64 * 1e-3 / c.vo_used.max(1) as f64,
            c.vo_resets,
            c.vo_reanchors,
            c.vo_alignments,
            c.nav_resets,
            c.nis_alarms,
            c.filter_resets
        ))
    }
}

#[cfg(feature = "tools")]
impl DescribeCamera for TruthCamera {
    fn describe(&self) -> Option<String> {
        None
    }
}

fn describe_camera<C: DescribeCamera>(c: &C) -> Option<String> {
    c.describe()
}

/// The pipeline over `rec` with `model` and `tracker`, through the device's loop, into the pose
/// CSV and (with `--traj`) the TUM file of the cameras used.
/// [`with_camera`], keeping the model's decoded outputs for `--write-detections`.
fn with_capture<M: LocalModel>(
    o: &Opts,
    rec: &Recording,
    calib: &Calibration,
    cfg: &Config,
    fusion: &FusionConfig,
    model: M,
) -> Result<Replayed> {
    #[cfg(feature = "tools")]
    if let Some(path) = &o.write_detections {
        let capture = CaptureDetections::new(model, calib);
        let rows = Rc::clone(&capture.rows);
        let maps = Rc::clone(&capture.heatmaps);
        if let Some(h) = &o.write_heatmaps {
            maps.borrow_mut().writer = Some(egopose::tools::npy::F32RowWriter::create(
                h,
                &[J, HEATMAP_SIDE, HEATMAP_SIDE],
            )?);
        }
        let res = with_camera(o, rec, calib, cfg, fusion, capture)?;
        let mut w = create(path)?;
        write_detections(&mut w, &rows.borrow())
            .and_then(|()| w.flush())
            .with_context(|| format!("writing {}", path.display()))?;
        let mut sink = maps.borrow_mut();
        if let Some(e) = sink.error.take() {
            return Err(e.into());
        }
        if let Some(w) = sink.writer.take() {
            w.finish()?;
        }
        return Ok(res);
    }
    with_camera(o, rec, calib, cfg, fusion, model)
}

/// [`replay_with`] with the camera `--camera` names.
fn with_camera<M: LocalModel>(
    o: &Opts,
    rec: &Recording,
    calib: &Calibration,
    cfg: &Config,
    fusion: &FusionConfig,
    model: M,
) -> Result<Replayed> {
    #[cfg(feature = "tools")]
    if o.camera == "truth" {
        let tracker = TruthCamera::new(rec.ground_truth());
        return replay_with(o, rec, calib, cfg, model, tracker, describe_camera);
    }
    let tracker = Fusion::new(fusion);
    replay_with(o, rec, calib, cfg, model, tracker, describe_camera)
}

fn replay_with<M: LocalModel, C: CameraTracker>(
    o: &Opts,
    rec: &Recording,
    calib: &Calibration,
    cfg: &Config,
    model: M,
    tracker: C,
    describe: fn(&C) -> Option<String>,
) -> Result<Replayed> {
    let mut ring = heatmap_ring();
    let mut pipe = Box::new(Pipeline::new(cfg, calib, model, tracker, &mut ring));
    let mut csv = CsvSink::new(create(&o.out)?)?;
    let mut tum = match &o.traj {
        Some(p) => Some(TumSink::new(create(p)?)),
        None => None,
    };
    let mut avatar = AvatarOutputs::open(
        o.vmc.as_deref(),
        true,
        o.jsonl.as_deref(),
        o.bvh.as_deref(),
        cfg.frame_period_ns,
    )?;
    let started = Instant::now();
    let now = Rc::new(Cell::new(0));
    let mut waits = Waits {
        now: Rc::clone(&now),
        wait_ns: Vec::with_capacity(rec.frame_count() + 64),
    };
    let mut progress = Progress {
        now,
        step_ns: Vec::with_capacity(rec.frame_count()),
        total: rec.frame_count(),
        show: o.progress,
        started,
        last_shown: started,
    };
    let r = rec.replay();
    let mut dev = Device {
        frames: FaultyFrames::new(r.frames, o.faults.clone()),
        imu: FaultyImu::new(r.imu, o.faults.clone()),
        vo: FaultyVo::new(r.vo, o.faults.clone()),
        clock: r.clock,
    };
    let outcome = {
        let mut sinks = SinkSet::new();
        sinks.add("pose CSV", &mut csv);
        if let Some(t) = tum.as_mut() {
            sinks.add("camera TUM", t);
        }
        avatar.add_to(&mut sinks);
        sinks.add("waits", &mut waits);
        let outcome = run_loop(
            &mut dev,
            &mut pipe,
            &mut sinks,
            &MonotonicClock,
            &mut progress,
        );
        if let Some(e) = sinks.first_failure() {
            bail!("writing the replay's output: {e}");
        }
        outcome
    };
    let wall_s = started.elapsed().as_secs_f64();
    progress.finish();
    let sent = avatar.finish()?;
    if let Some(v) = &sent.vmc {
        eprintln!("  {v}");
    }
    if sent.jsonl_failed_sends > 0 {
        eprintln!(
            "  JSON lines: {} datagrams failed to send",
            sent.jsonl_failed_sends
        );
    }
    csv.finish()
        .with_context(|| format!("writing {}", o.out.display()))?;
    if let (Some(t), Some(p)) = (tum, &o.traj) {
        t.finish()
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(Replayed {
        camera: describe(pipe.tracker()),
        faults: dev.frames.counts(),
        sample_faults: (dev.imu.counts, dev.vo.counts),
        outcome,
        counters: *pipe.counters(),
        step_ns: progress.step_ns,
        wait_ns: waits.wait_ns,
        wall_s,
    })
}

fn calibration(rec: &Recording, path: Option<&Path>, rec_path: &Path) -> Result<Calibration> {
    if let Some(p) = path {
        return super::calib::load_calibration(p);
    }
    let name = rec
        .session()
        .and_then(|m| m.get("calibration"))
        .map_or("", String::as_str);
    if name.is_empty() || name == "egowholemocap_01_12" {
        Ok(Calibration::default_egowholemocap())
    } else {
        bail!(
            "{}: recorded with calibration {name:?}; pass it with --calib FILE",
            rec_path.display()
        )
    }
}

/// A buffered file at `path`, its folder made first.
fn create(path: &Path) -> Result<BufWriter<std::fs::File>> {
    if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    Ok(BufWriter::new(f))
}

fn percentile(sorted: &[i64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i] as f64
}

fn summary(o: &Opts, res: &Replayed) -> String {
    let c = &res.counters;
    let mut t = res.step_ns.clone();
    t.sort_unstable();
    let mut s = format!(
        "{}: {} frames -> {} records ({}, variant {}, detector {}, camera {}, hop {}{})\n",
        o.rec.display(),
        res.outcome.frames,
        res.outcome.records,
        o.out.display(),
        o.variant.name(),
        o.detector,
        o.camera,
        o.hop.unwrap_or(Config::DEFAULT.hop),
        if o.prepad.unwrap_or(Config::DEFAULT.prepad) {
            ", prepad"
        } else {
            ""
        }
    );
    s += &format!(
        "  ledger: frames {} + gap frames {} = {}; records {} (tracked {}, coasting {}, invalid {}: bad frames {}, no image {}, model failures {})\n",
        c.frames,
        c.gap_frames,
        c.frames + c.gap_frames,
        c.records,
        c.tracked,
        c.coasting,
        c.invalid,
        c.bad_frames,
        c.no_image,
        c.model_failures
    );
    if !o.fault_spec.is_empty() {
        let f = &res.faults;
        s += &format!(
            "  faults injected ({}, seed {}): dropped {}, duplicated {}, black {}, white {}, wrong size {}, time back {}, stalled {}, clock steps {}; IMU samples dropped {}, changed {}; VO poses dropped {}, in a reset map {}\n",
            o.fault_spec,
            o.fault_seed,
            f.dropped,
            f.duplicated,
            f.black,
            f.white,
            f.wrong_size,
            f.back,
            f.stalled,
            f.clock_jumps,
            res.sample_faults.0.0,
            res.sample_faults.0.1,
            res.sample_faults.1.0,
            res.sample_faults.1.1
        );
    }
    if let Some(line) = &res.camera {
        s += &format!("  {line}\n");
    }
    let mut w = res.wait_ns.clone();
    w.sort_unstable();
    s += &format!(
        "  segments {}, flagged local {} / global {}, global skipped (implausible camera) {}, flushes {}; emit wait mean {:.1} ms, median {:.1} ms, p99 {:.1} ms, max {:.1} ms (frame time to the tick that emits it, replay clock; add the step time for the latency)\n",
        c.segments,
        c.local_flagged,
        c.global_flagged,
        c.global_skipped,
        c.flushes,
        c.latency_sum_ns as f64 / c.latency_count.max(1) as f64 * 1e-6,
        percentile(&w, 0.5) * 1e-6,
        percentile(&w, 0.99) * 1e-6,
        c.max_latency_ns as f64 * 1e-6
    );
    s += &format!(
        "  {:.1} frames/s ({:.2} s wall); step per frame: median {:.3} ms, p99 {:.3} ms, max {:.3} ms; peak RSS {}",
        res.outcome.frames as f64 / res.wall_s.max(1e-9),
        res.wall_s,
        percentile(&t, 0.5) * 1e-6,
        percentile(&t, 0.99) * 1e-6,
        t.last().copied().unwrap_or(0) as f64 * 1e-6,
        egopose::device::peak_rss_kib().map_or("unknown".into(), |k| format!(
            "{:.1} MiB",
            k as f64 / 1024.0
        ))
    );
    s
}

/// `L0,...,L13`: the wearer's length in metres of each bone of `skeleton::BONES`.
fn parse_bone_lengths(v: &str) -> Result<[f32; egopose::skeleton::NUM_BONES]> {
    let values: Vec<f32> = v
        .split(',')
        .map(|p| {
            p.trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("--bone-lengths: {:?} is not a number", p.trim()))
        })
        .collect::<Result<_>>()?;
    egopose::device::session::bone_lengths(&values)
        .map_err(|e| anyhow::anyhow!("--bone-lengths: {e}"))
}

//! The streaming pipeline: frames, IMU and VO in; one world-frame pose record per captured frame
//! (or missing frame) out. Sans-IO: [`Pipeline::step`] is handed the time and this tick's
//! inputs and never reads a clock, a file or a socket, so a replay is a loop over a file and
//! the same inputs give the same records, bit for bit.
//!
//! # Data flow of one tick
//! 1. IMU samples and VO poses go to the camera tracker ([`CameraTracker`]: the ESKF fusion on
//!    the device, or the ground-truth camera of a simulated recording for oracle runs).
//! 2. The frame (if any) is checked, its sequence number compared with the expected one, and run
//!    through the [`LocalModel`]; the output is decoded by the local model's own
//!    [`Decoder`] (log-parabola subpixel peak, confidence, lift) into camera-frame joints and
//!    per-joint confidences, and its heatmaps copied into the segment ring. A joint of
//!    confidence 0 (an empty map or a depth that is not positive) counts as not detected: the
//!    segment solve carries it from the nearest frame that has it. The records carry the
//!    model's calibrated confidences ([`LocalModel::confidence_map`]; the raw peak when the
//!    model has no map), halved while the camera is coasting.
//! 3. The **segment ring** holds the last `B` = [`B`] frames (the prior's `T`) and their
//!    heatmaps. When it is full the segment is solved and the ring slides by `hop` frames
//!    (overlap `B − hop`, [`Config::hop`]).
//! 4. **Segment solve** ([`segment`], one function per stage), per [`Variant`]: local solve over
//!    the local VAE (heatmap reprojection,
//!    pose, acceleration, bone terms, [`crate::solve`]); each frame lifted to the world with the
//!    tracker's camera pose at that frame's time, `P_world = R_world_cam · P_cam + p_world_cam`
//!    (asked at solve time, when the VO of most of the segment has arrived); global solve over
//!    the global VAE in the canonical frame of the segment's first camera
//!    ([`crate::prior::window::global_frame`]). The global solve is skipped (the lifted local
//!    result goes out, counted in [`Counters::global_skipped`]) when the segment's camera
//!    moves faster than [`MAX_CAMERA_SPEED`] between two frames: a head does not, so the fused
//!    camera has diverged (monocular VO with almost no translation, e.g. dancing or karate in
//!    place, leaves the scale unobservable and the filter can run away), and a world-frame
//!    window kilometres long is far outside what the global prior was trained on. The
//!    per-frame pose is still the local solve's; the record stays `coasting` (fusion health).
//! 5. The frames of the segment **not yet emitted** get their record; nothing emitted is ever
//!    changed (no "refined" stream in this build). Optionally ([`Config::anchor_emitted`], off)
//!    frames already emitted enter the global solve as their emitted poses, so that new frames
//!    continue what the avatar showed; measured worse (below), errors then carry over.
//!
//! # Latency (documented bound)
//! A frame is emitted by the first solve whose segment contains it: after the first segment,
//! a solve runs every `hop` frames and emits the `hop` newest frames, so a frame waits
//! `0 ..= hop − 1` frame periods plus the tick's compute time (model + local and global solve,
//! ≈ 2 ms for the solves, see the benches). The first segment after start-up or after a reset
//! (a gap longer than [`Config::max_filled_gap`]) waits up to `B − 1` periods. At 25 fps with the
//! default `hop` = 5: at most 160 ms + compute in steady state, 360 ms + compute for the first
//! segment. [`Pipeline::finish`] flushes the frames still waiting at the end of a stream
//! (padding the segment with copies of its last frame).
//!
//! With [`Config::prepad`] a new run of the ring (start-up, or after a reset) begins with
//! `B − 1` copies of its first frame (a body held still before it, never emitted), so the first
//! segment is solved at the first frame's own tick: no frame then waits more than `hop − 1`
//! periods, and with `hop` = 1 every frame is emitted at its own tick (compute only). The
//! README's "Latency" section measures each setting's cost in accuracy and CPU.
//!
//! # The ledger: one record per captured frame or missing frame
//! - A sequence jump of `n ≤ max_filled_gap` frames puts `n` placeholder slots into the ring
//!   (zero heatmaps, detections carried from the neighbours, so the prior keeps its 25 fps
//!   timing); each is emitted as `invalid:sequence_gap`. A longer jump flushes the ring and
//!   emits the `n` gap records at once (a lazily expanded run, [`GapRun`], so any length fits
//!   in fixed memory), then starts a new segment.
//! - A frame that shows nothing, nearly one brightness everywhere (a covered lens, a black or
//!   blown-out frame; [`crate::local::exposure`]): `invalid:no_image`, without running the model.
//! - A frame its driver flagged corrupt (`Frame::is_corrupt`), or that the model refuses as a bad frame:
//!   `invalid:bad_frame`; a model runtime failure, non-finite output or nothing decodable:
//!   `invalid:model_failure`; a sequence number not above the last one (duplicate or
//!   reordered): an immediate `invalid:bad_frame` record.
//! - A frame without a camera pose from the tracker (not initialised, or lost):
//!   `invalid:no_camera_pose`; the tracker coasting (VO lost, IMU alive) gives `coasting`.
//! - A solve whose result failed its checks ([`crate::solve::Status`] other than `Solved`):
//!   `invalid:solver_rejected`.
//! - Invalid records repeat the last valid emitted pose (zeros before the first), confidence 0.
//! - `invalid:warming_up` is never needed: the first segment's frames are emitted when it solves.
//!
//! [`Counters`] keep the tally (`frames + gap_frames == records` once drained, which the tests
//! assert over whole replays).
//!
//! # Memory
//! Everything is fixed at compile time: the ring of `B` slots, the solvers (local and global;
//! `tests/prior_alloc.rs` prints their size), the model's output buffer (~240 KiB) and the
//! output of a tick
//! ([`PoseOutput`], at most [`OUT_CAP`] records plus a gap run). The ring's heatmaps
//! (`B · 15 · 64²` f32 = 2.4 MiB) are borrowed ([`HeatmapRing`]) so the caller places them
//! (a static on the device, [`heatmap_ring`] on std) instead of moving them through the stack.
//! No allocation in `step` (tested with a counting allocator over a 1000-frame replay).
//!
//! # Where the pipeline sits
//! The pipeline never reads a source: the one loop of the device edge (`device::run`) polls the
//! hal sources, calls [`Pipeline::step`] and hands every record to the sinks, on the board and
//! in a replay alike. Anything simulated (the oracle camera, the noisy detector) plugs in from
//! the tools through the same traits, [`CameraTracker`] and [`LocalModel`].
//!

//! # Measured
//! Accuracy, speed and memory of the shipped configuration are in the README ("Pipeline and
//! replay", the validation table); `cargo bench --bench pipeline` times `step`, and
//! `tests/pipeline_alloc.rs` / `tests/device_alloc.rs` prove it allocates nothing.

// The segment blocks index parallel arrays by frame and joint; index loops say that plainly.
#![allow(clippy::needless_range_loop)]

pub mod segment;
pub mod smooth;

use crate::camera::Calibration;
use crate::hal::{CameraPose, Frame, ImuSample, InvalidReason, PoseRecord, TrackStatus, VoPose};
use crate::local::{
    Decoder, HEATMAP_LEN, J, LocalError, LocalModel, LocalOutput, LocalPose, exposure,
};
use crate::prior::net::SeqVae;
use crate::prior::{self, T};
use crate::solve::{self, Solver};

/// Frames per segment (the priors' `T`).
pub const B: usize = T;

/// Fastest camera motion, m/s between consecutive frames of a segment, that the global solve
/// accepts (module doc, step 4): a sprinting head moves at about 10 m/s, a walking one at 1-2.
pub const MAX_CAMERA_SPEED: f32 = 12.0;
/// Longest sequence gap bridged inside the ring ([`Config::max_filled_gap`] is clamped to it).
pub const MAX_FILLED_GAP: usize = B;
/// Most records one tick can emit besides a gap run: `B` waiting frames and `B + 1` new slots.
pub const OUT_CAP: usize = 2 * B + 2;
/// Elements of the ring's heatmaps: `B` frames of [`HEATMAP_LEN`].
pub const RING_HEATMAP_LEN: usize = B * HEATMAP_LEN;
/// The ring's heatmaps, frame-major in ring order (the layout of [`solve::HeatmapView`]).
pub type HeatmapRing = [f32; RING_HEATMAP_LEN];

/// One frame's joints, metres.
pub type Pose = [[f32; 3]; J];

/// A zeroed [`HeatmapRing`] on the heap, made without passing through the stack.
#[cfg(feature = "std")]
pub fn heatmap_ring() -> std::boxed::Box<HeatmapRing> {
    std::vec![0.0f32; RING_HEATMAP_LEN]
        .into_boxed_slice()
        .try_into()
        .expect("length is RING_HEATMAP_LEN")
}

/// Which rows of the paper's table the pipeline computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// Local detections lifted with the fused camera pose ("Mo2Cap2 + SLAM").
    Raw,
    /// Raw, then Gaussian smoothing over time inside the segment ([`smooth`], σ =
    /// [`Config::smooth_sigma_frames`]).
    Smooth,
    /// Raw, then the global solve (the ablation "w/o local optimization").
    NoLocal,
    /// Local solve, lifted, no global solve ("w/o global optimization").
    NoGlobal,
    /// Local solve, lifted, global solve (the method).
    Full,
}

impl Variant {
    /// Every variant, in table order.
    pub const ALL: [Variant; 5] = [
        Variant::Raw,
        Variant::Smooth,
        Variant::NoLocal,
        Variant::NoGlobal,
        Variant::Full,
    ];

    /// The CLI / file name (`raw`, `smooth`, `no-local`, `no-global`, `full`).
    pub const fn name(self) -> &'static str {
        match self {
            Variant::Raw => "raw",
            Variant::Smooth => "smooth",
            Variant::NoLocal => "no-local",
            Variant::NoGlobal => "no-global",
            Variant::Full => "full",
        }
    }

    /// The inverse of [`Variant::name`].
    pub fn parse(s: &str) -> Option<Variant> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }

    /// Whether this row runs the local solve.
    pub const fn local(self) -> bool {
        matches!(self, Variant::NoGlobal | Variant::Full)
    }

    /// Whether this row runs the global solve.
    pub const fn global(self) -> bool {
        matches!(self, Variant::NoLocal | Variant::Full)
    }
}

/// Pipeline settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Which row of the table.
    pub variant: Variant,
    /// Frames between segment solves, `1..=B` (overlap `B − hop`); out-of-range values are
    /// clamped.
    pub hop: usize,
    /// Longest sequence gap bridged with placeholder slots (clamped to [`MAX_FILLED_GAP`]);
    /// longer gaps flush and restart the ring.
    pub max_filled_gap: usize,
    /// Feed already emitted frames to the global solve as their emitted poses (off: measured
    /// worse, see the module doc).
    pub anchor_emitted: bool,
    /// The local solve's settings.
    pub local: solve::Config,
    /// The global solve's settings.
    pub global: solve::Config,
    /// Nominal frame period, ns (for padding and gap times before two frames were seen).
    pub frame_period_ns: i64,
    /// Start every run of the ring (at start-up and after a reset) with `B − 1` copies of its
    /// first frame (a body held still before it), so that the first frame is solved and
    /// emitted at its own tick instead of waiting `B − 1` periods for its segment to fill.
    /// With `hop` = 1 every frame is then emitted at its own tick (module doc, Latency).
    pub prepad: bool,
    /// Width of the +Smooth row's Gaussian, frames ([`Variant::Smooth`] only). 2 frames was
    /// chosen on the split's tune clips with the shipped CNN, 3 seeds, as the method's weights
    /// were chosen on tune clips (`scripts/report_table.py --role tune --sweep-smooth`; PA-MPJPE
    /// 80.7 / 79.8 / 79.3 / 79.3 mm at 1 / 1.5 / 2 / 3 frames, Global best at 1.5-2).
    pub smooth_sigma_frames: f32,
    /// What weighs each joint's pose term in the local solve when its `pose_floor` is under 1
    /// (`solve::Weights::pose_floor`): the confidence (false, the default), or the model's
    /// P(visible) (true; 0 for a joint not detected). Measured, not adopted (module doc of
    /// `solve`, "Confidence in the pose term").
    pub pose_weights_from_visibility: bool,
}

impl Config {
    /// The shipped settings: full method, hop 5, bridging gaps up to 5 frames, no anchoring;
    /// the local solve at [`solve::Config::DEFAULT`], the global one at
    /// [`Config::GLOBAL_SOLVE`].
    pub const DEFAULT: Config = Config {
        variant: Variant::Full,
        hop: 5,
        max_filled_gap: 5,
        anchor_emitted: false,
        local: solve::Config::DEFAULT,
        global: Config::GLOBAL_SOLVE,
        frame_period_ns: 40_000_000,
        prepad: false,
        smooth_sigma_frames: 2.0,
        pose_weights_from_visibility: false,
    };
}

impl Config {
    /// The global solve's settings: the local defaults without the latent prior and with the
    /// bone term at 1 per m². Tuned with `egopose replay --global-w NAME=X` on the bundled CMU
    /// 131_01 walk (a training clip of the priors, not a reported validation clip), noisy
    /// detector: with the latent prior at the local solve's 0.03 the global stage made
    /// PA-MPJPE worse than skipping it (61.1 against 52.8 mm), as world-frame windows of
    /// walking sit far from the global prior's mode; without it and with the firmer bone term
    /// it scores 52.7 mm and lowers jitter (15.4 against 17.7 m/s²) and foot skate (19.5
    /// against 24.7 mm per frame).
    pub const GLOBAL_SOLVE: solve::Config = solve::Config {
        weights: solve::Weights {
            latent: 0.0,
            bone: 1.0,
            ..solve::Weights::TUNED
        },
        ..solve::Config::DEFAULT
    };
}

impl Config {
    /// The live avatar feed's settings (`egopose run`'s defaults): [`Config::DEFAULT`] with a
    /// solve every frame and the ring prepadded, so every frame is emitted at its own tick.
    /// Measured on held-out clips no tuning looked at (README, "Latency"; shipped CNN, fused
    /// camera, 3 seeds): capture-to-send p99 15.9 ms against 248.6 ms at hop 5 on one core,
    /// for 2.3 ± 0.8 mm more PA-MPJPE and 0.6 ms more compute per frame.
    pub const LIVE: Config = Config {
        hop: 1,
        prepad: true,
        ..Config::DEFAULT
    };
}

impl Default for Config {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// How far a camera pose can be trusted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraHealth {
    /// Vision-aided: `tracked` records.
    Tracking,
    /// Predicted without vision (VO lost, IMU alive) or still initialising: `coasting` records.
    Coasting,
    /// Not usable: `invalid:no_camera_pose` records.
    Lost,
}

/// A tracker's camera pose in the world (z up, metres) at one time, with its trust.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFix {
    /// Time, ns.
    pub t_ns: i64,
    /// Camera position in the world, metres.
    pub p_world_cam: [f32; 3],
    /// Camera orientation in the world, `[x, y, z, w]`.
    pub q_world_cam: [f32; 4],
    /// Trust.
    pub health: CameraHealth,
}

impl CameraFix {
    /// The pose alone, as a record carries it.
    pub const fn pose(&self) -> CameraPose {
        CameraPose {
            p_world_cam: self.p_world_cam,
            q_world_cam: self.q_world_cam,
        }
    }
}

/// The source of camera poses: the fusion filter on the device.
pub trait CameraTracker {
    /// One IMU sample, in arrival order.
    fn push_imu(&mut self, s: &ImuSample);
    /// One VO pose, in arrival order (its `t_ns` is its image's time, earlier than arrival).
    fn push_vo(&mut self, vo: &VoPose);
    /// The camera pose at `t_ns`, or `None` when unknown (not initialised, out of history).
    fn camera_at(&self, t_ns: i64) -> Option<CameraFix>;
}

/// The device's tracker: the ESKF fusion of IMU and VO. Its health maps to the record status:
/// `Tracking` → tracked; `Initialising` (scale not converged yet), `Recovering` (tracking not
/// yet earned again after a fault) and `ImuOnly` (VO lost or gated out, or the IMU at fault:
/// coasting on the IMU) → coasting; `Lost` → `invalid:no_camera_pose`.
impl CameraTracker for crate::fusion::Fusion {
    fn push_imu(&mut self, s: &ImuSample) {
        crate::fusion::Fusion::push_imu(self, s);
    }
    fn push_vo(&mut self, vo: &VoPose) {
        crate::fusion::Fusion::push_vo(self, vo);
    }
    fn camera_at(&self, t_ns: i64) -> Option<CameraFix> {
        use crate::fusion::FusionHealth;
        crate::fusion::Fusion::camera_at(self, t_ns).map(|e| CameraFix {
            t_ns: e.t_ns,
            p_world_cam: e.p_world_cam,
            q_world_cam: e.q_world_cam,
            health: match e.health {
                FusionHealth::Tracking => CameraHealth::Tracking,
                FusionHealth::Initialising | FusionHealth::Recovering | FusionHealth::ImuOnly => {
                    CameraHealth::Coasting
                }
                FusionHealth::Lost => CameraHealth::Lost,
            },
        })
    }
}

/// This tick's inputs.
#[derive(Clone, Copy, Debug, Default)]
pub struct Inputs<'a, 'f> {
    /// The frame captured since the last tick, if any.
    pub frame: Option<&'a Frame<'f>>,
    /// IMU samples that arrived since the last tick, oldest first.
    pub imu: &'a [ImuSample],
    /// VO poses that arrived since the last tick, in arrival order.
    pub vo: &'a [VoPose],
}

/// A run of `invalid:sequence_gap` records, expanded lazily (any length, fixed memory). Record
/// `seq` gets the time `t_before + (seq − first + 1) · dt` between the frames around the gap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GapRun {
    first_seq: u64,
    next_seq: u64,
    end_seq: u64,
    /// Time of the frame before the gap (`first_seq − 1`), ns.
    t_before_ns: i64,
    /// Spacing of the missing frames, ns.
    dt_ns: i64,
    joints: Pose,
}

impl GapRun {
    /// Records left in the run.
    pub fn len(&self) -> usize {
        (self.end_seq - self.next_seq) as usize
    }

    /// `true` when no record is left.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Iterator for GapRun {
    type Item = PoseRecord;
    fn next(&mut self) -> Option<PoseRecord> {
        if self.next_seq >= self.end_seq {
            return None;
        }
        let seq = self.next_seq;
        self.next_seq += 1;
        Some(PoseRecord {
            seq,
            t_ns: self.t_before_ns + self.dt_ns * (seq - self.first_seq + 1) as i64,
            status: TrackStatus::Invalid(InvalidReason::SequenceGap),
            joints_world: self.joints,
            confidence: [0.0; J],
            visibility: [0.0; J],
            camera: None,
        })
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.len(), Some(self.len()))
    }
}

/// What one tick emitted, in sequence order: [`PoseOutput::records`], then the gap run.
#[derive(Clone, Debug, Default)]
pub struct PoseOutput {
    /// Records of solved segments (and flushed frames), in sequence order.
    pub records: heapless::Vec<PoseRecord, OUT_CAP>,
    /// A long sequence gap, after [`PoseOutput::records`].
    pub gap: Option<GapRun>,
}

impl PoseOutput {
    /// Number of records (gap run included).
    pub fn len(&self) -> usize {
        self.records.len() + self.gap.as_ref().map_or(0, GapRun::len)
    }

    /// `true` when the tick emitted nothing.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// All records in sequence order.
    pub fn iter(&self) -> impl Iterator<Item = PoseRecord> + '_ {
        self.records
            .iter()
            .copied()
            .chain(self.gap.into_iter().flatten())
    }
}

/// The tally of a pipeline's life (the ledger and the faults).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames handed to [`Pipeline::step`].
    pub frames: u64,
    /// Frames missing from the sequence (each gets a record).
    pub gap_frames: u64,
    /// Records emitted (gap runs counted in full).
    pub records: u64,
    /// Records by status: tracked, coasting, invalid.
    pub tracked: u64,
    /// Coasting records.
    pub coasting: u64,
    /// Invalid records (gap ones included).
    pub invalid: u64,
    /// Frames refused as bad (geometry, format, or a sequence number not above the last).
    pub bad_frames: u64,
    /// Frames that showed nothing (`invalid:no_image`: covered lens, black or blown out).
    pub no_image: u64,
    /// Frames the model failed on.
    pub model_failures: u64,
    /// Segments solved.
    pub segments: u64,
    /// Local solves flagged (status other than `Solved`).
    pub local_flagged: u64,
    /// Global solves flagged.
    pub global_flagged: u64,
    /// Segments whose global solve was skipped for an implausible camera path
    /// ([`MAX_CAMERA_SPEED`]).
    pub global_skipped: u64,
    /// Ring flushes (long gaps and [`Pipeline::finish`]).
    pub flushes: u64,
    /// Records that did not fit a tick's output (must stay 0: [`OUT_CAP`] is a proven bound).
    pub overflowed: u64,
    /// Largest `now − t_ns` of an emitted frame's record, ns.
    pub max_latency_ns: i64,
    /// Sum of `now − t_ns` over emitted frames (not gap runs), ns, for the mean.
    pub latency_sum_ns: i64,
    /// Frames the latency sum counts.
    pub latency_count: u64,
}

/// What a ring slot holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum SlotKind {
    /// A frame with a decoded detection.
    Frame,
    /// A missing frame (sequence gap) bridged inside the ring.
    Gap,
    /// A frame refused as bad.
    BadFrame,
    /// A frame the model failed on.
    ModelFailure,
    /// A frame that shows nothing ([`crate::local::exposure`]).
    NoImage,
    /// A copy of the last slot that fills a segment at a flush (never emitted).
    Pad,
}

/// One frame (or gap, or pad) of the segment ring.
#[derive(Clone, Copy, Debug)]
struct Slot {
    seq: u64,
    t_ns: i64,
    kind: SlotKind,
    /// Decoded joints (NaN where not decoded; all NaN for non-frames).
    detected: Pose,
    confidence: [f32; J],
    /// The model's P(visible) per joint (1 without a visibility head; 0 where not decoded).
    visibility: [f32; J],
    emitted: bool,
    /// The emitted pose, when the record was valid (for anchoring).
    emitted_world: Option<Pose>,
}

const EMPTY_SLOT: Slot = Slot {
    seq: 0,
    t_ns: 0,
    kind: SlotKind::Pad,
    detected: [[f32::NAN; 3]; J],
    confidence: [0.0; J],
    visibility: [0.0; J],
    emitted: true,
    emitted_world: None,
};

type LocalSolver = Solver<
    SeqVae<'static, { prior::LOCAL_HIDDEN }, { prior::LOCAL_LATENT }>,
    { prior::LOCAL_LATENT },
>;
type GlobalSolver = Solver<
    SeqVae<'static, { prior::GLOBAL_HIDDEN }, { prior::GLOBAL_LATENT }>,
    { prior::GLOBAL_LATENT },
>;

/// The pipeline over a local model `M` and a camera tracker `C` (module doc). Make it once at
/// start-up (it is a few hundred KiB: box it or place it in a static) and call
/// [`Pipeline::step`] every tick.
pub struct Pipeline<'r, M: LocalModel, C: CameraTracker> {
    cfg: Config,
    calib: Calibration,
    decoder: Decoder,
    pose: LocalPose,
    model: M,
    tracker: C,
    local: LocalSolver,
    global: GlobalSolver,
    scratch: LocalOutput,
    ring: &'r mut HeatmapRing,
    slots: [Slot; B],
    fill: usize,
    next_seq: Option<u64>,
    last_t_ns: Option<i64>,
    period_ns: i64,
    last_valid: Option<Pose>,
    counters: Counters,
}

impl<'r, M: LocalModel, C: CameraTracker> Pipeline<'r, M, C> {
    /// A pipeline for `calib`'s camera (the model's crop is its image circle at
    /// [`crate::local::INPUT_SIDE`]), lending `ring` for the segment heatmaps.
    pub fn new(
        cfg: &Config,
        calib: &Calibration,
        model: M,
        tracker: C,
        ring: &'r mut HeatmapRing,
    ) -> Self {
        let mut cfg = *cfg;
        cfg.hop = cfg.hop.clamp(1, B);
        cfg.max_filled_gap = cfg.max_filled_gap.min(MAX_FILLED_GAP);
        if cfg.frame_period_ns <= 0 {
            cfg.frame_period_ns = Config::DEFAULT.frame_period_ns;
        }
        ring.fill(0.0);
        Pipeline {
            period_ns: cfg.frame_period_ns,
            cfg,
            calib: *calib,
            decoder: Decoder::new(calib),
            pose: LocalPose::zeroed(),
            model,
            tracker,
            local: Solver::new(prior::LOCAL),
            global: Solver::new(prior::GLOBAL),
            scratch: LocalOutput::zeroed(),
            ring,
            slots: [EMPTY_SLOT; B],
            fill: 0,
            next_seq: None,
            last_t_ns: None,
            last_valid: None,
            counters: Counters::default(),
        }
    }

    /// The settings in force (after clamping).
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The local model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The camera tracker.
    pub fn tracker(&self) -> &C {
        &self.tracker
    }

    /// The tally so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Frames in the ring not yet emitted.
    pub fn waiting(&self) -> usize {
        self.slots[..self.fill]
            .iter()
            .filter(|s| !s.emitted)
            .count()
    }

    /// One tick at time `now_ns`: the tracker gets the samples, the frame (if any) enters the
    /// ring, and every record that became final is returned, in sequence order.
    pub fn step(&mut self, now_ns: i64, inputs: &Inputs<'_, '_>) -> PoseOutput {
        let mut out = PoseOutput::default();
        for s in inputs.imu {
            self.tracker.push_imu(s);
        }
        for v in inputs.vo {
            self.tracker.push_vo(v);
        }
        if let Some(frame) = inputs.frame {
            self.counters.frames += 1;
            self.frame(now_ns, frame, &mut out);
        }
        out
    }

    /// The end of the stream: every frame still waiting is solved (the segment padded with
    /// copies of its last frame) and emitted.
    pub fn finish(&mut self, now_ns: i64) -> PoseOutput {
        let mut out = PoseOutput::default();
        self.flush(now_ns, &mut out);
        out
    }

    fn frame(&mut self, now_ns: i64, frame: &Frame<'_>, out: &mut PoseOutput) {
        if let Some(expected) = self.next_seq {
            if frame.seq() < expected {
                // A duplicate or reordered frame: answered at once, the ring untouched.
                self.counters.bad_frames += 1;
                let rec =
                    self.invalid_record(frame.seq(), frame.t_ns(), InvalidReason::BadFrame, None);
                self.push_out(now_ns, rec, out);
                return;
            }
            let missing = frame.seq() - expected;
            if missing > 0 {
                self.counters.gap_frames += missing;
                let t_before = self.last_t_ns.unwrap_or(frame.t_ns());
                let dt = ((frame.t_ns() - t_before) / (missing as i64 + 1)).max(1);
                if missing as usize <= self.cfg.max_filled_gap {
                    for k in 0..missing {
                        let slot = Slot {
                            seq: expected + k,
                            t_ns: t_before + dt * (k as i64 + 1),
                            kind: SlotKind::Gap,
                            emitted: false,
                            ..EMPTY_SLOT
                        };
                        self.push_slot(now_ns, slot, false, out);
                    }
                } else {
                    self.flush(now_ns, out);
                    let run = GapRun {
                        first_seq: expected,
                        next_seq: expected,
                        end_seq: frame.seq(),
                        t_before_ns: t_before,
                        dt_ns: dt,
                        joints: self.last_valid.unwrap_or([[0.0; 3]; J]),
                    };
                    self.counters.records += missing;
                    self.counters.invalid += missing;
                    out.gap = Some(run);
                }
            }
        }
        // A new frame whose time is not after the previous frame's: the driver's timestamp
        // went backwards. Its pixels cannot be placed in time, so it is a bad frame, kept in
        // the ring at the time it should have had (the ring's times stay increasing).
        let back_in_time = self.last_t_ns.is_some_and(|t| frame.t_ns() <= t);
        let t_ns = match self.last_t_ns {
            Some(t) if back_in_time => t + self.period_ns.max(1),
            _ => frame.t_ns(),
        };
        if let Some(t) = self.last_t_ns {
            let dt = frame.t_ns() - t;
            if dt > 0 && frame.seq() == self.next_seq.unwrap_or(frame.seq()) {
                self.period_ns = dt;
            }
        }
        self.next_seq = Some(frame.seq() + 1);
        self.last_t_ns = Some(t_ns);

        let mut slot = Slot {
            seq: frame.seq(),
            t_ns,
            kind: SlotKind::Frame,
            emitted: false,
            ..EMPTY_SLOT
        };
        if back_in_time {
            self.counters.bad_frames += 1;
            slot.kind = SlotKind::BadFrame;
            self.push_slot(now_ns, slot, false, out);
            return;
        }
        // A `Frame` is consistent by construction (`Frame::new_checked`), or flagged corrupt by
        // its driver (no pixels): that one is a bad frame without asking the model. Whether
        // the model takes a frame's size and format is the model's to say.
        let result = if frame.is_corrupt() {
            Err(LocalError::BadFrame {
                width: frame.width(),
                height: frame.height(),
                format: frame.format().code(),
            })
        } else if exposure::shows_nothing(frame) {
            // Nothing to see (a covered lens, a black or white frame): no model output on it
            // would mean anything, so the model is not asked.
            self.counters.no_image += 1;
            slot.kind = SlotKind::NoImage;
            self.push_slot(now_ns, slot, false, out);
            return;
        } else {
            self.model.infer(frame, &mut self.scratch)
        };
        let mut heatmaps = false;
        match result {
            Err(LocalError::BadFrame { .. }) => {
                self.counters.bad_frames += 1;
                slot.kind = SlotKind::BadFrame;
            }
            Err(_) => {
                self.counters.model_failures += 1;
                slot.kind = SlotKind::ModelFailure;
            }
            Ok(()) if !self.scratch.is_finite() => {
                self.counters.model_failures += 1;
                slot.kind = SlotKind::ModelFailure;
            }
            Ok(()) => {
                let decoded = self.decoder.decode(&self.scratch, &mut self.pose);
                if decoded.is_err() || self.pose.confidence.iter().all(|c| *c <= 0.0) {
                    self.counters.model_failures += 1;
                    slot.kind = SlotKind::ModelFailure;
                } else {
                    for j in 0..J {
                        // Confidence 0: nothing there to trust (module doc, step 2).
                        slot.detected[j] = if self.pose.confidence[j] > 0.0 {
                            self.pose.joints_cam[j]
                        } else {
                            [f32::NAN; 3]
                        };
                    }
                    slot.confidence = self.pose.confidence;
                    slot.visibility = self.pose.visibility;
                    if let Some(map) = self.model.confidence_map() {
                        map.apply_all(&mut slot.confidence);
                    }
                    heatmaps = true;
                }
            }
        }
        self.push_slot(now_ns, slot, heatmaps, out);
    }

    /// Appends `slot` (with this tick's heatmaps when `heatmaps`, else zeros); solves and
    /// slides when the ring is full.
    fn push_slot(&mut self, now_ns: i64, slot: Slot, heatmaps: bool, out: &mut PoseOutput) {
        if self.fill == 0 && self.cfg.prepad {
            // A new run of the ring: the first frame held still before itself (never emitted;
            // at its own time, so every pad has the frame's camera).
            let pad = Slot {
                kind: SlotKind::Pad,
                emitted: true,
                emitted_world: None,
                ..slot
            };
            for i in 0..B - 1 {
                let dst = &mut self.ring[i * HEATMAP_LEN..(i + 1) * HEATMAP_LEN];
                if heatmaps {
                    dst.copy_from_slice(&self.scratch.heatmaps);
                } else {
                    dst.fill(0.0);
                }
                self.slots[i] = pad;
            }
            self.fill = B - 1;
        }
        let i = self.fill;
        let dst = &mut self.ring[i * HEATMAP_LEN..(i + 1) * HEATMAP_LEN];
        if heatmaps {
            dst.copy_from_slice(&self.scratch.heatmaps);
        } else {
            dst.fill(0.0);
        }
        self.slots[i] = slot;
        self.fill += 1;
        if self.fill == B {
            self.solve_segment(now_ns, out);
            let hop = self.cfg.hop;
            self.slots.copy_within(hop..B, 0);
            self.ring.copy_within(hop * HEATMAP_LEN..B * HEATMAP_LEN, 0);
            self.fill = B - hop;
        }
    }

    /// Emits every waiting frame: pads the segment with copies of its last slot and solves it.
    fn flush(&mut self, now_ns: i64, out: &mut PoseOutput) {
        if self.waiting() > 0 {
            self.counters.flushes += 1;
            let last = self.fill - 1;
            let src = self.slots[last];
            for i in self.fill..B {
                let k = (i - last) as i64;
                self.slots[i] = Slot {
                    t_ns: src.t_ns + k * self.period_ns,
                    kind: SlotKind::Pad,
                    emitted: true,
                    emitted_world: None,
                    ..src
                };
                self.ring.copy_within(
                    last * HEATMAP_LEN..(last + 1) * HEATMAP_LEN,
                    i * HEATMAP_LEN,
                );
            }
            self.solve_segment(now_ns, out);
        }
        self.fill = 0;
    }

    fn invalid_record(
        &self,
        seq: u64,
        t_ns: i64,
        reason: InvalidReason,
        camera: Option<CameraPose>,
    ) -> PoseRecord {
        PoseRecord {
            seq,
            t_ns,
            status: TrackStatus::Invalid(reason),
            joints_world: self.last_valid.unwrap_or([[0.0; 3]; J]),
            confidence: [0.0; J],
            visibility: [0.0; J],
            camera,
        }
    }

    /// Counts `rec` (emitted at `now_ns`) and appends it to this tick's output.
    fn push_out(&mut self, now_ns: i64, rec: PoseRecord, out: &mut PoseOutput) {
        let c = &mut self.counters;
        c.records += 1;
        match rec.status {
            TrackStatus::Tracked => c.tracked += 1,
            TrackStatus::Coasting => c.coasting += 1,
            TrackStatus::Invalid(_) => c.invalid += 1,
        }
        let lat = now_ns - rec.t_ns;
        c.max_latency_ns = c.max_latency_ns.max(lat);
        c.latency_sum_ns += lat;
        c.latency_count += 1;
        if out.records.push(rec).is_err() {
            c.overflowed += 1;
        }
    }
}

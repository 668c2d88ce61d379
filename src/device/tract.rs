//! The shipped local model run by tract (std edge): load, check, optimise once, run per frame.
//!
//! Three ways in, all ending in the same checks:
//! - [`TractModel::from_embedded`]: the bytes `build.rs` checked against `models/manifest.toml`
//!   (size, SHA-256, no Git LFS pointer) and the binary embeds (`include_bytes!` of the checked
//!   files `models/local/pose_{f32,int8}.onnx`);
//! - [`TractModel::from_path`]: a file on disk, checked against the manifest entry with the same
//!   file name (size, then SHA-256) before it is parsed;
//! - [`TractModel::from_onnx_bytes`]: unchecked bytes (a freshly trained model not yet in the
//!   manifest; the tests' corrupt files).
//!
//! Then the graph is checked against the contract (module [`super`]): one input named `image`,
//! f32 `[1, 1, S, S]` (a declared shape must be that one; an open one is fixed to it), outputs
//! found **by name** `heatmaps` f32 `[1, 15, S/4, S/4]` and `depth` f32 `[1, 15]`, and, where
//! the model has a visibility head, `visibility` f32 `[1, 15]` (any order, other outputs
//! ignored; without `visibility` every joint's visibility is 1). The model is then optimised once (`into_optimized`) and made runnable;
//! a [`tract_onnx::prelude::TypedSimpleState`] is kept and reused for every frame. Every failure
//! is a [`ModelError`] naming the file and what is wrong; nothing here panics on bad bytes.
//!
//! Which of the two exports runs is chosen once, at start-up ([`load_embedded`]): a fixed one,
//! or `auto` (the board's default, `[model] precision` of its config), which times both on this
//! CPU and keeps the faster; int8 only when it is [`INT8_MIN_SPEEDUP`] times faster, since it
//! is a little less accurate. tract's speed per precision depends on the CPU's kernels far more
//! than on the model: on the AVX2 build machine f32 runs in about 6 ms and int8 in about 24 ms
//! (int8's AVX2 kernel widens to 16 bits; tract's ARM int8 kernels use dot products), so
//! neither can be fixed as "the fast one" for every board.
//!
//! Per frame ([`LocalModel::infer`]): the frame is preprocessed ([`Preprocessor`]) straight into
//! the input tensor the runner owns (kept in an `Arc` that tract borrows for the run and hands
//! back, so no input is allocated per frame), the plan runs single-threaded (tract's default
//! executor), and both outputs are copied into the caller's [`LocalOutput`]. tract itself
//! allocates during a run (its intermediate tensors); the test `tract_allocations_per_run`
//! counts them. After each run the x86 vector state tract leaves behind is cleared
//! (`clear_avx_upper_state`, the crate's one `unsafe` block): without that the SSE code that
//! follows (the next preprocessing, the decoder, the solver) ran up to 3x slower.
use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid as _;

use crate::camera::Calibration;
use crate::hal::Frame;
use crate::local::confidence::KNOTS;
use crate::local::preprocess::{INPUT_LEN, PreprocessError, Preprocessor};
use crate::local::{
    ConfidenceMap, HEATMAP_LEN, HEATMAP_SIDE, INPUT_SIDE, J, LocalError, LocalModel, LocalOutput,
};

/// Name of the model's input.
pub const INPUT_NAME: &str = "image";
/// Name of the heatmap output.
pub const HEATMAPS_NAME: &str = "heatmaps";
/// Name of the depth output.
pub const DEPTH_NAME: &str = "depth";
/// Name of the optional visibility output (P(joint visible), f32 `[1, 15]`).
pub const VISIBILITY_NAME: &str = "visibility";

/// Which of the two shipped exports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Precision {
    /// The float model, `models/local/pose_f32.onnx`.
    F32,
    /// The int8 (QOperator) model, `models/local/pose_int8.onnx`.
    Int8,
}

impl Precision {
    /// Both, f32 first.
    pub const ALL: [Precision; 2] = [Precision::F32, Precision::Int8];

    /// Its manifest entry's name.
    pub const fn artifact_name(self) -> &'static str {
        match self {
            Precision::F32 => "local_pose_f32",
            Precision::Int8 => "local_pose_int8",
        }
    }

    /// Its path below `models/`.
    pub const fn model_path(self) -> &'static str {
        match self {
            Precision::F32 => "local/pose_f32.onnx",
            Precision::Int8 => "local/pose_int8.onnx",
        }
    }

    /// `"f32"` or `"int8"`.
    pub const fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Int8 => "int8",
        }
    }

    /// The bytes embedded in this build (checked by `build.rs`).
    pub fn embedded_bytes(self) -> &'static [u8] {
        match self {
            Precision::F32 => EMBEDDED_F32,
            Precision::Int8 => EMBEDDED_INT8,
        }
    }
}

impl core::str::FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "f32" => Ok(Precision::F32),
            "int8" => Ok(Precision::Int8),
            other => Err(format!("precision {other:?}: expected f32 or int8")),
        }
    }
}

static EMBEDDED_F32: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/models/local/pose_f32.onnx"
));
static EMBEDDED_INT8: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/models/local/pose_int8.onnx"
));

/// Why a model could not be loaded; each names the model (file or embedded artifact).
#[derive(Debug)]
pub enum ModelError {
    /// The file cannot be read.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// No manifest entry has this file name.
    NotInManifest {
        /// The file.
        path: PathBuf,
    },
    /// The file's size differs from the manifest's.
    WrongSize {
        /// The file.
        path: PathBuf,
        /// Bytes on disk.
        bytes: u64,
        /// Bytes the manifest says.
        expected: u64,
    },
    /// The file's SHA-256 differs from the manifest's.
    WrongHash {
        /// The file.
        path: PathBuf,
        /// SHA-256 of the file.
        sha256: String,
        /// SHA-256 the manifest says.
        expected: String,
    },
    /// The bytes are not an ONNX model tract can read (corrupt, truncated, unsupported op).
    Parse {
        /// The model.
        model: String,
        /// tract's message chain.
        detail: String,
    },
    /// The graph does not match the contract (input or output name, type or shape).
    Contract {
        /// The model.
        model: String,
        /// What differs.
        detail: String,
    },
    /// tract could not type, optimise or plan the graph.
    Optimize {
        /// The model.
        model: String,
        /// tract's message chain.
        detail: String,
    },
    /// A run of a loaded model failed (the start-up timing of [`load_embedded`]).
    Run {
        /// The model.
        model: String,
        /// What failed.
        detail: String,
    },
    /// The calibration's preprocessing cannot be built.
    Preprocess(PreprocessError),
}

impl core::fmt::Display for ModelError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ModelError::Io { path, error } => write!(f, "{}: cannot read: {error}", path.display()),
            ModelError::NotInManifest { path } => write!(
                f,
                "{}: no entry with this file name in models/manifest.toml (this build's manifest)",
                path.display()
            ),
            ModelError::WrongSize {
                path,
                bytes,
                expected,
            } => write!(
                f,
                "{}: {bytes} bytes, the manifest says {expected} (truncated or another model)",
                path.display()
            ),
            ModelError::WrongHash {
                path,
                sha256,
                expected,
            } => write!(
                f,
                "{}: sha256 {sha256} does not match the manifest's {expected}",
                path.display()
            ),
            ModelError::Parse { model, detail } => {
                write!(f, "{model}: not a readable ONNX model: {detail}")
            }
            ModelError::Contract { model, detail } => {
                write!(
                    f,
                    "{model}: does not match the local model contract: {detail}"
                )
            }
            ModelError::Optimize { model, detail } => {
                write!(f, "{model}: tract cannot optimise or plan it: {detail}")
            }
            ModelError::Run { model, detail } => write!(f, "{model}: {detail}"),
            ModelError::Preprocess(e) => write!(f, "preprocessing: {e}"),
        }
    }
}

impl std::error::Error for ModelError {}

/// A loaded, optimised local model with its preprocessing: implements [`LocalModel`].
pub struct TractModel {
    label: String,
    state: TypedSimpleState,
    input: Arc<Tensor>,
    heatmaps_ix: usize,
    depth_ix: usize,
    visibility_ix: Option<usize>,
    pre: Preprocessor,
    confidence: Option<ConfidenceMap>,
}

impl core::fmt::Debug for TractModel {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TractModel")
            .field("label", &self.label)
            .finish_non_exhaustive()
    }
}

fn chain(e: &anyhow::Error) -> String {
    format!("{e:#}")
}

/// A graph output of `proto` that no node, graph input or initializer produces.
fn dangling_output(proto: &tract_onnx::pb::ModelProto) -> Option<String> {
    let g = proto.graph.as_ref()?;
    let produced = |name: &str| {
        g.node.iter().any(|n| n.output.iter().any(|o| o == name))
            || g.input.iter().any(|i| i.name == name)
            || g.initializer.iter().any(|t| t.name == name)
    };
    g.output
        .iter()
        .find(|o| !produced(&o.name))
        .map(|o| o.name.clone())
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    use std::fmt::Write as _;
    sha2::Sha256::digest(bytes)
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

impl TractModel {
    /// The embedded model of `precision`, preprocessing for `calib`.
    pub fn from_embedded(precision: Precision, calib: &Calibration) -> Result<Self, ModelError> {
        let label = format!("embedded models/{}", precision.model_path());
        // build.rs checked the embedded bytes against this hash: no need to hash them again.
        let sha256 = crate::manifest::ARTIFACTS
            .iter()
            .find(|a| a.name == precision.artifact_name())
            .map_or_else(
                || sha256_hex(precision.embedded_bytes()),
                |a| a.sha256.to_string(),
            );
        Self::load_guarded(precision.embedded_bytes(), &label, calib, &sha256)
    }

    /// The model at `path`, after checking its size and SHA-256 against the manifest entry with
    /// the same file name.
    pub fn from_path(path: &Path, calib: &Calibration) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|error| ModelError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        let sha256 = check_against_manifest(path, &bytes)?;
        Self::load_guarded(&bytes, &path.display().to_string(), calib, sha256)
    }

    /// Unchecked bytes (no manifest), `label` naming them in errors.
    ///
    /// tract panics on some malformed graphs instead of returning an error (found by `fuzz/`,
    /// target onnx: a Reduce whose axis is out of range, `tract-hir` `reduce.rs`): the load is
    /// run under `catch_unwind`, and a panic is this model's parse error. On the device only
    /// the embedded model or a file matching its manifest entry reaches tract.
    pub fn from_onnx_bytes(
        bytes: &[u8],
        label: &str,
        calib: &Calibration,
    ) -> Result<Self, ModelError> {
        Self::load_guarded(bytes, label, calib, &sha256_hex(bytes))
    }

    /// The load under `catch_unwind` ([`Self::from_onnx_bytes`]); `sha256` of `bytes` picks the
    /// confidence calibration.
    fn load_guarded(
        bytes: &[u8],
        label: &str,
        calib: &Calibration,
        sha256: &str,
    ) -> Result<Self, ModelError> {
        let load = std::panic::AssertUnwindSafe(|| Self::load_onnx(bytes, label, calib, sha256));
        std::panic::catch_unwind(load).unwrap_or_else(|panic| {
            let what = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("a panic");
            Err(ModelError::Parse {
                model: label.to_string(),
                detail: format!("tract failed on this graph: {what}"),
            })
        })
    }

    fn load_onnx(
        bytes: &[u8],
        label: &str,
        calib: &Calibration,
        sha256: &str,
    ) -> Result<Self, ModelError> {
        let pre = Preprocessor::new(calib).map_err(ModelError::Preprocess)?;
        let model = label.to_string();
        let contract = |detail: String| ModelError::Contract {
            model: model.clone(),
            detail,
        };
        let parse = |e: anyhow::Error| ModelError::Parse {
            model: model.clone(),
            detail: chain(&e),
        };
        let onnx = tract_onnx::onnx();
        let proto = onnx.proto_model_for_read(&mut &bytes[..]).map_err(parse)?;
        // tract indexes its name table with each graph output and panics on a name nothing
        // produces (found by `fuzz/`, target onnx): check that first.
        if let Some(name) = dangling_output(&proto) {
            return Err(ModelError::Parse {
                model: model.clone(),
                detail: format!(
                    "graph output {name:?} is produced by no node, input or initializer"
                ),
            });
        }
        let mut inf = onnx.model_for_proto_model(&proto).map_err(parse)?;
        let optimize = |e: anyhow::Error| ModelError::Optimize {
            model: model.clone(),
            detail: chain(&e),
        };

        // Input: exactly one, named `image`, f32 [1, 1, S, S] if declared.
        let inputs = inf.input_outlets().map_err(optimize)?.to_vec();
        if inputs.len() != 1 {
            return Err(contract(format!("{} inputs, expected 1", inputs.len())));
        }
        let in_name = inf.node(inputs[0].node).name.clone();
        if in_name != INPUT_NAME {
            return Err(contract(format!(
                "input is named {in_name:?}, expected {INPUT_NAME:?}"
            )));
        }
        let want_in = [1usize, 1, INPUT_SIDE, INPUT_SIDE];
        let fact = inf.input_fact(0).map_err(optimize)?.clone();
        if let Some(dt) = fact.datum_type.concretize()
            && dt != f32::datum_type()
        {
            return Err(contract(format!(
                "input {INPUT_NAME:?} is {dt:?}, expected f32"
            )));
        }
        if let Ok(Some(shape)) = fact.shape.as_concrete_finite()
            && shape.as_slice() != want_in
        {
            return Err(contract(format!(
                "input {INPUT_NAME:?} has shape {shape:?}, expected {want_in:?}"
            )));
        }
        inf.set_input_fact(0, f32::fact(want_in).into())
            .map_err(optimize)?;

        // Outputs by name.
        let outlets = inf.output_outlets().map_err(optimize)?.to_vec();
        let named = |name: &str| {
            outlets
                .iter()
                .position(|o| inf.outlet_label(*o) == Some(name) || inf.node(o.node).name == name)
        };
        let heatmaps_ix = named(HEATMAPS_NAME)
            .ok_or_else(|| contract(format!("no output named {HEATMAPS_NAME:?}")))?;
        let depth_ix =
            named(DEPTH_NAME).ok_or_else(|| contract(format!("no output named {DEPTH_NAME:?}")))?;
        let visibility_ix = named(VISIBILITY_NAME);

        let typed = inf.into_typed().map_err(optimize)?;
        for (ix, name, want) in [
            (
                heatmaps_ix,
                HEATMAPS_NAME,
                &[1usize, J, HEATMAP_SIDE, HEATMAP_SIDE][..],
            ),
            (depth_ix, DEPTH_NAME, &[1usize, J][..]),
        ]
        .into_iter()
        .chain(visibility_ix.map(|ix| (ix, VISIBILITY_NAME, &[1usize, J][..])))
        {
            let f = typed.output_fact(ix).map_err(optimize)?;
            if f.datum_type != f32::datum_type() {
                return Err(contract(format!(
                    "output {name:?} is {:?}, expected f32",
                    f.datum_type
                )));
            }
            match f.shape.as_concrete() {
                Some(s) if s == want => {}
                other => {
                    return Err(contract(format!(
                        "output {name:?} has shape {}, expected {want:?}",
                        other.map_or_else(|| format!("{:?}", f.shape), |s| format!("{s:?}"))
                    )));
                }
            }
        }
        let plan = typed
            .into_optimized()
            .and_then(|m| m.into_runnable())
            .map_err(optimize)?;
        let state = plan.spawn().map_err(optimize)?;
        let input = Arc::new(Tensor::zero::<f32>(&want_in).map_err(optimize)?);
        let confidence = shipped_confidence_map(sha256)?;
        match &confidence {
            Some(_) => log::info!("{model}: confidence calibrated by {CONFIDENCE_PATH}"),
            None => log::info!(
                "{model}: no calibration in {CONFIDENCE_PATH} for this file; records carry the \
                 raw heatmap peaks as confidence"
            ),
        }
        Ok(TractModel {
            label: model,
            state,
            input,
            heatmaps_ix,
            depth_ix,
            visibility_ix,
            pre,
            confidence,
        })
    }

    /// Replaces the confidence calibration (`None`: the records carry the raw peaks, as
    /// `egopose replay --confidence raw` asks, e.g. to refit the map).
    pub fn set_confidence_map(&mut self, map: Option<ConfidenceMap>) {
        self.confidence = map;
    }

    /// What was loaded (file path or embedded artifact).
    pub fn label(&self) -> &str {
        &self.label
    }

    /// The preprocessing this runner applies to frames.
    pub fn preprocessor(&self) -> &Preprocessor {
        &self.pre
    }

    /// Runs the model on an already preprocessed input (`grey/255`, `S × S`, row-major).
    pub fn run_input(
        &mut self,
        input: &[f32; INPUT_LEN],
        out: &mut LocalOutput,
    ) -> Result<(), LocalError> {
        {
            // A fresh tensor only if tract still held the last one (it does not: see the
            // allocation test).
            let t = Arc::make_mut(&mut self.input);
            let mut view = t.try_as_plain_ram_mut().map_err(|_| LocalError::Runtime)?;
            view.as_slice_mut::<f32>()
                .map_err(|_| LocalError::Runtime)?
                .copy_from_slice(input);
        }
        self.run(out)
    }

    fn run(&mut self, out: &mut LocalOutput) -> Result<(), LocalError> {
        let outputs = self.state.run(tvec![Arc::clone(&self.input).into_tvalue()]);
        clear_avx_upper_state();
        let outputs = outputs.map_err(|e| {
            log::warn!("{}: tract run failed: {e:#}", self.label);
            LocalError::Runtime
        })?;
        let get = |ix: usize, len: usize| -> Result<&[f32], LocalError> {
            let s = outputs
                .get(ix)
                .ok_or(LocalError::Runtime)?
                .try_as_plain_ram()
                .and_then(|v| v.as_slice::<f32>())
                .map_err(|_| LocalError::Runtime)?;
            if s.len() == len {
                Ok(s)
            } else {
                Err(LocalError::Runtime)
            }
        };
        out.heatmaps
            .copy_from_slice(get(self.heatmaps_ix, HEATMAP_LEN)?);
        out.depth_m.copy_from_slice(get(self.depth_ix, J)?);
        match self.visibility_ix {
            Some(ix) => out.visibility.copy_from_slice(get(ix, J)?),
            None => out.visibility = [1.0; J],
        }
        if out.is_finite() {
            Ok(())
        } else {
            Err(LocalError::NonFinite)
        }
    }
}

/// Which precision to run: a fixed one, or the faster of the two on this CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrecisionPolicy {
    /// This one.
    Fixed(Precision),
    /// Both embedded models timed at start-up, the faster one kept ([`load_embedded`]).
    Auto,
}

impl core::str::FromStr for PrecisionPolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(PrecisionPolicy::Auto),
            other => other
                .parse()
                .map(PrecisionPolicy::Fixed)
                .map_err(|_| format!("precision {other:?}: expected auto, f32 or int8")),
        }
    }
}

/// The session metadata key (`/session` of a recording) naming the precision a live run used,
/// `f32` or `int8`; `egopose replay` runs that one unless told otherwise.
pub const LOCAL_PRECISION_KEY: &str = "local_precision";

/// int8 is kept only when its median run is at least this much faster than f32's: it is a
/// little less accurate (README, Local model), so a near tie goes to f32.
pub const INT8_MIN_SPEEDUP: f64 = 1.1;

/// Timed rounds (one f32 run and one int8 run each, alternating) of the start-up choice.
pub const PICK_ROUNDS: usize = 5;

/// What [`load_embedded`] ran and why.
#[derive(Clone, Debug, PartialEq)]
pub struct PrecisionChoice {
    /// The precision kept.
    pub precision: Precision,
    /// Median milliseconds per run, f32 then int8, when both were timed (policy `auto`).
    pub timed_ms: Option<(f64, f64)>,
    /// Runs of each that were timed.
    pub runs: usize,
}

impl core::fmt::Display for PrecisionChoice {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.timed_ms {
            None => write!(f, "{} (fixed)", self.precision.name()),
            Some((a, b)) => write!(
                f,
                "{} (timed at start-up on {}: f32 {a:.1} ms, int8 {b:.1} ms per run, median of {})",
                self.precision.name(),
                cpu_features(),
                self.runs
            ),
        }
    }
}

/// The precision to keep given the two medians: int8 only when it is [`INT8_MIN_SPEEDUP`]
/// times faster. So the one kept is never slower than the other by more than that factor.
pub fn faster_precision(f32_ms: f64, int8_ms: f64) -> Precision {
    if int8_ms * INT8_MIN_SPEEDUP <= f32_ms {
        Precision::Int8
    } else {
        Precision::F32
    }
}

/// The vector extensions tract's kernels are chosen by, for the start-up log.
pub fn cpu_features() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let mut f = vec!["x86_64"];
        macro_rules! has {
            ($($feat:tt),*) => {$(
                if std::arch::is_x86_feature_detected!($feat) {
                    f.push($feat);
                }
            )*};
        }
        has!("avx2", "fma", "avx512f", "avx512vnni", "avxvnni");
        f.join(" ")
    }
    #[cfg(target_arch = "aarch64")]
    {
        let mut f = vec!["aarch64"];
        if std::arch::is_aarch64_feature_detected!("dotprod") {
            f.push("dotprod");
        }
        f.join(" ")
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        std::env::consts::ARCH.to_string()
    }
}

/// The embedded model the policy asks for.
///
/// `Auto` loads both, runs each once (tract's first run allocates), then times
/// [`PICK_ROUNDS`] alternating rounds on a fixed textured input and keeps the faster by
/// [`faster_precision`]; the other model is dropped. A first round that finds one of them
/// more than 4x slower ends the timing there (a slow kernel path would otherwise cost seconds
/// of start-up). The choice is logged, with the CPU's vector extensions. On the AVX2 build
/// machine f32 wins by about 4x (README, Local model); on an ARM board int8 may.
pub fn load_embedded(
    policy: PrecisionPolicy,
    calib: &Calibration,
) -> Result<(TractModel, PrecisionChoice), ModelError> {
    if let PrecisionPolicy::Fixed(p) = policy {
        let m = TractModel::from_embedded(p, calib)?;
        let choice = PrecisionChoice {
            precision: p,
            timed_ms: None,
            runs: 0,
        };
        log::info!("local model: {}, {choice}", m.label());
        return Ok((m, choice));
    }
    let mut models = [
        TractModel::from_embedded(Precision::F32, calib)?,
        TractModel::from_embedded(Precision::Int8, calib)?,
    ];
    let input = timing_input();
    let mut out = Box::new(LocalOutput::zeroed());
    let mut times: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    let mut run = |m: &mut TractModel| -> Result<f64, ModelError> {
        let t = std::time::Instant::now();
        m.run_input(&input, &mut out).map_err(|e| ModelError::Run {
            model: m.label().to_string(),
            detail: format!("the start-up timing run failed: {e:?}"),
        })?;
        Ok(t.elapsed().as_secs_f64() * 1e3)
    };
    for m in models.iter_mut() {
        run(m)?;
    }
    for round in 0..PICK_ROUNDS {
        for (k, m) in models.iter_mut().enumerate() {
            times[k].push(run(m)?);
        }
        if round == 0 && (times[0][0] > 4.0 * times[1][0] || times[1][0] > 4.0 * times[0][0]) {
            break;
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (a, b) = (median(&mut times[0]), median(&mut times[1]));
    let precision = faster_precision(a, b);
    let choice = PrecisionChoice {
        precision,
        timed_ms: Some((a, b)),
        runs: times[0].len(),
    };
    let [m32, m8] = models;
    let m = if precision == Precision::Int8 {
        m8
    } else {
        m32
    };
    log::info!("local model: {}, {choice}", m.label());
    Ok((m, choice))
}

/// The input of the start-up timing and of `egopose local time`: a smooth pattern with hash
/// noise (inference time hardly depends on the values, but an all-zero input could take
/// shortcuts a frame does not). `scripts/runtime_bench.py` builds the same one for
/// onnxruntime: pixel `i` (row-major, `u = i % S`, `w = i / S`) is
/// `clamp((110 + 60 sin(0.05 u) cos(0.08 w) + (i * 2654435761 mod 2^32 >> 28)) / 255, 0, 1)`.
pub fn timing_input() -> Box<[f32; INPUT_LEN]> {
    let mut x = Box::new([0.0f32; INPUT_LEN]);
    for (i, v) in x.iter_mut().enumerate() {
        let (u, w) = ((i % INPUT_SIDE) as f32, (i / INPUT_SIDE) as f32);
        let h = ((i as u32).wrapping_mul(2_654_435_761) >> 28) as f32;
        *v = ((110.0 + 60.0 * (u * 0.05).sin() * (w * 0.08).cos() + h) / 255.0).clamp(0.0, 1.0);
    }
    x
}

/// Zeroes the upper halves of the x86 vector registers after a tract run (`vzeroupper`).
///
/// tract's x86 kernels (AVX2/FMA) return with those halves dirty, and this crate is built for
/// the x86-64 baseline (SSE2, legacy encoding). A CPU then runs every SSE instruction that
/// follows with a false dependency on the dirty state: the preprocessing of the next frame
/// took 2.4 ms after a tract run against 0.83 ms before the first one, and 0.86 ms once the
/// state was cleared (`examples/tract_profile.rs` times whole runs; the effect shows in
/// `cargo bench --bench local`, "infer" against "preprocess" + "run"). The solver and
/// decoder, also SSE, pay it too. On other architectures this does nothing.
#[allow(unsafe_code)]
fn clear_avx_upper_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the instruction exists on this CPU (checked at run time just above). It only
        // zeroes bits 128-255 of the vector registers, which hold no live value of this crate
        // here (built without AVX, it never uses them; the intrinsic tells the compiler what it
        // clobbers), and it reads or writes no memory.
        unsafe { std::arch::x86_64::_mm256_zeroupper() }
    }
}

/// Where the shipped confidence calibration lives, below the repository root.
pub const CONFIDENCE_PATH: &str = "models/local/confidence.json";

static EMBEDDED_CONFIDENCE: &str = include_str!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/models/local/confidence.json"
));

#[derive(serde::Deserialize)]
struct ConfidenceFile {
    radius_m: f32,
    knots: Vec<f32>,
    models: Vec<ConfidenceEntry>,
}

#[derive(serde::Deserialize)]
struct ConfidenceEntry {
    sha256: String,
    table: Vec<Vec<f32>>,
}

/// The shipped calibration of the model file whose SHA-256 is `sha256`, if one was fitted
/// ([`crate::local::confidence`]; `models/train/fit_confidence.py` writes the file). A file
/// that does not parse, or a table that is not a calibration, is an error naming the file.
pub fn shipped_confidence_map(sha256: &str) -> Result<Option<ConfidenceMap>, ModelError> {
    let bad = |detail: String| ModelError::Parse {
        model: CONFIDENCE_PATH.to_string(),
        detail,
    };
    let file: ConfidenceFile =
        serde_json::from_str(EMBEDDED_CONFIDENCE).map_err(|e| bad(e.to_string()))?;
    let knots_ok = file.knots.len() == KNOTS
        && file
            .knots
            .iter()
            .enumerate()
            .all(|(k, x)| (x - k as f32 / (KNOTS - 1) as f32).abs() < 1e-6);
    if !knots_ok || (file.radius_m - ConfidenceMap::RADIUS_M).abs() > 1e-6 {
        return Err(bad(format!(
            "expected {KNOTS} knots 0, 0.1, ..., 1 and radius_m {}",
            ConfidenceMap::RADIUS_M
        )));
    }
    let Some(entry) = file.models.iter().find(|m| m.sha256 == sha256) else {
        return Ok(None);
    };
    let mut table = [[0.0f32; KNOTS]; J];
    if entry.table.len() != J || entry.table.iter().any(|r| r.len() != KNOTS) {
        return Err(bad(format!(
            "table of {} is not {J} x {KNOTS}",
            entry.sha256
        )));
    }
    for (row, src) in table.iter_mut().zip(&entry.table) {
        row.copy_from_slice(src);
    }
    ConfidenceMap::new(table)
        .map(Some)
        .map_err(|e| bad(e.to_string()))
}

impl LocalModel for TractModel {
    fn confidence_map(&self) -> Option<&ConfidenceMap> {
        self.confidence.as_ref()
    }

    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError> {
        {
            let t = Arc::make_mut(&mut self.input);
            let mut view = t.try_as_plain_ram_mut().map_err(|_| LocalError::Runtime)?;
            let slice = view
                .as_slice_mut::<f32>()
                .map_err(|_| LocalError::Runtime)?;
            let buf: &mut [f32; INPUT_LEN] = slice.try_into().map_err(|_| LocalError::Runtime)?;
            self.pre.run(frame, buf)?;
        }
        self.run(out)
    }
}

/// Checks `bytes` (read from `path`) against the manifest entry with the same file name; gives
/// their SHA-256 (the entry's).
pub fn check_against_manifest(path: &Path, bytes: &[u8]) -> Result<&'static str, ModelError> {
    let file = path.file_name().and_then(|f| f.to_str()).unwrap_or("");
    let entry = crate::manifest::ARTIFACTS
        .iter()
        .find(|a| Path::new(a.path).file_name().and_then(|f| f.to_str()) == Some(file))
        .ok_or_else(|| ModelError::NotInManifest {
            path: path.to_path_buf(),
        })?;
    if bytes.len() as u64 != entry.bytes {
        return Err(ModelError::WrongSize {
            path: path.to_path_buf(),
            bytes: bytes.len() as u64,
            expected: entry.bytes,
        });
    }
    let sha256 = sha256_hex(bytes);
    if sha256 != entry.sha256 {
        return Err(ModelError::WrongHash {
            path: path.to_path_buf(),
            sha256,
            expected: entry.sha256.to_string(),
        });
    }
    Ok(entry.sha256)
}

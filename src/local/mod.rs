//! The local pose model's contract: what the pipeline hands a model and what it gets back.
//!
//! A local model sees one fisheye frame and returns, Mo2Cap2-style, 15 joint heatmaps at a
//! quarter of the input side and 15 joint depths (distance from the camera centre, metres). The
//! ONNX contract (ARCHITECTURE.md, Contracts): input `1 × 1 × S × S` grey in `[0, 1]` (the image
//! circle's bounding square, [`crate::camera::CropMap`]; 0 outside the circle), outputs
//! `heatmaps` `1 × 15 × S/4 × S/4` and `depth` `1 × 15`, and optionally `visibility` `1 × 15`
//! (P(joint in sight): the shipped model's head is fitted by `models/train/train_local.py
//! fit-vis`; a model without it reads 1 for every joint). Joint order:
//! [`crate::skeleton::Joint`].
//!
//! The core never names the runtime: the pipeline calls [`LocalModel`], which the std edge
//! implements with tract (the shipped CNN) and the simulator implements with a detector
//! synthesised from ground truth (evaluation mode (b)). Buffers are the caller's: a
//! [`LocalOutput`] is ~240 KiB, so make it once at start-up (boxed or static), never per frame.
//!
//! # The parts (per frame: preprocess → model → decode)
//!
//! - [`preprocess`] (core, no heap): a GREY8 or YUYV frame of the calibration's sensor size, or
//!   one already at the `S × S` crop geometry (what `egopose sim` records), to the model input
//!   through a sampling map made once at start-up ([`Preprocessor`]). The geometry is chosen by
//!   the frame's size; any other size or an inconsistent buffer is [`LocalError::BadFrame`].
//! - `tract` (std): `TractModel`, the embedded or manifest-checked ONNX model optimised once, with
//!   its preprocessing; it implements [`LocalModel`]. Load errors (corrupt, truncated, wrong
//!   shapes or names, wrong size or hash) are `ModelError`s naming the file and the problem.
//! - [`exposure`] (core, no heap): whether a frame shows anything at all (a covered lens, a
//!   black or blown-out frame does not; the pipeline then skips the model).
//! - [`decode`] (core, no heap): heatmap arg-max with a log-parabola subpixel refinement (exact
//!   for the Gaussian training targets), confidence = the peak's height clamped to `[0, 1]`
//!   (targets are unit-peak Gaussians) times the model's P(visible) where it has a visibility
//!   head, lift `p_cam = unproject(pixel) · depth` ([`LocalPose`]).
//! - [`confidence`] (core, no heap): the model's calibration from peak height to the
//!   probability that the joint is within 100 mm ([`ConfidenceMap`]); the pipeline applies the
//!   model's map ([`LocalModel::confidence_map`]) to what the records carry.
//!
//! Coordinates: image pixels ↔ crop (model input) by [`crate::camera::CropMap`] (pixel centres
//! at integers in both); crop `q` ↔ heatmap `h = (q + ½)/4 − ½`.
//!
//! # Measured (the shipped stage-5 models; README, "Local pose model")
//!
//! - Parity (`cargo test --test local -- --nocapture`, 2 golden frames): f32 max |tract −
//!   onnxruntime| 8.3e-7 (heatmaps), 6.4e-5 m (depth). int8: bit-identical heatmaps, depths
//!   within one output step; each of the 15 QLinearConvs, fed onnxruntime's own input, within
//!   one step (`models/train/int8_parity.py` shows where runtimes can round apart).
//! - Test split (`egopose local eval --data DIR --split test --precision both --stride 2`): f32
//!   PCK@10px 83.9 %, PA-MPJPE 105.7 mm; int8 83.9 %, 106.5 mm.
//! - Subpixel error on sampled Gaussians: 4.8e-7 cells worst (206 cases incl. border-adjacent).
//! - Allocations (`cargo test --test local_alloc -- --nocapture`): preprocess + decode 0; one
//!   tract run on a sensor frame: f32 141 allocations / 7.6 MB, int8 9,799 / 11.1 MB.
//! - Speed: `taskset -c 1 cargo bench --bench local` (README has the table).

use crate::hal::Frame;

pub mod confidence;
pub mod decode;
pub mod exposure;
pub mod preprocess;

pub use confidence::{ConfidenceMap, ConfidenceMapError};
pub use decode::{Decoder, LocalPose};
pub use preprocess::{Geometry, INPUT_LEN, Preprocessor};

/// Joints: the one joint count, [`crate::skeleton::NUM_JOINTS`], by its short name.
pub use crate::skeleton::NUM_JOINTS as J;
/// Model input side `S`, pixels.
pub const INPUT_SIDE: usize = 256;
/// Heatmap side `S/4`, cells.
pub const HEATMAP_SIDE: usize = INPUT_SIDE / 4;
/// Elements of one frame's heatmaps, `J · (S/4)²`.
pub const HEATMAP_LEN: usize = J * HEATMAP_SIDE * HEATMAP_SIDE;

/// One frame's raw model output.
///
/// `heatmaps[(j · W + row) · W + col]`, `W` = [`HEATMAP_SIDE`], cell centres at integer
/// coordinates; a crop pixel `q` maps to cell `(q + 0.5) / 4 − 0.5` (see
/// [`crate::solve::heatmap`]). `depth_m[j]` is `|p_cam|` of joint `j`. `visibility[j]` is the
/// model's probability that joint `j` is in sight (not behind the body or an object), from an
/// optional third ONNX output `visibility` `1 × 15`; a model without one writes 1.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalOutput {
    /// Heatmaps, joint-major (layout above).
    pub heatmaps: [f32; HEATMAP_LEN],
    /// Joint distance from the camera centre, metres.
    pub depth_m: [f32; J],
    /// P(joint visible), `[0, 1]`; 1 from a model that does not say.
    pub visibility: [f32; J],
}

impl LocalOutput {
    /// All heatmaps and depths zero (no joint seen anywhere), visibility 1 (not said).
    pub const fn zeroed() -> LocalOutput {
        LocalOutput {
            heatmaps: [0.0; HEATMAP_LEN],
            depth_m: [0.0; J],
            visibility: [1.0; J],
        }
    }

    /// The heatmap of joint `j` (`W · W`, row-major). Panics if `j >= J`.
    pub fn map(&self, j: usize) -> &[f32] {
        let n = HEATMAP_SIDE * HEATMAP_SIDE;
        &self.heatmaps[j * n..(j + 1) * n]
    }

    /// True when every heatmap cell and depth is finite.
    pub fn is_finite(&self) -> bool {
        self.heatmaps.iter().all(|v| v.is_finite())
            && self.depth_m.iter().all(|v| v.is_finite())
            && self.visibility.iter().all(|v| v.is_finite())
    }
}

/// Why a model produced no output for a frame. The pipeline turns each into an `invalid` record
/// (`bad_frame` or `model_failure`); none is fatal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LocalError {
    /// The frame's size or pixel format is not one the model's preprocessing accepts.
    BadFrame {
        /// Frame width, pixels.
        width: u32,
        /// Frame height, pixels.
        height: u32,
        /// The pixel format's code ([`crate::hal::PixelFormat::code`]).
        format: u8,
    },
    /// The runtime failed on this frame.
    Runtime,
    /// The output had a NaN or an infinity.
    NonFinite,
}

impl core::fmt::Display for LocalError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LocalError::BadFrame {
                width,
                height,
                format,
            } => write!(
                f,
                "frame {width} x {height} (pixel format code {format}) is not one the local model accepts"
            ),
            LocalError::Runtime => f.write_str("the local model's runtime failed on this frame"),
            LocalError::NonFinite => f.write_str("the local model's output is not finite"),
        }
    }
}

impl core::error::Error for LocalError {}

/// A local pose model: one frame in, heatmaps and depths out, into the caller's buffer.
pub trait LocalModel {
    /// Runs the model on `frame`, writing every element of `out`. On error `out` is unspecified.
    fn infer(&mut self, frame: &Frame<'_>, out: &mut LocalOutput) -> Result<(), LocalError>;

    /// What this model's raw peak heights mean ([`confidence`]); `None` (the default): not
    /// calibrated, the records carry the raw peaks.
    fn confidence_map(&self) -> Option<&ConfidenceMap> {
        None
    }
}

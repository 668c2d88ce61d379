//! The paper's metrics (Wang et al., ICCV 2021, Sec. 5.1) plus jitter and foot skate.
//!
//! All functions take slices of 15-joint frames (`[[f32; 3]; 15]`, metres, Mo2Cap2 order),
//! compute in f64 and return metres (the CLI prints millimetres). They allocate nothing and run
//! without std. Bad input is an error, never a NaN: mismatched lengths, empty input and
//! non-finite joints are rejected before any arithmetic, with the frame and joint named.
//!
//! ## Definitions
//! Let `e(p, g) = |p - g|` be one joint's Euclidean error. Every metric below is the mean of `e`
//! over all joints of all frames, after an alignment that differs by metric:
//! - [`mpjpe`]: **no alignment**, in whatever frame the two sequences share (the world frame for
//!   the pose CSV). Not root-relative. This is the error the avatar actually shows: it keeps
//!   scale, drift and the global offset that the three metrics below remove one way or another.
//! - [`pa_mpjpe`]: each predicted frame is aligned onto its ground-truth frame by its own
//!   similarity transform (rotation, translation, one uniform scale) found by Umeyama's
//!   least-squares method over the 15 joints (see [`crate::geometry::umeyama`]). The rotation is
//!   always proper, so a mirror image of the truth keeps an error (a reflection is not allowed).
//! - [`ba_mpjpe`]: both sequences are first re-targeted, frame by frame, to the bone lengths of
//!   the standard skeleton ([`skeleton::MEAN3D_BONE_LENGTHS`]): walking the kinematic tree from
//!   the root (the neck, [`skeleton::PARENTS`]), each joint is placed at its (already placed)
//!   parent plus the original bone direction times the standard length ([`retarget`]). Then
//!   PA-MPJPE of the re-targeted sequences.
//! - [`global_mpjpe`]: the sequence is cut into consecutive windows of `window` frames (the
//!   paper's 100); all joints of all frames of a window are aligned by **one** similarity
//!   transform (Umeyama over `15 * frames` points), then the mean error. The last window may be
//!   shorter: it is aligned on its own (every frame is evaluated exactly once) and weighs by its
//!   number of frames, because the result is the mean over all joints of all frames, not a mean
//!   of window means. A short last window is easier to align than a full one; callers that care
//!   can read the window count and tail length ([`WindowLayout`]).
//!   [`global_window_with`] with [`Align::Rigid`] gives the rigid-aligned variant (rotation and
//!   translation only): it keeps a wrong metric scale in the error, which the paper's
//!   similarity alignment forgives.
//!
//! Temporal measures ([`motion`]): jitter (mean joint acceleration magnitude, m/s^2) and foot
//! skate (horizontal foot motion while the ground truth foot is in contact, m per frame).
//!
//! ## Degenerate input
//! A frame whose 15 predicted joints coincide (e.g. an all-zero filler pose) has no similarity
//! alignment; PA- and BA-MPJPE return [`MetricError::DegeneratePrediction`] for it, and BA-MPJPE
//! returns [`MetricError::ZeroLengthBone`] for a bone of zero length (its direction is
//! undefined). Which frames to evaluate is the caller's policy (the `egopose eval` CLI leaves out
//! records whose status is invalid; see `tools::eval::report`).

pub mod motion;
mod procrustes;
pub mod trajectory;

pub use motion::{Accum, FootContact, FootSkate, foot_skate, jitter};
pub use procrustes::{fit_similarity_frames, fit_similarity_points};

use crate::geometry::{Align, AlignError, Similarity, umeyama};
use crate::skeleton::{self, NUM_BONES, NUM_JOINTS};
use glam::DVec3;

/// One 15-joint pose, metres, Mo2Cap2 order.
pub type Pose = [[f32; 3]; NUM_JOINTS];

/// Which of the two sequences a problem was found in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The prediction.
    Pred,
    /// The ground truth.
    Gt,
}

impl Side {
    /// `"prediction"` or `"ground truth"`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Side::Pred => "prediction",
            Side::Gt => "ground truth",
        }
    }
}

/// Why a metric could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MetricError {
    /// No frames were given.
    Empty,
    /// The two sequences differ in length.
    LengthMismatch {
        /// Frames of prediction.
        pred: usize,
        /// Frames of ground truth.
        gt: usize,
    },
    /// A joint coordinate is NaN or infinite.
    NonFinite {
        /// Which sequence.
        side: Side,
        /// Index of the frame in the slice.
        frame: usize,
        /// Joint index.
        joint: usize,
    },
    /// All predicted joints of the frame (or window) coincide: no alignment is defined.
    DegeneratePrediction {
        /// Index of the frame (for Global MPJPE: the first frame of the window).
        frame: usize,
    },
    /// A bone has zero length, so its direction (needed to re-target it) is undefined.
    ZeroLengthBone {
        /// Which sequence.
        side: Side,
        /// Index of the frame in the slice.
        frame: usize,
        /// The bone's child joint (bone `joint - 1` of [`skeleton::BONES`]).
        joint: usize,
    },
    /// The window length is zero.
    ZeroWindow,
    /// The frame period is zero, negative or not finite.
    BadTimeStep,
}

impl core::fmt::Display for MetricError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            MetricError::Empty => write!(f, "no frames to evaluate"),
            MetricError::LengthMismatch { pred, gt } => {
                write!(f, "prediction has {pred} frames but ground truth has {gt}")
            }
            MetricError::NonFinite { side, frame, joint } => write!(
                f,
                "{} frame {frame}: joint {joint} ({}) is not finite",
                side.as_str(),
                skeleton::NAMES[joint]
            ),
            MetricError::DegeneratePrediction { frame } => write!(
                f,
                "prediction frame {frame}: all joints coincide, no Procrustes alignment exists"
            ),
            MetricError::ZeroLengthBone { side, frame, joint } => write!(
                f,
                "{} frame {frame}: bone {} -> {} has zero length",
                side.as_str(),
                skeleton::NAMES[skeleton::PARENTS[joint]],
                skeleton::NAMES[joint]
            ),
            MetricError::ZeroWindow => write!(f, "the Global MPJPE window must be >= 1 frame"),
            MetricError::BadTimeStep => {
                write!(f, "the frame period must be positive and finite")
            }
        }
    }
}

/// Checks one sequence: not empty, every coordinate finite.
pub(crate) fn check_finite(poses: &[Pose], side: Side) -> Result<(), MetricError> {
    if poses.is_empty() {
        return Err(MetricError::Empty);
    }
    for (frame, pose) in poses.iter().enumerate() {
        for (joint, p) in pose.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(MetricError::NonFinite { side, frame, joint });
            }
        }
    }
    Ok(())
}

/// Checks a prediction / ground-truth pair: same length, not empty, all finite.
pub(crate) fn check_pair(pred: &[Pose], gt: &[Pose]) -> Result<(), MetricError> {
    if pred.len() != gt.len() {
        return Err(MetricError::LengthMismatch {
            pred: pred.len(),
            gt: gt.len(),
        });
    }
    check_finite(pred, Side::Pred)?;
    check_finite(gt, Side::Gt)
}

pub(crate) fn v(p: [f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

fn pose_points(pose: &Pose) -> [DVec3; NUM_JOINTS] {
    pose.map(v)
}

/// Mean joint error of one frame after applying `t` to the prediction.
fn frame_error(t: &Similarity, pred: &[DVec3; NUM_JOINTS], gt: &[DVec3; NUM_JOINTS]) -> f64 {
    let mut sum = 0.0;
    for (p, g) in pred.iter().zip(gt) {
        sum += (t.apply(*p) - *g).length();
    }
    sum / NUM_JOINTS as f64
}

/// MPJPE without any alignment (metres), in the frame both sequences are given in.
pub fn mpjpe(pred: &[Pose], gt: &[Pose]) -> Result<f64, MetricError> {
    check_pair(pred, gt)?;
    let mut sum = 0.0;
    for (p, g) in pred.iter().zip(gt) {
        sum += frame_error(&Similarity::IDENTITY, &pose_points(p), &pose_points(g));
    }
    Ok(sum / pred.len() as f64)
}

/// The per-frame similarity alignment of PA-MPJPE and its mean joint error (metres).
pub fn pa_frame(pred: &Pose, gt: &Pose, frame: usize) -> Result<(Similarity, f64), MetricError> {
    let (p, g) = (pose_points(pred), pose_points(gt));
    let t = umeyama(&p, &g, Align::Similarity).map_err(|e| match e {
        AlignError::Degenerate => MetricError::DegeneratePrediction { frame },
        // Counts are fixed at 15 and finiteness is checked by the callers; keep a sound mapping.
        AlignError::BadCount => MetricError::Empty,
        AlignError::NonFinite => MetricError::NonFinite {
            side: Side::Pred,
            frame,
            joint: 0,
        },
    })?;
    Ok((t, frame_error(&t, &p, &g)))
}

/// PA-MPJPE (metres): each frame aligned by its own similarity Procrustes (Umeyama, proper
/// rotation), mean joint error over all frames.
pub fn pa_mpjpe(pred: &[Pose], gt: &[Pose]) -> Result<f64, MetricError> {
    check_pair(pred, gt)?;
    let mut sum = 0.0;
    for (i, (p, g)) in pred.iter().zip(gt).enumerate() {
        sum += pa_frame(p, g, i)?.1;
    }
    Ok(sum / pred.len() as f64)
}

/// Re-targets a pose to the given bone lengths, keeping the root position and every bone's
/// direction: joints are placed in tree order (parents first), child = parent + direction *
/// length. `lengths[b]` is bone `b` of [`skeleton::BONES`] (child joint `b + 1`).
///
/// Errors with [`MetricError::ZeroLengthBone`] (with `frame` as given) when a bone has zero
/// length; non-finite input is the caller's to reject.
pub fn retarget(
    pose: &Pose,
    lengths: &[f32; NUM_BONES],
    side: Side,
    frame: usize,
) -> Result<[DVec3; NUM_JOINTS], MetricError> {
    let src = pose_points(pose);
    let mut out = [DVec3::ZERO; NUM_JOINTS];
    out[0] = src[0];
    for j in 1..NUM_JOINTS {
        let parent = skeleton::PARENTS[j];
        let dir = src[j] - src[parent];
        let len = dir.length();
        if len == 0.0 {
            return Err(MetricError::ZeroLengthBone {
                side,
                frame,
                joint: j,
            });
        }
        out[j] = out[parent] + dir * (lengths[j - 1] as f64 / len);
    }
    Ok(out)
}

/// BA-MPJPE (metres): both sequences re-targeted to [`skeleton::MEAN3D_BONE_LENGTHS`] frame by
/// frame ([`retarget`]), then PA-MPJPE.
pub fn ba_mpjpe(pred: &[Pose], gt: &[Pose]) -> Result<f64, MetricError> {
    ba_mpjpe_with(pred, gt, &skeleton::MEAN3D_BONE_LENGTHS)
}

/// BA-MPJPE with the standard skeleton's bone lengths given explicitly.
pub fn ba_mpjpe_with(
    pred: &[Pose],
    gt: &[Pose],
    lengths: &[f32; NUM_BONES],
) -> Result<f64, MetricError> {
    check_pair(pred, gt)?;
    let mut sum = 0.0;
    for (i, (p, g)) in pred.iter().zip(gt).enumerate() {
        let p = retarget(p, lengths, Side::Pred, i)?;
        let g = retarget(g, lengths, Side::Gt, i)?;
        let t = umeyama(&p, &g, Align::Similarity)
            .map_err(|_| MetricError::DegeneratePrediction { frame: i })?;
        sum += frame_error(&t, &p, &g);
    }
    Ok(sum / pred.len() as f64)
}

/// How a sequence of `frames` frames splits into Global MPJPE windows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowLayout {
    /// Number of windows (the last one may be partial).
    pub windows: usize,
    /// Frames in the last window (equal to the window length when the split is exact).
    pub last_frames: usize,
}

impl WindowLayout {
    /// The layout of `frames` frames in windows of `window` frames.
    pub fn new(frames: usize, window: usize) -> Result<Self, MetricError> {
        if window == 0 {
            return Err(MetricError::ZeroWindow);
        }
        if frames == 0 {
            return Err(MetricError::Empty);
        }
        let windows = frames.div_ceil(window);
        Ok(WindowLayout {
            windows,
            last_frames: frames - (windows - 1) * window,
        })
    }
}

/// Mean joint error (metres) of one window after aligning all its joints with one similarity
/// transform; also returns the transform. `first_frame` only labels errors.
pub fn global_window(
    pred: &[Pose],
    gt: &[Pose],
    first_frame: usize,
) -> Result<(Similarity, f64), MetricError> {
    global_window_with(pred, gt, first_frame, Align::Similarity)
}

/// [`global_window`] with the alignment `align`: [`Align::Rigid`] keeps the prediction's
/// scale (a rigid-aligned Global MPJPE, which charges a wrong metric scale), where the paper's
/// similarity removes it.
pub fn global_window_with(
    pred: &[Pose],
    gt: &[Pose],
    first_frame: usize,
    align: Align,
) -> Result<(Similarity, f64), MetricError> {
    check_pair(pred, gt)?;
    let t = procrustes::fit_frames(pred, gt, align)
        .map_err(|_| MetricError::DegeneratePrediction { frame: first_frame })?;
    let mut sum = 0.0;
    for (p, g) in pred.iter().zip(gt) {
        sum += frame_error(&t, &pose_points(p), &pose_points(g));
    }
    Ok((t, sum / pred.len() as f64))
}

/// Global MPJPE (metres): consecutive windows of `window` frames (the paper uses 100), each
/// aligned by one similarity Procrustes over all its joints; the mean over all joints of all
/// frames. The last, possibly partial, window is aligned on its own.
pub fn global_mpjpe(pred: &[Pose], gt: &[Pose], window: usize) -> Result<f64, MetricError> {
    check_pair(pred, gt)?;
    WindowLayout::new(pred.len(), window)?;
    let mut sum = 0.0;
    for (k, (p, g)) in pred.chunks(window).zip(gt.chunks(window)).enumerate() {
        sum += global_window(p, g, k * window)?.1 * p.len() as f64;
    }
    Ok(sum / pred.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::MEAN3D_CAM;
    use glam::{DMat3, DQuat};

    fn moved(pose: &Pose, t: &Similarity) -> Pose {
        pose.map(|p| {
            let q = t.apply(v(p));
            [q.x as f32, q.y as f32, q.z as f32]
        })
    }

    #[test]
    fn errors_are_values_not_nan() {
        let a = [MEAN3D_CAM; 3];
        assert_eq!(mpjpe(&[], &[]), Err(MetricError::Empty));
        assert_eq!(
            pa_mpjpe(&a[..2], &a),
            Err(MetricError::LengthMismatch { pred: 2, gt: 3 })
        );
        let mut b = a;
        b[1][7][2] = f32::NAN;
        let want = MetricError::NonFinite {
            side: Side::Gt,
            frame: 1,
            joint: 7,
        };
        assert_eq!(global_mpjpe(&a, &b, 100), Err(want));
        assert_eq!(ba_mpjpe(&a, &b), Err(want));
        b[1][7][2] = f32::INFINITY;
        assert_eq!(
            mpjpe(&b, &a).unwrap_err(),
            MetricError::NonFinite {
                side: Side::Pred,
                frame: 1,
                joint: 7
            }
        );
        assert_eq!(global_mpjpe(&a, &a, 0), Err(MetricError::ZeroWindow));
        let zero = [[[0.0f32; 3]; NUM_JOINTS]; 3];
        assert_eq!(
            pa_mpjpe(&zero, &a),
            Err(MetricError::DegeneratePrediction { frame: 0 })
        );
        assert_eq!(
            ba_mpjpe(&zero, &a),
            Err(MetricError::ZeroLengthBone {
                side: Side::Pred,
                frame: 0,
                joint: 1
            })
        );
    }

    #[test]
    fn window_layout_counts_the_partial_tail() {
        assert_eq!(
            WindowLayout::new(130, 100).unwrap(),
            WindowLayout {
                windows: 2,
                last_frames: 30
            }
        );
        assert_eq!(
            WindowLayout::new(200, 100).unwrap(),
            WindowLayout {
                windows: 2,
                last_frames: 100
            }
        );
        assert_eq!(
            WindowLayout::new(7, 100).unwrap(),
            WindowLayout {
                windows: 1,
                last_frames: 7
            }
        );
    }

    #[test]
    fn pa_frame_recovers_the_similarity() {
        let t = Similarity {
            scale: 0.8,
            rotation: DMat3::from_quat(DQuat::from_axis_angle(
                DVec3::new(0.3, 1.0, -0.2).normalize(),
                1.3,
            )),
            translation: DVec3::new(1.0, 2.0, -0.5),
        };
        let gt = moved(&MEAN3D_CAM, &t);
        let (fit, err) = pa_frame(&MEAN3D_CAM, &gt, 0).unwrap();
        assert!((fit.scale - 0.8).abs() < 1e-6);
        assert!(err < 1e-6, "{err}");
    }

    #[test]
    fn rigid_global_window_charges_the_scale_the_similarity_forgives() {
        let gt = [MEAN3D_CAM; 4];
        let t = Similarity {
            scale: 1.2,
            rotation: DMat3::from_quat(DQuat::from_rotation_z(0.7)),
            translation: DVec3::new(0.3, -1.0, 2.0),
        };
        let pred = gt.map(|p| moved(&p, &t));
        let (_, sim) = global_window(&pred, &gt, 0).unwrap();
        let (fit, rigid) = global_window_with(&pred, &gt, 0, Align::Rigid).unwrap();
        assert!(sim < 1e-6, "{sim}");
        assert_eq!(fit.scale, 1.0);
        // A 20 % scale error leaves each joint off by 20 % of its distance from the centroid
        // (after the best rotation and translation): about 20 % of the skeleton's spread.
        assert!(rigid > 0.02 && rigid < 0.2, "{rigid}");
        let (_, same) = global_window_with(&gt, &gt, 0, Align::Rigid).unwrap();
        assert!(same < 1e-9);
    }
}

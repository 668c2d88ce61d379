//! Tools (std, on a workstation): everything that makes, scores or draws data, and never runs
//! on the board.
//!
//! - [`sim`]: the simulator (fisheye renderer, scenes, IMU and VO models, the noisy detector of
//!   evaluation mode (b), the local model's training set).
//! - [`session`]: a simulated session recording from a mocap clip (`egopose sim`).
//! - [`truth`]: the oracle camera and truth lookup of simulated recordings.
//! - [`mocap`]: real motion capture (BVH, DeepMimic) to 15-joint world trajectories and the head
//!   camera's pose.
//! - [`eval`]: the paper's table over runs, evaluation reports and figures, fusion scoring, the
//!   local model's and the solver's evaluations, Allan deviation.
//! - [`prior_windows`]: the motion priors' training windows.
//! - [`split`], [`npy`], [`matv5`]: the train/test split file, NumPy arrays and MAT v5 files.
//! - [`viz`], [`plot`]: an RGB canvas written as PNG, a bitmap font and plot axes.
pub mod detections;
pub mod eval;
pub mod matv5;
pub mod mocap;
pub mod npy;
pub mod plot;
pub mod prior_windows;
pub mod session;
pub mod sim;
pub mod split;
pub mod truth;
pub mod viz;

/// A file a tool could not use: which file, and what is wrong with it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileError {
    /// The file.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

impl FileError {
    /// An error about `file`.
    pub fn new(file: impl Into<String>, message: impl Into<String>) -> Self {
        FileError {
            file: file.into(),
            message: message.into(),
        }
    }
}

impl std::fmt::Display for FileError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.file, self.message)
    }
}

impl std::error::Error for FileError {}

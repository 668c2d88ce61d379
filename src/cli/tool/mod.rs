//! The tool commands (feature `tools`): simulation, mocap import, evaluation and training-data
//! export. Each file parses its arguments, calls `egopose::tools` and prints.
pub mod demo;
pub mod eval;
pub mod fuse;
pub mod imu;
pub mod local;
pub mod mean3d;
pub mod mocap;
pub mod overlay;
pub mod prior;
pub mod render;
pub mod sim;
pub mod soak;
pub mod solve;

//! Subcommands of the `egopose` binary, one file each.
pub mod calib;
pub mod eval;
pub mod mean3d;
pub mod mocap;
pub mod overlay;
pub mod record;
pub mod solve;

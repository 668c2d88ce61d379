//! Subcommands of the `egopose` binary, one file each.
pub mod calib;
pub mod overlay;
pub mod eval;
pub mod mean3d;
pub mod record;
pub mod mocap;

//! Subcommands of the `egopose` binary, one file each.
pub mod calib;
pub mod demo;
pub mod eval;
pub mod fuse;
pub mod imu;
pub mod local;
pub mod mean3d;
pub mod mocap;
pub mod overlay;
pub mod prior;
pub mod record;
pub mod render;
pub mod replay;
pub mod sim;
pub mod solve;

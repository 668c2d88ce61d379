//! Subcommands of the `egopose` binary, one file each: parse the arguments, call the library,
//! print. The device commands are in every build; the tools' only with feature `tools`.
pub mod calib;
pub mod record;
pub mod replay;

#[cfg(feature = "tools")]
pub mod demo;
#[cfg(feature = "tools")]
pub mod eval;
#[cfg(feature = "tools")]
pub mod fuse;
#[cfg(feature = "tools")]
pub mod imu;
#[cfg(feature = "tools")]
pub mod local;
#[cfg(feature = "tools")]
pub mod mean3d;
#[cfg(feature = "tools")]
pub mod mocap;
#[cfg(feature = "tools")]
pub mod overlay;
#[cfg(feature = "tools")]
pub mod prior;
#[cfg(feature = "tools")]
pub mod render;
#[cfg(feature = "tools")]
pub mod sim;
#[cfg(feature = "tools")]
pub mod solve;

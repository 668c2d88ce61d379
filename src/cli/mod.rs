//! Subcommands of the `egopose` binary, one file each.
pub mod mocap;

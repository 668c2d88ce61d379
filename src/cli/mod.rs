//! Subcommands of the `egopose` binary, one file each.
pub mod eval;
pub mod mean3d;

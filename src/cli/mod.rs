//! Subcommands of the `egopose` binary, one file each: parse the arguments, call the library,
//! print. The device commands are in every build; the tool commands ([`tool`]) only with
//! feature `tools`.
pub mod calib;
pub mod record;
pub mod replay;
pub mod run;

#[cfg(feature = "tools")]
pub mod tool;

//! Running the `egopose` binary from integration tests.

use std::process::{Command, Output};

/// Runs `egopose args`, whatever its exit status.
pub fn egopose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_egopose"))
        .args(args)
        .output()
        .expect("running egopose")
}

/// Runs `egopose args`, which must succeed; its stdout.
pub fn ok(args: &[&str]) -> String {
    let o = egopose(args);
    assert!(
        o.status.success(),
        "egopose {args:?} failed ({}):\n{}{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

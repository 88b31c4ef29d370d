//! What the command-line tests share: running the `ovi` binary built for them, reading
//! what it printed, and a fresh scratch directory. Each test file declares `mod common;`
//! and uses the helpers it needs.
#![allow(dead_code)] // no test file uses every helper

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the `ovi` binary with `args` and waits for it.
pub fn ovi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(args)
        .output()
        .expect("ovi runs")
}

/// What `o` wrote to standard error, as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `ovi-{prefix}-{name}-{pid}` in the temporary directory, removed if a previous run left
/// it: unique to this test process, and not created.
pub fn fresh_tmp(prefix: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ovi-{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

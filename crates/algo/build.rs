//! Embeds the commit of the source tree this crate is compiled from as `OVI_BUILD_COMMIT`,
//! so a ledger's `run.json` names the code that ran, not whatever the tree holds when the
//! run ends. `OVI_GIT_COMMIT` in the build environment overrides it; without git (a
//! source tarball) it is `unknown`. A tree whose tracked files differ from the commit
//! gets `-dirty`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// The commit and dirty state, telling cargo to run this again when either may change.
fn describe() -> String {
    let Some(head) = git(&["rev-parse", "HEAD"]) else {
        return "unknown".into();
    };
    // HEAD moves: the HEAD file, the branch it names (loose or packed) and the index.
    let mut watch: Vec<String> = vec!["HEAD".into(), "index".into(), "packed-refs".into()];
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watch.push(branch);
    }
    // Only files that exist: cargo treats a missing watched file as always changed, so a
    // repository without `packed-refs` (one whose refs were never packed) would rebuild
    // this crate and everything above it on every cargo command. Packing a ref later
    // deletes its loose file, which is watched.
    for name in watch {
        if let Some(path) = git(&["rev-parse", "--git-path", &name]) {
            if Path::new(&path).exists() {
                println!("cargo:rerun-if-changed={path}");
            }
        }
    }
    // The tracked sources change without the index changing: watch them too.
    if let Some(top) = git(&["rev-parse", "--show-toplevel"]) {
        let top = PathBuf::from(top);
        for p in ["crates", "Cargo.toml", "Cargo.lock"] {
            let path = top.join(p);
            if path.exists() {
                println!("cargo:rerun-if-changed={}", path.display());
            }
        }
    }
    // `--no-optional-locks`: status must not refresh the index it is watching.
    let dirty = git(&[
        "--no-optional-locks",
        "status",
        "--porcelain",
        "--untracked-files=no",
    ])
    .is_some_and(|s| !s.is_empty());
    if dirty {
        format!("{head}-dirty")
    } else {
        head
    }
}

fn main() {
    println!("cargo:rerun-if-env-changed=OVI_GIT_COMMIT");
    let commit = match std::env::var("OVI_GIT_COMMIT") {
        Ok(c) if !c.is_empty() => c,
        _ => describe(),
    };
    println!("cargo:rustc-env=OVI_BUILD_COMMIT={commit}");
}

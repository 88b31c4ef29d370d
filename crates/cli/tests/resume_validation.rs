//! Resume trusts nothing it reads back: a `state.json` whose counters are inconsistent or
//! whose `metrics_bytes` would cut `metrics.jsonl` mid-line or empty it, a `buffer.bin`
//! from another environment, or a config whose `buffer_size` no longer matches the saved
//! buffer is refused with exit 2 and a message naming the file and field, and
//! `metrics.jsonl` is left exactly as it was.

use std::path::{Path, PathBuf};

mod common;
use common::ovi;

fn tmp(name: &str) -> PathBuf {
    common::fresh_tmp("resume", name)
}

/// A finished checkpoint of a short matrix-game VDN run, as in the campaign's reproduction.
fn trained(name: &str, preset: &str, extra: &[&str]) -> PathBuf {
    let dir = tmp(name);
    let mut args = vec![
        "train",
        "--preset",
        preset,
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let o = ovi(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    dir
}

fn matrix_run(name: &str) -> PathBuf {
    trained(
        name,
        "matrix-ovi/vdn",
        &[
            "--set",
            "run.t_max=500",
            "--set",
            "run.checkpoint_interval=250",
        ],
    )
}

fn edit_state(dir: &Path, key: &str, value: serde_json::Value) {
    let p = dir.join("checkpoint/state.json");
    let mut s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    s[key] = value;
    std::fs::write(&p, serde_json::to_string_pretty(&s).unwrap()).unwrap();
}

/// Resumes and expects exit 2 with `want` in the message and metrics.jsonl untouched.
/// The checkpoint's `checksums.json` is removed first (as in a checkpoint written before
/// checksums): these files are consistent bytes with wrong contents, which the field
/// checks must catch on their own; `checkpoint_integrity.rs` tests the checksums.
fn refused(dir: &Path, want: &str) {
    let _ = std::fs::remove_file(dir.join("checkpoint/checksums.json"));
    let before = std::fs::read(dir.join("metrics.jsonl")).unwrap();
    let o = ovi(&["train", "--resume", dir.to_str().unwrap(), "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert!(err.contains(want), "{err:?} should contain {want:?}");
    assert_eq!(
        std::fs::read(dir.join("metrics.jsonl")).unwrap(),
        before,
        "metrics.jsonl changed"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn metrics_bytes_in_the_middle_of_a_line_is_refused() {
    let d = matrix_run("midline");
    edit_state(&d, "metrics_bytes", 100.into());
    refused(&d, "metrics_bytes (100) is not at the end of a line");
}

#[test]
fn metrics_bytes_zero_after_training_is_refused_not_an_empty_metrics_file() {
    let d = matrix_run("zero");
    edit_state(&d, "metrics_bytes", 0.into());
    refused(&d, "metrics_bytes is 0 at t_env");
}

#[test]
fn a_counter_near_two_to_the_64_is_refused() {
    let d = matrix_run("wrap");
    edit_state(&d, "t_env", u64::MAX.into());
    refused(&d, "t_env is 18446744073709551615, expected below 2^53");
}

#[test]
fn a_predator_prey_buffer_in_a_matrix_run_is_refused_naming_the_episode() {
    let d = matrix_run("foreign");
    let pp = trained(
        "foreign-pp",
        "pred-prey/vdn",
        &[
            "--set",
            "run.t_max=400",
            "--set",
            "learner.buffer_size=5000",
            "--set",
            "run.test_episodes=1",
        ],
    );
    std::fs::copy(
        pp.join("checkpoint/buffer.bin"),
        d.join("checkpoint/buffer.bin"),
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&pp);
    refused(
        &d,
        "buffer.bin: episode 0: n_agents is 8, the environment has 2 agents",
    );
}

#[test]
fn a_buffer_size_edited_between_runs_is_refused() {
    let d = matrix_run("bufsize");
    let p = d.join("config.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains("buffer_size = 5000"), "{text}");
    std::fs::write(&p, text.replace("buffer_size = 5000", "buffer_size = 100")).unwrap();
    refused(
        &d,
        "learner.buffer_size is 100 here but 5000 in the checkpoint's config",
    );
}

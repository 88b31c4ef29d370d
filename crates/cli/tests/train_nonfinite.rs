//! A loss that becomes NaN or infinite stops the run with an error naming the update and
//! the loss term, and leaves the last checkpoint intact and loadable.

use std::process::Command;

#[test]
fn non_finite_loss_stops_the_run_naming_the_term_and_keeps_the_last_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    // An absurd learning rate blows the parameters up within a few updates; a checkpoint
    // is written at step 25, before the first update (updates start at 32 episodes).
    let out = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["train", "--preset", "matrix-ovi/qmix", "--quiet", "--out"])
        .arg(&dir)
        .args([
            "--set",
            "learner.lr=1e300",
            "--set",
            "run.t_max=400",
            "--set",
            "run.test_interval=25",
            "--set",
            "run.checkpoint_interval=25",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {stderr}");
    assert!(
        stderr.contains("non-finite loss at update"),
        "stderr: {stderr}"
    );
    assert!(stderr.contains("`loss"), "the term is named: {stderr}");
    assert!(
        stderr.contains("last checkpoint is intact"),
        "stderr: {stderr}"
    );

    // The checkpoint on disk is complete and loads: greedy evaluation from it works.
    let state = std::fs::read_to_string(dir.join("checkpoint/state.json")).unwrap();
    assert!(state.contains("\"t_env\""), "{state}");
    let eval = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["eval", "--episodes", "1"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        eval.status.success(),
        "eval: {}",
        String::from_utf8_lossy(&eval.stderr)
    );
}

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
    // The component that overflowed, not the total it makes non-finite.
    assert!(
        stderr.contains("`loss_td` = "),
        "the term is named: {stderr}"
    );
    assert!(
        stderr.contains("the last checkpoint (t_env ") && stderr.contains(") is intact"),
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

/// Runs a preset with a huge learning rate; expects exit 1 with the non-finite-loss error
/// naming a component term, and no panic (issue 18, case 2: softmax used to panic).
fn diverges(preset: &str, lr: &str, checkpoint_interval: &str) -> String {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["train", "--preset", preset, "--quiet", "--out"])
        .arg(tmp.path().join("run"))
        .args(["--set", &format!("learner.lr={lr}")])
        .args(["--set", "run.test_interval=10"])
        .args([
            "--set",
            &format!("run.checkpoint_interval={checkpoint_interval}"),
        ])
        .args(["--set", "run.t_max=300"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{preset}: {stderr}");
    assert!(!stderr.contains("panicked"), "{preset}: {stderr}");
    assert!(
        stderr.contains("non-finite loss at update") && !stderr.contains("`loss` ="),
        "{preset}: {stderr}"
    );
    stderr
}

#[test]
fn maven_and_qplex_ovi_at_huge_learning_rates_reach_the_error_instead_of_a_panic() {
    // The learning rates overflow f32 within 300 steps; f64's range needs more.
    let f64_build = cfg!(feature = "f64");
    for (preset, lr) in [
        ("matrix-ovi/maven", if f64_build { "1e150" } else { "1e20" }),
        (
            "matrix-ovi/maven-hier",
            if f64_build { "1e150" } else { "1e38" },
        ),
        (
            "matrix-ovi/qplex-ovi",
            if f64_build { "1e150" } else { "1e38" },
        ),
    ] {
        let e = diverges(preset, lr, "10");
        assert!(e.contains("is intact"), "{e}");
    }
}

#[test]
fn without_a_checkpoint_the_error_does_not_claim_one() {
    let lr = if cfg!(feature = "f64") {
        "1e150"
    } else {
        "1e38"
    };
    let e = diverges("matrix-ovi/qplex-ovi", lr, "0");
    assert!(e.contains("no checkpoint had been written yet"), "{e}");
    assert!(!e.contains("intact"), "{e}");
}

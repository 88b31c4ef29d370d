//! Resources are bounded before work starts (issue 18, cases 3 and 12): sizes that pass
//! validation one by one but cannot fit are refused with exit 2, the estimate and the
//! machine's memory (or the `--max-memory` limit) in the message, and no run directory;
//! a sweep of a billion runs is refused at once, by arithmetic, before it is expanded.

use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{ovi, stderr};

fn refused_train(name: &str, preset: &str, sets: &[&str], extra: &[&str], want: &str) {
    let d = std::env::temp_dir().join(format!("ovi-res-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let mut args = vec![
        "train",
        "--preset",
        preset,
        "--quiet",
        "--out",
        d.to_str().unwrap(),
    ];
    for s in sets {
        args.push("--set");
        args.push(s);
    }
    args.extend_from_slice(extra);
    let t0 = Instant::now();
    let o = ovi(&args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{sets:?}: {err}");
    assert!(
        err.contains("this config needs about") && err.contains(want),
        "{sets:?}: {err}"
    );
    assert!(!d.exists(), "{sets:?}: a run directory was created");
    assert!(t0.elapsed() < Duration::from_secs(20), "{sets:?}: slow");
}

#[test]
fn sizes_that_cannot_fit_are_refused_before_anything_is_written() {
    let mem = "this machine's memory";
    refused_train(
        "tests",
        "matrix-ovi/vdn",
        &["run.test_episodes=1000000000000"],
        &[],
        mem,
    );
    refused_train(
        "hidden",
        "matrix-ovi/vdn",
        &["learner.agent_hidden=20000"],
        &[],
        mem,
    );
    refused_train(
        "state",
        "matrix-ovi/vdn",
        &["env.state_dim=1048576"],
        &[],
        mem,
    );
    refused_train(
        "limit",
        "pred-prey/vdn",
        &["env.episode_limit=1000000000000"],
        &[],
        mem,
    );
    refused_train(
        "grid",
        "pred-prey/vdn",
        &["env.rows=1000", "env.cols=1000", "env.n_agents=70000"],
        &[],
        mem,
    );
}

#[test]
fn max_memory_lowers_or_raises_the_limit() {
    refused_train(
        "maxmem",
        "matrix-ovi/vdn",
        &["run.t_max=100"],
        &["--max-memory", "1K"],
        "more than the --max-memory limit (1.0 KiB)",
    );
    let o = ovi(&[
        "train",
        "--preset",
        "matrix-ovi/vdn",
        "--max-memory",
        "lots",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--max-memory"), "{}", stderr(&o));
}

#[test]
fn a_billion_run_sweep_is_refused_at_once() {
    let d = std::env::temp_dir().join(format!("ovi-res-big-{}", std::process::id()));
    let t0 = Instant::now();
    let o = ovi(&[
        "sweep",
        "--preset",
        "matrix-ovi/qmix-ovi",
        "--grid",
        "learner.ovi.beta=0.1,0.2",
        "--seeds",
        "1000000000",
        "--out",
        d.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("2000000000 runs (2 points × 1000000000 seeds)"),
        "{err}"
    );
    assert!(!d.exists());
    assert!(t0.elapsed() < Duration::from_secs(10));
    // A 10^6-point grid: six axes of ten values.
    let axis = |k: &str| format!("{k}=1,2,3,4,5,6,7,8,9,10");
    let keys = [
        "learner.agent_hidden",
        "learner.mixing_embed",
        "learner.hypernet_embed",
        "learner.batch_size",
        "learner.target_update_interval",
        "run.test_episodes",
    ];
    let mut args = vec![
        "sweep".to_string(),
        "--preset".into(),
        "matrix-ovi/qmix".into(),
        "--out".into(),
        d.to_str().unwrap().into(),
    ];
    for k in keys {
        args.push("--grid".into());
        args.push(axis(k));
    }
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(&args)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("1000000 runs"), "{}", stderr(&o));
    assert!(!d.exists());
}

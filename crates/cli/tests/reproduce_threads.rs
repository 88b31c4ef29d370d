//! `ovi reproduce --threads 2`: each run's update runs on two threads, exactly as `ovi
//! train --threads 2` would (the same metrics, bit for bit), its clock counts two cores,
//! and tabular OVI, which has no gradient step to split, stays on one.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

const TINY: &[&str] = &[
    "--set",
    "run.t_max=200",
    "--set",
    "run.test_interval=100",
    "--set",
    "run.checkpoint_interval=100",
];

fn ovi(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(args)
        .output()
        .expect("ovi runs");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "ovi {args:?}: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `core_s / wall_s` of a ledger entry.
fn cores(entry: &Path) -> f64 {
    let info: Value = serde_json::from_str(&read(&entry.join("run.json"))).unwrap();
    assert_eq!(info["wall_time_source"], "checkpoints");
    info["core_s"].as_f64().unwrap() / info["wall_s"].as_f64().unwrap()
}

#[test]
fn reproduce_threads_runs_each_update_as_train_threads_does() {
    let t = tempfile::tempdir().unwrap();
    let (ledger, work, alone) = (
        t.path().join("ledger"),
        t.path().join("work"),
        t.path().join("alone"),
    );
    let mut args = vec![
        "reproduce",
        "matrix-game",
        "--algos",
        "qmix-ovi,tabular-ovi",
        "--seeds",
        "1",
        "--jobs",
        "1",
        "--threads",
        "2",
        "--quiet",
        "--ledger",
        s(&ledger),
        "--out",
        s(&work),
    ];
    args.extend(TINY);
    ovi(&args);
    let mut train = vec![
        "train",
        "--preset",
        "matrix-ovi/qmix-ovi",
        "--seed",
        "0",
        "--threads",
        "2",
        "--quiet",
        "--out",
        s(&alone),
    ];
    train.extend(TINY);
    ovi(&train);
    let entry = ledger.join("matrix-game/qmix-ovi/seed0");
    assert_eq!(
        read(&entry.join("metrics.jsonl")),
        read(&alone.join("metrics.jsonl"))
    );
    // Two threads from the first step (a few microseconds of setup count once).
    let c = cores(&entry);
    assert!(c > 1.9 && c <= 2.0, "core_s / wall_s = {c}");
    let c = cores(&ledger.join("matrix-game/tabular-ovi/seed0"));
    assert!(
        (c - 1.0).abs() < 1e-12,
        "tabular OVI: core_s / wall_s = {c}"
    );
}

//! The run's clock (`checkpoint/clock.json`): it sums the wall time of every session that
//! produced a run, not the time between them, weights core time by the update threads,
//! and a run resumed from a checkpoint without a clock does not claim a complete one.

use ovi_algo::config::Config;
use ovi_algo::experiment::ledger::info::RunInfo;
use ovi_algo::run::checksum::write_manifest;
use ovi_algo::run::{create_run_dir, read_clock, Run, RunLock, CHECKPOINT_DIR};
use ovi_algo::{overrides, presets};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn config(t_max: u64) -> Config {
    let mut t = presets::table("matrix-ovi/vdn").expect("preset");
    for s in [
        format!("run.t_max={t_max}"),
        "run.test_interval=20".into(),
        "run.checkpoint_interval=20".into(),
        "run.test_episodes=2".into(),
    ] {
        overrides::apply(&mut t, &s).expect("override");
    }
    Config::from_table(t).expect("valid")
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ovi-clock-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A first session to 40 steps.
fn first_session(d: &Path) {
    let cfg = config(40);
    let lock = RunLock::acquire(d).unwrap();
    create_run_dir(&cfg, &lock, false).unwrap();
    Run::start(cfg, d).unwrap().run_to_end(&mut |_| {}).unwrap();
}

/// Extends the run to 80 steps (`run.t_max` may change on resume).
fn extend(d: &Path) {
    std::fs::write(d.join("config.toml"), config(80).to_toml_string()).unwrap();
}

#[test]
fn the_clock_sums_the_sessions_and_weights_core_time_by_threads() {
    let d = dir("sessions");
    first_session(&d);
    let c1 = read_clock(&d).unwrap().expect("a clock");
    assert!(c1.complete && c1.wall_s > 0.0, "{c1:?}");
    assert_eq!(c1.core_s, c1.wall_s, "one thread");

    // The second session starts a second after the first ended: that gap is not counted.
    let gap = 1.0;
    std::thread::sleep(Duration::from_secs_f64(gap));
    extend(&d);
    let mut r = Run::resume(&d).unwrap();
    r.set_threads(2).unwrap();
    std::thread::sleep(Duration::from_millis(30));
    r.run_to_end(&mut |_| {}).unwrap();
    drop(r);
    let c2 = read_clock(&d).unwrap().expect("a clock");
    let (dw, dc) = (c2.wall_s - c1.wall_s, c2.core_s - c1.core_s);
    assert!(c2.complete, "{c2:?}");
    assert!(
        (0.03..gap).contains(&dw),
        "second session's wall time {dw} s"
    );
    // Core time is wall time plus, again, the stretch on 2 threads (at least the 30 ms
    // slept after `set_threads(2)`); the resume's own checks before it ran on one.
    assert!(
        dc <= 2.0 * dw + 1e-9 && dc - dw >= 0.03,
        "core {dc} s for wall {dw} s, mostly on 2 threads"
    );

    let info = RunInfo::measure("matrix-game", "vdn", 0, &d, 80);
    assert_eq!(info.wall_time_source, "checkpoints");
    assert_eq!(
        (info.wall_s, info.core_s),
        (Some(c2.wall_s), Some(c2.core_s))
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_run_resumed_without_a_clock_does_not_claim_a_complete_one() {
    let d = dir("legacy");
    first_session(&d);
    // A checkpoint as written before clocks existed: no clock.json, and a manifest
    // without it.
    let ck = d.join(CHECKPOINT_DIR);
    std::fs::remove_file(ck.join("clock.json")).unwrap();
    write_manifest(&ck).unwrap();
    assert_eq!(read_clock(&d).unwrap(), None);
    extend(&d);
    Run::resume(&d).unwrap().run_to_end(&mut |_| {}).unwrap();
    let c = read_clock(&d).unwrap().expect("a clock from the resume on");
    assert!(!c.complete, "{c:?}");
    let info = RunInfo::measure("matrix-game", "vdn", 0, &d, 80);
    assert_eq!(info.wall_time_source, "file times");
    assert_eq!(info.core_s, None);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_clock_that_runs_backwards_is_refused_naming_its_file() {
    let d = dir("bad");
    first_session(&d);
    let ck = d.join(CHECKPOINT_DIR);
    std::fs::write(
        ck.join("clock.json"),
        r#"{"wall_s": 5.0, "core_s": 2.0, "complete": true}"#,
    )
    .unwrap();
    write_manifest(&ck).unwrap();
    let e = read_clock(&d).unwrap_err().to_string();
    assert!(
        e.contains("clock.json") && e.contains("wall_s <= core_s"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

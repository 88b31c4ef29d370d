//! Run directories are owned and locked (issue 18, cases 5–7): one process at a time
//! trains, resumes, replaces or sweeps a directory, and the loser exits 2 naming the
//! holder; `--force` replaces only run directories and only the files `ovi` writes;
//! `--resume-or-start` and `sweep --run local` never delete a run they cannot read.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::stderr;

fn ovi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
}

fn run(args: &[&str]) -> Output {
    ovi().args(args).output().expect("ovi runs")
}

fn tmp(name: &str) -> PathBuf {
    common::fresh_tmp("rundirs", name)
}

/// `ovi train --preset matrix-ovi/vdn --out DIR` with a short `t_max` (more `--set`s after).
fn train_args<'a>(dir: &'a str, t_max: &'a str, extra: &[&'a str]) -> Vec<String> {
    let mut a: Vec<String> = [
        "train",
        "--preset",
        "matrix-ovi/vdn",
        "--out",
        dir,
        "--quiet",
        "--set",
        t_max,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn trained(name: &str) -> PathBuf {
    let d = tmp(name);
    let args = train_args(
        d.to_str().unwrap(),
        "run.t_max=500",
        &["--set", "run.checkpoint_interval=250"],
    );
    let o = ovi().args(&args).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    d
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

/// The `t_env` of every metrics line.
fn t_envs(dir: &Path) -> Vec<u64> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a whole JSON line");
            v["t_env"].as_u64().unwrap()
        })
        .collect()
}

fn assert_no_duplicates(dir: &Path, t_max: u64) {
    let t = t_envs(dir);
    assert!(
        t.windows(2).all(|w| w[0] < w[1]),
        "metrics lines repeated or out of order: {t:?}"
    );
    assert_eq!(t.first(), Some(&0));
    assert!(*t.last().unwrap() >= t_max, "{t:?}");
}

/// Waits until `dir`'s lock file names `child` and its config.toml exists.
fn wait_for_lock(dir: &Path, child: &mut Child) {
    let t0 = Instant::now();
    let pid = child.id().to_string();
    loop {
        let lock = std::fs::read_to_string(dir.join("ovi.lock")).unwrap_or_default();
        if lock.contains(&format!("\"pid\":{pid}")) && dir.join("config.toml").exists() {
            return;
        }
        if let Some(s) = child.try_wait().unwrap() {
            panic!("the first process ended ({s}) before it was seen holding the lock");
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "no lock after 60 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn spawn(args: &[String]) -> Child {
    ovi()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn a_second_process_on_a_running_directory_exits_2_naming_the_holder() {
    let d = tmp("busy");
    let ds = d.to_str().unwrap();
    // Long enough to be caught running; killed below, then resumed.
    let mut first = spawn(&train_args(
        ds,
        "run.t_max=200000",
        &["--set", "run.checkpoint_interval=500"],
    ));
    wait_for_lock(&d, &mut first);
    let pid = first.id();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok();
    let attempts: Vec<Vec<String>> = vec![
        vec![
            "train".into(),
            "--resume".into(),
            ds.into(),
            "--quiet".into(),
        ],
        train_args(ds, "run.t_max=200000", &["--force"]),
        train_args(ds, "run.t_max=200000", &["--resume-or-start"]),
    ];
    for a in &attempts {
        let o = ovi().args(a).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
        assert!(
            err.contains(&format!("is in use by process {pid} on host")) && err.contains("since"),
            "{a:?}: {err}"
        );
        if let Some(h) = &host {
            assert!(err.contains(h.as_str()), "{err}");
        }
    }
    // Killed, the first process leaves its record behind but not the lock: a resume
    // takes it over, and no metrics line is written twice.
    let t0 = Instant::now();
    while !d.join("checkpoint/state.json").exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint");
        std::thread::sleep(Duration::from_millis(20));
    }
    first.kill().unwrap();
    first.wait().unwrap();
    let mut cfg = std::fs::read_to_string(d.join("config.toml")).unwrap();
    cfg = cfg.replace("t_max = 200000", "t_max = 1000");
    std::fs::write(d.join("config.toml"), cfg).unwrap();
    let o = run(&["train", "--resume", ds, "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = t_envs(&d);
    assert!(t.windows(2).all(|w| w[0] < w[1]), "{t:?}");
    let lock = std::fs::read_to_string(d.join("ovi.lock")).unwrap();
    assert!(!lock.contains(&format!("\"pid\":{pid},")), "{lock}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn two_simultaneous_starts_one_wins_and_the_other_exits_2() {
    for k in 0..3 {
        let d = tmp(&format!("race{k}"));
        let a = train_args(d.to_str().unwrap(), "run.t_max=300", &[]);
        let (p, q) = (spawn(&a), spawn(&a));
        let (p, q) = (p.wait_with_output().unwrap(), q.wait_with_output().unwrap());
        let mut codes = [p.status.code(), q.status.code()];
        codes.sort();
        assert_eq!(codes, [Some(0), Some(2)], "{} / {}", stderr(&p), stderr(&q));
        let loser = if p.status.success() { &q } else { &p };
        let err = stderr(loser);
        assert!(
            err.contains("is in use by") || err.contains("already exists"),
            "{err}"
        );
        assert_no_duplicates(&d, 300);
        let _ = std::fs::remove_dir_all(&d);
    }
}

#[test]
fn the_same_sweep_twice_at_once_the_second_exits_2() {
    let s = tmp("sweep-twice");
    let ss = s.to_str().unwrap();
    let args: Vec<String> = [
        "sweep",
        "--preset",
        "matrix-ovi/vdn",
        "--seeds",
        "2",
        "--set",
        "run.t_max=3000",
        "--out",
        ss,
        "--run",
        "local",
        "--jobs",
        "1",
        "--quiet",
    ]
    .iter()
    .map(|x| x.to_string())
    .collect();
    let mut first = spawn(&args);
    let t0 = Instant::now();
    let pid = first.id().to_string();
    while !std::fs::read_to_string(s.join("ovi.lock"))
        .unwrap_or_default()
        .contains(&format!("\"pid\":{pid}"))
    {
        assert!(first.try_wait().unwrap().is_none(), "the sweep ended early");
        assert!(t0.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = ovi().args(&args).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("is in use by process {pid}")));
    let done = first.wait_with_output().unwrap();
    assert!(done.status.success(), "{}", stderr(&done));
    for seed in ["seed0", "seed1"] {
        assert_no_duplicates(&s.join("base").join(seed), 3000);
    }
    let _ = std::fs::remove_dir_all(&s);
}

#[test]
fn force_refuses_a_project_directory_and_deletes_nothing() {
    let p = tmp("project");
    std::fs::create_dir_all(p.join("src")).unwrap();
    std::fs::write(p.join("Cargo.toml"), "[package]\nname = \"x\"\n").unwrap();
    std::fs::write(p.join("src/main.rs"), "fn main() {}\n").unwrap();
    let o = run(&["presets", "show", "matrix-ovi/vdn"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    std::fs::write(p.join("config.toml"), &text).unwrap();
    let before = snapshot(&p);
    let o = ovi()
        .current_dir(&p)
        .args([
            "train",
            "--config",
            "config.toml",
            "--out",
            ".",
            "--force",
            "--quiet",
        ])
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("not a run directory"), "{err}");
    assert_eq!(snapshot(&p), before, "the project directory changed");
    let _ = std::fs::remove_dir_all(&p);
}

#[test]
fn force_replaces_a_run_but_keeps_the_users_files() {
    let d = trained("force-keep");
    std::fs::write(d.join("notes.txt"), "my notes").unwrap();
    std::fs::create_dir_all(d.join("plots")).unwrap();
    std::fs::write(d.join("plots/a.svg"), "<svg/>").unwrap();
    let ds = d.to_str().unwrap();
    let o = run(&train_args(ds, "run.t_max=200", &["--force"])
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>());
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(d.join("notes.txt")).unwrap(),
        "my notes"
    );
    assert!(d.join("plots/a.svg").exists());
    assert_no_duplicates(&d, 200);
    assert!(
        *t_envs(&d).last().unwrap() < 500,
        "the old run's metrics stayed"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn resume_or_start_resumes_from_checkpoint_old_and_never_restarts() {
    let d = trained("ros-old");
    let before = std::fs::read(d.join("metrics.jsonl")).unwrap();
    std::fs::rename(d.join("checkpoint"), d.join("checkpoint.old")).unwrap();
    let ds = d.to_str().unwrap();
    let a = train_args(
        ds,
        "run.t_max=500",
        &["--set", "run.checkpoint_interval=250", "--resume-or-start"],
    );
    let o = ovi().args(&a).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(d.join("metrics.jsonl")).unwrap(), before);
    assert!(d.join("checkpoint.old/state.json").exists(), "deleted");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn resume_or_start_reports_an_unreadable_run_and_deletes_nothing() {
    let d = trained("ros-bad");
    std::fs::write(d.join("checkpoint/state.json"), "{ not json").unwrap();
    std::fs::write(d.join("mine.txt"), "keep").unwrap();
    let before = snapshot(&d);
    let ds = d.to_str().unwrap();
    let a = train_args(
        ds,
        "run.t_max=500",
        &["--set", "run.checkpoint_interval=250", "--resume-or-start"],
    );
    let o = ovi().args(&a).output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("state.json"), "{err}");
    let mut after = snapshot(&d);
    // Taking the lock rewrites its record; nothing else may change.
    after.remove(Path::new("ovi.lock"));
    let mut before = before;
    before.remove(Path::new("ovi.lock"));
    assert_eq!(after, before);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sweep_run_local_reports_an_unreadable_member_and_deletes_nothing() {
    let s = tmp("sweep-bad");
    let ss = s.to_str().unwrap();
    let args = [
        "sweep",
        "--preset",
        "matrix-ovi/vdn",
        "--seeds",
        "2",
        "--set",
        "run.t_max=200",
        "--out",
        ss,
        "--run",
        "local",
        "--jobs",
        "1",
        "--quiet",
    ];
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = s.join("base/seed1");
    std::fs::write(m.join("checkpoint/state.json"), "garbage").unwrap();
    std::fs::write(m.join("analysis.ipynb"), "{}").unwrap();
    let before = snapshot(&m);
    let o = run(&args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("seed1") && err.contains("state.json"), "{err}");
    let mut after = snapshot(&m);
    after.remove(Path::new("ovi.lock"));
    let mut before = before;
    before.remove(Path::new("ovi.lock"));
    assert_eq!(after, before, "the member changed");
    let _ = std::fs::remove_dir_all(&s);
}

#[test]
fn resume_refuses_set_seed_and_out() {
    let d = tmp("resume-flags");
    let ds = d.to_str().unwrap();
    for extra in [
        &["--set", "run.t_max=10"][..],
        &["--seed", "3"],
        &["--out", "elsewhere"],
        &["--force"],
    ] {
        let mut a = vec!["train", "--resume", ds];
        a.extend_from_slice(extra);
        let o = run(&a);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains("cannot be used with"), "{err}");
    }
    assert!(!d.exists());
}

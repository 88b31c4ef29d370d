//! `ovi sweep` and `ovi aggregate` on this machine: the grid expands into one run directory
//! per point and seed with its resolved config and a `sweep.json`; bad input exits 2 naming
//! the key and creates nothing; the emitted commands reproduce `--run local` byte for byte;
//! a sweep killed with SIGKILL and rerun finishes with the uninterrupted sweep's metrics;
//! `ovi aggregate` reports the median and standard error per point.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// 2 grid points × 2 seeds of the matrix game, 300 steps each.
const SHORT: &[&str] = &[
    "--preset",
    "matrix-ovi/qmix-ovi",
    "--grid",
    "learner.ovi.beta=0.1,0.5",
    "--seeds",
    "2",
    "--set",
    "run.t_max=300",
    "--set",
    "run.test_interval=100",
    "--set",
    "run.checkpoint_interval=100",
];

fn ovi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
}

fn sweep(out: &Path, args: &[&str]) -> Output {
    let o = ovi()
        .arg("sweep")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("ovi runs");
    assert!(
        o.status.success(),
        "ovi sweep {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn with(base: &[&'static str], extra: &[&'static str]) -> Vec<&'static str> {
    base.iter().chain(extra).copied().collect()
}

fn sweep_json(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("sweep.json")).expect("sweep.json");
    serde_json::from_str(&text).expect("json")
}

/// Every run directory of a sweep, relative to it, in task order.
fn run_dirs(dir: &Path) -> Vec<PathBuf> {
    sweep_json(dir)["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .map(|r| PathBuf::from(r["dir"].as_str().expect("dir")))
        .collect()
}

fn metrics(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("metrics.jsonl")).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

fn assert_same_metrics(a: &Path, b: &Path) {
    let dirs = run_dirs(a);
    assert_eq!(dirs, run_dirs(b), "the same runs");
    for d in dirs {
        let (ma, mb) = (metrics(&a.join(&d)), metrics(&b.join(&d)));
        assert!(
            ma.iter().filter(|&&c| c == b'\n').count() >= 2,
            "{d:?} logged"
        );
        assert!(ma == mb, "{}: metrics.jsonl differs", d.display());
    }
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("tempdir")
}

#[test]
fn sweep_writes_one_run_directory_per_point_and_seed_with_its_config_and_job_files() {
    let t = tmp();
    let out = t.path().join("s");
    sweep(
        &out,
        &with(SHORT, &["--emit", "slurm", "--emit", "commands"]),
    );
    let j = sweep_json(&out);
    assert_eq!(j["grid"][0]["key"], "learner.ovi.beta");
    assert_eq!(j["grid"][0]["values"], serde_json::json!(["0.1", "0.5"]));
    assert_eq!(j["seeds"], 2);
    assert_eq!(j["base"]["preset"], "matrix-ovi/qmix-ovi");
    let runs = j["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    for (k, (point, beta, seed)) in [
        ("beta=0.1", 0.1, 0),
        ("beta=0.1", 0.1, 1),
        ("beta=0.5", 0.5, 0),
        ("beta=0.5", 0.5, 1),
    ]
    .into_iter()
    .enumerate()
    {
        let r = &runs[k];
        assert_eq!(
            (r["task"].as_u64(), r["point"].as_str()),
            (Some(k as u64), Some(point))
        );
        assert_eq!(r["dir"], format!("{point}/seed{seed}"));
        assert_eq!(r["status"], "pending");
        let text = std::fs::read_to_string(out.join(point).join(format!("seed{seed}/config.toml")))
            .expect("config.toml");
        let cfg: toml::Table = text.parse().unwrap();
        assert_eq!(cfg["seed"].as_integer(), Some(seed));
        assert_eq!(cfg["learner"]["ovi"]["beta"].as_float(), Some(beta));
        assert_eq!(cfg["run"]["t_max"].as_integer(), Some(300));
    }
    // The job array: one task per run, each the absolute ovi calling `train --resume-or-start`.
    let exe = std::fs::canonicalize(env!("CARGO_BIN_EXE_ovi")).unwrap();
    let abs = std::fs::canonicalize(&out).unwrap();
    let sbatch = std::fs::read_to_string(out.join("sweep.sbatch")).unwrap();
    assert!(sbatch.starts_with("#!/bin/bash\n"));
    assert!(sbatch.contains("#SBATCH --array=0-3\n"), "{sbatch}");
    assert!(sbatch.contains("#SBATCH --cpus-per-task=1\n"));
    assert!(sbatch.contains(&format!(
        "'{}' train --config \"$RUN/config.toml\" --out \"$RUN\" --resume-or-start",
        exe.display()
    )));
    assert!(sbatch.contains(&format!("'{}'\n", abs.join("beta=0.5/seed1").display())));
    // The command list reproduces `--run local` byte for byte, run by a plain shell.
    let commands = std::fs::read_to_string(out.join("commands.txt")).unwrap();
    let lines: Vec<&str> = commands.lines().collect();
    assert_eq!(lines.len(), 4);
    assert_eq!(
        lines[1],
        format!(
            "'{}' train --config '{}' --out '{}' --resume-or-start",
            exe.display(),
            abs.join("beta=0.1/seed1/config.toml").display(),
            abs.join("beta=0.1/seed1").display()
        )
    );
    for line in &lines {
        let o = Command::new("sh").arg("-c").arg(line).output().unwrap();
        assert!(
            o.status.success(),
            "{line}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let local = t.path().join("local");
    sweep(
        &local,
        &with(SHORT, &["--run", "local", "--jobs", "2", "--quiet"]),
    );
    assert_same_metrics(&out, &local);
    let statuses: Vec<Value> = sweep_json(&local)["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["status"].clone())
        .collect();
    assert!(statuses.iter().all(|s| s == "done"), "{statuses:?}");
    // Rerunning a finished sweep skips every run and leaves the metrics alone.
    let again = sweep(&local, &with(SHORT, &["--run", "local"]));
    assert_eq!(
        String::from_utf8_lossy(&again.stderr)
            .matches("(already)")
            .count(),
        4
    );
    assert_same_metrics(&out, &local);
}

#[test]
fn bad_grids_and_values_exit_2_naming_the_key_and_create_nothing() {
    let t = tmp();
    let cases: &[(&[&str], &str)] = &[
        (&["--grid", "learner.bogus=1,2"], "learner.bogus"),
        (&["--grid", "learner.ovi.beta"], "learner.ovi.beta"),
        (&["--grid", "learner.ovi.beta="], "learner.ovi.beta"),
        (&["--grid", "learner.ovi.beta=0.1,1.5"], "learner.ovi.beta"),
        (&["--grid", "run.t_max=100,many"], "run.t_max"),
        (&["--grid", "env.payoff=[[1, 2],[[1]]"], "env.payoff"),
        (
            &["--grid", "learner.lr=1e-3", "--grid", "learner.lr=5e-4"],
            "learner.lr",
        ),
        (&["--grid", "learner.ovi.beta=0.1,0.10"], "same config"),
        (&["--grid", "seed=1,2"], "--seeds"),
        (&["--set", "run.t_max=0"], "run.t_max"),
        (&["--seeds", "0"], "--seeds"),
    ];
    for (k, (extra, needle)) in cases.iter().enumerate() {
        let out = t.path().join(format!("case{k}"));
        let o = ovi()
            .args(["sweep", "--preset", "matrix-ovi/qmix-ovi"])
            .args(*extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: `{needle}` not in {err}");
        assert!(!out.exists(), "{extra:?} created {}", out.display());
    }
    // A sweep directory whose runs hold other configs is refused, and left as it was.
    let out = t.path().join("s");
    sweep(&out, SHORT);
    let before = std::fs::read(out.join("sweep.json")).unwrap();
    let other = with(SHORT, &["--set", "run.t_max=400"]);
    let o = ovi()
        .arg("sweep")
        .args(&other)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("different config"));
    assert_eq!(std::fs::read(out.join("sweep.json")).unwrap(), before);
    // aggregate needs a sweep directory.
    let o = ovi()
        .arg("aggregate")
        .arg(t.path().join("nothing"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a sweep directory"));
}

/// Longer runs, so that the sweep can be killed while some are half done.
const LONG: &[&str] = &[
    "--preset",
    "matrix-ovi/qmix-ovi",
    "--grid",
    "learner.ovi.beta=0.1,0.5",
    "--seeds",
    "2",
    "--set",
    "run.t_max=400",
    "--set",
    "run.test_interval=50",
    "--set",
    "run.checkpoint_interval=50",
    "--run",
    "local",
    "--jobs",
    "2",
];

/// The `t_env` of every run's checkpoint (`None`: no checkpoint yet).
fn checkpoints(dir: &Path, runs: &[PathBuf]) -> Vec<Option<u64>> {
    runs.iter()
        .map(|r| {
            let text = std::fs::read_to_string(dir.join(r).join("checkpoint/state.json")).ok()?;
            serde_json::from_str::<Value>(&text).ok()?["t_env"].as_u64()
        })
        .collect()
}

#[cfg(unix)]
#[test]
fn local_sweep_killed_midway_and_rerun_gives_the_uninterrupted_sweeps_metrics() {
    use std::os::unix::process::ExitStatusExt;
    let t = tmp();
    let whole = t.path().join("whole");
    sweep(&whole, &with(LONG, &["--quiet"]));

    let cut = t.path().join("cut");
    let mut child = ovi()
        .arg("sweep")
        .args(LONG)
        .arg("--out")
        .arg(&cut)
        .arg("--quiet")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("ovi starts");
    let runs = run_dirs(&whole);
    let start = Instant::now();
    // Kill as soon as some run has a checkpoint short of its end.
    let at_kill = loop {
        let c = checkpoints(&cut, &runs);
        if c.iter().any(|t| matches!(t, Some(t) if *t < 400)) {
            break c;
        }
        assert!(
            child.try_wait().expect("wait").is_none(),
            "the sweep ended before it could be interrupted"
        );
        assert!(start.elapsed() < Duration::from_secs(300), "no checkpoint");
        std::thread::sleep(Duration::from_millis(2));
    };
    child.kill().expect("SIGKILL");
    let status = child.wait().expect("wait");
    assert_eq!(
        status.signal(),
        Some(9),
        "killed ({status}); checkpoints {at_kill:?}"
    );
    let after = checkpoints(&cut, &runs);
    assert!(
        after.iter().any(|t| t.is_none_or(|t| t < 400)),
        "some run was left unfinished: {after:?}"
    );
    let j = sweep_json(&cut);
    assert!(
        j["runs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["status"] != "done"),
        "sweep.json shows the interruption"
    );

    let rerun = sweep(&cut, LONG);
    let log = String::from_utf8_lossy(&rerun.stderr);
    assert!(log.contains("(resumed)"), "a partial run resumed: {log}");
    assert_same_metrics(&whole, &cut);
    assert!(sweep_json(&cut)["runs"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["status"] == "done"));

    // aggregate: a row per point, summary.json with the median and s.e. of the finals.
    let o = ovi().arg("aggregate").arg(&whole).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("beta=0.1") && table.contains("beta=0.5"),
        "{table}"
    );
    let text = std::fs::read_to_string(whole.join("summary.json")).unwrap();
    let summary: Value = serde_json::from_str(&text).unwrap();
    let points = summary["points"].as_array().unwrap();
    assert_eq!(points.len(), 2);
    for (p, point) in points.iter().zip(["beta=0.1", "beta=0.5"]) {
        assert_eq!(p["name"], point);
        assert_eq!(p["finished"], 2);
        let finals: Vec<f64> = (0..2)
            .map(|s| {
                let m = metrics(&whole.join(point).join(format!("seed{s}")));
                let last = String::from_utf8(m)
                    .unwrap()
                    .lines()
                    .last()
                    .unwrap()
                    .to_string();
                let v: Value = serde_json::from_str(&last).unwrap();
                v["test_return_mean"].as_f64().unwrap()
            })
            .collect();
        let mean = (finals[0] + finals[1]) / 2.0;
        let se = ((finals[0] - finals[1]).abs() / 2.0).abs();
        assert!((p["median"].as_f64().unwrap() - mean).abs() < 1e-12, "{p}");
        assert!((p["std_error"].as_f64().unwrap() - se).abs() < 1e-12, "{p}");
        assert_eq!(
            p["curve"].as_array().unwrap().len(),
            9,
            "t_env 0, 50, …, 400"
        );
    }
    let svg = std::fs::read_to_string(whole.join("figure.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("beta=0.5"));
}

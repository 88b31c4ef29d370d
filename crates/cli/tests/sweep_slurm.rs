//! `ovi sweep --emit slurm` through a real Slurm: the job array, submitted with
//! `sbatch --wait`, writes every run's `metrics.jsonl` byte for byte as `--run local` does.
//! And `ovi reproduce --ledger --emit slurm --threads 2`: its array's runs, added to the
//! ledger by the same command without `--emit`, equal a local reproduce's.
//!
//! Ignored by default (it needs a cluster). CI starts a one-node cluster with
//! `.ci/slurm-setup.sh` and runs it with
//! `cargo test -p ovi-cli --test sweep_slurm -- --ignored slurm`. Without a working
//! `sbatch` the test fails, saying so; it never passes without having run on Slurm.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// 2 grid points × 2 seeds of the matrix game, 300 steps each.
const SWEEP: &[&str] = &[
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

fn ovi_sweep(out: &Path, extra: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .arg("sweep")
        .args(SWEEP)
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .expect("ovi runs");
    assert!(
        o.status.success(),
        "ovi sweep failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn run_dirs(dir: &Path) -> Vec<PathBuf> {
    let text = std::fs::read_to_string(dir.join("sweep.json")).expect("sweep.json");
    let j: Value = serde_json::from_str(&text).expect("json");
    j["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .map(|r| PathBuf::from(r["dir"].as_str().expect("dir")))
        .collect()
}

/// Fails loudly unless Slurm answers.
fn require_slurm() {
    let probe = Command::new("sinfo")
        .args(["-h", "-o", "%P %a %D %t"])
        .output();
    match probe {
        Ok(o) if o.status.success() && !o.stdout.is_empty() => {
            eprintln!("slurm: {}", String::from_utf8_lossy(&o.stdout).trim());
        }
        Ok(o) => panic!(
            "SLURM TEST CANNOT RUN: sinfo failed ({}): {}; start a cluster with \
             .ci/slurm-setup.sh and export SLURM_CONF",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!(
            "SLURM TEST CANNOT RUN: no sinfo ({e}); install and start Slurm with \
             .ci/slurm-setup.sh"
        ),
    }
}

/// Submits `script` with `sbatch --wait` and waits (15 minutes at most) for the array.
fn sbatch_wait(script: &Path, cwd: &Path) {
    let mut job = Command::new("sbatch")
        .arg("--wait")
        .arg(script)
        .current_dir(cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sbatch starts");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = job.try_wait().expect("wait") {
            break s;
        }
        if start.elapsed() > Duration::from_secs(900) {
            let _ = job.kill();
            panic!("sbatch --wait: the job array did not finish in 15 minutes");
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let out = job.wait_with_output().expect("sbatch output");
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        status.success(),
        "sbatch --wait {}: {status}: {said}",
        script.display()
    );
    assert!(said.contains("Submitted batch job"), "{said}");
}

#[test]
#[ignore = "needs Slurm: bash .ci/slurm-setup.sh, then `cargo test -p ovi-cli --test \
            sweep_slurm -- --ignored slurm`"]
fn slurm_job_array_writes_the_local_sweeps_metrics_byte_for_byte() {
    require_slurm();
    let t = tempfile::tempdir().expect("tempdir");
    let on_slurm = t.path().join("slurm");
    ovi_sweep(&on_slurm, &["--emit", "slurm"]);
    sbatch_wait(&on_slurm.join("sweep.sbatch"), t.path());

    // Every task ran under Slurm (its log is there) and finished its run.
    let runs = run_dirs(&on_slurm);
    assert_eq!(runs.len(), 4);
    let logs: Vec<String> = std::fs::read_dir(on_slurm.join("slurm"))
        .expect("slurm logs")
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    for k in 0..runs.len() {
        assert!(
            logs.iter().any(|l| l.ends_with(&format!("_{k}.out"))),
            "task {k} left no log: {logs:?}"
        );
    }

    let local = t.path().join("local");
    ovi_sweep(&local, &["--run", "local", "--jobs", "2", "--quiet"]);
    assert_eq!(run_dirs(&local), runs);
    for r in &runs {
        let s = std::fs::read(on_slurm.join(r).join("metrics.jsonl"))
            .unwrap_or_else(|e| panic!("{}: {e} (task log: {logs:?})", r.display()));
        let l = std::fs::read(local.join(r).join("metrics.jsonl")).expect("local metrics");
        assert_eq!(s.iter().filter(|&&c| c == b'\n').count(), 4, "t_env 0…300");
        assert!(
            s == l,
            "{}: Slurm and local metrics.jsonl differ",
            r.display()
        );
        assert_eq!(
            std::fs::read(on_slurm.join(r).join("config.toml")).unwrap(),
            std::fs::read(local.join(r).join("config.toml")).unwrap()
        );
    }
    // The Slurm sweep aggregates like any other.
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .arg("aggregate")
        .arg(&on_slurm)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(on_slurm.join("summary.json").exists());
}

/// `ovi reproduce` of 2 QMIX seeds of the matrix game, 300 steps, two update threads.
fn ovi_reproduce(ledger: &Path, work: &Path, extra: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args([
            "reproduce",
            "matrix-game",
            "--algos",
            "qmix",
            "--seeds",
            "2",
        ])
        .args(["--threads", "2", "--set", "run.t_max=300"])
        .args(["--set", "run.test_interval=100"])
        .args(["--set", "run.checkpoint_interval=100"])
        .arg("--ledger")
        .arg(ledger)
        .arg("--out")
        .arg(work)
        .args(extra)
        .output()
        .expect("ovi runs");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "ovi reproduce failed: {err}");
    err
}

#[test]
#[ignore = "needs Slurm: bash .ci/slurm-setup.sh, then `cargo test -p ovi-cli --test \
            sweep_slurm -- --ignored slurm`"]
fn slurm_job_array_fills_the_ledger_as_a_local_reproduce_does() {
    require_slurm();
    let t = tempfile::tempdir().expect("tempdir");
    let (ledger, work) = (t.path().join("ledger"), t.path().join("work"));
    ovi_reproduce(&ledger, &work, &["--emit", "slurm"]);
    let script = work.join("reproduce.sbatch");
    let text = std::fs::read_to_string(&script).expect("reproduce.sbatch");
    assert!(text.contains("#SBATCH --cpus-per-task=2\n"), "{text}");
    sbatch_wait(&script, t.path());
    let err = ovi_reproduce(&ledger, &work, &[]);
    assert_eq!(err.matches("(already), added").count(), 2, "{err}");

    let (ledger2, work2) = (t.path().join("ledger2"), t.path().join("work2"));
    ovi_reproduce(&ledger2, &work2, &[]);
    for seed in ["seed0", "seed1"] {
        let read =
            |l: &Path| std::fs::read(l.join("matrix-game/qmix").join(seed).join("metrics.jsonl"));
        let (a, b) = (
            read(&ledger).expect("Slurm's"),
            read(&ledger2).expect("local"),
        );
        assert_eq!(a.iter().filter(|&&c| c == b'\n').count(), 4, "t_env 0…300");
        assert!(
            a == b,
            "{seed}: Slurm's and the local reproduce's metrics differ"
        );
    }
}

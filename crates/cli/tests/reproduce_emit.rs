//! `ovi reproduce … --ledger --emit commands --emit slurm` on tiny matrix-game runs: it
//! writes a job per missing run and runs nothing; once the jobs have run (here, each line
//! of `commands.txt` in a shell), the same command without `--emit` adds them to the
//! ledger without training again, and their metrics are byte for byte those of a
//! reproduce that ran them itself.

use std::path::Path;
use std::process::{Command, Output};

fn ovi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(args)
        .output()
        .expect("ovi runs")
}

fn ok(args: &[&str]) -> String {
    let o = ovi(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "ovi {args:?}: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn emitted_jobs_fill_the_ledger_as_a_local_reproduce_does() {
    let t = tempfile::tempdir().unwrap();
    let base = |ledger: &Path, work: &Path| -> Vec<String> {
        [
            "reproduce",
            "matrix-game",
            "--algos",
            "qmix,tabular-ovi",
            "--seeds",
            "2",
            "--threads",
            "2",
            "--jobs",
            "3",
            "--set",
            "run.t_max=40",
            "--set",
            "run.test_interval=20",
            "--set",
            "run.checkpoint_interval=20",
            "--ledger",
            s(ledger),
            "--out",
            s(work),
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    let (ledger, work) = (t.path().join("ledger"), t.path().join("work"));
    let mut emit = base(&ledger, &work);
    emit.extend(["--emit", "commands", "--emit", "slurm"].map(String::from));
    emit.push("--sbatch=--time=0:10:00".into());
    let err = ok(&emit.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(err.contains("writing jobs for 4 of the 4 missing"), "{err}");
    assert!(
        !ledger.join("matrix-game/qmix/seed0").exists(),
        "nothing ran"
    );

    // One job per run; the gradient learner's update on two threads, tabular OVI on one.
    let exe = std::fs::canonicalize(env!("CARGO_BIN_EXE_ovi")).unwrap();
    let abs = std::fs::canonicalize(&work).unwrap();
    let commands = std::fs::read_to_string(work.join("commands.txt")).unwrap();
    let lines: Vec<&str> = commands.lines().collect();
    assert_eq!(lines.len(), 4, "{commands}");
    let qmix0 = abs.join("qmix/seed0");
    let tab1 = abs.join("tabular-ovi/seed1");
    for (dir, threads) in [(&qmix0, " --threads 2"), (&tab1, "")] {
        let line = format!(
            "'{}' train --config '{}' --out '{}' --resume-or-start{threads}",
            exe.display(),
            dir.join("config.toml").display(),
            dir.display()
        );
        assert!(lines.contains(&line.as_str()), "{line}\n{commands}");
    }
    let sbatch = std::fs::read_to_string(work.join("reproduce.sbatch")).unwrap();
    for want in [
        "#SBATCH --job-name=ovi-matrix-game\n",
        "#SBATCH --array=0-3%3\n",
        "#SBATCH --cpus-per-task=2\n",
        "#SBATCH --time=0:10:00\n",
        "--resume-or-start --threads \"${THREADS[$SLURM_ARRAY_TASK_ID]}\"\n",
    ] {
        assert!(sbatch.contains(want), "{want}\n{sbatch}");
    }
    assert!(work.join("slurm").is_dir());

    // The jobs run elsewhere (a plain shell here); then the same command adds them.
    for line in &lines {
        let o = Command::new("sh").args(["-c", line]).output().unwrap();
        assert!(
            o.status.success(),
            "{line}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let err = ok(&base(&ledger, &work)
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>());
    assert!(err.contains("running 4 of the 4 missing"), "{err}");
    assert_eq!(err.matches("(already), added").count(), 4, "{err}");

    // The same four runs by a reproduce that runs them itself: the same bytes.
    let (ledger2, work2) = (t.path().join("ledger2"), t.path().join("work2"));
    ok(&base(&ledger2, &work2)
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>());
    for run in [
        "qmix/seed0",
        "qmix/seed1",
        "tabular-ovi/seed0",
        "tabular-ovi/seed1",
    ] {
        let read = |l: &Path| std::fs::read(l.join("matrix-game").join(run).join("metrics.jsonl"));
        let (a, b) = (read(&ledger).unwrap(), read(&ledger2).unwrap());
        assert!(!a.is_empty() && a == b, "{run}");
    }
}

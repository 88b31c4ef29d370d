//! `ovi reproduce … --ledger`, `ovi ledger status` and `ovi ledger add` on tiny matrix-game
//! runs: `--max-runs` takes only part of what is missing, a second reproduce runs only the
//! rest, the figure and `results.json` come from the ledger, status names what is present
//! and missing and a mismatched entry's keys, `ledger table` prints a row per matching
//! entry, and `ledger add` refuses an unfinished run.
//! With `--emit`, reproduce writes a job per missing run and runs nothing; once the jobs
//! have run (here, each line of `commands.txt` in a shell), the same command without
//! `--emit` adds them without training again, byte for byte as a local reproduce would.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

mod common;
use common::ovi;

const TINY: &[&str] = &[
    "--set",
    "run.t_max=40",
    "--set",
    "run.test_interval=20",
    "--set",
    "run.checkpoint_interval=20",
];

fn ok(args: &[&str]) -> (String, String) {
    let o = ovi(args);
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(o.status.success(), "ovi {args:?}: {err}");
    (out, err)
}

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn reproduce_with_a_ledger_runs_only_what_is_missing_and_draws_from_the_ledger() {
    let t = tempfile::tempdir().unwrap();
    let (ledger, work) = (t.path().join("ledger"), t.path().join("work"));
    let base = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = [
            "reproduce",
            "matrix-game",
            "--algos",
            "vdn,qmix",
            "--seeds",
            "2",
            "--jobs",
            "2",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(TINY.iter().map(|s| s.to_string()));
        v.extend(["--ledger", s(&ledger), "--out", s(&work)].map(String::from));
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };

    let first = base(&["--max-runs", "3"]);
    let (table, err) = ok(&args(&first));
    assert!(err.contains("running 3 of the 4 missing"), "{err}");
    // One qmix seed has no standard error (a dash, not 0.00); two vdn seeds have one.
    let row = |name: &str| -> Vec<String> {
        table
            .lines()
            .find(|l| l.starts_with(&format!("{name} ")))
            .unwrap_or_else(|| panic!("no {name} row in\n{table}"))
            .split_whitespace()
            .map(String::from)
            .collect()
    };
    assert_eq!(row("qmix").last().map(String::as_str), Some("-"), "{table}");
    assert!(row("vdn").last().unwrap().parse::<f64>().is_ok(), "{table}");
    // Each run redraws the figure as it is added (a stopped invocation leaves it current).
    assert_eq!(err.matches(", figure redrawn").count(), 3, "{err}");
    let exp = ledger.join("matrix-game");
    for e in ["vdn/seed0", "qmix/seed0", "vdn/seed1"] {
        let mut files: Vec<String> = std::fs::read_dir(exp.join(e))
            .unwrap_or_else(|x| panic!("{e}: {x}"))
            .map(|f| f.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        files.sort();
        assert_eq!(files, ["config.toml", "metrics.jsonl", "run.json"], "{e}");
    }
    assert!(!exp.join("qmix/seed1").exists());
    // Two vdn seeds and one qmix seed: the title gives the range, not the most.
    let svg = std::fs::read_to_string(exp.join("figure.svg")).unwrap();
    assert!(svg.contains("1–2 seeds"), "{svg}");

    let mut status = vec![
        "ledger",
        "status",
        s(&ledger),
        "--experiment",
        "matrix-game",
        "--seeds",
        "2",
    ];
    status.extend(TINY);
    let (out, _) = ok(&status);
    assert!(
        out.contains("matrix-game: 3 of 20 runs present, 17 missing"),
        "{out}"
    );
    let qmix = out
        .lines()
        .find(|l| l.trim_start().starts_with("qmix "))
        .expect("a qmix row");
    assert!(qmix.contains(" 0 ") && qmix.contains(" 1 "), "{qmix}");
    assert!(out.contains("this algorithm's runs in the ledger"), "{out}");
    assert!(
        out.contains("this experiment's runs in the ledger"),
        "{out}"
    );

    // The second run takes only the missing pair and redraws from all four.
    let (table, err) = ok(&args(&base(&[])));
    assert!(err.contains("running 1 of the 1 missing"), "{err}");
    assert_eq!(err.matches("  done").count(), 1, "{err}");
    assert!(table.contains("vdn") && table.contains("qmix"), "{table}");
    let results: Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("results.json")).unwrap()).unwrap();
    for g in ["vdn", "qmix"] {
        assert_eq!(
            results["algorithms"][g]["seeds"].as_array().unwrap().len(),
            2,
            "{g}"
        );
    }
    assert_eq!(results["missing"], 0);
    // The command as a reader types it, whatever path the binary ran from, and the
    // commit of the binary that drew.
    let command = results["command"].as_str().unwrap();
    assert!(
        command.starts_with("ovi reproduce matrix-game "),
        "{command}"
    );
    assert!(!results["commit"].as_str().unwrap().is_empty(), "{results}");
    let svg = std::fs::read_to_string(exp.join("figure.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("qmix") && svg.contains("Matrix game"));

    // A redraw without the runs' work directory (the ledger keeps no checkpoints) keeps
    // each run's greedy joint action from the last results.json.
    let action = |r: &Value| r["algorithms"]["qmix"]["seeds"][1]["greedy_joint_action"].clone();
    assert!(action(&results).is_array(), "{results}");
    let elsewhere = t.path().join("elsewhere");
    let mut redraw = base(&[]);
    let at = redraw.iter().position(|a| a == s(&work)).unwrap();
    redraw[at] = s(&elsewhere).to_string();
    ok(&args(&redraw));
    let again: Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("results.json")).unwrap()).unwrap();
    assert_eq!(action(&again), action(&results));

    // An entry edited by hand: reported with its key, left out of the results.
    let cfg = exp.join("qmix/seed1/config.toml");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("test_interval = 20", "test_interval = 10");
    std::fs::write(&cfg, text).unwrap();
    let (out, _) = ok(&status);
    assert!(
        out.contains("MISMATCH") && out.contains("run.test_interval"),
        "{out}"
    );
    let (_, err) = ok(&args(&base(&[])));
    assert!(
        err.contains("run.test_interval") && err.contains("left out"),
        "{err}"
    );
    assert!(err.contains("running 0 of the 0 missing"), "{err}");
    let results: Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("results.json")).unwrap()).unwrap();
    assert_eq!(
        results["algorithms"]["qmix"]["seeds"]
            .as_array()
            .unwrap()
            .len(),
        1
    );
    assert_eq!(results["mismatched"][0]["keys"][0], "run.test_interval");

    // `ledger table`: a row per matching entry, in the figure's order, the edited entry
    // left out and named; each row's last test is the run's own.
    let mut table = vec![
        "ledger",
        "table",
        s(&ledger),
        "--experiment",
        "matrix-game",
        "--thresholds",
        "8",
    ];
    table.extend(TINY);
    let (out, err) = ok(&table);
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines[0].starts_with("| run | steps | first test |"),
        "{out}"
    );
    assert!(lines[0].contains("| first ≥ 8 |"), "{out}");
    let rows: Vec<&str> = lines[2..].to_vec();
    let names: Vec<&str> = rows
        .iter()
        .map(|r| r.split(" | ").next().unwrap())
        .collect();
    assert_eq!(
        names,
        ["| QMIX seed 0", "| VDN seed 0", "| VDN seed 1"],
        "{out}"
    );
    assert!(
        err.contains("not in the table") && err.contains("run.test_interval"),
        "{err}"
    );
    for (row, dir) in rows.iter().zip(["qmix/seed0", "vdn/seed0", "vdn/seed1"]) {
        let metrics = std::fs::read_to_string(exp.join(dir).join("metrics.jsonl")).unwrap();
        let last = metrics
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<Value>(l).ok()?["test_return_mean"].as_f64())
            .unwrap();
        let cell: f64 = row.split(" | ").nth(3).unwrap().parse().unwrap();
        assert!((cell - last).abs() < 5e-5, "{dir}: {cell} vs {last}");
    }
    let o = ovi(&[
        "ledger",
        "table",
        "no/such/ledger",
        "--experiment",
        "pred-prey",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(common::stderr(&o).contains("no/such/ledger"));
}

#[test]
fn ledger_add_imports_a_finished_run_and_refuses_an_unfinished_one() {
    let t = tempfile::tempdir().unwrap();
    let (ledger, run) = (t.path().join("ledger"), t.path().join("run"));
    let mut train = vec![
        "train",
        "--preset",
        "matrix-ovi/vdn",
        "--seed",
        "3",
        "--quiet",
        "--out",
        s(&run),
    ];
    train.extend(TINY);
    ok(&train);
    let add = |dir: &Path, extra: &[&str]| {
        let mut a = vec![
            "ledger",
            "add",
            s(dir),
            "--experiment",
            "matrix-game",
            "--algo",
            "vdn",
            "--seed",
            "3",
            "--ledger",
            s(&ledger),
        ];
        a.extend(extra);
        ovi(&a)
    };
    // Without the overrides it was trained with, the config is not the preset's.
    let o = add(&run, &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("run.t_max") && err.contains("run.test_interval"),
        "{err}"
    );
    // An unfinished run (its checkpoint removed) is refused.
    let partial = t.path().join("partial");
    std::fs::create_dir_all(&partial).unwrap();
    for f in ["config.toml", "metrics.jsonl"] {
        std::fs::copy(run.join(f), partial.join(f)).unwrap();
    }
    let o = add(&partial, TINY);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("has not finished"));
    assert!(!ledger.join("matrix-game/vdn/seed3").exists());
    let o = add(&run, TINY);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info: Value = serde_json::from_str(
        &std::fs::read_to_string(ledger.join("matrix-game/vdn/seed3/run.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(info["wall_time_source"], "checkpoints");
    assert_eq!(info["group"], "vdn");
    // Twice: refused.
    let o = add(&run, TINY);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already holds"));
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
        ]
        .iter()
        .chain(TINY)
        .chain(&["--ledger", s(ledger), "--out", s(work)])
        .map(|a| a.to_string())
        .collect()
    };
    let (ledger, work) = (t.path().join("ledger"), t.path().join("work"));
    let mut emit = base(&ledger, &work);
    emit.extend(["--emit", "commands", "--emit", "slurm"].map(String::from));
    emit.push("--sbatch=--time=0:10:00".into());
    let (_, err) = ok(&emit.iter().map(String::as_str).collect::<Vec<_>>());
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
    let (_, err) = ok(&base(&ledger, &work)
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

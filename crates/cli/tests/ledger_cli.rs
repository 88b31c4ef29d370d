//! `ovi reproduce … --ledger`, `ovi ledger status` and `ovi ledger add` on tiny matrix-game
//! runs: `--max-runs` takes only part of what is missing, a second reproduce runs only the
//! rest, the figure and `results.json` come from the ledger, status names what is present
//! and missing and a mismatched entry's keys, and `ledger add` refuses an unfinished run.

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

const TINY: &[&str] = &[
    "--set",
    "run.t_max=40",
    "--set",
    "run.test_interval=20",
    "--set",
    "run.checkpoint_interval=20",
];

fn ovi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(args)
        .output()
        .expect("ovi runs")
}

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
    let (_, err) = ok(&args(&first));
    assert!(err.contains("running 3 of the 4 missing"), "{err}");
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

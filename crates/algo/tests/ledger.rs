//! The results ledger on tiny real runs: missing (algorithm, seed) pairs are planned,
//! runs are added atomically (exactly `config.toml`, `metrics.jsonl`, `run.json`), an
//! entry whose config differs is reported with the differing keys and left out, budgets
//! take only what fits, and an unfinished or mismatched run is refused.

use ovi_algo::experiment::keys;
use ovi_algo::experiment::ledger::budget::{take, Budget};
use ovi_algo::experiment::ledger::{Ledger, LedgerError};
use ovi_algo::experiment::table::{find, Selection};
use ovi_algo::experiment::{execute, Outcome, PlannedRun};
use std::fs;
use std::path::Path;

fn tiny() -> Vec<String> {
    vec![
        format!("{}=40", keys::T_MAX),
        "run.test_interval=20".into(),
        "run.checkpoint_interval=20".into(),
    ]
}

fn sel() -> Selection {
    Selection {
        algos: Some(vec!["vdn".into(), "qmix".into()]),
        overrides: tiny(),
        ..Selection::default()
    }
}

fn run_all(runs: &[PlannedRun]) {
    let out = execute(runs, 2, 1, &|_, _| {});
    assert!(
        out.iter().all(|o| !matches!(o, Outcome::Failed(_))),
        "{out:?}"
    );
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn missing_pairs_are_planned_added_atomically_and_mismatches_reported() {
    let t = std::env::temp_dir().join(format!("ovi-ledger-test-{}", std::process::id()));
    let _ = fs::remove_dir_all(&t);
    let (work, root) = (t.join("work"), t.join("ledger"));
    let exp = find("matrix-game").unwrap();
    let ledger = Ledger::new(&root);
    let seeds = [0, 1];

    let s = ledger.state(exp, &sel(), &seeds, &work).unwrap();
    assert_eq!(
        (s.wanted.len(), s.missing.len(), s.present.len()),
        (4, 4, 0)
    );

    // --max-runs 2 takes every group's seed 0 first.
    let taken = take(
        &s.missing,
        &[1.0; 4],
        Budget {
            max_runs: Some(2),
            jobs: 2,
            ..Budget::default()
        },
    );
    let first: Vec<PlannedRun> = taken.iter().map(|&k| s.missing[k].clone()).collect();
    assert_eq!(
        first.iter().map(|r| r.label.as_str()).collect::<Vec<_>>(),
        ["vdn/seed0", "qmix/seed0"]
    );
    run_all(&first);
    for r in &first {
        let at = ledger.add(exp, &r.group, r.seed, &r.dir, &tiny()).unwrap();
        assert_eq!(
            at,
            root.join("matrix-game")
                .join(&r.group)
                .join(format!("seed{}", r.seed))
        );
        assert_eq!(names(&at), ["config.toml", "metrics.jsonl", "run.json"]);
        assert_eq!(
            fs::read(at.join("metrics.jsonl")).unwrap(),
            fs::read(r.dir.join("metrics.jsonl")).unwrap()
        );
        let info: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(at.join("run.json")).unwrap()).unwrap();
        assert_eq!(
            (info["t_env"].as_u64(), info["seed"].as_u64()),
            (Some(40), Some(r.seed))
        );
        assert_eq!(info["wall_time_source"], "checkpoints");
        assert!(info["core_s"].as_f64().unwrap() >= info["wall_s"].as_f64().unwrap());
        assert!(info["env_steps_per_s"].as_f64().unwrap() > 0.0, "{info}");
        assert!(info["machine"]["cores"].as_u64().unwrap() >= 1);
        assert!(!info["git_commit"].as_str().unwrap().is_empty());
    }
    // No temporary directory is left behind.
    assert_eq!(names(&root.join("matrix-game")), ["qmix", "vdn"]);

    let s = ledger.state(exp, &sel(), &seeds, &work).unwrap();
    let missing: Vec<&str> = s.missing.iter().map(|r| r.label.as_str()).collect();
    assert_eq!(missing, ["vdn/seed1", "qmix/seed1"]);
    assert_eq!(s.missing[0].dir, work.join("vdn/seed1"));
    let r = s.results(exp.metric.key).unwrap();
    assert_eq!(r.groups.len(), 2);
    assert!(r.groups.iter().all(|g| g.runs.len() == 1));
    // The results are in the experiment's order of algorithms (qmix before vdn), not the
    // selection's (vdn, qmix): the same whatever command draws them.
    let order = |r: &ovi_algo::experiment::results::Results| -> Vec<String> {
        r.groups.iter().map(|g| g.name.clone()).collect()
    };
    assert_eq!(order(&r), ["qmix", "vdn"]);
    let reversed = Selection {
        algos: Some(vec!["qmix".into(), "vdn".into()]),
        ..sel()
    };
    let s2 = ledger.state(exp, &reversed, &[0], &work).unwrap();
    assert_eq!(order(&s2.results(exp.metric.key).unwrap()), order(&r));

    // The same place twice is refused.
    let again = ledger
        .add(exp, "vdn", 0, &first[0].dir, &tiny())
        .unwrap_err();
    assert!(matches!(again, LedgerError::Exists(_)), "{again}");
    // A run whose config is another seed's (or another preset's) is refused, naming keys.
    let e = ledger
        .add(exp, "vdn", 1, &first[0].dir, &tiny())
        .unwrap_err();
    assert!(
        matches!(&e, LedgerError::Mismatch { keys, .. } if keys == &["seed"]),
        "{e}"
    );
    let e = ledger
        .add(exp, "qmix", 0, &first[0].dir, &tiny())
        .unwrap_err()
        .to_string();
    assert!(e.contains("learner.algo"), "{e}");
    assert!(ledger
        .add(exp, "nonesuch", 0, &first[0].dir, &tiny())
        .is_err());

    // An entry edited after the fact is reported with its differing key, not mixed in,
    // and not planned again.
    let cfg = root.join("matrix-game/vdn/seed0/config.toml");
    let text = fs::read_to_string(&cfg)
        .unwrap()
        .replace("test_interval = 20", "test_interval = 10");
    fs::write(&cfg, text).unwrap();
    let s = ledger.state(exp, &sel(), &seeds, &work).unwrap();
    assert_eq!(s.mismatched.len(), 1);
    assert_eq!(s.mismatched[0].keys, ["run.test_interval"]);
    assert!(
        s.mismatched[0].problem.contains("matrix-ovi/vdn"),
        "{}",
        s.mismatched[0].problem
    );
    assert_eq!(s.present.len(), 1);
    assert_eq!(s.missing.len(), 2);
    assert!(s.results(exp.metric.key).unwrap().group("vdn").is_none());
    fs::remove_dir_all(&t).unwrap();
}

#[test]
fn unfinished_runs_are_refused_and_a_failed_add_leaves_nothing() {
    let t = std::env::temp_dir().join(format!("ovi-ledger-unfinished-{}", std::process::id()));
    let _ = fs::remove_dir_all(&t);
    let exp = find("matrix-game").unwrap();
    let sel = Selection {
        algos: Some(vec!["vdn".into()]),
        overrides: tiny(),
        ..Selection::default()
    };
    let runs = exp.plan(&sel, &[0], &t.join("work")).unwrap();
    run_all(&runs);
    let ledger = Ledger::new(t.join("ledger"));
    let dir = &runs[0].dir;
    // A checkpoint short of t_max: unfinished.
    let state_json = dir.join("checkpoint/state.json");
    let full = fs::read_to_string(&state_json).unwrap();
    fs::write(
        &state_json,
        full.replace("\"t_env\": 40,", "\"t_env\": 20,"),
    )
    .unwrap();
    let e = ledger
        .add(exp, "vdn", 0, dir, &tiny())
        .unwrap_err()
        .to_string();
    assert!(e.contains("has not finished (20 of 40"), "{e}");
    // No checkpoint at all: unfinished.
    fs::rename(dir.join("checkpoint"), t.join("ckpt")).unwrap();
    let e = ledger
        .add(exp, "vdn", 0, dir, &tiny())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no checkpoint"), "{e}");
    // Finished again, but without metrics.jsonl: the add fails and leaves no entry and
    // no temporary directory.
    fs::rename(t.join("ckpt"), dir.join("checkpoint")).unwrap();
    fs::write(&state_json, &full).unwrap();
    fs::rename(dir.join("metrics.jsonl"), t.join("m")).unwrap();
    assert!(ledger.add(exp, "vdn", 0, dir, &tiny()).is_err());
    let exp_dir = t.join("ledger/matrix-game");
    assert!(
        !exp_dir.exists() || names(&exp_dir).is_empty(),
        "{:?}",
        names(&exp_dir)
    );
    fs::rename(t.join("m"), dir.join("metrics.jsonl")).unwrap();
    assert!(ledger.add(exp, "vdn", 0, dir, &tiny()).is_ok());
    fs::remove_dir_all(&t).unwrap();
}

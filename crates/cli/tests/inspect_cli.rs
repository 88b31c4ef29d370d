//! `ovi inspect DIR`: every loss term of a run at its checkpoint, with its gradient's norm
//! on each network. The routing of QPLEX-OVI's terms (Eq. 12) is visible in the norms:
//! the KL reaches the agents and nothing else, the instructors learn only from `L_opt`,
//! the joint value only from `L_TD^jt`. Bad runs are refused with exit status 2.

use std::path::{Path, PathBuf};

mod common;
use common::ovi;

fn tmp(name: &str) -> PathBuf {
    common::fresh_tmp("inspect", name)
}

/// A short matrix-game run of `preset` with `t_max` steps (one step an episode).
fn trained(name: &str, preset: &str, t_max: u32) -> PathBuf {
    let dir = tmp(name);
    let t = format!("run.t_max={t_max}");
    let o = ovi(&[
        "train",
        "--preset",
        preset,
        "--set",
        &t,
        "--set",
        "run.checkpoint_interval=100",
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    dir
}

fn inspect_json(dir: &Path, batches: &str) -> serde_json::Value {
    let o = ovi(&[
        "inspect",
        dir.to_str().unwrap(),
        "--batches",
        batches,
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("json")
}

#[test]
fn qplex_ovi_terms_reach_the_networks_eq_12_routes_them_to() {
    let dir = trained("qplex-ovi", "matrix-ovi/qplex-ovi", 300);
    let j = inspect_json(&dir, "3");
    assert_eq!(j["algo"], "qplex-ovi");
    assert_eq!(j["t_env"], 300);
    assert_eq!(j["batches"], 3);
    let comps: Vec<&str> = j["components"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    let at = |c: &str| {
        comps
            .iter()
            .position(|x| *x == c)
            .unwrap_or_else(|| panic!("{c}: {comps:?}"))
    };
    let row = |t: &str| {
        j["terms"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["term"] == t)
            .unwrap_or_else(|| panic!("no term {t}: {j}"))
            .clone()
    };
    let norm = |t: &str, c: &str| row(t)["by_component"][at(c)].as_f64().unwrap();
    let names: Vec<&str> = j["terms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["term"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["loss", "loss_td", "loss_td_jt", "loss_l", "loss_opt"]
    );
    // The KL moves the agents' utilities only: π_I is detached (the instructors learn
    // from L_opt alone) and the mixer does not enter π_i.
    assert!(norm("loss_l", "agent") > 0.0);
    for c in ["mixer", "instructor", "central_agent", "central_mixer"] {
        assert_eq!(norm("loss_l", c), 0.0, "loss_l reaches {c}");
    }
    assert!(norm("loss_opt", "instructor") > 0.0);
    for c in ["agent", "mixer", "central_agent", "central_mixer"] {
        assert_eq!(norm("loss_opt", c), 0.0, "loss_opt reaches {c}");
    }
    assert!(norm("loss_td", "agent") > 0.0 && norm("loss_td", "mixer") > 0.0);
    for c in ["instructor", "central_agent", "central_mixer"] {
        assert_eq!(norm("loss_td", c), 0.0, "loss_td reaches {c}");
    }
    assert!(norm("loss_td_jt", "central_mixer") > 0.0);
    for c in ["agent", "mixer", "instructor"] {
        assert_eq!(norm("loss_td_jt", c), 0.0, "loss_td_jt reaches {c}");
    }
    let one = inspect_json(&dir, "1");
    // The total's gradient is the sum of the terms' (kl_coef = 1), so on every batch, and
    // so in the mean, its norm is at most the sum of theirs and its value their sum.
    let total = row("loss")["grad_norm"].as_f64().unwrap();
    let sum: f64 = names[1..]
        .iter()
        .map(|t| row(t)["grad_norm"].as_f64().unwrap())
        .sum();
    assert!(
        total > 0.0 && total <= sum * (1.0 + 1e-4),
        "{total} > {sum}"
    );
    let value_sum: f64 = names[1..]
        .iter()
        .map(|t| row(t)["value"].as_f64().unwrap())
        .sum();
    let value = row("loss")["value"].as_f64().unwrap();
    assert!(
        (value - value_sum).abs() <= 1e-4 * value.abs().max(1.0),
        "{value} vs {value_sum}"
    );
    // The same checkpoint gives the same batches; other batches give other numbers.
    assert_eq!(inspect_json(&dir, "3"), j);
    assert_ne!(one["terms"], j["terms"]);
    // The table names every component and term.
    let o = ovi(&["inspect", dir.to_str().unwrap(), "--batches", "1"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for w in comps.iter().chain(&names).chain(&["kl_mean"]) {
        assert!(text.contains(w), "{w} missing from\n{text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn runs_it_cannot_inspect_are_refused_with_status_2() {
    // No checkpoint at all.
    let empty = tmp("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = ovi(&["inspect", empty.to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Fewer episodes in the buffer than a batch (32).
    let young = trained("young", "matrix-ovi/qmix", 20);
    let o = ovi(&["inspect", young.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("20 episodes") && err.contains("batch_size = 32"),
        "{err}"
    );
    // Tabular OVI has no gradient.
    let tab = trained("tabular", "matrix-ovi/tabular-ovi", 100);
    let o = ovi(&["inspect", tab.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("learner.algo = \"tabular-ovi\""), "{err}");
    for d in [empty, young, tab] {
        let _ = std::fs::remove_dir_all(d);
    }
}

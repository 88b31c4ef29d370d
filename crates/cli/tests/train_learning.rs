//! Learning smoke tests on the paper's matrix game (Table 1a), through `ovi train` and
//! `ovi eval` with the built-in presets.
//!
//! - Tabular OVI (full preset, seeds 0–2): greedy return 8, instructors at their
//!   fixed points (4.67 for a1, 4.0 for a2/a3 at β = 0.1, docs/reference/algorithms.md §4).
//! - QMIX-OVI (preset shortened to 1500 of its 5000 steps, seed 0): greedy return 8 at
//!   every log point from t_env = 250 on, greedy joint action (a1, a1), and uniform
//!   exploration (ε = 1) throughout, as the preset says.
//! - QMIX (same length): its greedy joint action is a 6-valued one, (a2, a2) or (a3, a3) —
//!   relative overgeneralisation.
//!
//! A shortened run is an exact prefix of the full one (every random stream is a function of
//! the seed and a counter, and ε follows `epsilon_anneal_time` regardless of `t_max`),
//! so these check the full runs' state at t_env = 1500. Seeds 0–4 of the full presets are
//! the runs of the matrix-game ledger (`docs/results/matrix-game/`).

use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn ovi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
}

fn train(out: &Path, preset: &str, seed: u64, sets: &[&str]) -> Vec<Value> {
    let mut cmd = ovi();
    cmd.args(["train", "--quiet", "--preset", preset, "--seed"])
        .arg(seed.to_string())
        .arg("--out")
        .arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    let o = cmd.output().expect("ovi runs");
    assert!(
        o.status.success(),
        "{preset}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("json line"))
        .collect()
}

fn eval(dir: &Path) -> Value {
    let o = ovi().arg("eval").arg(dir).output().expect("ovi runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("json")
}

fn test_returns(lines: &[Value]) -> Vec<f64> {
    lines
        .iter()
        .map(|l| l["test_return_mean"].as_f64().unwrap())
        .collect()
}

fn greedy(tables: &Value) -> Vec<u64> {
    tables["greedy"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_u64().unwrap())
        .collect()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn tabular_ovi_instructors_settle_at_their_fixed_points_and_play_the_optimum() {
    let dir = tempfile::tempdir().unwrap();
    for seed in 0..3 {
        let out = dir.path().join(format!("tabular{seed}"));
        let lines = train(&out, "matrix-ovi/tabular-ovi", seed, &[]);
        let r = test_returns(&lines);
        // The last 8 log points span t_env 3250..5000.
        assert!(
            r[r.len() - 8..].iter().all(|&x| x == 8.0),
            "seed {seed}: {r:?}"
        );
        let e = eval(&out);
        assert_eq!(e["eval"]["return_mean"], 8.0);
        assert_eq!(greedy(&e["tables"]), vec![0, 0]);
        // Zero tables would also pick a1 (the first maximum): check the learned values.
        // Tolerance 0.5: the entries fluctuate with a standard deviation of ~0.15 at
        // α = 0.001 (tabular_fixed_point.rs; the replay buffer's composition adds to it).
        for (i, q) in rows(&e["tables"]["instructors"]).iter().enumerate() {
            assert!(
                (q[0] - 14.0 / 3.0).abs() < 0.5,
                "seed {seed} agent {i}: {q:?}"
            );
            assert!((q[1] - 4.0).abs() < 0.5, "seed {seed} agent {i}: {q:?}");
            assert!((q[2] - 4.0).abs() < 0.5, "seed {seed} agent {i}: {q:?}");
            assert!(q[0] > q[1] && q[0] > q[2], "seed {seed} agent {i}: {q:?}");
        }
    }
}

#[test]
fn qmix_ovi_reaches_the_optimum_8_on_the_matrix_game() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("qmix-ovi");
    let lines = train(&out, "matrix-ovi/qmix-ovi", 0, &["run.t_max=1500"]);
    let r = test_returns(&lines);
    assert_eq!(r.len(), 7, "t_env 0, 250, …, 1500");
    assert!(r[1..].iter().all(|&x| x == 8.0), "{r:?}");
    let e = eval(&out);
    assert_eq!(e["eval"]["return_mean"], 8.0);
    let t = &e["tables"];
    assert_eq!(greedy(t), vec![0, 0]);
    // The rectified Q_tot ranks (a1, a1) first, and the instructors suggest a1.
    let q_tot: Vec<f64> = t["q_tot"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(q_tot[1..].iter().all(|&q| q < q_tot[0]), "{q_tot:?}");
    for q in rows(&t["instructors"]) {
        assert!(q[0] > q[1] && q[0] > q[2], "{q:?}");
    }
    // The preset explores uniformly. (Under uniform data the instructors' margin for a1 is
    // small, 4.4 against 3.8, and in some updates their argmax and the agents' differ:
    // `instructor_agreement` is 0.78 over the updates from 1250 to 1500 of this seed while
    // every test plays (a1, a1), so agreement is not asserted here.)
    assert!(
        lines.iter().all(|l| l["epsilon"] == 1.0),
        "ε is 1 throughout"
    );
}

#[test]
fn qmix_settles_on_a_6_valued_joint_action() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("qmix");
    let lines = train(&out, "matrix-ovi/qmix", 0, &["run.t_max=1500"]);
    let r = test_returns(&lines);
    assert_eq!(*r.last().unwrap(), 6.0, "{r:?}");
    let e = eval(&out);
    let g = greedy(&e["tables"]);
    assert!(g == vec![1, 1] || g == vec![2, 2], "greedy {g:?}");
    assert_eq!(e["eval"]["return_mean"], 6.0);
}

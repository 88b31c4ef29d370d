//! `ovi reproduce smaclite` on tiny runs of two maps: the figure has a row of win-rate
//! panels and a row of test-return panels below it, `results.json` carries the second
//! metric's finals (each run's last `test_return_mean`), and both tables are printed.

use serde_json::Value;
use std::process::Command;

#[test]
fn smaclite_draws_and_records_the_test_return_under_the_win_rate() {
    let t = tempfile::tempdir().unwrap();
    let work = t.path().join("work");
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args([
            "reproduce",
            "smaclite",
            "--maps",
            "3m,8m",
            "--algos",
            "qmix",
        ])
        .args(["--seeds", "1", "--jobs", "2", "--quiet"])
        .args(["--set", "run.t_max=40", "--set", "run.test_interval=20"])
        .args(["--set", "run.test_episodes=2"])
        .args(["--set", "run.checkpoint_interval=40"])
        .arg("--out")
        .arg(&work)
        .output()
        .expect("ovi runs");
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{err}");
    assert!(out.contains("final greedy test return:"), "{out}");

    let svg = std::fs::read_to_string(work.join("figure.svg")).unwrap();
    assert!(svg.contains("test win rate (top) and greedy test return (bottom)"));
    // Two maps, each with a panel in both rows.
    assert_eq!(svg.matches("map 3m").count(), 2, "{svg}");
    assert_eq!(svg.matches("map 8m").count(), 2, "{svg}");
    assert!(svg.contains("greedy test return") && svg.contains("test win rate"));

    let results: Value =
        serde_json::from_str(&std::fs::read_to_string(work.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["metric"], "test_battle_won_mean");
    let second = &results["second_metric"];
    assert_eq!(second["metric"], "test_return_mean");
    for map in ["3m", "8m"] {
        let group = format!("{map}/qmix");
        let metrics =
            std::fs::read_to_string(work.join(map).join("qmix/seed0/metrics.jsonl")).unwrap();
        let last = metrics
            .lines()
            .filter_map(|l| serde_json::from_str::<Value>(l).ok())
            .filter_map(|v| v["test_return_mean"].as_f64())
            .next_back()
            .expect("a test return");
        let fin = second["algorithms"][&group]["seeds"][0]["final"]
            .as_f64()
            .unwrap_or_else(|| panic!("{group}: {second}"));
        assert_eq!(fin, last, "{group}");
    }
}

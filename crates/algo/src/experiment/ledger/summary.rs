//! One ledger entry in a line: what a reader checks before trusting a mean curve. A mean
//! over seeds hides whether every seed learned or one did twice as well; whether a run
//! escaped the trap at 150k steps or at 900k; whether its last test is typical of its
//! last tenth. [`summarise`] reads these from the run's own `metrics.jsonl` and
//! `run.json`, so a table printed from them (`ovi ledger table`) is true of the ledger by
//! construction.

use super::info::RunInfo;
use super::Entry;
use crate::experiment::collect::{curve, read_metrics};
use crate::run::RunError;

/// What to summarise of each run.
#[derive(Clone, Debug, PartialEq)]
pub struct Columns {
    /// The metric of the tests (`test_return_mean`).
    pub metric: String,
    /// How many of the last tests to average (at least 1).
    pub last: usize,
    /// Report the first step whose test reaches each of these values.
    pub thresholds: Vec<f64>,
    /// Other metrics of the last test to report (`test_captures_mean`).
    pub extras: Vec<String>,
}

/// One run of the ledger, summarised.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Its group.
    pub group: String,
    /// Its seed.
    pub seed: u64,
    /// Its environment steps (`run.json`'s, else its last logged `t_env`).
    pub t_env: u64,
    /// The first test: its step and value.
    pub first: (u64, f64),
    /// The last test: its step and value.
    pub last: (u64, f64),
    /// The mean, lowest and highest of the last [`Columns::last`] tests (fewer if the run
    /// has fewer).
    pub tail: Tail,
    /// For each threshold, the step of the first test at or above it, if any.
    pub reached: Vec<Option<u64>>,
    /// How many tests after the first are exactly 0, and how many tests follow the first:
    /// in predator–prey a policy caught in the punishment trap catches nothing and scores
    /// exactly 0.
    pub zeros: (usize, usize),
    /// Each extra metric at the last test, if that line has it.
    pub extras: Vec<Option<f64>>,
    /// Its `run.json`, if readable.
    pub info: Option<RunInfo>,
}

/// The last tests of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tail {
    /// How many tests.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// The lowest.
    pub min: f64,
    /// The highest.
    pub max: f64,
}

/// Summarises one entry. A run none of whose lines has the metric is an error naming its
/// `metrics.jsonl`.
pub fn summarise(entry: &Entry, cols: &Columns) -> Result<RunSummary, RunError> {
    let metrics = read_metrics(&entry.dir)?;
    let tests = curve(&metrics, &cols.metric);
    let (Some(&first), Some(&last)) = (tests.first(), tests.last()) else {
        return Err(RunError::Corrupt {
            path: entry.dir.join("metrics.jsonl"),
            message: format!("no line has `{}`", cols.metric),
        });
    };
    let step = |t: f64| t as u64;
    let tail: Vec<f64> = tests[tests.len().saturating_sub(cols.last.max(1))..]
        .iter()
        .map(|&(_, v)| v)
        .collect();
    let tail = Tail {
        n: tail.len(),
        mean: tail.iter().sum::<f64>() / tail.len() as f64,
        min: tail.iter().copied().fold(f64::INFINITY, f64::min),
        max: tail.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    };
    let reached = cols
        .thresholds
        .iter()
        .map(|&th| tests.iter().find(|&&(_, v)| v >= th).map(|&(t, _)| step(t)))
        .collect();
    let zeros = tests[1..].iter().filter(|&&(_, v)| v == 0.0).count();
    // The last line that has the metric is the last test; its other metrics are the
    // test's own.
    let last_line = metrics
        .iter()
        .rev()
        .find(|m| m.get(&cols.metric).and_then(|v| v.as_f64()).is_some());
    let extras = cols
        .extras
        .iter()
        .map(|k| last_line.and_then(|m| m.get(k)?.as_f64()))
        .collect();
    let logged_t = metrics
        .iter()
        .rev()
        .find_map(|m| m.get("t_env")?.as_u64())
        .unwrap_or(step(last.0));
    Ok(RunSummary {
        group: entry.group.clone(),
        seed: entry.seed,
        t_env: entry.info.as_ref().map_or(logged_t, |i| i.t_env),
        first: (step(first.0), first.1),
        last: (step(last.0), last.1),
        tail,
        reached,
        zeros: (zeros, tests.len() - 1),
        extras,
        info: entry.info.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn entry(lines: &[&str]) -> (Entry, PathBuf) {
        let dir = std::env::temp_dir().join(format!(
            "ovi-summary-{}-{}",
            std::process::id(),
            lines.len()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("metrics.jsonl"), lines.join("\n")).unwrap();
        let e = Entry {
            group: "qmix".into(),
            seed: 1,
            dir: dir.clone(),
            info: None,
        };
        (e, dir)
    }

    #[test]
    fn a_run_is_summarised_from_its_test_lines_only() {
        let (e, dir) = entry(&[
            r#"{"t_env":0,"test_return_mean":-395.0,"test_captures_mean":0.0}"#,
            r#"{"t_env":5,"loss":1.0}"#,
            r#"{"t_env":10,"test_return_mean":0.0}"#,
            r#"{"t_env":20,"test_return_mean":25.0}"#,
            r#"{"t_env":30,"test_return_mean":0.0}"#,
            r#"{"t_env":40,"test_return_mean":31.0,"test_captures_mean":4.0}"#,
            r#"{"t_env":45,"loss":0.5}"#,
        ]);
        let cols = Columns {
            metric: "test_return_mean".into(),
            last: 3,
            thresholds: vec![20.0, 30.0, 35.0],
            extras: vec!["test_captures_mean".into(), "test_mis_captures_mean".into()],
        };
        let s = summarise(&e, &cols).unwrap();
        std::fs::remove_dir_all(dir).unwrap();
        assert_eq!(s.t_env, 45, "no run.json: the last logged step");
        assert_eq!(s.first, (0, -395.0));
        assert_eq!(s.last, (40, 31.0));
        assert_eq!(
            s.tail,
            Tail {
                n: 3,
                mean: 56.0 / 3.0,
                min: 0.0,
                max: 31.0
            }
        );
        assert_eq!(s.reached, vec![Some(20), Some(40), None]);
        assert_eq!(s.zeros, (2, 4));
        assert_eq!(s.extras, vec![Some(4.0), None]);
    }

    #[test]
    fn a_run_without_the_metric_is_an_error_naming_its_file() {
        let (e, dir) = entry(&[r#"{"t_env":0,"loss":1.0}"#]);
        let cols = Columns {
            metric: "test_battle_won_mean".into(),
            last: 10,
            thresholds: vec![],
            extras: vec![],
        };
        let err = summarise(&e, &cols).unwrap_err().to_string();
        std::fs::remove_dir_all(dir).unwrap();
        assert!(err.contains("metrics.jsonl"), "{err}");
        assert!(err.contains("test_battle_won_mean"), "{err}");
    }
}

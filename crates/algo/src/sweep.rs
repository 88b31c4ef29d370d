//! Many runs at once: each run single-threaded, `jobs` of them in parallel (rayon), with no
//! scheduler of our own. A run whose directory already holds a finished checkpoint is
//! skipped; one with a partial checkpoint resumes from it; anything else starts afresh.
//! Interrupted and restarted, a sweep therefore finishes with the results of an
//! uninterrupted one (runs are deterministic and resume exactly).

use crate::config::Config;
use crate::run::{create_run_dir, Run, RunError, RunState, CHECKPOINT_DIR};
use rayon::prelude::*;
use serde_json::{Map, Value};
use std::fs;
use std::path::{Path, PathBuf};

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct SweepRun {
    /// A short label (`qmix-ovi/seed0`).
    pub label: String,
    /// Its run directory.
    pub dir: PathBuf,
    /// Its resolved config.
    pub config: Config,
}

/// What happened to a run.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// It had already finished.
    AlreadyDone,
    /// It was resumed from a checkpoint and finished.
    Resumed,
    /// It ran from the start and finished.
    Completed,
    /// It failed with this message.
    Failed(String),
}

impl Outcome {
    /// A one-word status for `sweep.json`.
    pub fn status(&self) -> &'static str {
        match self {
            Outcome::AlreadyDone | Outcome::Resumed | Outcome::Completed => "done",
            Outcome::Failed(_) => "failed",
        }
    }
}

/// Whether the run in `dir` has a checkpoint, and its counters.
pub fn checkpoint_state(dir: &Path) -> Option<RunState> {
    let text = fs::read_to_string(dir.join(CHECKPOINT_DIR).join("state.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Runs one sweep member to the end (skipping, resuming or starting it).
pub fn run_one(run: &SweepRun) -> Result<Outcome, RunError> {
    if let Some(state) = checkpoint_state(&run.dir) {
        let on_disk = crate::run::read_run_config(&run.dir)?;
        if on_disk != run.config {
            return Err(RunError::Corrupt {
                path: run.dir.join("config.toml"),
                message:
                    "this run directory holds a different config; remove it or choose another --out"
                        .into(),
            });
        }
        if state.t_env >= run.config.run.t_max {
            return Ok(Outcome::AlreadyDone);
        }
        let mut r = Run::resume(&run.dir)?;
        r.run_to_end(&mut |_| {})?;
        return Ok(Outcome::Resumed);
    }
    create_run_dir(&run.config, &run.dir, true)?;
    let mut r = Run::start(run.config.clone(), &run.dir)?;
    r.run_to_end(&mut |_| {})?;
    Ok(Outcome::Completed)
}

/// Runs every member, `jobs` at a time; `on_done` is called as each finishes.
pub fn execute(
    runs: &[SweepRun],
    jobs: usize,
    on_done: &(dyn Fn(&SweepRun, &Outcome) + Sync),
) -> Vec<Outcome> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()
        .expect("thread pool");
    pool.install(|| {
        runs.par_iter()
            .map(|r| {
                let out = run_one(r).unwrap_or_else(|e| Outcome::Failed(e.to_string()));
                on_done(r, &out);
                out
            })
            .collect()
    })
}

/// Every line of a run's `metrics.jsonl`.
pub fn read_metrics(dir: &Path) -> Result<Vec<Map<String, Value>>, RunError> {
    let path = dir.join("metrics.jsonl");
    let text = fs::read_to_string(&path).map_err(|source| RunError::Io {
        path: path.clone(),
        source,
    })?;
    text.lines()
        .enumerate()
        .map(|(k, l)| match serde_json::from_str::<Value>(l) {
            Ok(Value::Object(m)) => Ok(m),
            _ => Err(RunError::Corrupt {
                path: path.clone(),
                message: format!("line {} is not a JSON object", k + 1),
            }),
        })
        .collect()
}

/// `(t_env, value)` of a metric over a run.
pub fn curve(metrics: &[Map<String, Value>], key: &str) -> Vec<(f64, f64)> {
    metrics
        .iter()
        .filter_map(|m| Some((m.get("t_env")?.as_f64()?, m.get(key)?.as_f64()?)))
        .collect()
}

/// The median of some numbers (NaN for none).
pub fn median(xs: &[f64]) -> f64 {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// The standard error of the mean (0 for fewer than two numbers).
pub fn std_error(xs: &[f64]) -> f64 {
    let n = xs.len();
    if n < 2 {
        return 0.0;
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (var / n as f64).sqrt()
}

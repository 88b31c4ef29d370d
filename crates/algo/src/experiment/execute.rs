//! Execution: `jobs` runs in parallel, each on a worker thread of its own, started in
//! plan order (a list scheduler: each worker takes the next run not yet taken, so the
//! plan's seed-by-seed order is the order runs start in). A run whose directory already
//! holds a finished checkpoint is skipped; one with a partial checkpoint resumes from it; anything else starts afresh.
//! Interrupted and restarted, a plan therefore finishes with the results of an
//! uninterrupted one (runs are deterministic and resume exactly).
//!
//! Each run's time is kept by its own checkpoints ([`crate::run::clock`]), which the
//! [`super::ledger`] reads for `run.json` and its cost estimates.

use super::plan::PlannedRun;
use crate::config::Config;
use crate::run::{
    create_run_dir, has_checkpoint, read_state, Run, RunError, RunLock, RunState, CHECKPOINT_DIR,
};
use std::fs;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The file in which runs made before checkpoints kept a clock had their wall time summed
/// by the pipeline, over the sessions that ran to the end (a session stopped mid-run was
/// not counted). Still read for such runs.
pub const TIMING_JSON: &str = "timing.json";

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

/// Where a run stands, read from its run directory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunStatus {
    /// No checkpoint yet.
    Pending,
    /// A checkpoint at this many environment steps, short of `t_max`.
    Partial(u64),
    /// Finished.
    Done,
}

impl RunStatus {
    /// The word written into `sweep.json`.
    pub fn word(self) -> &'static str {
        match self {
            RunStatus::Pending => "pending",
            RunStatus::Partial(_) => "partial",
            RunStatus::Done => "done",
        }
    }
}

/// The status of the run of `config` in `dir`.
pub fn run_status(dir: &Path, config: &Config) -> RunStatus {
    match checkpoint_state(dir) {
        Some(s) if s.t_env >= config.run.t_max => RunStatus::Done,
        Some(s) => RunStatus::Partial(s.t_env),
        None => RunStatus::Pending,
    }
}

/// The wall time the pipeline recorded for a run made before checkpoints kept a clock
/// ([`TIMING_JSON`]), if any.
pub fn recorded_wall_s(dir: &Path) -> Option<f64> {
    let text = fs::read_to_string(dir.join(TIMING_JSON)).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v.get("wall_s")?.as_f64()
}

/// The threads a run's update takes when `threads` are asked for: tabular OVI has no
/// gradient step to split and runs on one thread whatever is asked.
pub fn update_threads(config: &crate::config::Config, threads: usize) -> usize {
    if config.learner.algo == crate::config::Algo::TabularOvi {
        1
    } else {
        threads
    }
}

/// Runs one planned run to the end (skipping, resuming or starting it), holding its
/// directory's lock throughout, with `threads` threads for each update (as `ovi train
/// --threads`: the same update up to rounding, deterministic for a given count). A run
/// with a checkpoint is resumed or skipped, never restarted: a checkpoint that cannot be
/// read is an error, and nothing is deleted. Tabular OVI always runs on one thread.
pub fn run_one(run: &PlannedRun, threads: usize) -> Result<Outcome, RunError> {
    let threads = update_threads(&run.config, threads);
    let lock = RunLock::acquire(&run.dir)?;
    if has_checkpoint(&run.dir) {
        let on_disk = crate::run::read_run_config(&run.dir)?;
        if on_disk != run.config {
            return Err(RunError::Corrupt {
                path: run.dir.join("config.toml"),
                message: "this run directory holds a different config".into(),
            });
        }
        let state = read_state(&run.dir)?;
        if state.t_env >= run.config.run.t_max && state.last_test_t == state.t_env {
            return Ok(Outcome::AlreadyDone);
        }
        let mut r = Run::resume(&run.dir)?;
        r.set_threads(threads)?;
        r.run_to_end(&mut |_| {})?;
        return Ok(Outcome::Resumed);
    }
    crate::run::AnyLearner::check_threads(&run.config.learner, threads)?;
    create_run_dir(&run.config, &lock, true)?;
    let mut r = Run::start(run.config.clone(), &run.dir)?;
    r.set_threads(threads)?;
    r.run_to_end(&mut |_| {})?;
    Ok(Outcome::Completed)
}

/// Runs every planned run, `jobs` at a time, each update on `threads` threads (so
/// `jobs × threads` cores are busy); `on_done` is called as each finishes.
pub fn execute(
    runs: &[PlannedRun],
    jobs: usize,
    threads: usize,
    on_done: &(dyn Fn(&PlannedRun, &Outcome) + Sync),
) -> Vec<Outcome> {
    in_order(runs, jobs, &|r| {
        let out = run_one(r, threads).unwrap_or_else(|e| Outcome::Failed(e.to_string()));
        on_done(r, &out);
        out
    })
}

/// Calls `work` on every item, `jobs` at a time, each of `jobs` workers taking the next
/// item not yet taken: items start in their order, and a worker that finishes early takes
/// the next one (the placement [`super::ledger::budget::take`] assumes). A parallel
/// iterator would not do: it splits the list into halves, so that with two jobs the
/// first and third runs start first. The results come back in the items' order.
fn in_order<T: Sync, R: Send>(items: &[T], jobs: usize, work: &(dyn Fn(&T) -> R + Sync)) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let results: Vec<Mutex<Option<R>>> = items.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            s.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(item) = items.get(k) else { break };
                let r = work(item);
                *results[k].lock().expect("a result slot") = Some(r);
            });
        }
    });
    results
        .into_iter()
        .map(|m| {
            m.into_inner()
                .expect("a result slot")
                .expect("every item is run")
        })
        .collect()
}

/// A run that failed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Failure {
    /// Its label.
    pub label: String,
    /// Why.
    pub message: String,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.label, self.message)
    }
}

/// The failed runs of an execution, in plan order.
pub fn failures(runs: &[PlannedRun], outcomes: &[Outcome]) -> Vec<Failure> {
    runs.iter()
        .zip(outcomes)
        .filter_map(|(r, o)| match o {
            Outcome::Failed(e) => Some(Failure {
                label: r.label.clone(),
                message: e.clone(),
            }),
            _ => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::in_order;
    use std::sync::{Barrier, Mutex};

    /// With two jobs, the first two items start first, before the third: items 0 and 1
    /// each wait for the other at a barrier, so a scheduler that started item 2 before
    /// item 1 would record it in between (rayon's halves start items 0 and 2).
    #[test]
    fn runs_start_in_plan_order() {
        let started = Mutex::new(Vec::new());
        let both = Barrier::new(2);
        let items: Vec<usize> = (0..5).collect();
        let out = in_order(&items, 2, &|&k| {
            started.lock().unwrap().push(k);
            if k < 2 {
                both.wait();
            }
            k * 10
        });
        assert_eq!(out, [0, 10, 20, 30, 40]);
        let started = started.into_inner().unwrap();
        let mut first_two = started[..2].to_vec();
        first_two.sort_unstable();
        assert_eq!(first_two, [0, 1], "start order {started:?}");
        assert_eq!(started.len(), 5);
        // One job: strictly in order; more jobs than items: each item once.
        let one = Mutex::new(Vec::new());
        in_order(&items, 1, &|&k| one.lock().unwrap().push(k));
        assert_eq!(one.into_inner().unwrap(), items);
        assert_eq!(in_order(&items[..2], 8, &|&k| k), [0, 1]);
        assert!(in_order(&items[..0], 2, &|&k| k).is_empty());
    }
}

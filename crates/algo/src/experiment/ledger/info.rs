//! `run.json`: where and how fast a ledger entry ran — the code's git commit, the
//! machine, the wall time and environment steps per second, the `ovi` version.

use crate::experiment::execute::recorded_wall_s;
use crate::run::read_clock;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The machine a run ran on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// The CPU model (`/proc/cpuinfo`), or `unknown`.
    pub cpu: String,
    /// Logical cores.
    pub cores: usize,
}

impl Machine {
    /// This machine.
    pub fn here() -> Machine {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        Machine {
            cpu,
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// The contents of `run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// `ovi-run/1`.
    pub format: String,
    /// The experiment.
    pub experiment: String,
    /// The group (the algorithm, `map/algorithm`, `algorithm@beta=…`).
    pub group: String,
    /// The seed.
    pub seed: u64,
    /// The git commit of the binary that added the run, fixed when it was compiled
    /// (`-dirty` if its tracked files differed from the commit), or `unknown`.
    pub git_commit: String,
    /// The machine that added the run.
    pub machine: Machine,
    /// Environment steps of the run.
    pub t_env: u64,
    /// Wall time of the run in seconds, if known.
    pub wall_s: Option<f64>,
    /// Core-seconds of the run (wall time × update threads, summed over its sessions), when
    /// its checkpoints kept a clock.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub core_s: Option<f64>,
    /// Where `wall_s` comes from: `checkpoints` (the clock saved with every checkpoint,
    /// summed over every session of the run: [`crate::run::clock`]), `recorded` (summed by
    /// the pipeline over the sessions that ran to the end; older runs), `file times` (from
    /// `config.toml` to the last write of `metrics.jsonl`, pauses included) or `unknown`.
    pub wall_time_source: String,
    /// `t_env / wall_s`, if known.
    pub env_steps_per_s: Option<f64>,
    /// The `ovi` version.
    pub ovi_version: String,
}

/// The format tag of `run.json`.
pub const RUN_INFO_FORMAT: &str = "ovi-run/1";

/// The values of [`RunInfo::wall_time_source`].
pub mod source {
    /// The checkpoints' clock, summed over every session of the run.
    pub const CHECKPOINTS: &str = "checkpoints";
    /// The old pipeline's sum over the sessions that ran to the end.
    pub const RECORDED: &str = "recorded";
    /// From `config.toml` to the last write of `metrics.jsonl`, pauses included.
    pub const FILE_TIMES: &str = "file times";
    /// No timing at all.
    pub const UNKNOWN: &str = "unknown";
}

impl RunInfo {
    /// Measures a finished run in `dir` of `t_env` steps, here and now.
    pub fn measure(experiment: &str, group: &str, seed: u64, dir: &Path, t_env: u64) -> RunInfo {
        let clock = read_clock(dir).ok().flatten().filter(|c| c.complete);
        let (wall_s, core_s, source) = match (clock, recorded_wall_s(dir), file_time_span(dir)) {
            (Some(c), _, _) => (Some(c.wall_s), Some(c.core_s), source::CHECKPOINTS),
            (None, Some(w), _) => (Some(w), None, source::RECORDED),
            (None, None, Some(w)) => (Some(w), None, source::FILE_TIMES),
            (None, None, None) => (None, None, source::UNKNOWN),
        };
        RunInfo {
            format: RUN_INFO_FORMAT.into(),
            experiment: experiment.into(),
            group: group.into(),
            seed,
            git_commit: git_commit(),
            machine: Machine::here(),
            t_env,
            wall_s,
            core_s,
            wall_time_source: source.into(),
            env_steps_per_s: wall_s.filter(|w| *w > 0.0).map(|w| t_env as f64 / w),
            ovi_version: env!("CARGO_PKG_VERSION").into(),
        }
    }
}

/// From the run's `config.toml` (written when it started) to the last write of its
/// `metrics.jsonl`: the wall time of a run that was not interrupted.
fn file_time_span(dir: &Path) -> Option<f64> {
    let t = |name: &str| std::fs::metadata(dir.join(name)).ok()?.modified().ok();
    let span = t("metrics.jsonl")?.duration_since(t("config.toml")?).ok()?;
    Some(span.as_secs_f64())
}

/// The commit of the code in this binary, fixed when it was compiled (`build.rs`):
/// `OVI_GIT_COMMIT` from the build environment if set, else `git rev-parse HEAD` of the
/// source tree, with `-dirty` when tracked files differed from it, else `unknown`.
/// Reading the tree at run time instead would name whatever commit the tree had moved to
/// while a long run trained.
pub fn git_commit() -> String {
    env!("OVI_BUILD_COMMIT").to_string()
}

#[cfg(test)]
mod tests {
    use super::git_commit;

    /// In a git checkout the embedded commit is the tree's HEAD (compiling again when HEAD
    /// moves); `OVI_GIT_COMMIT` at build time or a tree without git are the exceptions.
    #[test]
    fn the_embedded_commit_is_the_trees_head() {
        let head = std::process::Command::new("git")
            .args(["-C", env!("CARGO_MANIFEST_DIR"), "rev-parse", "HEAD"])
            .output()
            .ok()
            .filter(|o| o.status.success());
        let commit = git_commit();
        match (option_env!("OVI_GIT_COMMIT"), head) {
            (Some(set), _) if !set.is_empty() => assert_eq!(commit, set),
            (_, Some(head)) => {
                let head = String::from_utf8_lossy(&head.stdout).trim().to_string();
                assert!(
                    commit == head || commit == format!("{head}-dirty"),
                    "{commit} is not {head}"
                );
            }
            (_, None) => assert_eq!(commit, "unknown"),
        }
    }
}

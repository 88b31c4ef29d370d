//! The results ledger: finished runs committed under
//! `<ledger>/<experiment>/<group>/seed<k>/`, each with its resolved `config.toml`, its
//! complete `metrics.jsonl` and a small `run.json` ([`info::RunInfo`]: commit, machine,
//! wall time, steps per second). Never checkpoints or buffers: an entry is a finished
//! result, not a run to resume.
//!
//! Reading the ledger against an experiment of the [table](super::table) gives what is
//! there, what is missing, and the entries whose config is not the one their place claims
//! (reported with the differing keys, never mixed into the results).

pub mod add;
pub mod budget;
pub mod diff;
pub mod info;
pub mod summary;

use super::collect::{collect, Member};
use super::plan::{resolve, PlannedRun};
use super::results::Results;
use super::table::{Experiment, Selection};
use crate::config::Config;
use crate::run::{read_run_config, RunError};
use info::RunInfo;
use std::path::{Path, PathBuf};

/// An entry's description file.
pub const RUN_JSON: &str = "run.json";

/// A results ledger rooted at a directory (`docs/results`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ledger {
    /// The root directory.
    pub root: PathBuf,
}

/// One run in the ledger.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    /// Its group (its directory below the experiment's, without `seed<k>`).
    pub group: String,
    /// Its seed.
    pub seed: u64,
    /// Its directory.
    pub dir: PathBuf,
    /// Its `run.json`, if readable.
    pub info: Option<RunInfo>,
}

/// An entry that is not the run its place claims.
#[derive(Clone, Debug, PartialEq)]
pub struct Mismatch {
    /// The entry.
    pub entry: Entry,
    /// The config keys that differ from the experiment's config for it (empty when the
    /// problem is of another kind).
    pub keys: Vec<String>,
    /// What is wrong, in words.
    pub problem: String,
}

/// A ledger read against an experiment and a selection of it.
#[derive(Clone, Debug, PartialEq)]
pub struct LedgerState {
    /// The experiment's name.
    pub experiment: String,
    /// The selected runs (groups × seeds), with directories in the work directory.
    pub wanted: Vec<PlannedRun>,
    /// Entries whose config is the experiment's, of any of its groups.
    pub present: Vec<Entry>,
    /// Wanted runs with no entry.
    pub missing: Vec<PlannedRun>,
    /// Entries whose config differs from the experiment's, or that cannot be read.
    pub mismatched: Vec<Mismatch>,
}

/// A ledger operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum LedgerError {
    /// A file or directory cannot be read or written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The experiment has no group of this name.
    #[error("experiment `{experiment}` has no algorithm/group `{group}`")]
    UnknownGroup {
        /// The experiment.
        experiment: String,
        /// The group given.
        group: String,
    },
    /// The run directory is not a usable run.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The run has not finished.
    #[error("{}: the run has not finished ({})", .dir.display(),
        .t_env.map_or("no checkpoint".to_string(), |t| format!("{t} of {} environment steps", .t_max)))]
    Unfinished {
        /// The run directory.
        dir: PathBuf,
        /// Its checkpoint's steps, if it has one.
        t_env: Option<u64>,
        /// Its `run.t_max`.
        t_max: u64,
    },
    /// The run's config is not the experiment's for this group and seed.
    #[error("{}: its config differs from the experiment's in {}", .dir.display(), .keys.join(", "))]
    Mismatch {
        /// The run directory.
        dir: PathBuf,
        /// The differing keys.
        keys: Vec<String>,
    },
    /// The ledger already holds this group and seed.
    #[error("{}: the ledger already holds this run", .0.display())]
    Exists(PathBuf),
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LedgerError + '_ {
    move |source| LedgerError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl Ledger {
    /// The ledger at `root`.
    pub fn new(root: impl Into<PathBuf>) -> Ledger {
        Ledger { root: root.into() }
    }

    /// The directory of an entry.
    pub fn entry_dir(&self, experiment: &str, group: &str, seed: u64) -> PathBuf {
        self.root
            .join(experiment)
            .join(group)
            .join(format!("seed{seed}"))
    }

    /// Every entry of an experiment (a `seed<k>` directory holding `config.toml`), sorted
    /// by group and seed. Names starting with `.` (an add in progress) are skipped.
    pub fn entries(&self, experiment: &str) -> Result<Vec<Entry>, LedgerError> {
        let base = self.root.join(experiment);
        let mut out = Vec::new();
        if base.is_dir() {
            walk(&base, &base, &mut out)?;
        }
        out.sort_by(|a, b| (&a.group, a.seed).cmp(&(&b.group, b.seed)));
        Ok(out)
    }

    /// The ledger against `exp`: the selection's groups × `seeds` are wanted (missing
    /// ones planned into `work`); every entry is checked against the experiment's config
    /// for its group and seed (`overrides` applied).
    pub fn state(
        &self,
        exp: &Experiment,
        sel: &Selection,
        seeds: &[u64],
        work: &Path,
    ) -> Result<LedgerState, super::table::ExperimentError> {
        let wanted = exp.plan(sel, seeds, work)?;
        let entries = self.entries(exp.name).unwrap_or_default();
        let mut present = Vec::new();
        let mut mismatched = Vec::new();
        for e in entries {
            match check(exp, &e, &sel.overrides) {
                Ok(()) => present.push(e),
                Err((keys, problem)) => mismatched.push(Mismatch {
                    entry: e,
                    keys,
                    problem,
                }),
            }
        }
        let taken = |r: &PlannedRun| {
            present
                .iter()
                .chain(mismatched.iter().map(|m| &m.entry))
                .any(|e| e.group == r.group && e.seed == r.seed)
        };
        let missing = wanted.iter().filter(|r| !taken(r)).cloned().collect();
        Ok(LedgerState {
            experiment: exp.name.to_string(),
            wanted,
            present,
            missing,
            mismatched,
        })
    }
}

/// The expected config of an entry, or the keys and words of what is wrong.
fn check(exp: &Experiment, e: &Entry, overrides: &[String]) -> Result<(), (Vec<String>, String)> {
    let group = exp.group_named(&e.group, overrides).ok_or_else(|| {
        (
            Vec::new(),
            format!("`{}` is not a group of experiment `{}`", e.group, exp.name),
        )
    })?;
    let expected = resolve(&group.preset, &group.overrides, e.seed)
        .map_err(|err| (Vec::new(), format!("the experiment's config: {err}")))?;
    let got: Config =
        read_run_config(&e.dir).map_err(|err| (Vec::new(), format!("unreadable: {err}")))?;
    if got == expected {
        return Ok(());
    }
    let keys = diff::differing_keys(&got, &expected);
    let problem = format!(
        "config differs from preset {} (seed {}) in {}",
        group.preset,
        e.seed,
        keys.join(", ")
    );
    Err((keys, problem))
}

fn walk(base: &Path, dir: &Path, out: &mut Vec<Entry>) -> Result<(), LedgerError> {
    for item in std::fs::read_dir(dir).map_err(io(dir))? {
        let item = item.map_err(io(dir))?;
        let path = item.path();
        let name = item.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') || !path.is_dir() {
            continue;
        }
        let seed = name
            .strip_prefix("seed")
            .and_then(|s| s.parse::<u64>().ok());
        match seed {
            Some(seed) if path.join("config.toml").exists() && dir != base => {
                let group = dir
                    .strip_prefix(base)
                    .expect("below the base")
                    .to_string_lossy()
                    .replace('\\', "/");
                let info = std::fs::read_to_string(path.join(RUN_JSON))
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok());
                out.push(Entry {
                    group,
                    seed,
                    dir: path,
                    info,
                });
            }
            _ => walk(base, &path, out)?,
        }
    }
    Ok(())
}

impl LedgerState {
    /// The present entries as members to collect, in the experiment's own order of
    /// groups ([`Experiment::group_rank`]; then by name), seeds ascending: the figure and
    /// `results.json` are a function of the ledger, not of the command that drew them.
    pub fn members(&self) -> Vec<Member> {
        let exp = super::table::find(&self.experiment);
        let rank = |g: &str| exp.map_or((0, 0, 0), |e| e.group_rank(g));
        let mut order: Vec<&str> = Vec::new();
        for e in &self.present {
            if !order.contains(&e.group.as_str()) {
                order.push(&e.group);
            }
        }
        order.sort_by(|a, b| (rank(a), *a).cmp(&(rank(b), *b)));
        order
            .iter()
            .flat_map(|g| self.present.iter().filter(move |e| e.group == *g))
            .map(|e| Member {
                group: e.group.clone(),
                seed: e.seed,
                dir: e.dir.clone(),
                finished: true,
            })
            .collect()
    }

    /// The results of everything present.
    pub fn results(&self, metric: &str) -> Result<Results, RunError> {
        collect(&self.members(), metric)
    }
}

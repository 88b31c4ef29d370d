//! Planning: groups (an algorithm, a map and algorithm, an algorithm at one β, a grid
//! point) × seeds → runs, each with its resolved, validated config and its directory
//! `<out>/<group>/seed<k>`.

use super::keys;
use crate::config::Config;
use crate::error::ConfigError;
use crate::{overrides, presets};
use std::path::{Path, PathBuf};

/// One run of a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedRun {
    /// Its group (`qmix-ovi`, `3m/qmix`, `qmix-ovi@beta=0.1`, a grid point's name).
    pub group: String,
    /// Its seed.
    pub seed: u64,
    /// A short label (`qmix-ovi/seed0`).
    pub label: String,
    /// Its run directory.
    pub dir: PathBuf,
    /// Its resolved config.
    pub config: Config,
}

/// A group of runs that differ only in their seed: a preset and overrides.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Group {
    /// Its name, also its directory below the plan's directory (may contain `/`).
    pub name: String,
    /// The built-in preset it starts from.
    pub preset: String,
    /// `KEY=VALUE` overrides applied in order on top of the preset.
    pub overrides: Vec<String>,
}

/// A plan that cannot be carried out.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A group's config is invalid.
    #[error("{group}: {source}")]
    Config {
        /// The group.
        group: String,
        /// What is wrong with its config.
        source: ConfigError,
    },
    /// A run directory already holds a run of another config.
    #[error("{}: this run directory holds a different config", .0.display())]
    DifferentConfig(PathBuf),
    /// A run directory holds something unreadable.
    #[error("{0}")]
    Unreadable(String),
}

/// The config of `preset` with `overrides` applied and the seed set, validated.
pub fn resolve(preset: &str, overrides: &[String], seed: u64) -> Result<Config, ConfigError> {
    let mut table = presets::table(preset)?;
    for o in overrides {
        overrides::apply(&mut table, o)?;
    }
    table.insert(keys::SEED.into(), toml::Value::Integer(seed as i64));
    Config::from_table(table)
}

/// Every group × seed as a run in `out/<group>/seed<k>`, groups outermost.
pub fn plan_groups(
    groups: &[Group],
    seeds: &[u64],
    out: &Path,
) -> Result<Vec<PlannedRun>, PlanError> {
    let mut runs = Vec::new();
    for g in groups {
        for &seed in seeds {
            let config =
                resolve(&g.preset, &g.overrides, seed).map_err(|source| PlanError::Config {
                    group: g.name.clone(),
                    source,
                })?;
            runs.push(PlannedRun {
                group: g.name.clone(),
                seed,
                label: format!("{}/seed{seed}", g.name),
                dir: out.join(&g.name).join(format!("seed{seed}")),
                config,
            });
        }
    }
    Ok(runs)
}

/// Refuses runs whose non-empty directory holds another config, is not a run directory,
/// or holds a checkpoint that cannot be read (nothing is written, nothing deleted: the
/// user decides what to do with it).
pub fn check_existing(runs: &[PlannedRun]) -> Result<(), PlanError> {
    use crate::run::{has_checkpoint, read_state, LOCK_FILE};
    for r in runs {
        let empty = std::fs::read_dir(&r.dir).map_or(true, |d| {
            d.filter_map(Result::ok).all(|e| e.file_name() == LOCK_FILE)
        });
        if empty {
            continue;
        }
        match crate::run::read_run_config(&r.dir) {
            Ok(c) if c == r.config => {}
            Ok(_) => return Err(PlanError::DifferentConfig(r.dir.clone())),
            Err(e) => return Err(PlanError::Unreadable(e.to_string())),
        }
        if has_checkpoint(&r.dir) {
            read_state(&r.dir).map_err(|e| {
                PlanError::Unreadable(format!(
                    "{e} (the run was left as it is: repair or remove it, then run again)"
                ))
            })?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_times_seeds_resolve_in_order_into_their_directories() {
        let groups = [
            Group {
                name: "qmix".into(),
                preset: "matrix-ovi/qmix".into(),
                overrides: vec![format!("{}=50", keys::T_MAX)],
            },
            Group {
                name: "qmix-ovi@beta=0.3".into(),
                preset: "matrix-ovi/qmix-ovi".into(),
                overrides: vec![format!("{}=0.3", keys::BETA)],
            },
        ];
        let runs = plan_groups(&groups, &[0, 2], Path::new("/x")).unwrap();
        let got: Vec<(&str, u64)> = runs.iter().map(|r| (r.group.as_str(), r.seed)).collect();
        assert_eq!(
            got,
            [
                ("qmix", 0),
                ("qmix", 2),
                ("qmix-ovi@beta=0.3", 0),
                ("qmix-ovi@beta=0.3", 2)
            ]
        );
        assert_eq!(runs[1].dir, Path::new("/x/qmix/seed2"));
        assert_eq!((runs[1].config.seed, runs[1].config.run.t_max), (2, 50));
        assert_ne!(
            runs[3].config,
            resolve("matrix-ovi/qmix-ovi", &[], 2).unwrap()
        );
        let bad = Group {
            name: "g".into(),
            preset: "matrix-ovi/qmix".into(),
            overrides: vec![format!("{}=0", keys::T_MAX)],
        };
        let e = plan_groups(&[bad], &[0], Path::new("/x"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("g: run.t_max"), "{e}");
    }
}

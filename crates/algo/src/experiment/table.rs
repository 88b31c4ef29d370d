//! The table of experiments: what `ovi reproduce NAME` runs. An entry names the presets
//! (an environment prefix × algorithms, optionally × maps and × the values of one grid
//! key), the default seeds, the metric, the figure and what to print. Adding an
//! experiment is adding an entry (chapter 10 of `docs/` works one through).

use super::keys;
use super::plan::{plan_groups, Group, PlanError, PlannedRun};
use std::path::Path;

/// The deep learners of the paper's comparison, in its order (MAVEN is separate).
pub const PAPER_ALGOS: [&str; 8] = [
    "qmix",
    "vdn",
    "qplex",
    "cw-qmix",
    "ow-qmix",
    "qtran",
    "qmix-ovi",
    "qplex-ovi",
];

/// The metric of an experiment and its axis label in words.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Metric {
    /// The key in `metrics.jsonl`.
    pub key: &'static str,
    /// The axis label.
    pub label: &'static str,
}

/// The greedy test return.
pub const TEST_RETURN: Metric = Metric {
    key: "test_return_mean",
    label: "greedy test return",
};
/// SMAC-lite's test win rate.
pub const TEST_WIN_RATE: Metric = Metric {
    key: "test_battle_won_mean",
    label: "test win rate",
};

/// The figure an experiment draws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Figure {
    /// Mean ± standard error over seeds against environment steps, every group in one
    /// panel (Figure 4), and optionally a second panel below it of the same curves from
    /// a later step on.
    Curves {
        /// A second panel below, of the same curves in detail, if any.
        detail: Option<Detail>,
    },
    /// One panel per map, each with every algorithm's curve (Figure 5), and optionally a
    /// second row of panels, one per map again, of another metric: a win rate that stays
    /// at 0 for every algorithm hides their differences, which the test return shows.
    MapPanels {
        /// The metric of the second row, if any.
        second_row: Option<Metric>,
    },
    /// Each seed's final value as a bar per algorithm, so that seeds ending at the same
    /// few values (the matrix game's 6 and 8) can be told apart (Figure 3).
    SeedFinals,
    /// Each seed's final value as a bar, grouped by the grid key's value, one panel per
    /// algorithm (a dashed line marks each group's mean).
    GridFinals,
}

impl Figure {
    /// The metric the figure draws besides the experiment's own, if any.
    pub fn second_metric(&self) -> Option<Metric> {
        match *self {
            Figure::MapPanels { second_row } => second_row,
            _ => None,
        }
    }
}

/// The detail panel of [`Figure::Curves`]: the curves from a later step on, within a
/// fixed y range. Predator–prey's first tests, of an untrained or still-exploring policy,
/// dip to means of −200 and below, and would otherwise squeeze the part of training where
/// the algorithms differ, between 0 and 40, into a tenth of the figure. A curve is cut
/// where it leaves the range, and a test beyond it is marked on the edge with its value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detail {
    /// The first step drawn.
    pub from: u64,
    /// The y range.
    pub y_range: (f64, f64),
}

/// What an experiment prints after its table of finals.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Print {
    /// Only the finals.
    Finals,
    /// Also the learned value tables (seed 0) of these algorithms (Table 1).
    MatrixTables(&'static [&'static str]),
}

/// One grid axis of an experiment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Axis {
    /// The dotted config key.
    pub key: &'static str,
    /// Its default values (TOML literals).
    pub values: &'static [&'static str],
}

/// An experiment of the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Experiment {
    /// Its name (`pred-prey`): the ledger's folder and the default output's suffix.
    pub name: &'static str,
    /// The figure's title.
    pub title: &'static str,
    /// The preset prefix; `{map}` is replaced by each map (`smaclite-{map}`).
    pub env: &'static str,
    /// The algorithms run by default.
    pub algos: &'static [&'static str],
    /// Algorithms also accepted when asked for.
    pub extra_algos: &'static [&'static str],
    /// The maps run by default (empty: the environment has none).
    pub maps: &'static [&'static str],
    /// The maps accepted.
    pub known_maps: &'static [&'static str],
    /// A grid axis crossed with the algorithms, if any.
    pub grid: Option<Axis>,
    /// Seeds per group by default (0, 1, …).
    pub seeds: u64,
    /// The metric.
    pub metric: Metric,
    /// The figure.
    pub figure: Figure,
    /// What to print.
    pub print: Print,
    /// The stated cost of one environment step in core-seconds, for estimates before
    /// the ledger holds timings of its own.
    pub secs_per_step: f64,
}

/// Which part of an experiment to run; `None` is the experiment's default.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Selection {
    /// The algorithms.
    pub algos: Option<Vec<String>>,
    /// The maps.
    pub maps: Option<Vec<String>>,
    /// The grid axis's values.
    pub grid_values: Option<Vec<String>>,
    /// `KEY=VALUE` overrides for every run.
    pub overrides: Vec<String>,
}

/// A selection the experiment does not have.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SelectError {
    /// An algorithm the experiment does not run.
    #[error("unknown algorithm `{name}` (one of {})", .known.join(", "))]
    Algo {
        /// The name given.
        name: String,
        /// The accepted ones.
        known: Vec<String>,
    },
    /// A map the experiment does not have.
    #[error("unknown map `{name}` (one of {})", .known.join(", "))]
    Map {
        /// The name given.
        name: String,
        /// The accepted ones.
        known: Vec<String>,
    },
}

const MATRIX_ALGOS: [&str; 10] = [
    "qmix",
    "vdn",
    "qplex",
    "cw-qmix",
    "ow-qmix",
    "qtran",
    "qmix-ovi",
    "qplex-ovi",
    "maven",
    "tabular-ovi",
];
const DEEP_ALGOS: [&str; 9] = [
    "qmix",
    "vdn",
    "qplex",
    "cw-qmix",
    "ow-qmix",
    "qtran",
    "qmix-ovi",
    "qplex-ovi",
    "maven",
];
const BETAS: Axis = Axis {
    key: keys::BETA,
    values: &["0.01", "0.1", "0.3", "0.5", "0.7"],
};

/// Predator–prey's stated cost: a paper-length (1M-step) QMIX-OVI run took about 1.75
/// core-hours on the 2-core Xeon of `docs/results/pred-prey.md`.
const PRED_PREY_SECS_PER_STEP: f64 = 6.3e-3;

/// SMAC-lite's stated cost: the mean over QMIX, CW-QMIX and QMIX-OVI of their core-seconds
/// per step in the ledger's 1M-step runs on 5m_vs_6m and 3s_vs_5z (AMD EPYC, 2026-12-22
/// and 23): QMIX about 1.4–2.0e-3, CW-QMIX 5.7–5.9e-3, QMIX-OVI 5.3e-3.
const SMACLITE_SECS_PER_STEP: f64 = 4.3e-3;

/// The experiments of the paper.
pub const EXPERIMENTS: &[Experiment] = &[
    Experiment {
        name: "matrix-game",
        title: "Matrix game",
        env: "matrix-ovi",
        algos: &MATRIX_ALGOS,
        extra_algos: &["maven-hier"],
        maps: &[],
        known_maps: &[],
        grid: None,
        seeds: 5,
        metric: TEST_RETURN,
        figure: Figure::SeedFinals,
        print: Print::MatrixTables(&["qmix-ovi", "qplex-ovi"]),
        secs_per_step: 2e-3,
    },
    Experiment {
        name: "pred-prey",
        title: "Predator-prey (punishment -2)",
        env: "pred-prey",
        algos: &DEEP_ALGOS,
        extra_algos: &["maven-hier"],
        maps: &[],
        known_maps: &[],
        grid: None,
        seeds: 5,
        metric: TEST_RETURN,
        // From 100k steps, twice the ε anneal (50k); from 5 mis-captures per test episode
        // below 0 up to the maximum return of 40.
        figure: Figure::Curves {
            detail: Some(Detail {
                from: 100_000,
                y_range: (-10.0, 42.0),
            }),
        },
        print: Print::Finals,
        secs_per_step: PRED_PREY_SECS_PER_STEP,
    },
    Experiment {
        name: "smaclite",
        title: "SMAC-lite",
        env: "smaclite-{map}",
        // Figure 5's minimum: two of the paper's six maps, QMIX, CW-QMIX and QMIX-OVI.
        algos: &["qmix", "cw-qmix", "qmix-ovi"],
        extra_algos: &[
            "vdn",
            "qplex",
            "ow-qmix",
            "qtran",
            "qplex-ovi",
            "maven",
            "maven-hier",
        ],
        maps: &["5m_vs_6m", "3s_vs_5z"],
        known_maps: &crate::presets::SMACLITE_MAPS,
        grid: None,
        seeds: 5,
        metric: TEST_WIN_RATE,
        // SMAC-lite's shaped return tells apart algorithms that all lose (3s_vs_5z).
        figure: Figure::MapPanels {
            second_row: Some(TEST_RETURN),
        },
        print: Print::Finals,
        secs_per_step: SMACLITE_SECS_PER_STEP,
    },
    Experiment {
        name: "beta-ablation-matrix-ovi",
        title: "Beta ablation, matrix game",
        env: "matrix-ovi",
        algos: &["qmix-ovi", "qplex-ovi"],
        extra_algos: &[],
        maps: &[],
        known_maps: &[],
        grid: Some(BETAS),
        seeds: 5,
        metric: TEST_RETURN,
        figure: Figure::GridFinals,
        print: Print::Finals,
        secs_per_step: 2e-3,
    },
    Experiment {
        name: "beta-ablation-pred-prey",
        title: "Beta ablation, predator-prey",
        env: "pred-prey",
        algos: &["qmix-ovi", "qplex-ovi"],
        extra_algos: &[],
        maps: &[],
        known_maps: &[],
        grid: Some(BETAS),
        seeds: 5,
        metric: TEST_RETURN,
        figure: Figure::GridFinals,
        print: Print::Finals,
        secs_per_step: PRED_PREY_SECS_PER_STEP,
    },
];

/// The experiment of this name.
pub fn find(name: &str) -> Option<&'static Experiment> {
    EXPERIMENTS.iter().find(|e| e.name == name)
}

/// The algorithm of a group name (`3m/qmix-ovi@beta=0.1` → `qmix-ovi`).
pub fn algorithm_of(group: &str) -> &str {
    let g = group.rsplit('/').next().unwrap_or(group);
    g.split('@').next().unwrap_or(g)
}

/// The map of a group name (`3m/qmix` → `3m`), if it has one.
pub fn map_of(group: &str) -> Option<&str> {
    group.rsplit_once('/').map(|(m, _)| m)
}

impl Experiment {
    /// The preset of an algorithm (on a map).
    pub fn preset(&self, map: Option<&str>, algo: &str) -> String {
        format!("{}/{algo}", self.env.replace("{map}", map.unwrap_or("")))
    }

    /// The groups of a selection, maps outermost, then algorithms, then grid values.
    pub fn groups(&self, sel: &Selection) -> Result<Vec<Group>, SelectError> {
        let known: Vec<String> = self
            .algos
            .iter()
            .chain(self.extra_algos)
            .map(|s| s.to_string())
            .collect();
        let algos = match &sel.algos {
            None => self.algos.iter().map(|s| s.to_string()).collect(),
            Some(list) => {
                if let Some(a) = list.iter().find(|a| !known.contains(a)) {
                    return Err(SelectError::Algo {
                        name: a.clone(),
                        known: dedup(known),
                    });
                }
                list.clone()
            }
        };
        let maps: Vec<Option<String>> = match (&sel.maps, self.maps.is_empty()) {
            (_, true) => vec![None],
            (None, false) => self.maps.iter().map(|m| Some(m.to_string())).collect(),
            (Some(list), false) => {
                if let Some(m) = list.iter().find(|m| !self.known_maps.contains(&m.as_str())) {
                    return Err(SelectError::Map {
                        name: m.clone(),
                        known: self.known_maps.iter().map(|s| s.to_string()).collect(),
                    });
                }
                list.iter().cloned().map(Some).collect()
            }
        };
        let values: Vec<Option<(&str, String)>> = match self.grid {
            None => vec![None],
            Some(axis) => sel
                .grid_values
                .clone()
                .unwrap_or_else(|| axis.values.iter().map(|v| v.to_string()).collect())
                .into_iter()
                .map(|v| Some((axis.key, v)))
                .collect(),
        };
        let mut groups = Vec::new();
        for map in &maps {
            for algo in &algos {
                for value in &values {
                    let mut name = match map {
                        Some(m) => format!("{m}/{algo}"),
                        None => algo.clone(),
                    };
                    let mut overrides = sel.overrides.clone();
                    if let Some((key, v)) = value {
                        let short = key.rsplit('.').next().unwrap_or(key);
                        name = format!("{name}@{short}={v}");
                        overrides.push(format!("{key}={v}"));
                    }
                    groups.push(Group {
                        name,
                        preset: self.preset(map.as_deref(), algo),
                        overrides,
                    });
                }
            }
        }
        Ok(groups)
    }

    /// Where the group `name` stands in this experiment's figures and results, whatever
    /// command drew them: maps in the order of `maps` then `known_maps`, within a map the
    /// algorithms in the order of `algos` then `extra_algos`, then the grid's values in
    /// the axis's order. A part this experiment does not know sorts after those it does
    /// (callers break ties by name).
    pub fn group_rank(&self, name: &str) -> (usize, usize, usize) {
        let (rest, value) = match name.split_once('@') {
            Some((rest, v)) => (rest, v.split_once('=').map(|(_, v)| v)),
            None => (name, None),
        };
        let (map, algo) = match rest.split_once('/') {
            Some((m, a)) => (Some(m), a),
            None => (None, rest),
        };
        fn at<'a>(mut list: impl Iterator<Item = &'a &'a str>, x: &str) -> usize {
            list.position(|y| *y == x).unwrap_or(usize::MAX)
        }
        let map_rank = map.map_or(0, |m| at(self.maps.iter().chain(self.known_maps), m));
        let algo_rank = at(self.algos.iter().chain(self.extra_algos), algo);
        let value_rank = match (self.grid, value) {
            (Some(axis), Some(v)) => at(axis.values.iter(), v),
            _ => 0,
        };
        (map_rank, algo_rank, value_rank)
    }

    /// The group of a name this experiment gives (`3m/qmix`, `qmix-ovi@beta=0.1`), with
    /// `overrides` for every run; `None` for a name it does not give.
    pub fn group_named(&self, name: &str, overrides: &[String]) -> Option<Group> {
        let (rest, value) = match (self.grid, name.split_once('@')) {
            (Some(axis), Some((rest, v))) => {
                let short = axis.key.rsplit('.').next().unwrap_or(axis.key);
                (
                    rest,
                    Some(v.strip_prefix(short)?.strip_prefix('=')?.to_string()),
                )
            }
            (None, None) => (name, None),
            _ => return None,
        };
        let (map, algo) = match rest.split_once('/') {
            Some((m, a)) => (Some(m.to_string()), a.to_string()),
            None => (None, rest.to_string()),
        };
        if map.is_some() == self.maps.is_empty() {
            return None;
        }
        let sel = Selection {
            algos: Some(vec![algo]),
            maps: map.map(|m| vec![m]),
            grid_values: value.map(|v| vec![v]),
            overrides: overrides.to_vec(),
        };
        let mut g = self.groups(&sel).ok()?;
        (g.len() == 1 && g[0].name == name).then(|| g.remove(0))
    }

    /// The runs of a selection: its groups × `seeds`, in `out/<group>/seed<k>`.
    pub fn plan(
        &self,
        sel: &Selection,
        seeds: &[u64],
        out: &Path,
    ) -> Result<Vec<PlannedRun>, ExperimentError> {
        let groups = self.groups(sel)?;
        Ok(plan_groups(&groups, seeds, out)?)
    }
}

/// Why an experiment cannot be planned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ExperimentError {
    /// The selection is not part of the experiment.
    #[error(transparent)]
    Select(#[from] SelectError),
    /// A config is invalid.
    #[error(transparent)]
    Plan(#[from] PlanError),
}

fn dedup(mut v: Vec<String>) -> Vec<String> {
    let mut seen = std::collections::HashSet::new();
    v.retain(|s| seen.insert(s.clone()));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_entry_resolves_to_existing_presets_for_every_accepted_algorithm_and_map() {
        for e in EXPERIMENTS {
            let algos: Vec<String> = e
                .algos
                .iter()
                .chain(e.extra_algos)
                .map(|s| s.to_string())
                .collect();
            // smaclite has no preset for every learner on every map: check the defaults
            // on every map and every accepted learner on the default maps.
            let maps =
                (!e.maps.is_empty()).then(|| e.known_maps.iter().map(|m| m.to_string()).collect());
            let default_algos = Selection {
                maps,
                ..Selection::default()
            };
            let all_algos = Selection {
                algos: Some(algos),
                ..Selection::default()
            };
            for sel in [Selection::default(), default_algos, all_algos] {
                let runs = e
                    .plan(&sel, &[0], Path::new("/x"))
                    .unwrap_or_else(|err| panic!("{}: {err}", e.name));
                assert!(!runs.is_empty(), "{}", e.name);
                for r in &runs {
                    assert_eq!(r.config.seed, 0);
                }
            }
            assert!(e.seeds >= 1 && e.secs_per_step > 0.0, "{}", e.name);
            assert_eq!(find(e.name), Some(e));
        }
        let beta = find("beta-ablation-pred-prey").unwrap();
        let groups = beta.groups(&Selection::default()).unwrap();
        assert_eq!(groups.len(), 10);
        assert_eq!(groups[1].name, "qmix-ovi@beta=0.1");
        assert_eq!(groups[1].preset, "pred-prey/qmix-ovi");
        assert_eq!(groups[1].overrides, [format!("{}=0.1", keys::BETA)]);
        let sm = find("smaclite").unwrap();
        let g = sm.groups(&Selection::default()).unwrap();
        assert_eq!(g.len(), 6);
        assert_eq!(g[5].name, "3s_vs_5z/qmix-ovi");
        assert_eq!(g[5].preset, "smaclite-3s_vs_5z/qmix-ovi");
        assert_eq!(
            (algorithm_of(&g[5].name), map_of(&g[5].name)),
            ("qmix-ovi", Some("3s_vs_5z"))
        );
        assert_eq!(algorithm_of("qmix-ovi@beta=0.1"), "qmix-ovi");
        assert_eq!(
            sm.group_named("3s_vs_5z/qmix-ovi", &[]).as_ref(),
            Some(&g[5])
        );
        assert_eq!(
            beta.group_named("qmix-ovi@beta=0.1", &[]).as_ref(),
            Some(&groups[1])
        );
        for bad in [
            "qmix-ovi",
            "qmix-ovi@lr=0.1",
            "tabular-ovi@beta=0.1",
            "3m/qmix-ovi@beta=0.1",
        ] {
            assert_eq!(beta.group_named(bad, &[]), None, "{bad}");
        }
        assert_eq!(sm.group_named("qmix", &[]), None);
        assert_eq!(sm.group_named("9z/qmix", &[]), None);
    }

    #[test]
    fn unknown_algorithms_and_maps_are_named() {
        let pp = find("pred-prey").unwrap();
        let e = pp
            .groups(&Selection {
                algos: Some(vec!["qmix".into(), "tabular-ovi".into()]),
                ..Selection::default()
            })
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("unknown algorithm `tabular-ovi`") && e.contains("maven-hier"),
            "{e}"
        );
        let e = find("smaclite")
            .unwrap()
            .groups(&Selection {
                maps: Some(vec!["9z".into()]),
                ..Selection::default()
            })
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown map `9z`") && e.contains("3s_vs_4z"),
            "{e}"
        );
    }

    #[test]
    fn groups_rank_in_the_experiments_own_order_whatever_the_selection() {
        let sm = find("smaclite").unwrap();
        let mut names = vec![
            "3s_vs_5z/qmix-ovi",
            "3m/qmix",
            "5m_vs_6m/qmix-ovi",
            "3s_vs_5z/qmix",
            "5m_vs_6m/cw-qmix",
            "5m_vs_6m/qplex",
            "5m_vs_6m/qmix",
        ];
        names.sort_by_key(|g| sm.group_rank(g));
        // The default maps (5m_vs_6m, 3s_vs_5z) first, then the others in known order;
        // within a map, qmix, cw-qmix, qmix-ovi (the defaults), then the extra algorithms.
        assert_eq!(
            names,
            [
                "5m_vs_6m/qmix",
                "5m_vs_6m/cw-qmix",
                "5m_vs_6m/qmix-ovi",
                "5m_vs_6m/qplex",
                "3s_vs_5z/qmix",
                "3s_vs_5z/qmix-ovi",
                "3m/qmix",
            ]
        );
        let beta = EXPERIMENTS.iter().find(|e| e.grid.is_some()).unwrap();
        let axis = beta.grid.unwrap();
        let short = axis.key.rsplit('.').next().unwrap();
        let at = |v: &str| beta.group_rank(&format!("qmix-ovi@{short}={v}"));
        assert!(at("0.01") < at("0.1") && at("0.1") < at("0.7"));
        // What the experiment does not give sorts last.
        assert!(sm.group_rank("5m_vs_6m/nonesuch") > sm.group_rank("5m_vs_6m/maven-hier"));
        assert!(sm.group_rank("9z/qmix") > sm.group_rank("10m_vs_11m/qmix"));
    }
}

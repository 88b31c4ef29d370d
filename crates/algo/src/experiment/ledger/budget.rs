//! Cost estimates and budgets: how long a missing run will take, from the ledger's own
//! `run.json` timings (or the experiment's stated default), and which missing runs fit
//! into `--max-runs` or a time budget.

use super::info::source;
use super::Entry;
use crate::experiment::plan::PlannedRun;
use crate::experiment::table::{algorithm_of, Experiment};

/// Core-seconds per environment step for a group, and where the number comes from: the
/// ledger's entries of the group; else of the same algorithm in the experiment's other
/// groups (its other maps or grid points: the algorithm sets most of the cost, a CW-QMIX
/// update on SMAC-lite taking about 2.4 times QMIX's); else of the whole experiment; else
/// the experiment's stated default. An entry's cost is its `core_s` (wall time × update
/// threads), or its `wall_s` where it has no `core_s` (runs added before clocks were kept).
///
/// Within each of these, entries timed by the checkpoints' clock are used first; then
/// those `recorded` by the old pipeline, which counted only a session that ran to the
/// end and so can miss earlier ones (a lower bound); then those timed by `file times`,
/// which include every pause between sessions (an upper bound). A number that rests on
/// one of the bounds says which in its source.
pub fn secs_per_step(exp: &Experiment, entries: &[Entry], group: &str) -> (f64, &'static str) {
    let rate = |keep: &dyn Fn(&Entry) -> bool| -> Option<(f64, Timing)> {
        let timed = |kind: Timing| {
            let r: Vec<f64> = entries
                .iter()
                .filter(|e| keep(e))
                .filter_map(|e| {
                    let i = e.info.as_ref()?;
                    if Timing::of(&i.wall_time_source) != kind {
                        return None;
                    }
                    let w = i.core_s.or(i.wall_s)?;
                    (i.t_env > 0 && w > 0.0).then(|| w / i.t_env as f64)
                })
                .collect();
            (!r.is_empty()).then(|| (r.iter().sum::<f64>() / r.len() as f64, kind))
        };
        [Timing::Clock, Timing::Recorded, Timing::FileTimes]
            .into_iter()
            .find_map(timed)
    };
    let algo = algorithm_of(group);
    let tiers: [(&dyn Fn(&Entry) -> bool, [&'static str; 3]); 3] = [
        (
            &|e| e.group == group,
            [
                "this algorithm's runs in the ledger",
                "this algorithm's runs in the ledger (recorded: at least)",
                "this algorithm's runs in the ledger (file times: at most)",
            ],
        ),
        (
            &|e| algorithm_of(&e.group) == algo,
            [
                "this algorithm's runs elsewhere in the experiment",
                "this algorithm's runs elsewhere in the experiment (recorded: at least)",
                "this algorithm's runs elsewhere in the experiment (file times: at most)",
            ],
        ),
        (
            &|_| true,
            [
                "this experiment's runs in the ledger",
                "this experiment's runs in the ledger (recorded: at least)",
                "this experiment's runs in the ledger (file times: at most)",
            ],
        ),
    ];
    for (keep, sources) in tiers {
        if let Some((r, kind)) = rate(keep) {
            return (r, sources[kind as usize]);
        }
    }
    (exp.secs_per_step, "the experiment's stated default")
}

/// How a `run.json` timing bounds the run's cost, from its `wall_time_source`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Timing {
    /// The checkpoints' clock: every session, no pauses.
    Clock = 0,
    /// The old pipeline's sum, of the sessions that ran to the end only: at least.
    Recorded = 1,
    /// From `config.toml` to the last write of `metrics.jsonl`, pauses included: at most.
    FileTimes = 2,
}

impl Timing {
    fn of(source: &str) -> Timing {
        match source {
            source::RECORDED => Timing::Recorded,
            source::FILE_TIMES => Timing::FileTimes,
            _ => Timing::Clock,
        }
    }
}

/// The estimated core-seconds of a run.
pub fn estimate(exp: &Experiment, entries: &[Entry], run: &PlannedRun) -> f64 {
    secs_per_step(exp, entries, &run.group).0 * run.config.run.t_max as f64
}

/// What may be run now.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Budget {
    /// At most this many runs.
    pub max_runs: Option<usize>,
    /// Finish within this many seconds of wall time.
    pub seconds: Option<f64>,
    /// Runs at a time.
    pub jobs: usize,
    /// Threads of each run's update: a run's wall time is taken as its core-seconds over
    /// these (0 counts as 1). The ledger's core-seconds of runs on several threads
    /// include what the threads lose to each other, so this is close, not exact.
    pub threads: usize,
}

/// The runs to take, in the order to run them: seed by seed (every group's seed 0 first,
/// so the figure gets all algorithms early), each taken only if it fits. With a time
/// budget, runs are placed on the `jobs` workers as a list scheduler would (each on the
/// least-loaded one) and taken if that worker still finishes within the budget, each run
/// taking its cost (core-seconds) over the budget's threads.
pub fn take(runs: &[PlannedRun], costs: &[f64], budget: Budget) -> Vec<usize> {
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by_key(|&k| (runs[k].seed, k));
    let mut loads = vec![0.0f64; budget.jobs.max(1)];
    let mut taken = Vec::new();
    for k in order {
        if budget.max_runs.is_some_and(|m| taken.len() >= m) {
            break;
        }
        let (w, load) = loads
            .iter()
            .copied()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("a worker");
        let wall = costs[k] / budget.threads.max(1) as f64;
        if budget.seconds.is_some_and(|s| load + wall > s) {
            continue;
        }
        loads[w] = load + wall;
        taken.push(k);
    }
    taken
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::table::{find, Selection};
    use std::path::Path;

    #[test]
    fn budgets_take_seed_by_seed_what_fits() {
        let exp = find("pred-prey").unwrap();
        let sel = Selection {
            algos: Some(vec!["qmix".into(), "qmix-ovi".into()]),
            ..Selection::default()
        };
        let runs = exp.plan(&sel, &[0, 1, 2], Path::new("/w")).unwrap();
        // qmix seeds 0..3 are runs 0..3, qmix-ovi's 3..6.
        let all = take(
            &runs,
            &[1.0; 6],
            Budget {
                jobs: 1,
                ..Budget::default()
            },
        );
        assert_eq!(all, [0, 3, 1, 4, 2, 5]);
        let three = Budget {
            max_runs: Some(3),
            jobs: 2,
            ..Budget::default()
        };
        assert_eq!(take(&runs, &[1.0; 6], three), [0, 3, 1]);
        // Two workers, 2.5 s: each worker fits two 1-second runs but not a 3-second one.
        let timed = Budget {
            seconds: Some(2.5),
            jobs: 2,
            ..Budget::default()
        };
        assert_eq!(
            take(&runs, &[1.0, 1.0, 3.0, 1.0, 1.0, 1.0], timed),
            [0, 3, 1, 4]
        );
        let none = take(&runs, &[10.0; 6], timed);
        assert!(none.is_empty());
        // One worker on two threads, 2.4 s: a 3-core-second run takes 1.5 s of wall
        // time, so it fits beside one 1-core-second run (0.5 s) but not two; on one
        // thread it does not fit at all, and two 1-second runs take its place.
        let threaded = Budget {
            seconds: Some(2.4),
            jobs: 1,
            threads: 2,
            ..Budget::default()
        };
        assert_eq!(
            take(&runs, &[3.0, 1.0, 1.0, 1.0, 1.0, 1.0], threaded),
            [0, 3]
        );
        let one_thread = Budget {
            threads: 1,
            ..threaded
        };
        assert_eq!(
            take(&runs, &[3.0, 1.0, 1.0, 1.0, 1.0, 1.0], one_thread),
            [3, 1]
        );
    }

    #[test]
    fn estimates_use_the_ledgers_timings_before_the_stated_default() {
        let exp = find("pred-prey").unwrap();
        let entry = |group: &str, wall: Option<f64>| Entry {
            group: group.into(),
            seed: 0,
            dir: "/l".into(),
            info: Some(super::super::info::RunInfo {
                format: "ovi-run/1".into(),
                experiment: "pred-prey".into(),
                group: group.into(),
                seed: 0,
                git_commit: "unknown".into(),
                machine: super::super::info::Machine {
                    cpu: "x".into(),
                    cores: 2,
                },
                t_env: 1000,
                wall_s: wall,
                core_s: None,
                wall_time_source: "checkpoints".into(),
                env_steps_per_s: None,
                ovi_version: "0".into(),
            }),
        };
        assert_eq!(secs_per_step(exp, &[], "qmix").0, exp.secs_per_step);
        let l = [
            entry("qmix", Some(2.0)),
            entry("vdn", Some(4.0)),
            entry("qtran", None),
        ];
        assert_eq!(secs_per_step(exp, &l, "qmix").0, 2e-3);
        assert_eq!(secs_per_step(exp, &l, "qtran").0, 3e-3);
        // A group without runs takes its algorithm's runs in other groups (another map,
        // another grid point) before the experiment's other algorithms.
        let maps = [
            entry("3s_vs_5z/qmix", Some(2.0)),
            entry("3s_vs_5z/cw-qmix", Some(5.0)),
        ];
        assert_eq!(
            secs_per_step(exp, &maps, "5m_vs_6m/cw-qmix"),
            (5e-3, "this algorithm's runs elsewhere in the experiment")
        );
        assert_eq!(
            secs_per_step(exp, &maps, "5m_vs_6m/qmix-ovi"),
            (3.5e-3, "this experiment's runs in the ledger")
        );
        let grid = [entry("qmix-ovi@beta=0.1", Some(6.0))];
        assert_eq!(secs_per_step(exp, &grid, "qmix-ovi@beta=0.5").0, 6e-3);
        // A run on two threads: its cost is its core time, not its wall time.
        let mut two = entry("qmix", Some(2.0));
        two.info.as_mut().unwrap().core_s = Some(4.0);
        assert_eq!(secs_per_step(exp, &[two], "qmix").0, 4e-3);
        // File times include the pauses between sessions: a clocked entry of the group
        // is used before them, and alone they are labelled as an upper bound.
        let mut paused = entry("cw-qmix", Some(9.0));
        paused.info.as_mut().unwrap().wall_time_source = "file times".into();
        let mut clocked = entry("cw-qmix", Some(3.0));
        clocked.info.as_mut().unwrap().wall_time_source = "checkpoints".into();
        assert_eq!(
            secs_per_step(exp, &[paused.clone(), clocked], "cw-qmix"),
            (3e-3, "this algorithm's runs in the ledger")
        );
        assert_eq!(
            secs_per_step(exp, &[paused.clone(), entry("qmix", Some(1.0))], "cw-qmix"),
            (
                9e-3,
                "this algorithm's runs in the ledger (file times: at most)"
            )
        );
        // The old pipeline's `recorded` sum can miss sessions that did not run to the
        // end: used after the clock and before file times, and labelled a lower bound.
        let mut recorded = entry("cw-qmix", Some(5.0));
        recorded.info.as_mut().unwrap().wall_time_source = "recorded".into();
        assert_eq!(
            secs_per_step(exp, &[paused.clone(), recorded.clone()], "cw-qmix"),
            (
                5e-3,
                "this algorithm's runs in the ledger (recorded: at least)"
            )
        );
        let mut clocked = entry("cw-qmix", Some(3.0));
        clocked.info.as_mut().unwrap().wall_time_source = "checkpoints".into();
        assert_eq!(
            secs_per_step(exp, &[recorded.clone(), paused, clocked], "cw-qmix"),
            (3e-3, "this algorithm's runs in the ledger")
        );
        // At the experiment's tier, the clocked runs of other algorithms come first too.
        assert_eq!(
            secs_per_step(exp, &[recorded, entry("qmix", Some(1.0))], "vdn"),
            (1e-3, "this experiment's runs in the ledger")
        );
    }
}

//! The experiment pipeline: **plan** (an experiment's algorithms × seeds × grid points →
//! runs, each with its resolved config and run directory) → **execute** (`jobs` runs at a
//! time; finished runs skipped, partial ones resumed) → **collect** (every run's final
//! value and curve, and per group the median, mean and standard error over seeds, with
//! the failures). `ovi reproduce`, `ovi sweep --run local`, `ovi aggregate` and the
//! results [`ledger`] are all built on it; chapter 6 of `docs/` describes the commands.
//!
//! Errors here describe the problem (a key, a directory); the command line adds the names
//! of its flags.

pub mod collect;
pub mod execute;
pub mod grid;
pub mod keys;
pub mod ledger;
pub mod plan;
pub mod results;
pub mod table;

pub use collect::{collect, curve, read_metrics, Member};
pub use execute::{
    checkpoint_state, execute, failures, run_one, run_status, update_threads, Failure, Outcome,
    RunStatus,
};
pub use grid::{expand, grid_points, GridAxis, GridError, GridPoint};
pub use plan::{plan_groups, resolve, Group, PlanError, PlannedRun};
pub use results::{mean, median, std_error, CurvePoint, GroupResult, Results, RunResult};
pub use table::{Experiment, Figure, Metric, Print, Selection, EXPERIMENTS};

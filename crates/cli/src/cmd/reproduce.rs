//! `ovi reproduce`: the paper's experiments with one command each. Every subcommand only
//! turns its flags into an entry of the experiment table
//! ([`ovi_algo::experiment::EXPERIMENTS`]) and a selection of it; the rest — plan,
//! execute, collect, print, write `results.json` and the figure — is one pipeline
//! ([`crate::cmd::pipeline`]), with or without a results ledger (`--ledger`).

use crate::cmd::emit::Emit;
use crate::cmd::pipeline;
use crate::CliError;
use ovi_algo::experiment::keys;
use ovi_algo::experiment::table::{find, Experiment, Selection};
use std::path::{Path, PathBuf};

pub use ovi_algo::experiment::table::PAPER_ALGOS;

/// Arguments of `ovi reproduce`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which experiment.
    #[command(subcommand)]
    pub what: What,
}

/// Options shared by every experiment.
#[derive(Debug, Clone, clap::Args)]
pub struct Common {
    /// Seeds per algorithm (0, 1, …; default: the experiment's, 5).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub seeds: Option<u64>,
    /// Output (work) directory (default `runs/reproduce-<experiment>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Runs at a time (default: the number of cores, divided by `--threads`; with `--emit
    /// slurm`, the job array's limit of tasks at a time, default none).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Threads for each run's update (1 ..= 64), as `ovi train --threads`: the same
    /// update up to rounding, deterministic for a given count. A run's updates on two threads
    /// ran 1.8–1.9 times as fast as on one (`docs/07-performance.md`), for a little more
    /// core-time (tabular OVI stays on one).
    #[arg(long, default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..=64))]
    pub threads: u64,
    /// Extra config overrides for every run (`--set learner.lr=1e-3`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// No per-run progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// A results ledger (e.g. `docs/results`): run only the (algorithm, seed) pairs it
    /// lacks, add each finished run to it, and draw the figure from all it holds.
    #[arg(long, value_name = "DIR")]
    pub ledger: Option<PathBuf>,
    /// With `--ledger`: run at most this many of the missing runs.
    #[arg(long, requires = "ledger", value_parser = clap::value_parser!(u64).range(1..))]
    pub max_runs: Option<u64>,
    /// With `--ledger`: run only the missing runs estimated to finish within this wall
    /// time (`2h`, `90m`, `1h30m`, `600s`) at `--jobs` runs at a time, each taking its
    /// estimated core-seconds divided by `--threads`.
    #[arg(long, requires = "ledger", value_name = "DURATION")]
    pub time_budget: Option<String>,
    /// With `--ledger`: print what is there and what is missing, and run nothing.
    #[arg(long, requires = "ledger")]
    pub status: bool,
    /// Write job files for the runs instead of running them (repeatable): `slurm` writes
    /// `OUT/reproduce.sbatch`, a job array of one task per run (`--jobs` limits the tasks
    /// at a time); `commands` writes `OUT/commands.txt`, one `ovi train` per line. When
    /// the jobs have finished, the same command without `--emit` adds them to the ledger
    /// and draws the figure.
    #[arg(long, value_enum, conflicts_with = "status")]
    pub emit: Vec<Emit>,
    /// An extra `#SBATCH` option for `reproduce.sbatch` (repeatable):
    /// `--sbatch=--time=4:00:00`.
    #[arg(
        long = "sbatch",
        value_name = "OPTION",
        allow_hyphen_values = true,
        requires = "emit"
    )]
    pub sbatch: Vec<String>,
}

/// The experiments.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// The paper's matrix game (Table 1, Figure 3).
    MatrixGame {
        /// Shared options.
        #[command(flatten)]
        common: Common,
        /// A TOML file with `payoff = [[...], ...]` to play instead of the paper's game.
        #[arg(long)]
        payoff: Option<PathBuf>,
        /// Comma-separated algorithms (default: all).
        #[arg(long)]
        algos: Option<String>,
    },
    /// Predator–prey with mis-capture punishment (Figure 4).
    PredPrey {
        /// Shared options.
        #[command(flatten)]
        common: Common,
        /// Environment steps per run (default: the paper's 1M).
        #[arg(long)]
        steps: Option<u64>,
        /// Comma-separated algorithms (default: all).
        #[arg(long)]
        algos: Option<String>,
        /// The mis-capture punishment (default −2).
        #[arg(long, allow_negative_numbers = true)]
        punishment: Option<f64>,
    },
    /// SMAC-lite maps (Figure 5 style: test win rate against steps). Labelled SMAC-lite.
    Smaclite {
        /// Shared options.
        #[command(flatten)]
        common: Common,
        /// Comma-separated maps (default `5m_vs_6m,3s_vs_5z`).
        #[arg(long)]
        maps: Option<String>,
        /// Comma-separated algorithms (default `qmix,cw-qmix,qmix-ovi`).
        #[arg(long)]
        algos: Option<String>,
        /// Environment steps per run (default: the preset's 2M).
        #[arg(long)]
        steps: Option<u64>,
    },
    /// QMIX-OVI and QPLEX-OVI for β ∈ {0.01, 0.1, 0.3, 0.5, 0.7}.
    BetaAblation {
        /// Shared options.
        #[command(flatten)]
        common: Common,
        /// `matrix-game` (default) or `pred-prey`.
        #[arg(long, default_value = "matrix-game")]
        env: String,
        /// Environment steps per run (predator–prey; default the preset's).
        #[arg(long)]
        steps: Option<u64>,
        /// Comma-separated β values.
        #[arg(long)]
        betas: Option<String>,
    },
}

/// MAVEN, which the paper reports in its text: run by default after the comparison.
pub const MAVEN_ALGO: &str = "maven";

/// MAVEN with the learned hierarchical z policy: run only when asked for (`--algos`).
pub const MAVEN_HIER_ALGO: &str = "maven-hier";

fn list(s: &Option<String>) -> Option<Vec<String>> {
    s.as_ref()
        .map(|s| s.split(',').map(|a| a.trim().to_string()).collect())
}

fn steps(o: &mut Vec<String>, steps: Option<u64>) {
    if let Some(s) = steps {
        o.push(format!("{}={s}", keys::T_MAX));
    }
}

/// The table entry, the selection and the shared options of a subcommand.
pub fn selection(what: What) -> Result<(&'static Experiment, Selection, Common), CliError> {
    let entry = |name: &str| find(name).expect("the table has every subcommand's experiment");
    Ok(match what {
        What::MatrixGame {
            common,
            payoff,
            algos,
        } => {
            let mut overrides = common.set.clone();
            if let Some(p) = &payoff {
                overrides.push(payoff_override(p)?);
            }
            let sel = Selection {
                algos: list(&algos),
                overrides,
                ..Selection::default()
            };
            (entry("matrix-game"), sel, common)
        }
        What::PredPrey {
            common,
            steps: n,
            algos,
            punishment,
        } => {
            let mut overrides = common.set.clone();
            steps(&mut overrides, n);
            if let Some(p) = punishment {
                overrides.push(format!("{}={p}", keys::MIS_CAPTURE_PUNISHMENT));
            }
            let sel = Selection {
                algos: list(&algos),
                overrides,
                ..Selection::default()
            };
            (entry("pred-prey"), sel, common)
        }
        What::Smaclite {
            common,
            maps,
            algos,
            steps: n,
        } => {
            let mut overrides = common.set.clone();
            steps(&mut overrides, n);
            let sel = Selection {
                algos: list(&algos),
                maps: list(&maps),
                overrides,
                ..Selection::default()
            };
            (entry("smaclite"), sel, common)
        }
        What::BetaAblation {
            common,
            env,
            steps: n,
            betas,
        } => {
            let name = match env.as_str() {
                "matrix-game" | "matrix-ovi" => "beta-ablation-matrix-ovi",
                "pred-prey" => "beta-ablation-pred-prey",
                other => {
                    return Err(CliError::input(format!(
                        "--env: expected matrix-game or pred-prey, found `{other}`"
                    )))
                }
            };
            let betas = list(&betas)
                .map(|bs| {
                    bs.iter()
                        .map(|b| {
                            b.parse::<f64>().map(|v| v.to_string()).map_err(|_| {
                                CliError::input(format!("--betas: `{b}` is not a number"))
                            })
                        })
                        .collect::<Result<Vec<_>, _>>()
                })
                .transpose()?;
            let mut overrides = common.set.clone();
            steps(&mut overrides, n);
            let sel = Selection {
                grid_values: betas,
                overrides,
                ..Selection::default()
            };
            (entry(name), sel, common)
        }
    })
}

/// Runs `ovi reproduce`.
pub fn run(args: Args) -> Result<(), CliError> {
    let (exp, sel, common) = selection(args.what)?;
    pipeline::run(exp, &sel, &common)
}

/// `env.payoff=[[...]]` from a TOML file holding `payoff = [[...], ...]`.
fn payoff_override(path: &Path) -> Result<String, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| CliError::input(format!("{}: {e}", path.display())))?;
    if let Some(k) = table.keys().find(|k| *k != "payoff") {
        return Err(CliError::input(format!(
            "{}: unknown key `{k}` (expected only `payoff`)",
            path.display()
        )));
    }
    let payoff = table
        .get("payoff")
        .ok_or_else(|| CliError::input(format!("{}: missing key `payoff`", path.display())))?;
    Ok(format!("{}={payoff}", keys::PAYOFF))
}

/// The command line that wrote a results file, as a reader would type it: `ovi` and the
/// arguments, whatever path the binary was started from (`target/release/ovi`, a copy
/// named after its commit). The binary's commit is recorded beside it.
pub fn invocation() -> String {
    std::iter::once("ovi".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The machine the results were measured on.
pub fn machine() -> serde_json::Value {
    let m = ovi_algo::experiment::ledger::info::Machine::here();
    serde_json::json!({
        "cpu": m.cpu,
        "cores": m.cores,
        "os": std::env::consts::OS,
        "ovi_version": env!("CARGO_PKG_VERSION"),
    })
}

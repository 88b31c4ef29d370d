//! `ovi ledger`: the results ledger (finished runs committed under
//! `<ledger>/<experiment>/<algorithm>/seed<k>/`). `status` prints what is there and what
//! is missing per experiment, with the core-hours left; `add` imports a finished run
//! directory (one started by hand with `ovi train`), refusing an unfinished one; `table`
//! prints a Markdown row per run ([`crate::cmd::ledger_table`]).

use crate::CliError;
use ovi_algo::experiment::ledger::budget::{estimate, secs_per_step};
use ovi_algo::experiment::ledger::summary::Columns;
use ovi_algo::experiment::ledger::{Entry, Ledger, LedgerError, LedgerState};
use ovi_algo::experiment::table::{find, Experiment, Selection, EXPERIMENTS};
use std::path::PathBuf;

/// Arguments of `ovi ledger`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub what: What,
}

/// The ledger's subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// What the ledger holds and lacks, per experiment, with the core-hours left.
    Status {
        /// The ledger directory.
        #[arg(default_value = "docs/results")]
        dir: PathBuf,
        /// Only this experiment (default: every experiment of `ovi reproduce`).
        #[arg(long)]
        experiment: Option<String>,
        /// Seeds wanted per algorithm (default: the experiment's).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        seeds: Option<u64>,
        /// Overrides the runs were made with (`--set run.t_max=…`).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Every run of an experiment as a row of a Markdown table: steps, first and last
    /// tests, the mean and range of the last ones, when each threshold was first reached,
    /// commit and times.
    Table {
        /// The ledger directory.
        #[arg(default_value = "docs/results")]
        dir: PathBuf,
        /// The experiment.
        #[arg(long)]
        experiment: String,
        /// The metric (default: the experiment's).
        #[arg(long)]
        metric: Option<String>,
        /// How many of the last tests to average.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
        last: u64,
        /// Report the first step whose test reaches each of these values (`20,30,35`).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        thresholds: Vec<f64>,
        /// Other metrics of the last test to report (`test_captures_mean,...`).
        #[arg(long, value_delimiter = ',')]
        extra: Vec<String>,
        /// Overrides the runs were made with (`--set run.t_max=…`).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Add a finished run directory to the ledger.
    Add {
        /// The run directory (with `config.toml`, `metrics.jsonl`, `checkpoint/`).
        run: PathBuf,
        /// The experiment (`pred-prey`, `smaclite`, `matrix-game`, …).
        #[arg(long)]
        experiment: String,
        /// The algorithm (`qmix-ovi`; SMAC-lite: `3m/qmix-ovi`; β ablation:
        /// `qmix-ovi@beta=0.1`).
        #[arg(long)]
        algo: String,
        /// The seed.
        #[arg(long)]
        seed: u64,
        /// The ledger directory.
        #[arg(long, default_value = "docs/results")]
        ledger: PathBuf,
        /// Overrides the run was made with (`--set run.t_max=…`).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
}

/// Runs `ovi ledger`.
pub fn run(args: Args) -> Result<(), CliError> {
    match args.what {
        What::Status {
            dir,
            experiment,
            seeds,
            set,
        } => {
            let exps: Vec<&Experiment> = match &experiment {
                Some(name) => vec![experiment_named(name)?],
                None => EXPERIMENTS.iter().collect(),
            };
            let ledger = Ledger::new(&dir);
            let sel = Selection {
                overrides: set,
                ..Selection::default()
            };
            if dir.is_dir() {
                println!("ledger {}", dir.display());
            } else {
                // A mistyped path would otherwise look like an empty ledger.
                println!(
                    "ledger {} (no such directory yet: every run is missing)",
                    dir.display()
                );
            }
            for exp in exps {
                let seeds: Vec<u64> = (0..seeds.unwrap_or(exp.seeds)).collect();
                let state = ledger
                    .state(exp, &sel, &seeds, &PathBuf::from("."))
                    .map_err(crate::cmd::pipeline::plan_error)?;
                let entries = ledger.entries(exp.name).map_err(ledger_error)?;
                print_status(exp, &state, &entries);
            }
            Ok(())
        }
        What::Table {
            dir,
            experiment,
            metric,
            last,
            thresholds,
            extra,
            set,
        } => {
            let exp = experiment_named(&experiment)?;
            if !dir.is_dir() {
                return Err(CliError::input(format!(
                    "{}: no such ledger directory",
                    dir.display()
                )));
            }
            let sel = Selection {
                overrides: set,
                ..Selection::default()
            };
            let seeds: Vec<u64> = (0..exp.seeds).collect();
            let state = Ledger::new(&dir)
                .state(exp, &sel, &seeds, &PathBuf::from("."))
                .map_err(crate::cmd::pipeline::plan_error)?;
            let cols = Columns {
                metric: metric.unwrap_or_else(|| exp.metric.key.to_string()),
                last: last as usize,
                thresholds,
                extras: extra,
            };
            print!("{}", crate::cmd::ledger_table::table(&state, &cols)?);
            // Entries that are not the experiment's runs are not in the table; say so
            // where it does not mix into the Markdown.
            for m in &state.mismatched {
                eprintln!(
                    "ovi: not in the table: {}: {}",
                    m.entry.dir.display(),
                    m.problem
                );
            }
            Ok(())
        }
        What::Add {
            run,
            experiment,
            algo,
            seed,
            ledger,
            set,
        } => {
            let exp = experiment_named(&experiment)?;
            let at = Ledger::new(&ledger)
                .add(exp, &algo, seed, &run, &set)
                .map_err(|e| match e {
                    LedgerError::UnknownGroup { .. } => CliError::input(format!("--algo: {e}")),
                    LedgerError::Exists(_) => {
                        CliError::input(format!("{e} (remove the entry to replace it)"))
                    }
                    other => ledger_error(other),
                })?;
            eprintln!("ovi: added {}", at.display());
            Ok(())
        }
    }
}

fn ledger_error(e: LedgerError) -> CliError {
    match e {
        LedgerError::Io { .. } => CliError::Other(anyhow::Error::new(e)),
        other => CliError::input(other),
    }
}

fn experiment_named(name: &str) -> Result<&'static Experiment, CliError> {
    find(name).ok_or_else(|| {
        CliError::input(format!(
            "--experiment: unknown experiment `{name}` (one of {})",
            EXPERIMENTS
                .iter()
                .map(|e| e.name)
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })
}

/// Prints one experiment's part of the ledger: per group the seeds present and missing
/// and the estimated core-hours of the missing ones; the entries that do not match.
pub fn print_status(exp: &Experiment, state: &LedgerState, entries: &[Entry]) {
    let hours: f64 = state
        .missing
        .iter()
        .map(|r| estimate(exp, entries, r))
        .fold(0.0, |a, b| a + b)
        / 3600.0;
    println!(
        "\n{}: {} of {} runs present, {} missing, ~{} core-hours left",
        exp.name,
        state.wanted.len() - state.missing.len(),
        state.wanted.len(),
        state.missing.len(),
        hours_text(hours)
    );
    let mut groups: Vec<&str> = Vec::new();
    for r in &state.wanted {
        if !groups.contains(&r.group.as_str()) {
            groups.push(&r.group);
        }
    }
    let seeds = |it: &mut dyn Iterator<Item = u64>| {
        let v: Vec<String> = it.map(|s| s.to_string()).collect();
        if v.is_empty() {
            "-".to_string()
        } else {
            v.join(",")
        }
    };
    println!(
        "  {:<28} {:<16} {:<16} {:>10}  cost from",
        "algorithm", "present", "missing", "core-h"
    );
    for g in groups {
        let present = seeds(
            &mut state
                .present
                .iter()
                .filter(|e| e.group == g)
                .map(|e| e.seed),
        );
        let missing_runs: Vec<_> = state.missing.iter().filter(|r| r.group == g).collect();
        let missing = seeds(&mut missing_runs.iter().map(|r| r.seed));
        let h: f64 = missing_runs
            .iter()
            .map(|r| estimate(exp, entries, r))
            .fold(0.0, |a, b| a + b)
            / 3600.0;
        let (_, source) = secs_per_step(exp, entries, g);
        println!(
            "  {g:<28} {present:<16} {missing:<16} {:>10}  {source}",
            hours_text(h)
        );
    }
    let wanted = |e: &Entry| {
        state
            .wanted
            .iter()
            .any(|r| r.group == e.group && r.seed == e.seed)
    };
    for e in state.present.iter().filter(|e| !wanted(e)) {
        println!("  also present: {}/seed{}", e.group, e.seed);
    }
    for m in &state.mismatched {
        println!("  MISMATCH {}: {}", m.entry.dir.display(), m.problem);
    }
}

/// Hours with the digits that matter (`12.5`, `0.031`).
fn hours_text(h: f64) -> String {
    if h >= 0.1 {
        format!("{h:.1}")
    } else {
        format!("{h:.3}")
    }
}

/// A wall-time budget in seconds from `2h`, `90m`, `1h30m`, `600s` or a bare number of
/// seconds.
pub fn time_budget(text: &str) -> Result<f64, CliError> {
    let bad = || {
        CliError::input(format!(
            "--time-budget: `{text}` is not a duration (e.g. 2h, 90m, 1h30m, 600s)"
        ))
    };
    let t = text.trim();
    if let Ok(s) = t.parse::<f64>() {
        return (s > 0.0 && s.is_finite()).then_some(s).ok_or_else(bad);
    }
    let (mut total, mut num) = (0.0, String::new());
    for c in t.chars() {
        if c.is_ascii_digit() || c == '.' {
            num.push(c);
            continue;
        }
        let unit = match c {
            'h' => 3600.0,
            'm' => 60.0,
            's' => 1.0,
            _ => return Err(bad()),
        };
        let v: f64 = num.parse().map_err(|_| bad())?;
        total += v * unit;
        num.clear();
    }
    if !num.is_empty() || total <= 0.0 {
        return Err(bad());
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    #[test]
    fn durations_parse_in_hours_minutes_and_seconds() {
        for (t, s) in [
            ("2h", 7200.0),
            ("90m", 5400.0),
            ("1h30m", 5400.0),
            ("600s", 600.0),
            ("45", 45.0),
        ] {
            assert_eq!(super::time_budget(t).unwrap(), s, "{t}");
        }
        for t in ["", "2x", "h", "1h30", "0s", "-1"] {
            assert!(super::time_budget(t).is_err(), "{t}");
        }
    }
}

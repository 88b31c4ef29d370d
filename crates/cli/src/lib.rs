//! The `ovi` command line.
//!
//! Every subcommand lives in its own module under [`cmd`]; this file only parses the
//! command line and maps errors to exit codes: **2** for bad user input (a config key, a
//! tensor file, a flag), **1** for anything else. Errors are printed to stderr.

use clap::{Parser, Subcommand};
use std::ffi::OsString;

pub mod cmd;
pub mod error;
pub mod plot;

pub use error::CliError;

/// `ovi`: Optimistic Value Instructors and the value-decomposition baselines.
#[derive(Debug, Parser)]
#[command(name = "ovi", version, about, propagate_version = true)]
pub struct Cli {
    /// The subcommand to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands of `ovi`.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a learner into a run directory (or resume one).
    Train(cmd::train::Args),
    /// Measure the training loop's speed (steps and updates per second) and memory.
    BenchTrain(cmd::bench_train::Args),
    /// Greedy evaluation of a run's last checkpoint, as JSON (matrix games: learned tables).
    Eval(cmd::eval::Args),
    /// Reproduce the paper's experiments (matrix game, predator-prey, SMAC-lite, beta ablation), optionally into a results ledger.
    Reproduce(cmd::reproduce::Args),
    /// The results ledger: what it holds and lacks (`status`), import a finished run (`add`), a row per run (`table`).
    Ledger(cmd::ledger::Args),
    /// Expand a grid of configs × seeds into run directories; run them here or emit Slurm
    /// / command-list job files.
    Sweep(cmd::sweep::Args),
    /// Summarise a sweep: median and standard error per grid point, summary.json, figure.
    Aggregate(cmd::aggregate::Args),
    /// Redraw figures from run directories or reproduce outputs.
    Plot(cmd::plot_cmd::Args),
    /// List the built-in presets, or print one.
    Presets(cmd::presets::Args),
    /// Dump a module's forward value and every gradient for comparison with PyTorch.
    Grads(cmd::grads::Args),
    /// A run's loss terms at its last checkpoint and each term's gradient norm on each
    /// network.
    Inspect(cmd::inspect::Args),
    /// Run an environment with a scripted or random policy and print return statistics.
    Rollout(cmd::rollout::Args),
    /// Draw one SMAC-lite episode as an animated SVG or an HTML page with a slider.
    Render(cmd::render::Args),
}

/// Parses `args` (including the program name), runs the command and returns the exit code.
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    let result = match cli.command {
        Command::Train(a) => cmd::train::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::BenchTrain(a) => cmd::bench_train::run(a),
        Command::Presets(a) => cmd::presets::run(a),
        Command::Reproduce(a) => cmd::reproduce::run(a),
        Command::Sweep(a) => cmd::sweep::run(a),
        Command::Ledger(a) => cmd::ledger::run(a),
        Command::Aggregate(a) => cmd::aggregate::run(a),
        Command::Plot(a) => cmd::plot_cmd::run(a),
        Command::Grads(a) => cmd::grads::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Rollout(a) => cmd::rollout::run(a),
        Command::Render(a) => cmd::render::run(a),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("ovi: error: {}", elide_message(&e.to_string()));
            e.exit_code()
        }
    }
}

/// The longest line of an error message, in characters; longer ones (a value quoted from a
/// huge file) are cut with a count of what was left out.
pub const MAX_LINE: usize = 1000;
/// The most lines an error message prints.
pub const MAX_LINES: usize = 200;

/// `msg` with every line cut to [`MAX_LINE`] characters and at most [`MAX_LINES`] lines.
pub fn elide_message(msg: &str) -> String {
    let lines: Vec<&str> = msg.lines().collect();
    let mut out: Vec<String> = lines
        .iter()
        .take(MAX_LINES)
        .map(|l| ovi_algo::run::config_diff::elide(l, MAX_LINE))
        .collect();
    if lines.len() > MAX_LINES {
        out.push(format!("… ({} more lines)", lines.len() - MAX_LINES));
    }
    out.join("\n")
}

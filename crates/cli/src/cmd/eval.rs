//! `ovi eval DIR`: greedy test episodes from a run's last checkpoint, as JSON; for matrix
//! games also the learned tables in the layout of the paper's Table 1.

use crate::cmd::train::run_error;
use crate::CliError;
use ovi_algo::eval::{evaluate, matrix_tables};
use ovi_algo::run::{load_checkpoint, read_run_config, AnyLearner};
use ovi_envs::EnvConfig;
use std::path::PathBuf;

/// Arguments of `ovi eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run directory.
    pub dir: PathBuf,
    /// Number of greedy episodes (1 ..= 1000000).
    #[arg(long, default_value_t = 32,
          value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub episodes: u32,
    /// Seed of the test episodes' environments.
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
}

/// Runs `ovi eval`.
pub fn run(args: Args) -> Result<(), CliError> {
    let cfg = read_run_config(&args.dir).map_err(run_error)?;
    let mut env = cfg.env.build().map_err(CliError::input)?;
    let mut learner = AnyLearner::new(&cfg.learner, env.spec(), cfg.seed);
    let (state, _) = load_checkpoint(&args.dir, &mut learner).map_err(run_error)?;
    let summary = evaluate(
        &learner,
        env.as_mut(),
        &cfg.env,
        args.episodes as usize,
        args.seed,
    )
    .map_err(|e| CliError::Other(e.into()))?;
    let mut out = serde_json::json!({
        "run": args.dir.display().to_string(),
        "algo": cfg.learner.algo.name(),
        "t_env": state.t_env,
        "eval": summary,
    });
    if let EnvConfig::Matrix(m) = &cfg.env {
        let payoff = m.validated_payoff().map_err(CliError::input)?;
        let tables = matrix_tables(&learner, env.as_mut(), &|a| payoff.get(a));
        eprint!("{}", format_tables(&tables, env.spec().n_actions));
        out["tables"] = serde_json::to_value(&tables).expect("json");
    }
    println!("{}", serde_json::to_string_pretty(&out).expect("json"));
    Ok(())
}

/// The tables as text, Table 1 style (two-agent games as matrices, larger ones as lists).
pub fn format_tables(t: &ovi_algo::eval::MatrixTables, na: usize) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let n = t.utilities.len();
    let two = n == 2;
    let mut grid = |title: &str, vals: &[f64]| {
        let _ = writeln!(s, "{title}:");
        if two {
            for (r, row) in vals.chunks(na).enumerate() {
                let cells: Vec<String> = row.iter().map(|v| format!("{v:8.2}")).collect();
                let _ = writeln!(s, "  a{} {}", r + 1, cells.join(" "));
            }
        } else {
            for (a, v) in t.joint_actions.iter().zip(vals) {
                let _ = writeln!(s, "  {a:?} {v:8.2}");
            }
        }
    };
    grid("payoff", &t.payoff);
    if let Some(q) = &t.q_tot {
        grid("Q_tot", q);
    }
    if let Some(q) = &t.q_jt {
        grid("Q_jt", q);
    }
    for (i, u) in t.utilities.iter().enumerate() {
        let cells: Vec<String> = u.iter().map(|v| format!("{v:8.2}")).collect();
        let _ = writeln!(s, "Q_{} utilities: {}", i + 1, cells.join(" "));
    }
    if let Some(inst) = &t.instructors {
        for (i, u) in inst.iter().enumerate() {
            let cells: Vec<String> = u.iter().map(|v| format!("{v:8.2}")).collect();
            let _ = writeln!(s, "Q_I^{} instructor: {}", i + 1, cells.join(" "));
        }
    }
    let g: Vec<String> = t.greedy.iter().map(|a| format!("a{}", a + 1)).collect();
    let _ = writeln!(s, "greedy joint action: ({})", g.join(", "));
    s
}

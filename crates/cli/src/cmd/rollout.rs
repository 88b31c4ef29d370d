//! `ovi rollout`: run an environment with a fixed policy and print return statistics.
//!
//! ```text
//! ovi rollout --env pred-prey --policy random --episodes 100 --seed 0
//! ovi rollout --env my-game.toml --episodes 1000
//! ovi rollout --env smaclite-3m --policy focus-fire --episodes 100
//! ```
//!
//! `--env` is a preset name (`matrix-ovi`, `matrix-qtran`, `pred-prey`, `smaclite-<map>`)
//! or the path of a TOML file with one `[env]` table. The result is one JSON object on
//! stdout: the environment's sizes, mean and standard error of the return, mean episode
//! length, for predator–prey the mean numbers of captures and mis-captures (lone catches
//! punished by the mis-capture reward), and for SMAC-lite the win rate.

use ovi_envs::{
    rollout, EnvConfig, FocusFirePolicy, KindStats, Policy, RandomPolicy, RolloutSummary,
};
use serde::Serialize;

use crate::CliError;

/// The policies `ovi rollout` can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyKind {
    /// Uniform over each agent's available actions, seeded by `--seed`.
    Random,
    /// SMAC-lite only: attack the weakest enemy in range, else walk towards the enemies.
    FocusFire,
}

impl PolicyKind {
    /// The name used on the command line and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Random => "random",
            PolicyKind::FocusFire => "focus-fire",
        }
    }

    /// Builds the policy for `config`; `seed` is the rollout's `--seed`.
    ///
    /// # Errors
    /// [`CliError::Input`] for `focus-fire` on an environment other than SMAC-lite.
    pub fn build(self, config: &EnvConfig, seed: u64) -> Result<Box<dyn Policy>, CliError> {
        Ok(match (self, config) {
            (PolicyKind::Random, _) => Box::new(RandomPolicy::new(seed ^ POLICY_SEED_SALT)),
            (PolicyKind::FocusFire, EnvConfig::Smaclite(c)) => Box::new(FocusFirePolicy::new(
                c.map_spec().map_err(CliError::input)?,
            )),
            (PolicyKind::FocusFire, other) => {
                return Err(CliError::input(format!(
                    "--policy focus-fire: only for SMAC-lite envs (kind = \"smaclite\"), found kind = {:?}",
                    other.kind()
                )))
            }
        })
    }
}

/// Arguments of `ovi rollout`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Environment: a preset name (matrix-ovi, matrix-qtran, pred-prey, smaclite-3m, …)
    /// or a TOML file with an `[env]` table.
    #[arg(long)]
    pub env: String,
    /// The policy to run.
    #[arg(long, value_enum, default_value_t = PolicyKind::Random)]
    pub policy: PolicyKind,
    /// Number of episodes (at least 1).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seed of the environment episodes and of the policy.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The JSON object printed by `ovi rollout`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The `--env` argument as given.
    pub env: String,
    /// The environment's `kind` (`matrix`, `pred_prey` or `smaclite`).
    pub kind: &'static str,
    /// The policy run.
    pub policy: &'static str,
    /// The `--seed` argument.
    pub seed: u64,
    /// Number of episodes run.
    pub episodes: usize,
    /// Number of agents.
    pub n_agents: usize,
    /// Number of actions per agent.
    pub n_actions: usize,
    /// Length of one agent's observation.
    pub obs_dim: usize,
    /// Length of the global state.
    pub state_dim: usize,
    /// Maximum number of steps per episode.
    pub episode_limit: usize,
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// Standard error of the mean return (`null` for a single episode).
    pub return_stderr: Option<f64>,
    /// Largest return seen.
    pub return_max: f64,
    /// Mean episode length in steps.
    pub episode_length_mean: f64,
    /// Fraction of episodes cut by the time limit.
    pub truncated_fraction: f64,
    /// The environment's own statistics (captures, win rate).
    #[serde(flatten)]
    pub env_stats: KindStats,
}

/// The policy's seed, kept apart from the episode seeds derived from the same `--seed`.
const POLICY_SEED_SALT: u64 = 0x706f_6c69_6379; // "policy"

/// Runs the rollout described by `args` and returns its statistics.
///
/// # Errors
/// [`CliError::Input`] (exit status 2) for an unknown preset, an unreadable or invalid env
/// config (the message names the key), `--episodes 0`, or `--policy focus-fire` on an env
/// other than SMAC-lite.
pub fn report(args: &Args) -> Result<Report, CliError> {
    if args.episodes == 0 {
        return Err(CliError::input("--episodes: expected at least 1, found 0"));
    }
    let config = EnvConfig::resolve(&args.env).map_err(CliError::input)?;
    let mut env = config.build().map_err(CliError::input)?;
    let mut policy = args.policy.build(&config, args.seed)?;
    let summary: RolloutSummary = rollout(env.as_mut(), policy.as_mut(), args.episodes, args.seed)
        .map_err(|e| CliError::Other(anyhow::anyhow!("rollout failed: {e}")))?;
    let spec = env.spec();
    Ok(Report {
        env: args.env.clone(),
        kind: config.kind(),
        policy: args.policy.name(),
        seed: args.seed,
        episodes: summary.episodes,
        n_agents: spec.n_agents,
        n_actions: spec.n_actions,
        obs_dim: spec.obs_dim,
        state_dim: spec.state_dim,
        episode_limit: spec.episode_limit,
        return_mean: summary.return_mean,
        return_stderr: summary.return_stderr,
        return_max: summary.return_max,
        episode_length_mean: summary.episode_length_mean,
        truncated_fraction: summary.truncated_fraction,
        env_stats: KindStats::of(&config, &summary.finals),
    })
}

/// Runs `ovi rollout`: prints the [`Report`] as JSON on stdout.
///
/// # Errors
/// As [`report`].
pub fn run(args: Args) -> Result<(), CliError> {
    let report = report(&args)?;
    let json = serde_json::to_string_pretty(&report)
        .map_err(|e| CliError::Other(anyhow::anyhow!("cannot serialise the report: {e}")))?;
    println!("{json}");
    Ok(())
}

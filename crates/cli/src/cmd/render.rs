//! `ovi render`: draw one SMAC-lite episode as an animated SVG or a self-contained HTML page.
//!
//! ```text
//! ovi render --env smaclite-3s_vs_5z --policy focus-fire --seed 0 --out replay.svg
//! ovi render --env smaclite-3m --policy random --seed 3 --out replay.html
//! ovi render --checkpoint runs/3m-qmix --seed 0 --out greedy.svg
//! ```
//!
//! The episode is the first one `ovi rollout` would run with the same `--env`, `--policy`
//! and `--seed`. With `--checkpoint` (a run directory of `ovi train`) the run's learner acts
//! greedily on the run's environment. Units are discs coloured by team (agents blue,
//! enemies red) with a health bar (green) and a shield bar (cyan); a line marks each attack
//! fired during a step. An `.svg` output animates with SMIL (`<animate>`, one frame per
//! step); an `.html` output holds one inline SVG frame per step and a slider. A JSON summary
//! of the episode goes to stdout. Replays show SMAC-lite, never SMAC.

use std::path::{Path, PathBuf};

use ndarray::Array2;
use ovi_algo::batch::{agent_inputs, argmax_masked};
use ovi_algo::run::{load_checkpoint, read_run_config, AnyLearner};
use ovi_algo::runner::Actor;
use ovi_envs::smaclite::{replay::Replay, SmacLite};
use ovi_envs::{episode_seed, Env, EnvConfig, EnvSpec, Policy};
use ovi_tape::{Mat, Real};
use serde::Serialize;

use crate::cmd::rollout::PolicyKind;
use crate::cmd::train::run_error;
use crate::CliError;

/// Arguments of `ovi render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A SMAC-lite environment: a `smaclite-<map>` preset or a TOML file with an `[env]`
    /// table of `kind = "smaclite"`. Optional with `--checkpoint` (the run's env is used).
    #[arg(long)]
    pub env: Option<String>,
    /// A run directory of `ovi train`: its learner acts greedily.
    #[arg(long, conflicts_with = "policy")]
    pub checkpoint: Option<PathBuf>,
    /// The scripted policy to run (default random).
    #[arg(long, value_enum)]
    pub policy: Option<PolicyKind>,
    /// Seed of the episode (and of the random policy), as in `ovi rollout`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file: `.svg` (animated) or `.html` (frames and a slider).
    #[arg(long)]
    pub out: PathBuf,
    /// Seconds of animation per environment step.
    #[arg(long, default_value_t = 0.25)]
    pub step_seconds: f64,
}

/// The JSON summary printed by `ovi render`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The map.
    pub map: String,
    /// `random`, `focus-fire` or `greedy learner (<run dir>)`.
    pub policy: String,
    /// The `--seed` argument.
    pub seed: u64,
    /// Steps in the episode.
    pub steps: usize,
    /// Whether the agents won.
    pub battle_won: bool,
    /// The episode's return.
    #[serde(rename = "return")]
    pub return_: f64,
    /// The file written.
    pub out: String,
}

/// A run's learner acting greedily over the available actions (as in its test episodes).
struct GreedyLearner<'a> {
    actor: Box<dyn Actor + 'a>,
    spec: EnvSpec,
    last: Option<Vec<usize>>,
    obs: Vec<f32>,
    avail: Vec<bool>,
}

impl Policy for GreedyLearner<'_> {
    fn act(&mut self, env: &dyn Env, actions: &mut [usize]) {
        let (n, na, od) = (self.spec.n_agents, self.spec.n_actions, self.spec.obs_dim);
        if self.last.is_none() {
            self.actor.reset(n);
        }
        env.all_obs_into(&mut self.obs);
        env.all_avail_actions_into(&mut self.avail);
        let obs = Mat::from_shape_fn((n, od), |(i, j)| self.obs[i * od + j] as Real);
        let inputs = agent_inputs(&obs, self.last.as_deref(), self.spec);
        let q = self.actor.utilities(&inputs);
        let avail = Array2::from_shape_fn((n, na), |(i, j)| self.avail[i * na + j]);
        let greedy = argmax_masked(&q, &avail);
        actions.copy_from_slice(&greedy);
        self.last = Some(greedy);
    }
}

fn smaclite_env(config: &EnvConfig, what: &str) -> Result<SmacLite, CliError> {
    match config {
        EnvConfig::Smaclite(c) => c.build().map_err(CliError::input),
        other => Err(CliError::input(format!(
            "{what}: render draws SMAC-lite battles only (kind = \"smaclite\"), found kind = {:?}",
            other.kind()
        ))),
    }
}

/// Records the episode described by `args` and writes the replay file.
///
/// # Errors
/// [`CliError::Input`] (exit 2) for a non-SMAC-lite or unknown env, an `--out` that is
/// neither `.svg` nor `.html`, a bad `--step-seconds`, an unreadable run directory, or an
/// `--env` that differs from the run's; [`CliError::Other`] if the file cannot be written.
pub fn render(args: &Args) -> Result<Summary, CliError> {
    let html = match args.out.extension().and_then(|e| e.to_str()) {
        Some("svg") => false,
        Some("html" | "htm") => true,
        _ => {
            return Err(CliError::input(format!(
                "--out: expected a file ending in .svg or .html, found {}",
                args.out.display()
            )))
        }
    };
    if !(args.step_seconds.is_finite() && args.step_seconds > 0.0) {
        return Err(CliError::input(format!(
            "--step-seconds: expected a positive number, found {}",
            args.step_seconds
        )));
    }
    let given = match &args.env {
        Some(name) => Some(EnvConfig::resolve(name).map_err(CliError::input)?),
        None => None,
    };
    let record = |env: &mut SmacLite, policy: &mut dyn Policy| {
        Replay::record(env, policy, episode_seed(args.seed, 0))
            .map_err(|e| CliError::Other(anyhow::anyhow!("render: the policy failed: {e}")))
    };
    let (mut replay, policy_name) = if let Some(dir) = &args.checkpoint {
        if !dir.join("config.toml").is_file() {
            return Err(CliError::input(format!(
                "--checkpoint: {} is not a run directory of `ovi train` (no config.toml)",
                dir.display()
            )));
        }
        let cfg = read_run_config(dir).map_err(run_error)?;
        if given.as_ref().is_some_and(|g| *g != cfg.env) {
            return Err(CliError::input(format!(
                "--env: differs from the env of the run in {} (omit --env to use the run's)",
                dir.display()
            )));
        }
        let mut env = smaclite_env(&cfg.env, "--checkpoint")?;
        let mut learner = AnyLearner::new(&cfg.learner, env.spec(), cfg.seed);
        load_checkpoint(dir, &mut learner).map_err(run_error)?;
        let spec = env.spec();
        let mut policy = GreedyLearner {
            actor: learner.actor(),
            spec,
            last: None,
            obs: vec![0.0; spec.n_agents * spec.obs_dim],
            avail: vec![false; spec.n_agents * spec.n_actions],
        };
        let name = format!("greedy {} ({})", cfg.learner.algo.name(), dir.display());
        (record(&mut env, &mut policy)?, name)
    } else {
        let Some(config) = given else {
            return Err(CliError::input(
                "--env: required unless --checkpoint is given",
            ));
        };
        let mut env = smaclite_env(&config, "--env")?;
        let kind = args.policy.unwrap_or(PolicyKind::Random);
        let mut policy = kind.build(&config, args.seed)?;
        (record(&mut env, policy.as_mut())?, kind.name().to_string())
    };
    replay.title = replay.default_title(&format!("{policy_name} · seed {}", args.seed));
    let text = if html {
        replay.to_html(args.step_seconds)
    } else {
        replay.to_svg(args.step_seconds)
    };
    write_atomic(&args.out, &text)?;
    Ok(Summary {
        map: replay.map().to_string(),
        policy: policy_name,
        seed: args.seed,
        steps: replay.steps(),
        battle_won: replay.battle_won(),
        return_: replay.episode_return(),
        out: args.out.display().to_string(),
    })
}

fn write_atomic(path: &Path, text: &str) -> Result<(), CliError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| CliError::Other(anyhow::anyhow!("cannot write {}: {e}", path.display())))
}

/// Runs `ovi render`: writes the replay and prints the [`Summary`] as JSON.
///
/// # Errors
/// As [`render`].
pub fn run(args: Args) -> Result<(), CliError> {
    let summary = render(&args)?;
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| CliError::Other(anyhow::anyhow!("cannot serialise the summary: {e}")))?;
    println!("{json}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::main_with_args;

    fn args(env: &str, policy: PolicyKind, out: &Path) -> Args {
        Args {
            env: Some(env.to_string()),
            checkpoint: None,
            policy: Some(policy),
            seed: 0,
            out: out.to_path_buf(),
            step_seconds: 0.25,
        }
    }

    #[test]
    fn an_svg_replay_animates_every_unit_and_every_attack() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("3m.svg");
        let s = render(&args("smaclite-3m", PolicyKind::FocusFire, &out)).unwrap();
        assert!(s.battle_won && s.steps == 19 && (s.return_ - 20.0).abs() < 1e-9);
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
        assert_eq!(text.matches("<animateTransform").count(), 6, "one per unit");
        assert!(text.matches("<line").count() >= 8, "attack lines");
        assert!(text.contains("SMAC-lite 3m"));
    }

    #[test]
    fn an_html_replay_holds_one_frame_per_step_and_a_slider() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("r.html");
        let s = render(&args("smaclite-3s_vs_5z", PolicyKind::Random, &out)).unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        assert_eq!(text.matches(r#"<g class="frame""#).count(), s.steps + 1);
        assert!(text.contains(r#"type="range""#));
    }

    #[test]
    fn bad_render_input_exits_with_status_2() {
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("x.svg");
        let code = |extra: &[&str]| {
            let mut argv = vec!["ovi", "render"];
            argv.extend_from_slice(extra);
            main_with_args(argv)
        };
        let svg = svg.to_str().unwrap();
        assert_eq!(code(&["--env", "pred-prey", "--out", svg]), 2);
        assert_eq!(code(&["--env", "smaclite-3m", "--out", "x.png"]), 2);
        assert_eq!(code(&["--out", svg]), 2);
        assert_eq!(code(&["--checkpoint", "/no/such/run", "--out", svg]), 2);
        assert_eq!(
            code(&[
                "--env",
                "smaclite-3m",
                "--policy",
                "focus-fire",
                "--out",
                svg
            ]),
            0
        );
    }

    #[test]
    fn a_checkpoint_renders_its_learner_greedily_on_the_runs_env() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("run.toml");
        std::fs::write(
            &cfg,
            "seed = 0\n[env]\nkind = \"smaclite\"\nmap = \"3m\"\n[learner]\nalgo = \"vdn\"\n\
             [run]\nt_max = 100\ntest_interval = 100\ntest_episodes = 1\ncheckpoint_interval = 100\n",
        )
        .unwrap();
        let run = dir.path().join("run");
        let (cfg, run_s) = (cfg.to_str().unwrap(), run.to_str().unwrap());
        assert_eq!(
            main_with_args(["ovi", "train", "--config", cfg, "--out", run_s, "--quiet"]),
            0
        );
        let out = dir.path().join("greedy.svg");
        let a = Args {
            env: None,
            checkpoint: Some(run.clone()),
            policy: None,
            seed: 1,
            out: out.clone(),
            step_seconds: 0.5,
        };
        let s = render(&a).unwrap();
        assert_eq!(s.map, "3m");
        assert!(s.policy.starts_with("greedy vdn"));
        assert!(out.is_file());
        let other = Args {
            env: Some("smaclite-8m".into()),
            ..a
        };
        assert!(matches!(render(&other), Err(CliError::Input(_))));
    }
}

//! Training configuration: TOML with serde, unknown keys rejected, every value range-checked
//! with an error naming its dotted key (`learner.beta: expected a number in [0, 1], found 1.5`).
//!
//! A config has four parts: `seed`, the `[env]` table of `ovi-envs`, the `[learner]` table
//! (algorithm and every hyper-parameter, defaults from algorithms.md) and the `[run]` table
//! (length, testing, logging, checkpoints).

use crate::error::ConfigError;
use ovi_envs::EnvConfig;
use serde::{Deserialize, Serialize};

/// The learning algorithm (`learner.algo`), named as in the presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// VDN: `Q_tot = Σ qᵢ`.
    Vdn,
    /// QMIX: monotonic hypernetwork mixer.
    Qmix,
    /// QPLEX: duplex dueling mixer.
    Qplex,
    /// Centrally-weighted QMIX.
    CwQmix,
    /// Optimistically-weighted QMIX.
    OwQmix,
    /// QTRAN (`qtran_paper`).
    Qtran,
    /// QMIX with optimistic value instructors and the global constraint (Eq. 11).
    QmixOvi,
    /// QPLEX with optimistic value instructors and the local KL constraint (Eq. 12).
    QplexOvi,
    /// Tabular OVI for one-step matrix games (the teaching reference).
    TabularOvi,
    /// MAVEN: QMIX conditioned on a per-episode latent z with a mutual-information loss
    /// (maven.md; the z sampler is `learner.maven_z_policy`).
    Maven,
}

impl Algo {
    /// Every algorithm, in the order of the paper's tables.
    pub const ALL: [Algo; 10] = [
        Algo::Qmix,
        Algo::Vdn,
        Algo::Qplex,
        Algo::CwQmix,
        Algo::OwQmix,
        Algo::Qtran,
        Algo::QmixOvi,
        Algo::QplexOvi,
        Algo::TabularOvi,
        Algo::Maven,
    ];

    /// The preset name (`qmix-ovi`).
    pub fn name(self) -> &'static str {
        match self {
            Algo::Vdn => "vdn",
            Algo::Qmix => "qmix",
            Algo::Qplex => "qplex",
            Algo::CwQmix => "cw-qmix",
            Algo::OwQmix => "ow-qmix",
            Algo::Qtran => "qtran",
            Algo::QmixOvi => "qmix-ovi",
            Algo::QplexOvi => "qplex-ovi",
            Algo::TabularOvi => "tabular-ovi",
            Algo::Maven => "maven",
        }
    }

    /// Parses a preset name.
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Whether the learner has OVI's instructors and joint value.
    pub fn is_ovi(self) -> bool {
        matches!(self, Algo::QmixOvi | Algo::QplexOvi)
    }

    /// Whether the factored learner uses the QPLEX mixer.
    pub fn uses_qplex(self) -> bool {
        matches!(self, Algo::Qplex | Algo::QplexOvi)
    }
}

/// OVI's joint action value `Q_jt` (`learner.joint`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// WQMIX's central `Q*` with its own agents (the default).
    CentralQ,
    /// `MLP([s, onehot(a₁..aₙ)])`, the paper's literal `Q_jt(s, a)`.
    Mlp,
}

/// What the instructors see (`learner.instructor_input`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstructorInput {
    /// `[s, oᵢ, onehot(i)]` (the default).
    StateObsId,
    /// `[s, onehot(i)]`.
    StateId,
}

/// How MAVEN draws the episode's latent z (`learner.maven_z_policy`, maven.md §1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZPolicyKind {
    /// z ~ Uniform{1..K} in training and test (the reference's `noise_bandit = false`).
    Uniform,
    /// The hierarchical policy π_z(·|s₀) trained by REINFORCE (`bandit_policy = true`).
    Hierarchical,
    /// The returns bandit R̂(s₀, ·) with ε-softmax acting (`bandit_policy = false`).
    ReturnsBandit,
}

/// The optimiser (`learner.optimizer`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    /// RMSprop as PyTorch (pymarl's choice).
    Rmsprop,
    /// Adam as PyTorch.
    Adam,
}

/// A whole training configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The seed of every random stream of the run.
    #[serde(default)]
    pub seed: u64,
    /// The environment (`[env]`, see `ovi_envs::EnvConfig`).
    pub env: EnvConfig,
    /// The learner (`[learner]`).
    pub learner: LearnerConfig,
    /// The run (`[run]`).
    #[serde(default)]
    pub run: RunConfig,
}

/// The learner's algorithm and hyper-parameters (algorithms.md; *ours* where marked).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// The algorithm.
    pub algo: Algo,
    /// Discount γ.
    pub gamma: f64,
    /// Learning rate.
    pub lr: f64,
    /// Optimiser.
    pub optimizer: OptimizerKind,
    /// RMSprop α.
    pub rms_alpha: f64,
    /// RMSprop ε (outside the square root).
    pub rms_eps: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Global gradient-norm clip.
    pub grad_clip: f64,
    /// Episodes per batch.
    pub batch_size: usize,
    /// Replay capacity in episodes.
    pub buffer_size: usize,
    /// Hard target copy every this many episodes.
    pub target_update_interval: u64,
    /// ε at the start.
    pub epsilon_start: f64,
    /// ε after annealing.
    pub epsilon_finish: f64,
    /// Environment steps over which ε anneals linearly.
    pub epsilon_anneal_time: u64,
    /// Agent GRU hidden width.
    pub agent_hidden: usize,
    /// QMIX mixing embedding E.
    pub mixing_embed: usize,
    /// QMIX hypernetwork depth (1 or 2).
    pub hypernet_layers: usize,
    /// QMIX/QPLEX hypernetwork hidden width.
    pub hypernet_embed: usize,
    /// QPLEX attention heads K.
    pub num_kernel: usize,
    /// QPLEX attention depth (1, 2 or 3).
    pub adv_hypernet_layers: usize,
    /// QPLEX attention hidden width.
    pub adv_hypernet_embed: usize,
    /// WQMIX weight α for down-weighted samples.
    pub w_alpha: f64,
    /// Hidden width of the central `Q*` mixer.
    pub central_embed: usize,
    /// QTRAN mixing width.
    pub qtran_embed: usize,
    /// QTRAN `L_opt` coefficient.
    pub qtran_opt_coef: f64,
    /// QTRAN `L_nopt` coefficient.
    pub qtran_nopt_coef: f64,
    /// OVI β: the instructors' weight on negative TD errors (Eq. 4). *Ours*: 0.1.
    pub beta: f64,
    /// OVI λ: the global constraint's weight off the suggested action (Eq. 8). *Ours*: 0.1.
    pub lambda: f64,
    /// OVI KL coefficient of the local constraint (Eq. 12). *Ours*: 1.
    pub kl_coef: f64,
    /// OVI joint value `Q_jt`.
    pub joint: JointKind,
    /// Hidden width of `joint = "mlp"`.
    pub joint_embed: usize,
    /// What the instructors see.
    pub instructor_input: InstructorInput,
    /// Instructor hidden width.
    pub instructor_hidden: usize,
    /// Tabular OVI learning rate α (Eq. 3/6).
    pub tabular_alpha: f64,
    /// Episodes collected per learner step (pymarl's `batch_size_run`; every learner).
    pub batch_size_run: usize,
    /// MAVEN: K, the length of the one-hot latent z (maven.md §1; default.yaml: 1).
    pub noise_dim: usize,
    /// MAVEN: the weight of the MI loss, `L = L_TD + mi_loss·L_MI` (§3; default.yaml: 0.1).
    pub mi_loss: f64,
    /// MAVEN: how z is drawn per episode.
    pub maven_z_policy: ZPolicyKind,
    /// MAVEN: the discriminator reads a GRU summary of the trajectory (§3).
    pub rnn_discrim: bool,
    /// MAVEN: the width of the discriminator's aggregator GRU.
    pub rnn_agg_size: usize,
    /// MAVEN: take the aggregator's state at each episode's last real step (off: the
    /// reference's quirk, the state after the batch's last slot).
    pub rnn_discrim_last_valid: bool,
    /// MAVEN: the discriminator's hidden width d.
    pub discrim_size: usize,
    /// MAVEN: the discriminator's hidden layers L.
    pub discrim_layers: usize,
    /// MAVEN: one-hot greedy actions in place of softmax(Q) in the discriminator's input.
    pub hard_qs: bool,
    /// MAVEN: detach the discriminator's input and add `mi_scaler·CE` to the TD targets.
    pub mi_intrinsic: bool,
    /// MAVEN: the scale of the intrinsic reward of `mi_intrinsic`.
    pub mi_scaler: f64,
    /// MAVEN: β_H of the z policy's loss `−Σ (R − β_H)·log π_z` (§1).
    pub entropy_scaling: f64,
    /// MAVEN: z-policy (or bandit) optimiser steps per training rollout.
    pub bandit_iters: usize,
    /// MAVEN: FIFO entries drawn (with replacement) per z-policy step.
    pub bandit_batch: usize,
    /// MAVEN: capacity of the z policy's FIFO of (s₀, z, R).
    pub bandit_buffer: usize,
    /// MAVEN: ε_b of the returns bandit's acting distribution.
    pub bandit_epsilon: f64,
    /// MAVEN: the returns bandit's output scale (R̂ = scale·MLP).
    pub bandit_reward_scaling: f64,
    /// MAVEN: the returns bandit sees s₀ (off: a vector of ones, a plain bandit).
    pub bandit_use_state: bool,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            algo: Algo::Qmix,
            gamma: 0.99,
            lr: 5e-4,
            optimizer: OptimizerKind::Rmsprop,
            rms_alpha: 0.99,
            rms_eps: 1e-5,
            adam_eps: 1e-8,
            grad_clip: 10.0,
            batch_size: 32,
            buffer_size: 5000,
            target_update_interval: 200,
            epsilon_start: 1.0,
            epsilon_finish: 0.05,
            epsilon_anneal_time: 50_000,
            agent_hidden: 64,
            mixing_embed: 32,
            hypernet_layers: 2,
            hypernet_embed: 64,
            num_kernel: 4,
            adv_hypernet_layers: 1,
            adv_hypernet_embed: 64,
            w_alpha: 0.1,
            central_embed: 256,
            qtran_embed: 64,
            qtran_opt_coef: 1.0,
            qtran_nopt_coef: 0.1,
            beta: 0.1,
            lambda: 0.1,
            kl_coef: 1.0,
            joint: JointKind::CentralQ,
            joint_embed: 256,
            instructor_input: InstructorInput::StateObsId,
            instructor_hidden: 64,
            tabular_alpha: 0.1,
            batch_size_run: 1,
            noise_dim: 1,
            mi_loss: 0.1,
            maven_z_policy: ZPolicyKind::Uniform,
            rnn_discrim: false,
            rnn_agg_size: 32,
            rnn_discrim_last_valid: false,
            discrim_size: 64,
            discrim_layers: 3,
            hard_qs: false,
            mi_intrinsic: false,
            mi_scaler: 0.1,
            entropy_scaling: 0.001,
            bandit_iters: 8,
            bandit_batch: 64,
            bandit_buffer: 512,
            bandit_epsilon: 0.1,
            bandit_reward_scaling: 20.0,
            bandit_use_state: true,
        }
    }
}

/// The run: how long, how often to test, log and checkpoint (environment steps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Stop after this many environment steps.
    pub t_max: u64,
    /// Run greedy test episodes (and write a metrics line) every this many steps.
    pub test_interval: u64,
    /// Greedy test episodes per test.
    pub test_episodes: usize,
    /// Write a checkpoint every this many steps (0: only at the end).
    pub checkpoint_interval: u64,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            t_max: 1_000_000,
            test_interval: 10_000,
            test_episodes: 16,
            checkpoint_interval: 100_000,
        }
    }
}

impl Config {
    /// Parses a TOML config, naming the key of any bad value. `origin` (a file name or
    /// preset) appears in syntax errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    origin: origin.to_string(),
                    message: e.to_string(),
                })?;
        Config::from_table(table)
    }

    /// Deserialises and validates an already-parsed table (after `--set` overrides).
    pub fn from_table(table: toml::Table) -> Result<Config, ConfigError> {
        let value = toml::Value::Table(table);
        let cfg: Config = serde_path_to_error::deserialize(value).map_err(|e| {
            let path = e.path().to_string();
            keyed_error(&path, &e.into_inner().to_string())
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The resolved config as TOML (written into every run directory).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("configs serialise")
    }

    /// Range checks and compatibility between environment and algorithm.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.env.validate().map_err(|e| env_error(&e))?;
        let l = &self.learner;
        let bad = |key: &str, expected: &str, found: String| {
            Err(ConfigError::Invalid {
                key: format!("learner.{key}"),
                message: format!("expected {expected}, found {found}"),
            })
        };
        let unit = |key: &str, v: f64| -> Result<(), ConfigError> {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                bad(key, "a number in [0, 1]", v.to_string())
            }
        };
        let positive = |key: &str, v: f64| -> Result<(), ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(key, "a positive number", v.to_string())
            }
        };
        let count = |key: &str, v: usize| -> Result<(), ConfigError> {
            if v > 0 {
                Ok(())
            } else {
                bad(key, "a positive integer", v.to_string())
            }
        };
        unit("gamma", l.gamma)?;
        unit("beta", l.beta)?;
        unit("lambda", l.lambda)?;
        unit("w_alpha", l.w_alpha)?;
        unit("rms_alpha", l.rms_alpha)?;
        unit("epsilon_start", l.epsilon_start)?;
        unit("epsilon_finish", l.epsilon_finish)?;
        unit("tabular_alpha", l.tabular_alpha)?;
        if l.epsilon_finish > l.epsilon_start {
            return bad(
                "epsilon_finish",
                &format!("at most epsilon_start = {}", l.epsilon_start),
                l.epsilon_finish.to_string(),
            );
        }
        positive("lr", l.lr)?;
        positive("rms_eps", l.rms_eps)?;
        positive("adam_eps", l.adam_eps)?;
        positive("grad_clip", l.grad_clip)?;
        if !(l.kl_coef.is_finite() && l.kl_coef >= 0.0) {
            return bad("kl_coef", "a non-negative number", l.kl_coef.to_string());
        }
        for (k, v) in [
            ("qtran_opt_coef", l.qtran_opt_coef),
            ("qtran_nopt_coef", l.qtran_nopt_coef),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(k, "a non-negative number", v.to_string());
            }
        }
        count("batch_size", l.batch_size)?;
        count("buffer_size", l.buffer_size)?;
        count("agent_hidden", l.agent_hidden)?;
        count("mixing_embed", l.mixing_embed)?;
        count("hypernet_embed", l.hypernet_embed)?;
        count("num_kernel", l.num_kernel)?;
        count("adv_hypernet_embed", l.adv_hypernet_embed)?;
        count("central_embed", l.central_embed)?;
        count("qtran_embed", l.qtran_embed)?;
        count("joint_embed", l.joint_embed)?;
        count("instructor_hidden", l.instructor_hidden)?;
        if l.batch_size > l.buffer_size {
            return bad(
                "batch_size",
                &format!("at most buffer_size = {}", l.buffer_size),
                l.batch_size.to_string(),
            );
        }
        if l.target_update_interval == 0 {
            return bad("target_update_interval", "a positive integer", "0".into());
        }
        if l.epsilon_anneal_time == 0 {
            return bad(
                "epsilon_anneal_time",
                "a positive number of steps",
                "0".into(),
            );
        }
        if !matches!(l.hypernet_layers, 1 | 2) {
            return bad("hypernet_layers", "1 or 2", l.hypernet_layers.to_string());
        }
        if !matches!(l.adv_hypernet_layers, 1..=3) {
            return bad(
                "adv_hypernet_layers",
                "1, 2 or 3",
                l.adv_hypernet_layers.to_string(),
            );
        }
        self.validate_maven()?;
        if l.algo == Algo::TabularOvi && !matches!(self.env, EnvConfig::Matrix(_)) {
            return bad(
                "algo",
                "a deep learner (tabular-ovi needs a matrix game)",
                "tabular-ovi".into(),
            );
        }
        let r = &self.run;
        if r.t_max == 0 {
            return Err(ConfigError::Invalid {
                key: "run.t_max".into(),
                message: "expected a positive number of steps, found 0".into(),
            });
        }
        if r.test_episodes == 0 {
            // Zero test episodes would log a test return of 0 that no episode earned.
            return Err(ConfigError::Invalid {
                key: "run.test_episodes".into(),
                message: "expected a positive integer, found 0".into(),
            });
        }
        if r.test_interval == 0 {
            return Err(ConfigError::Invalid {
                key: "run.test_interval".into(),
                message: "expected a positive number of steps, found 0".into(),
            });
        }
        Ok(())
    }
}

impl Config {
    /// The ranges of MAVEN's keys and of `batch_size_run` (maven.md §5).
    fn validate_maven(&self) -> Result<(), ConfigError> {
        let l = &self.learner;
        let bad = |key: &str, expected: &str, found: String| {
            Err(ConfigError::Invalid {
                key: format!("learner.{key}"),
                message: format!("expected {expected}, found {found}"),
            })
        };
        for (key, v) in [
            ("batch_size_run", l.batch_size_run),
            ("noise_dim", l.noise_dim),
            ("rnn_agg_size", l.rnn_agg_size),
            ("discrim_size", l.discrim_size),
            ("discrim_layers", l.discrim_layers),
            ("bandit_batch", l.bandit_batch),
            ("bandit_buffer", l.bandit_buffer),
        ] {
            if v == 0 {
                return bad(key, "a positive integer", "0".into());
            }
        }
        if l.batch_size_run > l.buffer_size {
            return bad(
                "batch_size_run",
                &format!("at most buffer_size = {}", l.buffer_size),
                l.batch_size_run.to_string(),
            );
        }
        for (key, v) in [
            ("mi_loss", l.mi_loss),
            ("mi_scaler", l.mi_scaler),
            ("entropy_scaling", l.entropy_scaling),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, "a non-negative number", v.to_string());
            }
        }
        if !(l.bandit_epsilon.is_finite() && (0.0..=1.0).contains(&l.bandit_epsilon)) {
            return bad(
                "bandit_epsilon",
                "a number in [0, 1]",
                l.bandit_epsilon.to_string(),
            );
        }
        if !(l.bandit_reward_scaling.is_finite() && l.bandit_reward_scaling > 0.0) {
            return bad(
                "bandit_reward_scaling",
                "a positive number",
                l.bandit_reward_scaling.to_string(),
            );
        }
        if l.mi_intrinsic && l.rnn_discrim {
            // The intrinsic reward is per step; the trajectory discriminator has one CE per episode.
            return bad(
                "mi_intrinsic",
                "false when rnn_discrim = true (the intrinsic reward needs the per-step discriminator)",
                "true".into(),
            );
        }
        Ok(())
    }
}

/// An environment config error as ours, keyed by its dotted key (ovi-envs' message already
/// starts with the key; it is not repeated).
pub(crate) fn env_error(e: &ovi_envs::ConfigError) -> ConfigError {
    let key = e.key().unwrap_or("env").to_string();
    let text = e.to_string();
    let message = text
        .strip_prefix(&format!("{key}: "))
        .unwrap_or(&text)
        .to_string();
    ConfigError::Invalid { key, message }
}

/// A deserialisation error at `path` (serde_path_to_error's, `.` for the top level) as a
/// keyed error. The `[env]` table is read by ovi-envs, whose messages carry their own key
/// (`env.kind: …`) or only `env: ` under the path `env`; an unknown field is named with its
/// table (`env.bogus`), and toml's trailing "in `key`" line is dropped.
fn keyed_error(path: &str, inner: &str) -> ConfigError {
    let mut key = if path == "." { "" } else { path }.to_string();
    let mut message = inner
        .lines()
        .filter(|l| !(l.starts_with("in `") && l.ends_with('`')))
        .collect::<Vec<_>>()
        .join("\n")
        .trim()
        .to_string();
    if key.is_empty() || key == "env" {
        if let Some((k, rest)) = message.split_once(": ") {
            if k == "env" || k.starts_with("env.") {
                key = k.to_string();
                message = rest.to_string();
            }
        }
    }
    let unknown = message
        .strip_prefix("unknown field `")
        .and_then(|r| r.split('`').next())
        .map(str::to_string);
    if let Some(field) = unknown {
        if key.rsplit('.').next() != Some(field.as_str()) {
            key = if key.is_empty() {
                field
            } else {
                format!("{key}.{field}")
            };
        }
    }
    ConfigError::Invalid { key, message }
}

//! Environment configuration: serde structs, validation with key-naming errors, TOML I/O.
//!
//! An environment is configured by an `[env]` table whose `kind` picks the environment;
//! the same table embeds unchanged in a learner's config file:
//!
//! ```toml
//! [env]
//! kind = "pred_prey"          # or "matrix", "smaclite"
//! n_agents = 8
//! n_prey = 8
//! mis_capture_punishment = -1.0
//! ```
//!
//! Unknown keys are rejected, omitted predator–prey keys take the defaults of `envs.md`,
//! and [`EnvConfig::validate`] range-checks every value with an error naming its key
//! (`env.n_prey: expected …, found …`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::env::Env;
use crate::error::ConfigError;
use crate::matrix::{check_matrix, MatrixGame, DEFAULT_OBS_DIM};
use crate::payoff::{Nested, Payoff};
use crate::pred_prey::PredPrey;
use crate::smaclite::SmacliteConfig;

/// The prefix of every key in error messages: configs live in an `[env]` table.
pub const KEY_PREFIX: &str = "env.";

/// Largest accepted number of grid rows or columns.
pub const MAX_GRID_SIDE: usize = 1000;

/// Largest accepted observation half-width.
pub const MAX_OBS_HALF_WIDTH: usize = 100;

/// Which environment to build and how; the `[env]` table of a config file.
///
/// Deserialisation reads the table, dispatches on `kind`, and reports a bad value with its
/// dotted key (`env.n_prey: invalid type: …`), also when embedded in a larger config.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EnvConfig {
    /// `kind = "matrix"`: a one-step matrix game.
    Matrix(MatrixConfig),
    /// `kind = "pred_prey"`: predator–prey with mis-capture punishment.
    PredPrey(PredPreyConfig),
    /// `kind = "smaclite"`: a SMAC-lite battle on one of SMAC's maps.
    Smaclite(SmacliteConfig),
}

/// A one-step matrix game (`kind = "matrix"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatrixConfig {
    /// The payoff as arrays nested one level per agent, e.g.
    /// `[[8, -12, -12], [-12, 6, 0], [-12, 0, 6]]` for 2 agents × 3 actions.
    pub payoff: Nested,
    /// Optional check: the number of agents the payoff must have.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n_agents: Option<usize>,
    /// Optional check: the number of actions per agent the payoff must have.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n_actions: Option<usize>,
    /// Length of each agent's constant observation (default 5).
    #[serde(default = "default_obs_dim")]
    pub obs_dim: usize,
    /// Length of the constant state (default 5).
    #[serde(default = "default_obs_dim")]
    pub state_dim: usize,
}

fn default_obs_dim() -> usize {
    DEFAULT_OBS_DIM
}

impl MatrixConfig {
    /// A config for `payoff` with the default dimensions.
    #[must_use]
    pub fn from_payoff(payoff: &Payoff) -> Self {
        MatrixConfig {
            payoff: payoff.to_nested(),
            n_agents: None,
            n_actions: None,
            obs_dim: DEFAULT_OBS_DIM,
            state_dim: DEFAULT_OBS_DIM,
        }
    }

    /// Checks the config and returns the flattened payoff.
    ///
    /// # Errors
    /// A ragged or non-finite payoff, a shape that disagrees with `n_agents`/`n_actions`
    /// or gives agents different numbers of actions, or a zero dimension.
    pub fn validated_payoff(&self) -> Result<Payoff, ConfigError> {
        let payoff = Payoff::from_nested(&format!("{KEY_PREFIX}payoff"), &self.payoff)?;
        check_matrix(
            KEY_PREFIX,
            &payoff,
            self.n_agents,
            self.n_actions,
            self.obs_dim,
            self.state_dim,
        )?;
        Ok(payoff)
    }

    /// Builds the game.
    ///
    /// # Errors
    /// As [`validated_payoff`](Self::validated_payoff).
    pub fn build(&self) -> Result<MatrixGame, ConfigError> {
        let payoff = self.validated_payoff()?;
        Ok(MatrixGame::new_unchecked(
            payoff,
            self.obs_dim,
            self.state_dim,
        ))
    }
}

/// Predator–prey with mis-capture punishment (`kind = "pred_prey"`); defaults are the
/// paper's setting (`envs.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredPreyConfig {
    /// Grid rows (default 10). The grid is bounded, not toroidal.
    pub rows: usize,
    /// Grid columns (default 10).
    pub cols: usize,
    /// Number of predators, i.e. agents (default 8).
    pub n_agents: usize,
    /// Number of prey (default 8). Prey never respawn.
    pub n_prey: usize,
    /// Steps after which the episode is truncated (default 200).
    pub episode_limit: usize,
    /// Reward for each captured prey (default +10).
    pub capture_reward: f64,
    /// Reward added once for each prey that exactly one catching agent stood next to
    /// (default −2; must be ≤ 0; the paper sweeps 0, −0.5, −1, −1.5, −2).
    pub mis_capture_punishment: f64,
    /// Reward added every step (default 0).
    pub time_reward: f64,
    /// Reward added for each move that fails because its target cell is occupied
    /// (default 0).
    pub collision_reward: f64,
    /// Half-width `h` of the observation window, which is `(2h+1) × (2h+1)` (default 2).
    pub obs_half_width: usize,
}

impl Default for PredPreyConfig {
    fn default() -> Self {
        PredPreyConfig {
            rows: 10,
            cols: 10,
            n_agents: 8,
            n_prey: 8,
            episode_limit: 200,
            capture_reward: 10.0,
            mis_capture_punishment: -2.0,
            time_reward: 0.0,
            collision_reward: 0.0,
            obs_half_width: 2,
        }
    }
}

impl PredPreyConfig {
    /// Range-checks every value.
    ///
    /// # Errors
    /// The first violated rule, naming its key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{KEY_PREFIX}{k}");
        for (k, v) in [("rows", self.rows), ("cols", self.cols)] {
            if v == 0 || v > MAX_GRID_SIDE {
                return Err(ConfigError::invalid(
                    key(k),
                    format!("1 ..= {MAX_GRID_SIDE}"),
                    v,
                ));
            }
        }
        for (k, v) in [("n_agents", self.n_agents), ("n_prey", self.n_prey)] {
            if v == 0 {
                return Err(ConfigError::invalid(key(k), "at least 1", v));
            }
        }
        let cells = self.rows * self.cols;
        let entities = self.n_agents.saturating_add(self.n_prey);
        if entities > cells {
            return Err(ConfigError::invalid(
                format!("{KEY_PREFIX}n_agents + {KEY_PREFIX}n_prey"),
                format!(
                    "at most rows × cols = {} × {} = {cells} entities (one per cell)",
                    self.rows, self.cols
                ),
                format!("{} + {} = {entities}", self.n_agents, self.n_prey),
            ));
        }
        if self.episode_limit == 0 {
            return Err(ConfigError::invalid(key("episode_limit"), "at least 1", 0));
        }
        for (k, v) in [
            ("capture_reward", self.capture_reward),
            ("mis_capture_punishment", self.mis_capture_punishment),
            ("time_reward", self.time_reward),
            ("collision_reward", self.collision_reward),
        ] {
            if !v.is_finite() {
                return Err(ConfigError::invalid(key(k), "a finite number", v));
            }
        }
        if self.mis_capture_punishment > 0.0 {
            return Err(ConfigError::invalid(
                key("mis_capture_punishment"),
                "a number ≤ 0 (it is added to the reward, e.g. -2)",
                self.mis_capture_punishment,
            ));
        }
        if self.obs_half_width > MAX_OBS_HALF_WIDTH {
            return Err(ConfigError::invalid(
                key("obs_half_width"),
                format!("0 ..= {MAX_OBS_HALF_WIDTH}"),
                self.obs_half_width,
            ));
        }
        Ok(())
    }

    /// Builds the environment.
    ///
    /// # Errors
    /// As [`validate`](Self::validate).
    pub fn build(&self) -> Result<PredPrey, ConfigError> {
        PredPrey::new(self.clone())
    }
}

/// The `kind` values, in the order they are listed in messages.
pub const KINDS: &[&str] = &["matrix", "pred_prey", "smaclite"];

impl<'de> Deserialize<'de> for EnvConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut table = toml::Table::deserialize(d)?;
        let kind = match table.remove("kind") {
            Some(toml::Value::String(kind)) => kind,
            Some(other) => {
                return Err(D::Error::custom(format!(
                    "{KEY_PREFIX}kind: expected a string, one of {KINDS:?}, found {other}"
                )))
            }
            None => {
                return Err(D::Error::custom(format!(
                    "{KEY_PREFIX}kind: missing; expected one of {KINDS:?}"
                )))
            }
        };
        let body = toml::Value::Table(table);
        let parsed = match kind.as_str() {
            "matrix" => body.try_into().map(EnvConfig::Matrix),
            "pred_prey" => body.try_into().map(EnvConfig::PredPrey),
            "smaclite" => body.try_into().map(EnvConfig::Smaclite),
            _ => {
                return Err(D::Error::custom(format!(
                    "{KEY_PREFIX}kind: expected one of {KINDS:?}, found {kind:?}"
                )))
            }
        };
        parsed.map_err(|e| D::Error::custom(keyed_message(&e)))
    }
}

/// Rewrites a toml value error as `env.<key>: <message>` (toml appends the key path as a
/// last line "in `key`" when it knows it).
fn keyed_message(e: &toml::de::Error) -> String {
    let text = e.to_string();
    let key = text
        .lines()
        .find_map(|l| l.strip_prefix("in `").and_then(|k| k.strip_suffix('`')));
    match key {
        Some(k) => format!("{KEY_PREFIX}{k}: {}", e.message()),
        None => format!("env: {}", e.message()),
    }
}

/// The document shape of an environment config file: exactly one `[env]` table.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EnvFile {
    env: EnvConfig,
}

impl EnvConfig {
    /// The value of the `kind` key.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            EnvConfig::Matrix(_) => "matrix",
            EnvConfig::PredPrey(_) => "pred_prey",
            EnvConfig::Smaclite(_) => "smaclite",
        }
    }

    /// Range-checks every value.
    ///
    /// # Errors
    /// The first violated rule, naming its key (`env.…`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        match self {
            EnvConfig::Matrix(c) => c.validated_payoff().map(|_| ()),
            EnvConfig::PredPrey(c) => c.validate(),
            EnvConfig::Smaclite(c) => c.validate(),
        }
    }

    /// Validates and builds the environment behind a trait object.
    ///
    /// # Errors
    /// As [`validate`](Self::validate).
    pub fn build(&self) -> Result<Box<dyn Env>, ConfigError> {
        Ok(match self {
            EnvConfig::Matrix(c) => Box::new(c.build()?),
            EnvConfig::PredPrey(c) => Box::new(c.build()?),
            EnvConfig::Smaclite(c) => Box::new(c.build()?),
        })
    }

    /// Parses and validates a TOML document holding one `[env]` table. `origin` (a path
    /// or `<string>`) prefixes parse errors.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] for syntax, unknown keys or wrong types (toml's message
    /// quotes the line), [`ConfigError::Invalid`] for values out of range.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let file: EnvFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        file.env.validate()?;
        Ok(file.env)
    }

    /// Reads, parses and validates a TOML file holding one `[env]` table.
    ///
    /// # Errors
    /// [`ConfigError::Io`] if the file cannot be read, otherwise as
    /// [`from_toml_str`](Self::from_toml_str).
    pub fn from_path(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// A preset name (see [`crate::presets::PRESET_NAMES`]) or else the path of a TOML file.
    ///
    /// # Errors
    /// [`ConfigError::UnknownEnv`] if `name` is neither a preset nor an existing file;
    /// otherwise as [`from_path`](Self::from_path).
    pub fn resolve(name: &str) -> Result<Self, ConfigError> {
        if let Some(cfg) = crate::presets::preset(name) {
            return Ok(cfg);
        }
        let path = Path::new(name);
        if !path.is_file() {
            return Err(ConfigError::UnknownEnv {
                name: name.to_string(),
                known: crate::presets::PRESET_NAMES.join(", "),
            });
        }
        Self::from_path(path)
    }

    /// This config as a TOML document with one `[env]` table (parses back to `self`).
    #[must_use]
    pub fn to_toml_string(&self) -> String {
        toml::to_string(&EnvFile { env: self.clone() })
            .expect("an environment config always serialises to TOML")
    }
}

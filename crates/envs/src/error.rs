//! Typed errors: [`EnvError`] for a bad call at run time, [`ConfigError`] for bad user input.

use std::path::PathBuf;

/// A call to [`Env::step`](crate::Env::step) (or a layout constructor) that the environment
/// refuses. The environment is left unchanged.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EnvError {
    /// The joint action does not have one entry per agent.
    #[error("joint action has {found} entries, expected one per agent ({expected})")]
    WrongActionCount {
        /// Number of agents.
        expected: usize,
        /// Length of the given joint action.
        found: usize,
    },
    /// An action index is not below `n_actions`.
    #[error("agent {agent}: action {action} out of range (n_actions = {n_actions})")]
    ActionOutOfRange {
        /// The agent.
        agent: usize,
        /// The action it was given.
        action: usize,
        /// Number of actions.
        n_actions: usize,
    },
    /// An action is in range but not available in the current state.
    #[error("agent {agent}: action {action} is not available in this state")]
    UnavailableAction {
        /// The agent.
        agent: usize,
        /// The unavailable action.
        action: usize,
    },
    /// `step` was called before the first `reset` or after the episode ended.
    #[error("the episode is not running: call reset first")]
    EpisodeOver,
    /// A hand-made layout (see `PredPrey::reset_to_layout`) is impossible.
    #[error("invalid layout: {0}")]
    InvalidLayout(String),
}

/// Bad user input in an environment configuration. Every variant names the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A value is out of range or inconsistent with another.
    #[error("{key}: expected {expected}, found {found}")]
    Invalid {
        /// The dotted key path, e.g. `env.n_prey`.
        key: String,
        /// What the key must satisfy.
        expected: String,
        /// What was given.
        found: String,
    },
    /// The TOML text does not parse into an environment configuration (syntax, unknown
    /// key, wrong type); toml's message shows the line and the offending key.
    #[error("{origin}: {message}")]
    Parse {
        /// Where the text came from (a file path or `<string>`).
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// The file could not be read.
    #[error("cannot read {path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O failure.
        source: std::io::Error,
    },
    /// An environment name that is neither a preset nor a readable file.
    #[error("env: `{name}` is not a preset ({known}) and not a config file")]
    UnknownEnv {
        /// The name given.
        name: String,
        /// The preset names, comma separated.
        known: String,
    },
}

impl ConfigError {
    /// Builds an [`Invalid`](ConfigError::Invalid) error.
    pub fn invalid(
        key: impl Into<String>,
        expected: impl Into<String>,
        found: impl std::fmt::Display,
    ) -> Self {
        ConfigError::Invalid {
            key: key.into(),
            expected: expected.into(),
            found: found.to_string(),
        }
    }

    /// The key this error is about, when it names one.
    #[must_use]
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            ConfigError::UnknownEnv { .. } => Some("env"),
            // Deserialisation messages of an `[env]` table start a line with `env…: `.
            ConfigError::Parse { message, .. } => message.lines().find_map(|l| {
                let (key, _) = l.split_once(": ")?;
                (key == "env" || key.starts_with("env.")).then_some(key)
            }),
            ConfigError::Io { .. } => None,
        }
    }
}

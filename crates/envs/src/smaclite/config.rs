//! The `[env]` table of SMAC-lite (`kind = "smaclite"`).

use serde::{Deserialize, Serialize};

use super::maps::{MapSpec, MAP_NAMES};
use super::SmacLite;
use crate::config::KEY_PREFIX;
use crate::error::ConfigError;

/// SMAClite's clock: 16 ticks per second (the default and the only "SMAC-lite" setting).
pub const DEFAULT_TPS: f64 = 16.0;

/// Accepted range of `tps`.
pub const TPS_RANGE: std::ops::RangeInclusive<f64> = 1.0..=1000.0;

fn default_tps() -> f64 {
    DEFAULT_TPS
}

/// A SMAC-lite battle (`kind = "smaclite"`):
///
/// ```toml
/// [env]
/// kind = "smaclite"
/// map = "3s_vs_5z"
/// # tps = 16.0               # 22.4 gives "SMAC-lite (SC2 clock)", for ablations only
/// # continuing_episode = false
/// # episode_limit = 250      # defaults to the map's SMAC limit
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmacliteConfig {
    /// The map, one of [`MAP_NAMES`] (the test-only `1s_vs_1z` is accepted too).
    pub map: String,
    /// Ticks per second of game time; one step is always 8 ticks (default 16).
    #[serde(default = "default_tps")]
    pub tps: f64,
    /// If `true`, reaching the episode limit is a truncation (`episode_limit` flag, learners
    /// bootstrap); by default (SMAC's) it is a true terminal state.
    #[serde(default)]
    pub continuing_episode: bool,
    /// Overrides the map's episode limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode_limit: Option<usize>,
}

impl SmacliteConfig {
    /// The default configuration of `map` (not validated).
    #[must_use]
    pub fn new(map: &str) -> Self {
        SmacliteConfig {
            map: map.to_string(),
            tps: DEFAULT_TPS,
            continuing_episode: false,
            episode_limit: None,
        }
    }

    /// The map this config names.
    ///
    /// # Errors
    /// An unknown map name (key `env.map`).
    pub fn map_spec(&self) -> Result<&'static MapSpec, ConfigError> {
        MapSpec::by_name(&self.map).ok_or_else(|| {
            ConfigError::invalid(
                format!("{KEY_PREFIX}map"),
                format!("one of {MAP_NAMES:?}"),
                format!("{:?}", self.map),
            )
        })
    }

    /// The episode limit in force: the override, else the map's.
    ///
    /// # Errors
    /// As [`map_spec`](Self::map_spec).
    pub fn resolved_episode_limit(&self) -> Result<usize, ConfigError> {
        Ok(self.episode_limit.unwrap_or(self.map_spec()?.episode_limit))
    }

    /// Range-checks every value.
    ///
    /// # Errors
    /// The first violated rule, naming its key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.map_spec()?;
        if !TPS_RANGE.contains(&self.tps) {
            return Err(ConfigError::invalid(
                format!("{KEY_PREFIX}tps"),
                format!("a number in {}..={}", TPS_RANGE.start(), TPS_RANGE.end()),
                self.tps,
            ));
        }
        if self.episode_limit == Some(0) {
            return Err(ConfigError::invalid(
                format!("{KEY_PREFIX}episode_limit"),
                "at least 1",
                0,
            ));
        }
        Ok(())
    }

    /// Builds the environment.
    ///
    /// # Errors
    /// As [`validate`](Self::validate).
    pub fn build(&self) -> Result<SmacLite, ConfigError> {
        SmacLite::new(self.clone())
    }
}

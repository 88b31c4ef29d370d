//! Training configuration: TOML with serde, unknown keys rejected, every value range-checked
//! with an error naming its dotted key
//! (`learner.ovi.beta: expected a number in [0, 1], found 1.5`).
//!
//! A config has four parts: `seed`, the `[env]` table of `ovi-envs`, the `[learner]` table
//! (the algorithm and what every deep learner shares, with one sub-table per algorithm
//! family: `[learner.ovi]`, `[learner.wqmix]`, `[learner.qplex]`, `[learner.qtran]`,
//! `[learner.tabular]`, `[learner.maven]`) and the `[run]` table (length, testing,
//! logging, checkpoints).

mod learner;
mod validate;

pub use learner::{
    LearnerConfig, MavenConfig, OviConfig, QplexConfig, QtranConfig, TabularConfig, WqmixConfig,
    MOVED_KEYS,
};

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
    /// (docs/09-maven.md; the z sampler is `learner.maven.z_policy`).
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

/// OVI's joint action value `Q_jt` (`learner.ovi.joint`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// WQMIX's central `Q*` with its own agents (the default).
    CentralQ,
    /// `MLP([s, onehot(a₁..aₙ)])`, the paper's literal `Q_jt(s, a)`.
    Mlp,
}

/// Which clauses of Eq. 8 give a sample of the global constraint full weight
/// (`learner.ovi.omega`). The paper's rule is `either`; the other two are ablations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OmegaRule {
    /// ω = 1 where the taken joint action is the suggestion *or* `y > Q_jt^−(s, â)`
    /// (Eq. 8, the default).
    Either,
    /// ω = 1 only where the taken joint action is the suggestion.
    Suggestion,
    /// ω = 1 only where `y > Q_jt^−(s, â)` (CW-QMIX's clause, with OVI's reference).
    Target,
}

impl OmegaRule {
    /// Whether a sample gets full weight: `same`, its taken joint action is the
    /// reference; `beats`, its target beats the reference's target joint value.
    pub fn full(self, same: bool, beats: bool) -> bool {
        match self {
            OmegaRule::Either => same || beats,
            OmegaRule::Suggestion => same,
            OmegaRule::Target => beats,
        }
    }
}

/// What the instructors see (`learner.ovi.instructor_input`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstructorInput {
    /// `[s, oᵢ, onehot(i)]` (the default).
    StateObsId,
    /// `[s, onehot(i)]`.
    StateId,
}

/// How MAVEN draws the episode's latent z (`learner.maven.z_policy`, docs/09-maven.md).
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

    /// Deserialises and validates an already-parsed table (after any overrides). A key
    /// of the old flat `[learner]` table is refused with its new place.
    pub fn from_table(table: toml::Table) -> Result<Config, ConfigError> {
        if let Some(toml::Value::Table(learner)) = table.get("learner") {
            if let Some((old, new)) = MOVED_KEYS
                .iter()
                .find(|(old, _)| learner.contains_key(*old))
            {
                return Err(ConfigError::Moved {
                    key: format!("learner.{old}"),
                    to: format!("learner.{new}"),
                });
            }
        }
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
}

/// Moves every key of the flat `[learner]` table ([`MOVED_KEYS`]) to its sub-table, for
/// configs this program wrote before the nesting (a run directory's `config.toml`). Input
/// from users is not upgraded: [`Config::from_table`] refuses old keys with their new place.
pub fn upgrade_flat_learner(table: &mut toml::Table) {
    let Some(toml::Value::Table(learner)) = table.get_mut("learner") else {
        return;
    };
    for (old, new) in MOVED_KEYS {
        if let Some(v) = learner.remove(*old) {
            let (sub, field) = new.split_once('.').expect("sub.field");
            let entry = learner
                .entry(sub.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if let toml::Value::Table(t) = entry {
                t.insert(field.to_string(), v);
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_omega_rule_keeps_its_clauses_of_eq_8() {
        use OmegaRule::*;
        let table = |r: OmegaRule| {
            [
                r.full(false, false),
                r.full(true, false),
                r.full(false, true),
                r.full(true, true),
            ]
        };
        assert_eq!(table(Either), [false, true, true, true]);
        assert_eq!(table(Suggestion), [false, true, false, true]);
        assert_eq!(table(Target), [false, false, true, true]);
    }

    const ENV: &str = "[env]\nkind = \"matrix\"\npayoff = [[1]]\n";

    fn err(text: &str) -> ConfigError {
        Config::from_toml_str(text, "test.toml").unwrap_err()
    }

    #[test]
    fn family_keys_live_in_their_sub_tables() {
        let text = format!("{ENV}[learner]\nalgo = \"qmix-ovi\"\nlr = 1e-3\n[learner.ovi]\nbeta = 0.3\n[learner.maven]\nnoise_dim = 4\n");
        let cfg = Config::from_toml_str(&text, "test.toml").unwrap();
        assert_eq!(cfg.learner.ovi.beta, 0.3);
        assert_eq!(cfg.learner.maven.noise_dim, 4);
        assert_eq!(cfg.learner.lr, 1e-3);
        assert_eq!(cfg.learner.ovi.lambda, OviConfig::default().lambda);
    }

    #[test]
    fn every_old_flat_key_names_its_new_place() {
        for (old, new) in MOVED_KEYS {
            let e = err(&format!("{ENV}[learner]\n{old} = 1\n"));
            assert_eq!(e.key(), Some(format!("learner.{old}").as_str()));
            assert_eq!(
                e.to_string(),
                format!("`learner.{old}` moved to `learner.{new}`")
            );
            // The new place exists: the same key there is not refused as unknown.
            let (table, field) = new.split_once('.').unwrap();
            let e = Config::from_toml_str(
                &format!("{ENV}[learner.{table}]\n{field} = \"?\"\n"),
                "test.toml",
            )
            .unwrap_err();
            assert_eq!(e.key(), Some(format!("learner.{new}").as_str()), "{e}");
            assert!(!e.to_string().contains("unknown field"), "{e}");
        }
    }

    #[test]
    fn unknown_keys_of_a_sub_table_are_named_with_the_table() {
        let e = err(&format!("{ENV}[learner.ovi]\nbta = 0.3\n"));
        assert_eq!(e.key(), Some("learner.ovi.bta"), "{e}");
        let e = err(&format!("{ENV}[learner.qtran]\nqtran_embed = 3\n"));
        assert_eq!(e.key(), Some("learner.qtran.qtran_embed"), "{e}");
    }

    #[test]
    fn range_errors_name_the_nested_key() {
        let e = err(&format!("{ENV}[learner.ovi]\nbeta = 1.5\n"));
        assert_eq!(
            e.to_string(),
            "learner.ovi.beta: expected a number in [0, 1], found 1.5"
        );
        let e = err(&format!("{ENV}[learner.maven]\nnoise_dim = 0\n"));
        assert_eq!(e.key(), Some("learner.maven.noise_dim"));
    }

    #[test]
    fn a_flat_config_written_before_the_nesting_is_upgraded_in_place() {
        let flat = format!(
            "{ENV}[learner]\nalgo = \"qmix-ovi\"\nlr = 0.001\nbeta = 0.3\njoint = \"mlp\"\nmaven_z_policy = \"hierarchical\"\n"
        );
        let mut table: toml::Table = flat.parse().unwrap();
        upgrade_flat_learner(&mut table);
        let cfg = Config::from_table(table).unwrap();
        let nested = format!(
            "{ENV}[learner]\nalgo = \"qmix-ovi\"\nlr = 0.001\n[learner.ovi]\nbeta = 0.3\njoint = \"mlp\"\n[learner.maven]\nz_policy = \"hierarchical\"\n"
        );
        assert_eq!(cfg, Config::from_toml_str(&nested, "nested").unwrap());
    }

    #[test]
    fn every_preset_round_trips_through_its_written_toml() {
        for name in crate::presets::names() {
            let cfg = crate::presets::config(&name).unwrap();
            let back = Config::from_toml_str(&cfg.to_toml_string(), &name).unwrap();
            assert_eq!(back, cfg, "{name}");
        }
    }
}

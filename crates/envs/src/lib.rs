//! Cooperative multi-agent environments for `ovi`: the environment interface, one-step
//! matrix games, predator–prey with mis-capture punishment, and SMAC-lite.
//!
//! The matrix games and predator–prey are built to exhibit **relative overgeneralisation**
//! (RO): an agent's action that is part of the optimal joint action looks *worse* than a
//! safe one when its partners act at random (chapter `docs/04-relative-overgeneralisation.md`).
//! SMAC-lite (`docs/08-smaclite.md`) brings SMAC's micro-management maps without StarCraft.
//!
//! # A short tour
//!
//! ```
//! use ovi_envs::{preset, Env, MatrixGame};
//!
//! // The paper's matrix game (Table 1a). Against a uniformly random partner, the optimal
//! // action a1 averages (8 − 12 − 12)/3 = −5.33 while a2 averages −2: the RO trap.
//! let game = MatrixGame::ovi();
//! assert!((game.payoff().average_projection(0, 0) - (-16.0 / 3.0)).abs() < 1e-12);
//! assert_eq!(game.payoff().average_projection(0, 1), -2.0);
//! // The optimistic projection (the instructors' view) ranks a1 first again.
//! assert_eq!(game.payoff().optimistic_projection(0, 0), 8.0);
//!
//! // Every environment speaks the same interface, behind a trait object if needed.
//! let mut env: Box<dyn Env> = preset("pred-prey").unwrap().build().unwrap();
//! env.reset(7);
//! let mut obs = vec![0.0f32; env.obs_dim()]; // 5 × 5 window × 3 channels = 75
//! env.obs_into(0, &mut obs);
//! assert_eq!(obs.len(), 75);
//! assert_eq!(env.state().len(), 300); // 10 × 10 × 3
//!
//! // Everyone stays: nothing is captured, nobody is punished, the episode goes on.
//! let out = env.step(&[4; 8]).unwrap();
//! assert_eq!(out.reward, 0.0);
//! assert!(!out.done());
//! // An unavailable action is an error, never silently replaced.
//! let mut mask = vec![false; env.n_actions()];
//! env.avail_actions_into(0, &mut mask);
//! if !mask[5] {
//!     let mut joint = [4; 8];
//!     joint[0] = 5; // catch with no prey next to agent 0
//!     assert!(env.step(&joint).is_err());
//! }
//! ```
//!
//! # Map
//! - [`Env`], [`StepOutcome`], [`EnvInfo`], [`EnvSpec`] — the interface (`env.rs`).
//! - [`MatrixGame`], [`Payoff`] — matrix games (`matrix/`, `payoff.rs`).
//! - [`PredPrey`], [`Action`], [`Pos`] — predator–prey (`pred_prey/`).
//! - [`SmacLite`], [`SmacliteConfig`], [`FocusFirePolicy`] — SMAC-lite, a StarCraft-free
//!   micro-management simulator with SMAC's maps and interface (`smaclite/`).
//! - [`EnvConfig`] — the `[env]` table with key-naming errors (`config.rs`); each
//!   environment's own table beside it ([`MatrixConfig`], [`PredPreyConfig`],
//!   [`SmacliteConfig`]);
//!   [`preset`] and [`PRESET_NAMES`] — built-in presets (`presets.rs`).
//! - [`rollout()`], [`RandomPolicy`] — fixed-policy rollouts, used by `ovi rollout`;
//!   [`FocusFirePolicy`] is the scripted SMAC-lite baseline.
//!
//! The `f64` feature is accepted for symmetry with the rest of the workspace and changes
//! nothing here: observations are `f32`, rewards `f64`.

#![doc(test(attr(deny(warnings))))]

pub mod config;
pub mod env;
pub mod error;
pub mod matrix;
pub mod payoff;
pub mod pred_prey;
pub mod presets;
pub mod rollout;
pub mod smaclite;

pub use config::{EnvConfig, MatrixConfig, PredPreyConfig};
pub use env::{Env, EnvInfo, EnvSpec, StepOutcome};
pub use error::{ConfigError, EnvError};
pub use matrix::MatrixGame;
pub use payoff::{Nested, Payoff};
pub use pred_prey::{Action, Occupant, Pos, PredPrey};
pub use presets::{preset, preset_toml, PRESET_NAMES};
pub use rollout::{episode_seed, rollout, KindStats, Policy, RandomPolicy, RolloutSummary};
pub use smaclite::{FocusFirePolicy, SmacLite, SmacliteConfig};

//! Running whole episodes with a fixed policy and summarising their returns.
//!
//! This is what `ovi rollout` does; learners have their own runner in `ovi-algo`.
//! Besides [`RandomPolicy`], SMAC-lite offers the scripted
//! [`FocusFirePolicy`](crate::smaclite::FocusFirePolicy).

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::config::EnvConfig;
use crate::env::{Env, EnvInfo};
use crate::error::EnvError;

/// The statistics that only one kind of environment has, each present only for its
/// kind (as in the training log): predator–prey's captures and mis-captures, SMAC-lite's
/// win rate and the units dead at the end of a battle. Flattened into the JSON of
/// `ovi rollout` and `ovi eval`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct KindStats {
    /// Mean captures per episode (predator–prey).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub captures_mean: Option<f64>,
    /// Mean mis-captures (punished lone catches) per episode (predator–prey).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mis_captures_mean: Option<f64>,
    /// Fraction of episodes won (SMAC-lite's `battle_won`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub win_rate: Option<f64>,
    /// Mean number of the agents' units dead at the end of an episode (SMAC-lite,
    /// pymarl's `dead_allies`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dead_allies_mean: Option<f64>,
    /// Mean number of enemy units dead at the end of an episode (SMAC-lite, pymarl's
    /// `dead_enemies`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dead_enemies_mean: Option<f64>,
}

impl KindStats {
    /// The means over episodes of their final [`EnvInfo`]s, keeping those that `cfg`'s
    /// kind of environment has (none for no episodes).
    pub fn of<'a>(cfg: &EnvConfig, finals: impl IntoIterator<Item = &'a EnvInfo>) -> KindStats {
        let (mut n, mut sums) = (0usize, [0usize; 5]);
        for i in finals {
            n += 1;
            let counts = [
                i.captures,
                i.mis_captures,
                usize::from(i.battle_won),
                i.dead_allies,
                i.dead_enemies,
            ];
            for (s, c) in sums.iter_mut().zip(counts) {
                *s += c;
            }
        }
        let mean = |k: usize| (n > 0).then(|| sums[k] as f64 / n as f64);
        let pred_prey = matches!(cfg, EnvConfig::PredPrey(_));
        let smaclite = matches!(cfg, EnvConfig::Smaclite(_));
        KindStats {
            captures_mean: mean(0).filter(|_| pred_prey),
            mis_captures_mean: mean(1).filter(|_| pred_prey),
            win_rate: mean(2).filter(|_| smaclite),
            dead_allies_mean: mean(3).filter(|_| smaclite),
            dead_enemies_mean: mean(4).filter(|_| smaclite),
        }
    }
}

/// Chooses a joint action from the environment's current observations and masks.
pub trait Policy {
    /// Writes one available action per agent into `actions` (length `n_agents`).
    fn act(&mut self, env: &dyn Env, actions: &mut [usize]);
}

/// Uniform over each agent's available actions, with its own seeded RNG.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    rng: Xoshiro256PlusPlus,
    mask: Vec<bool>,
}

impl RandomPolicy {
    /// A random policy whose choices are a function of `seed`.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        RandomPolicy {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            mask: Vec::new(),
        }
    }
}

impl Policy for RandomPolicy {
    /// # Panics
    /// If an agent has no available action (every environment here always offers one).
    fn act(&mut self, env: &dyn Env, actions: &mut [usize]) {
        self.mask.resize(env.n_actions(), false);
        for (agent, slot) in actions.iter_mut().enumerate() {
            env.avail_actions_into(agent, &mut self.mask);
            let n = self.mask.iter().filter(|&&m| m).count();
            assert!(n > 0, "RandomPolicy: agent {agent} has no available action");
            let pick = self.rng.random_range(0..n);
            *slot = self
                .mask
                .iter()
                .enumerate()
                .filter(|(_, &m)| m)
                .nth(pick)
                .map(|(a, _)| a)
                .expect("pick < number of available actions");
        }
    }
}

/// The seed of episode `k` of a rollout seeded with `base` (a SplitMix64 mix, so
/// neighbouring bases give unrelated episodes).
#[must_use]
pub fn episode_seed(base: u64, k: u64) -> u64 {
    let mut z = base
        .wrapping_add(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(k.wrapping_mul(0xD1B5_4A32_D192_ED03));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Statistics of a batch of episodes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RolloutSummary {
    /// Number of episodes run.
    pub episodes: usize,
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// Standard error of the mean return, `s/√n` with the `n − 1` sample deviation
    /// (`None` for a single episode).
    pub return_stderr: Option<f64>,
    /// Largest return seen.
    pub return_max: f64,
    /// Mean number of steps per episode.
    pub episode_length_mean: f64,
    /// Fraction of episodes cut by the time limit.
    pub truncated_fraction: f64,
    /// Mean number of captures per episode (predator–prey).
    pub captures_mean: f64,
    /// Mean number of mis-captures (punished lone catches) per episode (predator–prey).
    pub mis_captures_mean: f64,
    /// Fraction of episodes won (SMAC-lite's `battle_won`; 0 for the other environments).
    pub win_rate: f64,
    /// Each episode's final [`EnvInfo`], in order (for [`KindStats::of`]).
    #[serde(skip)]
    pub finals: Vec<EnvInfo>,
}

/// Runs `episodes` episodes of `policy` on `env`; episode `k` is reset with
/// [`episode_seed`]`(seed, k)`.
///
/// # Errors
/// An [`EnvError`] if the policy picks an invalid action.
///
/// # Panics
/// If `episodes == 0`.
pub fn rollout(
    env: &mut dyn Env,
    policy: &mut dyn Policy,
    episodes: usize,
    seed: u64,
) -> Result<RolloutSummary, EnvError> {
    assert!(episodes > 0, "rollout: need at least one episode");
    let mut actions = vec![0; env.n_agents()];
    // Welford's running mean and sum of squared deviations of the return.
    let (mut mean, mut m2, mut max) = (0.0f64, 0.0f64, f64::NEG_INFINITY);
    let (mut steps, mut truncated, mut captures, mut mis) = (0usize, 0usize, 0usize, 0usize);
    let mut wins = 0usize;
    let mut finals = Vec::with_capacity(episodes);
    for k in 0..episodes {
        env.reset(episode_seed(seed, k as u64));
        let mut ret = 0.0;
        loop {
            policy.act(env, &mut actions);
            let out = env.step(&actions)?;
            ret += out.reward;
            if out.done() {
                truncated += usize::from(out.episode_limit);
                break;
            }
        }
        let info = env.info();
        steps += info.steps;
        captures += info.captures;
        mis += info.mis_captures;
        wins += usize::from(info.battle_won);
        finals.push(info);
        let delta = ret - mean;
        mean += delta / (k + 1) as f64;
        m2 += delta * (ret - mean);
        max = max.max(ret);
    }
    let n = episodes as f64;
    Ok(RolloutSummary {
        episodes,
        return_mean: mean,
        return_stderr: (episodes > 1).then(|| (m2 / (n - 1.0)).sqrt() / n.sqrt()),
        return_max: max,
        episode_length_mean: steps as f64 / n,
        truncated_fraction: truncated as f64 / n,
        captures_mean: captures as f64 / n,
        mis_captures_mean: mis as f64 / n,
        win_rate: wins as f64 / n,
        finals,
    })
}

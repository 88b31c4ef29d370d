//! The cooperative multi-agent environment interface (pymarl's shape).
//!
//! One [`Env`] is a Dec-POMDP ⟨N, S, A, R, P, Z, O, γ⟩ (paper, "Preliminary"): `n_agents`
//! agents each see a local observation `o_t^i`, pick a local action `a_t^i` among the
//! available ones, and all receive the same team reward `r_t`. A learner additionally reads
//! the global state `s_t` (centralised training).
//!
//! Hot-path methods write into caller-owned buffers ([`Env::obs_into`],
//! [`Env::state_into`], [`Env::avail_actions_into`]) so a runner allocates its buffers once;
//! the allocating forms ([`Env::obs`], [`Env::state`], [`Env::avail_actions`]) are
//! conveniences for tests and examples.

use serde::Serialize;

use crate::error::EnvError;

/// What one [`Env::step`] returns.
///
/// Exactly one of three things is true after a step: the episode goes on
/// (`!terminated && !episode_limit`), it reached a true terminal state (`terminated`), or it
/// was cut by the time limit (`episode_limit`). The two flags are never both set: a true
/// terminal state reached on the last allowed step counts as `terminated`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StepOutcome {
    /// The team reward `r_t` shared by every agent.
    pub reward: f64,
    /// The episode reached a true terminal state: learners must **not** bootstrap from the
    /// next state (`y = r`).
    pub terminated: bool,
    /// The episode was truncated by its time limit (pymarl's `info["episode_limit"]`):
    /// learners **do** bootstrap (`y = r + γ·max Q(s', ·)`), the episode just stops here.
    pub episode_limit: bool,
}

impl StepOutcome {
    /// The episode is over, for either reason; the next call must be [`Env::reset`].
    #[must_use]
    pub fn done(&self) -> bool {
        self.terminated || self.episode_limit
    }
}

/// The sizes a learner needs to build its networks and buffers (pymarl's `get_env_info`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct EnvSpec {
    /// Number of agents `n`.
    pub n_agents: usize,
    /// Number of local actions `|A^i|` (the same for every agent).
    pub n_actions: usize,
    /// Length of one agent's observation vector.
    pub obs_dim: usize,
    /// Length of the global state vector.
    pub state_dim: usize,
    /// Maximum number of steps in an episode.
    pub episode_limit: usize,
}

/// Counters of the current episode, reset by [`Env::reset`].
///
/// Fields that do not apply to an environment stay zero. More fields may be added as new
/// environments arrive, hence `#[non_exhaustive]`; read them by name.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[non_exhaustive]
pub struct EnvInfo {
    /// Steps taken since the last reset.
    pub steps: usize,
    /// Predator–prey: prey captured (each capture pays the capture reward).
    pub captures: usize,
    /// Predator–prey: mis-captures, i.e. prey that exactly one catching agent stood next to
    /// (each pays the mis-capture punishment once).
    pub mis_captures: usize,
    /// Predator–prey: agents frozen by a capture.
    pub frozen_agents: usize,
    /// Predator–prey: moves that failed because the target cell was occupied.
    pub collisions: usize,
    /// SMAC-lite: the episode ended in a win (all enemies dead, an agent alive). Averaged
    /// over test episodes this is SMAC's `test_battle_won_mean`.
    pub battle_won: bool,
    /// SMAC-lite: agents dead so far.
    pub dead_allies: usize,
    /// SMAC-lite: enemies dead so far.
    pub dead_enemies: usize,
}

/// A cooperative multi-agent environment (pymarl's interface).
///
/// Contract:
/// - [`reset`](Env::reset) starts an episode; the dynamics draw randomness only from the
///   environment's own RNG seeded by `seed`, so an episode is a pure function of the seed
///   and the actions.
/// - [`step`](Env::step) takes one action per agent. An action that is out of range or not
///   available, a joint action of the wrong length, or a step after the episode ended is
///   an [`EnvError`] and leaves the environment unchanged — never silently replaced.
/// - Buffer-writing methods panic if the buffer length or agent index is wrong: that is a
///   programming error of the caller, not user input.
///
/// The trait is object-safe and `Send`, so a runner can hold a `Box<dyn Env>` and move it
/// to a worker thread.
pub trait Env: Send {
    /// Number of agents `n`.
    fn n_agents(&self) -> usize;
    /// Number of local actions per agent.
    fn n_actions(&self) -> usize;
    /// Length of one agent's observation.
    fn obs_dim(&self) -> usize;
    /// Length of the global state.
    fn state_dim(&self) -> usize;
    /// Maximum number of steps in an episode (the step that reaches it is truncated).
    fn episode_limit(&self) -> usize;

    /// Starts a new episode whose randomness is seeded by `seed`.
    fn reset(&mut self, seed: u64);

    /// Applies the joint action `actions` (one entry per agent) and returns the team reward
    /// and whether the episode ended.
    ///
    /// # Errors
    /// [`EnvError`] if the joint action is invalid or the episode is not running; the
    /// environment is then unchanged.
    fn step(&mut self, actions: &[usize]) -> Result<StepOutcome, EnvError>;

    /// Writes agent `agent`'s observation into `out` (length [`obs_dim`](Env::obs_dim)).
    fn obs_into(&self, agent: usize, out: &mut [f32]);

    /// Writes the global state into `out` (length [`state_dim`](Env::state_dim)).
    fn state_into(&self, out: &mut [f32]);

    /// Writes agent `agent`'s available-action mask into `out` (length
    /// [`n_actions`](Env::n_actions)); `true` means the action may be taken now.
    fn avail_actions_into(&self, agent: usize, out: &mut [bool]);

    /// Counters of the current episode.
    fn info(&self) -> EnvInfo;

    /// All sizes at once.
    fn spec(&self) -> EnvSpec {
        EnvSpec {
            n_agents: self.n_agents(),
            n_actions: self.n_actions(),
            obs_dim: self.obs_dim(),
            state_dim: self.state_dim(),
            episode_limit: self.episode_limit(),
        }
    }

    /// Agent `agent`'s observation as a new vector.
    fn obs(&self, agent: usize) -> Vec<f32> {
        let mut out = vec![0.0; self.obs_dim()];
        self.obs_into(agent, &mut out);
        out
    }

    /// The global state as a new vector.
    fn state(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.state_dim()];
        self.state_into(&mut out);
        out
    }

    /// Agent `agent`'s available-action mask as a new vector.
    fn avail_actions(&self, agent: usize) -> Vec<bool> {
        let mut out = vec![false; self.n_actions()];
        self.avail_actions_into(agent, &mut out);
        out
    }

    /// Writes every agent's observation into `out`, agent-major (`n_agents × obs_dim`).
    fn all_obs_into(&self, out: &mut [f32]) {
        let d = self.obs_dim();
        assert_eq!(
            out.len(),
            self.n_agents() * d,
            "all_obs_into: buffer has {} floats, expected n_agents × obs_dim = {} × {d}",
            out.len(),
            self.n_agents()
        );
        for (agent, chunk) in out.chunks_exact_mut(d.max(1)).enumerate() {
            self.obs_into(agent, chunk);
        }
    }

    /// Writes every agent's mask into `out`, agent-major (`n_agents × n_actions`).
    fn all_avail_actions_into(&self, out: &mut [bool]) {
        let a = self.n_actions();
        assert_eq!(
            out.len(),
            self.n_agents() * a,
            "all_avail_actions_into: buffer has {} entries, expected n_agents × n_actions = {} × {a}",
            out.len(),
            self.n_agents()
        );
        for (agent, chunk) in out.chunks_exact_mut(a.max(1)).enumerate() {
            self.avail_actions_into(agent, chunk);
        }
    }
}

/// Panics unless `out` has length `expected`; shared by the buffer-writing methods.
pub(crate) fn check_len(what: &str, found: usize, expected: usize) {
    assert_eq!(
        found, expected,
        "{what}: buffer has length {found}, expected {expected}"
    );
}

/// Panics unless `agent < n_agents`.
pub(crate) fn check_agent(what: &str, agent: usize, n_agents: usize) {
    assert!(
        agent < n_agents,
        "{what}: agent index {agent} out of range (n_agents = {n_agents})"
    );
}

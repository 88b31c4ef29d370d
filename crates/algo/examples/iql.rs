//! Adding a learner (docs/10-extending-learner.md): independent Q-learning, each agent
//! regressing its own utility on its own double-Q target, written against the
//! [`Learner`] trait and trained by the common [`Driver`] on the paper's matrix game.
//!
//! `cargo run -p ovi-algo --example iql` prints the learned utilities; under uniform
//! exploration IQL prefers `a2`/`a3` over the optimum `a1`, relative overgeneralisation.

use ovi_algo::batch::Batch;
use ovi_algo::buffer::{Episode, ReplayBuffer};
use ovi_algo::config::LearnerConfig;
use ovi_algo::learner::targets::masked_mean;
use ovi_algo::learner::unroll::{chosen, Unrolled};
use ovi_algo::learner::{agent, plain_batch, AgentActor, Driver, Learner, Loss, Stores};
use ovi_algo::runner::{run_episode, Actor};
use ovi_algo::{presets, seeds, TrainReport};
use ovi_envs::EnvSpec;
use ovi_mixers::RnnAgent;
use ovi_nn::{init::NnRng, Bound, ParamStore};
use ovi_tape::{Mat, Real, Tape};

/// IQL: the agents only, no mixer.
struct Iql {
    agent: RnnAgent,
    gamma: f64,
}

impl Learner for Iql {
    type Batch = Batch;

    fn build(cfg: &LearnerConfig, spec: EnvSpec, _seed: u64, rng: &mut NnRng) -> (Self, Stores) {
        let mut s = ParamStore::new();
        let agent = agent(&mut s, cfg, spec, rng);
        let gamma = cfg.gamma;
        (Iql { agent, gamma }, Stores::twin(s))
    }

    fn batch(&self, episodes: &[&Episode], spec: EnvSpec) -> Batch {
        plain_batch(episodes, spec)
    }

    /// `L = Σ m·Σᵢ (Qᵢ(τᵢ, aᵢ) − yᵢ)² / (n·Σ m)`, with
    /// `yᵢ = r + γ(1 − term)·Qᵢ^−(τ'ᵢ, argmax Qᵢ(τ'ᵢ, ·))`.
    fn loss(&self, tape: &mut Tape, p: &Bound, target: &ParamStore, batch: &Batch) -> Loss {
        // `true`: IQL reads the target agents (`u.tq`).
        let u = Unrolled::new(tape, p, target, &self.agent, None, true, batch);
        let (b, n) = (u.b, u.n);
        // Each agent's target utility at its own greedy next action, values only.
        let next = tape.no_grad(|tape| {
            let v = chosen(tape, &u.tq[1..], &u.greedy_next, b, n);
            tape.value(v).clone()
        });
        let g = self.gamma as Real;
        let y = Mat::from_shape_fn(next.dim(), |(r, i)| {
            batch.rewards[[r, 0]] + g * (1.0 - batch.terminated[[r, 0]]) * next[[r, i]]
        });
        let y = tape.constant(y);
        let q = chosen(tape, &u.q[..u.t], &batch.actions, b, n);
        let d = tape.sub(q, y);
        let d2 = tape.square(d);
        let per_step = tape.row_sums(d2);
        let sum = masked_mean(tape, per_step, u.mask, u.mask_sum);
        let total = tape.scale(sum, 1.0 / n as Real);
        let mut report = TrainReport::default();
        report.term(tape, "loss", total);
        Loss { total, report }
    }

    fn actor<'a>(&'a self, params: &'a ParamStore) -> Box<dyn Actor + 'a> {
        Box::new(AgentActor::new(&self.agent, params))
    }
}

/// Trains IQL for `updates` steps on the matrix game under uniform exploration; returns
/// the learner and the mean loss of the first and of the last 20 updates.
fn train(updates: u64) -> (Driver<Iql>, f64, f64) {
    let mut cfg = presets::config("matrix-ovi/qmix").expect("preset");
    cfg.learner.agent_hidden = 16;
    cfg.learner.lr = 5e-3;
    let mut env = cfg.env.build().expect("env");
    let spec = env.spec();
    let mut iql = Driver::<Iql>::new(&cfg.learner, spec, 0);
    let mut buffer = ReplayBuffer::new(cfg.learner.buffer_size);
    let mut losses = Vec::new();
    for k in 0..updates + 32 {
        let mut rng = seeds::rng(0, seeds::Stream::Explore, k);
        let (ep, _) = run_episode(env.as_mut(), &mut iql.actor(), k, 1.0, &mut rng).expect("step");
        buffer.push(ep);
        if buffer.can_sample(32) {
            let mut srng = seeds::rng(0, seeds::Stream::Sample, k);
            let episodes = buffer.sample(32, &mut srng);
            let report = iql.train_episodes(&episodes, spec, k + 1).expect("finite");
            losses.push(report.terms[0].1);
        }
    }
    let mean = |l: &[f64]| l.iter().sum::<f64>() / l.len() as f64;
    let (first, last) = (mean(&losses[..20]), mean(&losses[losses.len() - 20..]));
    (iql, first, last)
}

/// Each agent's utilities at the game's only state.
fn utilities(iql: &Driver<Iql>) -> Mat {
    let mut env = presets::config("matrix-ovi/qmix")
        .unwrap()
        .env
        .build()
        .unwrap();
    let spec = env.spec();
    env.reset(0);
    let mut obs = vec![0f32; spec.n_agents * spec.obs_dim];
    env.all_obs_into(&mut obs);
    let obs = Mat::from_shape_fn((spec.n_agents, spec.obs_dim), |(i, j)| {
        obs[i * spec.obs_dim + j] as Real
    });
    let mut actor = iql.actor();
    actor.reset(spec.n_agents);
    actor.utilities(&ovi_algo::batch::agent_inputs(&obs, None, spec))
}

fn main() {
    let (iql, first, last) = train(400);
    // The loss cannot fall below the spread of the payoff a partner's uniform play leaves
    // around each agent's mean, about 67 on this game.
    println!("IQL loss: {first:.3} over the first 20 updates, {last:.3} over the last 20");
    println!(
        "utilities (rows: agents; columns: a1 a2 a3):\n{:.2}",
        utilities(&iql)
    );
}

#[cfg(test)]
mod tests {
    /// Under uniform play `Qᵢ(a1)` tends to the mean of (8, −12, −12), −5.3, and
    /// `Qᵢ(a2)`, `Qᵢ(a3)` to −2: IQL learns to avoid the optimum.
    #[test]
    fn iql_trains_through_the_driver_and_shows_relative_overgeneralisation() {
        let (iql, first, last) = super::train(400);
        assert!(first.is_finite() && last.is_finite());
        let q = super::utilities(&iql);
        for i in 0..2 {
            assert!(q[[i, 0]] < q[[i, 1]].min(q[[i, 2]]), "agent {i}: {q}");
        }
        // The driver copied the targets at episodes 200 and 400.
        assert_eq!(iql.last_target_update(), 400);
    }
}

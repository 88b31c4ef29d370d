//! VDN, QMIX and QPLEX: agents and a factored head `Q_tot`, trained on the double-Q TD
//! loss `L_TD = Σ m·(Q_tot(s_t, a_t) − y)² / Σ m` with
//! `y = r + γ(1 − term)·Q_tot^−(s_{t+1}, argmax_a Q(τ_{t+1}, a))`.

use super::heads::{FactoredTd, Head};
use super::targets::masked_mean;
use super::unroll::Unrolled;
use super::{agent, plain_batch, AgentActor, Learner, Loss, Stores, TrainReport};
use crate::batch::Batch;
use crate::buffer::Episode;
use crate::config::{Algo, LearnerConfig};
use crate::eval::{deep_tables, MatrixTables, Parts};
use crate::runner::Actor;
use ovi_envs::{Env, EnvSpec};
use ovi_mixers::RnnAgent;
use ovi_nn::{init::NnRng, Bound, ParamStore};
use ovi_tape::Tape;

/// A factored learner: VDN (`Σ qᵢ`), QMIX or QPLEX.
#[derive(Clone, Debug)]
pub struct Factored {
    agent: RnnAgent,
    head: Head,
    gamma: f64,
}

impl Factored {
    /// The agents `Qᵢ(τᵢ, ·)`.
    pub fn agent(&self) -> &RnnAgent {
        &self.agent
    }

    /// The factored head.
    pub fn head(&self) -> &Head {
        &self.head
    }
}

impl Learner for Factored {
    type Batch = Batch;

    fn build(cfg: &LearnerConfig, spec: EnvSpec, _seed: u64, rng: &mut NnRng) -> (Self, Stores) {
        let mut s = ParamStore::new();
        let agent = agent(&mut s, cfg, spec, rng);
        let head = match cfg.algo {
            Algo::Vdn => Head::Vdn,
            Algo::Qplex => Head::qplex(&mut s, cfg, spec, rng),
            _ => Head::qmix(&mut s, cfg, spec, rng),
        };
        let gamma = cfg.gamma;
        (Factored { agent, head, gamma }, Stores::twin(s))
    }

    fn batch(&self, episodes: &[&Episode], spec: EnvSpec) -> Batch {
        plain_batch(episodes, spec)
    }

    fn loss(&self, tape: &mut Tape, p: &Bound, target: &ParamStore, batch: &Batch) -> Loss {
        let u = Unrolled::new(tape, p, target, &self.agent, None, true, batch);
        let td = FactoredTd::new(tape, p, target, &self.head, None, batch, &u, self.gamma);
        let mut report = TrainReport::default();
        let l_td = masked_mean(tape, td.td2, u.mask, u.mask_sum);
        report.term(tape, "loss_td", l_td);
        td.finish(tape, l_td, batch, &mut report);
        Loss {
            total: l_td,
            report,
        }
    }

    fn actor<'a>(&'a self, params: &'a ParamStore) -> Box<dyn Actor + 'a> {
        Box::new(AgentActor::new(&self.agent, params))
    }

    fn matrix_tables(
        &self,
        params: &ParamStore,
        env: &mut dyn Env,
        joint_actions: Vec<Vec<usize>>,
        payoff: Vec<f64>,
    ) -> MatrixTables {
        let parts = Parts {
            agent: &self.agent,
            head: Some(&self.head),
            joint: None,
            instructor: None,
        };
        deep_tables(params, parts, env, joint_actions, payoff)
    }
}

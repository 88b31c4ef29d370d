//! CW-QMIX and OW-QMIX (weighted QMIX): QMIX's TD loss weighted per sample, plus an
//! unconstrained central `Q*` (its own agents and mixer) that supplies the TD target:
//! `y = r + γ(1 − term)·Q*^−(s_{t+1}, argmax_a Q(τ_{t+1}, a))`,
//! `L = Σ m·w·(Q_tot − y)² / Σ m + Σ m·(Q* − y)² / Σ m`.
//!
//! CW-QMIX: `w = 1` on the greedy joint action or where `y > Q*^−(s, â)`, else α;
//! OW-QMIX: `w = 1` where `Q_tot < y`, else α.

use super::heads::{FactoredTd, Head, Joint};
use super::targets::masked_mse;
use super::unroll::Unrolled;
use super::weights::{reference_weight, underestimate_weight, weight_one_fraction, weighted_mean};
use super::{agent, plain_batch, AgentActor, Learner, Loss, Stores, TrainReport};
use crate::batch::Batch;
use crate::buffer::Episode;
use crate::config::{Algo, LearnerConfig, OmegaRule};
use crate::eval::{deep_tables, MatrixTables, Parts};
use crate::runner::Actor;
use ovi_envs::{Env, EnvSpec};
use ovi_mixers::RnnAgent;
use ovi_nn::{init::NnRng, Bound, ParamStore};
use ovi_tape::{Real, Tape};

/// Which samples keep full weight.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Weighting {
    /// CW-QMIX: the greedy joint action, or a target above `Q*` of it.
    Central,
    /// OW-QMIX: where `Q_tot` under-estimates the target.
    Optimistic,
}

/// A weighted QMIX learner.
#[derive(Clone, Debug)]
pub struct Wqmix {
    agent: RnnAgent,
    head: Head,
    central: Joint,
    weighting: Weighting,
    w_alpha: f64,
    gamma: f64,
}

impl Wqmix {
    /// The agents.
    pub fn agent(&self) -> &RnnAgent {
        &self.agent
    }

    /// The QMIX head.
    pub fn head(&self) -> &Head {
        &self.head
    }

    /// The central `Q*`.
    pub fn central(&self) -> &Joint {
        &self.central
    }
}

impl Learner for Wqmix {
    type Batch = Batch;

    fn build(cfg: &LearnerConfig, spec: EnvSpec, _seed: u64, rng: &mut NnRng) -> (Self, Stores) {
        let mut s = ParamStore::new();
        let agent = agent(&mut s, cfg, spec, rng);
        let head = Head::qmix(&mut s, cfg, spec, rng);
        let central = Joint::central(&mut s, cfg, spec, rng);
        let weighting = match cfg.algo {
            Algo::OwQmix => Weighting::Optimistic,
            _ => Weighting::Central,
        };
        let l = Wqmix {
            agent,
            head,
            central,
            weighting,
            w_alpha: cfg.wqmix.w_alpha,
            gamma: cfg.gamma,
        };
        (l, Stores::twin(s))
    }

    fn batch(&self, episodes: &[&Episode], spec: EnvSpec) -> Batch {
        plain_batch(episodes, spec)
    }

    fn loss(&self, tape: &mut Tape, p: &Bound, target: &ParamStore, batch: &Batch) -> Loss {
        let central_agent = self.central.central_agent();
        let u = Unrolled::new(tape, p, target, &self.agent, central_agent, false, batch);
        let j = Some(&self.central);
        let td = FactoredTd::new(tape, p, target, &self.head, j, batch, &u, self.gamma);
        let mut report = TrainReport::default();
        let alpha = self.w_alpha as Real;
        let w = match self.weighting {
            Weighting::Optimistic => underestimate_weight(&td.q_tot, &td.y, alpha),
            Weighting::Central => {
                let (c, g) = (&self.central, &u.greedy_now);
                let rule = OmegaRule::Either;
                reference_weight(tape, target, c, batch, &u, g, &td.y, alpha, rule)
            }
        };
        report.diagnostic("w_one_frac", weight_one_fraction(&w, batch));
        let l_qmix = weighted_mean(tape, td.td2, w, &u);
        let acts = &batch.actions;
        let q_star = self
            .central
            .forward(tape, p, batch, u.qc_now(), acts, u.s_now);
        let l_central = masked_mse(tape, q_star, td.y_c, u.mask, u.mask_sum);
        report.term(tape, "loss_qmix", l_qmix);
        report.term(tape, "loss_central", l_central);
        let total = tape.add(l_qmix, l_central);
        td.finish(tape, total, batch, &mut report);
        Loss { total, report }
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
            joint: Some(&self.central),
            instructor: None,
        };
        deep_tables(params, parts, env, joint_actions, payoff)
    }
}

//! Tabular OVI for one-step matrix games (docs/reference/algorithms.md §4), the teaching reference.
//!
//! With γ = 0 the paper's Eq. 1–6 become, for a sampled joint action `a` and reward `r`:
//!
//! - joint value (Eq. 3/6): `Q_jt[a] ← (1 − α)·Q_jt[a] + α·r`;
//! - instructors (Eq. 4): `δᵢ = r − Q_I^i[aᵢ]`, `Q_I^i[aᵢ] ← Q_I^i[aᵢ] + α·δᵢ` if `δᵢ ≥ 0`,
//!   else `+ α·β·δᵢ`.
//!
//! Under uniform exploration the fixed point of `Q_I^i[aᵢ]` is the β-weighted mean of the
//! rewards it sees: `(Σ₊ r + β Σ₋ r) / (n₊ + β n₋)` over rewards above and below it. On the
//! paper's game at β = 0.1, agent i's `a1` entry settles at `(8 + 2β(−12))/(1 + 2β) = 4.67`
//! against 4.0 for `a2` and `a3`: the instructors still prefer the optimum.

use crate::batch::Batch;
use crate::buffer::Episode;
use crate::eval::MatrixTables;
use crate::learner::{NonFiniteLoss, TrainReport};
use crate::run::RunLearner;
use crate::runner::Actor;
use ovi_envs::{Env, EnvSpec};
use ovi_nn::checkpoint::{load_prefixed, save_prefixed};
use ovi_nn::{CheckpointError, ParamId, ParamStore};
use ovi_tape::{Mat, Real};
use std::any::Any;
use std::path::Path;

/// The tables of tabular OVI, stored as parameters (`tabular.q_jt`, `tabular.instructor`)
/// so they checkpoint like any learner.
#[derive(Clone, Debug)]
pub struct TabularOvi {
    /// `q_jt: 1 × |A|ⁿ` (joint actions in row-major order) and `instructor: n × |A|`.
    pub params: ParamStore,
    q_jt: ParamId,
    instructor: ParamId,
    alpha: Real,
    beta: Real,
    spec: EnvSpec,
}

impl TabularOvi {
    /// Zero tables for a matrix game of sizes `spec`.
    pub fn new(spec: EnvSpec, alpha: f64, beta: f64) -> Self {
        let (n, na) = (spec.n_agents, spec.n_actions);
        let joint = na.pow(n as u32);
        let mut params = ParamStore::new();
        let q_jt = params.add("tabular.q_jt", &[joint], Mat::zeros((1, joint)));
        let instructor = params.add("tabular.instructor", &[n, na], Mat::zeros((n, na)));
        TabularOvi {
            params,
            q_jt,
            instructor,
            alpha: alpha as Real,
            beta: beta as Real,
            spec,
        }
    }

    /// The flat index of a joint action (agent 0 most significant).
    pub fn joint_index(&self, actions: &[usize]) -> usize {
        actions.iter().fold(0, |k, &a| k * self.spec.n_actions + a)
    }

    /// `Q_jt` over every joint action.
    pub fn q_jt(&self) -> &Mat {
        self.params.value(self.q_jt)
    }

    /// `Q_I^i[a]`, `n × |A|`.
    pub fn instructors(&self) -> &Mat {
        self.params.value(self.instructor)
    }

    /// One sweep of Eq. 3 and Eq. 4 over the batch's (one-step) samples, in order.
    /// Returns the mean absolute instructor TD error.
    pub fn train(&mut self, batch: &Batch) -> f64 {
        let n = self.spec.n_agents;
        let (alpha, beta) = (self.alpha, self.beta);
        let mut abs_delta = 0.0;
        let mut count = 0usize;
        for t in 0..batch.t {
            for b in 0..batch.b {
                if batch.mask[[t * batch.b + b, 0]] == 0.0 {
                    continue;
                }
                let r = batch.rewards[[t * batch.b + b, 0]];
                let a = &batch.actions[t][b * n..(b + 1) * n];
                let k = self.joint_index(a);
                let q = self.params.value_mut(self.q_jt);
                q[[0, k]] = (1.0 - alpha) * q[[0, k]] + alpha * r;
                let qi = self.params.value_mut(self.instructor);
                for (i, &ai) in a.iter().enumerate() {
                    let delta = r - qi[[i, ai]];
                    qi[[i, ai]] += if delta >= 0.0 {
                        alpha * delta
                    } else {
                        alpha * beta * delta
                    };
                    abs_delta += delta.abs() as f64;
                    count += 1;
                }
            }
        }
        abs_delta / count.max(1) as f64
    }
}

/// An actor acting on the instructors' tables: each agent's utilities are its instructor's
/// values (the agent's identity is the last one-hot block of its input).
pub struct TabularActor<'a>(pub &'a TabularOvi);

impl Actor for TabularActor<'_> {
    fn reset(&mut self, _n_agents: usize) {}

    fn utilities(&mut self, inputs: &Mat) -> Mat {
        let (n, na) = (self.0.spec.n_agents, self.0.spec.n_actions);
        let w = inputs.ncols();
        let table = self.0.instructors();
        Mat::from_shape_fn((inputs.nrows(), na), |(r, j)| {
            let i = (0..n)
                .find(|&i| inputs[[r, w - n + i]] == 1.0)
                .unwrap_or(r % n);
            table[[i, j]]
        })
    }
}

/// Tabular OVI in a run: its update is the sweep of Eq. 3 and Eq. 4 (no tape, no
/// optimiser, no target tables), reported as `loss` and `instructor_abs_td`.
impl RunLearner for TabularOvi {
    fn train_episodes(
        &mut self,
        episodes: &[&Episode],
        spec: EnvSpec,
        _episode: u64,
    ) -> Result<TrainReport, NonFiniteLoss> {
        let d = self.train(&Batch::from_episodes(episodes, spec));
        Ok(TrainReport {
            terms: vec![("loss", d), ("instructor_abs_td", d)],
            grad_norm: 0.0,
            diagnostics: vec![],
            ..TrainReport::default()
        })
    }

    fn actor(&self) -> Box<dyn Actor + '_> {
        Box::new(TabularActor(self))
    }

    fn uniform_z_actor(&self) -> Option<Box<dyn Actor + '_>> {
        None
    }

    fn noise_dim(&self) -> Option<usize> {
        None
    }

    fn end_rollout(&mut self, _episodes: &[&Episode]) {}

    fn last_target_update(&self) -> u64 {
        0
    }

    fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        save_prefixed(dir.join("params.safetensors"), &[("", &self.params)])
    }

    fn load(&mut self, dir: &Path, _last_target_update: u64) -> Result<(), CheckpointError> {
        load_prefixed(
            dir.join("params.safetensors"),
            &mut [("", &mut self.params)],
        )
    }

    /// The instructors' tables as the utilities, and the joint table.
    fn matrix_tables(
        &self,
        _env: &mut dyn Env,
        joint_actions: Vec<Vec<usize>>,
        payoff: Vec<f64>,
    ) -> MatrixTables {
        let mut t = MatrixTables::from_utilities(self.instructors(), joint_actions, payoff);
        t.q_jt = Some(self.q_jt().iter().map(|&x| x as f64).collect());
        t.instructors = Some(t.utilities.clone());
        t
    }

    fn as_any(&self) -> &dyn Any {
        self
    }
}

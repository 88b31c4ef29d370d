//! QMIX-OVI and QPLEX-OVI: a factored learner (QMIX or QPLEX) with a joint action value
//! `Q^jt(s, a)` and optimistic value instructors `Q_I^i(s, aᵢ)` (the paper's Eq. 1–12).
//!
//! - Eq. 1–3 are the tabular updates of the instructors and of `Q^jt`; Eq. 4–6 make them
//!   practical: the instructors take full steps on positive TD errors and β-weighted
//!   steps on negative ones (Eq. 4), against the target
//!   `y = r + γ·Q^jt(s_{t+1}, â_{t+1})`, `â_{t+1} = argmax Q^total(τ_{t+1}, ·)` (Eq. 5,
//!   double Q over the agents' greedy actions), and `Q^jt` regresses on the same `y`
//!   (Eq. 6). As losses: `L_opt = Σ m·wᵢ·(y − Q_I^i(s, aᵢ))² / Σ m`, `wᵢ = 1` if `δᵢ ≥ 0`
//!   else β, and `L_TD^jt = Σ m·(Q^jt(s, a) − y)² / Σ m`.
//! - Eq. 7: the instructors' policy `π_I^i = softmax(Q_I^i(s, ·) / T)`, `T` =
//!   `instructor_temperature` (1 in the paper); its mode is the suggested action `â_t^i`.
//! - Eq. 8, the global instructive constraint (QMIX-OVI): `L_g = Σ m·ω·(Q_tot − y)² / Σ m`,
//!   `ω = 1` on the suggested joint action or where `y > Q^jt(s, â)`, else λ.
//! - Eq. 9–10, the local instructive constraint (QPLEX-OVI):
//!   `L_l = Σᵢ KL(πᵢ(·|τᵢ) ‖ π_I^i(·|s))`, `πᵢ = softmax(Qᵢ)`, `π_I` held constant.
//! - Eq. 11: QMIX-OVI minimises `L_TD^jt + L_g + L_opt`; Eq. 12: QPLEX-OVI minimises
//!   `L_TD + L_TD^jt + kl_coef·L_l + L_opt`.
//!
//! docs/05-ovi.md walks through the same equations.

use super::heads::{FactoredTd, Head, Joint};
use super::targets::{masked_mean, masked_mse};
use super::unroll::Unrolled;
use super::weights::{reference_weight, weight_one_fraction, weighted_mean};
use super::{agent, plain_batch, AgentActor, Learner, Loss, Stores, TrainReport};
use crate::batch::{argmax_masked, Batch};
use crate::buffer::Episode;
use crate::config::{Algo, InstructorInput, LearnerConfig, OviConfig};
use crate::eval::{deep_tables, MatrixTables, Parts};
use crate::runner::Actor;
use ovi_envs::{Env, EnvSpec};
use ovi_mixers::{Instructor, RnnAgent};
use ovi_nn::{init::NnRng, Bound, ParamStore};
use ovi_tape::{Mat, Real, Tape, Var};

/// Which instructive constraint ties the factored learner to the instructors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Constraint {
    /// Eq. 8 (QMIX-OVI): the ω-weighted TD loss of `Q_tot`.
    Global,
    /// Eq. 9–10 (QPLEX-OVI): the KL between the agents' and the instructors' policies.
    Local,
}

/// An OVI learner.
#[derive(Clone, Debug)]
pub struct Ovi {
    agent: RnnAgent,
    head: Head,
    joint: Joint,
    instructor: Instructor,
    constraint: Constraint,
    cfg: OviConfig,
    gamma: f64,
}

impl Ovi {
    /// The agents.
    pub fn agent(&self) -> &RnnAgent {
        &self.agent
    }

    /// The factored head (QMIX or QPLEX).
    pub fn head(&self) -> &Head {
        &self.head
    }

    /// The joint value `Q^jt`.
    pub fn joint(&self) -> &Joint {
        &self.joint
    }

    /// The instructors.
    pub fn instructor(&self) -> &Instructor {
        &self.instructor
    }
}

impl Learner for Ovi {
    type Batch = Batch;

    fn build(cfg: &LearnerConfig, spec: EnvSpec, _seed: u64, rng: &mut NnRng) -> (Self, Stores) {
        let mut s = ParamStore::new();
        let agent = agent(&mut s, cfg, spec, rng);
        let (head, constraint) = match cfg.algo {
            Algo::QplexOvi => (Head::qplex(&mut s, cfg, spec, rng), Constraint::Local),
            _ => (Head::qmix(&mut s, cfg, spec, rng), Constraint::Global),
        };
        let joint = Joint::ovi(&mut s, cfg, spec, rng);
        let inp = instructor_in_dim(cfg.ovi.instructor_input, spec);
        let hidden = cfg.ovi.instructor_hidden;
        let instructor = Instructor::new(&mut s, "instructor", inp, hidden, spec.n_actions, rng);
        let l = Ovi {
            agent,
            head,
            joint,
            instructor,
            constraint,
            cfg: cfg.ovi.clone(),
            gamma: cfg.gamma,
        };
        (l, Stores::twin(s))
    }

    fn batch(&self, episodes: &[&Episode], spec: EnvSpec) -> Batch {
        plain_batch(episodes, spec)
    }

    fn loss(&self, tape: &mut Tape, p: &Bound, target: &ParamStore, batch: &Batch) -> Loss {
        let central_agent = self.joint.central_agent();
        let u = Unrolled::new(tape, p, target, &self.agent, central_agent, false, batch);
        // y of Eq. 5 from the target Q^jt at the agents' greedy next actions.
        let j = Some(&self.joint);
        let td = FactoredTd::new(tape, p, target, &self.head, j, batch, &u, self.gamma);
        let mut report = TrainReport::default();
        let (b, n, t) = (u.b, u.n, u.t);
        let actions = &batch.actions;

        // L_TD^jt (Eq. 6 as a regression): the joint value regressed on y.
        let q_jt = self
            .joint
            .forward(tape, p, batch, u.qc_now(), actions, u.s_now);
        let l_td_jt = masked_mse(tape, q_jt, td.y_c, u.mask, u.mask_sum);

        // The instructors Q_I^i(s_t, ·) on every agent-step, rows ((t·B + b)·n + i).
        let rest = tape.constant(instructor_rest(batch, self.cfg.instructor_input));
        let q_i = self.instructor.forward_factored(tape, p, u.s_now, rest, n);
        let q_i_v = tape.value(q_i).clone();
        let flat_actions: Vec<usize> = actions.iter().flatten().copied().collect();
        let q_i_taken = tape.gather(q_i, &flat_actions);

        // L_opt (Eq. 4 as a regression): δᵢ = y − Q_I^i(s, aᵢ), weight 1 if δᵢ ≥ 0 else β.
        let y = &td.y;
        let y_rep = Mat::from_shape_fn((t * b * n, 1), |(r, _)| y[[r / n, 0]]);
        let mask_rep = Mat::from_shape_fn((t * b * n, 1), |(r, _)| batch.mask[[r / n, 0]]);
        let y_rep_c = tape.constant(y_rep);
        let delta = tape.sub(y_rep_c, q_i_taken);
        let beta = self.cfg.beta as Real;
        let w_i = tape
            .value(delta)
            .mapv(|d| if d >= 0.0 { 1.0 } else { beta });
        let w_c = tape.constant(w_i);
        let mask_rep_c = tape.constant(mask_rep);
        let d2 = tape.square(delta);
        let wd2 = tape.mul(d2, w_c);
        let l_opt = masked_mean(tape, wd2, mask_rep_c, u.mask_sum);

        // Suggested actions â_t^i: the mode of π_I^i (Eq. 7) over the available actions.
        let suggested: Vec<Vec<usize>> = (0..t)
            .map(|k| argmax_masked(&instructor_rows(&q_i_v, k, b * n), &batch.avail[k]))
            .collect();
        let agree = agreement(&suggested, &u.greedy_now, batch, n);
        report.diagnostic("instructor_agreement", agree);

        let total = match self.constraint {
            Constraint::Global => {
                // Eq. 8: ω = 1 on the suggested joint action or where y beats Q^jt of it
                // (`learner.ovi.omega` can keep one clause only, as an ablation).
                let (lambda, rule) = (self.cfg.lambda as Real, self.cfg.omega);
                let (j, s) = (&self.joint, &suggested);
                let omega = reference_weight(tape, target, j, batch, &u, s, y, lambda, rule);
                report.diagnostic("omega_one_frac", weight_one_fraction(&omega, batch));
                let l_g = weighted_mean(tape, td.td2, omega, &u);
                report.term(tape, "loss_td_jt", l_td_jt);
                report.term(tape, "loss_g", l_g);
                report.term(tape, "loss_opt", l_opt);
                // Eq. 11.
                let s = tape.add(l_td_jt, l_g);
                tape.add(s, l_opt)
            }
            Constraint::Local => {
                let l_td = masked_mean(tape, td.td2, u.mask, u.mask_sum);
                let temperature = self.cfg.instructor_temperature as Real;
                let l_l = local_constraint(tape, &u, batch, &q_i_v, temperature);
                let l_l_scaled = tape.scale(l_l, self.cfg.kl_coef as Real);
                let kl_value = tape.scalar_value(l_l) as f64;
                report.diagnostic("kl_mean", kl_value / n as f64);
                report.term(tape, "loss_td", l_td);
                report.term(tape, "loss_td_jt", l_td_jt);
                report.term(tape, "loss_l", l_l);
                report.term(tape, "loss_opt", l_opt);
                // Eq. 12.
                let s1 = tape.add(l_td, l_td_jt);
                let s2 = tape.add(s1, l_l_scaled);
                tape.add(s2, l_opt)
            }
        };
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
            joint: Some(&self.joint),
            instructor: Some((&self.instructor, self.cfg.instructor_input)),
        };
        deep_tables(params, parts, env, joint_actions, payoff)
    }
}

/// Eq. 9–10: `L_l = Σ m·Σᵢ KL(πᵢ(·|τᵢ) ‖ π_I^i(·|s)) / Σ m` over the available actions,
/// the instructors' policy `softmax(Q_I / T)` a constant (`x / 1` is `x` exactly, so
/// `T` = 1 is the paper's Eq. 7 bit for bit).
fn local_constraint(
    tape: &mut Tape,
    u: &Unrolled,
    batch: &Batch,
    q_i_v: &Mat,
    temperature: Real,
) -> Var {
    let (b, n) = (u.b, u.n);
    let mut per_t = Vec::with_capacity(u.t);
    for k in 0..u.t {
        let avail = &batch.avail[k];
        let mut rows = instructor_rows(q_i_v, k, b * n);
        rows.mapv_inplace(|q| q / temperature);
        let log_pi_i = tape.constant(log_softmax_values(&rows, avail));
        let log_pi = tape.log_softmax(u.q[k], Some(avail));
        let pi = tape.softmax(u.q[k], Some(avail));
        let diff = tape.sub(log_pi, log_pi_i);
        let prod = tape.mul(pi, diff);
        let kl_i = tape.row_sums(prod);
        let kl_b = tape.reshape(kl_i, b, n);
        per_t.push(tape.row_sums(kl_b));
    }
    let kl = tape.concat_rows(&per_t);
    masked_mean(tape, kl, u.mask, u.mask_sum)
}

/// The instructors' values at step `k` (`rows = B·n` per step).
fn instructor_rows(q_i_v: &Mat, k: usize, rows: usize) -> Mat {
    q_i_v
        .slice(ndarray::s![k * rows..(k + 1) * rows, ..])
        .to_owned()
}

/// The width of the instructors' input: `[s, oᵢ, onehot(i)]` or `[s, onehot(i)]`.
pub fn instructor_in_dim(input: InstructorInput, spec: EnvSpec) -> usize {
    match input {
        InstructorInput::StateObsId => spec.state_dim + spec.obs_dim + spec.n_agents,
        InstructorInput::StateId => spec.state_dim + spec.n_agents,
    }
}

/// The per-agent part of the instructors' inputs for every agent-step, rows
/// `((t·B + b)·n + i)`: `[o_t^i, onehot(i)]` or `[onehot(i)]` (the state `s_t` is given
/// once per sample, see `Instructor::forward_factored`).
pub fn instructor_rest(batch: &Batch, input: InstructorInput) -> Mat {
    let (b, n) = (batch.b, batch.spec.n_agents);
    let od = batch.spec.obs_dim;
    let with_obs = input == InstructorInput::StateObsId;
    let width = if with_obs { od } else { 0 } + n;
    let mut x = Mat::zeros((batch.t * b * n, width));
    for k in 0..batch.t {
        for e in 0..b {
            for i in 0..n {
                let mut row = x.row_mut((k * b + e) * n + i);
                let mut c = 0;
                if with_obs {
                    for j in 0..od {
                        row[j] = batch.obs[k][[e * n + i, j]];
                    }
                    c = od;
                }
                row[c + i] = 1.0;
            }
        }
    }
    x
}

/// Fraction of real agent-steps on which the instructor's suggestion equals the agent's
/// greedy action (a shard's count over the whole batch's real agent-steps).
fn agreement(suggested: &[Vec<usize>], greedy: &[Vec<usize>], batch: &Batch, n: usize) -> f64 {
    let (mask, b) = (&batch.mask, batch.b);
    let (mut same, mut total) = (0usize, 0usize);
    for (k, (s, g)) in suggested.iter().zip(greedy).enumerate() {
        for r in 0..b * n {
            if mask[[k * b + r / n, 0]] > 0.0 {
                total += 1;
                same += (s[r] == g[r]) as usize;
            }
        }
    }
    if let Some(whole) = batch.whole {
        total = whole.mask_sum as usize * n;
    }
    if total > 0 {
        same as f64 / total as f64
    } else {
        0.0
    }
}

/// Masked log-softmax of values (0 at masked entries), as the tape's `log_softmax`.
fn log_softmax_values(x: &Mat, avail: &ndarray::Array2<bool>) -> Mat {
    let mut out = Mat::zeros(x.dim());
    for r in 0..x.nrows() {
        let m = (0..x.ncols())
            .filter(|&j| avail[[r, j]])
            .map(|j| x[[r, j]])
            .fold(Real::NEG_INFINITY, Real::max);
        let z: Real = (0..x.ncols())
            .filter(|&j| avail[[r, j]])
            .map(|j| (x[[r, j]] - m).exp())
            .sum();
        let lz = z.ln() + m;
        for j in 0..x.ncols() {
            if avail[[r, j]] {
                out[[r, j]] = x[[r, j]] - lz;
            }
        }
    }
    out
}

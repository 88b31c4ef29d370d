//! One gradient step of a deep learner (algorithms.md §1, §3, §4): unroll the agents over
//! the batch on the tape, compute the double-Q targets in no-grad mode, assemble the
//! algorithm's loss ([`super::losses`]), backward, clip, and step the optimiser.

use super::{Joint, Learner, Mixer};
use crate::batch::{argmax_masked, max_masked, Batch};
use crate::config::Algo;
use ndarray::Array2;
use ovi_mixers::RnnAgent;
use ovi_nn::{clip_grad_norm, Bound};
use ovi_tape::{Mat, Real, Tape, Var};

/// What one update did: every loss term by name, the pre-clip gradient norm, and the
/// diagnostics a researcher inspects (OVI: fraction of ω = 1, mean KL, agreement).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainReport {
    /// Loss terms, `("loss", total)` first.
    pub terms: Vec<(&'static str, f64)>,
    /// Global L2 norm of the gradient before clipping.
    pub grad_norm: f64,
    /// Algorithm-specific diagnostics.
    pub diagnostics: Vec<(&'static str, f64)>,
}

/// An update produced a non-finite loss; no parameter was changed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("non-finite loss term `{term}` = {value}")]
pub struct NonFiniteLoss {
    /// The loss term's name.
    pub term: &'static str,
    /// Its value.
    pub value: f64,
}

/// Everything computed once per batch that the loss assembly reads.
pub(crate) struct Unrolled {
    /// Batch sizes.
    pub b: usize,
    pub t: usize,
    pub n: usize,
    /// Online utilities per step `t ∈ 0..=T` (on the tape), and their values.
    pub q: Vec<Var>,
    pub qv: Vec<Mat>,
    /// Online agent hidden states after each step (QTRAN's encoder input).
    pub h: Vec<Var>,
    /// Target utilities per step, values only.
    pub tq: Vec<Var>,
    /// Target hidden states (QTRAN's target).
    pub th: Vec<Var>,
    /// Online and target central utilities per step (when the joint value is central).
    pub qc: Vec<Var>,
    pub tqc: Vec<Var>,
    /// Greedy online actions at `t + 1` (double-Q) and at `t`, per step `t ∈ 0..T`.
    pub greedy_next: Vec<Vec<usize>>,
    pub greedy_now: Vec<Vec<usize>>,
    /// States `s_t` and `s_{t+1}` stacked for `t ∈ 0..T` (`T·B × S` constants).
    pub s_now: Var,
    pub s_next: Var,
    /// The mask `T·B × 1` (constant) and its sum.
    pub mask: Var,
    pub mask_sum: Real,
}

impl Learner {
    /// One update on `batch`; `episode` is the number of training episodes collected so
    /// far (the target networks are copied every `target_update_interval` episodes).
    ///
    /// On a non-finite loss no parameter changes and the error names the term.
    pub fn train(&mut self, batch: &Batch, episode: u64) -> Result<TrainReport, NonFiniteLoss> {
        let mut tape = std::mem::take(&mut self.tape);
        let result = self.train_on(&mut tape, batch);
        tape.clear();
        self.tape = tape;
        let report = result?;
        if episode.saturating_sub(self.last_target_update) >= self.cfg.target_update_interval {
            self.update_targets();
            self.last_target_update = episode;
        }
        Ok(report)
    }

    fn train_on(&mut self, tape: &mut Tape, batch: &Batch) -> Result<TrainReport, NonFiniteLoss> {
        tape.clear();
        tape.set_grad_enabled(true);
        let p = self.params.bind(tape);
        let u = self.unroll(tape, &p, batch);
        let (loss, mut report) = super::losses::assemble(self, tape, &p, batch, &u);
        for &(term, value) in &report.terms {
            if !value.is_finite() {
                return Err(NonFiniteLoss { term, value });
            }
        }
        tape.backward(loss);
        let mut grads = self.params.grads(tape, &p);
        let norm = clip_grad_norm(&mut grads, self.cfg.grad_clip as Real) as f64;
        if !norm.is_finite() {
            return Err(NonFiniteLoss {
                term: "grad_norm",
                value: norm,
            });
        }
        self.opt.step(&mut self.params, &grads);
        report.grad_norm = norm;
        Ok(report)
    }

    /// The agents' (and central agents') unrolls, online on the tape and target in
    /// no-grad mode, and the greedy actions.
    fn unroll(&self, tape: &mut Tape, p: &Bound, batch: &Batch) -> Unrolled {
        let (b, t, n) = (batch.b, batch.t, batch.spec.n_agents);
        let stacked: Vec<Mat> = (0..=t).map(|k| batch.agent_inputs(k)).collect();
        let views: Vec<_> = stacked.iter().map(|m| m.view()).collect();
        let inputs =
            tape.constant(ndarray::concatenate(ndarray::Axis(0), &views).expect("equal widths"));
        let (q, h) = unroll_agent(tape, p, &self.nets.agent, inputs, b * n);
        let qv: Vec<Mat> = q.iter().map(|&v| tape.value(v).clone()).collect();
        let central_agent = match &self.nets.joint {
            Some(Joint::Central { agent, .. }) => Some(agent),
            _ => None,
        };
        let qc = central_agent.map_or_else(Vec::new, |a| unroll_agent(tape, p, a, inputs, b * n).0);

        let prev = tape.set_grad_enabled(false);
        let tp = self.target.bind(tape);
        let (tq, th) = unroll_agent(tape, &tp, &self.nets.agent, inputs, b * n);
        let tqc =
            central_agent.map_or_else(Vec::new, |a| unroll_agent(tape, &tp, a, inputs, b * n).0);
        tape.set_grad_enabled(prev);

        let greedy_next = (0..t)
            .map(|k| argmax_masked(&qv[k + 1], &batch.avail[k + 1]))
            .collect();
        let greedy_now = (0..t)
            .map(|k| argmax_masked(&qv[k], &batch.avail[k]))
            .collect();
        let s_now = tape.constant(batch.states_stacked(0..t));
        let s_next = tape.constant(batch.states_stacked(1..t + 1));
        let mask = tape.constant(batch.mask.clone());
        Unrolled {
            b,
            t,
            n,
            q,
            qv,
            h,
            tq,
            th,
            qc,
            tqc,
            greedy_next,
            greedy_now,
            s_now,
            s_next,
            mask,
            mask_sum: batch.mask_sum().max(1.0),
        }
    }

    /// The factored head `Q_tot` for chosen utilities `qs: T·B × n` (on whichever store
    /// `p` binds), with QPLEX's one-hot actions and per-agent maxima.
    pub(crate) fn mixer_forward(
        &self,
        tape: &mut Tape,
        p: &Bound,
        qs: Var,
        states: Var,
        qplex: Option<(Var, Var)>,
    ) -> Var {
        match &self.nets.mixer {
            Mixer::Vdn => tape.sum_rows(qs),
            Mixer::Qmix(m) => m.forward(tape, p, qs, states),
            Mixer::Qplex(m) => {
                let (acts, maxq) = qplex.expect("QPLEX needs actions and maxima");
                m.forward(tape, p, qs, states, acts, maxq)
            }
            Mixer::None => unreachable!("no factored mixer"),
        }
    }

    /// The joint value `Q_jt(s, a)` / `Q*(s, a)` for per-step actions, from central
    /// utilities `central_q` (per step, aligned with `actions`) or the MLP.
    pub(crate) fn joint_forward(
        &self,
        tape: &mut Tape,
        p: &Bound,
        batch: &Batch,
        central_q: &[Var],
        actions: &[Vec<usize>],
        states: Var,
    ) -> Var {
        let (b, n) = (batch.b, batch.spec.n_agents);
        match self.nets.joint.as_ref().expect("a joint value") {
            Joint::Central { mixer, .. } => {
                let qs = chosen(tape, central_q, actions, b, n);
                mixer.forward(tape, p, qs, states)
            }
            Joint::Mlp(net) => {
                let acts = tape.constant(one_hot_stacked(batch, actions));
                net.forward(tape, p, states, acts)
            }
        }
    }
}

/// Unrolls `agent` over the inputs of every step (stacked time-major, `rows = B·n` per
/// step) from a zero hidden state: `(Q_t, h_t)` for every step.
pub(crate) fn unroll_agent(
    tape: &mut Tape,
    p: &Bound,
    agent: &RnnAgent,
    inputs: Var,
    rows: usize,
) -> (Vec<Var>, Vec<Var>) {
    let h0 = tape.constant(Mat::zeros((rows, agent.hidden())));
    agent.unroll(tape, p, inputs, rows, h0)
}

/// `Qᵢ(τᵢ, aᵢ)` stacked time-major, `len·B × n`, for per-step utilities `qs[k]` (rows
/// `b·n + i`) and actions `actions[k]`.
pub(crate) fn chosen(
    tape: &mut Tape,
    qs: &[Var],
    actions: &[Vec<usize>],
    b: usize,
    n: usize,
) -> Var {
    let per_t: Vec<Var> = qs
        .iter()
        .zip(actions)
        .map(|(&q, a)| {
            let g = tape.gather(q, a);
            tape.reshape(g, b, n)
        })
        .collect();
    tape.concat_rows(&per_t)
}

/// One-hot joint actions stacked time-major, `len·B × n·|A|`.
pub(crate) fn one_hot_stacked(batch: &Batch, actions: &[Vec<usize>]) -> Mat {
    let mats: Vec<Mat> = actions.iter().map(|a| batch.one_hot_joint(a)).collect();
    let views: Vec<_> = mats.iter().map(|m| m.view()).collect();
    ndarray::concatenate(ndarray::Axis(0), &views).expect("equal widths")
}

/// One-hot per-agent actions stacked time-major, `len·B·n × |A|`.
pub(crate) fn one_hot_rows(actions: &[Vec<usize>], n_actions: usize) -> Mat {
    let rows: usize = actions.iter().map(Vec::len).sum();
    let mut m = Mat::zeros((rows, n_actions));
    for (r, &a) in actions.iter().flatten().enumerate() {
        m[[r, a]] = 1.0;
    }
    m
}

/// Per-agent maxima over available actions stacked time-major, `len·B × n`.
pub(crate) fn max_stacked(values: &[Mat], avail: &[Array2<bool>], b: usize, n: usize) -> Mat {
    let mut out = Mat::zeros((values.len() * b, n));
    for (k, (v, a)) in values.iter().zip(avail).enumerate() {
        for (r, m) in max_masked(v, a).into_iter().enumerate() {
            out[[k * b + r / n, r % n]] = m;
        }
    }
    out
}

/// `Σ mask ⊙ x / Σ mask` on the tape.
pub(crate) fn masked_mean(tape: &mut Tape, x: Var, mask: Var, mask_sum: Real) -> Var {
    let m = tape.mul(x, mask);
    let s = tape.sum(m);
    tape.scale(s, 1.0 / mask_sum)
}

/// `y = r + γ(1 − terminated)·next` (all `T·B × 1`).
pub(crate) fn td_target(batch: &Batch, gamma: f64, next: &Mat) -> Mat {
    let g = gamma as Real;
    let mut y = batch.rewards.clone();
    ndarray::Zip::from(&mut y)
        .and(&batch.terminated)
        .and(next)
        .for_each(|y, &d, &v| *y += g * (1.0 - d) * v);
    y
}

/// Whether an algorithm's loss needs the target of the joint value (not the mixer's).
pub(crate) fn uses_joint_target(algo: Algo) -> bool {
    matches!(
        algo,
        Algo::CwQmix | Algo::OwQmix | Algo::QmixOvi | Algo::QplexOvi
    )
}

//! Each algorithm's loss, assembled from the unrolled batch (algorithms.md §1–§4).
//! Every target `y` is computed from values (no gradient) and enters the tape as a
//! constant; weights such as OVI's ω and wᵢ, and WQMIX's w, are constants too.

use super::step::{
    chosen, masked_mean, max_stacked, one_hot_rows, one_hot_stacked, td_target, uses_joint_target,
    TrainReport, Unrolled,
};
use super::Learner;
use crate::batch::{argmax_masked, Batch};
use crate::config::{Algo, InstructorInput};
use ovi_nn::Bound;
use ovi_tape::{Mat, Real, Tape, Var};

/// Builds the loss of `learner.algo`; returns the 1 × 1 loss node and the report of its
/// terms and diagnostics.
pub(crate) fn assemble(
    l: &Learner,
    tape: &mut Tape,
    p: &Bound,
    batch: &Batch,
    u: &Unrolled,
) -> (Var, TrainReport) {
    let (b, n) = (u.b, u.n);
    let gamma = l.cfg.gamma;
    let actions = &batch.actions;
    let mut report = TrainReport::default();

    if l.algo == Algo::Qtran {
        return qtran(l, tape, p, batch, u);
    }

    // Online chosen utilities `T·B × n` and the factored learner's inputs.
    let qs = chosen(tape, &u.q[..u.t], actions, b, n);
    let qplex_online = l.algo.uses_qplex().then(|| {
        let acts = tape.constant(one_hot_stacked(batch, actions));
        let maxq = tape.constant(max_stacked(&u.qv[..u.t], &batch.avail[..u.t], b, n));
        (acts, maxq)
    });

    // The double-Q target y (no gradient).
    let prev = tape.set_grad_enabled(false);
    let tp = l.target.bind(tape);
    let next = if uses_joint_target(l.algo) {
        let v = l.joint_forward(tape, &tp, batch, tail(&u.tqc), &u.greedy_next, u.s_next);
        tape.value(v).clone()
    } else {
        let tqs = chosen(tape, &u.tq[1..], &u.greedy_next, b, n);
        let qplex_target = l.algo.uses_qplex().then(|| {
            let acts = tape.constant(one_hot_stacked(batch, &u.greedy_next));
            let tqv: Vec<Mat> = u.tq[1..].iter().map(|&v| tape.value(v).clone()).collect();
            let maxq = tape.constant(max_stacked(&tqv, &batch.avail[1..], b, n));
            (acts, maxq)
        });
        let v = l.mixer_forward(tape, &tp, tqs, u.s_next, qplex_target);
        tape.value(v).clone()
    };
    tape.set_grad_enabled(prev);
    let y = td_target(batch, gamma, &next);
    let y_c = tape.constant(y.clone());

    let q_tot = l.mixer_forward(tape, p, qs, u.s_now, qplex_online);
    let td = tape.sub(q_tot, y_c);
    let td2 = tape.square(td);
    let q_tot_v = tape.value(q_tot).clone();

    let loss = match l.algo {
        Algo::Vdn | Algo::Qmix | Algo::Qplex => {
            let l_td = masked_mean(tape, td2, u.mask, u.mask_sum);
            report
                .terms
                .push(("loss_td", tape.scalar_value(l_td) as f64));
            l_td
        }
        Algo::CwQmix | Algo::OwQmix => {
            let alpha = l.cfg.w_alpha as Real;
            let w = if l.algo == Algo::OwQmix {
                // OW-QMIX: full weight where Q_tot under-estimates the target.
                Mat::from_shape_fn(y.dim(), |(r, _)| {
                    if q_tot_v[[r, 0]] < y[[r, 0]] {
                        1.0
                    } else {
                        alpha
                    }
                })
            } else {
                // CW-QMIX: full weight on the greedy joint action, or where the target beats
                // Q*'s value of the greedy joint action.
                let q_star_greedy = joint_target_at(l, tape, batch, u, &u.greedy_now, u.s_now);
                let same = taken_equals(actions, &u.greedy_now, b, n);
                Mat::from_shape_fn(y.dim(), |(r, _)| {
                    if same[r] || y[[r, 0]] > q_star_greedy[[r, 0]] {
                        1.0
                    } else {
                        alpha
                    }
                })
            };
            report
                .diagnostics
                .push(("w_one_frac", weight_one_fraction(&w, &batch.mask)));
            let wc = tape.constant(w);
            let weighted = tape.mul(td2, wc);
            let l_qmix = masked_mean(tape, weighted, u.mask, u.mask_sum);
            let q_star = l.joint_forward(tape, p, batch, head(&u.qc, u.t), actions, u.s_now);
            let l_central = mse(tape, q_star, y_c, u);
            report
                .terms
                .push(("loss_qmix", tape.scalar_value(l_qmix) as f64));
            report
                .terms
                .push(("loss_central", tape.scalar_value(l_central) as f64));
            tape.add(l_qmix, l_central)
        }
        Algo::QmixOvi | Algo::QplexOvi => ovi(l, tape, p, batch, u, &y, y_c, td2, &mut report),
        Algo::Qtran | Algo::TabularOvi | Algo::Maven => unreachable!(),
    };
    report
        .terms
        .insert(0, ("loss", tape.scalar_value(loss) as f64));
    report
        .diagnostics
        .push(("q_tot_mean", masked_value_mean(&q_tot_v, &batch.mask)));
    report
        .diagnostics
        .push(("target_mean", masked_value_mean(&y, &batch.mask)));
    (loss, report)
}

/// OVI's losses: Eq. 11 (QMIX-OVI) or Eq. 12 (QPLEX-OVI).
fn ovi(
    l: &Learner,
    tape: &mut Tape,
    p: &Bound,
    batch: &Batch,
    u: &Unrolled,
    y: &Mat,
    y_c: Var,
    td2: Var,
    report: &mut TrainReport,
) -> Var {
    let (b, n, t) = (u.b, u.n, u.t);
    let actions = &batch.actions;

    // L_TD^jt: the joint value regressed on y.
    let q_jt = l.joint_forward(tape, p, batch, head(&u.qc, t), actions, u.s_now);
    let l_td_jt = mse(tape, q_jt, y_c, u);

    // The instructors Q_I^i(s_t, ·) on every agent-step, rows ((t·B + b)·n + i).
    let instructor = l.nets.instructor.as_ref().expect("OVI has instructors");
    let rest = tape.constant(instructor_rest(batch, l.cfg.instructor_input));
    let q_i = instructor.forward_factored(tape, p, u.s_now, rest, n);
    let q_i_v = tape.value(q_i).clone();
    let flat_actions: Vec<usize> = actions.iter().flatten().copied().collect();
    let q_i_taken = tape.gather(q_i, &flat_actions);

    // L_opt (Eq. 4 as a regression): δᵢ = y − Q_I^i(s, aᵢ), weight 1 if δᵢ ≥ 0 else β.
    let y_rep = Mat::from_shape_fn((t * b * n, 1), |(r, _)| y[[r / n, 0]]);
    let mask_rep = Mat::from_shape_fn((t * b * n, 1), |(r, _)| batch.mask[[r / n, 0]]);
    let y_rep_c = tape.constant(y_rep);
    let delta = tape.sub(y_rep_c, q_i_taken);
    let beta = l.cfg.beta as Real;
    let w_i = tape
        .value(delta)
        .mapv(|d| if d >= 0.0 { 1.0 } else { beta });
    let w_c = tape.constant(w_i);
    let mask_rep_c = tape.constant(mask_rep.clone());
    let d2 = tape.square(delta);
    let wd2 = tape.mul(d2, w_c);
    let l_opt = masked_mean(tape, wd2, mask_rep_c, u.mask_sum);

    // Suggested actions â_t^i = argmax over available actions of Q_I^i(s_t, ·) (Eq. 7's mode).
    let suggested: Vec<Vec<usize>> = (0..t)
        .map(|k| {
            let rows = q_i_v
                .slice(ndarray::s![k * b * n..(k + 1) * b * n, ..])
                .to_owned();
            argmax_masked(&rows, &batch.avail[k])
        })
        .collect();
    let agree = agreement(&suggested, &u.greedy_now, &batch.mask, b, n);
    report.diagnostics.push(("instructor_agreement", agree));

    let loss = if l.algo == Algo::QmixOvi {
        // Global instructive constraint (Eq. 8): ω = 1 on the suggested joint action or
        // where y beats the joint target's value of it, else λ.
        let q_jt_suggested = joint_target_at(l, tape, batch, u, &suggested, u.s_now);
        let same = taken_equals(actions, &suggested, b, n);
        let lambda = l.cfg.lambda as Real;
        let omega = Mat::from_shape_fn(y.dim(), |(r, _)| {
            if same[r] || y[[r, 0]] > q_jt_suggested[[r, 0]] {
                1.0
            } else {
                lambda
            }
        });
        report
            .diagnostics
            .push(("omega_one_frac", weight_one_fraction(&omega, &batch.mask)));
        let omega_c = tape.constant(omega);
        let weighted = tape.mul(td2, omega_c);
        let l_g = masked_mean(tape, weighted, u.mask, u.mask_sum);
        report
            .terms
            .push(("loss_td_jt", tape.scalar_value(l_td_jt) as f64));
        report.terms.push(("loss_g", tape.scalar_value(l_g) as f64));
        report
            .terms
            .push(("loss_opt", tape.scalar_value(l_opt) as f64));
        let s = tape.add(l_td_jt, l_g);
        tape.add(s, l_opt)
    } else {
        // Local instructive constraint (Eq. 9–10): Σᵢ KL(πᵢ(·|τᵢ) ‖ π_I^i(·|s)), π_I detached.
        let l_td = masked_mean(tape, td2, u.mask, u.mask_sum);
        let mut per_t = Vec::with_capacity(t);
        for k in 0..t {
            let avail = &batch.avail[k];
            let rows = q_i_v
                .slice(ndarray::s![k * b * n..(k + 1) * b * n, ..])
                .to_owned();
            let log_pi_i = tape.constant(log_softmax_values(&rows, avail));
            let log_pi = tape.log_softmax(u.q[k], Some(avail));
            let pi = tape.softmax(u.q[k], Some(avail));
            let diff = tape.sub(log_pi, log_pi_i);
            let prod = tape.mul(pi, diff);
            let kl_i = tape.sum_rows(prod);
            let kl_b = tape.reshape(kl_i, b, n);
            per_t.push(tape.sum_rows(kl_b));
        }
        let kl = tape.concat_rows(&per_t);
        let l_l = masked_mean(tape, kl, u.mask, u.mask_sum);
        let kl_coef = l.cfg.kl_coef as Real;
        let l_l_scaled = tape.scale(l_l, kl_coef);
        let kl_value = tape.scalar_value(l_l) as f64;
        report.diagnostics.push(("kl_mean", kl_value / n as f64));
        report
            .terms
            .push(("loss_td", tape.scalar_value(l_td) as f64));
        report
            .terms
            .push(("loss_td_jt", tape.scalar_value(l_td_jt) as f64));
        report.terms.push(("loss_l", kl_value));
        report
            .terms
            .push(("loss_opt", tape.scalar_value(l_opt) as f64));
        let s1 = tape.add(l_td, l_td_jt);
        let s2 = tape.add(s1, l_l_scaled);
        tape.add(s2, l_opt)
    };
    loss
}

/// QTRAN (`qtran_paper`): `L_td + opt·L_opt + nopt·L_nopt` (algorithms.md §2).
fn qtran(
    l: &Learner,
    tape: &mut Tape,
    p: &Bound,
    batch: &Batch,
    u: &Unrolled,
) -> (Var, TrainReport) {
    let (b, n, t) = (u.b, u.n, u.t);
    let na = batch.spec.n_actions;
    let net = l.nets.qtran.as_ref().expect("QTRAN joint");
    let actions = &batch.actions;
    let mut report = TrainReport::default();

    // Target: Q_jt^target(s', ā') with the target agents' hidden states at t + 1.
    let prev = tape.set_grad_enabled(false);
    let tp = l.target.bind(tape);
    let th_next = tape.concat_rows(&u.th[1..]);
    let acts_next = tape.constant(one_hot_rows(&u.greedy_next, na));
    let next_v = net.q_jt(tape, &tp, th_next, acts_next, u.s_next);
    let next = tape.value(next_v).clone();
    tape.set_grad_enabled(prev);
    let y = td_target(batch, l.cfg.gamma, &next);
    let y_c = tape.constant(y);

    let h_now = tape.concat_rows(&u.h[..t]);
    let acts = tape.constant(one_hot_rows(actions, na));
    let q_jt = net.q_jt(tape, p, h_now, acts, u.s_now);
    let l_td = mse(tape, q_jt, y_c, u);

    // L_opt: Σᵢ maxₐ Qᵢ − sg(Q_jt(s, ā)) + V(s), ā the online greedy joint action.
    let acts_greedy = tape.constant(one_hot_rows(&u.greedy_now, na));
    let q_jt_greedy = net.q_jt(tape, p, h_now, acts_greedy, u.s_now);
    let q_jt_greedy = tape.detach(q_jt_greedy);
    let v = net.v(tape, p, u.s_now);
    let per_t: Vec<Var> = (0..t)
        .map(|k| {
            let m = tape.max_rows_masked(u.q[k], &batch.avail[k]);
            let m = tape.reshape(m, b, n);
            tape.sum_rows(m)
        })
        .collect();
    let sum_max = tape.concat_rows(&per_t);
    let e1 = tape.sub(sum_max, q_jt_greedy);
    let opt_err = tape.add(e1, v);
    let opt2 = tape.square(opt_err);
    let l_opt = masked_mean(tape, opt2, u.mask, u.mask_sum);

    // L_nopt: min(0, Σᵢ qᵢ − sg(Q_jt(s, a)) + V(s))².
    let qs = chosen(tape, &u.q[..t], actions, b, n);
    let sum_q = tape.sum_rows(qs);
    let q_jt_sg = tape.detach(q_jt);
    let e2 = tape.sub(sum_q, q_jt_sg);
    let nopt_err = tape.add(e2, v);
    let nopt_min = tape.min_scalar(nopt_err, 0.0);
    let nopt2 = tape.square(nopt_min);
    let l_nopt = masked_mean(tape, nopt2, u.mask, u.mask_sum);

    let a = tape.scale(l_opt, l.cfg.qtran_opt_coef as Real);
    let c = tape.scale(l_nopt, l.cfg.qtran_nopt_coef as Real);
    let s = tape.add(l_td, a);
    let loss = tape.add(s, c);
    report.terms.push(("loss", tape.scalar_value(loss) as f64));
    report
        .terms
        .push(("loss_td", tape.scalar_value(l_td) as f64));
    report
        .terms
        .push(("loss_opt", tape.scalar_value(l_opt) as f64));
    report
        .terms
        .push(("loss_nopt", tape.scalar_value(l_nopt) as f64));
    (loss, report)
}

/// Masked mean squared error `Σ mask·(x − y)² / Σ mask`.
fn mse(tape: &mut Tape, x: Var, y: Var, u: &Unrolled) -> Var {
    let d = tape.sub(x, y);
    let d2 = tape.square(d);
    masked_mean(tape, d2, u.mask, u.mask_sum)
}

/// The target joint value at per-step actions and `states` (values, `T·B × 1`).
fn joint_target_at(
    l: &Learner,
    tape: &mut Tape,
    batch: &Batch,
    u: &Unrolled,
    actions: &[Vec<usize>],
    states: Var,
) -> Mat {
    let prev = tape.set_grad_enabled(false);
    let tp = l.target.bind(tape);
    let v = l.joint_forward(tape, &tp, batch, head(&u.tqc, u.t), actions, states);
    let out = tape.value(v).clone();
    tape.set_grad_enabled(prev);
    out
}

/// For every `(t, b)`: whether every agent's taken action equals `other`'s.
fn taken_equals(taken: &[Vec<usize>], other: &[Vec<usize>], b: usize, n: usize) -> Vec<bool> {
    let mut out = Vec::with_capacity(taken.len() * b);
    for (a, o) in taken.iter().zip(other) {
        for k in 0..b {
            out.push(a[k * n..(k + 1) * n] == o[k * n..(k + 1) * n]);
        }
    }
    out
}

/// Fraction of real steps whose weight is 1.
fn weight_one_fraction(w: &Mat, mask: &Mat) -> f64 {
    let (mut ones, mut total) = (0.0, 0.0);
    for (&w, &m) in w.iter().zip(mask.iter()) {
        if m > 0.0 {
            total += 1.0;
            if w == 1.0 {
                ones += 1.0;
            }
        }
    }
    if total > 0.0 {
        ones / total
    } else {
        0.0
    }
}

fn masked_value_mean(x: &Mat, mask: &Mat) -> f64 {
    let s: f64 = x
        .iter()
        .zip(mask.iter())
        .map(|(&x, &m)| (x * m) as f64)
        .sum();
    s / (mask.sum() as f64).max(1.0)
}

/// Fraction of real agent-steps on which the instructor's suggestion equals the agent's
/// greedy action.
fn agreement(
    suggested: &[Vec<usize>],
    greedy: &[Vec<usize>],
    mask: &Mat,
    b: usize,
    n: usize,
) -> f64 {
    let (mut same, mut total) = (0usize, 0usize);
    for (k, (s, g)) in suggested.iter().zip(greedy).enumerate() {
        for r in 0..b * n {
            if mask[[k * b + r / n, 0]] > 0.0 {
                total += 1;
                same += (s[r] == g[r]) as usize;
            }
        }
    }
    if total > 0 {
        same as f64 / total as f64
    } else {
        0.0
    }
}

/// The per-agent part of the instructors' inputs for every agent-step, rows
/// `((t·B + b)·n + i)`: `[o_t^i, onehot(i)]` or `[onehot(i)]` (the state `s_t` is given
/// once per sample, see `Instructor::forward_factored`).
pub(crate) fn instructor_rest(batch: &Batch, input: InstructorInput) -> Mat {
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

/// `qc[0..t]` (empty when there are no central agents).
fn head(qc: &[Var], t: usize) -> &[Var] {
    if qc.is_empty() {
        qc
    } else {
        &qc[..t]
    }
}

/// `qc[1..]` (empty when there are no central agents).
fn tail(qc: &[Var]) -> &[Var] {
    if qc.is_empty() {
        qc
    } else {
        &qc[1..]
    }
}

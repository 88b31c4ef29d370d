//! Greedy evaluation of a learner, and the learned tables of a matrix game in the layout
//! of the paper's Table 1 (Q_tot of every joint action, each agent's utilities, the
//! instructors' values, the joint value).

use crate::batch::agent_inputs;
use crate::config::InstructorInput;
use crate::learner::{instructor_in_dim, Joint, Learner, Mixer};
use crate::run::AnyLearner;
use crate::runner::{run_episode, EpisodeStats};
use crate::seeds::{self, Stream};
use ovi_envs::{Env, EnvError};
use ovi_nn::Bound;
use ovi_tape::{Mat, Tape, Var};
use serde::Serialize;

/// Statistics of greedy test episodes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalSummary {
    /// Episodes run.
    pub episodes: usize,
    /// Mean return.
    pub return_mean: f64,
    /// Standard error of the mean return (0 for one episode).
    pub return_se: f64,
    /// Mean episode length.
    pub ep_length_mean: f64,
    /// Mean captures (predator–prey).
    pub captures_mean: f64,
    /// Mean mis-captures (predator–prey).
    pub mis_captures_mean: f64,
    /// Fraction of battles won (SMAC-lite; 0 elsewhere).
    pub win_rate: f64,
}

/// Runs `episodes` greedy episodes with environment seeds derived from `seed`.
pub fn evaluate(
    learner: &AnyLearner,
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
) -> Result<EvalSummary, EnvError> {
    let mut stats: Vec<EpisodeStats> = Vec::with_capacity(episodes);
    for k in 0..episodes {
        let mut actor = learner.actor();
        let mut rng = seeds::rng(seed, Stream::Explore, k as u64);
        let (_, s) = run_episode(
            env,
            actor.as_mut(),
            seeds::derive(seed, Stream::TestEnv, k as u64),
            0.0,
            &mut rng,
        )?;
        stats.push(s);
    }
    let n = episodes.max(1) as f64;
    let mean = |f: &dyn Fn(&EpisodeStats) -> f64| stats.iter().map(f).sum::<f64>() / n;
    let m = mean(&|s| s.ret);
    let var = if episodes > 1 {
        stats.iter().map(|s| (s.ret - m).powi(2)).sum::<f64>() / (episodes - 1) as f64
    } else {
        0.0
    };
    Ok(EvalSummary {
        episodes,
        return_mean: m,
        return_se: (var / n).sqrt(),
        ep_length_mean: mean(&|s| s.len as f64),
        captures_mean: mean(&|s| s.info.captures as f64),
        mis_captures_mean: mean(&|s| s.info.mis_captures as f64),
        win_rate: mean(&|s| s.info.battle_won as u8 as f64),
    })
}

/// A matrix game's learned values, Table 1 style. Joint actions are listed row-major
/// (agent 0's action most significant).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MatrixTables {
    /// Every joint action.
    pub joint_actions: Vec<Vec<usize>>,
    /// The payoff of each joint action.
    pub payoff: Vec<f64>,
    /// `Q_tot` of each joint action (the factored learner; absent for QTRAN and tabular).
    pub q_tot: Option<Vec<f64>>,
    /// Each agent's utilities `Qᵢ(·)` (or, for tabular OVI, its instructor's values).
    pub utilities: Vec<Vec<f64>>,
    /// The instructors' values `Q_I^i(s, ·)` (OVI).
    pub instructors: Option<Vec<Vec<f64>>>,
    /// The joint value `Q_jt` / `Q*` of each joint action, when the learner has one.
    pub q_jt: Option<Vec<f64>>,
    /// The greedy joint action.
    pub greedy: Vec<usize>,
}

/// The tables of a learner on a one-step matrix game `env` (reset with seed 0).
pub fn matrix_tables(
    learner: &AnyLearner,
    env: &mut dyn Env,
    payoff: &dyn Fn(&[usize]) -> f64,
) -> MatrixTables {
    let spec = env.spec();
    let (n, na) = (spec.n_agents, spec.n_actions);
    let joint_actions: Vec<Vec<usize>> = (0..na.pow(n as u32))
        .map(|mut k| {
            let mut a = vec![0; n];
            for i in (0..n).rev() {
                a[i] = k % na;
                k /= na;
            }
            a
        })
        .collect();
    let pay: Vec<f64> = joint_actions.iter().map(|a| payoff(a)).collect();
    match learner {
        AnyLearner::Tabular(t) => {
            let inst = t.instructors();
            let utilities: Vec<Vec<f64>> = inst
                .rows()
                .into_iter()
                .map(|r| r.iter().map(|&x| x as f64).collect())
                .collect();
            let greedy = utilities.iter().map(|u| argmax(u)).collect();
            MatrixTables {
                q_jt: Some(t.q_jt().iter().map(|&x| x as f64).collect()),
                joint_actions,
                payoff: pay,
                q_tot: None,
                instructors: Some(utilities.clone()),
                utilities,
                greedy,
            }
        }
        AnyLearner::Deep(l) => deep_tables(l, env, joint_actions, pay),
        // MAVEN's values depend on z: the tables of z index 0.
        AnyLearner::Maven(m) => m.matrix_tables(env, joint_actions, pay, 0),
    }
}

fn argmax(v: &[f64]) -> usize {
    (0..v.len()).fold(0, |b, j| if v[j] > v[b] { j } else { b })
}

fn deep_tables(
    l: &Learner,
    env: &mut dyn Env,
    joint_actions: Vec<Vec<usize>>,
    payoff: Vec<f64>,
) -> MatrixTables {
    let spec = env.spec();
    let (n, na, od, sd) = (spec.n_agents, spec.n_actions, spec.obs_dim, spec.state_dim);
    env.reset(0);
    let mut obs = vec![0f32; n * od];
    env.all_obs_into(&mut obs);
    let state = env.state();
    let obs_m = Mat::from_shape_fn((n, od), |(i, j)| obs[i * od + j] as ovi_tape::Real);
    let inputs = agent_inputs(&obs_m, None, spec);
    let h0 = Mat::zeros((n, l.nets.agent.hidden()));
    let (q, _) = l.nets.agent.infer(&l.params, inputs.view(), h0.view());
    let utilities: Vec<Vec<f64>> = q
        .rows()
        .into_iter()
        .map(|r| r.iter().map(|&x| x as f64).collect())
        .collect();
    let greedy: Vec<usize> = utilities.iter().map(|u| argmax(u)).collect();
    let rows = joint_actions.len();
    let states = Mat::from_shape_fn((rows, sd), |(_, j)| state[j] as ovi_tape::Real);
    let chosen = |qm: &Mat| Mat::from_shape_fn((rows, n), |(r, i)| qm[[i, joint_actions[r][i]]]);
    let onehot = Mat::from_shape_fn((rows, n * na), |(r, c)| {
        (joint_actions[r][c / na] == c % na) as u8 as ovi_tape::Real
    });

    let mut t = Tape::new();
    t.set_grad_enabled(false);
    let p: Bound = l.params.bind(&mut t);
    let sv = t.constant(states);
    let column = |t: &Tape, v: Var| t.value(v).iter().map(|&x| x as f64).collect::<Vec<_>>();
    let q_tot = match &l.nets.mixer {
        Mixer::None => None,
        _ => {
            let qs = t.constant(chosen(&q));
            let qplex = matches!(l.nets.mixer, Mixer::Qplex(_)).then(|| {
                let maxq = Mat::from_shape_fn((rows, n), |(_, i)| {
                    q.row(i)
                        .iter()
                        .copied()
                        .fold(ovi_tape::Real::NEG_INFINITY, ovi_tape::Real::max)
                });
                (t.constant(onehot.clone()), t.constant(maxq))
            });
            let v = l.mixer_forward(&mut t, &p, qs, sv, qplex);
            Some(column(&t, v))
        }
    };
    let q_jt = l.nets.joint.as_ref().map(|j| match j {
        Joint::Central { agent, mixer } => {
            let (qc, _) = agent.infer(
                &l.params,
                inputs.view(),
                Mat::zeros((n, agent.hidden())).view(),
            );
            let qs = t.constant(chosen(&qc));
            let v = mixer.forward(&mut t, &p, qs, sv);
            column(&t, v)
        }
        Joint::Mlp(net) => {
            let a = t.constant(onehot.clone());
            let v = net.forward(&mut t, &p, sv, a);
            column(&t, v)
        }
    });
    let instructors = l.nets.instructor.as_ref().map(|inst| {
        let width = instructor_in_dim(l.cfg.instructor_input, spec);
        let x = Mat::from_shape_fn((n, width), |(i, c)| {
            if c < sd {
                state[c] as ovi_tape::Real
            } else if l.cfg.instructor_input == InstructorInput::StateObsId && c < sd + od {
                obs[i * od + c - sd] as ovi_tape::Real
            } else {
                (c == width - n + i) as u8 as ovi_tape::Real
            }
        });
        let xv = t.constant(x);
        let v = inst.forward(&mut t, &p, xv);
        t.value(v)
            .rows()
            .into_iter()
            .map(|r| r.iter().map(|&x| x as f64).collect())
            .collect()
    });
    MatrixTables {
        joint_actions,
        payoff,
        q_tot,
        utilities,
        instructors,
        q_jt,
        greedy,
    }
}

//! Greedy evaluation of a learner, and the learned tables of a matrix game in the layout
//! of the paper's Table 1 (Q_tot of every joint action, each agent's utilities, the
//! instructors' values, the joint value).

use crate::config::InstructorInput;
use crate::learner::first_inputs;
use crate::learner::heads::{Head, Joint};
use crate::learner::ovi::instructor_in_dim;
use crate::run::AnyLearner;
use crate::runner::{run_episode, EpisodeStats};
use crate::seeds::{self, Stream};
use ovi_envs::{Env, EnvConfig, EnvError, KindStats};
use ovi_mixers::{Instructor, RnnAgent};
use ovi_nn::{Bound, ParamStore};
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
    /// The environment's own statistics (captures; win rate, units dead).
    #[serde(flatten)]
    pub env_stats: KindStats,
}

/// Runs `episodes` greedy episodes of `env` (built from `env_cfg`, whose kind decides
/// which of the environment-specific statistics are reported, as in the training log)
/// with environment seeds derived from `seed`.
pub fn evaluate(
    learner: &AnyLearner,
    env: &mut dyn Env,
    env_cfg: &EnvConfig,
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
        env_stats: KindStats::of(env_cfg, stats.iter().map(|s| &s.info)),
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

impl MatrixTables {
    /// The tables of a learner that has utilities only (`q`: `n × |A|`).
    pub fn from_utilities(q: &Mat, joint_actions: Vec<Vec<usize>>, payoff: Vec<f64>) -> Self {
        let utilities: Vec<Vec<f64>> = q
            .rows()
            .into_iter()
            .map(|r| r.iter().map(|&x| x as f64).collect())
            .collect();
        let greedy = utilities.iter().map(|u| argmax(u)).collect();
        MatrixTables {
            joint_actions,
            payoff,
            q_tot: None,
            utilities,
            instructors: None,
            q_jt: None,
            greedy,
        }
    }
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
    learner.matrix_tables(env, joint_actions, pay)
}

fn argmax(v: &[f64]) -> usize {
    (0..v.len()).fold(0, |b, j| if v[j] > v[b] { j } else { b })
}

/// The networks of a deep learner that its tables read.
#[derive(Clone, Copy)]
pub struct Parts<'a> {
    /// The agents.
    pub agent: &'a RnnAgent,
    /// The factored head (absent for QTRAN).
    pub head: Option<&'a Head>,
    /// The joint value.
    pub joint: Option<&'a Joint>,
    /// OVI's instructors and what they see.
    pub instructor: Option<(&'a Instructor, InstructorInput)>,
}

/// The tables of a deep learner with networks `l` on the online `params`.
pub fn deep_tables(
    params: &ParamStore,
    l: Parts<'_>,
    env: &mut dyn Env,
    joint_actions: Vec<Vec<usize>>,
    payoff: Vec<f64>,
) -> MatrixTables {
    let spec = env.spec();
    let (n, na, od, sd) = (spec.n_agents, spec.n_actions, spec.obs_dim, spec.state_dim);
    let (inputs, obs, state) = first_inputs(env);
    let h0 = Mat::zeros((n, l.agent.hidden()));
    let (q, _) = l.agent.infer(params, inputs.view(), h0.view());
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
    let p: Bound = params.bind(&mut t);
    let sv = t.constant(states);
    let column = |t: &Tape, v: Var| t.value(v).iter().map(|&x| x as f64).collect::<Vec<_>>();
    let q_tot = l.head.map(|head| {
        let qs = t.constant(chosen(&q));
        let qplex = head.is_qplex().then(|| {
            let maxq = Mat::from_shape_fn((rows, n), |(_, i)| {
                q.row(i)
                    .iter()
                    .copied()
                    .fold(ovi_tape::Real::NEG_INFINITY, ovi_tape::Real::max)
            });
            (t.constant(onehot.clone()), t.constant(maxq))
        });
        let v = head.forward(&mut t, &p, qs, sv, qplex);
        column(&t, v)
    });
    let q_jt = l.joint.map(|j| match j {
        Joint::Central { agent, mixer } => {
            let (qc, _) = agent.infer(
                params,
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
    let instructors = l.instructor.map(|(inst, input)| {
        let width = instructor_in_dim(input, spec);
        let x = Mat::from_shape_fn((n, width), |(i, c)| {
            if c < sd {
                state[c] as ovi_tape::Real
            } else if input == InstructorInput::StateObsId && c < sd + od {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::presets;

    fn summary(preset: &str) -> EvalSummary {
        let cfg = presets::config(preset).unwrap();
        let mut env = cfg.env.build().unwrap();
        let learner = AnyLearner::new(&cfg.learner, env.spec(), cfg.seed);
        evaluate(&learner, env.as_mut(), &cfg.env, 2, 7).unwrap()
    }

    #[test]
    fn only_the_environments_own_statistics_are_reported() {
        let s = summary("smaclite-3m/qmix").env_stats;
        assert!(s.win_rate.is_some());
        assert!(s.dead_allies_mean.is_some() && s.dead_enemies_mean.is_some());
        assert!(s.captures_mean.is_none() && s.mis_captures_mean.is_none());
        let p = summary("pred-prey/qmix").env_stats;
        assert!(p.win_rate.is_none() && p.dead_allies_mean.is_none());
        assert!(p.captures_mean.is_some() && p.mis_captures_mean.is_some());
        let m = summary("matrix-ovi/qmix").env_stats;
        assert_eq!(m, KindStats::default());
        // In `ovi eval`'s JSON a statistic of another environment is absent, not 0.
        let json = serde_json::to_value(summary("smaclite-3m/qmix")).unwrap();
        assert!(json.get("captures_mean").is_none() && json["win_rate"].is_number());
    }
}

//! Every learner's reported loss terms recomputed by hand (docs/reference/algorithms.md §1–§4).
//!
//! The fixture is a tiny hand-made batch on a 2-agent, 3-action task: episode A runs three
//! steps and is cut by the time limit (it must bootstrap from the state after its end),
//! episode B terminates after two (it must not), and B's third step is padding. Some
//! actions are unavailable, chosen so that masking changes the greedy actions. The target
//! networks differ from the online ones, so evaluating the double-Q argmax with the wrong
//! network would change the numbers.
//!
//! The reference below only reads the networks' outputs — agent utilities from
//! `RnnAgent::infer` unrolled one episode at a time, mixers and joint values evaluated one
//! sample at a time — and does everything else (inputs, masks, targets, argmaxes, ω, wᵢ,
//! WQMIX weights, KL, QTRAN's terms, normalisation) in plain `f64` Rust.

use ovi_algo::batch::Batch;
use ovi_algo::buffer::{Episode, Packed};
use ovi_algo::config::{
    Algo, InstructorInput, JointKind, LearnerConfig, OmegaRule, OviConfig, QplexConfig,
    QtranConfig, TabularConfig, WqmixConfig,
};
use ovi_algo::learner::heads::{Head, Joint};
use ovi_algo::learner::NonFiniteLoss;
use ovi_algo::learner::{factored::Factored, ovi::Ovi, qtran::Qtran, wqmix::Wqmix, Driver};
use ovi_algo::run::AnyLearner;
use ovi_algo::seeds::{self, Stream};
use ovi_algo::tabular::TabularOvi;
use ovi_algo::TrainReport;
use ovi_envs::EnvSpec;
use ovi_mixers::{Instructor, QtranJoint, RnnAgent};
use ovi_nn::{Bound, ParamStore};
use ovi_tape::{Mat, Real, Tape, Var};

const N: usize = 2;
const NA: usize = 3;
const OD: usize = 3;
const SD: usize = 4;
const GAMMA: f64 = 0.9;

type V = Vec<f64>;

fn spec() -> EnvSpec {
    EnvSpec {
        n_agents: N,
        n_actions: NA,
        obs_dim: OD,
        state_dim: SD,
        episode_limit: 3,
    }
}

/// Small widths and non-default weights, so that a hard-coded default would show.
fn cfg(algo: Algo) -> LearnerConfig {
    LearnerConfig {
        algo,
        gamma: GAMMA,
        agent_hidden: 8,
        mixing_embed: 4,
        hypernet_embed: 6,
        qplex: QplexConfig {
            num_kernel: 2,
            adv_hypernet_layers: 2,
            adv_hypernet_embed: 5,
        },
        wqmix: WqmixConfig {
            central_embed: 7,
            w_alpha: 0.25,
        },
        qtran: QtranConfig {
            embed: 6,
            opt_coef: 1.0,
            nopt_coef: 0.1,
        },
        ovi: OviConfig {
            joint_embed: 7,
            instructor_hidden: 6,
            beta: 0.3,
            lambda: 0.2,
            kl_coef: 0.7,
            instructor_temperature: 0.5,
            ..OviConfig::default()
        },
        ..LearnerConfig::default()
    }
}

/// A value that is exact in f32 (episodes store f32).
fn val(k: usize) -> f64 {
    (((k as f64) * 0.618 + 0.3).sin() * 1.5) as f32 as f64
}

/// The hand-made episodes: everything indexed `[episode][step]…`, steps `0..=len` for
/// observations, states and availability (the step after the last one is recorded).
#[derive(Clone, Debug)]
struct Hand {
    len: Vec<usize>,
    terminated: Vec<bool>,
    obs: Vec<Vec<Vec<V>>>,
    state: Vec<Vec<V>>,
    avail: Vec<Vec<Vec<Vec<bool>>>>,
    actions: Vec<Vec<Vec<usize>>>,
    rewards: Vec<V>,
}

impl Hand {
    /// Episode A (3 steps, truncated) and B (2 steps, terminated), all actions available.
    fn new() -> Hand {
        let len = vec![3, 2];
        let obs = (0..2)
            .map(|e| {
                (0..=len[e])
                    .map(|t| {
                        (0..N)
                            .map(|i| (0..OD).map(|j| val(100 * e + 17 * t + 5 * i + j)).collect())
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let state = (0..2)
            .map(|e| {
                (0..=len[e])
                    .map(|t| (0..SD).map(|j| val(1000 + 100 * e + 11 * t + j)).collect())
                    .collect()
            })
            .collect();
        let avail = (0..2)
            .map(|e| vec![vec![vec![true; NA]; N]; len[e] + 1])
            .collect();
        Hand {
            len,
            terminated: vec![false, true],
            obs,
            state,
            avail,
            actions: vec![
                vec![vec![0, 1], vec![2, 2], vec![1, 0]],
                vec![vec![1, 1], vec![0, 2]],
            ],
            rewards: vec![vec![1.0, -2.0, -3.0], vec![-1.5, 4.0]],
        }
    }

    fn episode(&self, e: usize) -> Episode {
        let len = self.len[e];
        let flat = |v: &Vec<Vec<V>>| -> Vec<f32> {
            v.iter()
                .flat_map(|s| s.iter().flat_map(|r| r.iter().map(|&x| x as f32)))
                .collect()
        };
        let state: Vec<f32> = self.state[e]
            .iter()
            .flat_map(|r| r.iter().map(|&x| x as f32))
            .collect();
        let avail: Vec<f32> = self.avail[e]
            .iter()
            .flat_map(|s| s.iter().flat_map(|r| r.iter().map(|&a| a as u8 as f32)))
            .collect();
        Episode {
            len,
            n_agents: N,
            obs: Packed::new(&flat(&self.obs[e])),
            state: Packed::new(&state),
            avail: Packed::new(&avail),
            actions: self.actions[e]
                .iter()
                .flatten()
                .map(|&a| a as u16)
                .collect(),
            rewards: self.rewards[e].iter().map(|&r| r as f32).collect(),
            terminated: self.terminated[e],
            noise: None,
        }
    }

    fn batch(&self) -> Batch {
        let eps: Vec<Episode> = (0..self.len.len()).map(|e| self.episode(e)).collect();
        Batch::from_episodes(&eps.iter().collect::<Vec<_>>(), spec())
    }

    /// The real steps `(episode, t)`.
    fn samples(&self) -> Vec<(usize, usize)> {
        (0..self.len.len())
            .flat_map(|e| (0..self.len[e]).map(move |t| (e, t)))
            .collect()
    }

    fn terminal(&self, e: usize, t: usize) -> bool {
        self.terminated[e] && t + 1 == self.len[e]
    }
}

fn mat(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> Mat {
    Mat::from_shape_fn((rows, cols), |(r, c)| f(r, c) as Real)
}

fn row(t: &mut Tape, v: &[f64]) -> Var {
    t.constant(mat(1, v.len(), |_, j| v[j]))
}

/// A scalar network output on a no-grad tape.
fn eval1(store: &ParamStore, f: impl FnOnce(&mut Tape, &Bound) -> Var) -> f64 {
    let mut t = Tape::new();
    t.set_grad_enabled(false);
    let p = store.bind(&mut t);
    let v = f(&mut t, &p);
    assert_eq!(t.shape(v), (1, 1));
    t.scalar_value(v) as f64
}

/// `(Q[t][i][a], h[t][i][·])` for `t ∈ 0..=len` of episode `e`, from a zero hidden state,
/// with inputs `[oᵢ, onehot(last aᵢ), onehot(i)]`.
fn unroll(agent: &RnnAgent, store: &ParamStore, h: &Hand, e: usize) -> (Vec<Vec<V>>, Vec<Vec<V>>) {
    let mut hid = Mat::zeros((N, agent.hidden()));
    let (mut qs, mut hs) = (Vec::new(), Vec::new());
    for t in 0..=h.len[e] {
        let x = mat(N, OD + NA + N, |i, c| {
            if c < OD {
                h.obs[e][t][i][c]
            } else if c < OD + NA {
                (t > 0 && h.actions[e][t - 1][i] == c - OD) as u8 as f64
            } else {
                (c - OD - NA == i) as u8 as f64
            }
        });
        let (q, h2) = agent.infer(store, x.view(), hid.view());
        qs.push(rows_of(&q));
        hs.push(rows_of(&h2));
        hid = h2;
    }
    (qs, hs)
}

fn rows_of(m: &Mat) -> Vec<V> {
    m.rows()
        .into_iter()
        .map(|r| r.iter().map(|&x| x as f64).collect())
        .collect()
}

fn argmax_avail(v: &[f64], avail: &[bool]) -> usize {
    let mut best = None;
    for a in 0..v.len() {
        if avail[a] && best.is_none_or(|b: usize| v[a] > v[b]) {
            best = Some(a);
        }
    }
    best.expect("an available action")
}

fn max_avail(v: &[f64], avail: &[bool]) -> f64 {
    v[argmax_avail(v, avail)]
}

fn one_hot_joint(acts: &[usize]) -> V {
    let mut v = vec![0.0; N * NA];
    for (i, &a) in acts.iter().enumerate() {
        v[i * NA + a] = 1.0;
    }
    v
}

/// `log softmax` over the available entries (unavailable ones are skipped by the caller).
fn log_softmax_avail(v: &[f64], avail: &[bool]) -> V {
    let m = max_avail(v, avail);
    let z: f64 = (0..v.len())
        .filter(|&a| avail[a])
        .map(|a| (v[a] - m).exp())
        .sum();
    v.iter().map(|&x| x - m - z.ln()).collect()
}

/// The networks the reference reads, whichever family the learner is.
struct Nets {
    agent: RnnAgent,
    mixer: Option<Head>,
    joint: Option<Joint>,
    qtran: Option<QtranJoint>,
    instructor: Option<Instructor>,
}

/// The driver of one deep family.
enum Deep {
    Factored(Driver<Factored>),
    Wqmix(Driver<Wqmix>),
    Qtran(Driver<Qtran>),
    Ovi(Driver<Ovi>),
}

/// A deep learner of any family, with its config and networks.
struct Learner {
    algo: Algo,
    cfg: LearnerConfig,
    nets: Nets,
    deep: Deep,
}

macro_rules! each {
    ($deep:expr, $d:ident => $e:expr) => {
        match $deep {
            Deep::Factored($d) => $e,
            Deep::Wqmix($d) => $e,
            Deep::Qtran($d) => $e,
            Deep::Ovi($d) => $e,
        }
    };
}

impl Learner {
    fn new(cfg: &LearnerConfig, seed: u64) -> Learner {
        let rng = &mut seeds::rng(seed, Stream::Init, 0);
        let (deep, nets) = match cfg.algo {
            Algo::Vdn | Algo::Qmix | Algo::Qplex => {
                let d = Driver::<Factored>::with_rng(cfg, spec(), seed, rng);
                let l = d.learner();
                let nets = Nets {
                    agent: l.agent().clone(),
                    mixer: Some(l.head().clone()),
                    joint: None,
                    qtran: None,
                    instructor: None,
                };
                (Deep::Factored(d), nets)
            }
            Algo::CwQmix | Algo::OwQmix => {
                let d = Driver::<Wqmix>::with_rng(cfg, spec(), seed, rng);
                let l = d.learner();
                let nets = Nets {
                    agent: l.agent().clone(),
                    mixer: Some(l.head().clone()),
                    joint: Some(l.central().clone()),
                    qtran: None,
                    instructor: None,
                };
                (Deep::Wqmix(d), nets)
            }
            Algo::Qtran => {
                let d = Driver::<Qtran>::with_rng(cfg, spec(), seed, rng);
                let l = d.learner();
                let nets = Nets {
                    agent: l.agent().clone(),
                    mixer: None,
                    joint: None,
                    qtran: Some(l.joint().clone()),
                    instructor: None,
                };
                (Deep::Qtran(d), nets)
            }
            Algo::QmixOvi | Algo::QplexOvi => {
                let d = Driver::<Ovi>::with_rng(cfg, spec(), seed, rng);
                let l = d.learner();
                let nets = Nets {
                    agent: l.agent().clone(),
                    mixer: Some(l.head().clone()),
                    joint: Some(l.joint().clone()),
                    qtran: None,
                    instructor: Some(l.instructor().clone()),
                };
                (Deep::Ovi(d), nets)
            }
            other => panic!("{other:?} is not a deep learner of this fixture"),
        };
        Learner {
            algo: cfg.algo,
            cfg: cfg.clone(),
            nets,
            deep,
        }
    }

    fn params(&self) -> &ParamStore {
        each!(&self.deep, d => d.params())
    }

    fn target(&self) -> &ParamStore {
        each!(&self.deep, d => d.target())
    }

    fn set_target(&mut self, store: ParamStore) {
        each!(&mut self.deep, d => *d.target_mut() = store)
    }

    fn train(&mut self, batch: &Batch, episode: u64) -> Result<TrainReport, NonFiniteLoss> {
        each!(&mut self.deep, d => d.train(batch, episode))
    }
}

/// A learner initialised from seed 0 whose target networks hold the parameters of seed 1.
fn learner(cfg: &LearnerConfig) -> Learner {
    let mut l = Learner::new(cfg, 0);
    let other = Learner::new(cfg, 1);
    l.set_target(other.params().clone());
    l
}

/// Marks some actions unavailable so that the masked greedy action differs from the
/// unmasked one: on every other agent-step, the online agents' favourite (or, when it was
/// the action taken, another one) becomes unavailable.
fn mask_some_actions(h: &mut Hand, l: &Learner) {
    for e in 0..h.len.len() {
        let (q, _) = unroll(&l.nets.agent, l.params(), h, e);
        for t in 0..=h.len[e] {
            for i in 0..N {
                if (e + t + i) % 2 == 1 {
                    continue;
                }
                let mut drop = argmax_avail(&q[t][i], &[true; NA]);
                if t < h.len[e] && h.actions[e][t][i] == drop {
                    drop = (drop + 1) % NA;
                }
                h.avail[e][t][i][drop] = false;
            }
        }
    }
}

/// Everything the reference reads from the networks, for one learner.
struct Reference<'a> {
    l: &'a Learner,
    h: &'a Hand,
    online: ParamStore,
    target: ParamStore,
    q: Vec<Vec<Vec<V>>>,
    tq: Vec<Vec<Vec<V>>>,
    hid: Vec<Vec<Vec<V>>>,
    thid: Vec<Vec<Vec<V>>>,
    qc: Vec<Vec<Vec<V>>>,
    tqc: Vec<Vec<Vec<V>>>,
}

impl<'a> Reference<'a> {
    fn new(l: &'a Learner, h: &'a Hand) -> Self {
        let (online, target) = (l.params().clone(), l.target().clone());
        let mut r = Reference {
            l,
            h,
            q: vec![],
            tq: vec![],
            hid: vec![],
            thid: vec![],
            qc: vec![],
            tqc: vec![],
            online,
            target,
        };
        for e in 0..h.len.len() {
            let (q, hid) = unroll(&l.nets.agent, &r.online, h, e);
            let (tq, thid) = unroll(&l.nets.agent, &r.target, h, e);
            r.q.push(q);
            r.hid.push(hid);
            r.tq.push(tq);
            r.thid.push(thid);
            if let Some(Joint::Central { agent, .. }) = &l.nets.joint {
                r.qc.push(unroll(agent, &r.online, h, e).0);
                r.tqc.push(unroll(agent, &r.target, h, e).0);
            }
        }
        r
    }

    fn greedy(&self, e: usize, t: usize) -> Vec<usize> {
        (0..N)
            .map(|i| argmax_avail(&self.q[e][t][i], &self.h.avail[e][t][i]))
            .collect()
    }

    fn chosen(q: &[V], acts: &[usize]) -> V {
        (0..N).map(|i| q[i][acts[i]]).collect()
    }

    fn maxes(&self, q: &[V], e: usize, t: usize) -> V {
        (0..N)
            .map(|i| max_avail(&q[i], &self.h.avail[e][t][i]))
            .collect()
    }

    /// The factored head on one sample: `Q_tot(q-table, actions, step)` under `store`.
    fn q_tot(&self, store: &ParamStore, q: &[V], acts: &[usize], e: usize, t: usize) -> f64 {
        let qs = Self::chosen(q, acts);
        let s = &self.h.state[e][t];
        match self.l.nets.mixer.as_ref().expect("a factored head") {
            Head::Vdn => qs.iter().sum(),
            Head::Qmix(m) => eval1(store, |tp, p| {
                let (a, b) = (row(tp, &qs), row(tp, s));
                m.forward(tp, p, a, b)
            }),
            Head::Qplex(m) => {
                let (oh, mx) = (one_hot_joint(acts), self.maxes(q, e, t));
                eval1(store, |tp, p| {
                    let (a, b, c, d) = (row(tp, &qs), row(tp, s), row(tp, &oh), row(tp, &mx));
                    m.forward(tp, p, a, b, c, d)
                })
            }
        }
    }

    /// The joint value `Q_jt`/`Q*` of `acts` at step `t` of episode `e` under `store`.
    fn q_jt(
        &self,
        store: &ParamStore,
        qc: &[Vec<Vec<V>>],
        acts: &[usize],
        e: usize,
        t: usize,
    ) -> f64 {
        let s = &self.h.state[e][t];
        match self.l.nets.joint.as_ref().expect("joint") {
            Joint::Central { mixer, .. } => {
                let qs = Self::chosen(&qc[e][t], acts);
                eval1(store, |tp, p| {
                    let (a, b) = (row(tp, &qs), row(tp, s));
                    mixer.forward(tp, p, a, b)
                })
            }
            Joint::Mlp(net) => {
                let oh = one_hot_joint(acts);
                eval1(store, |tp, p| {
                    let (a, b) = (row(tp, s), row(tp, &oh));
                    net.forward(tp, p, a, b)
                })
            }
        }
    }

    /// QTRAN's `Q_jt(h, a, s)` and `V(s)` at step `t` of episode `e`.
    fn qtran_q(
        &self,
        store: &ParamStore,
        hid: &[Vec<Vec<V>>],
        acts: &[usize],
        e: usize,
        t: usize,
    ) -> f64 {
        let net = self.l.nets.qtran.as_ref().expect("qtran");
        let hh = &hid[e][t];
        let hm = mat(N, hh[0].len(), |i, j| hh[i][j]);
        let am = mat(N, NA, |i, a| (acts[i] == a) as u8 as f64);
        let s = &self.h.state[e][t];
        eval1(store, |tp, p| {
            let (a, b, c) = (tp.constant(hm), tp.constant(am), row(tp, s));
            net.q_jt(tp, p, a, b, c)
        })
    }

    fn qtran_v(&self, e: usize, t: usize) -> f64 {
        let net = self.l.nets.qtran.as_ref().expect("qtran");
        let s = &self.h.state[e][t];
        eval1(&self.online, |tp, p| {
            let a = row(tp, s);
            net.v(tp, p, a)
        })
    }

    /// The instructors' values `Q_I^i(s_t, ·)` for every agent.
    fn instructors(&self, e: usize, t: usize) -> Vec<V> {
        let inst = self.l.nets.instructor.as_ref().expect("instructors");
        let with_obs = self.l.cfg.ovi.instructor_input == InstructorInput::StateObsId;
        (0..N)
            .map(|i| {
                let mut x = self.h.state[e][t].clone();
                if with_obs {
                    x.extend(&self.h.obs[e][t][i]);
                }
                x.extend((0..N).map(|k| (k == i) as u8 as f64));
                let xm = mat(1, x.len(), |_, j| x[j]);
                inst.net
                    .infer(&self.online, xm.view())
                    .row(0)
                    .iter()
                    .map(|&v| v as f64)
                    .collect()
            })
            .collect()
    }

    /// The double-Q target of one sample: `y = r + γ(1 − term)·next`, where `next` is the
    /// target network's value of the online greedy joint action at `t + 1`.
    fn y(&self, e: usize, t: usize) -> f64 {
        let a_next = self.greedy(e, t + 1);
        let next = match self.l.algo {
            Algo::Vdn | Algo::Qmix | Algo::Qplex => {
                self.q_tot(&self.target, &self.tq[e][t + 1], &a_next, e, t + 1)
            }
            Algo::CwQmix | Algo::OwQmix | Algo::QmixOvi | Algo::QplexOvi => {
                self.q_jt(&self.target, &self.tqc, &a_next, e, t + 1)
            }
            Algo::Qtran => self.qtran_q(&self.target, &self.thid, &a_next, e, t + 1),
            Algo::TabularOvi | Algo::Maven => unreachable!(),
        };
        let done = self.h.terminal(e, t) as u8 as f64;
        self.h.rewards[e][t] + GAMMA * (1.0 - done) * next
    }

    /// The expected `(terms, diagnostics)` of one update.
    fn expected(&self) -> (Vec<(&'static str, f64)>, Vec<(&'static str, f64)>) {
        let cfg = &self.l.cfg;
        let samples = self.h.samples();
        let m = samples.len() as f64;
        let mean = |f: &dyn Fn(usize, usize) -> f64| {
            samples.iter().map(|&(e, t)| f(e, t)).sum::<f64>() / m
        };
        let y = |e: usize, t: usize| self.y(e, t);
        let taken = |e: usize, t: usize| self.h.actions[e][t].clone();
        let q_tot =
            |e: usize, t: usize| self.q_tot(&self.online, &self.q[e][t], &taken(e, t), e, t);
        let mut diag = vec![];
        let terms = match self.l.algo {
            Algo::Vdn | Algo::Qmix | Algo::Qplex => {
                let td = mean(&|e, t| (q_tot(e, t) - y(e, t)).powi(2));
                vec![("loss", td), ("loss_td", td)]
            }
            Algo::CwQmix | Algo::OwQmix => {
                let alpha = cfg.wqmix.w_alpha;
                let w = |e: usize, t: usize| -> f64 {
                    let yv = y(e, t);
                    let full = if self.l.algo == Algo::OwQmix {
                        q_tot(e, t) < yv
                    } else {
                        let g = self.greedy(e, t);
                        taken(e, t) == g || yv > self.q_jt(&self.target, &self.tqc, &g, e, t)
                    };
                    if full {
                        1.0
                    } else {
                        alpha
                    }
                };
                let l_qmix = mean(&|e, t| w(e, t) * (q_tot(e, t) - y(e, t)).powi(2));
                let l_central = mean(&|e, t| {
                    (self.q_jt(&self.online, &self.qc, &taken(e, t), e, t) - y(e, t)).powi(2)
                });
                diag.push(("w_one_frac", mean(&|e, t| (w(e, t) == 1.0) as u8 as f64)));
                vec![
                    ("loss", l_qmix + l_central),
                    ("loss_qmix", l_qmix),
                    ("loss_central", l_central),
                ]
            }
            Algo::Qtran => {
                let l_td = mean(&|e, t| {
                    (self.qtran_q(&self.online, &self.hid, &taken(e, t), e, t) - y(e, t)).powi(2)
                });
                let l_opt = mean(&|e, t| {
                    let sum_max: f64 = self.maxes(&self.q[e][t], e, t).iter().sum();
                    let g = self.greedy(e, t);
                    (sum_max - self.qtran_q(&self.online, &self.hid, &g, e, t) + self.qtran_v(e, t))
                        .powi(2)
                });
                let l_nopt = mean(&|e, t| {
                    let sum_q: f64 = Self::chosen(&self.q[e][t], &taken(e, t)).iter().sum();
                    let d = sum_q - self.qtran_q(&self.online, &self.hid, &taken(e, t), e, t)
                        + self.qtran_v(e, t);
                    d.min(0.0).powi(2)
                });
                vec![
                    (
                        "loss",
                        l_td + cfg.qtran.opt_coef * l_opt + cfg.qtran.nopt_coef * l_nopt,
                    ),
                    ("loss_td", l_td),
                    ("loss_opt", l_opt),
                    ("loss_nopt", l_nopt),
                ]
            }
            Algo::QmixOvi | Algo::QplexOvi => {
                let l_td_jt = mean(&|e, t| {
                    (self.q_jt(&self.online, &self.qc, &taken(e, t), e, t) - y(e, t)).powi(2)
                });
                // L_opt: Σᵢ wᵢ δᵢ², δᵢ = y − Q_I^i(s, aᵢ), wᵢ = 1 if δᵢ ≥ 0 else β.
                let l_opt = mean(&|e, t| {
                    let qi = self.instructors(e, t);
                    (0..N)
                        .map(|i| {
                            let d = y(e, t) - qi[i][taken(e, t)[i]];
                            (if d >= 0.0 { 1.0 } else { cfg.ovi.beta }) * d * d
                        })
                        .sum()
                });
                let suggested = |e: usize, t: usize| -> Vec<usize> {
                    let qi = self.instructors(e, t);
                    (0..N)
                        .map(|i| argmax_avail(&qi[i], &self.h.avail[e][t][i]))
                        .collect()
                };
                let agreement = mean(&|e, t| {
                    let (s, g) = (suggested(e, t), self.greedy(e, t));
                    (0..N).filter(|&i| s[i] == g[i]).count() as f64 / N as f64
                });
                diag.push(("instructor_agreement", agreement));
                if self.l.algo == Algo::QmixOvi {
                    // Eq. 8: ω = 1 on the suggested joint action or where y beats its value
                    // (or, as the `omega` ablations, on one of the two only).
                    let omega = |e: usize, t: usize| -> f64 {
                        let s = suggested(e, t);
                        let same = taken(e, t) == s;
                        let beats = y(e, t) > self.q_jt(&self.target, &self.tqc, &s, e, t);
                        let full = match cfg.ovi.omega {
                            OmegaRule::Either => same || beats,
                            OmegaRule::Suggestion => same,
                            OmegaRule::Target => beats,
                        };
                        if full {
                            1.0
                        } else {
                            cfg.ovi.lambda
                        }
                    };
                    let l_g = mean(&|e, t| omega(e, t) * (q_tot(e, t) - y(e, t)).powi(2));
                    diag.push((
                        "omega_one_frac",
                        mean(&|e, t| (omega(e, t) == 1.0) as u8 as f64),
                    ));
                    vec![
                        ("loss", l_td_jt + l_g + l_opt),
                        ("loss_td_jt", l_td_jt),
                        ("loss_g", l_g),
                        ("loss_opt", l_opt),
                    ]
                } else {
                    let l_td = mean(&|e, t| (q_tot(e, t) - y(e, t)).powi(2));
                    // Eq. 9–10: Σᵢ KL(πᵢ ‖ π_I^i) over the available actions, with
                    // π_I^i = softmax(Q_I^i / T).
                    let temperature = cfg.ovi.instructor_temperature;
                    let kl = |e: usize, t: usize| -> f64 {
                        let qi = self.instructors(e, t);
                        (0..N)
                            .map(|i| {
                                let av = &self.h.avail[e][t][i];
                                let lp = log_softmax_avail(&self.q[e][t][i], av);
                                let cooled: Vec<f64> =
                                    qi[i].iter().map(|q| q / temperature).collect();
                                let lpi = log_softmax_avail(&cooled, av);
                                (0..NA)
                                    .filter(|&a| av[a])
                                    .map(|a| lp[a].exp() * (lp[a] - lpi[a]))
                                    .sum::<f64>()
                            })
                            .sum()
                    };
                    let l_l = mean(&kl);
                    diag.push(("kl_mean", l_l / N as f64));
                    vec![
                        ("loss", l_td + l_td_jt + cfg.ovi.kl_coef * l_l + l_opt),
                        ("loss_td", l_td),
                        ("loss_td_jt", l_td_jt),
                        ("loss_l", l_l),
                        ("loss_opt", l_opt),
                    ]
                }
            }
            Algo::TabularOvi | Algo::Maven => unreachable!(),
        };
        if self.l.algo != Algo::Qtran {
            diag.push(("q_tot_mean", mean(&|e, t| q_tot(e, t))));
            diag.push(("target_mean", mean(&y)));
        }
        (terms, diag)
    }
}

/// Agreement of a reported term with the reference. The reference is f64 throughout and
/// reads the networks' outputs in the build's precision: in the f64 build the two differ
/// only by summation order, ~1e-15 relative, so 1e-10 is far above rounding and far below
/// any wrong rule; in f32 the learner's own arithmetic rounds to ~6e-8 per operation over
/// chains of a few dozen operations, so 1e-5 relative (plus 1e-6 absolute for near-zero
/// terms such as an inactive `L_nopt`).
fn close(found: f64, expected: f64) -> bool {
    let (rel, abs) = if cfg!(feature = "f64") {
        (1e-10, 1e-12)
    } else {
        (1e-5, 1e-6)
    };
    (found - expected).abs() <= rel * expected.abs() + abs
}

fn assert_named(what: &str, found: &[(&'static str, f64)], expected: &[(&'static str, f64)]) {
    let names = |v: &[(&str, f64)]| {
        let mut n: Vec<String> = v.iter().map(|(k, _)| k.to_string()).collect();
        n.sort();
        n
    };
    assert_eq!(names(found), names(expected), "{what}: names");
    for &(k, e) in expected {
        let f = found.iter().find(|(n, _)| *n == k).expect("present").1;
        assert!(close(f, e), "{what} `{k}`: learner {f}, by hand {e}");
    }
}

/// Builds the fixture for `cfg`, checks it exercises masking and double-Q, runs one update
/// and compares every reported term and diagnostic with the reference.
fn check(cfg: &LearnerConfig) -> TrainReport {
    let mut l = learner(cfg);
    let mut h = Hand::new();
    mask_some_actions(&mut h, &l);
    let r = Reference::new(&l, &h);
    // The fixture must make masking and double-Q matter.
    let mut masked_differs = false;
    let mut target_differs = false;
    for (e, t) in h.samples() {
        for i in 0..N {
            let q = &r.q[e][t + 1][i];
            let g = argmax_avail(q, &h.avail[e][t + 1][i]);
            masked_differs |= g != argmax_avail(q, &[true; NA]);
            target_differs |= g != argmax_avail(&r.tq[e][t + 1][i], &h.avail[e][t + 1][i]);
        }
    }
    assert!(masked_differs && target_differs, "the fixture is too easy");
    let (terms, diag) = r.expected();
    let batch = h.batch();
    assert_eq!((batch.b, batch.t), (2, 3));
    let report = l.train(&batch, 1).expect("finite");
    assert_eq!(report.terms[0].0, "loss");
    assert_named(cfg.algo.name(), &report.terms, &terms);
    assert_named(cfg.algo.name(), &report.diagnostics, &diag);
    assert!(report.grad_norm.is_finite() && report.grad_norm > 0.0);
    report
}

#[test]
fn vdn_td_loss_matches_the_hand_computed_double_q_target() {
    check(&cfg(Algo::Vdn));
}

#[test]
fn qmix_td_loss_matches_the_hand_computed_double_q_target() {
    check(&cfg(Algo::Qmix));
}

#[test]
fn qplex_td_loss_matches_with_target_maxima_and_greedy_one_hots() {
    check(&cfg(Algo::Qplex));
}

#[test]
fn cw_qmix_weights_and_central_loss_match_by_hand() {
    let r = check(&cfg(Algo::CwQmix));
    let w = r
        .diagnostics
        .iter()
        .find(|(k, _)| *k == "w_one_frac")
        .unwrap()
        .1;
    assert!(w > 0.0 && w < 1.0, "both CW weights occur (w_one_frac {w})");
}

#[test]
fn ow_qmix_weights_and_central_loss_match_by_hand() {
    let r = check(&cfg(Algo::OwQmix));
    let w = r
        .diagnostics
        .iter()
        .find(|(k, _)| *k == "w_one_frac")
        .unwrap()
        .1;
    assert!(w > 0.0 && w < 1.0, "both OW weights occur (w_one_frac {w})");
}

#[test]
fn qtran_td_opt_and_nopt_terms_match_by_hand() {
    let r = check(&cfg(Algo::Qtran));
    let nopt = r.terms.iter().find(|(k, _)| *k == "loss_nopt").unwrap().1;
    assert!(
        nopt > 0.0,
        "the min(0, ·) of L_nopt is active on some sample"
    );
}

#[test]
fn qmix_ovi_eq_11_terms_match_by_hand() {
    let r = check(&cfg(Algo::QmixOvi));
    let w = r
        .diagnostics
        .iter()
        .find(|(k, _)| *k == "omega_one_frac")
        .unwrap()
        .1;
    assert!(
        w > 0.0 && w < 1.0,
        "both ω values occur (omega_one_frac {w})"
    );
}

#[test]
fn qmix_ovi_with_one_clause_of_eq_8_matches_by_hand() {
    let frac = |rule| {
        let mut c = cfg(Algo::QmixOvi);
        c.ovi.omega = rule;
        let r = check(&c);
        r.diagnostics
            .iter()
            .find(|(k, _)| *k == "omega_one_frac")
            .unwrap()
            .1
    };
    let (either, suggestion, target) = (
        frac(OmegaRule::Either),
        frac(OmegaRule::Suggestion),
        frac(OmegaRule::Target),
    );
    // Each clause alone gives full weight to a subset of what both give. On this batch no
    // taken joint action is the suggestion, so the suggestion clause alone keeps nothing
    // (the switch reaches the loss) and the target clause keeps all that both keep.
    assert_eq!(suggestion, 0.0, "{suggestion} {target} {either}");
    assert!(
        either > 0.0 && target == either,
        "{suggestion} {target} {either}"
    );
}

#[test]
fn qmix_ovi_with_the_mlp_joint_and_state_id_instructors_matches_by_hand() {
    let mut c = cfg(Algo::QmixOvi);
    c.ovi.joint = JointKind::Mlp;
    c.ovi.instructor_input = InstructorInput::StateId;
    check(&c);
}

#[test]
fn qplex_ovi_eq_12_terms_and_masked_kl_match_by_hand() {
    check(&cfg(Algo::QplexOvi));
}

#[test]
fn qplex_ovi_with_the_mlp_joint_matches_by_hand() {
    let mut c = cfg(Algo::QplexOvi);
    c.ovi.joint = JointKind::Mlp;
    check(&c);
}

#[test]
fn ovi_instructor_weights_see_both_signs_of_delta() {
    // With β = 0.3, L_opt must differ from the unweighted mean of δ² — i.e. the fixture has
    // negative δ — and from β times it — i.e. it has positive δ.
    let mut l = learner(&cfg(Algo::QmixOvi));
    let mut h = Hand::new();
    mask_some_actions(&mut h, &l);
    let r = Reference::new(&l, &h);
    let (mut pos, mut neg) = (0, 0);
    for (e, t) in h.samples() {
        let qi = r.instructors(e, t);
        for i in 0..N {
            let d = r.y(e, t) - qi[i][h.actions[e][t][i]];
            if d >= 0.0 {
                pos += 1;
            } else {
                neg += 1;
            }
        }
    }
    assert!(
        pos > 0 && neg > 0,
        "δ signs: {pos} non-negative, {neg} negative"
    );
    l.train(&h.batch(), 1).unwrap();
}

const DEEP: [Algo; 8] = [
    Algo::Vdn,
    Algo::Qmix,
    Algo::Qplex,
    Algo::CwQmix,
    Algo::OwQmix,
    Algo::Qtran,
    Algo::QmixOvi,
    Algo::QplexOvi,
];

/// The terms of one update of a fresh learner on `batch`.
fn terms_of(algo: Algo, batch: &Batch) -> Vec<(&'static str, f64)> {
    let mut l = learner(&cfg(algo));
    let r = l.train(batch, 1).unwrap();
    let mut v = r.terms;
    v.extend(r.diagnostics);
    v
}

fn fixture(algo: Algo) -> Hand {
    let l = learner(&cfg(algo));
    let mut h = Hand::new();
    mask_some_actions(&mut h, &l);
    h
}

#[test]
fn truncated_episode_bootstraps_from_the_state_after_its_end_and_terminated_does_not() {
    for algo in DEEP {
        let h = fixture(algo);
        let base = terms_of(algo, &h.batch());
        // Episode B terminated at its last step: what follows it is never read.
        let mut hb = h.clone();
        for i in 0..N {
            hb.obs[1][2][i] = vec![7.0, -3.0, 5.0];
        }
        hb.state[1][2] = vec![-4.0, 9.0, 2.0, -6.0];
        assert_eq!(terms_of(algo, &hb.batch()), base, "{algo:?}: terminal B");
        // Episode A was cut by the limit: its last target bootstraps from step 3.
        let mut ha = h.clone();
        for i in 0..N {
            ha.obs[0][3][i] = vec![7.0, -3.0, 5.0];
        }
        ha.state[0][3] = vec![-4.0, 9.0, 2.0, -6.0];
        let changed = terms_of(algo, &ha.batch());
        assert_ne!(changed, base, "{algo:?}: truncated A must bootstrap");
        // …and would not if it were terminal.
        let mut hat = ha.clone();
        hat.terminated[0] = true;
        let mut hbt = h.clone();
        hbt.terminated[0] = true;
        assert_eq!(
            terms_of(algo, &hat.batch()),
            terms_of(algo, &hbt.batch()),
            "{algo:?}: terminal A ignores step 3"
        );
        // The targets themselves: y = r + γ·next on A's last step, y = r on B's.
        let l = learner(&cfg(algo));
        let r = Reference::new(&l, &h);
        assert_eq!(r.y(1, 1), h.rewards[1][1]);
        assert_ne!(r.y(0, 2), h.rewards[0][2]);
    }
}

#[test]
fn padding_has_no_effect_on_any_loss_term() {
    for algo in DEEP {
        let h = fixture(algo);
        let batch = h.batch();
        let base = terms_of(algo, &batch);
        // Garbage in B's padded step (t = 2 is past its end, t = 3 past the recorded one).
        let mut g = batch.clone();
        g.rewards[[2 * 2 + 1, 0]] = 1e3;
        g.obs[3].row_mut(2).fill(9.0);
        g.obs[3].row_mut(3).fill(-9.0);
        g.states[3].row_mut(1).fill(5.0);
        g.actions[2][2] = 2;
        g.actions[2][3] = 1;
        assert_eq!(terms_of(algo, &g), base, "{algo:?}: padded step");
        // An all-padding episode (length 0, mask 0) changes nothing: the normalisation
        // counts real steps only.
        let mut hz = h.clone();
        hz.len.push(0);
        hz.terminated.push(false);
        hz.obs.push(vec![vec![vec![0.5, -0.5, 1.5]; N]]);
        hz.state.push(vec![vec![1.0, 2.0, 3.0, 4.0]]);
        hz.avail.push(vec![vec![vec![true; NA]; N]]);
        hz.actions.push(vec![]);
        hz.rewards.push(vec![]);
        let bz = hz.batch();
        assert_eq!((bz.b, bz.t, bz.mask_sum()), (3, 3, 5.0));
        let padded = terms_of(algo, &bz);
        assert_eq!(padded.len(), base.len());
        for ((k, a), (_, b)) in padded.iter().zip(&base) {
            assert!(
                close(*a, *b),
                "{algo:?} `{k}`: {a} with a padded episode, {b} without"
            );
        }
    }
}

#[test]
fn tabular_ovi_sweep_applies_eq_3_and_eq_4_in_order() {
    let spec = EnvSpec {
        n_agents: 2,
        n_actions: 3,
        obs_dim: 1,
        state_dim: 1,
        episode_limit: 1,
    };
    let (alpha, beta) = (0.5, 0.2);
    let payoff = [[8.0, -12.0, -12.0], [-12.0, 6.0, 0.0], [-12.0, 0.0, 6.0]];
    let joint = [[0, 0], [1, 0], [0, 0], [2, 2]];
    let eps: Vec<Episode> = joint
        .iter()
        .map(|a| Episode {
            len: 1,
            n_agents: 2,
            obs: Packed::new(&[0.0; 4]),
            state: Packed::new(&[0.0; 2]),
            avail: Packed::new(&[1.0; 12]),
            actions: vec![a[0] as u16, a[1] as u16],
            rewards: vec![payoff[a[0]][a[1]] as f32],
            terminated: true,
            noise: None,
        })
        .collect();
    let refs: Vec<&Episode> = eps.iter().collect();
    let mut q_jt = [0.0f64; 9];
    let mut qi = [[0.0f64; 3]; 2];
    let mut abs = 0.0;
    for a in &joint {
        let r = payoff[a[0]][a[1]];
        let k = a[0] * 3 + a[1];
        q_jt[k] = (1.0 - alpha) * q_jt[k] + alpha * r;
        for i in 0..2 {
            let d = r - qi[i][a[i]];
            qi[i][a[i]] += if d >= 0.0 {
                alpha * d
            } else {
                alpha * beta * d
            };
            abs += d.abs();
        }
    }
    let cfg = LearnerConfig {
        algo: Algo::TabularOvi,
        tabular: TabularConfig { alpha },
        ovi: OviConfig {
            beta,
            ..OviConfig::default()
        },
        ..LearnerConfig::default()
    };
    let mut learner = AnyLearner::new(&cfg, spec, 0);
    let report = learner.train_episodes(&refs, spec, 4).unwrap();
    assert_named(
        "tabular",
        &report.terms,
        &[("loss", abs / 8.0), ("instructor_abs_td", abs / 8.0)],
    );
    let Some(t) = learner.downcast_ref::<TabularOvi>() else {
        panic!("tabular")
    };
    for k in 0..9 {
        assert!(close(t.q_jt()[[0, k]] as f64, q_jt[k]), "Q_jt[{k}]");
    }
    for i in 0..2 {
        for a in 0..3 {
            assert!(
                close(t.instructors()[[i, a]] as f64, qi[i][a]),
                "Q_I^{i}[{a}]"
            );
        }
    }
    // Agent 0's a1 entry saw 8 twice (δ ≥ 0, full steps): 0 → 4 → 6.
    assert!(close(qi[0][0], 6.0));
    // Agent 1's a1 entry saw −12 after 8 (δ < 0, β-weighted): 0 → 4 → 4 + 0.5·0.2·(−16) = 2.4 → 5.2.
    assert!(close(qi[1][0], 5.2));
}

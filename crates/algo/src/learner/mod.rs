//! The deep learners: one struct whose parts are chosen by the algorithm.
//!
//! | algorithm | factored learner | joint value | instructors | loss |
//! |---|---|---|---|---|
//! | VDN, QMIX, QPLEX | mixer | – | – | `L_TD` |
//! | CW-QMIX, OW-QMIX | QMIX | central `Q*` | – | weighted `L_TD` + central |
//! | QTRAN | – | QTRAN joint | – | `L_td + L_opt + 0.1 L_nopt` |
//! | QMIX-OVI | QMIX | `Q_jt` | yes | Eq. 11: `L_TD^jt + L_g + L_opt` |
//! | QPLEX-OVI | QPLEX | `Q_jt` | yes | Eq. 12: `L_TD + L_TD^jt + kl·L_l + L_opt` |
//!
//! All parameters live in one [`ParamStore`] under the checkpoint prefixes of interop.md
//! (`agent.`, `mixer.`, `central_agent.`, `central_mixer.`, `joint.`, `instructor.`) and are
//! trained by one optimiser; the target networks are a second store with the same names.

mod losses;
pub mod step;

pub use step::TrainReport;

use crate::config::{Algo, InstructorInput, JointKind, LearnerConfig, OptimizerKind};
use crate::runner::Actor;
use ovi_envs::EnvSpec;
use ovi_mixers::{
    CentralQ, Instructor, JointMlp, QMixer, QmixConfig, QplexConfig, QplexMixer, QtranJoint,
    RnnAgent,
};
use ovi_nn::optim::{Adam, Optimizer, RmsProp};
use ovi_nn::{init::NnRng, ParamStore};
use ovi_tape::{Mat, Tape};

/// The value-decomposition head of the factored learner.
#[derive(Clone, Debug)]
pub enum Mixer {
    /// `Σ qᵢ`.
    Vdn,
    /// QMIX.
    Qmix(QMixer),
    /// QPLEX.
    Qplex(QplexMixer),
    /// No factored mixer (QTRAN sums utilities in its losses).
    None,
}

/// A joint action value `Q_jt(s, a)` learned beside the factored one.
#[derive(Clone, Debug)]
pub enum Joint {
    /// WQMIX's central `Q*`: its own agents and an unconstrained mixer.
    Central {
        /// The central agents (`central_agent.`).
        agent: RnnAgent,
        /// The central mixer (`central_mixer.`).
        mixer: CentralQ,
    },
    /// `MLP([s, onehot(a)])` (`joint.`).
    Mlp(JointMlp),
}

/// Every network of a learner (handles into its parameter stores).
#[derive(Clone, Debug)]
pub struct Nets {
    /// The agents `Qᵢ(τᵢ, ·)`.
    pub agent: RnnAgent,
    /// The factored head.
    pub mixer: Mixer,
    /// CW/OW-QMIX's `Q*` or OVI's `Q_jt`.
    pub joint: Option<Joint>,
    /// OVI's instructors.
    pub instructor: Option<Instructor>,
    /// QTRAN's joint network.
    pub qtran: Option<QtranJoint>,
}

/// A deep MARL learner with its online and target parameters and optimiser.
pub struct Learner {
    /// The algorithm.
    pub algo: Algo,
    /// Hyper-parameters.
    pub cfg: LearnerConfig,
    /// The environment's sizes.
    pub spec: EnvSpec,
    /// Online parameters.
    pub params: ParamStore,
    /// Target parameters (same names and shapes).
    pub target: ParamStore,
    /// The networks.
    pub nets: Nets,
    /// The optimiser over every online parameter.
    pub opt: Optimizer,
    /// Episode counter at the last target copy.
    pub last_target_update: u64,
    tape: Tape,
}

impl Learner {
    /// Builds the networks for `cfg.algo` on an environment of sizes `spec`, initialised
    /// from `rng` in a fixed order.
    pub fn new(cfg: &LearnerConfig, spec: EnvSpec, rng: &mut NnRng) -> Learner {
        let algo = cfg.algo;
        let (n, na, od, sd) = (spec.n_agents, spec.n_actions, spec.obs_dim, spec.state_dim);
        let in_dim = od + na + n;
        let mut s = ParamStore::new();
        let agent = RnnAgent::new(&mut s, "agent", in_dim, cfg.agent_hidden, na, rng);
        let mixer = match algo {
            Algo::Vdn => Mixer::Vdn,
            Algo::Qmix | Algo::CwQmix | Algo::OwQmix | Algo::QmixOvi => {
                let c = QmixConfig {
                    n_agents: n,
                    state_dim: sd,
                    embed_dim: cfg.mixing_embed,
                    hypernet_layers: cfg.hypernet_layers,
                    hypernet_embed: cfg.hypernet_embed,
                };
                Mixer::Qmix(QMixer::new(&mut s, "mixer", c, rng))
            }
            Algo::Qplex | Algo::QplexOvi => {
                let c = QplexConfig {
                    n_agents: n,
                    n_actions: na,
                    state_dim: sd,
                    hypernet_embed: cfg.hypernet_embed,
                    num_kernel: cfg.num_kernel,
                    adv_hypernet_layers: cfg.adv_hypernet_layers,
                    adv_hypernet_embed: cfg.adv_hypernet_embed,
                };
                Mixer::Qplex(QplexMixer::new(&mut s, "mixer", c, rng))
            }
            // MAVEN has its own learner (`crate::maven`).
            Algo::Qtran | Algo::TabularOvi | Algo::Maven => Mixer::None,
        };
        let central = |s: &mut ParamStore, rng: &mut NnRng| Joint::Central {
            agent: RnnAgent::new(s, "central_agent", in_dim, cfg.agent_hidden, na, rng),
            mixer: CentralQ::new(s, "central_mixer", n, sd, cfg.central_embed, rng),
        };
        let joint = match algo {
            Algo::CwQmix | Algo::OwQmix => Some(central(&mut s, rng)),
            Algo::QmixOvi | Algo::QplexOvi => Some(match cfg.joint {
                JointKind::CentralQ => central(&mut s, rng),
                JointKind::Mlp => Joint::Mlp(JointMlp::new(
                    &mut s,
                    "joint",
                    sd,
                    n,
                    na,
                    cfg.joint_embed,
                    rng,
                )),
            }),
            _ => None,
        };
        let instructor = algo.is_ovi().then(|| {
            let inp = instructor_in_dim(cfg.instructor_input, spec);
            Instructor::new(&mut s, "instructor", inp, cfg.instructor_hidden, na, rng)
        });
        let qtran = (algo == Algo::Qtran).then(|| {
            QtranJoint::new(
                &mut s,
                "mixer",
                n,
                na,
                sd,
                cfg.agent_hidden,
                cfg.qtran_embed,
                rng,
            )
        });
        let opt = match cfg.optimizer {
            OptimizerKind::Rmsprop => {
                Optimizer::RmsProp(RmsProp::new(cfg.lr, cfg.rms_alpha, cfg.rms_eps))
            }
            OptimizerKind::Adam => Optimizer::Adam(Adam::new(cfg.lr, 0.9, 0.999, cfg.adam_eps)),
        };
        Learner {
            algo,
            cfg: cfg.clone(),
            spec,
            target: s.clone(),
            params: s,
            nets: Nets {
                agent,
                mixer,
                joint,
                instructor,
                qtran,
            },
            opt,
            last_target_update: 0,
            tape: Tape::new(),
        }
    }

    /// Copies the online parameters into the target networks (every
    /// `target_update_interval` episodes).
    pub fn update_targets(&mut self) {
        self.target.copy_from(&self.params);
    }

    /// A greedy actor over the online agents (for the runner).
    pub fn actor(&self) -> AgentActor<'_> {
        AgentActor {
            agent: &self.nets.agent,
            params: &self.params,
            h: Mat::zeros((0, 0)),
        }
    }

    /// The checkpoint components `(prefix, store)`: online under their own names, targets
    /// under `target.`.
    pub fn stores(&self) -> [(&'static str, &ParamStore); 2] {
        [("", &self.params), ("target.", &self.target)]
    }

    /// Mutable access to both stores (for loading a checkpoint).
    pub fn stores_mut(&mut self) -> [(&'static str, &mut ParamStore); 2] {
        [("", &mut self.params), ("target.", &mut self.target)]
    }
}

/// The width of the instructors' input: `[s, oᵢ, onehot(i)]` or `[s, onehot(i)]`.
pub fn instructor_in_dim(input: InstructorInput, spec: EnvSpec) -> usize {
    match input {
        InstructorInput::StateObsId => spec.state_dim + spec.obs_dim + spec.n_agents,
        InstructorInput::StateId => spec.state_dim + spec.n_agents,
    }
}

/// The online agents acting greedily (the runner adds ε).
pub struct AgentActor<'a> {
    agent: &'a RnnAgent,
    params: &'a ParamStore,
    h: Mat,
}

impl Actor for AgentActor<'_> {
    fn reset(&mut self, n_agents: usize) {
        self.h = Mat::zeros((n_agents, self.agent.hidden()));
    }

    fn utilities(&mut self, inputs: &Mat) -> Mat {
        let (q, h) = self.agent.infer(self.params, inputs.view(), self.h.view());
        self.h = h;
        q
    }
}

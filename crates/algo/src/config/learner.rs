//! The `[learner]` table: what every deep learner shares, and one sub-table per
//! algorithm family.

use super::{Algo, InstructorInput, JointKind, OmegaRule, OptimizerKind, ZPolicyKind};
use serde::{Deserialize, Serialize};

/// The learner's algorithm and hyper-parameters (*ours* where marked): what every deep
/// learner shares at the top of `[learner]`, each family's own keys in its sub-table
/// (`[learner.ovi]`, `[learner.wqmix]`, `[learner.qplex]`, `[learner.qtran]`,
/// `[learner.tabular]`, `[learner.maven]`). Keys that moved into a sub-table are refused
/// at their old place with an error naming the new one ([`MOVED_KEYS`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// The algorithm.
    pub algo: Algo,
    /// Discount γ.
    pub gamma: f64,
    /// Learning rate.
    pub lr: f64,
    /// Optimiser.
    pub optimizer: OptimizerKind,
    /// RMSprop α.
    pub rms_alpha: f64,
    /// RMSprop ε (outside the square root).
    pub rms_eps: f64,
    /// Adam ε.
    pub adam_eps: f64,
    /// Global gradient-norm clip.
    pub grad_clip: f64,
    /// Episodes per batch.
    pub batch_size: usize,
    /// Replay capacity in episodes.
    pub buffer_size: usize,
    /// Hard target copy every this many episodes.
    pub target_update_interval: u64,
    /// ε at the start.
    pub epsilon_start: f64,
    /// ε after annealing.
    pub epsilon_finish: f64,
    /// Environment steps over which ε anneals linearly.
    pub epsilon_anneal_time: u64,
    /// Episodes collected per learner step (pymarl's `batch_size_run`; every learner).
    pub batch_size_run: usize,
    /// Agent GRU hidden width.
    pub agent_hidden: usize,
    /// QMIX mixing embedding E (QMIX, CW/OW-QMIX, QMIX-OVI, MAVEN).
    pub mixing_embed: usize,
    /// QMIX hypernetwork depth (1 or 2).
    pub hypernet_layers: usize,
    /// QMIX/QPLEX hypernetwork hidden width.
    pub hypernet_embed: usize,
    /// QPLEX's attention (QPLEX, QPLEX-OVI).
    pub qplex: QplexConfig,
    /// CW/OW-QMIX's weighting and central `Q*` (also OVI's `joint = "central_q"`).
    pub wqmix: WqmixConfig,
    /// QTRAN's joint network and loss weights.
    pub qtran: QtranConfig,
    /// OVI's instructors, joint value and constraints (QMIX-OVI, QPLEX-OVI, tabular OVI).
    pub ovi: OviConfig,
    /// Tabular OVI's step size.
    pub tabular: TabularConfig,
    /// MAVEN's latent, discriminator and z sampler.
    pub maven: MavenConfig,
}

/// `[learner.qplex]`: QPLEX's attention over agents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QplexConfig {
    /// Attention heads K.
    pub num_kernel: usize,
    /// Attention depth (1, 2 or 3).
    pub adv_hypernet_layers: usize,
    /// Attention hidden width.
    pub adv_hypernet_embed: usize,
}

/// `[learner.wqmix]`: the weighting of CW/OW-QMIX and the central `Q*`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WqmixConfig {
    /// Weight α of down-weighted samples.
    pub w_alpha: f64,
    /// Hidden width of the central `Q*` mixer (also OVI's central `Q_jt`).
    pub central_embed: usize,
}

/// `[learner.qtran]`: QTRAN's joint network and loss weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QtranConfig {
    /// Mixing width of the joint network.
    pub embed: usize,
    /// `L_opt` coefficient.
    pub opt_coef: f64,
    /// `L_nopt` coefficient.
    pub nopt_coef: f64,
}

/// `[learner.ovi]`: the optimistic value instructors (Eq. 1–12).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OviConfig {
    /// β: the instructors' weight on negative TD errors (Eq. 4; also tabular OVI). *Ours*: 0.1.
    pub beta: f64,
    /// λ: the global constraint's weight off the suggested action (Eq. 8). *Ours*: 0.1.
    pub lambda: f64,
    /// Which clauses of Eq. 8 give full weight: `either` (the paper's), or one alone as
    /// an ablation, `suggestion` or `target`.
    pub omega: OmegaRule,
    /// KL coefficient of the local constraint (Eq. 12). *Ours*: 1.
    pub kl_coef: f64,
    /// Temperature `T` of the instructors' policy in the local constraint,
    /// `π_I^i = softmax(Q_I^i(s, ·) / T)` (Eq. 7 at `T` = 1, the paper's form).
    /// Its mode, the suggested action, does not depend on `T`.
    pub instructor_temperature: f64,
    /// The joint value `Q_jt` (`central_q` uses `learner.wqmix.central_embed`).
    pub joint: JointKind,
    /// Hidden width of `joint = "mlp"`.
    pub joint_embed: usize,
    /// What the instructors see.
    pub instructor_input: InstructorInput,
    /// Instructor hidden width.
    pub instructor_hidden: usize,
}

/// `[learner.tabular]`: tabular OVI (its β is `learner.ovi.beta`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TabularConfig {
    /// Learning rate α (Eq. 3/6).
    pub alpha: f64,
}

/// `[learner.maven]`: MAVEN's latent z, discriminator and z sampler (docs/09-maven.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavenConfig {
    /// K, the length of the one-hot latent z (default.yaml: 1).
    pub noise_dim: usize,
    /// The weight of the MI loss, `L = L_TD + mi_loss·L_MI` (default.yaml: 0.1).
    pub mi_loss: f64,
    /// How z is drawn per episode.
    pub z_policy: ZPolicyKind,
    /// The discriminator reads a GRU summary of the trajectory.
    pub rnn_discrim: bool,
    /// The width of the discriminator's aggregator GRU.
    pub rnn_agg_size: usize,
    /// Take the aggregator's state at each episode's last real step (off: the reference's
    /// quirk, the state after the batch's last slot).
    pub rnn_discrim_last_valid: bool,
    /// The discriminator's hidden width d.
    pub discrim_size: usize,
    /// The discriminator's hidden layers L.
    pub discrim_layers: usize,
    /// One-hot greedy actions in place of softmax(Q) in the discriminator's input.
    pub hard_qs: bool,
    /// Detach the discriminator's input and add `mi_scaler·CE` to the TD targets.
    pub mi_intrinsic: bool,
    /// The scale of the intrinsic reward of `mi_intrinsic`.
    pub mi_scaler: f64,
    /// β_H of the z policy's loss `−Σ (R − β_H)·log π_z`.
    pub entropy_scaling: f64,
    /// z-policy (or bandit) optimiser steps per training rollout.
    pub bandit_iters: usize,
    /// FIFO entries drawn (with replacement) per z-policy step.
    pub bandit_batch: usize,
    /// Capacity of the z policy's FIFO of (s₀, z, R).
    pub bandit_buffer: usize,
    /// ε_b of the returns bandit's acting distribution.
    pub bandit_epsilon: f64,
    /// The returns bandit's output scale (R̂ = scale·MLP).
    pub bandit_reward_scaling: f64,
    /// The returns bandit sees s₀ (off: a vector of ones, a plain bandit).
    pub bandit_use_state: bool,
}

/// Every key that moved out of the flat `[learner]` table: `(old, new)`, both relative
/// to `learner.` (`beta` is now `ovi.beta`).
pub const MOVED_KEYS: &[(&str, &str)] = &[
    ("num_kernel", "qplex.num_kernel"),
    ("adv_hypernet_layers", "qplex.adv_hypernet_layers"),
    ("adv_hypernet_embed", "qplex.adv_hypernet_embed"),
    ("w_alpha", "wqmix.w_alpha"),
    ("central_embed", "wqmix.central_embed"),
    ("qtran_embed", "qtran.embed"),
    ("qtran_opt_coef", "qtran.opt_coef"),
    ("qtran_nopt_coef", "qtran.nopt_coef"),
    ("beta", "ovi.beta"),
    ("lambda", "ovi.lambda"),
    ("kl_coef", "ovi.kl_coef"),
    ("instructor_temperature", "ovi.instructor_temperature"),
    ("joint", "ovi.joint"),
    ("joint_embed", "ovi.joint_embed"),
    ("instructor_input", "ovi.instructor_input"),
    ("instructor_hidden", "ovi.instructor_hidden"),
    ("tabular_alpha", "tabular.alpha"),
    ("noise_dim", "maven.noise_dim"),
    ("mi_loss", "maven.mi_loss"),
    ("maven_z_policy", "maven.z_policy"),
    ("rnn_discrim", "maven.rnn_discrim"),
    ("rnn_agg_size", "maven.rnn_agg_size"),
    ("rnn_discrim_last_valid", "maven.rnn_discrim_last_valid"),
    ("discrim_size", "maven.discrim_size"),
    ("discrim_layers", "maven.discrim_layers"),
    ("hard_qs", "maven.hard_qs"),
    ("mi_intrinsic", "maven.mi_intrinsic"),
    ("mi_scaler", "maven.mi_scaler"),
    ("entropy_scaling", "maven.entropy_scaling"),
    ("bandit_iters", "maven.bandit_iters"),
    ("bandit_batch", "maven.bandit_batch"),
    ("bandit_buffer", "maven.bandit_buffer"),
    ("bandit_epsilon", "maven.bandit_epsilon"),
    ("bandit_reward_scaling", "maven.bandit_reward_scaling"),
    ("bandit_use_state", "maven.bandit_use_state"),
];

impl Default for LearnerConfig {
    fn default() -> Self {
        LearnerConfig {
            algo: Algo::Qmix,
            gamma: 0.99,
            lr: 5e-4,
            optimizer: OptimizerKind::Rmsprop,
            rms_alpha: 0.99,
            rms_eps: 1e-5,
            adam_eps: 1e-8,
            grad_clip: 10.0,
            batch_size: 32,
            buffer_size: 5000,
            target_update_interval: 200,
            epsilon_start: 1.0,
            epsilon_finish: 0.05,
            epsilon_anneal_time: 50_000,
            batch_size_run: 1,
            agent_hidden: 64,
            mixing_embed: 32,
            hypernet_layers: 2,
            hypernet_embed: 64,
            qplex: QplexConfig::default(),
            wqmix: WqmixConfig::default(),
            qtran: QtranConfig::default(),
            ovi: OviConfig::default(),
            tabular: TabularConfig::default(),
            maven: MavenConfig::default(),
        }
    }
}

impl Default for QplexConfig {
    fn default() -> Self {
        QplexConfig {
            num_kernel: 4,
            adv_hypernet_layers: 1,
            adv_hypernet_embed: 64,
        }
    }
}

impl Default for WqmixConfig {
    fn default() -> Self {
        WqmixConfig {
            w_alpha: 0.1,
            central_embed: 256,
        }
    }
}

impl Default for QtranConfig {
    fn default() -> Self {
        QtranConfig {
            embed: 64,
            opt_coef: 1.0,
            nopt_coef: 0.1,
        }
    }
}

impl Default for OviConfig {
    fn default() -> Self {
        OviConfig {
            beta: 0.1,
            lambda: 0.1,
            omega: OmegaRule::Either,
            kl_coef: 1.0,
            instructor_temperature: 1.0,
            joint: JointKind::CentralQ,
            joint_embed: 256,
            instructor_input: InstructorInput::StateObsId,
            instructor_hidden: 64,
        }
    }
}

impl Default for TabularConfig {
    fn default() -> Self {
        TabularConfig { alpha: 0.1 }
    }
}

impl Default for MavenConfig {
    fn default() -> Self {
        MavenConfig {
            noise_dim: 1,
            mi_loss: 0.1,
            z_policy: ZPolicyKind::Uniform,
            rnn_discrim: false,
            rnn_agg_size: 32,
            rnn_discrim_last_valid: false,
            discrim_size: 64,
            discrim_layers: 3,
            hard_qs: false,
            mi_intrinsic: false,
            mi_scaler: 0.1,
            entropy_scaling: 0.001,
            bandit_iters: 8,
            bandit_batch: 64,
            bandit_buffer: 512,
            bandit_epsilon: 0.1,
            bandit_reward_scaling: 20.0,
            bandit_use_state: true,
        }
    }
}

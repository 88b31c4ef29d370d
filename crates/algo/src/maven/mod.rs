//! MAVEN (Mahajan et al., 2019), as the authors' code computes it (maven.md): QMIX with
//! every agent and the mixer conditioned on one discrete latent z per episode, and a
//! variational discriminator whose cross-entropy, scaled by `mi_loss`, is added to the TD
//! loss. That term is a lower bound on the mutual information between z and the agents'
//! behaviour, so minimising it makes behaviour differ between values of z: each z commits
//! the team to one mode of exploration for a whole episode.
//!
//! | part | where |
//! |---|---|
//! | z drawn once per episode (uniform, π_z(·\|s₀), returns bandit) | [`z`], [`MavenActor`] |
//! | agent with a hypernetwork output layer on `[z, onehot(i)]` | [`nets::NoiseAgent`] |
//! | QMIX mixer on `[s, z]` | [`ovi_mixers::QMixer`] |
//! | discriminator, per step or on a GRU summary | [`nets::Discriminator`] |
//! | `L = L_TD + mi_loss·L_MI`, double-Q targets | [`learner`] |
//!
//! Parameters: `agent.`, `mixer.`, `discrim.`, `rnn_agg.` in one store trained by one
//! optimiser; the target networks hold the agent and the mixer only (the discriminator has
//! no target copy). A learned z sampler has its own parameters and optimiser.
//!
//! ```
//! use ovi_algo::maven::{Maven, MavenBatch};
//! use ovi_algo::{presets, runner, seeds};
//! let cfg = presets::config("matrix-ovi/maven").unwrap();
//! let mut env = cfg.env.build().unwrap();
//! let spec = env.spec();
//! let mut maven = Maven::new(&cfg.learner, spec, 0);
//! let mut rng = seeds::rng(0, seeds::Stream::Explore, 0);
//! let episodes: Vec<_> = (0..4)
//!     .map(|k| runner::run_episode(env.as_mut(), &mut maven.actor(), k, 1.0, &mut rng).unwrap().0)
//!     .collect();
//! // z is drawn once per episode and recorded with it.
//! assert!(episodes.iter().all(|e| e.noise.as_ref().unwrap().len() == cfg.learner.noise_dim));
//! let batch = MavenBatch::from_episodes(&episodes.iter().collect::<Vec<_>>(), spec, cfg.learner.noise_dim);
//! let report = maven.train(&batch, 4).unwrap();
//! assert_eq!(report.terms[0].0, "loss");
//! assert!(report.terms.iter().any(|(name, _)| *name == "discrim_loss"));
//! ```

mod actor;
pub mod learner;
pub mod nets;
mod tables;
pub mod z;

pub use actor::MavenActor;
pub use learner::MavenLoss;

use crate::batch::Batch;
use crate::buffer::Episode;
use crate::config::{LearnerConfig, OptimizerKind};
use crate::runner::EpisodeStats;
use crate::seeds::{self, Stream};
use nets::{Discriminator, NoiseAgent};
use ovi_envs::EnvSpec;
use ovi_mixers::{QMixer, QmixConfig};
use ovi_nn::checkpoint::{load_prefixed, save_prefixed};
use ovi_nn::optim::{Adam, Optimizer, RmsProp};
use ovi_nn::{init::NnRng, CheckpointError, ParamStore};
use ovi_tape::{Mat, Tape};
use std::path::Path;
use z::{ZSample, ZSampler};

/// MAVEN's networks (handles into [`Maven::params`]; the agent's and the mixer's also into
/// [`Maven::target`]).
#[derive(Clone, Debug)]
pub struct MavenNets {
    /// The noise-conditioned agents.
    pub agent: NoiseAgent,
    /// QMIX on `[s, z]`.
    pub mixer: QMixer,
    /// `q(z | behaviour)`.
    pub discrim: Discriminator,
}

/// The MAVEN learner: networks, optimiser, target networks and the z sampler.
pub struct Maven {
    /// Hyper-parameters.
    pub cfg: LearnerConfig,
    /// The environment's sizes.
    pub spec: EnvSpec,
    /// Online parameters: `agent.`, `mixer.`, `discrim.`, `rnn_agg.`.
    pub params: ParamStore,
    /// Target parameters: `agent.` and `mixer.` only, the first entries of `params`.
    pub target: ParamStore,
    /// The networks.
    pub nets: MavenNets,
    /// The optimiser over every online parameter.
    pub opt: Optimizer,
    /// How z is drawn.
    pub sampler: ZSampler,
    /// Episode counter at the last target copy.
    pub last_target_update: u64,
    tape: Tape,
}

impl Maven {
    /// Builds MAVEN for an environment of sizes `spec`; networks (then a learned sampler's)
    /// are initialised from the run's `seed`, as every learner's.
    pub fn new(cfg: &LearnerConfig, spec: EnvSpec, seed: u64) -> Maven {
        let mut rng = seeds::rng(seed, Stream::Init, 0);
        Maven::with_rng(cfg, spec, seed, &mut rng)
    }

    /// [`Maven::new`] initialised from `rng`.
    pub fn with_rng(cfg: &LearnerConfig, spec: EnvSpec, seed: u64, rng: &mut NnRng) -> Maven {
        let (n, na, od, sd) = (spec.n_agents, spec.n_actions, spec.obs_dim, spec.state_dim);
        let k = cfg.noise_dim;
        let mut s = ParamStore::new();
        let agent = NoiseAgent::new(
            &mut s,
            "agent",
            od + na + n,
            cfg.agent_hidden,
            na,
            n,
            k,
            rng,
        );
        let mc = QmixConfig {
            n_agents: n,
            state_dim: sd + k,
            embed_dim: cfg.mixing_embed,
            hypernet_layers: cfg.hypernet_layers,
            hypernet_embed: cfg.hypernet_embed,
        };
        let mixer = QMixer::new(&mut s, "mixer", mc, rng);
        let target = s.clone();
        let agg = cfg.rnn_discrim.then_some(cfg.rnn_agg_size);
        let discrim = Discriminator::new(
            &mut s,
            n * na + sd,
            cfg.discrim_size,
            cfg.discrim_layers,
            k,
            agg,
            rng,
        );
        let sampler = ZSampler::new(cfg, sd, seed, rng);
        let opt = match cfg.optimizer {
            OptimizerKind::Rmsprop => {
                Optimizer::RmsProp(RmsProp::new(cfg.lr, cfg.rms_alpha, cfg.rms_eps))
            }
            OptimizerKind::Adam => Optimizer::Adam(Adam::new(cfg.lr, 0.9, 0.999, cfg.adam_eps)),
        };
        Maven {
            cfg: cfg.clone(),
            spec,
            params: s,
            target,
            nets: MavenNets {
                agent,
                mixer,
                discrim,
            },
            opt,
            sampler,
            last_target_update: 0,
            tape: Tape::new(),
        }
    }

    /// `K`.
    pub fn noise_dim(&self) -> usize {
        self.cfg.noise_dim
    }

    /// Copies the online agent and mixer into the targets (not the discriminator).
    pub fn update_targets(&mut self) {
        for ((_, p), t) in self.params.iter().zip(self.target.values_mut()) {
            t.assign(&p.value);
        }
    }

    /// The greedy actor, drawing z from the training sampler.
    pub fn actor(&self) -> MavenActor<'_> {
        MavenActor::new(self, false)
    }

    /// The greedy actor with z uniform (the reference's `test_uni_` block).
    pub fn uniform_z_actor(&self) -> MavenActor<'_> {
        MavenActor::new(self, true)
    }

    /// Ends a training rollout: a learned z sampler stores `(s₀, z, R)` of each episode and
    /// trains (maven.md §1), before the learner's step.
    pub fn end_rollout<'a>(&mut self, episodes: impl IntoIterator<Item = &'a Episode>) {
        let sd = self.spec.state_dim;
        let rollout: Vec<ZSample> = episodes
            .into_iter()
            .map(|e| ZSample {
                s0: (0..sd).map(|j| e.state.get(j) as ovi_tape::Real).collect(),
                z: z_index(e, self.cfg.noise_dim),
                ret: e.ret() as ovi_tape::Real,
            })
            .collect();
        self.sampler.end_rollout(&rollout);
    }

    /// The checkpoint components: online under their names, targets under `target.`.
    pub fn stores(&self) -> [(&'static str, &ParamStore); 2] {
        [("", &self.params), ("target.", &self.target)]
    }

    /// Writes parameters (online and `target.`), optimiser state and, for a learned
    /// sampler, its parameters, FIFO and optimiser into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        save_prefixed(dir.join("params.safetensors"), &self.stores())?;
        self.opt
            .save_state(dir.join("optim.safetensors"), &self.params)?;
        match self.sampler.learned() {
            Some(l) => l.save(dir),
            None => Ok(()),
        }
    }

    /// Reads what [`Maven::save`] wrote.
    pub fn load(&mut self, dir: &Path, last_target_update: u64) -> Result<(), CheckpointError> {
        let mut stores = [("", &mut self.params), ("target.", &mut self.target)];
        load_prefixed(dir.join("params.safetensors"), &mut stores)?;
        self.opt
            .load_state(dir.join("optim.safetensors"), &self.params)?;
        if let ZSampler::Learned(l) = &mut self.sampler {
            l.load(dir)?;
        }
        self.last_target_update = last_target_update;
        Ok(())
    }
}

/// `k(z)`, the index of an episode's one-hot latent. Panics when the episode carries no
/// latent of length `noise_dim` (it was not collected by a MAVEN actor of this size).
pub fn z_index(e: &Episode, noise_dim: usize) -> usize {
    let z = e
        .noise
        .as_ref()
        .filter(|z| z.len() == noise_dim)
        .unwrap_or_else(|| {
            panic!(
                "MAVEN: an episode without a latent z of length {noise_dim} (found {:?})",
                e.noise.as_ref().map(Vec::len)
            )
        });
    argmax(z)
}

/// The index of the first maximum (`k(z)` of a one-hot z).
pub fn argmax(z: &[f32]) -> usize {
    (0..z.len()).fold(0, |b, j| if z[j] > z[b] { j } else { b })
}

/// The test block's MAVEN keys (maven.md §1, "Test episodes"): `{prefix}return_mean`, the
/// mean return of the episodes with each z, `{prefix}return_z{k}_mean` (null when no
/// episode drew it), the best of those, `{prefix}return_zmax`, and on SMAC-lite the win
/// rate per z, `{prefix}battle_won_z{k}_mean`.
pub fn test_metrics(
    line: &mut serde_json::Map<String, serde_json::Value>,
    prefix: &str,
    stats: &[EpisodeStats],
    zs: &[Option<usize>],
    noise_dim: usize,
    smac: bool,
) {
    use serde_json::Value;
    let mean = |f: &dyn Fn(&EpisodeStats) -> f64, k: Option<usize>| {
        let picked: Vec<f64> = stats
            .iter()
            .zip(zs)
            .filter(|(_, z)| k.is_none() || **z == k)
            .map(|(s, _)| f(s))
            .collect();
        (!picked.is_empty()).then(|| picked.iter().sum::<f64>() / picked.len() as f64)
    };
    let ret = |s: &EpisodeStats| s.ret;
    let won = |s: &EpisodeStats| s.info.battle_won as u8 as f64;
    line.insert(format!("{prefix}return_mean"), mean(&ret, None).into());
    let per_z: Vec<Option<f64>> = (0..noise_dim).map(|k| mean(&ret, Some(k))).collect();
    for (k, v) in per_z.iter().enumerate() {
        line.insert(format!("{prefix}return_z{k}_mean"), (*v).into());
        if smac {
            let w = mean(&won, Some(k));
            line.insert(format!("{prefix}battle_won_z{k}_mean"), w.into());
        }
    }
    let best = per_z
        .iter()
        .flatten()
        .copied()
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
    line.insert(
        format!("{prefix}return_zmax"),
        best.map_or(Value::Null, Value::from),
    );
}

/// A batch of episodes with their latents, laid out as the reference's episode record:
/// z at slot t = 0, zeros at every other slot. The learner reads slot 0 only, so z is
/// fixed for the whole episode.
#[derive(Clone, Debug)]
pub struct MavenBatch {
    /// The episodes' steps.
    pub batch: Batch,
    /// The latent per slot `t ∈ 0..=T`, each `B × K`: one-hot at `t = 0`, zeros elsewhere.
    pub noise: Vec<Mat>,
}

impl MavenBatch {
    /// Unpacks `episodes` (each carrying a one-hot z of length `noise_dim`).
    pub fn from_episodes(episodes: &[&Episode], spec: EnvSpec, noise_dim: usize) -> Self {
        let batch = Batch::from_episodes(episodes, spec);
        let mut noise = vec![Mat::zeros((batch.b, noise_dim)); batch.t + 1];
        for (b, e) in episodes.iter().enumerate() {
            noise[0][[b, z_index(e, noise_dim)]] = 1.0;
        }
        MavenBatch { batch, noise }
    }

    /// The episodes' latents `B × K`, read from slot 0.
    pub fn z(&self) -> &Mat {
        &self.noise[0]
    }

    /// `k(z_b)` of every episode.
    pub fn z_indices(&self) -> Vec<usize> {
        self.z()
            .rows()
            .into_iter()
            .map(|r| (0..r.len()).fold(0, |b, j| if r[j] > r[b] { j } else { b }))
            .collect::<Vec<usize>>()
    }
}

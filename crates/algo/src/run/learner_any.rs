//! A deep learner or the tabular reference, behind one interface for the training loop.

use crate::batch::Batch;
use crate::buffer::Episode;
use crate::config::{Algo, LearnerConfig};
use crate::learner::{step::NonFiniteLoss, Learner, TrainReport};
use crate::maven::{Maven, MavenBatch};
use crate::runner::Actor;
use crate::seeds::{self, Stream};
use crate::tabular::{TabularActor, TabularOvi};
use ovi_envs::EnvSpec;
use ovi_nn::checkpoint::{load_prefixed, save_prefixed};
use ovi_nn::CheckpointError;
use std::path::Path;

/// The learner of a run.
pub enum AnyLearner {
    /// A network learner.
    Deep(Box<Learner>),
    /// Tabular OVI.
    Tabular(TabularOvi),
    /// MAVEN (its own learner: per-episode latent, discriminator, z sampler).
    Maven(Box<Maven>),
}

impl AnyLearner {
    /// Builds the learner of `cfg` for `spec`, initialised from the run's seed.
    pub fn new(cfg: &LearnerConfig, spec: EnvSpec, seed: u64) -> AnyLearner {
        if cfg.algo == Algo::TabularOvi {
            AnyLearner::Tabular(TabularOvi::new(spec, cfg.tabular_alpha, cfg.beta))
        } else if cfg.algo == Algo::Maven {
            AnyLearner::Maven(Box::new(Maven::new(cfg, spec, seed)))
        } else {
            let mut rng = seeds::rng(seed, Stream::Init, 0);
            AnyLearner::Deep(Box::new(Learner::new(cfg, spec, &mut rng)))
        }
    }

    /// One update on sampled `episodes` of an environment of sizes `spec` (what the
    /// training loop calls: MAVEN also reads each episode's z).
    pub fn train_episodes(
        &mut self,
        episodes: &[&Episode],
        spec: EnvSpec,
        episode: u64,
    ) -> Result<TrainReport, NonFiniteLoss> {
        match self {
            AnyLearner::Maven(m) => {
                let mb = MavenBatch::from_episodes(episodes, spec, m.noise_dim());
                m.train(&mb, episode)
            }
            _ => self.train(&Batch::from_episodes(episodes, spec), episode),
        }
    }

    /// One update (see [`Learner::train`]). MAVEN needs the episodes' z: use
    /// [`AnyLearner::train_episodes`] (this panics for MAVEN).
    pub fn train(&mut self, batch: &Batch, episode: u64) -> Result<TrainReport, NonFiniteLoss> {
        match self {
            AnyLearner::Deep(l) => l.train(batch, episode),
            AnyLearner::Maven(_) => {
                panic!("AnyLearner::train: MAVEN reads each episode's z; call train_episodes")
            }
            AnyLearner::Tabular(t) => {
                let d = t.train(batch);
                Ok(TrainReport {
                    terms: vec![("loss", d), ("instructor_abs_td", d)],
                    grad_norm: 0.0,
                    diagnostics: vec![],
                })
            }
        }
    }

    /// A greedy actor.
    pub fn actor(&self) -> Box<dyn Actor + '_> {
        match self {
            AnyLearner::Deep(l) => Box::new(l.actor()),
            AnyLearner::Tabular(t) => Box::new(TabularActor(t)),
            AnyLearner::Maven(m) => Box::new(m.actor()),
        }
    }

    /// A greedy actor that draws MAVEN's z uniformly (the `test_uni_` block); `None` for
    /// learners whose z is not learned (uniform MAVEN, every other learner).
    pub fn uniform_z_actor(&self) -> Option<Box<dyn Actor + '_>> {
        match self {
            AnyLearner::Maven(m) if m.sampler.learned().is_some() => {
                Some(Box::new(m.uniform_z_actor()))
            }
            _ => None,
        }
    }

    /// MAVEN's `K` (`None` for other learners).
    pub fn noise_dim(&self) -> Option<usize> {
        match self {
            AnyLearner::Maven(m) => Some(m.noise_dim()),
            _ => None,
        }
    }

    /// Ends a training rollout of `episodes` (MAVEN's learned z sampler trains here,
    /// before the learner step; a no-op for other learners).
    pub fn end_rollout<'a>(&mut self, episodes: impl IntoIterator<Item = &'a Episode>) {
        if let AnyLearner::Maven(m) = self {
            m.end_rollout(episodes);
        }
    }

    /// The episode of the last target copy (0 for tabular).
    pub fn last_target_update(&self) -> u64 {
        match self {
            AnyLearner::Deep(l) => l.last_target_update,
            AnyLearner::Tabular(_) => 0,
            AnyLearner::Maven(m) => m.last_target_update,
        }
    }

    /// Writes parameters (online and `target.`) and optimiser state into `dir`.
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        match self {
            AnyLearner::Deep(l) => {
                save_prefixed(dir.join("params.safetensors"), &l.stores())?;
                l.opt.save_state(dir.join("optim.safetensors"), &l.params)
            }
            AnyLearner::Tabular(t) => {
                save_prefixed(dir.join("params.safetensors"), &[("", &t.params)])
            }
            AnyLearner::Maven(m) => m.save(dir),
        }
    }

    /// Reads what [`AnyLearner::save`] wrote; `last_target_update` comes from the run state.
    pub fn load(&mut self, dir: &Path, last_target_update: u64) -> Result<(), CheckpointError> {
        match self {
            AnyLearner::Deep(l) => {
                let mut stores = l.stores_mut();
                load_prefixed(dir.join("params.safetensors"), &mut stores)?;
                let l = l.as_mut();
                l.opt.load_state(dir.join("optim.safetensors"), &l.params)?;
                l.last_target_update = last_target_update;
                Ok(())
            }
            AnyLearner::Tabular(t) => {
                load_prefixed(dir.join("params.safetensors"), &mut [("", &mut t.params)])
            }
            AnyLearner::Maven(m) => m.load(dir, last_target_update),
        }
    }
}

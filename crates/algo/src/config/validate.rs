//! Range checks of a config and the compatibility of environment and algorithm; every
//! error names its dotted key.

use super::{env_error, Algo, Config};
use crate::error::ConfigError;
use ovi_envs::EnvConfig;

impl Config {
    /// Range checks and compatibility between environment and algorithm.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.env.validate().map_err(|e| env_error(&e))?;
        let l = &self.learner;
        let c = Check;
        c.unit("gamma", l.gamma)?;
        c.unit("ovi.beta", l.ovi.beta)?;
        c.unit("ovi.lambda", l.ovi.lambda)?;
        c.unit("wqmix.w_alpha", l.wqmix.w_alpha)?;
        c.unit("rms_alpha", l.rms_alpha)?;
        c.unit("epsilon_start", l.epsilon_start)?;
        c.unit("epsilon_finish", l.epsilon_finish)?;
        c.unit("tabular.alpha", l.tabular.alpha)?;
        if l.epsilon_finish > l.epsilon_start {
            return c.bad(
                "epsilon_finish",
                &format!("at most epsilon_start = {}", l.epsilon_start),
                l.epsilon_finish.to_string(),
            );
        }
        c.positive("lr", l.lr)?;
        c.positive("rms_eps", l.rms_eps)?;
        c.positive("adam_eps", l.adam_eps)?;
        c.positive("grad_clip", l.grad_clip)?;
        c.non_negative("ovi.kl_coef", l.ovi.kl_coef)?;
        c.positive("ovi.instructor_temperature", l.ovi.instructor_temperature)?;
        c.non_negative("qtran.opt_coef", l.qtran.opt_coef)?;
        c.non_negative("qtran.nopt_coef", l.qtran.nopt_coef)?;
        c.count("batch_size", l.batch_size)?;
        c.count("buffer_size", l.buffer_size)?;
        c.count("agent_hidden", l.agent_hidden)?;
        c.count("mixing_embed", l.mixing_embed)?;
        c.count("hypernet_embed", l.hypernet_embed)?;
        c.count("qplex.num_kernel", l.qplex.num_kernel)?;
        c.count("qplex.adv_hypernet_embed", l.qplex.adv_hypernet_embed)?;
        c.count("wqmix.central_embed", l.wqmix.central_embed)?;
        c.count("qtran.embed", l.qtran.embed)?;
        c.count("ovi.joint_embed", l.ovi.joint_embed)?;
        c.count("ovi.instructor_hidden", l.ovi.instructor_hidden)?;
        if l.batch_size > l.buffer_size {
            return c.bad(
                "batch_size",
                &format!("at most buffer_size = {}", l.buffer_size),
                l.batch_size.to_string(),
            );
        }
        if l.target_update_interval == 0 {
            return c.bad("target_update_interval", "a positive integer", "0".into());
        }
        if l.epsilon_anneal_time == 0 {
            return c.bad(
                "epsilon_anneal_time",
                "a positive number of steps",
                "0".into(),
            );
        }
        if !matches!(l.hypernet_layers, 1 | 2) {
            return c.bad("hypernet_layers", "1 or 2", l.hypernet_layers.to_string());
        }
        if !matches!(l.qplex.adv_hypernet_layers, 1..=3) {
            return c.bad(
                "qplex.adv_hypernet_layers",
                "1, 2 or 3",
                l.qplex.adv_hypernet_layers.to_string(),
            );
        }
        self.validate_maven()?;
        if l.algo == Algo::TabularOvi && !matches!(self.env, EnvConfig::Matrix(_)) {
            return c.bad(
                "algo",
                "a deep learner (tabular-ovi needs a matrix game)",
                "tabular-ovi".into(),
            );
        }
        let r = &self.run;
        if r.t_max == 0 {
            return Err(ConfigError::Invalid {
                key: "run.t_max".into(),
                message: "expected a positive number of steps, found 0".into(),
            });
        }
        if r.test_episodes == 0 {
            // Zero test episodes would log a test return of 0 that no episode earned.
            return Err(ConfigError::Invalid {
                key: "run.test_episodes".into(),
                message: "expected a positive integer, found 0".into(),
            });
        }
        if r.test_interval == 0 {
            return Err(ConfigError::Invalid {
                key: "run.test_interval".into(),
                message: "expected a positive number of steps, found 0".into(),
            });
        }
        Ok(())
    }

    /// The ranges of `[learner.maven]` and of `batch_size_run`.
    fn validate_maven(&self) -> Result<(), ConfigError> {
        let (l, m) = (&self.learner, &self.learner.maven);
        let c = Check;
        c.count("batch_size_run", l.batch_size_run)?;
        for (key, v) in [
            ("maven.noise_dim", m.noise_dim),
            ("maven.rnn_agg_size", m.rnn_agg_size),
            ("maven.discrim_size", m.discrim_size),
            ("maven.discrim_layers", m.discrim_layers),
            ("maven.bandit_batch", m.bandit_batch),
            ("maven.bandit_buffer", m.bandit_buffer),
        ] {
            c.count(key, v)?;
        }
        if l.batch_size_run > l.buffer_size {
            return c.bad(
                "batch_size_run",
                &format!("at most buffer_size = {}", l.buffer_size),
                l.batch_size_run.to_string(),
            );
        }
        c.non_negative("maven.mi_loss", m.mi_loss)?;
        c.non_negative("maven.mi_scaler", m.mi_scaler)?;
        c.non_negative("maven.entropy_scaling", m.entropy_scaling)?;
        c.unit("maven.bandit_epsilon", m.bandit_epsilon)?;
        c.positive("maven.bandit_reward_scaling", m.bandit_reward_scaling)?;
        if m.mi_intrinsic && m.rnn_discrim {
            // The intrinsic reward is per step; the trajectory discriminator has one CE per episode.
            return c.bad(
                "maven.mi_intrinsic",
                "false when rnn_discrim = true (the intrinsic reward needs the per-step discriminator)",
                "true".into(),
            );
        }
        Ok(())
    }
}

/// Range checks of `learner.*` keys; every error names the dotted key.
struct Check;

impl Check {
    fn bad(&self, key: &str, expected: &str, found: String) -> Result<(), ConfigError> {
        Err(ConfigError::Invalid {
            key: format!("learner.{key}"),
            message: format!("expected {expected}, found {found}"),
        })
    }

    fn unit(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && (0.0..=1.0).contains(&v) {
            Ok(())
        } else {
            self.bad(key, "a number in [0, 1]", v.to_string())
        }
    }

    fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            self.bad(key, "a positive number", v.to_string())
        }
    }

    fn non_negative(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            self.bad(key, "a non-negative number", v.to_string())
        }
    }

    fn count(&self, key: &str, v: usize) -> Result<(), ConfigError> {
        if v > 0 {
            Ok(())
        } else {
            self.bad(key, "a positive integer", v.to_string())
        }
    }
}

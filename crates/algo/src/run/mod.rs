//! A training run (`docs/reference/conventions.md` §3): collect an episode, store it, take one
//! gradient step, and every `test_interval` steps run greedy test episodes, write a
//! metrics line and, every `checkpoint_interval`, a checkpoint.
//!
//! A run directory holds `config.toml` (resolved), `metrics.jsonl` and `checkpoint/`.
//! Every random stream is derived from the seed and a counter ([`crate::seeds`]), and
//! checkpoints are written only right after a metrics line, so a resumed run continues
//! exactly as the uninterrupted one: same seed and config, byte-identical `metrics.jsonl`.

mod buffer_io;
mod checkpoint;
pub mod checksum;
pub mod clock;
pub mod config_diff;
mod learner_any;
pub mod lock;
mod metrics;
pub mod resources;
pub mod validate;

pub use buffer_io::{decode as decode_buffer, encode as encode_buffer};
pub use checkpoint::{
    checkpoint_config, has_checkpoint, load_checkpoint, parse_state, read_clock, read_state,
    RunState, CHECKPOINT_DIR,
};
pub use clock::RunClock;
pub use learner_any::{AnyLearner, RunLearner};
pub use lock::{RunLock, LOCK_FILE};

use crate::buffer::ReplayBuffer;
use crate::config::Config;
use crate::error::ConfigError;
use crate::runner::{run_episode, EpisodeStats, EpsilonSchedule};
use crate::seeds::{self, Stream};
use metrics::Accumulator;
use ovi_envs::{Env, EnvConfig, EnvError};
use ovi_nn::CheckpointError;
use serde_json::{Map, Value};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The config is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The run directory exists and `force` was not given.
    #[error("run directory {0} already exists and is not empty")]
    Exists(PathBuf),
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A file of the run directory is unreadable or malformed.
    #[error("{path}: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An I/O error.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A loss became NaN or infinite; the last checkpoint (if any) is intact.
    #[error("non-finite loss at update {update} (t_env {t_env}): `{term}` = {value}; {}",
        match .last_checkpoint {
            Some(t) => format!("the last checkpoint (t_env {t}) is intact"),
            None => "no checkpoint had been written yet".to_string(),
        })]
    NonFinite {
        /// The update number.
        update: u64,
        /// Environment steps so far.
        t_env: u64,
        /// The loss term.
        term: &'static str,
        /// Its value.
        value: f64,
        /// `t_env` of the last checkpoint written, if one was.
        last_checkpoint: Option<u64>,
    },
    /// A test return overflowed: no metrics line or checkpoint is written with it (JSON has
    /// no infinity; the checkpoint would not load).
    #[error(
        "the test return at t_env {t_env} is {value}: rewards this large overflow; nothing \
             was written for this log point"
    )]
    NonFiniteReturn {
        /// Environment steps so far.
        t_env: u64,
        /// The value.
        value: f64,
    },
    /// The environment refused an action (a bug).
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The threads per update were refused ([`crate::learner::Driver::set_threads`]).
    #[error(transparent)]
    Threads(#[from] crate::learner::ThreadsError),
    /// Another process holds the directory's lock.
    #[error("{} is in use by {}; wait for it to finish (or stop it) and try again",
        .path.display(),
        .holder.as_ref().map_or("another process (its lock file names none)".to_string(), |h| h.to_string()))]
    Locked {
        /// The run or sweep directory.
        path: PathBuf,
        /// Who holds it, as its lock file says.
        holder: Option<lock::Holder>,
    },
}

impl RunError {
    /// Whether the error is the user's input (exit status 2).
    pub fn is_input(&self) -> bool {
        matches!(
            self,
            RunError::Config(_)
                | RunError::Exists(_)
                | RunError::Corrupt { .. }
                | RunError::Locked { .. }
        ) || matches!(self, RunError::Threads(e) if e.is_input())
            || matches!(self, RunError::Checkpoint(e) if !matches!(e, CheckpointError::Io { .. }))
    }
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Progress of a run, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Environment steps so far.
    pub t_env: u64,
    /// The run's length.
    pub t_max: u64,
    /// The last test return, if any.
    pub test_return: Option<f64>,
}

/// The end of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Environment steps.
    pub t_env: u64,
    /// Training episodes.
    pub episodes: u64,
    /// Updates.
    pub updates: u64,
    /// The last test return.
    pub final_test_return: f64,
}

/// The files and folders `ovi` writes into a run directory (besides [`LOCK_FILE`], which is
/// never removed): only these are removed when a run is replaced (`--force`).
pub const RUN_FILES: &[&str] = &[
    "config.toml",
    "metrics.jsonl",
    "timing.json",
    CHECKPOINT_DIR,
    "checkpoint.tmp",
    "checkpoint.old",
];

/// Whether `dir` looks like a run directory: a `config.toml` beside a `metrics.jsonl`, a
/// checkpoint or (unless `ignore_lock`) a lock file. A directory holding only a
/// `config.toml` (a project folder, a hand-written config) is not one.
pub fn is_run_dir(dir: &Path, ignore_lock: bool) -> bool {
    let has = |name: &str| dir.join(name).exists();
    has("config.toml")
        && (RUN_FILES[1..].iter().any(|f| has(f)) || (!ignore_lock && has(LOCK_FILE)))
}

/// The entries of `dir` other than its lock file (none when it does not exist).
fn entries_besides_lock(dir: &Path) -> Result<Vec<std::ffi::OsString>, RunError> {
    match fs::read_dir(dir) {
        Ok(rd) => Ok(rd
            .filter_map(|e| e.ok().map(|e| e.file_name()))
            .filter(|n| n != LOCK_FILE)
            .collect()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(RunError::Io {
            path: dir.to_path_buf(),
            source: e,
        }),
    }
}

/// Checks, writing nothing, that a new run may be created in `dir`: it is missing or
/// empty, or `force` is given and it is a run directory ([`is_run_dir`]).
pub fn check_new_run_dir(dir: &Path, force: bool) -> Result<(), RunError> {
    if entries_besides_lock(dir)?.is_empty() {
        return Ok(());
    }
    if !force {
        return Err(RunError::Exists(dir.to_path_buf()));
    }
    if !is_run_dir(dir, false) {
        return Err(not_a_run_dir(dir));
    }
    Ok(())
}

fn not_a_run_dir(dir: &Path) -> RunError {
    RunError::Corrupt {
        path: dir.to_path_buf(),
        message: "not a run directory (no config.toml beside a metrics.jsonl or checkpoint): \
                  --force only replaces run directories; choose another --out"
            .into(),
    }
}

/// Creates the locked directory `lock.dir()` for a new run of `cfg` and writes the resolved
/// `config.toml`. A non-empty directory is refused unless `force`; with `force` it must be
/// a run directory, and only the files `ovi` writes there ([`RUN_FILES`]) are removed —
/// anything else the user put there stays.
pub fn create_run_dir(cfg: &Config, lock: &RunLock, force: bool) -> Result<(), RunError> {
    let dir = lock.dir();
    let entries = entries_besides_lock(dir)?;
    if !entries.is_empty() {
        if !force {
            return Err(RunError::Exists(dir.to_path_buf()));
        }
        // A lock file this process just created is no evidence of a run.
        if !is_run_dir(dir, lock.created()) {
            return Err(not_a_run_dir(dir));
        }
        for name in entries {
            let text = name.to_string_lossy();
            // A temporary of an interrupted atomic write: `.NAME.tmp-PID-N`.
            let temp_of = text
                .strip_prefix('.')
                .and_then(|t| t.split_once(".tmp-"))
                .map(|(n, _)| n);
            let ours = RUN_FILES.contains(&text.as_ref())
                || temp_of.is_some_and(|n| RUN_FILES.contains(&n));
            if !ours {
                continue;
            }
            let path = dir.join(&name);
            let removed = if path.is_dir() {
                fs::remove_dir_all(&path)
            } else {
                fs::remove_file(&path)
            };
            removed.map_err(io_err(&path))?;
        }
    }
    let path = dir.join("config.toml");
    ovi_nn::checkpoint::write_atomic(&path, cfg.to_toml_string().as_bytes())?;
    Ok(())
}

/// Reads a run directory's `config.toml`.
pub fn read_run_config(dir: &Path) -> Result<Config, RunError> {
    let path = dir.join("config.toml");
    if !path.exists() {
        // A wrong directory is the user's input, not an I/O failure.
        return Err(RunError::Corrupt {
            path: dir.to_path_buf(),
            message: "not a run directory (no config.toml)".into(),
        });
    }
    let text = fs::read_to_string(&path).map_err(io_err(&path))?;
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| RunError::Corrupt {
            path: path.clone(),
            message: e.to_string(),
        })?;
    // A run directory written before `[learner]` was nested by family still resumes: the
    // program wrote that file, so its flat keys are moved rather than refused.
    crate::config::upgrade_flat_learner(&mut table);
    Ok(Config::from_table(table)?)
}

/// Wall-clock seconds spent in each part of the loop (not saved in checkpoints).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Timing {
    /// Collecting training episodes (environment steps and acting).
    pub collect_s: f64,
    /// Gradient updates (batch assembly, forward, backward, optimiser).
    pub train_s: f64,
    /// Test episodes, metrics lines and checkpoints.
    pub test_s: f64,
}

/// A run in progress: its config, learner, buffer, counters and files.
pub struct Run {
    /// Where the time went.
    pub timing: Timing,
    /// Skip gradient updates (collect only; for measuring the buffer and the runner).
    pub collect_only: bool,
    /// The config.
    pub cfg: Config,
    /// The learner.
    pub learner: AnyLearner,
    /// The replay buffer.
    pub buffer: ReplayBuffer,
    /// The counters.
    pub state: RunState,
    dir: PathBuf,
    env: Box<dyn Env>,
    test_env: Box<dyn Env>,
    acc: Accumulator,
    last_test_return: f64,
    clock: clock::Stopwatch,
}

impl Run {
    /// A fresh run of `cfg` in the (already created) directory `dir`.
    pub fn start(cfg: Config, dir: &Path) -> Result<Run, RunError> {
        let run = Run::start_without_files(cfg, dir)?;
        let metrics = dir.join("metrics.jsonl");
        File::create(&metrics).map_err(io_err(&metrics))?;
        Ok(run)
    }

    /// Reopens the run in `dir` at its last checkpoint; `metrics.jsonl` is cut back to what
    /// it held then.
    pub fn resume(dir: &Path) -> Result<Run, RunError> {
        let cfg = read_run_config(dir)?;
        if let Some(saved) = checkpoint_config(dir)? {
            if let Some((key, now, then)) = config_diff::unsafe_differences(&cfg, &saved)
                .into_iter()
                .next()
            {
                return Err(RunError::Corrupt {
                    path: dir.join("config.toml"),
                    message: format!(
                        "{key} is {} here but {} in the checkpoint's config: the saved \
                         networks, optimiser and buffer belong to the old value; only {} may \
                         change on resume",
                        config_diff::show(&now),
                        config_diff::show(&then),
                        config_diff::SAFE_ON_RESUME.join(", ")
                    ),
                });
            }
        }
        let mut run = Run::start_without_files(cfg, dir)?;
        let (state, saved, buffer) = checkpoint::load_checkpoint_and_clock(dir, &mut run.learner)?;
        // A checkpoint from before clocks existed: its earlier time is unknown.
        let saved = saved.unwrap_or(RunClock {
            complete: false,
            ..RunClock::default()
        });
        run.clock = clock::Stopwatch::from(saved);
        let corrupt = |file: &str, message: String| RunError::Corrupt {
            path: dir.join(CHECKPOINT_DIR).join(file),
            message,
        };
        if buffer.capacity() != run.cfg.learner.buffer_size {
            return Err(corrupt(
                "buffer.bin",
                format!(
                    "saved with capacity {}, but the config has learner.buffer_size = {}",
                    buffer.capacity(),
                    run.cfg.learner.buffer_size
                ),
            ));
        }
        validate::check_buffer(&buffer, &run.env.spec(), run.learner.noise_dim())
            .map_err(|m| corrupt("buffer.bin", m))?;
        let metrics = dir.join("metrics.jsonl");
        let bytes = fs::read(&metrics).map_err(io_err(&metrics))?;
        validate::check_state(&state, &bytes).map_err(|m| corrupt("state.json", m))?;
        let f = OpenOptions::new()
            .write(true)
            .open(&metrics)
            .map_err(io_err(&metrics))?;
        f.set_len(state.metrics_bytes).map_err(io_err(&metrics))?;
        run.buffer = buffer;
        run.last_test_return = state.last_test_return;
        run.state = state;
        Ok(run)
    }

    fn start_without_files(cfg: Config, dir: &Path) -> Result<Run, RunError> {
        let env = build_env(&cfg.env)?;
        let test_env = build_env(&cfg.env)?;
        let learner = AnyLearner::new(&cfg.learner, env.spec(), cfg.seed);
        Ok(Run {
            timing: Timing::default(),
            collect_only: false,
            buffer: ReplayBuffer::new(cfg.learner.buffer_size),
            learner,
            state: RunState::default(),
            dir: dir.to_path_buf(),
            env,
            test_env,
            acc: Accumulator::default(),
            last_test_return: f64::NAN,
            clock: clock::Stopwatch::from(RunClock {
                complete: true,
                ..RunClock::default()
            }),
            cfg,
        })
    }

    /// Computes each update on `n` threads (1 by default; see
    /// [`crate::learner::Driver::set_threads`]). Not part of the config: the run's results
    /// are deterministic for a given `n`, and `n` may change on resume.
    pub fn set_threads(&mut self, n: usize) -> Result<(), RunError> {
        AnyLearner::check_threads(&self.cfg.learner, n)?;
        self.learner.set_threads(n)?;
        self.clock.set_threads(n);
        Ok(())
    }

    /// Whether the run has reached `t_max`.
    pub fn finished(&self) -> bool {
        self.state.t_env >= self.cfg.run.t_max && self.state.last_test_t == self.state.t_env
    }

    fn schedule(&self) -> EpsilonSchedule {
        let l = &self.cfg.learner;
        EpsilonSchedule {
            start: l.epsilon_start,
            finish: l.epsilon_finish,
            anneal_time: l.epsilon_anneal_time,
        }
    }

    /// Runs to `t_max`, calling `progress` after every episode.
    pub fn run_to_end(
        &mut self,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<RunSummary, RunError> {
        if self.state.t_env == 0 && self.state.episode == 0 && self.state.metrics_bytes == 0 {
            self.log_point()?;
        }
        while !self.finished() {
            self.step()?;
            progress(Progress {
                t_env: self.state.t_env,
                t_max: self.cfg.run.t_max,
                test_return: self
                    .last_test_return
                    .is_finite()
                    .then_some(self.last_test_return),
            });
        }
        Ok(RunSummary {
            t_env: self.state.t_env,
            episodes: self.state.episode,
            updates: self.state.updates,
            final_test_return: self.last_test_return,
        })
    }

    /// One training episode, one update, and a log point / checkpoint when due.
    pub fn step(&mut self) -> Result<(), RunError> {
        let t0 = std::time::Instant::now();
        let seed = self.cfg.seed;
        // A rollout of `batch_size_run` episodes (pymarl's parallel runner; 1 by default).
        let rollout = self.cfg.learner.batch_size_run;
        for _ in 0..rollout {
            let k = self.state.episode;
            let eps = self.schedule().at(self.state.t_env);
            let mut rng = seeds::rng(seed, Stream::Explore, k);
            let (ep, stats) = {
                let mut actor = self.learner.actor();
                run_episode(
                    self.env.as_mut(),
                    actor.as_mut(),
                    seeds::derive(seed, Stream::Env, k),
                    eps,
                    &mut rng,
                )?
            };
            self.state.t_env += stats.len as u64;
            self.state.episode += 1;
            self.acc.episode(stats.ret);
            self.buffer.push(ep);
        }
        // MAVEN's learned z sampler trains on the rollout before the learner step.
        let newest = self.buffer.len() - rollout;
        let fresh: Vec<_> = self.buffer.iter().skip(newest).collect();
        self.learner.end_rollout(&fresh);
        let bs = self.cfg.learner.batch_size;
        let t1 = std::time::Instant::now();
        self.timing.collect_s += (t1 - t0).as_secs_f64();
        if self.buffer.can_sample(bs) && !self.collect_only {
            let mut srng = seeds::rng(seed, Stream::Sample, self.state.updates);
            let episodes = self.buffer.sample(bs, &mut srng);
            let report = self
                .learner
                .train_episodes(&episodes, self.env.spec(), self.state.episode)
                .map_err(|e| RunError::NonFinite {
                    update: self.state.updates,
                    t_env: self.state.t_env,
                    term: e.term,
                    value: e.value,
                    last_checkpoint: self.last_checkpoint(),
                })?;
            self.state.updates += 1;
            self.acc.update(&report);
        }
        let t2 = std::time::Instant::now();
        self.timing.train_s += (t2 - t1).as_secs_f64();
        let r = self.cfg.run.clone();
        if self.state.t_env - self.state.last_test_t >= r.test_interval
            || self.state.t_env >= r.t_max
        {
            self.log_point()?;
            let ckpt_due = r.checkpoint_interval > 0
                && self.state.t_env - self.state.last_ckpt_t >= r.checkpoint_interval;
            if ckpt_due || self.state.t_env >= r.t_max {
                self.checkpoint()?;
            }
        }
        self.timing.test_s += t2.elapsed().as_secs_f64();
        Ok(())
    }

    /// Greedy test episodes and one metrics line.
    fn log_point(&mut self) -> Result<(), RunError> {
        let n = self.cfg.run.test_episodes;
        let (tests, zs) = self.test_block(n, false)?;
        let mean =
            |f: &dyn Fn(&EpisodeStats) -> f64| tests.iter().map(f).sum::<f64>() / n.max(1) as f64;
        let test_return = mean(&|s| s.ret);
        if !test_return.is_finite() {
            return Err(RunError::NonFiniteReturn {
                t_env: self.state.t_env,
                value: test_return,
            });
        }
        let mut line = Map::new();
        line.insert("t_env".into(), Value::from(self.state.t_env));
        line.insert("episode".into(), Value::from(self.state.episode));
        line.insert("updates".into(), Value::from(self.state.updates));
        line.insert(
            "epsilon".into(),
            Value::from(self.schedule().at(self.state.t_env)),
        );
        self.acc.drain_into(&mut line);
        line.insert("test_return_mean".into(), Value::from(test_return));
        line.insert(
            "test_ep_length_mean".into(),
            Value::from(mean(&|s| s.len as f64)),
        );
        if matches!(self.cfg.env, EnvConfig::Smaclite(_)) {
            line.insert(
                "test_battle_won_mean".into(),
                Value::from(mean(&|s| s.info.battle_won as u8 as f64)),
            );
        }
        if matches!(self.cfg.env, EnvConfig::PredPrey(_)) {
            line.insert(
                "test_captures_mean".into(),
                Value::from(mean(&|s| s.info.captures as f64)),
            );
            line.insert(
                "test_mis_captures_mean".into(),
                Value::from(mean(&|s| s.info.mis_captures as f64)),
            );
        }
        if let Some(k) = self.learner.noise_dim() {
            // MAVEN: the return per z; with a learned z sampler, a block under uniform z.
            let smac = matches!(self.cfg.env, EnvConfig::Smaclite(_));
            crate::maven::test_metrics(&mut line, "test_", &tests, &zs, k, smac);
            if self.learner.uniform_z_actor().is_some() {
                let (uni, uni_zs) = self.test_block(n, true)?;
                crate::maven::test_metrics(&mut line, "test_uni_", &uni, &uni_zs, k, smac);
            }
        }
        let path = self.dir.join("metrics.jsonl");
        let mut f = OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        let mut text = serde_json::to_string(&Value::Object(line)).expect("json");
        text.push('\n');
        f.write_all(text.as_bytes()).map_err(io_err(&path))?;
        self.state.metrics_bytes += text.len() as u64;
        self.state.last_test_t = self.state.t_env;
        self.last_test_return = test_return;
        self.state.last_test_return = test_return;
        Ok(())
    }

    /// `n` greedy test episodes (MAVEN's z uniform when `uniform_z`), with each episode's
    /// z index when the learner has one.
    fn test_block(
        &mut self,
        n: usize,
        uniform_z: bool,
    ) -> Result<(Vec<EpisodeStats>, Vec<Option<usize>>), RunError> {
        let (mut tests, mut zs) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for _ in 0..n {
            let seed = seeds::derive(self.cfg.seed, Stream::TestEnv, self.state.test_episodes);
            self.state.test_episodes += 1;
            let mut actor = match uniform_z {
                true => self.learner.uniform_z_actor().expect("a learned z sampler"),
                false => self.learner.actor(),
            };
            // ε = 0: this stream only draws MAVEN's z.
            let mut rng = seeds::rng(seed, Stream::Explore, 0);
            let (ep, s) = run_episode(self.test_env.as_mut(), actor.as_mut(), seed, 0.0, &mut rng)?;
            zs.push(ep.noise.map(|z| crate::maven::argmax(&z)));
            tests.push(s);
        }
        Ok((tests, zs))
    }

    /// Writes a checkpoint of the current state.
    pub fn checkpoint(&mut self) -> Result<(), RunError> {
        self.state.last_ckpt_t = self.state.t_env;
        self.state.last_target_update = self.learner.last_target_update();
        checkpoint::save_checkpoint(
            &self.dir,
            &self.cfg,
            &self.state,
            &self.clock.read(),
            &self.learner,
            &self.buffer,
            self.cfg.learner.buffer_size,
        )
    }

    /// The run directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `t_env` of the checkpoint on disk, if there is a readable one.
    fn last_checkpoint(&self) -> Option<u64> {
        read_state(&self.dir).ok().map(|s| s.t_env)
    }
}

fn build_env(cfg: &EnvConfig) -> Result<Box<dyn Env>, RunError> {
    cfg.build()
        .map_err(|e| RunError::Config(crate::config::env_error(&e)))
}

//! Checkpoints: `checkpoint/` holds `params.safetensors` (online parameters under their
//! names, target networks under `target.`), `optim.safetensors`, `buffer.bin` and
//! `state.json` (the run's counters).
//!
//! A new checkpoint is written into `checkpoint.tmp/`, then swapped in by renames
//! (`checkpoint` → `checkpoint.old`, `checkpoint.tmp` → `checkpoint`, remove the old one).
//! A crash at any point leaves a complete checkpoint under `checkpoint/` or, between the
//! two renames, under `checkpoint.old/`, which [`load_checkpoint`] falls back to.

use super::{buffer_io, io_err, AnyLearner, RunError};
use crate::buffer::ReplayBuffer;
use ovi_nn::checkpoint::write_atomic;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::Path;

/// The checkpoint directory's name inside a run directory.
pub const CHECKPOINT_DIR: &str = "checkpoint";

/// The counters of a run, saved with every checkpoint.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunState {
    /// Environment steps.
    pub t_env: u64,
    /// Training episodes.
    pub episode: u64,
    /// Updates.
    pub updates: u64,
    /// `t_env` at the last log point.
    pub last_test_t: u64,
    /// `t_env` at the last checkpoint.
    pub last_ckpt_t: u64,
    /// Test episodes run so far (their seeds are derived from this count).
    pub test_episodes: u64,
    /// The episode of the last target copy.
    pub last_target_update: u64,
    /// Length of `metrics.jsonl` when the checkpoint was taken.
    pub metrics_bytes: u64,
    /// The test return at the last log point.
    pub last_test_return: f64,
}

pub(crate) fn save_checkpoint(
    dir: &Path,
    state: &RunState,
    learner: &AnyLearner,
    buffer: &ReplayBuffer,
    capacity: usize,
) -> Result<(), RunError> {
    let tmp = dir.join("checkpoint.tmp");
    let old = dir.join("checkpoint.old");
    let cur = dir.join(CHECKPOINT_DIR);
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
    }
    fs::create_dir_all(&tmp).map_err(io_err(&tmp))?;
    learner.save(&tmp)?;
    write_atomic(
        &tmp.join("buffer.bin"),
        &buffer_io::encode(buffer, capacity),
    )?;
    let json = serde_json::to_string_pretty(state).expect("json");
    write_atomic(&tmp.join("state.json"), json.as_bytes())?;
    if old.exists() {
        fs::remove_dir_all(&old).map_err(io_err(&old))?;
    }
    if cur.exists() {
        fs::rename(&cur, &old).map_err(io_err(&cur))?;
    }
    fs::rename(&tmp, &cur).map_err(io_err(&tmp))?;
    if let Ok(d) = fs::File::open(dir) {
        let _ = d.sync_all();
    }
    if old.exists() {
        fs::remove_dir_all(&old).map_err(io_err(&old))?;
    }
    Ok(())
}

/// Loads the last complete checkpoint of the run in `dir` into `learner`; returns the
/// counters and the replay buffer.
pub fn load_checkpoint(
    dir: &Path,
    learner: &mut AnyLearner,
) -> Result<(RunState, ReplayBuffer), RunError> {
    let cur = dir.join(CHECKPOINT_DIR);
    let old = dir.join("checkpoint.old");
    let ck = if cur.join("state.json").exists() {
        cur
    } else if old.join("state.json").exists() {
        old
    } else {
        return Err(RunError::Corrupt {
            path: cur,
            message: "no checkpoint in this run directory".into(),
        });
    };
    let state_path = ck.join("state.json");
    let text = fs::read_to_string(&state_path).map_err(io_err(&state_path))?;
    let state: RunState = serde_json::from_str(&text).map_err(|e| RunError::Corrupt {
        path: state_path.clone(),
        message: e.to_string(),
    })?;
    learner.load(&ck, state.last_target_update)?;
    let buf_path = ck.join("buffer.bin");
    let bytes = fs::read(&buf_path).map_err(io_err(&buf_path))?;
    let (buffer, _) = buffer_io::decode(&bytes).map_err(|message| RunError::Corrupt {
        path: buf_path,
        message,
    })?;
    Ok((state, buffer))
}

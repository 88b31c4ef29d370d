//! Checkpoints: `checkpoint/` holds `params.safetensors` (online parameters under their
//! names, target networks under `target.`), `optim.safetensors`, `buffer.bin` and
//! `state.json` (the run's counters), `clock.json` (the time spent producing the run:
//! [`super::clock`]), `config.toml` (the config it was written under, to
//! which a resumed run's config is compared) and, written last, `checksums.json` (the
//! size and CRC-64 of every other file, checked before anything is loaded:
//! [`super::checksum`]).
//!
//! A new checkpoint is written into `checkpoint.tmp/`, then swapped in by renames
//! (`checkpoint` → `checkpoint.old`, `checkpoint.tmp` → `checkpoint`, remove the old one).
//! A crash at any point leaves a complete checkpoint under `checkpoint/` or, between the
//! two renames, under `checkpoint.old/`, which [`load_checkpoint`] falls back to. A
//! reader in another process that overlapped a swap (its checkpoint's manifest changed
//! during the read) reads again.

use super::clock::{RunClock, CLOCK_JSON};
use super::{buffer_io, checksum, io_err, AnyLearner, RunError};
use crate::buffer::ReplayBuffer;
use crate::config::Config;
use ovi_nn::checkpoint::write_atomic;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::{Path, PathBuf};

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
    cfg: &Config,
    state: &RunState,
    clock: &RunClock,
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
    let json = serde_json::to_string_pretty(clock).expect("json");
    write_atomic(&tmp.join(CLOCK_JSON), json.as_bytes())?;
    write_atomic(&tmp.join("config.toml"), cfg.to_toml_string().as_bytes())?;
    checksum::write_manifest(&tmp)?;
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

/// Whether `dir` holds a checkpoint, complete or not (`checkpoint/` or, after a crash
/// between the swap's renames, `checkpoint.old/`). A run with one is resumed, never
/// restarted: if it cannot be read, that is an error, and nothing is deleted.
pub fn has_checkpoint(dir: &Path) -> bool {
    dir.join(CHECKPOINT_DIR).exists() || dir.join("checkpoint.old").exists()
}

/// The checkpoint directory to load: `checkpoint/`, or `checkpoint.old/` when a crash
/// came between the two renames of the swap.
fn checkpoint_to_load(dir: &Path) -> Result<PathBuf, RunError> {
    let cur = dir.join(CHECKPOINT_DIR);
    let old = dir.join("checkpoint.old");
    if cur.join("state.json").exists() {
        Ok(cur)
    } else if !cur.exists() && old.join("state.json").exists() {
        Ok(old)
    } else if cur.exists() {
        Err(RunError::Corrupt {
            path: cur.join("state.json"),
            message: "missing: the checkpoint is incomplete (nothing was deleted)".into(),
        })
    } else {
        Err(RunError::Corrupt {
            path: cur,
            message: "no checkpoint in this run directory".into(),
        })
    }
}

/// Parses a `state.json`, naming the field of any problem.
pub fn parse_state(path: &Path, text: &str) -> Result<RunState, RunError> {
    serde_json::from_str(text).map_err(|e| RunError::Corrupt {
        path: path.to_path_buf(),
        message: super::config_diff::elide(&e.to_string(), 300),
    })
}

/// The counters of the checkpoint in `dir`, verified against its checksums: an error
/// (never `None`) when there is a checkpoint that cannot be read. Read again if the run
/// swapped in its next checkpoint meanwhile, as [`load_checkpoint`] does.
pub fn read_state(dir: &Path) -> Result<RunState, RunError> {
    read_unswapped(dir, || {
        let ck = checkpoint_to_load(dir)?;
        checksum::verify(&ck)?;
        let path = ck.join("state.json");
        let text = fs::read_to_string(&path).map_err(io_err(&path))?;
        parse_state(&path, &text)
    })
}

/// The path and text of a file of the checkpoint `ck` that older checkpoints lack (`None`
/// when it is absent).
fn read_optional(ck: &Path, name: &str) -> Result<Option<(PathBuf, String)>, RunError> {
    let path = ck.join(name);
    if !path.exists() {
        return Ok(None);
    }
    let text = fs::read_to_string(&path).map_err(io_err(&path))?;
    Ok(Some((path, text)))
}

/// An error about the file at `path`, with a message.
fn corrupt_at(path: &Path) -> impl Fn(String) -> RunError + '_ {
    move |message| RunError::Corrupt {
        path: path.to_path_buf(),
        message,
    }
}

/// The clock of the checkpoint in `dir`, verified against its checksums (`None` for
/// checkpoints written before clocks were saved with them).
pub fn read_clock(dir: &Path) -> Result<Option<RunClock>, RunError> {
    read_unswapped(dir, || {
        let ck = checkpoint_to_load(dir)?;
        checksum::verify(&ck)?;
        clock_in(&ck)
    })
}

/// The clock of the checkpoint directory `ck`, whose checksums the caller has verified.
fn clock_in(ck: &Path) -> Result<Option<RunClock>, RunError> {
    let Some((path, text)) = read_optional(ck, CLOCK_JSON)? else {
        return Ok(None);
    };
    let corrupt = corrupt_at(&path);
    let c: RunClock = serde_json::from_str(&text)
        .map_err(|e| corrupt(super::config_diff::elide(&e.to_string(), 300)))?;
    if !(c.wall_s >= 0.0 && c.core_s >= c.wall_s && c.core_s.is_finite()) {
        return Err(corrupt(format!(
            "wall_s = {} and core_s = {}: expected 0 <= wall_s <= core_s (finite)",
            c.wall_s, c.core_s
        )));
    }
    Ok(Some(c))
}

/// The config the checkpoint in `dir` was written under (`None` for checkpoints written
/// before it was saved with them).
pub fn checkpoint_config(dir: &Path) -> Result<Option<Config>, RunError> {
    let ck = checkpoint_to_load(dir)?;
    let Some((path, text)) = read_optional(&ck, "config.toml")? else {
        return Ok(None);
    };
    let corrupt = corrupt_at(&path);
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| corrupt(e.to_string()))?;
    crate::config::upgrade_flat_learner(&mut table);
    Config::from_table(table)
        .map(Some)
        .map_err(|e| corrupt(e.to_string()))
}

/// Refuses a checkpoint whose tensors (parameters, optimiser state) hold NaN or infinity,
/// naming the first such tensor: a diverged network would otherwise act (the argmax of
/// NaN is action 0) and report returns as if it had learned.
fn check_finite(ck: &Path) -> Result<(), RunError> {
    let mut names: Vec<_> = fs::read_dir(ck)
        .map_err(io_err(ck))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    names.sort();
    for path in names {
        let file = ovi_nn::checkpoint::load_tensors(&path)?;
        for t in &file.tensors {
            let bad = t.data.iter().filter(|x| !x.is_finite()).count();
            if let Some(i) = t.data.iter().position(|x| !x.is_finite()) {
                return Err(RunError::Corrupt {
                    path,
                    message: format!(
                        "tensor `{}` holds {} at index {i} ({bad} of its {} values are not \
                         finite): the network diverged or the file was damaged, and a \
                         non-finite network is not loaded",
                        t.name,
                        t.data[i],
                        t.data.len()
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Loads the last complete checkpoint of the run in `dir` into `learner`; returns the
/// counters and the replay buffer. Every file is first checked against the checkpoint's
/// checksums.
pub fn load_checkpoint(
    dir: &Path,
    learner: &mut AnyLearner,
) -> Result<(RunState, ReplayBuffer), RunError> {
    let (state, _, buffer) = load_checkpoint_and_clock(dir, learner)?;
    Ok((state, buffer))
}

/// [`load_checkpoint`], also returning the checkpoint's clock (`None` for checkpoints
/// written before clocks were kept), read under the same checksum pass.
pub(crate) fn load_checkpoint_and_clock(
    dir: &Path,
    learner: &mut AnyLearner,
) -> Result<(RunState, Option<RunClock>, ReplayBuffer), RunError> {
    read_unswapped(dir, || read_checkpoint(dir, learner))
}

/// `read()` of the checkpoint in `dir`, done again while the run swapped in its next
/// checkpoint during it. Another process (`ovi eval`, `ovi render`, a second `ovi
/// reproduce` checking its runs) may read a run's checkpoint while the run replaces it,
/// so that the reads see part of each. Every checkpoint has a manifest of its own (its
/// `state.json` differs), so a manifest unchanged across the whole read means no swap
/// came between.
fn read_unswapped<T>(
    dir: &Path,
    mut read: impl FnMut() -> Result<T, RunError>,
) -> Result<T, RunError> {
    for _ in 0..READ_ATTEMPTS {
        let before = manifest_now(dir);
        let r = read();
        if manifest_now(dir) == before {
            return r;
        }
    }
    Err(RunError::Corrupt {
        path: dir.join(CHECKPOINT_DIR),
        message: format!(
            "replaced by a newer checkpoint during each of {READ_ATTEMPTS} reads; try again"
        ),
    })
}

/// How many times a checkpoint replaced while it was read is read again.
const READ_ATTEMPTS: usize = 8;

/// The bytes of `checkpoint/checksums.json`, if there is one.
fn manifest_now(dir: &Path) -> Option<Vec<u8>> {
    fs::read(dir.join(CHECKPOINT_DIR).join(checksum::MANIFEST)).ok()
}

/// One read of the last complete checkpoint, for [`load_checkpoint_and_clock`].
fn read_checkpoint(
    dir: &Path,
    learner: &mut AnyLearner,
) -> Result<(RunState, Option<RunClock>, ReplayBuffer), RunError> {
    let ck = checkpoint_to_load(dir)?;
    checksum::verify(&ck)?;
    let state_path = ck.join("state.json");
    let text = fs::read_to_string(&state_path).map_err(io_err(&state_path))?;
    let state = parse_state(&state_path, &text)?;
    check_finite(&ck)?;
    learner.load(&ck, state.last_target_update)?;
    let buf_path = ck.join("buffer.bin");
    let bytes = fs::read(&buf_path).map_err(io_err(&buf_path))?;
    let (buffer, _) = buffer_io::decode(&bytes).map_err(|message| RunError::Corrupt {
        path: buf_path,
        message,
    })?;
    Ok((state, clock_in(&ck)?, buffer))
}

//! Atomic file replacement: a reader of the destination sees the old file or the new one,
//! never a mixture, and a crash never leaves a half-written file under the final name.
//!
//! The steps: write a temporary file in the destination's own directory (a rename is only
//! atomic within one file system), `fsync` it so its bytes are on disk before its name is,
//! rename it over the destination, then `fsync` the directory so the rename itself is
//! durable. On any failure the temporary file is removed.

use super::CheckpointError;
use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Writes `bytes` to `path` atomically (temp file, write, fsync, rename, fsync directory).
///
/// Fails, leaving `path` untouched and no temporary file behind, when the directory does
/// not exist, the destination is a directory, or any write fails.
///
/// ```
/// let dir = std::env::temp_dir().join(format!("ovi-doc-atomic-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let path = dir.join("counters.json");
/// ovi_nn::checkpoint::write_atomic(&path, br#"{"episode": 3}"#).unwrap();
/// assert_eq!(std::fs::read(&path).unwrap(), br#"{"episode": 3}"#);
/// std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let file_name = path.file_name().ok_or_else(|| CheckpointError::NotAFile {
        path: path.to_path_buf(),
        what: "a path without a file name",
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let tmp = dir.join(format!(
        ".{}.tmp-{}-{}",
        file_name.to_string_lossy(),
        std::process::id(),
        unique()
    ));
    let result = write_then_rename(&tmp, path, bytes);
    if result.is_err() {
        // Best effort: the temporary may not exist (creation failed) or be gone already.
        let _ = fs::remove_file(&tmp);
        return result;
    }
    sync_dir(&dir)
}

fn write_then_rename(tmp: &Path, path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(tmp)
        .map_err(|e| CheckpointError::io(path, "creating a temporary file beside it", e))?;
    f.write_all(bytes)
        .map_err(|e| CheckpointError::io(tmp, "writing the temporary file", e))?;
    f.sync_all()
        .map_err(|e| CheckpointError::io(tmp, "syncing the temporary file to disk", e))?;
    drop(f);
    fs::rename(tmp, path)
        .map_err(|e| CheckpointError::io(path, "renaming the temporary file into place", e))
}

#[cfg(unix)]
fn sync_dir(dir: &Path) -> Result<(), CheckpointError> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| CheckpointError::io(dir, "syncing the directory", e))
}

#[cfg(not(unix))]
fn sync_dir(_dir: &Path) -> Result<(), CheckpointError> {
    // Directories cannot be opened for syncing on this platform; the rename is still atomic.
    Ok(())
}

/// A process-wide counter so that concurrent writers in one process never share a
/// temporary name.
fn unique() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

//! The run-directory lock: one process at a time trains, resumes, replaces or sweeps a
//! run directory.
//!
//! The lock is an advisory OS lock (`flock` on Unix) on the file [`LOCK_FILE`] inside the
//! directory, held by a [`RunLock`] for as long as it lives. The file also records who
//! holds it (PID, host, start time in UTC) so that a second process can say whom it is
//! waiting for; the record itself proves nothing. The operating system releases the lock
//! when its holder exits, however it exits (SIGKILL included), so a lock file left by a
//! dead process is simply taken over. Only on a file system without advisory locks does
//! the record decide: a record of this host whose PID is no longer running is stale and
//! taken over; any other record is honoured.
//!
//! The lock file is never removed (removing it while another process waits on it would let
//! two processes hold "the" lock on two different files); `--force` keeps it.

use super::RunError;
use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside a run or sweep directory.
pub const LOCK_FILE: &str = "ovi.lock";

/// Who holds a lock, as recorded in its file.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Holder {
    /// The holder's process id.
    pub pid: u32,
    /// The holder's host name.
    pub host: String,
    /// When it took the lock (UTC, `YYYY-MM-DDTHH:MM:SSZ`).
    pub since: String,
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "process {} on host {} since {}",
            self.pid, self.host, self.since
        )
    }
}

/// A held run-directory lock; dropping it releases the lock (the file stays).
#[derive(Debug)]
pub struct RunLock {
    file: File,
    path: PathBuf,
    dir: PathBuf,
    created: bool,
}

impl RunLock {
    /// Creates `dir` if needed and takes its lock, or fails with [`RunError::Locked`]
    /// naming the holder when another process has it.
    pub fn acquire(dir: &Path) -> Result<RunLock, RunError> {
        fs::create_dir_all(dir).map_err(super::io_err(dir))?;
        let path = dir.join(LOCK_FILE);
        let open = |create_new: bool| {
            OpenOptions::new()
                .read(true)
                .write(true)
                .create_new(create_new)
                .open(&path)
        };
        let (mut file, created) = match open(true) {
            Ok(f) => (f, true),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                (open(false).map_err(super::io_err(&path))?, false)
            }
            Err(e) => return Err(RunError::Io { path, source: e }),
        };
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                // The holder writes its record just after taking the lock: give it a moment.
                let mut holder = read_holder(&mut file);
                for _ in 0..20 {
                    if holder.is_some() {
                        break;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(10));
                    holder = read_holder(&mut file);
                }
                return Err(RunError::Locked {
                    path: dir.to_path_buf(),
                    holder,
                });
            }
            Err(fs::TryLockError::Error(e)) if e.kind() == std::io::ErrorKind::Unsupported => {
                // No advisory locks here: the record decides.
                if let Some(h) = read_holder(&mut file) {
                    if h.pid != std::process::id() && !is_stale(&h) {
                        return Err(RunError::Locked {
                            path: dir.to_path_buf(),
                            holder: Some(h),
                        });
                    }
                }
            }
            Err(fs::TryLockError::Error(e)) => return Err(RunError::Io { path, source: e }),
        }
        let me = Holder {
            pid: std::process::id(),
            host: host_name(),
            since: utc_now(),
        };
        let text = serde_json::to_string(&me).expect("json") + "\n";
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| file.write_all(text.as_bytes()))
            .and_then(|()| file.sync_data())
            .map_err(super::io_err(&path))?;
        Ok(RunLock {
            file,
            path,
            dir: dir.to_path_buf(),
            created,
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The locked directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Whether taking the lock created its file (the directory held no lock file before).
    pub fn created(&self) -> bool {
        self.created
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = self.file.unlock();
    }
}

/// The record of a lock file (`None` when empty or unreadable).
fn read_holder(file: &mut File) -> Option<Holder> {
    let mut text = String::new();
    file.seek(SeekFrom::Start(0)).ok()?;
    file.take(4096).read_to_string(&mut text).ok()?;
    serde_json::from_str(text.trim()).ok()
}

/// Whether `h` is a record of this host whose process no longer runs.
fn is_stale(h: &Holder) -> bool {
    h.host == host_name() && !pid_alive(h.pid)
}

fn pid_alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    if proc.join("self").exists() {
        proc.join(pid.to_string()).exists()
    } else {
        // Without /proc there is no cheap, portable check: assume it runs.
        true
    }
}

/// This machine's host name (`unknown` when it cannot be read).
pub fn host_name() -> String {
    let from_proc = fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string());
    from_proc
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "unknown".into())
}

/// The current time in UTC as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    utc_string(secs)
}

/// Seconds since the Unix epoch as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian).
fn utc_string(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Days since 1970-01-01 to a civil date (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_strings_of_known_instants() {
        assert_eq!(utc_string(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_string(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_string(1_700_000_000), "2023-11-14T22:13:20Z");
    }

    #[test]
    fn a_second_lock_in_the_same_process_is_refused_and_freed_on_drop() {
        let dir = std::env::temp_dir().join(format!("ovi-lock-unit-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let first = RunLock::acquire(&dir).unwrap();
        let err = RunLock::acquire(&dir).unwrap_err();
        let RunError::Locked { holder, .. } = &err else {
            panic!("{err}")
        };
        assert_eq!(holder.as_ref().map(|h| h.pid), Some(std::process::id()));
        assert!(err.to_string().contains("is in use by process"), "{err}");
        drop(first);
        let again = RunLock::acquire(&dir).unwrap();
        assert!(again.path().exists());
        drop(again);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stale_records_are_those_of_this_host_with_a_dead_pid() {
        let dead = std::process::Command::new("true")
            .spawn()
            .and_then(|mut c| c.wait().map(|_| c.id()));
        let Ok(dead) = dead else { return };
        let h = |pid, host: &str| Holder {
            pid,
            host: host.into(),
            since: utc_now(),
        };
        assert!(is_stale(&h(dead, &host_name())));
        assert!(!is_stale(&h(std::process::id(), &host_name())));
        assert!(!is_stale(&h(dead, "another-host.example")));
    }
}

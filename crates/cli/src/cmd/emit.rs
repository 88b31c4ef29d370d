//! Job files for a scheduler, written by `ovi sweep --emit` and `ovi reproduce --emit`:
//! a Slurm job array with one task per run, or one shell command per line.
//!
//! Every job is `ovi train --config <run>/config.toml --out <run> --resume-or-start`
//! (with `--threads N` when the run's update is split), so a scheduler that reruns a
//! task, or a resubmitted array, skips finished runs and resumes partial ones from their
//! checkpoints. Runs are deterministic for a given thread count, so where a run was
//! executed never changes its `metrics.jsonl`.

use crate::CliError;
use ovi_algo::experiment::plan::PlannedRun;
use ovi_algo::run::{create_run_dir, RunLock};
use std::path::{Path, PathBuf};

/// What `--emit` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Emit {
    /// A Slurm job array with one task per run (`sweep.sbatch`, `reproduce.sbatch`).
    Slurm,
    /// `commands.txt`: one `ovi train` command per line (GNU parallel, any scheduler).
    Commands,
}

/// One command per run.
pub const COMMANDS: &str = "commands.txt";
/// The folder of the Slurm tasks' logs (outside the run directories, which a starting
/// run clears).
pub const SLURM_LOGS: &str = "slurm";

/// The jobs to write: one per run directory, in task order.
pub struct Jobs<'a> {
    /// The `ovi` executable every job calls (absolute: jobs run elsewhere).
    pub exe: &'a Path,
    /// The directory the files are written into (absolute).
    pub out: &'a Path,
    /// Each run's directory (absolute), already holding its `config.toml`.
    pub runs: Vec<PathBuf>,
    /// Each run's update threads (1 for a single-tape update).
    pub threads: Vec<usize>,
    /// The Slurm job name.
    pub name: &'a str,
    /// The script's comment line saying what wrote it and what task `k` is.
    pub origin: String,
    /// The array's limit of simultaneous tasks (`--jobs`), if any.
    pub limit: Option<u64>,
    /// Extra `#SBATCH` options (`--sbatch`).
    pub sbatch: &'a [String],
}

/// Creates `out` and every run directory that has no `config.toml` yet, each with its
/// resolved `config.toml` (under the run's own lock); returns `out`'s absolute path.
/// Directories that already hold a config are left as they are: they may hold a run
/// that a job has started or finished.
pub fn create_dirs(runs: &[PlannedRun], out: &Path) -> Result<PathBuf, CliError> {
    let io = |p: &Path, e: std::io::Error| CliError::Other(anyhow::anyhow!("{}: {e}", p.display()));
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    for r in runs {
        if !r.dir.join("config.toml").exists() {
            let lock = RunLock::acquire(&r.dir).map_err(crate::cmd::train::run_error)?;
            create_run_dir(&r.config, &lock, true).map_err(crate::cmd::train::run_error)?;
        }
    }
    out.canonicalize().map_err(|e| io(out, e))
}

/// `'text'` for a POSIX shell.
fn sh_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// ` --threads N`, or nothing for one thread.
fn threads_flag(n: usize) -> String {
    if n > 1 {
        format!(" --threads {n}")
    } else {
        String::new()
    }
}

impl Jobs<'_> {
    /// One `ovi train` command per line, in task order.
    pub fn commands(&self) -> String {
        let exe = sh_quote(&self.exe.display().to_string());
        self.runs
            .iter()
            .zip(&self.threads)
            .map(|(dir, &n)| {
                format!(
                    "{exe} train --config {} --out {} --resume-or-start{}\n",
                    sh_quote(&dir.join("config.toml").display().to_string()),
                    sh_quote(&dir.display().to_string()),
                    threads_flag(n),
                )
            })
            .collect()
    }

    /// A Slurm job array: task `k` runs run `k` on as many CPUs as its update has
    /// threads. Logs go to `out/slurm/`, outside the run directories.
    pub fn sbatch(&self) -> String {
        let n = self.runs.len();
        let cpus = self.threads.iter().copied().max().unwrap_or(1).max(1);
        let limit = self.limit.map_or(String::new(), |j| format!("%{j}"));
        let mut s = String::from("#!/bin/bash\n");
        s.push_str(&format!(
            "#SBATCH --job-name={}\n#SBATCH --array=0-{}{limit}\n",
            self.name,
            n.saturating_sub(1)
        ));
        s.push_str(&format!(
            "#SBATCH --ntasks=1\n#SBATCH --cpus-per-task={cpus}\n"
        ));
        s.push_str(&format!(
            "#SBATCH --output={}/%A_%a.out\n",
            self.out.join(SLURM_LOGS).display()
        ));
        for o in self.sbatch {
            s.push_str(&format!("#SBATCH {o}\n"));
        }
        s.push_str(&format!(
            "# {}. Every task\n\
             # resumes its run from its checkpoint or starts it, so resubmitting the array (or\n\
             # one task with --array=K) finishes what an interrupted submission left.\n",
            self.origin
        ));
        s.push_str("set -euo pipefail\nRUNS=(\n");
        for dir in &self.runs {
            s.push_str(&format!("  {}\n", sh_quote(&dir.display().to_string())));
        }
        s.push_str(")\n");
        let split = self.threads.iter().any(|&t| t > 1);
        if split {
            let list: Vec<String> = self.threads.iter().map(|t| t.to_string()).collect();
            s.push_str(&format!("THREADS=({})\n", list.join(" ")));
        }
        s.push_str("RUN=${RUNS[$SLURM_ARRAY_TASK_ID]}\n");
        s.push_str(&format!(
            "exec {} train --config \"$RUN/config.toml\" --out \"$RUN\" --resume-or-start{}\n",
            sh_quote(&self.exe.display().to_string()),
            if split {
                " --threads \"${THREADS[$SLURM_ARRAY_TASK_ID]}\""
            } else {
                ""
            }
        ));
        s
    }

    /// Writes each of `emit` into `out` (the Slurm array as `sbatch_name`), atomically,
    /// and returns a line for each saying how to start it.
    pub fn write(&self, emit: &[Emit], sbatch_name: &str) -> Result<Vec<String>, CliError> {
        let mut said = Vec::new();
        for e in emit {
            let (name, text) = match e {
                Emit::Slurm => {
                    // Slurm opens a task's log before the task runs: the folder must exist.
                    let logs = self.out.join(SLURM_LOGS);
                    std::fs::create_dir_all(&logs)
                        .map_err(|e| CliError::Other(anyhow::anyhow!("{}: {e}", logs.display())))?;
                    (sbatch_name, self.sbatch())
                }
                Emit::Commands => (COMMANDS, self.commands()),
            };
            let path = self.out.join(name);
            ovi_nn::checkpoint::write_atomic(&path, text.as_bytes())
                .map_err(|e| CliError::Other(e.into()))?;
            said.push(match e {
                Emit::Slurm => format!("ovi: wrote {} (submit: sbatch {0})", path.display()),
                Emit::Commands => {
                    format!("ovi: wrote {} (e.g. parallel -j 4 < {0})", path.display())
                }
            });
        }
        Ok(said)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jobs(threads: Vec<usize>) -> Jobs<'static> {
        Jobs {
            exe: Path::new("/bin/o vi"),
            out: Path::new("/w"),
            runs: vec!["/w/a/seed0".into(), "/w/it's/seed1".into()],
            threads,
            name: "ovi-test",
            origin: "Written by a test".into(),
            limit: Some(3),
            sbatch: &[],
        }
    }

    #[test]
    fn single_threaded_jobs_name_no_thread_count() {
        let j = jobs(vec![1, 1]);
        let s = j.sbatch();
        assert!(
            s.contains("#SBATCH --array=0-1%3\n#SBATCH --ntasks=1\n#SBATCH --cpus-per-task=1\n")
        );
        assert!(!s.contains("THREADS") && !s.contains("--threads"), "{s}");
        assert!(s.contains("  '/w/it'\\''s/seed1'\n"), "{s}");
        assert_eq!(
            j.commands().lines().next().unwrap(),
            "'/bin/o vi' train --config '/w/a/seed0/config.toml' --out '/w/a/seed0' --resume-or-start"
        );
    }

    #[test]
    fn split_updates_get_their_threads_and_cpus() {
        let j = jobs(vec![2, 1]);
        let s = j.sbatch();
        assert!(s.contains("#SBATCH --cpus-per-task=2\n"), "{s}");
        assert!(s.contains("THREADS=(2 1)\n"), "{s}");
        assert!(s.ends_with("--resume-or-start --threads \"${THREADS[$SLURM_ARRAY_TASK_ID]}\"\n"));
        let c = j.commands();
        let lines: Vec<&str> = c.lines().collect();
        assert!(lines[0].ends_with("--resume-or-start --threads 2"), "{c}");
        assert!(lines[1].ends_with("--resume-or-start"), "{c}");
    }
}

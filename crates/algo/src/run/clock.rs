//! The run's clock: the wall time and core time it took to produce a run, saved with every
//! checkpoint (`checkpoint/clock.json`) so that it survives being stopped and resumed.
//!
//! Each session counts from the checkpoint it resumed, so work redone after a crash (the
//! steps between the last checkpoint and the crash) is counted once, as in an
//! uninterrupted run, and time between sessions is not counted at all. Core time is each
//! stretch of wall time times the update threads it ran with (`ovi train --threads`), an
//! upper bound on the cores the run held. The results ledger reads the final checkpoint's
//! clock for `run.json` and its cost estimates.

use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The file holding the clock inside a checkpoint directory.
pub const CLOCK_JSON: &str = "clock.json";

/// Time spent producing a run up to one of its checkpoints.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunClock {
    /// Wall seconds, summed over the sessions that produced the checkpoint.
    pub wall_s: f64,
    /// Core-seconds: each stretch of wall time times its update threads.
    pub core_s: f64,
    /// Whether the clock covers the run from its first step: false once a run was resumed
    /// from a checkpoint written without a clock, whose earlier time is unknown.
    pub complete: bool,
}

/// A clock that is running: the time saved at the last fold plus what has passed since.
#[derive(Clone, Copy, Debug)]
pub struct Stopwatch {
    saved: RunClock,
    since: Instant,
    threads: usize,
}

impl Stopwatch {
    /// Starts from `saved` (zero for a fresh run), on one thread.
    pub fn from(saved: RunClock) -> Stopwatch {
        Stopwatch {
            saved,
            since: Instant::now(),
            threads: 1,
        }
    }

    /// The clock now.
    pub fn read(&self) -> RunClock {
        let e = self.since.elapsed().as_secs_f64();
        RunClock {
            wall_s: self.saved.wall_s + e,
            core_s: self.saved.core_s + e * self.threads as f64,
            complete: self.saved.complete,
        }
    }

    /// From now on, `n` threads: the time so far is folded in at the old count.
    pub fn set_threads(&mut self, n: usize) {
        self.saved = self.read();
        self.since = Instant::now();
        self.threads = n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_time_weights_each_stretch_by_its_threads() {
        let start = RunClock {
            wall_s: 10.0,
            core_s: 15.0,
            complete: true,
        };
        let mut w = Stopwatch::from(start);
        std::thread::sleep(std::time::Duration::from_millis(20));
        w.set_threads(3);
        let folded = w.saved;
        let first = folded.wall_s - start.wall_s;
        assert!(first >= 0.02, "{first}");
        assert_eq!(folded.core_s - start.core_s, first, "one thread before");
        std::thread::sleep(std::time::Duration::from_millis(20));
        let now = w.read();
        let second = now.wall_s - folded.wall_s;
        assert!(second >= 0.02, "{second}");
        let core = now.core_s - folded.core_s;
        assert!((core - 3.0 * second).abs() < 1e-9, "{core} vs 3 × {second}");
        assert!(now.complete);
    }
}

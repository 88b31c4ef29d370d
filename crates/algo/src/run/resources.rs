//! Memory bounded before work starts: a rough estimate of what a config needs (the replay
//! buffer, the networks with their targets, gradients and optimiser state, one batch's
//! tape, the test episodes' records) is compared with the machine's memory before any
//! file is written, so that sizes which pass validation one by one but cannot fit
//! together are refused with the estimate instead of an abort on a failed allocation.
//!
//! The estimate is an upper bound within a small factor (observations stored as 32-bit
//! floats, every episode at the episode limit, the largest networks of any algorithm): it
//! exists to refuse what cannot fit, not to plan memory. `--max-memory` overrides the
//! limit.

use crate::config::Config;
use ovi_envs::EnvSpec;

/// The estimate, by part, in bytes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MemoryEstimate {
    /// The replay buffer, full.
    pub buffer: f64,
    /// Parameters of every network with targets, gradients and optimiser state.
    pub networks: f64,
    /// One update's tape: activations and gradients of a batch.
    pub tape: f64,
    /// The records of one block of test episodes.
    pub test_episodes: f64,
}

impl MemoryEstimate {
    /// The sum of the parts.
    pub fn total(&self) -> f64 {
        self.buffer + self.networks + self.tape + self.test_episodes
    }
}

/// A number of bytes for a message: `12.3 GiB`.
pub fn human(bytes: f64) -> String {
    const UNITS: [&str; 7] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut v = bytes;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{v:.0} B")
    } else if v >= 1e4 {
        format!("{v:.3e} {}", UNITS[u])
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// Parses a size: bytes, or a number with `K`, `M`, `G`, `T` (powers of 1024, an
/// optional `iB`/`B`): `512M`, `32G`, `1.5TiB`.
pub fn parse_size(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let v: f64 = num.parse().map_err(|_| {
        format!(
            "`{}`: expected a size such as 16G, 512M or 1000000",
            super::config_diff::elide(text, 40)
        )
    })?;
    let k = match unit
        .trim()
        .to_ascii_uppercase()
        .trim_end_matches("IB")
        .trim_end_matches('B')
    {
        "" => 1.0,
        "K" => 1024.0,
        "M" => 1024f64.powi(2),
        "G" => 1024f64.powi(3),
        "T" => 1024f64.powi(4),
        _ => {
            return Err(format!(
                "`{}`: unknown unit (use K, M, G or T)",
                super::config_diff::elide(text, 40)
            ))
        }
    };
    Ok(v * k)
}

/// Estimates the memory a run of `cfg` on an environment of sizes `spec` needs.
pub fn estimate(cfg: &Config, spec: &EnvSpec) -> MemoryEstimate {
    let l = &cfg.learner;
    let f = |x: usize| x as f64;
    let (n, a, o, s, t) = (
        f(spec.n_agents),
        f(spec.n_actions),
        f(spec.obs_dim),
        f(spec.state_dim),
        f(spec.episode_limit),
    );
    let real = std::mem::size_of::<ovi_tape::Real>() as f64;
    // One stored episode at the limit: obs, state and availability per slot as floats,
    // actions (u16) and rewards (f32) per step.
    let episode = (t + 1.0) * (n * o + s + n * a) * 4.0 + t * (2.0 * n + 4.0) + 256.0;
    let buffer = f(l.buffer_size) * episode;
    // The agent (input: observation, last action, agent id; GRU), a mixer with
    // hypernetworks over the state, and as much again for instructors, joint or central
    // networks.
    let h = f(l.agent_hidden.max(l.ovi.instructor_hidden));
    let input = o + a + n;
    let agent = input * h + 6.0 * h * h + h * a + 8.0 * h;
    let he = f(l.hypernet_embed.max(l.qplex.adv_hypernet_embed));
    let e = f(l
        .mixing_embed
        .max(l.ovi.joint_embed)
        .max(l.wqmix.central_embed));
    let kernels = f(l.qplex.num_kernel.max(1));
    let mixer = (s + 1.0) * (he + e) * 2.0 + he * e * (n + 2.0) * kernels + (s + 1.0) * n * kernels;
    let params = 3.0 * (agent + mixer);
    // Online, target, gradient, two optimiser slots, and the tape's copy.
    let networks = params * real * 6.0;
    // A batch's forward values and gradients: per step and agent the GRU's gates and
    // the agent's layers; per step the mixer's hypernetwork outputs.
    let rows = f(l.batch_size) * (t + 1.0);
    let tape =
        rows * (n * (input + 12.0 * h + 4.0 * a) + (s + he * 4.0 + e * n * 4.0)) * real * 2.0 * 3.0;
    let per_test = std::mem::size_of::<crate::runner::EpisodeStats>() as f64 + 16.0;
    let test_episodes = f(cfg.run.test_episodes) * per_test * 2.0 + episode;
    MemoryEstimate {
        buffer,
        networks,
        tape,
        test_episodes,
    }
}

/// This machine's memory in bytes (`MemTotal` of `/proc/meminfo`), when known.
pub fn machine_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// Refuses a config whose estimate exceeds `limit` (default: the machine's memory),
/// naming the largest part.
pub fn check_memory(cfg: &Config, spec: &EnvSpec, limit: Option<f64>) -> Result<(), String> {
    let est = estimate(cfg, spec);
    let (limit, what) = match (limit, machine_memory()) {
        (Some(l), _) => (l, "the --max-memory limit"),
        (None, Some(m)) => (m, "this machine's memory"),
        (None, None) => return Ok(()),
    };
    let total = est.total();
    if total.is_finite() && total <= limit {
        return Ok(());
    }
    let parts = [
        (
            "the replay buffer (learner.buffer_size × an episode at env's episode limit)",
            est.buffer,
        ),
        (
            "the networks (learner.agent_hidden, mixing and hypernet sizes, env sizes)",
            est.networks,
        ),
        (
            "one update's tape (learner.batch_size × the episode limit)",
            est.tape,
        ),
        ("the test episodes (run.test_episodes)", est.test_episodes),
    ];
    let (name, big) = parts
        .iter()
        .copied()
        .max_by(|x, y| x.1.total_cmp(&y.1))
        .expect("four parts");
    Err(format!(
        "this config needs about {} of memory, more than {what} ({}); most of it is {name}: \
         {} (buffer {}, networks {}, tape {}, test episodes {}). Reduce it, or pass \
         --max-memory SIZE to raise the limit",
        human(total),
        human(limit),
        human(big),
        human(est.buffer),
        human(est.networks),
        human(est.tape),
        human(est.test_episodes)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_fits_in_16_gib() {
        for name in crate::presets::names() {
            let cfg = crate::presets::config(&name).unwrap();
            let spec = cfg.env.build().unwrap().spec();
            let est = estimate(&cfg, &spec).total();
            assert!(est < 16.0 * 1024f64.powi(3), "{name}: {}", human(est));
            assert!(check_memory(&cfg, &spec, Some(16.0 * 1024f64.powi(3))).is_ok());
        }
    }

    #[test]
    fn huge_sizes_are_refused_naming_the_part() {
        let base = crate::presets::config("matrix-ovi/vdn").unwrap();
        let spec = base.env.build().unwrap().spec();
        let limit = Some(24.0 * 1024f64.powi(3));
        let mut c = base.clone();
        c.run.test_episodes = 1_000_000_000_000;
        let e = check_memory(&c, &spec, limit).unwrap_err();
        assert!(e.contains("run.test_episodes"), "{e}");
        let mut c = base.clone();
        c.learner.agent_hidden = 20_000;
        let e = check_memory(&c, &spec, limit).unwrap_err();
        assert!(e.contains("learner.agent_hidden"), "{e}");
        let big_state = EnvSpec {
            state_dim: 1 << 20,
            ..spec
        };
        let e = check_memory(&base, &big_state, limit).unwrap_err();
        assert!(
            e.contains("more than the --max-memory limit (24.0 GiB)"),
            "{e}"
        );
        assert!(check_memory(&base, &spec, limit).is_ok());
    }

    #[test]
    fn sizes_parse_with_units() {
        assert_eq!(parse_size("1000").unwrap(), 1000.0);
        assert_eq!(parse_size("2K").unwrap(), 2048.0);
        assert_eq!(parse_size("1.5GiB").unwrap(), 1.5 * 1024f64.powi(3));
        assert_eq!(parse_size("16g").unwrap(), 16.0 * 1024f64.powi(3));
        assert!(parse_size("lots").is_err());
        assert!(parse_size("3X").is_err());
    }
}

//! Comparing two configs key by key: a resumed run's `config.toml` against the config its
//! checkpoint was written under. Only the keys of [`SAFE_ON_RESUME`] may differ; any other
//! difference is an error naming the key, since the saved networks, optimiser state and
//! replay buffer belong to the old value.

use crate::config::Config;
use std::collections::BTreeMap;

/// The keys that may change between a checkpoint and its resumption: how long the run
/// goes on, and how often it tests and checkpoints. (A change breaks the byte-identity
/// of `metrics.jsonl` with an uninterrupted run of the old config, but nothing saved.)
pub const SAFE_ON_RESUME: &[&str] = &[
    "run.t_max",
    "run.test_interval",
    "run.test_episodes",
    "run.checkpoint_interval",
];

/// Every leaf of a config as `dotted.key → value`.
pub fn flatten(cfg: &Config) -> BTreeMap<String, toml::Value> {
    let table: toml::Table = cfg
        .to_toml_string()
        .parse()
        .expect("a serialised config parses");
    let mut out = BTreeMap::new();
    walk("", &toml::Value::Table(table), &mut out);
    out
}

fn walk(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, toml::Value>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                walk(&key, v, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.clone());
        }
    }
}

/// A key whose value differs: `(key, value in a, value in b)`, `None` where absent.
pub type Difference = (String, Option<toml::Value>, Option<toml::Value>);

/// The keys whose values differ between `a` and `b`, in key order.
pub fn differences(a: &Config, b: &Config) -> Vec<Difference> {
    let (fa, fb) = (flatten(a), flatten(b));
    let mut keys: Vec<&String> = fa.keys().chain(fb.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| fa.get(*k) != fb.get(*k))
        .map(|k| (k.clone(), fa.get(k).cloned(), fb.get(k).cloned()))
        .collect()
}

/// The differences of [`differences`] that are not in [`SAFE_ON_RESUME`].
pub fn unsafe_differences(now: &Config, saved: &Config) -> Vec<Difference> {
    differences(now, saved)
        .into_iter()
        .filter(|(k, _, _)| !SAFE_ON_RESUME.contains(&k.as_str()))
        .collect()
}

/// A value for a message: its TOML text, elided past 60 characters.
pub fn show(v: &Option<toml::Value>) -> String {
    match v {
        Some(v) => elide(&v.to_string(), 60),
        None => "absent".into(),
    }
}

/// `text` cut to at most `max` characters, with the number of characters left out.
pub fn elide(text: &str, max: usize) -> String {
    let n = text.chars().count();
    if n <= max {
        return text.to_string();
    }
    let head: String = text.chars().take(max).collect();
    format!("{head}… ({} more characters)", n - max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_name_the_dotted_key_and_safe_keys_are_allowed() {
        let a = crate::presets::config("matrix-ovi/vdn").unwrap();
        let mut b = a.clone();
        assert!(differences(&a, &b).is_empty());
        b.run.t_max += 1;
        b.learner.buffer_size = 100;
        let d = differences(&b, &a);
        let keys: Vec<&str> = d.iter().map(|(k, _, _)| k.as_str()).collect();
        assert_eq!(keys, ["learner.buffer_size", "run.t_max"]);
        let u = unsafe_differences(&b, &a);
        assert_eq!(u.len(), 1);
        assert_eq!(show(&u[0].1), "100");
    }

    #[test]
    fn long_text_is_elided_with_a_count() {
        assert_eq!(elide("abc", 3), "abc");
        assert_eq!(elide("abcdef", 2), "ab… (4 more characters)");
    }
}

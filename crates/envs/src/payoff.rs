//! n-dimensional payoff tables: nested arrays in config, flattened + shape in the game.
//!
//! A payoff for `n` agents with `A` actions each is written in TOML as arrays nested `n`
//! deep, outermost index = agent 0's action:
//!
//! ```toml
//! payoff = [[8, -12, -12], [-12, 6, 0], [-12, 0, 6]]   # 2 agents × 3 actions
//! ```
//!
//! [`Payoff`] stores it row-major (agent 0 slowest), so `R(a^0, …, a^{n−1})` sits at
//! `Σ_i a^i · stride_i` with `stride_{n−1} = 1`.

use std::fmt;

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use crate::error::ConfigError;

/// The largest payoff magnitude a config may give (`1e15`): its square stays finite in
/// 32-bit floats.
pub const MAX_PAYOFF: f64 = 1e15;

/// A number or an array of nested tables, as read from config (possibly ragged until
/// [`Payoff::from_nested`] checks it).
#[derive(Clone, Debug, PartialEq)]
pub enum Nested {
    /// One payoff entry.
    Value(f64),
    /// One more dimension.
    Array(Vec<Nested>),
}

impl Serialize for Nested {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Nested::Value(v) => s.serialize_f64(*v),
            Nested::Array(items) => items.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Nested {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct NestedVisitor;
        impl<'de> Visitor<'de> for NestedVisitor {
            type Value = Nested;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number or a nested array of numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Nested, E> {
                Ok(Nested::Value(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Nested, E> {
                Ok(Nested::Value(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Nested, E> {
                Ok(Nested::Value(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Nested, A::Error> {
                let mut items = Vec::with_capacity(seq.size_hint().unwrap_or(0));
                while let Some(item) = seq.next_element()? {
                    items.push(item);
                }
                Ok(Nested::Array(items))
            }
        }
        d.deserialize_any(NestedVisitor)
    }
}

/// A regular n-dimensional payoff table `R(a^0, …, a^{n−1})`, flattened row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Payoff {
    shape: Vec<usize>,
    strides: Vec<usize>,
    values: Vec<f64>,
}

impl Payoff {
    /// Builds a table from its shape and row-major values.
    ///
    /// # Errors
    /// If the shape is empty or has a zero, if `values.len()` is not the product of the
    /// shape, or if a value is not finite (the error names `key`).
    pub fn new(key: &str, shape: Vec<usize>, values: Vec<f64>) -> Result<Self, ConfigError> {
        if shape.is_empty() || shape.contains(&0) {
            return Err(ConfigError::invalid(
                key,
                "a shape with at least one dimension and no zero",
                format!("{shape:?}"),
            ));
        }
        let size = shape
            .iter()
            .try_fold(1usize, |acc, &d| acc.checked_mul(d))
            .ok_or_else(|| ConfigError::invalid(key, "a table that fits in memory", "overflow"))?;
        if values.len() != size {
            return Err(ConfigError::invalid(
                key,
                format!("{size} values for shape {shape:?}"),
                values.len(),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(ConfigError::invalid(
                format!("{key} (flat index {i})"),
                "a finite number",
                values[i],
            ));
        }
        let mut strides = vec![1; shape.len()];
        for d in (0..shape.len().saturating_sub(1)).rev() {
            strides[d] = strides[d + 1] * shape[d + 1];
        }
        Ok(Payoff {
            shape,
            strides,
            values,
        })
    }

    /// Checks a nested table for regularity (no ragged arrays) and finiteness and flattens
    /// it. Errors name the offending entry, e.g. `env.payoff[1]`.
    ///
    /// # Errors
    /// A scalar at the top, an empty array, a ragged array, an array where a number was
    /// expected (or the reverse), or a non-finite number.
    pub fn from_nested(key: &str, table: &Nested) -> Result<Self, ConfigError> {
        // The shape is read along the first entries; every other entry must agree with it.
        let mut shape = Vec::new();
        let mut node = table;
        let mut path = key.to_string();
        while let Nested::Array(items) = node {
            if items.is_empty() {
                return Err(ConfigError::invalid(path, "a non-empty array", "[]"));
            }
            shape.push(items.len());
            node = &items[0];
            path.push_str("[0]");
        }
        if shape.is_empty() {
            return Err(ConfigError::invalid(
                key,
                "a nested array with one dimension per agent, e.g. [[8, -12], [-12, 6]]",
                "a single number",
            ));
        }
        let mut values = Vec::new();
        flatten(table, &shape, 0, &mut key.to_string(), &mut values)?;
        Payoff::new(key, shape, values)
    }

    /// The paper's matrix game (Table 1a): optimum `(a1, a1) = 8`, trap `(a2, a2) = (a3, a3) = 6`.
    #[must_use]
    pub fn ovi() -> Self {
        Payoff::new(
            "payoff",
            vec![3, 3],
            vec![8.0, -12.0, -12.0, -12.0, 6.0, 0.0, -12.0, 0.0, 6.0],
        )
        .expect("the built-in ovi payoff is valid")
    }

    /// The non-monotonic matrix game of QTRAN / WQMIX.
    #[must_use]
    pub fn qtran() -> Self {
        Payoff::new(
            "payoff",
            vec![3, 3],
            vec![8.0, -12.0, -12.0, -12.0, 0.0, 0.0, -12.0, 0.0, 0.0],
        )
        .expect("the built-in qtran payoff is valid")
    }

    /// Number of actions of each agent (the table's shape); its length is the number of agents.
    #[must_use]
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The row-major values.
    #[must_use]
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// `R(a)` for a joint action with one in-range entry per agent.
    ///
    /// # Panics
    /// If `joint` has the wrong length or an entry is out of range (a programming error).
    #[must_use]
    pub fn get(&self, joint: &[usize]) -> f64 {
        assert_eq!(
            joint.len(),
            self.shape.len(),
            "Payoff::get: joint action has {} entries, table has {} agents",
            joint.len(),
            self.shape.len()
        );
        let mut idx = 0;
        for ((&a, &n), &s) in joint.iter().zip(&self.shape).zip(&self.strides) {
            assert!(a < n, "Payoff::get: action {a} out of range ({n} actions)");
            idx += a * s;
        }
        self.values[idx]
    }

    /// The joint action at a flat index (inverse of the row-major layout), written into `out`.
    pub fn unravel(&self, mut flat: usize, out: &mut [usize]) {
        for (d, o) in out.iter_mut().enumerate() {
            *o = flat / self.strides[d];
            flat %= self.strides[d];
        }
    }

    /// Values of the entries where `agent` plays `action`, in row-major order.
    fn slice(&self, agent: usize, action: usize) -> impl Iterator<Item = f64> + '_ {
        let (n, s) = (self.shape[agent], self.strides[agent]);
        self.values
            .iter()
            .enumerate()
            .filter(move |(i, _)| (i / s) % n == action)
            .map(|(_, &v)| v)
    }

    /// The average-based projection against uniformly random partners:
    /// `Q_I^{i,π}(a^i) = Σ_{a^{-i}} π^{-i}(a^{-i}) R(a^i, a^{-i})` with `π^{-i}` uniform
    /// (paper, "Optimistic Value Estimation"). This is the value an independent learner
    /// sees early in training, and where relative overgeneralisation comes from.
    #[must_use]
    pub fn average_projection(&self, agent: usize, action: usize) -> f64 {
        let count = self.values.len() / self.shape[agent];
        self.slice(agent, action).sum::<f64>() / count as f64
    }

    /// The optimistic (maximum-based) projection `Q_I^{i,opt}(a^i) = max_{a^{-i}} R(a^i, a^{-i})`
    /// (paper, "Optimistic Value Estimation"): the value of `a^i` if the others coordinate.
    #[must_use]
    pub fn optimistic_projection(&self, agent: usize, action: usize) -> f64 {
        self.slice(agent, action).fold(f64::NEG_INFINITY, f64::max)
    }

    /// Back to nested arrays (for writing a resolved config).
    #[must_use]
    pub fn to_nested(&self) -> Nested {
        fn build(p: &Payoff, depth: usize, offset: usize) -> Nested {
            if depth == p.shape.len() {
                return Nested::Value(p.values[offset]);
            }
            Nested::Array(
                (0..p.shape[depth])
                    .map(|a| build(p, depth + 1, offset + a * p.strides[depth]))
                    .collect(),
            )
        }
        build(self, 0, 0)
    }
}

/// Depth-first flattening that checks every node against `shape`.
fn flatten(
    node: &Nested,
    shape: &[usize],
    depth: usize,
    path: &mut String,
    out: &mut Vec<f64>,
) -> Result<(), ConfigError> {
    match (node, depth < shape.len()) {
        (Nested::Array(items), true) => {
            if items.len() != shape[depth] {
                return Err(ConfigError::invalid(
                    path.clone(),
                    format!(
                        "{} entries like its siblings (payoff arrays must not be ragged)",
                        shape[depth]
                    ),
                    items.len(),
                ));
            }
            for (i, item) in items.iter().enumerate() {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                flatten(item, shape, depth + 1, path, out)?;
                path.truncate(len);
            }
            Ok(())
        }
        (Nested::Value(v), false) => {
            if !v.is_finite() {
                return Err(ConfigError::invalid(path.clone(), "a finite number", v));
            }
            if v.abs() > MAX_PAYOFF {
                // Rewards are stored as 32-bit floats and the TD loss squares them: larger
                // values overflow to infinity (issue 18, case 10).
                return Err(ConfigError::invalid(
                    path.clone(),
                    "a number of magnitude at most 1e15 (rewards are 32-bit floats, and the \
                     loss squares them)",
                    v,
                ));
            }
            out.push(*v);
            Ok(())
        }
        (Nested::Value(v), true) => Err(ConfigError::invalid(
            path.clone(),
            format!(
                "an array of {} entries (payoff arrays must not be ragged)",
                shape[depth]
            ),
            v,
        )),
        (Nested::Array(_), false) => Err(ConfigError::invalid(
            path.clone(),
            "a number (payoff arrays must not be ragged)",
            "an array",
        )),
    }
}

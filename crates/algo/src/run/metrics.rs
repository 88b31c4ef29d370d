//! Metrics: running means between log points, written as one JSON object per line.

use crate::learner::TrainReport;
use serde_json::{Map, Value};

/// Sums of the training episodes and updates since the last log point.
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    returns: f64,
    episodes: u64,
    updates: u64,
    terms: Vec<(&'static str, f64)>,
    diagnostics: Vec<(&'static str, f64)>,
    grad_norm: f64,
}

impl Accumulator {
    /// Records a training episode's return.
    pub fn episode(&mut self, ret: f64) {
        self.returns += ret;
        self.episodes += 1;
    }

    /// Records an update's report.
    pub fn update(&mut self, r: &TrainReport) {
        add_named(&mut self.terms, &r.terms);
        add_named(&mut self.diagnostics, &r.diagnostics);
        self.grad_norm += r.grad_norm;
        self.updates += 1;
    }

    /// Writes the means into `line` and resets.
    pub fn drain_into(&mut self, line: &mut Map<String, Value>) {
        let mean = |s: f64, n: u64| {
            if n > 0 {
                Value::from(s / n as f64)
            } else {
                Value::Null
            }
        };
        line.insert("return_mean".into(), mean(self.returns, self.episodes));
        for (k, v) in &self.terms {
            line.insert((*k).into(), mean(*v, self.updates));
        }
        if self.updates > 0 {
            line.insert("grad_norm".into(), mean(self.grad_norm, self.updates));
        }
        for (k, v) in &self.diagnostics {
            line.insert((*k).into(), mean(*v, self.updates));
        }
        *self = Accumulator::default();
    }
}

fn add_named(into: &mut Vec<(&'static str, f64)>, from: &[(&'static str, f64)]) {
    for &(k, v) in from {
        match into.iter_mut().find(|(n, _)| *n == k) {
            Some((_, s)) => *s += v,
            None => into.push((k, v)),
        }
    }
}

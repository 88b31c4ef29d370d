//! Loss-term reporting: what one update did, every term by name, and the error that names
//! a non-finite term.

use ovi_tape::{Tape, Var};

/// What one update did: every loss term by name, the pre-clip gradient norm, and the
/// diagnostics a researcher inspects (OVI: fraction of ω = 1, mean KL, agreement).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainReport {
    /// Loss terms, `("loss", total)` first.
    pub terms: Vec<(&'static str, f64)>,
    /// Global L2 norm of the gradient before clipping.
    pub grad_norm: f64,
    /// Algorithm-specific diagnostics.
    pub diagnostics: Vec<(&'static str, f64)>,
    /// The tape node of every term of [`TrainReport::terms`], in the same order (valid
    /// until the tape is cleared): what [`super::inspect::term_gradients`] differentiates.
    pub term_nodes: Vec<(&'static str, Var)>,
}

impl TrainReport {
    /// Appends the loss term `name` with the value of the 1 × 1 node `v`.
    pub fn term(&mut self, tape: &Tape, name: &'static str, v: Var) {
        self.terms.push((name, tape.scalar_value(v) as f64));
        self.term_nodes.push((name, v));
    }

    /// Puts the total `("loss", v)` first, before the terms already reported.
    pub fn total_first(&mut self, tape: &Tape, v: Var) {
        self.terms.insert(0, ("loss", tape.scalar_value(v) as f64));
        self.term_nodes.insert(0, ("loss", v));
    }

    /// Appends the diagnostic `name`.
    pub fn diagnostic(&mut self, name: &'static str, value: f64) {
        self.diagnostics.push((name, value));
    }

    /// The first non-finite term, if any: a component (`td_loss`, `opt_loss`, …) before
    /// the total `loss` it makes non-finite, so that the error names the culprit.
    pub fn check_finite(&self) -> Result<(), NonFiniteLoss> {
        let bad = |&&(name, v): &&(&'static str, f64)| !v.is_finite() && name != "loss";
        let first = self
            .terms
            .iter()
            .find(bad)
            .or_else(|| self.terms.iter().find(|(_, v)| !v.is_finite()));
        match first {
            Some(&(term, value)) => Err(NonFiniteLoss { term, value }),
            None => Ok(()),
        }
    }
}

/// An update produced a non-finite loss; no parameter was changed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("non-finite loss term `{term}` = {value}")]
pub struct NonFiniteLoss {
    /// The loss term's name (`grad_norm` when the gradient is the first non-finite value).
    pub term: &'static str,
    /// Its value.
    pub value: f64,
}

/// One learner's loss: the 1 × 1 node the driver differentiates and the report of its
/// named terms and diagnostics.
#[derive(Clone, Debug)]
pub struct Loss {
    /// The total loss (1 × 1, on the tape).
    pub total: Var,
    /// Its terms, `("loss", total)` first, and diagnostics.
    pub report: TrainReport,
}

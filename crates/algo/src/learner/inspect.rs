//! One update made inspectable: the loss terms of a learner on a batch and the gradient
//! of the total and of every term separately with respect to every online parameter,
//! without stepping the optimiser or touching the targets.
//!
//! This is what `ovi grads --learner` writes and what the per-term routing tests read: a
//! term's gradient says which parameters that term moves (QTRAN's stop-gradients, the
//! KL of QPLEX-OVI reaching the agents and not the instructors, …).

use super::{Driver, Learner, NonFiniteLoss, TrainReport};
use ovi_nn::Grads;
use ovi_tape::Tape;

/// The loss of one update and its gradients, term by term.
#[derive(Clone, Debug)]
pub struct TermGradients {
    /// The learner's report: `("loss", total)` first, then every named term.
    pub report: TrainReport,
    /// For every entry of `report.terms`, in the same order: its name and the gradient of
    /// that term (unscaled, as reported) with respect to every online parameter (store
    /// order; zeros where the term does not reach a parameter).
    pub grads: Vec<(&'static str, Grads)>,
}

impl TermGradients {
    /// The gradients of the term `name`.
    pub fn term(&self, name: &str) -> Option<&Grads> {
        self.grads.iter().find(|(n, _)| *n == name).map(|(_, g)| g)
    }

    /// The value of the term `name`.
    pub fn value(&self, name: &str) -> Option<f64> {
        self.report
            .terms
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, v)| v)
    }
}

/// Builds `driver`'s loss on `batch` on a fresh tape and differentiates the total and
/// every reported term, each by its own backward pass. Nothing is clipped and no
/// parameter changes.
///
/// # Errors
/// [`NonFiniteLoss`] naming the first non-finite term.
pub fn term_gradients<L: Learner>(
    driver: &Driver<L>,
    batch: &L::Batch,
) -> Result<TermGradients, NonFiniteLoss> {
    let mut tape = Tape::new();
    tape.set_grad_enabled(true);
    let params = driver.params();
    let p = params.bind(&mut tape);
    let loss = driver.learner().loss(&mut tape, &p, driver.target(), batch);
    loss.report.check_finite()?;
    let mut grads = Vec::with_capacity(loss.report.term_nodes.len());
    for &(name, v) in &loss.report.term_nodes {
        tape.backward(v);
        grads.push((name, params.grads(&tape, &p)));
    }
    Ok(TermGradients {
        report: loss.report,
        grads,
    })
}

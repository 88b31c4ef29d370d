//! Softmax and log-softmax over each row, optionally restricted to a mask of allowed
//! entries (the available actions). Masked entries get probability 0 and, in log-softmax,
//! the value 0 (not −∞), so that products such as `π ⊙ log π` stay finite; they receive no
//! gradient. Both subtract the row maximum first for numerical stability.

use super::{sl, sl_mut, Op};
use crate::custom::GradAcc;
use crate::{Mat, Real, Tape, Var};
use ndarray::Array2;

/// Which normalisation made a node. Saved: the mask of allowed entries, if any.
#[derive(Debug)]
pub(crate) enum SoftmaxOp {
    Softmax(Option<Array2<bool>>),
    LogSoftmax(Option<Array2<bool>>),
}

impl Tape {
    /// `Yᵢⱼ = exp(Xᵢⱼ) / Σₖ exp(Xᵢₖ)` over the allowed `k` of row `i`.
    ///
    /// VJP: `∂L/∂Xᵢⱼ = Yᵢⱼ·(Gᵢⱼ − Σₖ Gᵢₖ Yᵢₖ)` (the softmax Jacobian `diag(y) − y yᵀ`
    /// applied to `G`); zero at masked entries because `Yᵢⱼ = 0` there.
    #[must_use = "ops return a new node"]
    pub fn softmax(&mut self, x: Var, mask: Option<&Array2<bool>>) -> Var {
        let out = self.softmax_forward(x, mask, false);
        let op = Op::Softmax(SoftmaxOp::Softmax(self.saved_mask(x, mask)), x);
        self.push(out, op, "softmax")
    }

    /// `Yᵢⱼ = Xᵢⱼ − log Σₖ exp(Xᵢₖ)` over the allowed `k` of row `i` (0 where masked).
    ///
    /// VJP: `∂L/∂Xᵢⱼ = Gᵢⱼ − softmax(X)ᵢⱼ·Σₖ Gᵢₖ` over allowed entries, 0 where masked.
    #[must_use = "ops return a new node"]
    pub fn log_softmax(&mut self, x: Var, mask: Option<&Array2<bool>>) -> Var {
        let out = self.softmax_forward(x, mask, true);
        let op = Op::Softmax(SoftmaxOp::LogSoftmax(self.saved_mask(x, mask)), x);
        self.push(out, op, "log_softmax")
    }

    fn saved_mask(&self, x: Var, mask: Option<&Array2<bool>>) -> Option<Array2<bool>> {
        if self.tracks(x) {
            mask.cloned()
        } else {
            None
        }
    }

    fn softmax_forward(&mut self, x: Var, mask: Option<&Array2<bool>>, log: bool) -> Mat {
        let kind = if log { "log_softmax" } else { "softmax" };
        let (r, c) = self.shape(x);
        if let Some(m) = mask {
            if m.dim() != (r, c) {
                panic!(
                    "ovi-tape: `{kind}`: mask is {:?} but {}",
                    m.dim(),
                    self.describe(x)
                );
            }
        }
        let mut out = self.pool.zeros(r, c);
        let xs = sl(&self.nodes[x.index()].value);
        let allowed = |i: usize, j: usize| mask.is_none_or(|m| m[[i, j]]);
        for (i, (orow, xrow)) in sl_mut(&mut out)
            .chunks_exact_mut(c.max(1))
            .zip(xs.chunks_exact(c.max(1)))
            .enumerate()
        {
            let mut max = Real::NEG_INFINITY;
            let mut any = false;
            for (j, &v) in xrow.iter().enumerate() {
                if allowed(i, j) {
                    any = true;
                    if v > max {
                        max = v;
                    }
                }
            }
            if !any {
                panic!(
                    "ovi-tape: `{kind}`: row {i} of {} has no allowed entry",
                    self.describe(x)
                );
            }
            if max == Real::NEG_INFINITY {
                // Every allowed entry is NaN or −∞: the result is NaN, as in PyTorch, so
                // that the loss reports it instead of a panic here.
                for (j, o) in orow.iter_mut().enumerate() {
                    *o = if allowed(i, j) { Real::NAN } else { 0.0 };
                }
                continue;
            }
            let mut z = 0.0;
            for (j, (o, &v)) in orow.iter_mut().zip(xrow).enumerate() {
                if allowed(i, j) {
                    *o = (v - max).exp();
                    z += *o;
                }
            }
            if log {
                let lz = z.ln() + max;
                for (j, (o, &v)) in orow.iter_mut().zip(xrow).enumerate() {
                    *o = if allowed(i, j) { v - lz } else { 0.0 };
                }
            } else {
                orow.iter_mut().for_each(|o| *o /= z);
            }
        }
        out
    }
}

/// The VJPs of `softmax` and `log_softmax`.
pub(crate) fn vjp(op: &SoftmaxOp, x: Var, y: &Mat, g: &Mat, acc: &mut GradAcc<'_>) {
    let (mask, log) = match op {
        SoftmaxOp::Softmax(m) => (m, false),
        SoftmaxOp::LogSoftmax(m) => (m, true),
    };
    let c = y.ncols().max(1);
    let Some(d) = acc.grad(x) else { return };
    let allowed = |i: usize, j: usize| mask.as_ref().is_none_or(|m| m[[i, j]]);
    for (i, ((drow, yrow), grow)) in sl_mut(d)
        .chunks_exact_mut(c)
        .zip(sl(y).chunks_exact(c))
        .zip(sl(g).chunks_exact(c))
        .enumerate()
    {
        if log {
            let gsum: Real = (0..c).filter(|&j| allowed(i, j)).map(|j| grow[j]).sum();
            for j in 0..c {
                if allowed(i, j) {
                    drow[j] += grow[j] - yrow[j].exp() * gsum;
                }
            }
        } else {
            let dot: Real = grow.iter().zip(yrow).map(|(g, y)| g * y).sum();
            for j in 0..c {
                drow[j] += yrow[j] * (grow[j] - dot);
            }
        }
    }
}

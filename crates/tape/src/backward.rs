//! The tape walk: reverse-mode differentiation in one loop.
//!
//! Nodes were appended in creation order, so every node comes after its parents: walking
//! the list backwards visits each node only after all of its consumers have added their
//! contributions to its gradient. No sort, no recursion.

use crate::ops::{self, Acc, Op};
use crate::{Tape, Var};

impl Tape {
    /// Computes `∂loss/∂v` for every node `v` that requires a gradient.
    ///
    /// `loss` must be 1 × 1. Gradients of parameters, variables and nodes marked with
    /// [`Tape::retain_grad`] are kept and readable with [`Tape::grad`]; every other
    /// intermediate gradient is recycled as soon as its backward rule has run.
    /// Gradients from a previous backward on the same tape are discarded first.
    pub fn backward(&mut self, loss: Var) {
        let (r, c) = self.shape(loss);
        if (r, c) != (1, 1) {
            panic!(
                "ovi-tape: backward needs a 1×1 loss, but {} is {r}×{c} (reduce it with sum or mean first)",
                self.describe(loss)
            );
        }
        for g in self.grads.iter_mut() {
            if let Some(g) = g.take() {
                self.pool.give(g);
            }
        }
        if !self.nodes[loss.index()].requires_grad {
            return;
        }
        let mut seed = self.pool.zeros(1, 1);
        seed[[0, 0]] = 1.0;
        self.grads[loss.index()] = Some(seed);

        for i in (0..=loss.index()).rev() {
            let Some(g) = self.grads[i].take() else {
                continue;
            };
            let (done, rest) = self.nodes.split_at(i);
            let node = &rest[0];
            if !matches!(node.op, Op::Leaf) {
                let mut acc = Acc {
                    nodes: done,
                    grads: &mut self.grads[..i],
                    pool: &mut self.pool,
                };
                dispatch(&node.op, &node.value, &g, done, &mut acc);
                if self.anomaly {
                    check_vjp(self, i);
                }
            }
            let node = &self.nodes[i];
            if node.retain {
                self.grads[i] = Some(g);
            } else {
                self.pool.give(g);
            }
        }
    }
}

/// The one place every backward rule is reached from; each lives beside its forward op.
fn dispatch(
    op: &Op,
    y: &crate::Mat,
    g: &crate::Mat,
    nodes: &[crate::tape::Node],
    acc: &mut Acc<'_>,
) {
    use Op::*;
    match op {
        Leaf => {}
        Add(..) | Sub(..) | Mul(..) | Div(..) => ops::binary::vjp(op, y, g, nodes, acc),
        Neg(_) | Scale(..) | AddScalar(_) | Abs(_) | Relu(_) | Elu(..) | Sigmoid(_) | Tanh(_)
        | Exp(_) | Log(_) | Square(_) | Powf(..) | Clamp(..) => {
            ops::unary::vjp(op, y, g, nodes, acc)
        }
        MatMul(..) | MatMulT(..) | Linear(..) => ops::matmul::vjp(op, g, nodes, acc),
        SumAll(_) | MeanAll(_) | SumRows(_) | MeanRows(_) | SumCols(_) | MeanCols(_)
        | MaxRows(..) => ops::reduce::vjp(op, g, nodes, acc),
        Softmax(..) | LogSoftmax(..) => ops::softmax::vjp(op, y, g, acc),
        Gather(..) | SelectRows(..) | ConcatCols(_) | ConcatRows(_) | SliceCols(..)
        | SliceRows(..) | Reshape(_) => ops::index::vjp(op, g, nodes, acc),
        BatchedVecMat(..) | RowDot(..) => ops::batched::vjp(op, g, nodes, acc),
        GruGates(..) => ops::fused::vjp(op, g, nodes, acc),
    }
}

/// Anomaly mode: after node `i`'s backward rule ran, every input gradient must be finite.
/// Earlier contributions were checked when they were made, so a non-finite value now was
/// produced by this rule.
fn check_vjp(tape: &Tape, i: usize) {
    for p in tape.nodes[i].op.parents() {
        if let Some(g) = &tape.grads[p.index()] {
            if !g.iter().all(|x| x.is_finite()) {
                panic!(
                    "ovi-tape anomaly: the backward rule of op `{}` at {} produced a non-finite gradient for its input {}",
                    tape.nodes[i].kind,
                    tape.describe(Var(i as u32)),
                    tape.describe(p)
                );
            }
        }
    }
}

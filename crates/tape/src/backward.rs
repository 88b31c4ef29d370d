//! The tape walk: reverse-mode differentiation in one loop.
//!
//! Nodes were appended in creation order, so every node comes after its parents: walking
//! the list backwards visits each node only after all of its consumers have added their
//! contributions to its gradient. No sort, no recursion.

use crate::custom::GradAcc;
use crate::ops::{self, Op};
use crate::{Mat, Tape, Var};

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
                let mut acc = GradAcc {
                    nodes: done,
                    grads: &mut self.grads[..i],
                    pool: &mut self.pool,
                };
                dispatch(&node.op, &node.value, &g, &mut acc);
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

/// The one place every backward rule is reached from. Each group's rule lives beside its
/// forward ops and matches the group's own enum exhaustively; custom ops carry theirs.
fn dispatch(op: &Op, y: &Mat, g: &Mat, acc: &mut GradAcc<'_>) {
    match op {
        Op::Leaf => {}
        Op::Unary(k, x) => ops::unary::vjp(*k, *x, y, g, acc),
        Op::Binary(k, a, b) => ops::binary::vjp(*k, *a, *b, y, g, acc),
        Op::Reduce(k, x) => ops::reduce::vjp(k, *x, g, acc),
        Op::Softmax(k, x) => ops::softmax::vjp(k, *x, y, g, acc),
        Op::Index(k, x) => ops::index::vjp(k, *x, g, acc),
        Op::Concat(k, xs) => ops::index::vjp_concat(*k, xs, g, acc),
        Op::MatMul(k, a, b) => ops::matmul::vjp(*k, *a, *b, g, acc),
        Op::Linear(x, w, b) => ops::matmul::vjp_linear(*x, *w, *b, g, acc),
        Op::SparseLinear(s) => ops::matmul::vjp_sparse(s, g, acc),
        Op::BatchedVecMat(q, w) => ops::batched::vjp(*q, *w, g, acc),
        Op::Custom(c) => c.backward(y, g, acc),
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

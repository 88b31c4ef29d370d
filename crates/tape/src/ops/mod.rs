//! The built-in ops, grouped by shape of computation as in candle: [`Op`] says which group
//! a node belongs to and holds its parents; each group's enum (`UnaryOp`, `BinaryOp`, …)
//! says which op of the group it is and holds whatever its backward rule needs.
//!
//! Each file keeps a group's forward computations and vector–Jacobian products (VJPs) side
//! by side, with the formula in the doc comment; [`crate::backward`] is the one place that
//! dispatches every group's backward rule, and each group's `vjp` matches its own enum.
//! All these matches are exhaustive: a new op that lacks a backward rule does not compile.
//!
//! Notation in the doc comments: `Y` is the op's output, `G = ∂L/∂Y` the gradient arriving
//! from the loss `L`, and `∂L/∂X` what the VJP adds into each input's gradient.
//! Shapes are `rows × cols`; rows are samples.

pub(crate) mod batched;
pub(crate) mod binary;
pub(crate) mod index;
pub(crate) mod matmul;
pub(crate) mod reduce;
pub(crate) mod softmax;
pub(crate) mod sparse;
pub(crate) mod unary;

use crate::custom::{CustomOp, Recycler};
use crate::pool::Pool;
use crate::{Mat, Real, Var};

pub(crate) use binary::BinaryOp;
pub(crate) use index::{ConcatOp, IndexOp};
pub(crate) use matmul::MatMulOp;
pub(crate) use reduce::ReduceOp;
pub(crate) use softmax::SoftmaxOp;
pub(crate) use unary::UnaryOp;

/// How a node was made: its group, its parents, and (inside the group's enum) whatever its
/// backward rule needs beyond the parents' values and its own output (the "saved state").
#[derive(Debug)]
pub(crate) enum Op {
    /// A leaf (parameter, variable, constant) or any node no gradient flows through.
    Leaf,
    /// `Y = f(X)` elementwise (`ops/unary.rs`).
    Unary(UnaryOp, Var),
    /// `Y = A ∘ B` elementwise with broadcasting (`ops/binary.rs`).
    Binary(BinaryOp, Var, Var),
    /// Sums, means and maxima (`ops/reduce.rs`).
    Reduce(ReduceOp, Var),
    /// Softmax and log-softmax over rows (`ops/softmax.rs`).
    Softmax(SoftmaxOp, Var),
    /// One input, numbers moved without arithmetic (`ops/index.rs`).
    Index(IndexOp, Var),
    /// Several inputs placed side by side or stacked (`ops/index.rs`).
    Concat(ConcatOp, Vec<Var>),
    /// `A·B` or `X·Wᵀ` (`ops/matmul.rs`).
    MatMul(MatMulOp, Var, Var),
    /// `X·Wᵀ + b` (`ops/matmul.rs`).
    Linear(Var, Var, Option<Var>),
    /// `X·Wᵀ (+ b)` with a sparse constant part of `X` kept as its nonzeros (`ops/sparse.rs`).
    SparseLinear(Box<sparse::SparseLinear>),
    /// The per-sample vector × matrix product (`ops/batched.rs`).
    BatchedVecMat(Var, Var),
    /// An op defined outside this crate, with its own backward rule (`custom.rs`).
    Custom(Box<dyn CustomOp>),
}

impl Op {
    /// Calls `f` on each parent, in argument order, until it returns true.
    pub(crate) fn any_parent(&self, mut f: impl FnMut(Var) -> bool) -> bool {
        match self {
            Op::Leaf => false,
            Op::Unary(_, x) | Op::Reduce(_, x) | Op::Softmax(_, x) | Op::Index(_, x) => f(*x),
            Op::Binary(_, a, b) | Op::MatMul(_, a, b) | Op::BatchedVecMat(a, b) => f(*a) || f(*b),
            Op::Linear(x, w, b) => f(*x) || f(*w) || b.is_some_and(&mut f),
            Op::SparseLinear(s) => {
                f(s.x) || s.tail.is_some_and(&mut f) || f(s.w) || s.b.is_some_and(&mut f)
            }
            Op::Concat(_, xs) => xs.iter().any(|x| f(*x)),
            Op::Custom(c) => c.parents().iter().any(|x| f(*x)),
        }
    }

    /// Whether the op's backward rule never reads the node's own value (`y` in
    /// `backward::dispatch`), so that [`crate::Tape::release_value`] may free it.
    pub(crate) fn backward_ignores_output(&self) -> bool {
        match self {
            Op::Leaf
            | Op::Reduce(..)
            | Op::Index(..)
            | Op::Concat(..)
            | Op::MatMul(..)
            | Op::Linear(..)
            | Op::SparseLinear(..)
            | Op::BatchedVecMat(..) => true,
            Op::Unary(..) | Op::Binary(..) | Op::Softmax(..) | Op::Custom(..) => false,
        }
    }

    /// Every parent, in argument order.
    pub(crate) fn parents(&self) -> Vec<Var> {
        let mut out = Vec::new();
        self.any_parent(|p| {
            out.push(p);
            false
        });
        out
    }

    /// Hands every matrix the op saved for its backward rule back to `pool` (the node is
    /// being discarded). Each group declares its own saved buffers here, so the tape needs
    /// no special case for any op.
    pub(crate) fn recycle_saved(self, pool: &mut Pool) {
        match self {
            // Built-in ops save at most indices, offsets or a mask: no pooled matrices.
            Op::Leaf
            | Op::Unary(..)
            | Op::Binary(..)
            | Op::Reduce(..)
            | Op::Softmax(..)
            | Op::Index(..)
            | Op::Concat(..)
            | Op::MatMul(..)
            | Op::Linear(..)
            | Op::SparseLinear(..)
            | Op::BatchedVecMat(..) => {}
            Op::Custom(mut c) => c.release(&mut Recycler { pool }),
        }
    }
}

/// The contiguous data of a tape matrix (always standard layout).
#[inline]
pub(crate) fn sl(m: &Mat) -> &[Real] {
    m.as_slice().expect("tape values are in standard layout")
}

/// The contiguous data of a tape matrix, mutably.
#[inline]
pub(crate) fn sl_mut(m: &mut Mat) -> &mut [Real] {
    m.as_slice_mut()
        .expect("tape values are in standard layout")
}

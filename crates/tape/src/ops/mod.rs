//! The ops. Each file keeps an op's forward computation and its vector–Jacobian product
//! (VJP) side by side, with the formula in the doc comment; [`crate::backward`] is the one
//! place that dispatches every backward rule.
//!
//! Notation in the doc comments: `Y` is the op's output, `G = ∂L/∂Y` the gradient arriving
//! from the loss `L`, and `∂L/∂X` what the VJP adds into each input's gradient.
//! Shapes are `rows × cols`; rows are samples.

pub(crate) mod batched;
pub(crate) mod binary;
pub(crate) mod fastmath;
pub(crate) mod fused;
pub(crate) mod index;
pub(crate) mod matmul;
pub(crate) mod reduce;
pub(crate) mod softmax;
pub(crate) mod unary;

use crate::pool::Pool;
use crate::tape::Node;
use crate::{Mat, Real, Var};
use ndarray::Array2;

/// How a node was made: its parents and whatever its backward rule needs beyond the
/// parents' values and its own output (the "saved state" of the op).
#[derive(Debug)]
pub(crate) enum Op {
    /// A leaf (parameter, variable, constant) or any node no gradient flows through.
    Leaf,
    Add(Var, Var),
    Sub(Var, Var),
    Mul(Var, Var),
    Div(Var, Var),
    Neg(Var),
    Scale(Var, Real),
    AddScalar(Var),
    Abs(Var),
    Relu(Var),
    Elu(Var, Real),
    Sigmoid(Var),
    Tanh(Var),
    Exp(Var),
    Log(Var),
    Square(Var),
    Powf(Var, Real),
    Clamp(Var, Real, Real),
    MatMul(Var, Var),
    MatMulT(Var, Var),
    Linear(Var, Var, Option<Var>),
    SumAll(Var),
    MeanAll(Var),
    SumRows(Var),
    MeanRows(Var),
    SumCols(Var),
    MeanCols(Var),
    /// Saved: the column of each row's maximum.
    MaxRows(Var, Vec<u32>),
    /// Saved: the mask of allowed entries, if any.
    Softmax(Var, Option<Array2<bool>>),
    LogSoftmax(Var, Option<Array2<bool>>),
    /// Saved: the gathered column of each row.
    Gather(Var, Vec<u32>),
    /// Saved: the selected rows.
    SelectRows(Var, Vec<u32>),
    ConcatCols(Vec<Var>),
    ConcatRows(Vec<Var>),
    /// Saved: the first column of the slice.
    SliceCols(Var, usize),
    /// Saved: the first row of the slice.
    SliceRows(Var, usize),
    Reshape(Var),
    /// Whether `|W|` is used in place of `W`.
    BatchedVecMat(Var, Var, bool),
    RowDot(Var, Var),
    /// Saved: the gates r, z, n (`B × 3H`), when a gradient flows.
    GruGates(Var, Var, Var, Option<Mat>),
}

impl Op {
    /// Calls `f` on each parent until it returns true.
    pub(crate) fn any_parent(&self, mut f: impl FnMut(Var) -> bool) -> bool {
        use Op::*;
        match self {
            Leaf => false,
            Add(a, b)
            | Sub(a, b)
            | Mul(a, b)
            | Div(a, b)
            | MatMul(a, b)
            | MatMulT(a, b)
            | BatchedVecMat(a, b, _)
            | RowDot(a, b) => f(*a) || f(*b),
            GruGates(a, b, c, _) => f(*a) || f(*b) || f(*c),
            Linear(x, w, b) => f(*x) || f(*w) || b.is_some_and(&mut f),
            Neg(x)
            | Scale(x, _)
            | AddScalar(x)
            | Abs(x)
            | Relu(x)
            | Elu(x, _)
            | Sigmoid(x)
            | Tanh(x)
            | Exp(x)
            | Log(x)
            | Square(x)
            | Powf(x, _)
            | Clamp(x, _, _)
            | SumAll(x)
            | MeanAll(x)
            | SumRows(x)
            | MeanRows(x)
            | SumCols(x)
            | MeanCols(x)
            | MaxRows(x, _)
            | Softmax(x, _)
            | LogSoftmax(x, _)
            | Gather(x, _)
            | SelectRows(x, _)
            | SliceCols(x, _)
            | SliceRows(x, _)
            | Reshape(x) => f(*x),
            ConcatCols(xs) | ConcatRows(xs) => xs.iter().any(|x| f(*x)),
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
}

/// Where VJPs add their contributions: the gradient slots of every node.
pub(crate) struct Acc<'a> {
    pub(crate) nodes: &'a [Node],
    pub(crate) grads: &'a mut [Option<Mat>],
    pub(crate) pool: &'a mut Pool,
}

impl Acc<'_> {
    /// The gradient buffer of `v` to add into (zeroed on first use), or `None` when no
    /// gradient is wanted for `v` — then the VJP skips that input's work entirely.
    pub(crate) fn slot(&mut self, v: Var) -> Option<&mut Mat> {
        let n = &self.nodes[v.index()];
        if !n.requires_grad {
            return None;
        }
        let g = &mut self.grads[v.index()];
        if g.is_none() {
            let (r, c) = n.value.dim();
            *g = Some(self.pool.zeros(r, c));
        }
        g.as_mut()
    }
}

impl Acc<'_> {
    /// Like [`Acc::slot`], but a first contribution gets an *unzeroed* buffer and `true`:
    /// the VJP must then overwrite every entry (`=` instead of `+=`, or `β = 0` in a matrix
    /// product). This skips a memset of every large gradient that has a single consumer.
    pub(crate) fn slot_fresh(&mut self, v: Var) -> Option<(&mut Mat, bool)> {
        let n = &self.nodes[v.index()];
        if !n.requires_grad {
            return None;
        }
        let g = &mut self.grads[v.index()];
        let fresh = g.is_none();
        if fresh {
            let (r, c) = n.value.dim();
            *g = Some(self.pool.take(r, c));
        }
        g.as_mut().map(|m| (m, fresh))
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

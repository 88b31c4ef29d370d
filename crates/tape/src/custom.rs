//! The extension point: ops defined outside this crate, each with its own backward rule.
//!
//! A crate that needs a kernel the tape does not have (a fused GRU cell, a mixer's
//! constrained product) computes the forward value itself, then records it with
//! [`Tape::custom`] together with an object implementing [`CustomOp`]. The object owns
//! whatever the backward rule needs (its *saved state*), names its parents, and, when
//! [`Tape::backward`] reaches the node, adds its VJP into the parents' gradients through a
//! [`GradAcc`]: a small safe view of the tape's gradient buffers and buffer pool.
//!
//! Cost: the same as a built-in op, plus one `Box` per custom node that a gradient flows
//! through (a node no gradient reaches is stored as a plain constant, without the box) and
//! one virtual call in the backward walk.
//!
//! A worked example is `crates/tape/examples/10-custom-op.rs`, explained in
//! `docs/10-extending-op.md`.

use crate::pool::Pool;
use crate::tape::Node;
use crate::{Mat, Tape, Var};
use std::fmt;

/// An op with its own backward rule, defined outside `ovi-tape`.
///
/// The forward value is computed by the caller and recorded with [`Tape::custom`]; the op
/// object is kept on the tape only when a gradient must flow through the node.
///
/// ```
/// use ovi_tape::{CustomOp, GradAcc, Mat, Tape, Var};
///
/// /// `Y = 3·X`. VJP: `∂L/∂X = 3·G`.
/// #[derive(Debug)]
/// struct Triple([Var; 1]);
///
/// impl CustomOp for Triple {
///     fn name(&self) -> &'static str {
///         "triple"
///     }
///     fn parents(&self) -> &[Var] {
///         &self.0
///     }
///     fn backward(&self, _y: &Mat, g: &Mat, acc: &mut GradAcc<'_>) {
///         if let Some(d) = acc.grad(self.0[0]) {
///             d.scaled_add(3.0, g);
///         }
///     }
/// }
///
/// let mut t = Tape::new();
/// let x = t.variable(Mat::from_elem((2, 2), 1.5));
/// let y = t.custom(t.value(x) * 3.0, Triple([x]));
/// let loss = t.sum(y);
/// t.backward(loss);
/// assert_eq!(t.grad(x).unwrap(), Mat::from_elem((2, 2), 3.0));
/// ```
pub trait CustomOp: fmt::Debug + Send + Sync + 'static {
    /// The op's name in reports and error messages (`"gru_gates"`).
    fn name(&self) -> &'static str;

    /// The input nodes, in argument order. Each must already be on the tape.
    fn parents(&self) -> &[Var];

    /// Adds `∂L/∂X` for every parent `X` into `acc`, given the node's forward value `y` and
    /// the gradient `g = ∂L/∂Y` arriving from the loss (both standard layout, `y`'s shape).
    ///
    /// Use [`GradAcc::grad`] (or [`GradAcc::grad_fresh`]) for each parent; it returns
    /// `None` when no gradient is wanted for that parent, and the rule should then skip
    /// that parent's work entirely. Called once per [`Tape::backward`] that reaches the node.
    fn backward(&self, y: &Mat, g: &Mat, acc: &mut GradAcc<'_>);

    /// Gives every matrix this op saved for its backward rule back to the tape's buffer
    /// pool. Called once, when the node is discarded: at [`Tape::clear`], or at once when no
    /// gradient flows through the node. The default saves nothing.
    fn release(&mut self, pool: &mut Recycler<'_>) {
        let _ = pool;
    }
}

/// Where backward rules add their contributions: the gradient buffers of the nodes before
/// the one being differentiated, their forward values, and the tape's buffer pool.
///
/// Every buffer handed out is in standard (row-major, contiguous) layout, so
/// `as_slice().unwrap()` on it always succeeds.
pub struct GradAcc<'a> {
    pub(crate) nodes: &'a [Node],
    pub(crate) grads: &'a mut [Option<Mat>],
    pub(crate) pool: &'a mut Pool,
}

impl<'a> GradAcc<'a> {
    fn node(&self, v: Var) -> &'a Node {
        let nodes: &'a [Node] = self.nodes;
        nodes.get(v.index()).unwrap_or_else(|| {
            panic!(
                "ovi-tape: a backward rule asked for node #{}, but only the {} nodes before it are its possible inputs",
                v.index(),
                nodes.len()
            )
        })
    }

    /// The forward value of an input node (standard layout). The reference outlives the
    /// borrow of `self`, so it can be held while writing into a gradient.
    ///
    /// # Panics
    /// If `v`'s value was freed by [`crate::Tape::release_value`].
    pub fn value(&self, v: Var) -> &'a Mat {
        let n = self.node(v);
        if n.released.is_some() {
            panic!(
                "ovi-tape: a backward rule read the value of node #{}, which was freed by release_value",
                v.index()
            );
        }
        &n.value
    }

    /// The shape of an input node (also of one whose value was freed by
    /// [`crate::Tape::release_value`]: rules that need only the shape use this).
    pub fn dim(&self, v: Var) -> (usize, usize) {
        self.node(v).grad_dim()
    }

    /// Whether a gradient is wanted for `v`.
    pub fn wants_grad(&self, v: Var) -> bool {
        self.node(v).requires_grad
    }

    /// The gradient buffer of `v` to add into (zeroed on first use, shaped like `v`), or
    /// `None` when no gradient is wanted for `v` — then the rule skips that input's work.
    pub fn grad(&mut self, v: Var) -> Option<&mut Mat> {
        let n = self.node(v);
        if !n.requires_grad {
            return None;
        }
        let g = &mut self.grads[v.index()];
        if g.is_none() {
            let (r, c) = n.grad_dim();
            *g = Some(self.pool.zeros(r, c));
        }
        g.as_mut()
    }

    /// Like [`GradAcc::grad`], but a first contribution gets an *unzeroed* buffer and
    /// `true`: the rule must then overwrite every entry (`=` instead of `+=`, or `β = 0` in
    /// a matrix product). This skips a memset of every large gradient with a single consumer.
    pub fn grad_fresh(&mut self, v: Var) -> Option<(&mut Mat, bool)> {
        let n = self.node(v);
        if !n.requires_grad {
            return None;
        }
        let g = &mut self.grads[v.index()];
        let fresh = g.is_none();
        if fresh {
            let (r, c) = n.grad_dim();
            *g = Some(self.pool.take(r, c));
        }
        g.as_mut().map(|m| (m, fresh))
    }

    /// A zero `rows × cols` scratch matrix from the tape's pool.
    pub fn zeros(&mut self, rows: usize, cols: usize) -> Mat {
        self.pool.zeros(rows, cols)
    }

    /// A `rows × cols` scratch matrix from the tape's pool whose contents are unspecified
    /// (old numbers or zeros): for buffers the rule overwrites entirely.
    pub fn buffer(&mut self, rows: usize, cols: usize) -> Mat {
        self.pool.take(rows, cols)
    }

    /// Gives a scratch matrix back to the pool.
    pub fn recycle(&mut self, m: Mat) {
        self.pool.give(m);
    }
}

/// A handle for giving saved matrices back to the tape's buffer pool
/// (see [`CustomOp::release`]).
pub struct Recycler<'a> {
    pub(crate) pool: &'a mut Pool,
}

impl Recycler<'_> {
    /// Returns a matrix's storage to the pool (an empty matrix is ignored).
    pub fn give(&mut self, m: Mat) {
        self.pool.give(m);
    }
}

impl Tape {
    /// Records the output `value` of a custom op (computed by the caller) with `op`, which
    /// owns the op's saved state and backward rule; returns the new node.
    ///
    /// When no parent requires a gradient (or recording is disabled) the node is stored as a
    /// constant and `op` is released at once, so no-grad forwards pay nothing for it.
    #[must_use = "ops return a new node"]
    pub fn custom<C: CustomOp>(&mut self, value: Mat, mut op: C) -> Var {
        let kind = op.name();
        let requires_grad =
            self.grad_enabled && op.parents().iter().any(|&p| self.node(p).requires_grad);
        let op = if requires_grad {
            crate::ops::Op::Custom(Box::new(op))
        } else {
            op.release(&mut Recycler {
                pool: &mut self.pool,
            });
            crate::ops::Op::Leaf
        };
        let value = crate::tape::standard(value);
        self.push_node(value, op, kind, requires_grad)
    }

    /// A `rows × cols` matrix from the tape's recycled storage whose contents are
    /// unspecified (old numbers or zeros): for outputs that a custom op's forward
    /// overwrites entirely. See also [`Tape::zeros`].
    pub fn buffer(&mut self, rows: usize, cols: usize) -> Mat {
        self.pool.take(rows, cols)
    }

    /// Gives a scratch matrix back to the tape's recycled storage.
    pub fn recycle(&mut self, m: Mat) {
        self.pool.give(m);
    }
}

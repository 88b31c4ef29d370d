//! The tape itself: a Wengert list of nodes, its leaves, names and inspection.
//!
//! Every op appends one [`Node`] holding its value and, when a gradient must flow through
//! it, the [`Op`] that made it (its parents and what the backward rule needs). Nodes that no
//! gradient can reach are stored as plain constants: no parents, no saved state.

use crate::ops::Op;
use crate::pool::Pool;
use crate::{Mat, Real};
use ndarray::ArrayView2;
use std::sync::Arc;

/// A handle to a node on a [`Tape`]: a small `Copy` index, valid until the tape is cleared.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Var(pub(crate) u32);

impl Var {
    /// The node's position on the tape (creation order).
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// One entry of the Wengert list.
#[derive(Debug)]
pub(crate) struct Node {
    /// The forward value (standard layout, rows = samples).
    pub(crate) value: Mat,
    /// How the node was made; [`Op::Leaf`] when no gradient flows through it.
    pub(crate) op: Op,
    /// The op's name for reports and error messages (kept even when `op` is a leaf).
    pub(crate) kind: &'static str,
    /// Whether a gradient must be computed for this node.
    pub(crate) requires_grad: bool,
    /// Keep this node's gradient after backward (leaves that require grad always keep it).
    pub(crate) retain: bool,
    /// An optional human name (parameter names, `q_tot`, ...).
    pub(crate) name: Option<Arc<str>>,
    /// Set by [`Tape::release_value`]: the value's shape, kept for the gradient buffer
    /// after the value itself went back to the pool.
    pub(crate) released: Option<(usize, usize)>,
}

impl Node {
    /// The shape of this node's gradient: its value's, or the released value's.
    pub(crate) fn grad_dim(&self) -> (usize, usize) {
        self.released.unwrap_or_else(|| self.value.dim())
    }
}

/// A reverse-mode autodiff tape over 2-D matrices.
///
/// Build the forward pass by calling op methods (`matmul`, `relu`, ...) which return
/// [`Var`] handles; call [`Tape::backward`] on a 1 × 1 loss; read gradients with
/// [`Tape::grad`] or [`Tape::grad_by_name`]; [`Tape::clear`] before the next step.
#[derive(Debug)]
pub struct Tape {
    pub(crate) nodes: Vec<Node>,
    pub(crate) grads: Vec<Option<Mat>>,
    pub(crate) pool: Pool,
    pub(crate) grad_enabled: bool,
    /// Whether products with a sparse constant input run on its nonzeros (`ops/sparse.rs`).
    pub(crate) sparse_inputs: bool,
    /// The nonzeros of constant inputs already scanned this step (`None`: too dense).
    pub(crate) sparse_cache: Vec<(Var, Option<std::sync::Arc<crate::ops::sparse::SparseRows>>)>,
    pub(crate) anomaly: bool,
}

impl Default for Tape {
    fn default() -> Self {
        Self::new()
    }
}

impl Tape {
    /// An empty tape with gradients enabled and anomaly checks off.
    pub fn new() -> Self {
        Tape {
            nodes: Vec::new(),
            grads: Vec::new(),
            pool: Pool::default(),
            grad_enabled: true,
            sparse_inputs: true,
            sparse_cache: Vec::new(),
            anomaly: false,
        }
    }

    /// Number of nodes recorded.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether no node has been recorded since the last [`Tape::clear`].
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Forgets every node and gradient, keeping their storage for the next step.
    ///
    /// All [`Var`] handles become invalid. The settings (grad mode, anomaly mode) stay.
    /// Clearing an empty tape does nothing: in particular it does not age the pool, whose
    /// buffers would otherwise be dropped by a second `clear` in a row (one step's worth of
    /// storage freed and faulted in again at the next step).
    pub fn clear(&mut self) {
        if self.nodes.is_empty() && self.grads.is_empty() {
            return;
        }
        for node in self.nodes.drain(..) {
            self.pool.give(node.value);
            node.op.recycle_saved(&mut self.pool);
        }
        for g in self.grads.drain(..).flatten() {
            self.pool.give(g);
        }
        self.sparse_cache.clear();
        self.pool.next_generation();
    }

    // ---------------------------------------------------------------- modes

    /// Enables or disables gradient recording; returns the previous setting.
    ///
    /// With gradients disabled every op stores only its value (no parents, no saved state),
    /// which is what acting and target computations want.
    pub fn set_grad_enabled(&mut self, enabled: bool) -> bool {
        std::mem::replace(&mut self.grad_enabled, enabled)
    }

    /// Whether ops currently record backward state.
    pub fn grad_enabled(&self) -> bool {
        self.grad_enabled
    }

    /// Runs `f` with gradient recording disabled, then restores the previous mode.
    pub fn no_grad<R>(&mut self, f: impl FnOnce(&mut Tape) -> R) -> R {
        let prev = self.set_grad_enabled(false);
        let out = f(self);
        self.set_grad_enabled(prev);
        out
    }

    /// Frees the values of the nodes recorded since `mark` (a [`Tape::len`] taken earlier)
    /// that carry no gradient, except those in `keep`: their storage goes back to the pool,
    /// where the rest of the step reuses it.
    ///
    /// This is how a network evaluated without gradients (a target network's unroll over
    /// every step of a batch) keeps only its outputs: its intermediate values (gates,
    /// hidden layers, the stacked input products) are needed by no backward pass and would
    /// otherwise stay on the tape until [`Tape::clear`]. A released node reads as an empty
    /// `0 × 0` value of kind `released`, so an op that still uses one fails its shape check
    /// loudly instead of computing with stale numbers. Nodes that require a gradient are
    /// never released (their values may be read by backward rules).
    pub fn release_since(&mut self, mark: usize, keep: &[Var]) {
        let mut kept = vec![false; self.nodes.len().saturating_sub(mark)];
        for v in keep {
            if let Some(k) = v.index().checked_sub(mark) {
                kept[k] = true;
            }
        }
        for (k, node) in self.nodes.iter_mut().enumerate().skip(mark) {
            if kept[k - mark] || node.requires_grad || node.value.is_empty() {
                continue;
            }
            let value = std::mem::replace(&mut node.value, Mat::zeros((0, 0)));
            self.pool.give(value);
            node.kind = "released";
        }
    }

    /// Frees the value of `v`, which may require a gradient, keeping the node: its
    /// gradient still flows (shaped like the freed value) and its op's backward rule still
    /// runs. For values that no backward rule reads: the output of a product, a slice or a
    /// concatenation, whose consumers have all been recorded and read only its gradient.
    /// The GRU's stacked input products `x·W_ihᵀ` of an unroll are the example
    /// (`ovi_mixers::RnnAgent::unroll`): the gates read them once forward, and their
    /// backward rule needs only the gates it saved.
    ///
    /// Misuse fails loudly, never silently: a backward rule that reads a released value
    /// panics naming the node, and a later forward op sees an empty `0 × 0` value (kind
    /// `released`) and fails its shape check, as after [`Tape::release_since`].
    ///
    /// # Panics
    /// If `v`'s own backward rule reads its output (elementwise, softmax and custom ops):
    /// releasing it would break the gradient.
    pub fn release_value(&mut self, v: Var) {
        let node = &self.nodes[v.index()];
        if node.released.is_some() || node.value.is_empty() {
            return;
        }
        if !node.op.backward_ignores_output() {
            panic!(
                "ovi-tape: release_value of {}: the backward rule of `{}` reads its output",
                self.describe(v),
                node.kind
            );
        }
        let node = &mut self.nodes[v.index()];
        node.released = Some(node.value.dim());
        node.kind = "released";
        let value = std::mem::replace(&mut node.value, Mat::zeros((0, 0)));
        self.pool.give(value);
    }

    /// Turns anomaly mode on or off: when on, the first non-finite value produced by an op,
    /// or non-finite gradient produced by a backward rule, panics naming the op and node.
    pub fn set_anomaly_mode(&mut self, on: bool) {
        self.anomaly = on;
    }

    // ---------------------------------------------------------------- leaves

    /// A constant leaf: no gradient is ever computed for it.
    pub fn constant(&mut self, value: Mat) -> Var {
        let value = standard(value);
        self.push_leaf(value, "constant", false)
    }

    /// A constant leaf copied from a view (into recycled storage).
    pub fn constant_view(&mut self, value: ArrayView2<'_, Real>) -> Var {
        let value = self.pool.copy_of(value);
        self.push_leaf(value, "constant", false)
    }

    /// A 1 × 1 constant.
    pub fn scalar(&mut self, x: Real) -> Var {
        let mut m = self.pool.zeros(1, 1);
        m[[0, 0]] = x;
        self.push_leaf(m, "constant", false)
    }

    /// A leaf whose gradient is computed and kept (an input you want to differentiate by).
    /// In no-grad mode it is a constant.
    pub fn variable(&mut self, value: Mat) -> Var {
        let value = standard(value);
        let rg = self.grad_enabled;
        self.push_leaf(value, "variable", rg)
    }

    /// A named parameter leaf, copied from `value` (the parameter store keeps the original).
    /// Its gradient is kept after backward and readable by handle or by `name`.
    pub fn param(&mut self, name: impl Into<Arc<str>>, value: ArrayView2<'_, Real>) -> Var {
        let value = self.pool.copy_of(value);
        let rg = self.grad_enabled;
        let v = self.push_leaf(value, "param", rg);
        self.nodes[v.index()].name = Some(name.into());
        v
    }

    fn push_leaf(&mut self, value: Mat, kind: &'static str, requires_grad: bool) -> Var {
        self.check_finite(&value, kind);
        self.nodes.push(Node {
            value,
            op: Op::Leaf,
            kind,
            requires_grad,
            retain: requires_grad,
            name: None,
            released: None,
        });
        self.grads.push(None);
        Var((self.nodes.len() - 1) as u32)
    }

    /// Appends the result of an op. `op` is dropped (stored as a leaf) when no input
    /// requires a gradient or recording is disabled.
    pub(crate) fn push(&mut self, value: Mat, op: Op, kind: &'static str) -> Var {
        let requires_grad =
            self.grad_enabled && op.any_parent(|p| self.nodes[p.index()].requires_grad);
        let op = if requires_grad {
            op
        } else {
            op.recycle_saved(&mut self.pool);
            Op::Leaf
        };
        self.push_node(value, op, kind, requires_grad)
    }

    /// Appends a node whose op and gradient requirement are already decided.
    pub(crate) fn push_node(
        &mut self,
        value: Mat,
        op: Op,
        kind: &'static str,
        requires_grad: bool,
    ) -> Var {
        self.check_finite(&value, kind);
        self.nodes.push(Node {
            value,
            op,
            kind,
            requires_grad,
            retain: false,
            name: None,
            released: None,
        });
        self.grads.push(None);
        Var((self.nodes.len() - 1) as u32)
    }

    /// Whether a gradient will flow into `v` (so an op may skip building saved state).
    pub fn tracks(&self, v: Var) -> bool {
        self.grad_enabled && self.nodes[v.index()].requires_grad
    }

    fn check_finite(&self, value: &Mat, kind: &'static str) {
        if self.anomaly && !value.iter().all(|x| x.is_finite()) {
            panic!(
                "ovi-tape anomaly: op `{kind}` produced a non-finite value at node #{} (shape {:?})",
                self.nodes.len(),
                value.dim()
            );
        }
    }

    // ---------------------------------------------------------------- inspection

    /// The forward value of a node.
    pub fn value(&self, v: Var) -> &Mat {
        &self.node(v).value
    }

    /// The value of a 1 × 1 node as a number.
    pub fn scalar_value(&self, v: Var) -> Real {
        let m = self.value(v);
        assert!(
            m.dim() == (1, 1),
            "ovi-tape: scalar_value of {} which is {:?}",
            self.describe(v),
            m.dim()
        );
        m[[0, 0]]
    }

    /// `(rows, cols)` of a node.
    pub fn shape(&self, v: Var) -> (usize, usize) {
        self.node(v).value.dim()
    }

    /// Names a node (for reports, error messages and [`Tape::grad_by_name`]); returns it.
    pub fn name(&mut self, v: Var, name: impl Into<Arc<str>>) -> Var {
        self.nodes[v.index()].name = Some(name.into());
        v
    }

    /// The name of a node, if it has one.
    pub fn name_of(&self, v: Var) -> Option<&str> {
        self.node(v).name.as_deref()
    }

    /// The most recent node named `name`.
    pub fn find(&self, name: &str) -> Option<Var> {
        self.nodes
            .iter()
            .rposition(|n| n.name.as_deref() == Some(name))
            .map(|i| Var(i as u32))
    }

    /// Asks backward to keep this intermediate node's gradient so it can be read afterwards.
    pub fn retain_grad(&mut self, v: Var) -> Var {
        self.nodes[v.index()].retain = true;
        v
    }

    /// The gradient of the last backward's loss with respect to `v`, if it was kept
    /// (parameters, variables and retained nodes) and reached by the loss.
    pub fn grad(&self, v: Var) -> Option<&Mat> {
        self.grads.get(v.index()).and_then(Option::as_ref)
    }

    /// The gradient of the most recent node named `name` (see [`Tape::grad`]).
    pub fn grad_by_name(&self, name: &str) -> Option<&Mat> {
        self.find(name).and_then(|v| self.grad(v))
    }

    /// Every named parameter leaf with its gradient (zero-shaped entries are skipped).
    pub fn param_grads(&self) -> impl Iterator<Item = (&str, &Mat)> + '_ {
        self.nodes.iter().zip(&self.grads).filter_map(|(n, g)| {
            match (n.kind, n.name.as_deref(), g.as_ref()) {
                ("param", Some(name), Some(g)) => Some((name, g)),
                _ => None,
            }
        })
    }

    /// The op name of a node (`"matmul"`, `"relu"`, `"param"`, ...).
    pub fn op_name(&self, v: Var) -> &'static str {
        self.node(v).kind
    }

    pub(crate) fn node(&self, v: Var) -> &Node {
        self.nodes.get(v.index()).unwrap_or_else(|| {
            panic!(
                "ovi-tape: node #{} does not exist (the tape has {} nodes; was it cleared?)",
                v.index(),
                self.nodes.len()
            )
        })
    }

    /// `node #3 'fc1.weight' (param, 64×97)` for error messages.
    pub fn describe(&self, v: Var) -> String {
        let n = self.node(v);
        let (r, c) = n.value.dim();
        match &n.name {
            Some(name) => format!("node #{} '{}' ({}, {}×{})", v.0, name, n.kind, r, c),
            None => format!("node #{} ({}, {}×{})", v.0, n.kind, r, c),
        }
    }

    /// A zero matrix from the tape's recycled storage (for ops defined outside this crate;
    /// see [`Tape::custom`]).
    pub fn zeros(&mut self, rows: usize, cols: usize) -> Mat {
        self.pool.zeros(rows, cols)
    }
}

/// Values on the tape are always in standard (row-major, contiguous) layout, which lets
/// every kernel work on plain slices.
pub(crate) fn standard(m: Mat) -> Mat {
    if m.is_standard_layout() {
        m
    } else {
        m.as_standard_layout().into_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A step's storage survives the `clear` that ends it and a second `clear` before the
    /// next step (the training driver clears at both ends), and is dropped only after a
    /// whole step that did not use it.
    #[test]
    fn a_second_clear_keeps_the_pool() {
        let mut t = Tape::new();
        let len = 300 * 200;
        let x = t.constant(Mat::zeros((300, 200)));
        let _ = t.scale(x, 2.0);
        t.clear();
        assert_eq!(t.pool.free_count(len), 2, "both buffers returned");
        t.clear();
        assert_eq!(
            t.pool.free_count(len),
            2,
            "an empty clear must not age the pool"
        );
        let _ = t.constant(Mat::zeros((1, 1)));
        t.clear();
        assert_eq!(
            t.pool.free_count(len),
            0,
            "unused through a whole step: dropped"
        );
    }

    /// `release_since` frees exactly the no-grad values recorded after the mark that are
    /// not kept, and the step's result is unchanged.
    #[test]
    fn release_since_frees_intermediates_and_keeps_outputs_and_gradients() {
        let run = |release: bool| {
            let mut t = Tape::new();
            let w = t.variable(Mat::from_elem((4, 3), 0.5));
            let x = t.constant(Mat::from_elem((5, 4), 1.0));
            let before = t.len();
            let (kept, mid) = t.no_grad(|t| {
                let h = t.matmul(x, w);
                let h2 = t.relu(h);
                let out = t.scale(h2, 3.0);
                (out, h)
            });
            if release {
                t.release_since(before, &[kept]);
                assert_eq!(t.value(mid).dim(), (0, 0), "an intermediate is freed");
                assert_eq!(
                    t.pool.free_count(5 * 3),
                    2,
                    "h and relu(h) went to the pool"
                );
                assert_eq!(t.value(x).dim(), (5, 4), "before the mark: untouched");
            }
            // The online part after the scope, with a gradient.
            let y = t.matmul(x, w);
            let c = t.constant(t.value(kept).clone());
            let d = t.sub(y, c);
            let d2 = t.square(d);
            let loss = t.sum(d2);
            t.backward(loss);
            (t.value(loss)[[0, 0]], t.grad(w).unwrap().clone())
        };
        assert_eq!(run(true), run(false));
        // Nodes that need a gradient are never released.
        let mut t = Tape::new();
        let mark = t.len();
        let w = t.variable(Mat::from_elem((2, 2), 1.0));
        let y = t.relu(w);
        t.release_since(mark, &[]);
        assert_eq!(t.value(w).dim(), (2, 2));
        assert_eq!(t.value(y).dim(), (2, 2));
    }
}

//! The named parameter store and its binding to a tape.
//!
//! Parameters live outside the tape, under PyTorch `state_dict` names and in PyTorch
//! shapes (a Linear's weight is `[out, in]`). Biases, 1-D `[out]` in PyTorch, are kept as
//! `1 × out` rows so they broadcast over samples; checkpoints write them back as 1-D.
//! Each step, [`ParamStore::bind`] enters every parameter into the tape as a named leaf;
//! after backward, [`ParamStore::grads`] reads the gradients back in store order.

use ndarray::Array2;
use ovi_tape::{Mat, Real, Tape, Var};
use std::collections::HashMap;
use std::sync::Arc;

/// A handle to one parameter of a [`ParamStore`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParamId(pub(crate) usize);

impl ParamId {
    /// The parameter's position in its store (registration order).
    pub fn index(self) -> usize {
        self.0
    }
}

/// One parameter: name, PyTorch shape, value.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    /// The PyTorch `state_dict` name (`mixer.hyper_w_1.0.weight`).
    pub name: Arc<str>,
    /// The PyTorch shape: `[out, in]` for weights, `[out]` for biases.
    pub shape: Vec<usize>,
    /// The value as a matrix (1-D tensors as a single row).
    pub value: Mat,
}

/// An ordered collection of named parameters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParamStore {
    params: Vec<Param>,
    index: HashMap<Arc<str>, usize>,
}

impl ParamStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers a parameter. `shape` is the PyTorch shape (1-D or 2-D) and must hold as
    /// many numbers as `value`. Panics on a duplicate name (a programming error).
    pub fn add(&mut self, name: &str, shape: &[usize], value: Mat) -> ParamId {
        assert!(
            !self.index.contains_key(name),
            "ovi-nn: parameter `{name}` registered twice"
        );
        assert!(
            matches!(shape.len(), 1 | 2) && shape.iter().product::<usize>() == value.len(),
            "ovi-nn: parameter `{name}`: shape {shape:?} does not match a {:?} value",
            value.dim()
        );
        let name: Arc<str> = name.into();
        let id = self.params.len();
        self.index.insert(name.clone(), id);
        self.params.push(Param {
            name,
            shape: shape.to_vec(),
            value,
        });
        ParamId(id)
    }

    /// Number of parameter tensors.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// Whether the store holds no parameter.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// Total number of scalars over all parameters.
    pub fn num_scalars(&self) -> usize {
        self.params.iter().map(|p| p.value.len()).sum()
    }

    /// The parameter with this handle.
    pub fn param(&self, id: ParamId) -> &Param {
        &self.params[id.0]
    }

    /// The value of a parameter.
    pub fn value(&self, id: ParamId) -> &Mat {
        &self.params[id.0].value
    }

    /// The value of a parameter, mutably (shape must be kept).
    pub fn value_mut(&mut self, id: ParamId) -> &mut Mat {
        &mut self.params[id.0].value
    }

    /// The handle of the parameter named `name`.
    pub fn id(&self, name: &str) -> Option<ParamId> {
        self.index.get(name).copied().map(ParamId)
    }

    /// Every parameter in registration order.
    pub fn iter(&self) -> impl Iterator<Item = (ParamId, &Param)> + '_ {
        self.params.iter().enumerate().map(|(i, p)| (ParamId(i), p))
    }

    /// Every parameter's value, mutably, in registration order.
    pub fn values_mut(&mut self) -> impl Iterator<Item = &mut Mat> + '_ {
        self.params.iter_mut().map(|p| &mut p.value)
    }

    /// Enters every parameter into `tape` as a named leaf (a constant in no-grad mode) and
    /// returns the handles, indexed by [`ParamId`].
    pub fn bind(&self, tape: &mut Tape) -> Bound {
        let vars = self
            .params
            .iter()
            .map(|p| tape.param(p.name.clone(), p.value.view()))
            .collect();
        Bound { vars }
    }

    /// The gradients of the last backward with respect to every parameter, in store order
    /// (zeros where the loss did not reach a parameter).
    pub fn grads(&self, tape: &Tape, bound: &Bound) -> Grads {
        let g = self
            .params
            .iter()
            .zip(&bound.vars)
            .map(|(p, &v)| {
                tape.grad(v)
                    .cloned()
                    .unwrap_or_else(|| Array2::zeros(p.value.dim()))
            })
            .collect();
        Grads(g)
    }

    /// Copies every value from `other`, which must have the same names and shapes
    /// (the hard target-network update).
    pub fn copy_from(&mut self, other: &ParamStore) {
        self.assert_same_layout(other);
        for (p, q) in self.params.iter_mut().zip(&other.params) {
            p.value.assign(&q.value);
        }
    }

    /// `θ ← (1 − τ)·θ + τ·θ_other` (the soft, Polyak target update).
    pub fn soft_update_from(&mut self, other: &ParamStore, tau: Real) {
        self.assert_same_layout(other);
        for (p, q) in self.params.iter_mut().zip(&other.params) {
            p.value
                .zip_mut_with(&q.value, |a, &b| *a = (1.0 - tau) * *a + tau * b);
        }
    }

    fn assert_same_layout(&self, other: &ParamStore) {
        assert!(
            self.params.len() == other.params.len()
                && self
                    .params
                    .iter()
                    .zip(&other.params)
                    .all(|(p, q)| p.name == q.name && p.shape == q.shape),
            "ovi-nn: target update between stores of different layout"
        );
    }
}

/// The tape handles of a bound [`ParamStore`], indexed by [`ParamId`].
#[derive(Clone, Debug)]
pub struct Bound {
    vars: Vec<Var>,
}

impl Bound {
    /// The tape node of a parameter.
    #[inline]
    pub fn var(&self, id: ParamId) -> Var {
        self.vars[id.0]
    }

    /// A binding from nodes you made yourself, one per parameter in store order.
    ///
    /// This lets a layer's parameters be any tape node, not just a leaf from
    /// [`ParamStore::bind`]: in a gradient check they are the checked variables, so the
    /// layer's forward is differentiated with respect to its weights.
    ///
    /// ```
    /// use ovi_nn::{init, Bound, Linear, ParamStore};
    /// use ovi_tape::{gradcheck, Mat};
    /// let mut store = ParamStore::new();
    /// let fc = Linear::new(&mut store, "fc", 3, 2, true, &mut init::rng(0));
    /// let x = Mat::from_elem((4, 3), 0.5);
    /// let mut inputs = vec![x];
    /// inputs.extend(store.iter().map(|(_, p)| p.value.clone()));
    /// gradcheck(&inputs, |t, v| fc.forward(t, &Bound::from_vars(v[1..].to_vec()), v[0]))
    ///     .assert_passed();
    /// ```
    pub fn from_vars(vars: Vec<Var>) -> Self {
        Bound { vars }
    }

    /// The nodes, indexed by [`ParamId`].
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }
}

/// One gradient per parameter, in store order.
#[derive(Clone, Debug, PartialEq)]
pub struct Grads(pub Vec<Mat>);

impl Grads {
    /// The gradient of one parameter.
    pub fn get(&self, id: ParamId) -> &Mat {
        &self.0[id.0]
    }

    /// Zero gradients shaped like every parameter of `store`.
    pub fn zeros_like(store: &ParamStore) -> Self {
        Grads(
            store
                .params
                .iter()
                .map(|p| Mat::zeros(p.value.dim()))
                .collect(),
        )
    }

    /// Number of gradient tensors.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there is no gradient tensor.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The gradient of one parameter, mutably.
    pub fn get_mut(&mut self, id: ParamId) -> &mut Mat {
        &mut self.0[id.0]
    }

    /// The global L2 norm `‖g‖ = √(Σ g²)` over all parameters.
    pub fn global_norm(&self) -> Real {
        self.0
            .iter()
            .flat_map(|g| g.iter())
            .map(|x| x * x)
            .sum::<Real>()
            .sqrt()
    }
}

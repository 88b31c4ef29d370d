//! Adam exactly as `torch.optim.Adam` (no AMSGrad, no weight decay).

use super::{check_layout, zeros_like};
use crate::store::{Grads, ParamStore};
use ndarray::Zip;
use ovi_tape::{Mat, Real};

/// Adam with PyTorch's defaults and bias correction:
///
/// ```text
/// t ← t + 1
/// m ← m + (1 − β₁)·(g − m)            (= β₁m + (1 − β₁)g, PyTorch's lerp)
/// v ← β₂·v + (1 − β₂)·g²
/// θ ← θ − (lr / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε)
/// ```
///
/// which is `θ − lr·m̂/(√v̂ + ε)` with `m̂ = m/(1 − β₁ᵗ)`, `v̂ = v/(1 − β₂ᵗ)`, computed the way
/// PyTorch groups it: the bias corrections and the step size in `f64` (Python floats),
/// the tensor arithmetic in [`Real`].
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// The learning rate (PyTorch default 1e-3).
    pub lr: f64,
    /// β₁, the decay of the first moment (0.9).
    pub beta1: f64,
    /// β₂, the decay of the second moment (0.999).
    pub beta2: f64,
    /// ε, added to √v̂ (1e-8).
    pub eps: f64,
    pub(super) exp_avg: Vec<Mat>,
    pub(super) exp_avg_sq: Vec<Mat>,
    pub(super) steps: u64,
}

impl Default for Adam {
    /// PyTorch's defaults: lr 1e-3, β = (0.9, 0.999), ε = 1e-8.
    fn default() -> Self {
        Adam::new(1e-3, 0.9, 0.999, 1e-8)
    }
}

impl Adam {
    /// An optimiser with no state yet (`m = v = 0` are allocated at the first step).
    pub fn new(lr: f64, beta1: f64, beta2: f64, eps: f64) -> Self {
        Adam {
            lr,
            beta1,
            beta2,
            eps,
            exp_avg: Vec::new(),
            exp_avg_sq: Vec::new(),
            steps: 0,
        }
    }

    /// One update of every parameter of `store` by its gradient in `grads` (store order).
    ///
    /// Panics if `grads` does not match the store, or the store the optimiser's state
    /// (a programming error).
    pub fn step(&mut self, store: &mut ParamStore, grads: &Grads) {
        check_layout("Adam", store, grads, &self.exp_avg);
        if self.exp_avg.is_empty() {
            self.exp_avg = zeros_like(store);
            self.exp_avg_sq = zeros_like(store);
        }
        self.steps += 1;
        let t = self.steps as f64;
        let bias_correction1 = 1.0 - self.beta1.powf(t);
        let bias_correction2 = 1.0 - self.beta2.powf(t);
        let neg_step_size = -(self.lr / bias_correction1) as Real;
        let bc2_sqrt = bias_correction2.powf(0.5) as Real;
        let w1 = (1.0 - self.beta1) as Real;
        let beta2 = self.beta2 as Real;
        let c2 = (1.0 - self.beta2) as Real;
        let eps = self.eps as Real;
        let state = self.exp_avg.iter_mut().zip(&mut self.exp_avg_sq);
        for ((theta, g), (m, v)) in store.values_mut().zip(&grads.0).zip(state) {
            Zip::from(theta)
                .and(g)
                .and(m)
                .and(v)
                .for_each(|p, &g, m, v| {
                    *m += w1 * (g - *m);
                    *v = *v * beta2 + c2 * g * g;
                    let denom = v.sqrt() / bc2_sqrt + eps;
                    *p += neg_step_size * *m / denom;
                });
        }
    }

    /// Steps taken so far (`t`).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The first moments `m`, one per parameter in store order (empty before the first
    /// step).
    pub fn exp_avg(&self) -> &[Mat] {
        &self.exp_avg
    }

    /// The second moments `v`, one per parameter in store order (empty before the first
    /// step).
    pub fn exp_avg_sq(&self) -> &[Mat] {
        &self.exp_avg_sq
    }
}

//! RMSprop exactly as `torch.optim.RMSprop` (no momentum, not centred, no weight decay).

use super::{check_layout, zeros_like};
use crate::store::{Grads, ParamStore};
use ndarray::Zip;
use ovi_tape::{Mat, Real};

/// RMSprop, PyTorch's rule with pymarl's settings as the default:
///
/// ```text
/// v ← α·v + (1 − α)·g²          (v₀ = 0)
/// θ ← θ − lr · g / (√v + ε)     (ε outside the square root)
/// ```
///
/// The hyper-parameters are `f64`, like the Python floats PyTorch receives; each is rounded
/// to [`Real`] where it meets a tensor, and `1 − α` is formed in `f64` first, as PyTorch
/// does. The element-wise operations are in PyTorch's order (`v·α + ((1−α)·g)·g`, then
/// `θ + ((−lr)·g)/(√v + ε)`).
#[derive(Clone, Debug, PartialEq)]
pub struct RmsProp {
    /// The learning rate (pymarl: 5e-4).
    pub lr: f64,
    /// The smoothing constant α (0.99).
    pub alpha: f64,
    /// ε, added to √v (pymarl: 1e-5; PyTorch's own default is 1e-8).
    pub eps: f64,
    pub(super) square_avg: Vec<Mat>,
    pub(super) steps: u64,
}

impl Default for RmsProp {
    /// pymarl's settings: lr 5e-4, α 0.99, ε 1e-5.
    fn default() -> Self {
        RmsProp::new(5e-4, 0.99, 1e-5)
    }
}

impl RmsProp {
    /// An optimiser with no state yet (`v = 0` is allocated at the first step).
    pub fn new(lr: f64, alpha: f64, eps: f64) -> Self {
        RmsProp {
            lr,
            alpha,
            eps,
            square_avg: Vec::new(),
            steps: 0,
        }
    }

    /// One update of every parameter of `store` by its gradient in `grads` (store order).
    ///
    /// Panics if `grads` does not match the store, or the store the optimiser's state
    /// (a programming error).
    ///
    /// ```
    /// use ovi_nn::{optim::RmsProp, Grads, ParamStore};
    /// use ovi_tape::Mat;
    /// let mut store = ParamStore::new();
    /// store.add("w", &[1, 1], Mat::from_elem((1, 1), 1.0));
    /// let mut opt = RmsProp::default();
    /// opt.step(&mut store, &Grads(vec![Mat::from_elem((1, 1), 0.5)]));
    /// // v = 0.01·0.25, θ = 1 − 5e-4·0.5/(√v + 1e-5)
    /// let v: f64 = 0.01 * 0.25;
    /// let want = 1.0 - 5e-4 * 0.5 / (v.sqrt() + 1e-5);
    /// assert!((store.value(store.id("w").unwrap())[[0, 0]] as f64 - want).abs() < 1e-6);
    /// ```
    pub fn step(&mut self, store: &mut ParamStore, grads: &Grads) {
        check_layout("RMSprop", store, grads, &self.square_avg);
        if self.square_avg.is_empty() {
            self.square_avg = zeros_like(store);
        }
        let alpha = self.alpha as Real;
        let one_minus_alpha = (1.0 - self.alpha) as Real;
        let neg_lr = -self.lr as Real;
        let eps = self.eps as Real;
        for ((theta, g), v) in store.values_mut().zip(&grads.0).zip(&mut self.square_avg) {
            Zip::from(theta).and(g).and(v).for_each(|p, &g, v| {
                *v = *v * alpha + one_minus_alpha * g * g;
                let avg = v.sqrt() + eps;
                *p += neg_lr * g / avg;
            });
        }
        self.steps += 1;
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The running averages `v` of g², one per parameter in store order (empty before
    /// the first step).
    pub fn square_avg(&self) -> &[Mat] {
        &self.square_avg
    }
}

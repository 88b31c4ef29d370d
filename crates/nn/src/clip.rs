//! Gradient clipping by global norm, PyTorch's `clip_grad_norm_`.

use crate::store::Grads;
use ovi_tape::Real;

/// Rescales all gradients together so that their global L2 norm is at most about
/// `max_norm`, and returns the norm **before** clipping (the number to log).
///
/// PyTorch's rule, with its `1e-6` guard against division by zero:
///
/// ```text
/// ‖g‖ = √(Σ over every parameter and entry of g²)
/// g  ← g · min(1, max_norm / (‖g‖ + 1e-6))
/// ```
///
/// Because of the guard, a norm exactly at `max_norm` is still scaled, by
/// `max_norm/(max_norm + 1e-6)`; a norm below it is left bit-for-bit alone. Unlike PyTorch,
/// which would fill every gradient with NaN, a non-finite norm leaves the gradients
/// untouched: check the returned value with `is_finite()` and skip the step.
///
/// ```
/// use ovi_nn::{clip_grad_norm, Grads};
/// use ovi_tape::Mat;
/// let mut g = Grads(vec![Mat::from_shape_vec((1, 2), vec![30.0, 40.0]).unwrap()]);
/// let norm = clip_grad_norm(&mut g, 10.0);
/// assert_eq!(norm, 50.0);
/// assert!((g.global_norm() - 10.0).abs() < 1e-4);
/// ```
#[must_use = "the pre-clip norm is what training logs"]
pub fn clip_grad_norm(grads: &mut Grads, max_norm: Real) -> Real {
    let norm = grads.global_norm();
    let coef = max_norm / (norm + 1e-6);
    if norm.is_finite() && coef < 1.0 {
        for g in &mut grads.0 {
            g.mapv_inplace(|x| x * coef);
        }
    }
    norm
}

//! Per-sample weights of the TD regression, written once: the weight that CW-QMIX calls
//! `w` and OVI's global instructive constraint calls ω (Eq. 8) is the same rule with a
//! different reference joint action, and OW-QMIX's optimistic weight.

use super::heads::Joint;
use super::targets::masked_mean;
use super::unroll::{taken_equals, Unrolled};
use crate::batch::Batch;
use crate::config::OmegaRule;
use ovi_nn::ParamStore;
use ovi_tape::{Mat, Real, Tape, Var};

/// The weight of every sample `(t, b)` against a reference joint action `â` (CW-QMIX: the
/// online greedy one; OVI, Eq. 8: the instructors' suggestion): 1 where the taken joint
/// action is `â` or where the target beats the target joint value of `â`,
/// `y > Q_jt^−(s, â)`, and `low` (CW-QMIX's α, OVI's λ) elsewhere. `rule` can keep one
/// clause only (an ablation of Eq. 8; CW-QMIX always uses both).
#[allow(clippy::too_many_arguments)]
pub fn reference_weight(
    tape: &mut Tape,
    target: &ParamStore,
    joint: &Joint,
    batch: &Batch,
    u: &Unrolled,
    reference: &[Vec<usize>],
    y: &Mat,
    low: Real,
    rule: OmegaRule,
) -> Mat {
    let q_ref = joint.target_at(tape, target, batch, u, reference);
    let same = taken_equals(&batch.actions, reference, u.b, u.n);
    Mat::from_shape_fn(y.dim(), |(r, _)| {
        if rule.full(same[r], y[[r, 0]] > q_ref[[r, 0]]) {
            1.0
        } else {
            low
        }
    })
}

/// OW-QMIX's weight: 1 where `Q_tot` under-estimates the target, `alpha` elsewhere.
pub fn underestimate_weight(q_tot: &Mat, y: &Mat, alpha: Real) -> Mat {
    Mat::from_shape_fn(y.dim(), |(r, _)| {
        if q_tot[[r, 0]] < y[[r, 0]] {
            1.0
        } else {
            alpha
        }
    })
}

/// `Σ mask·w·td² / Σ mask`, the weight a constant.
pub fn weighted_mean(tape: &mut Tape, td2: Var, w: Mat, u: &Unrolled) -> Var {
    let wc = tape.constant(w);
    let weighted = tape.mul(td2, wc);
    masked_mean(tape, weighted, u.mask, u.mask_sum)
}

/// Fraction of `batch`'s real steps whose weight is 1 (a diagnostic; a shard's count over
/// the whole batch's real steps).
pub fn weight_one_fraction(w: &Mat, batch: &Batch) -> f64 {
    let (mut ones, mut total) = (0.0, 0.0);
    for (&w, &m) in w.iter().zip(batch.mask.iter()) {
        if m > 0.0 {
            total += 1.0;
            if w == 1.0 {
                ones += 1.0;
            }
        }
    }
    if let Some(whole) = batch.whole {
        total = whole.mask_sum as f64;
    }
    if total > 0.0 {
        ones / total
    } else {
        0.0
    }
}

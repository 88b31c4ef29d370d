//! A running count of the floating-point operations done by matrix products, so that a
//! benchmark can say what fraction of the machine's peak an update reaches.
//!
//! Every product of the stack goes through [`gemm`] or [`gemm_bias`] (a counting
//! `general_mat_mul`, or our kernel with its numbers: `crate::dense`) or
//! calls [`count`] itself (the sparse-input kernels, the per-sample `batched_vec_mat`
//! products of the hypernetwork mixers). A product of `m×k` by `k×n` counts `2·m·k·n`; a
//! sparse one counts two per nonzero term it multiplies, so skipped zeros are not counted.
//! The count is per thread and costs one add per product.

use crate::Real;
use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayRef2, LinalgScalar};
use std::cell::Cell;

thread_local! {
    static PRODUCT_FLOPS: Cell<u64> = const { Cell::new(0) };
}

/// Adds `flops` to this thread's count.
#[inline]
pub fn count(flops: u64) {
    PRODUCT_FLOPS.with(|c| c.set(c.get().wrapping_add(flops)));
}

/// The matrix-product flops this thread has done since the last [`reset`].
pub fn product_flops() -> u64 {
    PRODUCT_FLOPS.with(Cell::get)
}

/// Sets this thread's count to zero.
pub fn reset() {
    PRODUCT_FLOPS.with(|c| c.set(0));
}

/// `C = α·A·B + β·C` with the numbers of `ndarray::linalg::general_mat_mul`
/// (matrixmultiply's kernels), counting `2·m·k·n` flops.
///
/// `f32` products with `α = 1` and `β ∈ {0, 1}` run on our own kernel where
/// [`crate::dense::kernel`] chose it; it gives the same bits (`dense.rs`).
#[inline]
#[track_caller]
pub fn gemm<A: LinalgScalar + PartialEq>(
    alpha: A,
    a: &ArrayRef2<A>,
    b: &ArrayRef2<A>,
    beta: A,
    c: &mut ArrayRef2<A>,
) {
    let ((m, k), n) = (a.dim(), b.ncols());
    count(2 * (m * k * n) as u64);
    let shapes_agree = b.nrows() == k && c.dim() == (m, n);
    if shapes_agree && alpha == A::one() && (beta == A::zero() || beta == A::one()) {
        let (sa, sb, sc) = (a.strides(), b.strides(), c.strides());
        let (sa, sb, sc) = ((sa[0], sa[1]), (sb[0], sb[1]), (sc[0], sc[1]));
        if crate::dense::try_own_kernel(
            (m, k, n),
            (a.as_ptr(), sa.0, sa.1),
            (b.as_ptr(), sb.0, sb.1),
            beta == A::one(),
            None,
            (c.as_mut_ptr(), sc.0, sc.1),
        ) {
            return;
        }
    }
    general_mat_mul(alpha, a, b, beta, c);
}

/// `C = A·B + 1·biasᵀ` (or `C = A·B` without a bias): the bits of writing the bias into
/// every row of `C` and then `C = A·B + C` with [`gemm`], which is what this does unless our
/// kernel runs (`crate::dense`), which adds the bias as it stores each output instead.
#[inline]
#[track_caller]
pub fn gemm_bias(
    a: &ArrayRef2<Real>,
    b: &ArrayRef2<Real>,
    bias: Option<&[Real]>,
    c: &mut ArrayRef2<Real>,
) {
    let Some(bias) = bias else {
        return gemm(1.0, a, b, 0.0, c);
    };
    let ((m, k), n) = (a.dim(), b.ncols());
    assert_eq!(
        (b.nrows(), c.dim(), bias.len()),
        (k, (m, n), n),
        "gemm_bias: shapes"
    );
    let (sa, sb) = (a.strides(), b.strides());
    let (rsc, csc) = (c.strides()[0], c.strides()[1]);
    if crate::dense::try_own_kernel(
        (m, k, n),
        (a.as_ptr(), sa[0], sa[1]),
        (b.as_ptr(), sb[0], sb[1]),
        false,
        Some(bias.as_ptr()),
        (c.as_mut_ptr(), rsc, csc),
    ) {
        count(2 * (m * k * n) as u64);
        return;
    }
    // The plain formulation: bias rows, then the product added (β = 1).
    for mut row in c.rows_mut() {
        for (o, &v) in row.iter_mut().zip(bias) {
            *o = v;
        }
    }
    gemm(1.0, a, b, 1.0, c);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mat;

    #[test]
    fn a_product_counts_two_flops_per_multiply_add() {
        let a = Mat::ones((3, 4));
        let b = Mat::ones((4, 5));
        let mut c = Mat::zeros((3, 5));
        reset();
        gemm(1.0, &a, &b, 0.0, &mut c);
        assert_eq!(product_flops(), 2 * 3 * 4 * 5);
        assert_eq!(c[[2, 4]], 4.0);
    }
}

//! A branch-free `exp` that the compiler vectorises, for the fused kernels' sigmoids and
//! tanhs (libm's scalar `expf`/`tanhf` were a quarter of a predator–prey update). Public so
//! that fused kernels in other crates (`ovi_nn::gru_gates`) share it.
//!
//! `eˣ = 2ᵏ·eʳ` with `k = round(x / ln 2)` and `r = x − k·ln 2 ∈ [−ln2/2, ln2/2]`; `eʳ` is a
//! degree-7 Taylor polynomial (error below 3e-8 relative on that interval, under f32's
//! rounding), and `2ᵏ` is built in the exponent bits. Inputs are clamped to `[−87, 88]`,
//! where the f32 result stays finite and normal. In the `f64` build the standard library's
//! functions are used instead, so gradient checks see exact calculus.

use crate::Real;

/// `eˣ`, vectorisable (f32 build) or the standard library's (f64 build).
#[inline(always)]
pub fn exp(x: Real) -> Real {
    #[cfg(not(feature = "f64"))]
    {
        // Round to nearest by adding 1.5·2²³: the sum's low mantissa bits then hold k as an
        // integer, read back with integer arithmetic (no libm call, no saturating float→int
        // conversion, so the loop vectorises).
        const SHIFT: f32 = 12_582_912.0;
        // NaN stays NaN (as in libm and PyTorch): the clamp below would turn it into −87,
        // and a diverged network's sigmoids into numbers. A select, so it vectorises.
        let nan = x.is_nan();
        #[allow(clippy::manual_clamp)] // `clamp` adds a NaN check that stops vectorisation
        let x = x.max(-87.0).min(88.0);
        let shifted = x * std::f32::consts::LOG2_E + SHIFT;
        let k = shifted - SHIFT;
        // Cody–Waite: ln 2 split in a high part exact in f32 and a small remainder.
        let r = x - k * 0.693_145_75 - k * 1.428_606_8e-6;
        let p = 1.0
            + r * (1.0
                + r * (0.5
                    + r * (1.0 / 6.0
                        + r * (1.0 / 24.0
                            + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
        let scale = f32::from_bits(
            shifted
                .to_bits()
                .wrapping_sub(0x4B40_0000)
                .wrapping_add(127)
                << 23,
        );
        if nan {
            f32::NAN
        } else {
            p * scale
        }
    }
    #[cfg(feature = "f64")]
    {
        x.exp()
    }
}

/// `eˣ − 1` (f32: `exp(x) − 1`, absolute error ~1e-7; f64: the standard library's).
#[inline(always)]
pub fn exp_m1(x: Real) -> Real {
    #[cfg(not(feature = "f64"))]
    {
        exp(x) - 1.0
    }
    #[cfg(feature = "f64")]
    {
        x.exp_m1()
    }
}

/// `σ(x) = 1/(1 + e⁻ˣ)`.
#[inline(always)]
pub fn sigmoid(x: Real) -> Real {
    1.0 / (1.0 + exp(-x))
}

/// `tanh(x) = 2σ(2x) − 1` (absolute error ~1e-7 near 0 in f32).
#[inline(always)]
pub fn tanh(x: Real) -> Real {
    #[cfg(not(feature = "f64"))]
    {
        2.0 / (1.0 + exp(-2.0 * x)) - 1.0
    }
    #[cfg(feature = "f64")]
    {
        x.tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_sigmoid_tanh_match_the_standard_library() {
        let mut worst: (Real, Real, Real) = (0.0, 0.0, 0.0);
        for k in -40_000..=40_000 {
            let x = k as Real * 0.002;
            let e_rel = ((exp(x) - x.exp()) / x.exp()).abs();
            let s = (sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs();
            let t = (tanh(x) - x.tanh()).abs();
            worst = (worst.0.max(e_rel), worst.1.max(s), worst.2.max(t));
        }
        assert!(worst.0 < 1e-6, "exp relative error {}", worst.0);
        assert!(worst.1 < 1e-6, "sigmoid error {}", worst.1);
        assert!(worst.2 < 1e-6, "tanh error {}", worst.2);
        assert!(exp(-1000.0).is_finite());
        assert!(sigmoid(-1000.0) >= 0.0 && sigmoid(1000.0) <= 1.0);
        assert!((tanh(50.0) - 1.0).abs() < 1e-6 && (tanh(-50.0) + 1.0).abs() < 1e-6);
    }
}

//! `gradcheck`: the tape's gradients against central finite differences.
//!
//! For a function `f` of some input matrices, the check contracts `f`'s output with a fixed
//! pseudo-random weight matrix `R` (entries in [0.5, 1.5]), so that the scalar tested is
//! `L = Σ R ⊙ f(X)`. Weighting matters: with a plain sum, `softmax` would have a zero
//! gradient and any wrong rule would pass. Each input entry is then perturbed by `±ε`:
//!
//! `∂L/∂x ≈ (L(x + ε) − L(x − ε)) / 2ε`, with error `O(ε²)` from truncation and
//! `O(u·|L|/ε)` from rounding (`u` the unit roundoff).
//!
//! The two are compared with a mixed error `|a − n| / max(1, |a|, |n|)`: absolute near zero,
//! relative for large gradients.
//!
//! Defaults: in the `f64` build `ε = 1e-6` and the tolerance is `1e-6`. In the f32 build the
//! best `ε` is near `u^(1/3) ≈ 5e-3`; we use `ε = 1e-2` and tolerance `3e-2`, enough to catch
//! a wrong rule (typically off by a factor or a sign) but not a subtle one: run the `f64`
//! build (`cargo test --features f64`) for real checks. Keep inputs at least `ε` away from
//! kinks (`abs`, `relu`, `max`, `clamp`), where the function has no derivative.

use crate::{Mat, Real, Tape, Var};

/// Finite-difference step and tolerance of a [`gradcheck`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradcheckOptions {
    /// The step `ε` of the central difference.
    pub eps: Real,
    /// The largest accepted mixed error `|a − n| / max(1, |a|, |n|)`.
    pub tol: Real,
}

impl Default for GradcheckOptions {
    fn default() -> Self {
        if cfg!(feature = "f64") {
            GradcheckOptions {
                eps: 1e-6,
                tol: 1e-6,
            }
        } else {
            GradcheckOptions {
                eps: 1e-2,
                tol: 3e-2,
            }
        }
    }
}

/// The worst disagreement a [`gradcheck`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct GradcheckReport {
    /// The largest mixed error over all checked entries.
    pub max_error: Real,
    /// Where: `(input, row, col)`.
    pub worst_at: (usize, usize, usize),
    /// The tape's gradient there.
    pub analytic: Real,
    /// The finite-difference estimate there.
    pub numeric: Real,
    /// How many entries were checked.
    pub checked: usize,
    /// The tolerance the report is judged by.
    pub tol: Real,
}

impl GradcheckReport {
    /// Whether every entry was within tolerance.
    #[must_use]
    pub fn passed(&self) -> bool {
        self.max_error <= self.tol
    }

    /// Panics with the worst entry unless the check passed.
    pub fn assert_passed(&self) {
        assert!(
            self.passed(),
            "gradcheck failed: input {} entry ({}, {}): tape {:.10e} vs finite difference {:.10e} (error {:.3e} > tol {:.1e}; {} entries checked)",
            self.worst_at.0,
            self.worst_at.1,
            self.worst_at.2,
            self.analytic,
            self.numeric,
            self.max_error,
            self.tol,
            self.checked
        );
    }
}

/// Checks the tape's gradients of `f` at `inputs` with default options; see the module docs.
///
/// `f` receives a fresh tape and one variable per input, and returns a node of any shape.
///
/// ```
/// use ovi_tape::{gradcheck, Mat};
/// let x = Mat::from_shape_vec((2, 3), vec![0.3, -0.7, 1.1, 0.5, 0.2, -1.4]).unwrap();
/// let report = gradcheck(&[x], |t, v| t.tanh(v[0]));
/// report.assert_passed();
/// ```
#[must_use = "a gradcheck report must be asserted"]
pub fn gradcheck(inputs: &[Mat], f: impl Fn(&mut Tape, &[Var]) -> Var) -> GradcheckReport {
    gradcheck_with(inputs, GradcheckOptions::default(), f)
}

/// [`gradcheck`] with an explicit step and tolerance.
#[must_use = "a gradcheck report must be asserted"]
pub fn gradcheck_with(
    inputs: &[Mat],
    opts: GradcheckOptions,
    f: impl Fn(&mut Tape, &[Var]) -> Var,
) -> GradcheckReport {
    // Analytic: one forward and backward on the tape.
    let mut tape = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|x| tape.variable(x.clone())).collect();
    let out = f(&mut tape, &vars);
    let weights = contraction_weights(tape.shape(out));
    let w = tape.constant(weights.clone());
    let weighted = tape.mul(out, w);
    let loss = tape.sum(weighted);
    tape.backward(loss);
    let analytic: Vec<Mat> = vars
        .iter()
        .zip(inputs)
        .map(|(&v, x)| tape.grad(v).cloned().unwrap_or_else(|| Mat::zeros(x.dim())))
        .collect();

    // Numeric: central differences, forward only.
    let eval = |xs: &[Mat]| -> Real {
        let mut t = Tape::new();
        t.set_grad_enabled(false);
        let vs: Vec<Var> = xs.iter().map(|x| t.constant(x.clone())).collect();
        let o = f(&mut t, &vs);
        t.value(o)
            .iter()
            .zip(weights.iter())
            .map(|(a, b)| a * b)
            .sum()
    };
    let mut work: Vec<Mat> = inputs.to_vec();
    let mut report = GradcheckReport {
        max_error: 0.0,
        worst_at: (0, 0, 0),
        analytic: 0.0,
        numeric: 0.0,
        checked: 0,
        tol: opts.tol,
    };
    for (k, a) in analytic.iter().enumerate() {
        let (r, c) = a.dim();
        for i in 0..r {
            for j in 0..c {
                let x0 = work[k][[i, j]];
                work[k][[i, j]] = x0 + opts.eps;
                let up = eval(&work);
                work[k][[i, j]] = x0 - opts.eps;
                let down = eval(&work);
                work[k][[i, j]] = x0;
                let numeric = (up - down) / (2.0 * opts.eps);
                let an = a[[i, j]];
                let scale: Real = an.abs().max(numeric.abs()).max(1.0);
                let err = (an - numeric).abs() / scale;
                report.checked += 1;
                if err > report.max_error || !err.is_finite() {
                    report.max_error = if err.is_finite() { err } else { Real::INFINITY };
                    report.worst_at = (k, i, j);
                    report.analytic = an;
                    report.numeric = numeric;
                }
            }
        }
    }
    report
}

/// Deterministic weights in [0.5, 1.5] (a small linear congruential generator: the check
/// must not depend on a random-number crate or on the run).
fn contraction_weights((r, c): (usize, usize)) -> Mat {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    Mat::from_shape_fn((r, c), |_| {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        0.5 + ((state >> 11) as f64 / (1u64 << 53) as f64) as Real
    })
}

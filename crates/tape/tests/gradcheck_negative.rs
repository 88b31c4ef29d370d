//! Negative controls: `gradcheck` must reject a wrong backward rule. Each wrong rule sits
//! beside its right twin, which must pass, so a check that rejects everything would fail
//! here too.
//!
//! - `detach(x)·x` passed off as `x²` (the forward is right, the gradient is half);
//! - a custom `x²` whose backward forgets the factor 2, or flips the sign;
//! - a custom `X·W` whose VJP uses `W` instead of `Wᵀ` (a transposed VJP; same shapes);
//! - a small gradient (|∂L/∂x| ≤ 0.01) with a flipped sign: below what the f32 defaults
//!   can see (mixed error ≤ 0.02 < 3e-2), so the f64 pass, where every gradcheck of the
//!   suite runs at 1e-6, is the one that rejects it; in f32 a smaller step with a tighter
//!   tolerance does too.

use ovi_tape::{gradcheck, gradcheck_with, CustomOp, GradAcc, GradcheckOptions, Mat, Tape, Var};

fn x() -> Mat {
    Mat::from_shape_vec((2, 3), vec![0.8, -1.1, 1.3, 0.6, -0.9, 1.7]).unwrap()
}

fn w() -> Mat {
    // Not symmetric, so W and Wᵀ differ.
    Mat::from_shape_vec((3, 3), vec![0.5, -1.2, 0.3, 0.9, 0.4, -0.7, -0.2, 1.1, 0.6]).unwrap()
}

/// `Y = c·X²` with a backward of `k·c·X·G` (right when `k = 2`).
#[derive(Debug)]
struct Square {
    x: [Var; 1],
    c: f64,
    k: f64,
}

impl CustomOp for Square {
    fn name(&self) -> &'static str {
        "square_under_test"
    }
    fn parents(&self) -> &[Var] {
        &self.x
    }
    fn backward(&self, _y: &Mat, g: &Mat, acc: &mut GradAcc<'_>) {
        let xv = acc.value(self.x[0]).clone();
        if let Some(d) = acc.grad(self.x[0]) {
            let s = (self.k * self.c) as ovi_tape::Real;
            d.zip_mut_with(&(&xv * g), |d, &v| *d += s * v);
        }
    }
}

fn square(t: &mut Tape, x: Var, c: f64, k: f64) -> Var {
    let y = t.value(x).mapv(|v| c as ovi_tape::Real * v * v);
    t.custom(y, Square { x: [x], c, k })
}

/// `Y = X·W` with the VJP `∂L/∂X = G·Wᵀ`, or the transposed mistake `G·W`.
#[derive(Debug)]
struct MatMulUnderTest {
    xw: [Var; 2],
    transposed_mistake: bool,
}

impl CustomOp for MatMulUnderTest {
    fn name(&self) -> &'static str {
        "matmul_under_test"
    }
    fn parents(&self) -> &[Var] {
        &self.xw
    }
    fn backward(&self, _y: &Mat, g: &Mat, acc: &mut GradAcc<'_>) {
        let (xv, wv) = (acc.value(self.xw[0]).clone(), acc.value(self.xw[1]).clone());
        let dx = if self.transposed_mistake {
            g.dot(&wv)
        } else {
            g.dot(&wv.t())
        };
        if let Some(d) = acc.grad(self.xw[0]) {
            *d += &dx;
        }
        if let Some(d) = acc.grad(self.xw[1]) {
            *d += &xv.t().dot(g);
        }
    }
}

fn matmul(t: &mut Tape, x: Var, w: Var, transposed_mistake: bool) -> Var {
    let y = t.value(x).dot(t.value(w));
    t.custom(
        y,
        MatMulUnderTest {
            xw: [x, w],
            transposed_mistake,
        },
    )
}

#[test]
fn detach_x_times_x_is_not_x_squared() {
    let right = gradcheck(&[x()], |t, v| t.mul(v[0], v[0]));
    right.assert_passed();
    let wrong = gradcheck(&[x()], |t, v| {
        let d = t.detach(v[0]);
        t.mul(d, v[0])
    });
    assert!(!wrong.passed(), "detach(x)·x accepted as x²: {wrong:?}");
    assert!(wrong.max_error > 0.3, "{wrong:?}");
}

#[test]
fn a_custom_square_missing_its_factor_two_or_its_sign_is_rejected() {
    gradcheck(&[x()], |t, v| square(t, v[0], 1.0, 2.0)).assert_passed();
    for k in [1.0, -2.0, 2.5] {
        let r = gradcheck(&[x()], |t, v| square(t, v[0], 1.0, k));
        assert!(!r.passed(), "backward k = {k} accepted: {r:?}");
    }
}

#[test]
fn a_transposed_vjp_is_rejected() {
    gradcheck(&[x(), w()], |t, v| matmul(t, v[0], v[1], false)).assert_passed();
    let r = gradcheck(&[x(), w()], |t, v| matmul(t, v[0], v[1], true));
    assert!(!r.passed(), "G·W accepted as the VJP of X·W: {r:?}");
    assert_eq!(r.worst_at.0, 0, "the wrong VJP is the one of X");
}

#[test]
fn a_small_gradient_with_a_flipped_sign_is_rejected_by_the_strict_checks() {
    // L = Σ R ⊙ 0.002·x²: ∂L/∂x = 0.004·R·x, |·| ≤ 0.0102 here; the wrong rule gives
    // −0.004·R·x, a mixed error of at most 0.0204.
    let c = 0.002;
    let f_right = |t: &mut Tape, v: &[Var]| square(t, v[0], c, 2.0);
    let f_wrong = |t: &mut Tape, v: &[Var]| square(t, v[0], c, -2.0);
    gradcheck(&[x()], f_right).assert_passed();
    let default = gradcheck(&[x()], f_wrong);
    if cfg!(feature = "f64") {
        assert!(
            !default.passed(),
            "the f64 defaults accept a sign flip: {default:?}"
        );
    } else {
        // The f32 defaults (ε 1e-2, tolerance 3e-2) are for gross errors only: this one
        // is below them, which is why every gradcheck also runs in the f64 pass.
        assert!(default.max_error < 3e-2, "{default:?}");
    }
    // A step of 1e-3 and a tolerance of 1e-3 see it in f32 too (rounding at this scale
    // is u·|L|/ε ≈ 6e-8·0.02/1e-3 ≈ 1e-6).
    let opts = GradcheckOptions {
        eps: 1e-3,
        tol: 1e-3,
    };
    gradcheck_with(&[x()], opts, f_right).assert_passed();
    let tight = gradcheck_with(&[x()], opts, f_wrong);
    assert!(!tight.passed(), "{tight:?}");
}

#[test]
#[should_panic(expected = "gradcheck failed")]
fn assert_passed_panics_on_a_wrong_rule() {
    gradcheck(&[x()], |t, v| square(t, v[0], 1.0, 1.0)).assert_passed();
}

//! Elementwise unary ops: `Y = f(X)` and, in every VJP, `∂L/∂X = G ⊙ f'(X)`, where
//! `f'` is written in terms of `X` or of the output `Y`, whichever is cheaper.
//! Nothing beyond the input and output values is saved.

use super::{sl, sl_mut, Acc, Op};
use crate::tape::Node;
use crate::{Mat, Real, Tape, Var};

impl Tape {
    fn map(&mut self, x: Var, kind: &'static str, op: Op, f: impl Fn(Real) -> Real) -> Var {
        let (r, c) = self.shape(x);
        let mut out = self.pool.take(r, c);
        for (o, &v) in sl_mut(&mut out)
            .iter_mut()
            .zip(sl(&self.nodes[x.index()].value))
        {
            *o = f(v);
        }
        self.push(out, op, kind)
    }

    /// `Y = −X`. VJP: `∂L/∂X = −G`.
    #[must_use = "ops return a new node"]
    pub fn neg(&mut self, x: Var) -> Var {
        self.map(x, "neg", Op::Neg(x), |v| -v)
    }

    /// `Y = c·X`. VJP: `∂L/∂X = c·G`.
    #[must_use = "ops return a new node"]
    pub fn scale(&mut self, x: Var, c: Real) -> Var {
        self.map(x, "scale", Op::Scale(x, c), |v| c * v)
    }

    /// `Y = X + c`. VJP: `∂L/∂X = G`.
    #[must_use = "ops return a new node"]
    pub fn add_scalar(&mut self, x: Var, c: Real) -> Var {
        self.map(x, "add_scalar", Op::AddScalar(x), |v| v + c)
    }

    /// `Y = |X|`. VJP: `∂L/∂X = G ⊙ sign(X)`, with `sign(0) = 0` as in PyTorch.
    #[must_use = "ops return a new node"]
    pub fn abs(&mut self, x: Var) -> Var {
        self.map(x, "abs", Op::Abs(x), Real::abs)
    }

    /// `Y = max(X, 0)`. VJP: `∂L/∂X = G ⊙ [X > 0]` (zero at the kink, as in PyTorch).
    #[must_use = "ops return a new node"]
    pub fn relu(&mut self, x: Var) -> Var {
        self.map(x, "relu", Op::Relu(x), |v| if v > 0.0 { v } else { 0.0 })
    }

    /// `Y = X` where `X > 0`, else `α(eˣ − 1)`. VJP: `∂L/∂X = G` where `X > 0`, else
    /// `G ⊙ (Y + α)` (because `d/dx α(eˣ − 1) = αeˣ = y + α`).
    #[must_use = "ops return a new node"]
    pub fn elu(&mut self, x: Var, alpha: Real) -> Var {
        // The vectorised exp of `fastmath` (f32: absolute error ~1e-7 near 0, where
        // `exp(x) − 1` cancels; f64: the standard library's exp_m1).
        self.map(x, "elu", Op::Elu(x, alpha), |v| {
            if v > 0.0 {
                v
            } else {
                alpha * super::fastmath::exp_m1(v)
            }
        })
    }

    /// `Y = σ(X) = 1/(1 + e⁻ˣ)`. VJP: `∂L/∂X = G ⊙ Y ⊙ (1 − Y)`.
    #[must_use = "ops return a new node"]
    pub fn sigmoid(&mut self, x: Var) -> Var {
        self.map(x, "sigmoid", Op::Sigmoid(x), sigmoid)
    }

    /// `Y = tanh(X)`. VJP: `∂L/∂X = G ⊙ (1 − Y²)`.
    #[must_use = "ops return a new node"]
    pub fn tanh(&mut self, x: Var) -> Var {
        self.map(x, "tanh", Op::Tanh(x), Real::tanh)
    }

    /// `Y = eˣ`. VJP: `∂L/∂X = G ⊙ Y`.
    #[must_use = "ops return a new node"]
    pub fn exp(&mut self, x: Var) -> Var {
        self.map(x, "exp", Op::Exp(x), Real::exp)
    }

    /// `Y = ln X`. VJP: `∂L/∂X = G ⊘ X`.
    #[must_use = "ops return a new node"]
    pub fn log(&mut self, x: Var) -> Var {
        self.map(x, "log", Op::Log(x), Real::ln)
    }

    /// `Y = X²`. VJP: `∂L/∂X = 2·G ⊙ X`.
    #[must_use = "ops return a new node"]
    pub fn square(&mut self, x: Var) -> Var {
        self.map(x, "square", Op::Square(x), |v| v * v)
    }

    /// `Y = Xᵖ` for a constant `p`. VJP: `∂L/∂X = p·G ⊙ Xᵖ⁻¹`.
    #[must_use = "ops return a new node"]
    pub fn powf(&mut self, x: Var, p: Real) -> Var {
        self.map(x, "powf", Op::Powf(x, p), |v| v.powf(p))
    }

    /// `Y = min(max(X, lo), hi)`. VJP: `∂L/∂X = G ⊙ [lo ≤ X ≤ hi]` (PyTorch's convention:
    /// the gradient passes at the bounds themselves).
    #[must_use = "ops return a new node"]
    pub fn clamp(&mut self, x: Var, lo: Real, hi: Real) -> Var {
        assert!(lo <= hi, "ovi-tape: `clamp`: lo {lo} > hi {hi}");
        self.map(x, "clamp", Op::Clamp(x, lo, hi), |v| v.max(lo).min(hi))
    }

    /// `Y = max(X, c)` elementwise: [`Tape::clamp`] with no upper bound.
    #[must_use = "ops return a new node"]
    pub fn max_scalar(&mut self, x: Var, c: Real) -> Var {
        self.clamp(x, c, Real::INFINITY)
    }

    /// `Y = min(X, c)` elementwise: [`Tape::clamp`] with no lower bound.
    #[must_use = "ops return a new node"]
    pub fn min_scalar(&mut self, x: Var, c: Real) -> Var {
        self.clamp(x, Real::NEG_INFINITY, c)
    }

    /// A copy of `X` that no gradient flows through (PyTorch's `.detach()`): targets and
    /// QPLEX's stop-gradient on the advantage term.
    #[must_use = "ops return a new node"]
    pub fn detach(&mut self, x: Var) -> Var {
        let value = self.pool.copy_of(self.nodes[x.index()].value.view());
        self.push(value, Op::Leaf, "detach")
    }
}

/// The logistic function, computed without overflow for large negative inputs.
#[inline]
pub(crate) fn sigmoid(v: Real) -> Real {
    if v >= 0.0 {
        1.0 / (1.0 + (-v).exp())
    } else {
        let e = v.exp();
        e / (1.0 + e)
    }
}

/// Adds `G ⊙ f'(x, y)` into `x`'s gradient.
fn acc_map(acc: &mut Acc<'_>, x: Var, xv: &Mat, y: &Mat, g: &Mat, df: impl Fn(Real, Real) -> Real) {
    if let Some((d, fresh)) = acc.slot_fresh(x) {
        let it = sl_mut(d).iter_mut().zip(sl(g)).zip(sl(xv)).zip(sl(y));
        if fresh {
            it.for_each(|(((d, &g), &x), &y)| *d = g * df(x, y));
        } else {
            it.for_each(|(((d, &g), &x), &y)| *d += g * df(x, y));
        }
    }
}

/// The VJPs of every op in this file (formulas on the forward methods).
pub(crate) fn vjp(op: &Op, y: &Mat, g: &Mat, nodes: &[Node], acc: &mut Acc<'_>) {
    use Op::*;
    let x = match op {
        Neg(x)
        | Scale(x, _)
        | AddScalar(x)
        | Abs(x)
        | Relu(x)
        | Elu(x, _)
        | Sigmoid(x)
        | Tanh(x)
        | Exp(x)
        | Log(x)
        | Square(x)
        | Powf(x, _)
        | Clamp(x, _, _) => *x,
        _ => unreachable!("unary::vjp called on {op:?}"),
    };
    let xv = &nodes[x.index()].value;
    match *op {
        Neg(_) => acc_map(acc, x, xv, y, g, |_, _| -1.0),
        Scale(_, c) => acc_map(acc, x, xv, y, g, |_, _| c),
        AddScalar(_) => acc_map(acc, x, xv, y, g, |_, _| 1.0),
        Abs(_) => acc_map(acc, x, xv, y, g, |x, _| {
            if x > 0.0 {
                1.0
            } else if x < 0.0 {
                -1.0
            } else {
                0.0
            }
        }),
        Relu(_) => acc_map(acc, x, xv, y, g, |x, _| if x > 0.0 { 1.0 } else { 0.0 }),
        Elu(_, a) => acc_map(acc, x, xv, y, g, |x, y| if x > 0.0 { 1.0 } else { y + a }),
        Sigmoid(_) => acc_map(acc, x, xv, y, g, |_, y| y * (1.0 - y)),
        Tanh(_) => acc_map(acc, x, xv, y, g, |_, y| 1.0 - y * y),
        Exp(_) => acc_map(acc, x, xv, y, g, |_, y| y),
        Log(_) => acc_map(acc, x, xv, y, g, |x, _| 1.0 / x),
        Square(_) => acc_map(acc, x, xv, y, g, |x, _| 2.0 * x),
        Powf(_, p) => acc_map(acc, x, xv, y, g, |x, _| p * x.powf(p - 1.0)),
        Clamp(_, lo, hi) => acc_map(
            acc,
            x,
            xv,
            y,
            g,
            |x, _| {
                if lo <= x && x <= hi {
                    1.0
                } else {
                    0.0
                }
            },
        ),
        _ => unreachable!(),
    }
}

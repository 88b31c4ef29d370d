//! Elementwise unary ops: `Y = f(X)` and, in every VJP, `∂L/∂X = G ⊙ f'(X)`, where
//! `f'` is written in terms of `X` or of the output `Y`, whichever is cheaper.
//! Nothing beyond the input and output values is saved (a constant such as `c` in `c·X`
//! lives in the op itself).
//!
//! Each op is a small type implementing [`Elementwise`]: its forward `f` and its
//! derivative `df` sit side by side under the formula. The forward loop and the VJP loop
//! are generic over that type, so each op gets its own compiled, vectorisable loops.

use super::{sl, sl_mut, Op};
use crate::custom::GradAcc;
use crate::{Mat, Real, Tape, Var};

/// An elementwise function with its derivative: the forward and backward rule of one op.
pub(crate) trait Elementwise: Copy {
    /// The op's name in reports.
    const NAME: &'static str;
    /// How a node records this op.
    fn op(self) -> UnaryOp;
    /// The forward rule `y = f(x)`.
    fn f(self, x: Real) -> Real;
    /// The backward rule `f'(x)`, given `x` and `y = f(x)`.
    fn df(self, x: Real, y: Real) -> Real;
}

/// Which unary op made a node, with its constants.
#[derive(Clone, Copy, Debug)]
pub(crate) enum UnaryOp {
    Neg(Neg),
    Scale(Scale),
    AddScalar(AddScalar),
    Abs(Abs),
    Relu(Relu),
    Elu(Elu),
    Sigmoid(Sigmoid),
    Tanh(Tanh),
    Exp(Exp),
    Log(Log),
    Square(Square),
    Powf(Powf),
    Clamp(Clamp),
}

/// The VJP of every unary op: `∂L/∂X += G ⊙ f'(X)` with the op's own `f'`.
pub(crate) fn vjp(op: UnaryOp, x: Var, y: &Mat, g: &Mat, acc: &mut GradAcc<'_>) {
    match op {
        UnaryOp::Neg(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Scale(k) => acc_map(acc, x, y, g, k),
        UnaryOp::AddScalar(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Abs(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Relu(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Elu(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Sigmoid(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Tanh(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Exp(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Log(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Square(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Powf(k) => acc_map(acc, x, y, g, k),
        UnaryOp::Clamp(k) => acc_map(acc, x, y, g, k),
    }
}

/// Adds `G ⊙ f'(X)` into `x`'s gradient (overwriting a fresh buffer instead of adding).
fn acc_map<K: Elementwise>(acc: &mut GradAcc<'_>, x: Var, y: &Mat, g: &Mat, k: K) {
    let xv = acc.value(x);
    if let Some((d, fresh)) = acc.grad_fresh(x) {
        let it = sl_mut(d).iter_mut().zip(sl(g)).zip(sl(xv)).zip(sl(y));
        if fresh {
            it.for_each(|(((d, &g), &x), &y)| *d = g * k.df(x, y));
        } else {
            it.for_each(|(((d, &g), &x), &y)| *d += g * k.df(x, y));
        }
    }
}

impl Tape {
    /// Records `Y = f(X)` for the elementwise op `k`.
    fn unary<K: Elementwise>(&mut self, x: Var, k: K) -> Var {
        let (r, c) = self.shape(x);
        let mut out = self.pool.take(r, c);
        for (o, &v) in sl_mut(&mut out)
            .iter_mut()
            .zip(sl(&self.nodes[x.index()].value))
        {
            *o = k.f(v);
        }
        self.push(out, Op::Unary(k.op(), x), K::NAME)
    }

    /// `Y = −X`. VJP: `∂L/∂X = −G`.
    #[must_use = "ops return a new node"]
    pub fn neg(&mut self, x: Var) -> Var {
        self.unary(x, Neg)
    }

    /// `Y = c·X`. VJP: `∂L/∂X = c·G`.
    #[must_use = "ops return a new node"]
    pub fn scale(&mut self, x: Var, c: Real) -> Var {
        self.unary(x, Scale(c))
    }

    /// `Y = X + c`. VJP: `∂L/∂X = G`.
    #[must_use = "ops return a new node"]
    pub fn add_scalar(&mut self, x: Var, c: Real) -> Var {
        self.unary(x, AddScalar(c))
    }

    /// `Y = |X|`. VJP: `∂L/∂X = G ⊙ sign(X)`, with `sign(0) = 0` as in PyTorch.
    #[must_use = "ops return a new node"]
    pub fn abs(&mut self, x: Var) -> Var {
        self.unary(x, Abs)
    }

    /// `Y = max(X, 0)`, with `relu(NaN) = NaN` as in PyTorch.
    /// VJP: `∂L/∂X = G` where `X > 0`, 0 where `X ≤ 0` (zero at the kink, as PyTorch).
    #[must_use = "ops return a new node"]
    pub fn relu(&mut self, x: Var) -> Var {
        self.unary(x, Relu)
    }

    /// `Y = X` where `X > 0`, else `α(eˣ − 1)`. VJP: `∂L/∂X = G` where `X > 0`, else
    /// `G ⊙ (Y + α)` (because `d/dx α(eˣ − 1) = αeˣ = y + α`).
    #[must_use = "ops return a new node"]
    pub fn elu(&mut self, x: Var, alpha: Real) -> Var {
        self.unary(x, Elu(alpha))
    }

    /// `Y = σ(X) = 1/(1 + e⁻ˣ)`. VJP: `∂L/∂X = G ⊙ Y ⊙ (1 − Y)`.
    #[must_use = "ops return a new node"]
    pub fn sigmoid(&mut self, x: Var) -> Var {
        self.unary(x, Sigmoid)
    }

    /// `Y = tanh(X)`. VJP: `∂L/∂X = G ⊙ (1 − Y²)`.
    #[must_use = "ops return a new node"]
    pub fn tanh(&mut self, x: Var) -> Var {
        self.unary(x, Tanh)
    }

    /// `Y = eˣ`. VJP: `∂L/∂X = G ⊙ Y`.
    #[must_use = "ops return a new node"]
    pub fn exp(&mut self, x: Var) -> Var {
        self.unary(x, Exp)
    }

    /// `Y = ln X`. VJP: `∂L/∂X = G ⊘ X`.
    #[must_use = "ops return a new node"]
    pub fn log(&mut self, x: Var) -> Var {
        self.unary(x, Log)
    }

    /// `Y = X²`. VJP: `∂L/∂X = 2·G ⊙ X`.
    #[must_use = "ops return a new node"]
    pub fn square(&mut self, x: Var) -> Var {
        self.unary(x, Square)
    }

    /// `Y = Xᵖ` for a constant `p`. VJP: `∂L/∂X = p·G ⊙ Xᵖ⁻¹`.
    #[must_use = "ops return a new node"]
    pub fn powf(&mut self, x: Var, p: Real) -> Var {
        self.unary(x, Powf(p))
    }

    /// `Y = min(max(X, lo), hi)`. VJP: `∂L/∂X = G ⊙ [lo ≤ X ≤ hi]` (PyTorch's convention:
    /// the gradient passes at the bounds themselves).
    #[must_use = "ops return a new node"]
    pub fn clamp(&mut self, x: Var, lo: Real, hi: Real) -> Var {
        assert!(lo <= hi, "ovi-tape: `clamp`: lo {lo} > hi {hi}");
        self.unary(x, Clamp(lo, hi))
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

// ---------------------------------------------------------------- the ops

/// `y = −x`, `f'(x) = −1`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Neg;
impl Elementwise for Neg {
    const NAME: &'static str = "neg";
    fn op(self) -> UnaryOp {
        UnaryOp::Neg(self)
    }
    fn f(self, x: Real) -> Real {
        -x
    }
    fn df(self, _: Real, _: Real) -> Real {
        -1.0
    }
}

/// `y = c·x`, `f'(x) = c`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Scale(Real);
impl Elementwise for Scale {
    const NAME: &'static str = "scale";
    fn op(self) -> UnaryOp {
        UnaryOp::Scale(self)
    }
    fn f(self, x: Real) -> Real {
        self.0 * x
    }
    fn df(self, _: Real, _: Real) -> Real {
        self.0
    }
}

/// `y = x + c`, `f'(x) = 1`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AddScalar(Real);
impl Elementwise for AddScalar {
    const NAME: &'static str = "add_scalar";
    fn op(self) -> UnaryOp {
        UnaryOp::AddScalar(self)
    }
    fn f(self, x: Real) -> Real {
        x + self.0
    }
    fn df(self, _: Real, _: Real) -> Real {
        1.0
    }
}

/// `y = |x|`, `f'(x) = sign(x)` with `sign(0) = 0`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Abs;
impl Elementwise for Abs {
    const NAME: &'static str = "abs";
    fn op(self) -> UnaryOp {
        UnaryOp::Abs(self)
    }
    fn f(self, x: Real) -> Real {
        x.abs()
    }
    fn df(self, x: Real, _: Real) -> Real {
        if x > 0.0 {
            1.0
        } else if x < 0.0 {
            -1.0
        } else {
            0.0
        }
    }
}

/// `y = max(x, 0)` with NaN passing through; `f'(x) = 0` where `x ≤ 0`, else 1. This is
/// PyTorch's `threshold_backward(g, y, 0)`, `y ≤ 0 ? 0 : g`, so at NaN the gradient passes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Relu;
impl Elementwise for Relu {
    const NAME: &'static str = "relu";
    fn op(self) -> UnaryOp {
        UnaryOp::Relu(self)
    }
    fn f(self, x: Real) -> Real {
        crate::scalar::relu(x)
    }
    fn df(self, x: Real, _: Real) -> Real {
        if x <= 0.0 {
            0.0
        } else {
            1.0
        }
    }
}

/// `y = x` for `x > 0`, else `α(eˣ − 1)`; `f'(x) = 1` for `x > 0`, else `y + α`.
/// The exponential is the vectorised one of `fastmath` (f32: absolute error ~1e-7 near 0,
/// where `exp(x) − 1` cancels; f64: the standard library's `exp_m1`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Elu(Real);
impl Elementwise for Elu {
    const NAME: &'static str = "elu";
    fn op(self) -> UnaryOp {
        UnaryOp::Elu(self)
    }
    fn f(self, x: Real) -> Real {
        if x > 0.0 {
            x
        } else {
            self.0 * crate::fastmath::exp_m1(x)
        }
    }
    fn df(self, x: Real, y: Real) -> Real {
        if x > 0.0 {
            1.0
        } else {
            y + self.0
        }
    }
}

/// `y = σ(x)`, computed without overflow for large negative `x`; `f'(x) = y(1 − y)`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sigmoid;
impl Elementwise for Sigmoid {
    const NAME: &'static str = "sigmoid";
    fn op(self) -> UnaryOp {
        UnaryOp::Sigmoid(self)
    }
    fn f(self, x: Real) -> Real {
        if x >= 0.0 {
            1.0 / (1.0 + (-x).exp())
        } else {
            let e = x.exp();
            e / (1.0 + e)
        }
    }
    fn df(self, _: Real, y: Real) -> Real {
        y * (1.0 - y)
    }
}

/// `y = tanh(x)`, `f'(x) = 1 − y²`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tanh;
impl Elementwise for Tanh {
    const NAME: &'static str = "tanh";
    fn op(self) -> UnaryOp {
        UnaryOp::Tanh(self)
    }
    fn f(self, x: Real) -> Real {
        x.tanh()
    }
    fn df(self, _: Real, y: Real) -> Real {
        1.0 - y * y
    }
}

/// `y = eˣ`, `f'(x) = y`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Exp;
impl Elementwise for Exp {
    const NAME: &'static str = "exp";
    fn op(self) -> UnaryOp {
        UnaryOp::Exp(self)
    }
    fn f(self, x: Real) -> Real {
        x.exp()
    }
    fn df(self, _: Real, y: Real) -> Real {
        y
    }
}

/// `y = ln x`, `f'(x) = 1/x`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Log;
impl Elementwise for Log {
    const NAME: &'static str = "log";
    fn op(self) -> UnaryOp {
        UnaryOp::Log(self)
    }
    fn f(self, x: Real) -> Real {
        x.ln()
    }
    fn df(self, x: Real, _: Real) -> Real {
        1.0 / x
    }
}

/// `y = x²`, `f'(x) = 2x`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Square;
impl Elementwise for Square {
    const NAME: &'static str = "square";
    fn op(self) -> UnaryOp {
        UnaryOp::Square(self)
    }
    fn f(self, x: Real) -> Real {
        x * x
    }
    fn df(self, x: Real, _: Real) -> Real {
        2.0 * x
    }
}

/// `y = xᵖ`, `f'(x) = p·xᵖ⁻¹`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Powf(Real);
impl Elementwise for Powf {
    const NAME: &'static str = "powf";
    fn op(self) -> UnaryOp {
        UnaryOp::Powf(self)
    }
    fn f(self, x: Real) -> Real {
        x.powf(self.0)
    }
    fn df(self, x: Real, _: Real) -> Real {
        self.0 * x.powf(self.0 - 1.0)
    }
}

/// `y = min(max(x, lo), hi)`, `f'(x) = [lo ≤ x ≤ hi]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Clamp(Real, Real);
impl Elementwise for Clamp {
    const NAME: &'static str = "clamp";
    fn op(self) -> UnaryOp {
        UnaryOp::Clamp(self)
    }
    fn f(self, x: Real) -> Real {
        // `max`/`min` drop NaN; PyTorch's clamp keeps it.
        if x.is_nan() {
            x
        } else {
            x.max(self.0).min(self.1)
        }
    }
    fn df(self, x: Real, _: Real) -> Real {
        if self.0 <= x && x <= self.1 {
            1.0
        } else {
            0.0
        }
    }
}

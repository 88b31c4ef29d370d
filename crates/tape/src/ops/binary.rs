//! Elementwise binary ops with row and column broadcasting.
//!
//! Two shapes broadcast when each dimension is equal or one of them is 1: a `1 × c` row is
//! repeated down the rows, an `r × 1` column across the columns, a `1 × 1` everywhere.
//! The VJP of a broadcast operand sums the gradient over the repeated dimension.

use super::{sl, sl_mut, Acc, Op};
use crate::tape::Node;
use crate::{Mat, Real, Tape, Var};

/// How to find element `(i, j)` of an output in a possibly broadcast operand:
/// `index = i·rs + j·cs`, with a stride of 0 along a broadcast dimension.
#[derive(Clone, Copy)]
struct Bc {
    rs: usize,
    cs: usize,
}

impl Bc {
    fn of(m: &Mat) -> Bc {
        let (r, c) = m.dim();
        Bc {
            rs: if r == 1 { 0 } else { c },
            cs: if c == 1 { 0 } else { 1 },
        }
    }
    #[inline(always)]
    fn at(self, i: usize, j: usize) -> usize {
        i * self.rs + j * self.cs
    }
}

impl Tape {
    fn broadcast_shape(&self, op: &str, a: Var, b: Var) -> (usize, usize) {
        let (ar, ac) = self.shape(a);
        let (br, bc) = self.shape(b);
        let dim = |x: usize, y: usize| {
            if x == y || y == 1 {
                Some(x)
            } else if x == 1 {
                Some(y)
            } else {
                None
            }
        };
        match (dim(ar, br), dim(ac, bc)) {
            (Some(r), Some(c)) => (r, c),
            _ => panic!(
                "ovi-tape: `{op}`: shapes do not broadcast: {} and {}",
                self.describe(a),
                self.describe(b)
            ),
        }
    }

    fn binary(
        &mut self,
        a: Var,
        b: Var,
        kind: &'static str,
        op: Op,
        f: impl Fn(Real, Real) -> Real,
    ) -> Var {
        let (r, c) = self.broadcast_shape(kind, a, b);
        let mut out = self.pool.take(r, c);
        {
            let (va, vb) = (&self.nodes[a.index()].value, &self.nodes[b.index()].value);
            let o = sl_mut(&mut out);
            if va.dim() == (r, c) && vb.dim() == (r, c) {
                for ((o, &x), &y) in o.iter_mut().zip(sl(va)).zip(sl(vb)) {
                    *o = f(x, y);
                }
            } else {
                let (ba, bb) = (Bc::of(va), Bc::of(vb));
                let (xa, xb) = (sl(va), sl(vb));
                for i in 0..r {
                    for j in 0..c {
                        o[i * c + j] = f(xa[ba.at(i, j)], xb[bb.at(i, j)]);
                    }
                }
            }
        }
        self.push(out, op, kind)
    }

    /// `Y = A + B` (broadcasting). VJP: `∂L/∂A = G`, `∂L/∂B = G`, each summed over the
    /// dimensions it was broadcast along.
    #[must_use = "ops return a new node"]
    pub fn add(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, "add", Op::Add(a, b), |x, y| x + y)
    }

    /// `Y = A − B` (broadcasting). VJP: `∂L/∂A = G`, `∂L/∂B = −G` (summed when broadcast).
    #[must_use = "ops return a new node"]
    pub fn sub(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, "sub", Op::Sub(a, b), |x, y| x - y)
    }

    /// `Y = A ⊙ B` (broadcasting). VJP: `∂L/∂A = G ⊙ B`, `∂L/∂B = G ⊙ A` (summed when broadcast).
    #[must_use = "ops return a new node"]
    pub fn mul(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, "mul", Op::Mul(a, b), |x, y| x * y)
    }

    /// `Y = A ⊘ B` (broadcasting). VJP: `∂L/∂A = G ⊘ B`, `∂L/∂B = −G ⊙ Y ⊘ B`
    /// (since `∂(a/b)/∂b = −a/b² = −y/b`), summed when broadcast.
    #[must_use = "ops return a new node"]
    pub fn div(&mut self, a: Var, b: Var) -> Var {
        self.binary(a, b, "div", Op::Div(a, b), |x, y| x / y)
    }
}

/// Adds `f(k_out, k_a, k_b)` for every output element into `d`, an operand's gradient of
/// possibly broadcast shape; `k_*` are flat indices into the output and the two operands.
fn acc_bcast(
    d: &mut Mat,
    out: (usize, usize),
    a: &Mat,
    b: &Mat,
    f: impl Fn(usize, usize, usize) -> Real,
) {
    let (r, c) = out;
    let (ba, bb) = (Bc::of(a), Bc::of(b));
    let bd = Bc::of(d);
    let same = d.dim() == out && a.dim() == out && b.dim() == out;
    let ds = sl_mut(d);
    if same {
        for (k, dk) in ds.iter_mut().enumerate() {
            *dk += f(k, k, k);
        }
    } else {
        for i in 0..r {
            for j in 0..c {
                ds[bd.at(i, j)] += f(i * c + j, ba.at(i, j), bb.at(i, j));
            }
        }
    }
}

/// The VJPs of `add`, `sub`, `mul`, `div` (see each op's doc comment for the formula).
pub(crate) fn vjp(op: &Op, y: &Mat, g: &Mat, nodes: &[Node], acc: &mut Acc<'_>) {
    let (a, b, kind) = match op {
        Op::Add(a, b) => (*a, *b, 0),
        Op::Sub(a, b) => (*a, *b, 1),
        Op::Mul(a, b) => (*a, *b, 2),
        Op::Div(a, b) => (*a, *b, 3),
        _ => unreachable!("binary::vjp called on {op:?}"),
    };
    let (va, vb) = (&nodes[a.index()].value, &nodes[b.index()].value);
    let (gs, ys, xa, xb) = (sl(g), sl(y), sl(va), sl(vb));
    let out = g.dim();
    if let Some(d) = acc.slot(a) {
        match kind {
            0 | 1 => acc_bcast(d, out, va, vb, |k, _, _| gs[k]),
            2 => acc_bcast(d, out, va, vb, |k, _, kb| gs[k] * xb[kb]),
            _ => acc_bcast(d, out, va, vb, |k, _, kb| gs[k] / xb[kb]),
        }
    }
    // `acc_bcast` indexes its target with the *second* operand's strides when it is `b`:
    // pass (b, a) so that `d` and the first operand share a shape.
    if let Some(d) = acc.slot(b) {
        match kind {
            0 => acc_bcast(d, out, vb, va, |k, _, _| gs[k]),
            1 => acc_bcast(d, out, vb, va, |k, _, _| -gs[k]),
            2 => acc_bcast(d, out, vb, va, |k, _, ka| gs[k] * xa[ka]),
            _ => acc_bcast(d, out, vb, va, |k, kb, _| -gs[k] * ys[k] / xb[kb]),
        }
    }
}

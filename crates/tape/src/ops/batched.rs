//! The two fused per-sample products that hypernetwork mixers need. A hypernetwork emits,
//! for every sample `b`, a whole weight matrix `W[b]` as one row of `n·E` numbers; these
//! ops contract each sample's vector with its own matrix in one pass over the batch,
//! instead of `B` tiny matrix products (PyTorch's `bmm` on `[B, 1, n] × [B, n, E]`).

use super::{sl, sl_mut, Acc, Op};
use crate::tape::Node;
use crate::{Mat, Real, Tape, Var};

impl Tape {
    /// Per-row vector × per-row matrix: for `Q: B×n` and `W: B×(n·E)` (row `b` holds the
    /// `n×E` matrix `W[b]` row-major), `Y[b] = Q[b]ᵀ·W[b]`, i.e.
    /// `Y[b,e] = Σᵢ Q[b,i]·W[b, i·E + e]` (B × E).
    ///
    /// VJP: `∂L/∂Q[b,i] = Σₑ G[b,e]·W[b, i·E+e]`, `∂L/∂W[b, i·E+e] = Q[b,i]·G[b,e]`.
    #[must_use = "ops return a new node"]
    pub fn batched_vec_mat(&mut self, q: Var, w: Var) -> Var {
        self.batched_vec_mat_impl(q, w, false)
    }

    /// [`Tape::batched_vec_mat`] with `|W|` in place of `W`, fused (QMIX's non-negative
    /// mixing weights): `Y[b,e] = Σᵢ Q[b,i]·|W[b, i·E + e]|`.
    ///
    /// VJP: `∂L/∂Q[b,i] = Σₑ G[b,e]·|W[b, i·E+e]|`,
    /// `∂L/∂W[b, i·E+e] = Q[b,i]·G[b,e]·sign(W[b, i·E+e])` (`sign(0) = 0`, as `abs`).
    #[must_use = "ops return a new node"]
    pub fn batched_vec_mat_abs(&mut self, q: Var, w: Var) -> Var {
        self.batched_vec_mat_impl(q, w, true)
    }

    fn batched_vec_mat_impl(&mut self, q: Var, w: Var, abs: bool) -> Var {
        let ((b, n), (b2, ne)) = (self.shape(q), self.shape(w));
        if b != b2 || n == 0 || ne % n != 0 {
            panic!(
                "ovi-tape: `batched_vec_mat`: needs Q: B×n and W: B×(n·E), got {} and {}",
                self.describe(q),
                self.describe(w)
            );
        }
        let e = ne / n;
        let mut out = self.pool.zeros(b, e);
        let (qs, ws) = (
            sl(&self.nodes[q.index()].value),
            sl(&self.nodes[w.index()].value),
        );
        if e > 0 {
            for ((orow, qrow), wrow) in sl_mut(&mut out)
                .chunks_exact_mut(e)
                .zip(qs.chunks_exact(n))
                .zip(ws.chunks_exact(ne))
            {
                for (&qi, wi) in qrow.iter().zip(wrow.chunks_exact(e)) {
                    if abs {
                        for (o, &wv) in orow.iter_mut().zip(wi) {
                            *o += qi * wv.abs();
                        }
                    } else {
                        for (o, &wv) in orow.iter_mut().zip(wi) {
                            *o += qi * wv;
                        }
                    }
                }
            }
        }
        let kind = if abs {
            "batched_vec_mat_abs"
        } else {
            "batched_vec_mat"
        };
        self.push(out, Op::BatchedVecMat(q, w, abs), kind)
    }

    /// Per-row dot product: `y[b] = Σₖ A[b,k]·B[b,k]` (B × 1) for equal shapes.
    /// VJP: `∂L/∂A[b,k] = g[b]·B[b,k]`, `∂L/∂B[b,k] = g[b]·A[b,k]`.
    #[must_use = "ops return a new node"]
    pub fn row_dot(&mut self, a: Var, b: Var) -> Var {
        if self.shape(a) != self.shape(b) {
            panic!(
                "ovi-tape: `row_dot`: shapes differ: {} and {}",
                self.describe(a),
                self.describe(b)
            );
        }
        let (r, c) = self.shape(a);
        let mut out = self.pool.zeros(r, 1);
        let (xa, xb) = (
            sl(&self.nodes[a.index()].value),
            sl(&self.nodes[b.index()].value),
        );
        if c > 0 {
            for ((o, ra), rb) in sl_mut(&mut out)
                .iter_mut()
                .zip(xa.chunks_exact(c))
                .zip(xb.chunks_exact(c))
            {
                *o = ra.iter().zip(rb).map(|(x, y)| x * y).sum::<Real>();
            }
        }
        self.push(out, Op::RowDot(a, b), "row_dot")
    }
}

/// The VJPs of `batched_vec_mat` and `row_dot`.
pub(crate) fn vjp(op: &Op, g: &Mat, nodes: &[Node], acc: &mut Acc<'_>) {
    let gs = sl(g);
    match *op {
        Op::BatchedVecMat(q, w, abs) => {
            let (qv, wv) = (&nodes[q.index()].value, &nodes[w.index()].value);
            let (n, ne) = (qv.ncols(), wv.ncols());
            let e = ne / n;
            if e == 0 {
                return;
            }
            if let Some(d) = acc.slot(q) {
                for ((drow, wrow), grow) in sl_mut(d)
                    .chunks_exact_mut(n)
                    .zip(sl(wv).chunks_exact(ne))
                    .zip(gs.chunks_exact(e))
                {
                    for (di, wi) in drow.iter_mut().zip(wrow.chunks_exact(e)) {
                        *di += if abs {
                            wi.iter().zip(grow).map(|(w, g)| w.abs() * g).sum::<Real>()
                        } else {
                            wi.iter().zip(grow).map(|(w, g)| w * g).sum::<Real>()
                        };
                    }
                }
            }
            if let Some(d) = acc.slot(w) {
                for (((drow, qrow), grow), wrow) in sl_mut(d)
                    .chunks_exact_mut(ne)
                    .zip(sl(qv).chunks_exact(n))
                    .zip(gs.chunks_exact(e))
                    .zip(sl(wv).chunks_exact(ne))
                {
                    for ((di, &qi), wi) in
                        drow.chunks_exact_mut(e).zip(qrow).zip(wrow.chunks_exact(e))
                    {
                        if abs {
                            for ((d, &g), &wv) in di.iter_mut().zip(grow).zip(wi) {
                                let sign = if wv > 0.0 {
                                    1.0
                                } else if wv < 0.0 {
                                    -1.0
                                } else {
                                    0.0
                                };
                                *d += qi * g * sign;
                            }
                        } else {
                            for (d, &g) in di.iter_mut().zip(grow) {
                                *d += qi * g;
                            }
                        }
                    }
                }
            }
        }
        Op::RowDot(a, b) => {
            let (va, vb) = (&nodes[a.index()].value, &nodes[b.index()].value);
            let c = va.ncols();
            if c == 0 {
                return;
            }
            for (target, other) in [(a, vb), (b, va)] {
                if let Some(d) = acc.slot(target) {
                    for ((drow, orow), &gi) in sl_mut(d)
                        .chunks_exact_mut(c)
                        .zip(sl(other).chunks_exact(c))
                        .zip(gs)
                    {
                        for (d, &o) in drow.iter_mut().zip(orow) {
                            *d += gi * o;
                        }
                    }
                }
            }
        }
        _ => unreachable!("batched::vjp called on {op:?}"),
    }
}

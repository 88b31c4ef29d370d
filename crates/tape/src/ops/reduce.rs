//! Reductions: sums and means over everything, per row, or per column, and the maximum of
//! each row. "Per row" reduces *across* the columns of each row and gives an `r × 1`
//! column; "per column" gives a `1 × c` row.

use super::{sl, sl_mut, Op};
use crate::custom::GradAcc;
use crate::{Mat, Real, Tape, Var};
use ndarray::Array2;

/// Which reduction made a node, with its saved state.
#[derive(Debug)]
pub(crate) enum ReduceOp {
    Sum,
    Mean,
    RowSums,
    RowMeans,
    ColSums,
    ColMeans,
    /// Saved: the column of each row's maximum.
    MaxRows(Vec<u32>),
}

impl Tape {
    /// `y = Σᵢⱼ Xᵢⱼ` (1 × 1). VJP: `∂L/∂Xᵢⱼ = g`.
    #[must_use = "ops return a new node"]
    pub fn sum(&mut self, x: Var) -> Var {
        let s: Real = sl(self.value(x)).iter().sum();
        let mut out = self.pool.zeros(1, 1);
        out[[0, 0]] = s;
        self.push(out, Op::Reduce(ReduceOp::Sum, x), "sum")
    }

    /// `y = (1/rc) Σᵢⱼ Xᵢⱼ` (1 × 1). VJP: `∂L/∂Xᵢⱼ = g/(rc)`.
    #[must_use = "ops return a new node"]
    pub fn mean(&mut self, x: Var) -> Var {
        let v = self.value(x);
        let s: Real = sl(v).iter().sum::<Real>() / v.len().max(1) as Real;
        let mut out = self.pool.zeros(1, 1);
        out[[0, 0]] = s;
        self.push(out, Op::Reduce(ReduceOp::Mean, x), "mean")
    }

    /// `yᵢ = Σⱼ Xᵢⱼ` (r × 1). VJP: `∂L/∂Xᵢⱼ = gᵢ`.
    #[must_use = "ops return a new node"]
    pub fn row_sums(&mut self, x: Var) -> Var {
        let out = self.row_reduce(x, 1.0);
        self.push(out, Op::Reduce(ReduceOp::RowSums, x), "row_sums")
    }

    /// `yᵢ = (1/c) Σⱼ Xᵢⱼ` (r × 1). VJP: `∂L/∂Xᵢⱼ = gᵢ/c`.
    #[must_use = "ops return a new node"]
    pub fn row_means(&mut self, x: Var) -> Var {
        let c = self.shape(x).1.max(1);
        let out = self.row_reduce(x, 1.0 / c as Real);
        self.push(out, Op::Reduce(ReduceOp::RowMeans, x), "row_means")
    }

    /// `yⱼ = Σᵢ Xᵢⱼ` (1 × c). VJP: `∂L/∂Xᵢⱼ = gⱼ`.
    #[must_use = "ops return a new node"]
    pub fn col_sums(&mut self, x: Var) -> Var {
        let out = self.col_reduce(x, 1.0);
        self.push(out, Op::Reduce(ReduceOp::ColSums, x), "col_sums")
    }

    /// `yⱼ = (1/r) Σᵢ Xᵢⱼ` (1 × c). VJP: `∂L/∂Xᵢⱼ = gⱼ/r`.
    #[must_use = "ops return a new node"]
    pub fn col_means(&mut self, x: Var) -> Var {
        let r = self.shape(x).0.max(1);
        let out = self.col_reduce(x, 1.0 / r as Real);
        self.push(out, Op::Reduce(ReduceOp::ColMeans, x), "col_means")
    }

    /// `yᵢ = maxⱼ Xᵢⱼ` (r × 1), ties to the first maximum.
    /// VJP: `∂L/∂Xᵢⱼ = gᵢ` at that first maximum `j`, 0 elsewhere.
    #[must_use = "ops return a new node"]
    pub fn max_rows(&mut self, x: Var) -> Var {
        self.max_rows_impl(x, None)
    }

    /// [`Tape::max_rows`] over the allowed entries only (`mask[i][j]` true), e.g. the
    /// available actions. Every row must allow at least one entry.
    #[must_use = "ops return a new node"]
    pub fn max_rows_masked(&mut self, x: Var, mask: &Array2<bool>) -> Var {
        self.max_rows_impl(x, Some(mask))
    }

    fn max_rows_impl(&mut self, x: Var, mask: Option<&Array2<bool>>) -> Var {
        let (r, c) = self.shape(x);
        if let Some(m) = mask {
            if m.dim() != (r, c) {
                panic!(
                    "ovi-tape: `max_rows_masked`: mask is {:?} but {}",
                    m.dim(),
                    self.describe(x)
                );
            }
        }
        let mut out = self.pool.zeros(r, 1);
        let mut arg = Vec::with_capacity(r);
        let xs = sl(&self.nodes[x.index()].value);
        for (i, row) in xs.chunks_exact(c.max(1)).enumerate().take(r) {
            let mut best: Option<(usize, Real)> = None;
            for (j, &v) in row.iter().enumerate() {
                let allowed = mask.is_none_or(|m| m[[i, j]]);
                if allowed && best.is_none_or(|(_, b)| v > b) {
                    best = Some((j, v));
                }
            }
            let (j, v) = best.unwrap_or_else(|| {
                panic!(
                    "ovi-tape: `max_rows`: row {i} of {} has no allowed entry",
                    self.describe(x)
                )
            });
            out[[i, 0]] = v;
            arg.push(j as u32);
        }
        self.push(out, Op::Reduce(ReduceOp::MaxRows(arg), x), "max_rows")
    }

    fn row_reduce(&mut self, x: Var, factor: Real) -> Mat {
        let (r, c) = self.shape(x);
        let mut out = self.pool.zeros(r, 1);
        let xs = sl(&self.nodes[x.index()].value);
        if c > 0 {
            for (o, row) in sl_mut(&mut out).iter_mut().zip(xs.chunks_exact(c)) {
                *o = row.iter().sum::<Real>() * factor;
            }
        }
        out
    }

    fn col_reduce(&mut self, x: Var, factor: Real) -> Mat {
        let (_, c) = self.shape(x);
        let mut out = self.pool.zeros(1, c);
        let xs = sl(&self.nodes[x.index()].value);
        let o = sl_mut(&mut out);
        if c > 0 {
            for row in xs.chunks_exact(c) {
                for (o, &v) in o.iter_mut().zip(row) {
                    *o += v;
                }
            }
        }
        o.iter_mut().for_each(|o| *o *= factor);
        out
    }
}

/// The VJPs of every reduction (formulas on the forward methods).
pub(crate) fn vjp(op: &ReduceOp, x: Var, g: &Mat, acc: &mut GradAcc<'_>) {
    let gs = sl(g);
    let (r, c) = acc.dim(x);
    let Some(d) = acc.grad(x) else { return };
    match op {
        ReduceOp::Sum | ReduceOp::Mean => {
            let n = (r * c).max(1) as Real;
            let gv = if matches!(op, ReduceOp::Sum) {
                gs[0]
            } else {
                gs[0] / n
            };
            sl_mut(d).iter_mut().for_each(|d| *d += gv);
        }
        ReduceOp::RowSums | ReduceOp::RowMeans => {
            let f = if matches!(op, ReduceOp::RowSums) {
                1.0
            } else {
                1.0 / c.max(1) as Real
            };
            if c > 0 {
                for (row, &gi) in sl_mut(d).chunks_exact_mut(c).zip(gs) {
                    row.iter_mut().for_each(|d| *d += gi * f);
                }
            }
        }
        ReduceOp::ColSums | ReduceOp::ColMeans => {
            let f = if matches!(op, ReduceOp::ColSums) {
                1.0
            } else {
                1.0 / r.max(1) as Real
            };
            if c > 0 {
                for row in sl_mut(d).chunks_exact_mut(c) {
                    for (d, &gj) in row.iter_mut().zip(gs) {
                        *d += gj * f;
                    }
                }
            }
        }
        ReduceOp::MaxRows(arg) => {
            let d = sl_mut(d);
            for (i, (&j, &gi)) in arg.iter().zip(gs).enumerate() {
                d[i * c + j as usize] += gi;
            }
        }
    }
}

//! Ops that move numbers without arithmetic: gather one column per row (the chosen-action
//! utility), select rows, concatenate, slice columns, reshape. Each VJP routes the
//! gradient back to where the number came from, adding where a number was used twice.

use super::{sl, sl_mut, Op};
use crate::custom::GradAcc;
use crate::{Mat, Tape, Var};

/// Which one-input index op made a node, with its saved state.
#[derive(Debug)]
pub(crate) enum IndexOp {
    /// Saved: the gathered column of each row.
    Gather(Vec<u32>),
    /// Saved: the selected rows.
    SelectRows(Vec<u32>),
    /// Saved: the first column of the slice.
    SliceCols(usize),
    /// Saved: the first row of the slice.
    SliceRows(usize),
    Reshape,
}

/// Which way a concatenation placed its inputs.
#[derive(Clone, Copy, Debug)]
pub(crate) enum ConcatOp {
    /// Side by side: `[X₁ X₂ …]`.
    Cols,
    /// Stacked: `[X₁; X₂; …]`.
    Rows,
}

impl Tape {
    /// `yᵢ = Xᵢ,idx[i]` (r × 1): one column per row, e.g. `Q_i(τ_i, a_i)`.
    /// VJP: `∂L/∂Xᵢ,idx[i] += gᵢ`.
    #[must_use = "ops return a new node"]
    pub fn gather(&mut self, x: Var, idx: &[usize]) -> Var {
        let (r, c) = self.shape(x);
        if idx.len() != r {
            panic!(
                "ovi-tape: `gather`: {} indices for {}",
                idx.len(),
                self.describe(x)
            );
        }
        if let Some((i, &j)) = idx.iter().enumerate().find(|(_, &j)| j >= c) {
            panic!(
                "ovi-tape: `gather`: index {j} in row {i} is out of range for {}",
                self.describe(x)
            );
        }
        let mut out = self.pool.zeros(r, 1);
        let xs = sl(&self.nodes[x.index()].value);
        for (i, (o, &j)) in sl_mut(&mut out).iter_mut().zip(idx).enumerate() {
            *o = xs[i * c + j];
        }
        let saved = if self.tracks(x) {
            idx.iter().map(|&j| j as u32).collect()
        } else {
            Vec::new()
        };
        self.push(out, Op::Index(IndexOp::Gather(saved), x), "gather")
    }

    /// `Y = X[idx, :]` (len(idx) × c); rows may repeat. VJP: `∂L/∂X[idx[k]] += G[k]`.
    #[must_use = "ops return a new node"]
    pub fn select_rows(&mut self, x: Var, idx: &[usize]) -> Var {
        let (r, c) = self.shape(x);
        if let Some(&i) = idx.iter().find(|&&i| i >= r) {
            panic!(
                "ovi-tape: `select_rows`: row {i} is out of range for {}",
                self.describe(x)
            );
        }
        let mut out = self.pool.take(idx.len(), c);
        let xs = sl(&self.nodes[x.index()].value);
        if c > 0 {
            for (orow, &i) in sl_mut(&mut out).chunks_exact_mut(c).zip(idx) {
                orow.copy_from_slice(&xs[i * c..(i + 1) * c]);
            }
        }
        let saved = if self.tracks(x) {
            idx.iter().map(|&i| i as u32).collect()
        } else {
            Vec::new()
        };
        self.push(out, Op::Index(IndexOp::SelectRows(saved), x), "select_rows")
    }

    /// `Y = [X₁ X₂ …]` side by side (equal rows). VJP: each `Xₖ` gets its block of columns of `G`.
    #[must_use = "ops return a new node"]
    pub fn concat_cols(&mut self, xs: &[Var]) -> Var {
        assert!(!xs.is_empty(), "ovi-tape: `concat_cols` of no nodes");
        let r = self.shape(xs[0]).0;
        if let Some(&bad) = xs.iter().find(|&&x| self.shape(x).0 != r) {
            panic!(
                "ovi-tape: `concat_cols`: row counts differ: {} and {}",
                self.describe(xs[0]),
                self.describe(bad)
            );
        }
        let c: usize = xs.iter().map(|&x| self.shape(x).1).sum();
        let mut out = self.pool.take(r, c);
        let o = sl_mut(&mut out);
        let mut off = 0;
        for &x in xs {
            let v = &self.nodes[x.index()].value;
            let cx = v.ncols();
            if cx > 0 {
                for (i, src) in sl(v).chunks_exact(cx).enumerate() {
                    o[i * c + off..i * c + off + cx].copy_from_slice(src);
                }
            }
            off += cx;
        }
        self.push(out, Op::Concat(ConcatOp::Cols, xs.to_vec()), "concat_cols")
    }

    /// `Y = [X₁; X₂; …]` stacked (equal columns). VJP: each `Xₖ` gets its block of rows of `G`.
    #[must_use = "ops return a new node"]
    pub fn concat_rows(&mut self, xs: &[Var]) -> Var {
        assert!(!xs.is_empty(), "ovi-tape: `concat_rows` of no nodes");
        let c = self.shape(xs[0]).1;
        if let Some(&bad) = xs.iter().find(|&&x| self.shape(x).1 != c) {
            panic!(
                "ovi-tape: `concat_rows`: column counts differ: {} and {}",
                self.describe(xs[0]),
                self.describe(bad)
            );
        }
        let r: usize = xs.iter().map(|&x| self.shape(x).0).sum();
        let mut out = self.pool.take(r, c);
        let o = sl_mut(&mut out);
        let mut off = 0;
        for &x in xs {
            let s = sl(&self.nodes[x.index()].value);
            o[off..off + s.len()].copy_from_slice(s);
            off += s.len();
        }
        self.push(out, Op::Concat(ConcatOp::Rows, xs.to_vec()), "concat_rows")
    }

    /// `Y = X[:, start..end]`. VJP: `∂L/∂X[:, start..end] += G`.
    #[must_use = "ops return a new node"]
    pub fn slice_cols(&mut self, x: Var, start: usize, end: usize) -> Var {
        let (r, c) = self.shape(x);
        if start > end || end > c {
            panic!(
                "ovi-tape: `slice_cols`: {start}..{end} is out of range for {}",
                self.describe(x)
            );
        }
        let w = end - start;
        let mut out = self.pool.take(r, w);
        let xs = sl(&self.nodes[x.index()].value);
        if w > 0 {
            for (i, orow) in sl_mut(&mut out).chunks_exact_mut(w).enumerate() {
                orow.copy_from_slice(&xs[i * c + start..i * c + end]);
            }
        }
        self.push(out, Op::Index(IndexOp::SliceCols(start), x), "slice_cols")
    }

    /// `Y = X[start..end, :]`, a block of consecutive rows (one time step of a sequence
    /// stacked time-major). VJP: `∂L/∂X[start..end, :] += G`.
    #[must_use = "ops return a new node"]
    pub fn slice_rows(&mut self, x: Var, start: usize, end: usize) -> Var {
        let (r, c) = self.shape(x);
        if start > end || end > r {
            panic!(
                "ovi-tape: `slice_rows`: {start}..{end} is out of range for {}",
                self.describe(x)
            );
        }
        let mut out = self.pool.take(end - start, c);
        sl_mut(&mut out).copy_from_slice(&sl(&self.nodes[x.index()].value)[start * c..end * c]);
        self.push(out, Op::Index(IndexOp::SliceRows(start), x), "slice_rows")
    }

    /// The same numbers in row-major order as `rows × cols` (e.g. `[B·n, 1] → [B, n]`).
    /// VJP: `G` reshaped back.
    #[must_use = "ops return a new node"]
    pub fn reshape(&mut self, x: Var, rows: usize, cols: usize) -> Var {
        let (r, c) = self.shape(x);
        if r * c != rows * cols {
            panic!(
                "ovi-tape: `reshape`: cannot view {} as {rows}×{cols}",
                self.describe(x)
            );
        }
        let mut out = self.pool.take(rows, cols);
        sl_mut(&mut out).copy_from_slice(sl(&self.nodes[x.index()].value));
        self.push(out, Op::Index(IndexOp::Reshape, x), "reshape")
    }
}

/// The VJPs of the one-input ops in this file (formulas on the forward methods).
pub(crate) fn vjp(op: &IndexOp, x: Var, g: &Mat, acc: &mut GradAcc<'_>) {
    let gs = sl(g);
    let c = acc.dim(x).1;
    let Some(d) = acc.grad(x) else { return };
    let d = sl_mut(d);
    match op {
        IndexOp::Gather(idx) => {
            for (i, (&j, &gi)) in idx.iter().zip(gs).enumerate() {
                d[i * c + j as usize] += gi;
            }
        }
        IndexOp::SelectRows(idx) => {
            if c > 0 {
                for (grow, &i) in gs.chunks_exact(c).zip(idx) {
                    let i = i as usize;
                    for (d, &g) in d[i * c..(i + 1) * c].iter_mut().zip(grow) {
                        *d += g;
                    }
                }
            }
        }
        IndexOp::SliceCols(start) => {
            let w = g.ncols();
            if w > 0 {
                for (i, grow) in gs.chunks_exact(w).enumerate() {
                    for (d, &g) in d[i * c + start..i * c + start + w].iter_mut().zip(grow) {
                        *d += g;
                    }
                }
            }
        }
        IndexOp::SliceRows(start) => {
            for (d, &g) in d[start * c..start * c + gs.len()].iter_mut().zip(gs) {
                *d += g;
            }
        }
        IndexOp::Reshape => {
            for (d, &g) in d.iter_mut().zip(gs) {
                *d += g;
            }
        }
    }
}

/// The VJPs of `concat_cols` and `concat_rows`: each input gets its block of `G`.
pub(crate) fn vjp_concat(op: ConcatOp, xs: &[Var], g: &Mat, acc: &mut GradAcc<'_>) {
    let gs = sl(g);
    match op {
        ConcatOp::Cols => {
            let c = g.ncols();
            let mut off = 0;
            for &x in xs {
                let cx = acc.dim(x).1;
                if let Some(d) = acc.grad(x) {
                    if cx > 0 {
                        for (i, drow) in sl_mut(d).chunks_exact_mut(cx).enumerate() {
                            for (d, &g) in drow.iter_mut().zip(&gs[i * c + off..i * c + off + cx]) {
                                *d += g;
                            }
                        }
                    }
                }
                off += cx;
            }
        }
        ConcatOp::Rows => {
            let mut off = 0;
            for &x in xs {
                let (r, c) = acc.dim(x);
                let len = r * c;
                if let Some(d) = acc.grad(x) {
                    for (d, &g) in sl_mut(d).iter_mut().zip(&gs[off..off + len]) {
                        *d += g;
                    }
                }
                off += len;
            }
        }
    }
}

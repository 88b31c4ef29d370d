//! Matrix products, the only ops whose cost grows faster than their data. All three go
//! through [`crate::flops::gemm`] (which counts their flops and picks the kernel,
//! `crate::dense`); `linear`'s bias goes in with [`crate::flops::gemm_bias`], and every
//! VJP accumulates straight into the gradient buffer (`β = 1`), with no temporary.

use super::sparse::{self, SparseLinear, SparseRows};
use super::ConcatOp;
use super::{sl, sl_mut, Op};
use crate::custom::GradAcc;
use crate::flops::{gemm, gemm_bias};
use crate::{Mat, Tape, Var};
use std::sync::Arc;

/// Which of the two plain products made a node (`Linear`, with its bias, is its own group).
#[derive(Clone, Copy, Debug)]
pub(crate) enum MatMulOp {
    /// `Y = A·B`.
    Plain,
    /// `Y = X·Wᵀ` with a PyTorch-shaped weight.
    RhsTransposed,
}

impl Tape {
    /// `Y = A·B` for `A: m×k`, `B: k×n`. VJP: `∂L/∂A = G·Bᵀ`, `∂L/∂B = Aᵀ·G`.
    #[must_use = "ops return a new node"]
    pub fn matmul(&mut self, a: Var, b: Var) -> Var {
        let ((m, k), (k2, n)) = (self.shape(a), self.shape(b));
        if k != k2 {
            panic!(
                "ovi-tape: `matmul`: inner dimensions differ: {} · {}",
                self.describe(a),
                self.describe(b)
            );
        }
        let mut out = self.pool.take(m, n);
        let (va, vb) = (&self.nodes[a.index()].value, &self.nodes[b.index()].value);
        gemm(1.0, va, vb, 0.0, &mut out);
        self.push(out, Op::MatMul(MatMulOp::Plain, a, b), "matmul")
    }

    /// `Y = X·Wᵀ` for `X: m×k` and a PyTorch-shaped weight `W: n×k`.
    /// VJP: `∂L/∂X = G·W`, `∂L/∂W = Gᵀ·X`.
    #[must_use = "ops return a new node"]
    pub fn matmul_t(&mut self, x: Var, w: Var) -> Var {
        let ((m, k), (n, k2)) = (self.shape(x), self.shape(w));
        if k != k2 {
            panic!(
                "ovi-tape: `matmul_t`: X·Wᵀ needs X's and W's columns equal: {} and {}",
                self.describe(x),
                self.describe(w)
            );
        }
        let mut out = self.pool.take(m, n);
        if let Some((rows, tail)) = self.sparse_input(x, w) {
            self.sparse_product(&rows, tail, w, &mut out, false);
            let op = SparseLinear {
                rows,
                x,
                tail,
                w,
                b: None,
            };
            return self.push(out, Op::SparseLinear(Box::new(op)), "matmul_t_sparse");
        }
        let (vx, vw) = (&self.nodes[x.index()].value, &self.nodes[w.index()].value);
        gemm(1.0, vx, &vw.t(), 0.0, &mut out);
        self.push(out, Op::MatMul(MatMulOp::RhsTransposed, x, w), "matmul_t")
    }

    /// The fused affine map of PyTorch's `nn.Linear`: `Y = X·Wᵀ + 1·bᵀ` for `X: m×k`,
    /// `W: n×k` and a bias row `b: 1×n` (or none).
    /// VJP: `∂L/∂X = G·W`, `∂L/∂W = Gᵀ·X`, `∂L/∂b = 1ᵀ·G` (column sums of `G`).
    #[must_use = "ops return a new node"]
    pub fn linear(&mut self, x: Var, w: Var, b: Option<Var>) -> Var {
        let ((m, k), (n, k2)) = (self.shape(x), self.shape(w));
        if k != k2 {
            panic!(
                "ovi-tape: `linear`: input columns must equal weight columns (weight is out×in): {} and {}",
                self.describe(x),
                self.describe(w)
            );
        }
        if let Some(b) = b {
            if self.shape(b) != (1, n) {
                panic!(
                    "ovi-tape: `linear`: bias must be 1×{n} for {}, got {}",
                    self.describe(w),
                    self.describe(b)
                );
            }
        }
        // The output is `X·Wᵀ` plus the bias in every row: the sparse kernels add into bias
        // rows written first; the dense product adds the bias as it stores (`gemm_bias`).
        let mut out = self.pool.take(m, n);
        if let Some((rows, tail)) = self.sparse_input(x, w) {
            if let Some(b) = b {
                let bias = sl(&self.nodes[b.index()].value);
                for row in sl_mut(&mut out).chunks_exact_mut(n) {
                    row.copy_from_slice(bias);
                }
            }
            self.sparse_product(&rows, tail, w, &mut out, b.is_some());
            let op = SparseLinear {
                rows,
                x,
                tail,
                w,
                b,
            };
            return self.push(out, Op::SparseLinear(Box::new(op)), "linear_sparse");
        }
        let (vx, vw) = (&self.nodes[x.index()].value, &self.nodes[w.index()].value);
        let bias = b.map(|b| sl(&self.nodes[b.index()].value));
        gemm_bias(vx, &vw.t(), bias, &mut out);
        self.push(out, Op::Linear(x, w, b), "linear")
    }

    /// Whether `X·Wᵀ` may run on `x`'s nonzeros (`ops/sparse.rs`): sparse inputs are on,
    /// the product has at least `SPARSE_MIN_OUTPUTS` outputs, the weight is finite, and `x` is data (no gradient of it can be asked for) sparse
    /// enough — or `x = [X T]` was concatenated from such data `X` and any `T`, which then
    /// runs as a dense tail (`[s, q]` of WQMIX's central mixer). The nonzeros are found once
    /// per input and step: a constant read by several networks (the agents' inputs by the
    /// online, target and central agents; the states by every hypernetwork) is scanned once.
    fn sparse_input(&mut self, x: Var, w: Var) -> Option<(Arc<SparseRows>, Option<Var>)> {
        if !self.sparse_inputs || self.nodes[w.index()].value.nrows() < sparse::SPARSE_MIN_OUTPUTS {
            return None;
        }
        // The cheap structural tests first: most products (every hidden layer with a
        // gradient) stop here, before the weight or the input is read.
        let (data, tail) = if !(self.grad_enabled && self.nodes[x.index()].requires_grad) {
            (x, None)
        } else {
            match &self.nodes[x.index()].op {
                Op::Concat(ConcatOp::Cols, parts)
                    if parts.len() == 2 && !self.nodes[parts[0].index()].requires_grad =>
                {
                    (parts[0], Some(parts[1]))
                }
                _ => return None,
            }
        };
        if !sparse::all_finite(&self.nodes[w.index()].value) {
            return None;
        }
        self.nonzeros(data).map(|rows| (rows, tail))
    }

    /// The nonzeros of `x` if it is sparse enough, from this step's cache.
    fn nonzeros(&mut self, x: Var) -> Option<Arc<SparseRows>> {
        if let Some((_, rows)) = self.sparse_cache.iter().find(|(v, _)| *v == x) {
            return rows.clone();
        }
        let rows = SparseRows::of(&self.nodes[x.index()].value).map(Arc::new);
        self.sparse_cache.push((x, rows.clone()));
        rows
    }

    /// `out (+)= [X T]·Wᵀ` on the nonzeros of `X` (and every entry of the tail `T`).
    fn sparse_product(
        &mut self,
        rows: &SparseRows,
        tail: Option<Var>,
        w: Var,
        out: &mut Mat,
        accumulate: bool,
    ) {
        // Scratch from the pool: `Wᵀ` of a 256 × 308 weight is above glibc's mmap threshold.
        let (n, k) = self.nodes[w.index()].value.dim();
        let (mut wt, mut acc) = (self.pool.take(k, n), self.pool.take(1, n));
        let vw = &self.nodes[w.index()].value;
        let tail = tail.map(|t| &self.nodes[t.index()].value);
        sparse::forward(
            rows,
            tail,
            vw,
            out,
            accumulate,
            sl_mut(&mut wt),
            sl_mut(&mut acc),
        );
        self.pool.give(wt);
        self.pool.give(acc);
    }

    /// Turns the sparse-input path of [`Tape::linear`] and [`Tape::matmul_t`] on (the
    /// default) or off; returns the previous setting. Off, every product is dense: the
    /// plain formulation, with the same numbers (`ops/sparse.rs`).
    pub fn set_sparse_inputs(&mut self, on: bool) -> bool {
        std::mem::replace(&mut self.sparse_inputs, on)
    }
}

fn beta(fresh: bool) -> crate::Real {
    if fresh {
        0.0
    } else {
        1.0
    }
}

/// The VJPs of `matmul` and `matmul_t`. A first contribution overwrites its (unzeroed)
/// buffer with `β = 0`.
pub(crate) fn vjp(op: MatMulOp, a: Var, b: Var, g: &Mat, acc: &mut GradAcc<'_>) {
    let (va, vb) = (acc.value(a), acc.value(b));
    match op {
        MatMulOp::Plain => {
            if let Some((d, fresh)) = acc.grad_fresh(a) {
                gemm(1.0, g, &vb.t(), beta(fresh), d);
            }
            if let Some((d, fresh)) = acc.grad_fresh(b) {
                gemm(1.0, &va.t(), g, beta(fresh), d);
            }
        }
        MatMulOp::RhsTransposed => vjp_xwt(a, b, g, acc),
    }
}

/// The VJP of `linear`: that of `X·Wᵀ`, plus the column sums of `G` into the bias.
pub(crate) fn vjp_linear(x: Var, w: Var, b: Option<Var>, g: &Mat, acc: &mut GradAcc<'_>) {
    vjp_xwt(x, w, g, acc);
    if let Some(d) = b.and_then(|b| acc.grad(b)) {
        let d = sl_mut(d);
        for row in sl(g).chunks_exact(d.len()) {
            for (d, &g) in d.iter_mut().zip(row) {
                *d += g;
            }
        }
    }
}

/// The VJP of the sparse-input product `Y = [X T]·Wᵀ + b`: `∂L/∂W = Gᵀ·[X T]` (on `X`'s
/// nonzeros, and densely for the tail's columns), `∂L/∂T = G·W_T` (the tail's columns of
/// `W`) and the column sums of `G` into the bias. `X` is data: no gradient of it.
pub(crate) fn vjp_sparse(s: &SparseLinear, g: &Mat, acc: &mut GradAcc<'_>) {
    let vw = acc.value(s.w);
    let vt = s.tail.map(|t| acc.value(t));
    let ka = vw.ncols() - vt.map_or(0, |t| t.ncols());
    if acc.wants_grad(s.w) {
        // One block's partial sums for the sparse part's columns (`ka × n`).
        let mut part = acc.buffer(ka, vw.nrows());
        if let Some((d, fresh)) = acc.grad_fresh(s.w) {
            sparse::weight_grad(&s.rows, g, d, fresh, sl_mut(&mut part));
            if let Some(vt) = vt {
                let mut dt = d.slice_mut(ndarray::s![.., ka..]);
                gemm(1.0, &g.t(), vt, beta(fresh), &mut dt);
            }
        }
        acc.recycle(part);
    }
    if let Some(t) = s.tail {
        if let Some((d, fresh)) = acc.grad_fresh(t) {
            gemm(1.0, g, &vw.slice(ndarray::s![.., ka..]), beta(fresh), d);
        }
    }
    if let Some(d) = s.b.and_then(|b| acc.grad(b)) {
        let d = sl_mut(d);
        for row in sl(g).chunks_exact(d.len()) {
            for (d, &g) in d.iter_mut().zip(row) {
                *d += g;
            }
        }
    }
}

/// `∂L/∂X = G·W`, `∂L/∂W = Gᵀ·X` for `Y = X·Wᵀ`.
fn vjp_xwt(x: Var, w: Var, g: &Mat, acc: &mut GradAcc<'_>) {
    let (vx, vw) = (acc.value(x), acc.value(w));
    if let Some((d, fresh)) = acc.grad_fresh(x) {
        gemm(1.0, g, vw, beta(fresh), d);
    }
    if let Some((d, fresh)) = acc.grad_fresh(w) {
        gemm(1.0, &g.t(), vx, beta(fresh), d);
    }
}

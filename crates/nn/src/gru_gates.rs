//! The fused gate arithmetic of a GRU cell, as a custom tape op ([`ovi_tape::CustomOp`]):
//! one pass over memory forward and one backward rule, where the chain of plain ops would
//! be a dozen elementwise nodes, each reading and writing the whole batch.
//!
//! The sigmoids and tanhs are `ovi_tape::fastmath`'s vectorisable ones (f32: absolute error
//! ~1e-7; the f64 build uses the standard library's, so gradient checks see exact calculus).

use crate::gru_gates_rows::{backward_rows, forward_rows};
use ovi_tape::{CustomOp, GradAcc, Mat, Real, Recycler, Tape, Var};

/// The GRU cell's gates, given the two affine maps `gi = x·W_ihᵀ + b_ih` and
/// `gh = h·W_hhᵀ + b_hh` (each `B × 3H`, blocks r, z, n) and the previous state `h: B × H`:
///
/// ```text
/// r = σ(gi_r + gh_r)   z = σ(gi_z + gh_z)   n = tanh(gi_n + r ⊙ gh_n)
/// h' = (1 − z) ⊙ n + z ⊙ h
/// ```
///
/// VJP (with `G = ∂L/∂h'`): `∂L/∂h = G ⊙ z`; `dn = G ⊙ (1 − z)`, `dz = G ⊙ (h − n)`;
/// `da_n = dn ⊙ (1 − n²)` gives `∂L/∂gi_n = da_n`, `∂L/∂gh_n = da_n ⊙ r`,
/// `dr = da_n ⊙ gh_n`; then `∂L/∂gi_z = ∂L/∂gh_z = dz ⊙ z(1 − z)` and
/// `∂L/∂gi_r = ∂L/∂gh_r = dr ⊙ r(1 − r)`. Saved: the gates r, z, n (`B × 3H`) and
/// `gh_n` (`B × H`). The backward rule reads neither `gi` nor `gh`, so an unroll may free
/// them once the gates are recorded ([`ovi_tape::Tape::release_value`]); it reads `h`.
#[must_use = "ops return a new node"]
pub fn gru_gates(t: &mut Tape, gi: Var, gh: Var, h: Var) -> Var {
    gru_gates_at(t, gi, 0, gh, h)
}

/// [`gru_gates`] with `gi` the rows `row0 .. row0 + B` of `gi_all` (the input products of
/// every step of an unroll, computed as one matrix product): the same numbers as slicing
/// those rows out first, without copying them forward or adding the slice's gradient back.
#[must_use = "ops return a new node"]
pub fn gru_gates_at(t: &mut Tape, gi_all: Var, row0: usize, gh: Var, h: Var) -> Var {
    let (b, hd) = t.shape(h);
    let (gi_rows, gi_cols) = t.shape(gi_all);
    if gi_cols != 3 * hd || gi_rows < row0 + b || t.shape(gh) != (b, 3 * hd) {
        panic!(
            "ovi-nn: `gru_gates`: needs B×3H rows of gi from row {row0}, gh: B×3H and h: B×H, got {}, {} and {}",
            t.describe(gi_all),
            t.describe(gh),
            t.describe(h)
        );
    }
    let gi = gi_all;
    let mut out = t.buffer(b, hd);
    let mut gates = t.buffer(b, 3 * hd);
    // `gh_n` is kept only where a gradient will flow through this node.
    let tracked = t.tracks(gi) || t.tracks(gh) || t.tracks(h);
    let mut gh_n = if tracked {
        t.buffer(b, hd)
    } else {
        Mat::zeros((0, 0))
    };
    {
        let gis = &data(t.value(gi))[row0 * 3 * hd..(row0 + b) * 3 * hd];
        let (ghs, hs) = (data(t.value(gh)), data(t.value(h)));
        let (o, gt) = (data_mut(&mut out), data_mut(&mut gates));
        forward_rows(gis, ghs, hs, gt, o, hd);
        if tracked {
            for (d, row) in data_mut(&mut gh_n)
                .chunks_exact_mut(hd.max(1))
                .zip(ghs.chunks_exact(3 * hd.max(1)))
            {
                d.copy_from_slice(&row[2 * hd..]);
            }
        }
    }
    // With no gradient to compute, the tape releases the saved state at once.
    t.custom(
        out,
        GruGates {
            parents: [gi, gh, h],
            row0,
            gates,
            gh_n,
        },
    )
}

/// The saved state of one [`gru_gates`] node.
#[derive(Debug)]
struct GruGates {
    /// `[gi, gh, h]` (`gi` may hold more rows than this step's).
    parents: [Var; 3],
    /// This step's first row of `gi`.
    row0: usize,
    /// The gates r, z, n after their nonlinearities, `B × 3H`.
    gates: Mat,
    /// The n block of `gh` (`W_hn h + b_hn`), `B × H`: the reset gate's gradient reads it.
    gh_n: Mat,
}

impl CustomOp for GruGates {
    fn name(&self) -> &'static str {
        "gru_gates"
    }

    fn parents(&self) -> &[Var] {
        &self.parents
    }

    /// The VJP of [`gru_gates`] (formula there).
    fn backward(&self, _y: &Mat, g: &Mat, acc: &mut GradAcc<'_>) {
        let [gi, gh, h] = self.parents;
        let (b, hd) = g.dim();
        let (gs, gt) = (data(g), data(&self.gates));
        let hs = data(acc.value(h));
        // Pre-activation gradients `[da_r, da_z, da_n]` per row, shared by gi and gh
        // (except the n block of gh, which carries the factor r). Every entry is written.
        let mut da = acc.buffer(b, 3 * hd);
        backward_rows(data_mut(&mut da), gs, gt, hs, data(&self.gh_n), hd);
        let das = data(&da);
        if let Some(d) = acc.grad(gi) {
            let rows = self.row0 * 3 * hd..(self.row0 + b) * 3 * hd;
            for (d, &a) in data_mut(d)[rows].iter_mut().zip(das) {
                *d += a;
            }
        }
        if let Some(d) = acc.grad(gh) {
            for ((drow, darow), gtrow) in data_mut(d)
                .chunks_exact_mut(3 * hd)
                .zip(das.chunks_exact(3 * hd))
                .zip(gt.chunks_exact(3 * hd))
            {
                let (d_rz, d_n) = drow.split_at_mut(2 * hd);
                for (d, &a) in d_rz.iter_mut().zip(&darow[..2 * hd]) {
                    *d += a;
                }
                for ((d, &a), &r) in d_n.iter_mut().zip(&darow[2 * hd..]).zip(&gtrow[..hd]) {
                    *d += a * r;
                }
            }
        }
        if let Some(d) = acc.grad(h) {
            for ((drow, grow), gtrow) in data_mut(d)
                .chunks_exact_mut(hd.max(1))
                .zip(gs.chunks_exact(hd.max(1)))
                .zip(gt.chunks_exact(3 * hd.max(1)))
            {
                for ((dv, &gv), &z) in drow.iter_mut().zip(grow).zip(&gtrow[hd..2 * hd]) {
                    *dv += gv * z;
                }
            }
        }
        acc.recycle(da);
    }

    fn release(&mut self, pool: &mut Recycler<'_>) {
        pool.give(std::mem::take(&mut self.gates));
        pool.give(std::mem::take(&mut self.gh_n));
    }
}

/// The contiguous data of a tape matrix (tape values and buffers are standard layout).
fn data(m: &Mat) -> &[Real] {
    m.as_slice().expect("tape matrices are in standard layout")
}

/// The contiguous data of a tape matrix, mutably.
fn data_mut(m: &mut Mat) -> &mut [Real] {
    m.as_slice_mut()
        .expect("tape matrices are in standard layout")
}

//! Fused kernels: several elementwise steps in one pass over memory, with one backward
//! rule, where a chain of small ops would each read and write the whole batch.
//!
//! - `gru_gates`: the gate arithmetic of a GRU cell after its two matrix products.

use super::fastmath::{sigmoid, tanh};
use super::{sl, sl_mut, Acc, Op};
use crate::tape::Node;
use crate::{Mat, Real, Tape, Var};

impl Tape {
    /// The GRU cell's gates, given the two affine maps `gi = x·W_ihᵀ + b_ih` and
    /// `gh = h·W_hhᵀ + b_hh` (each `B × 3H`, blocks r, z, n) and the previous state
    /// `h: B × H`:
    ///
    /// ```text
    /// r = σ(gi_r + gh_r)   z = σ(gi_z + gh_z)   n = tanh(gi_n + r ⊙ gh_n)
    /// h' = (1 − z) ⊙ n + z ⊙ h
    /// ```
    ///
    /// VJP (with `G = ∂L/∂h'`): `∂L/∂h = G ⊙ z`; `dn = G ⊙ (1 − z)`, `dz = G ⊙ (h − n)`;
    /// `da_n = dn ⊙ (1 − n²)` gives `∂L/∂gi_n = da_n`, `∂L/∂gh_n = da_n ⊙ r`,
    /// `dr = da_n ⊙ gh_n`; then `∂L/∂gi_z = ∂L/∂gh_z = dz ⊙ z(1 − z)` and
    /// `∂L/∂gi_r = ∂L/∂gh_r = dr ⊙ r(1 − r)`. Saved: the gates r, z, n.
    #[must_use = "ops return a new node"]
    pub fn gru_gates(&mut self, gi: Var, gh: Var, h: Var) -> Var {
        let (b, hd) = self.shape(h);
        if self.shape(gi) != (b, 3 * hd) || self.shape(gh) != (b, 3 * hd) {
            panic!(
                "ovi-tape: `gru_gates`: needs gi, gh: B×3H and h: B×H, got {}, {} and {}",
                self.describe(gi),
                self.describe(gh),
                self.describe(h)
            );
        }
        let mut out = self.pool.take(b, hd);
        let mut gates = self.pool.take(b, 3 * hd);
        {
            let (gis, ghs, hs) = (
                sl(&self.nodes[gi.index()].value),
                sl(&self.nodes[gh.index()].value),
                sl(&self.nodes[h.index()].value),
            );
            let (o, gt) = (sl_mut(&mut out), sl_mut(&mut gates));
            // Row by row, with every block as its own exact-length slice so the inner loop
            // has no bounds checks and vectorises.
            for ((((a, c), g), hrow), orow) in gis
                .chunks_exact(3 * hd)
                .zip(ghs.chunks_exact(3 * hd))
                .zip(gt.chunks_exact_mut(3 * hd))
                .zip(hs.chunks_exact(hd))
                .zip(o.chunks_exact_mut(hd))
            {
                let (ar, a2) = a.split_at(hd);
                let (az, an) = a2.split_at(hd);
                let (cr, c2) = c.split_at(hd);
                let (cz, cn) = c2.split_at(hd);
                let (gr, g2) = g.split_at_mut(hd);
                let (gz, gn) = g2.split_at_mut(hd);
                // Re-slicing to `..hd` tells the compiler every length, so the loop has no
                // bounds checks and vectorises.
                let (ar, az, an, cr, cz, cn) = (
                    &ar[..hd],
                    &az[..hd],
                    &an[..hd],
                    &cr[..hd],
                    &cz[..hd],
                    &cn[..hd],
                );
                let (gr, gz, gn) = (&mut gr[..hd], &mut gz[..hd], &mut gn[..hd]);
                let (hrow, orow) = (&hrow[..hd], &mut orow[..hd]);
                // Simple passes, each a plain loop over one block (these vectorise).
                for j in 0..hd {
                    gr[j] = ar[j] + cr[j];
                    gz[j] = az[j] + cz[j];
                }
                gr.iter_mut().for_each(|v| *v = sigmoid(*v));
                gz.iter_mut().for_each(|v| *v = sigmoid(*v));
                for j in 0..hd {
                    gn[j] = an[j] + gr[j] * cn[j];
                }
                gn.iter_mut().for_each(|v| *v = tanh(*v));
                for j in 0..hd {
                    orow[j] = gn[j] + gz[j] * (hrow[j] - gn[j]);
                }
            }
        }
        let saved = if self.tracks(gi) || self.tracks(gh) || self.tracks(h) {
            Some(gates)
        } else {
            self.pool.give(gates);
            None
        };
        self.push(out, Op::GruGates(gi, gh, h, saved), "gru_gates")
    }
}

/// The VJP of `gru_gates` (formula on the forward method).
pub(crate) fn vjp(op: &Op, g: &Mat, nodes: &[Node], acc: &mut Acc<'_>) {
    let Op::GruGates(gi, gh, h, Some(gates)) = op else {
        unreachable!("fused::vjp called on {op:?}")
    };
    let (b, hd) = g.dim();
    let (gs, gt) = (sl(g), sl(gates));
    let hs = sl(&nodes[h.index()].value);
    let ghs = sl(&nodes[gh.index()].value);
    // Pre-activation gradients `[da_r, da_z, da_n]` per row, shared by gi and gh (except
    // the n block of gh, which carries the factor r).
    let mut da = vec![0.0 as Real; b * 3 * hd];
    for i in 0..b {
        for j in 0..hd {
            let k = i * 3 * hd;
            let (r, z, n) = (gt[k + j], gt[k + hd + j], gt[k + 2 * hd + j]);
            let gv = gs[i * hd + j];
            let dn = gv * (1.0 - z);
            let dz = gv * (hs[i * hd + j] - n);
            let dan = dn * (1.0 - n * n);
            let dr = dan * ghs[k + 2 * hd + j];
            da[k + j] = dr * r * (1.0 - r);
            da[k + hd + j] = dz * z * (1.0 - z);
            da[k + 2 * hd + j] = dan;
        }
    }
    if let Some(d) = acc.slot(*gi) {
        for (d, &a) in sl_mut(d).iter_mut().zip(&da) {
            *d += a;
        }
    }
    if let Some(d) = acc.slot(*gh) {
        let d = sl_mut(d);
        for i in 0..b {
            let k = i * 3 * hd;
            for j in 0..2 * hd {
                d[k + j] += da[k + j];
            }
            for j in 0..hd {
                d[k + 2 * hd + j] += da[k + 2 * hd + j] * gt[k + j];
            }
        }
    }
    if let Some(d) = acc.slot(*h) {
        for (i, drow) in sl_mut(d).chunks_exact_mut(hd.max(1)).enumerate() {
            for (j, dv) in drow.iter_mut().enumerate() {
                *dv += gs[i * hd + j] * gt[i * 3 * hd + hd + j];
            }
        }
    }
}

//! `GruCell`: PyTorch's `nn.GRUCell`, gate order r, z, n.
//!
//! ```text
//! r  = σ(W_ir x + b_ir + W_hr h + b_hr)
//! z  = σ(W_iz x + b_iz + W_hz h + b_hz)
//! n  = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
//! h' = (1 − z) ⊙ n + z ⊙ h
//! ```
//! `weight_ih` is `[3H, in]` with the r, z, n blocks stacked, `weight_hh` `[3H, H]`, the
//! biases `[3H]`. Note that `b_hn` sits *inside* the reset gate's product.

use crate::init::{uniform, NnRng};
use crate::linear::bias_row;
use crate::store::{Bound, ParamId, ParamStore};
use ndarray::ArrayView2;
use ovi_tape::flops::gemm_bias;
use ovi_tape::{Mat, Real, Tape, Var};

/// A gated recurrent unit cell.
#[derive(Clone, Debug)]
pub struct GruCell {
    /// `weight_ih: 3H × in`.
    pub weight_ih: ParamId,
    /// `weight_hh: 3H × H`.
    pub weight_hh: ParamId,
    /// `bias_ih: 3H`.
    pub bias_ih: ParamId,
    /// `bias_hh: 3H`.
    pub bias_hh: ParamId,
    /// Input width.
    pub in_dim: usize,
    /// Hidden width `H`.
    pub hidden: usize,
}

impl GruCell {
    /// Registers a GRU cell under `prefix` (`rnn.weight_ih`, …), every tensor drawn from
    /// `U(−1/√H, 1/√H)` as PyTorch does.
    pub fn new(
        store: &mut ParamStore,
        prefix: &str,
        in_dim: usize,
        hidden: usize,
        rng: &mut NnRng,
    ) -> Self {
        let k = 1.0 / (hidden as Real).sqrt();
        let h3 = 3 * hidden;
        let weight_ih = store.add(
            &format!("{prefix}.weight_ih"),
            &[h3, in_dim],
            uniform(rng, h3, in_dim, k),
        );
        let weight_hh = store.add(
            &format!("{prefix}.weight_hh"),
            &[h3, hidden],
            uniform(rng, h3, hidden, k),
        );
        let bias_ih = store.add(&format!("{prefix}.bias_ih"), &[h3], uniform(rng, 1, h3, k));
        let bias_hh = store.add(&format!("{prefix}.bias_hh"), &[h3], uniform(rng, 1, h3, k));
        GruCell {
            weight_ih,
            weight_hh,
            bias_ih,
            bias_hh,
            in_dim,
            hidden,
        }
    }

    /// One step `h' = GRU(x, h)` on the tape, for `x: B × in`, `h: B × H`.
    #[must_use = "forward returns the new hidden state"]
    pub fn forward(&self, t: &mut Tape, p: &Bound, x: Var, h: Var) -> Var {
        let gi = t.linear(x, p.var(self.weight_ih), Some(p.var(self.bias_ih)));
        let gh = t.linear(h, p.var(self.weight_hh), Some(p.var(self.bias_hh)));
        // The gate arithmetic is one fused op (`crate::gru_gates`): one pass forward and
        // one backward instead of a dozen elementwise nodes.
        let h2 = crate::gru_gates(t, gi, gh, h);
        // The gates' backward rule reads neither affine map: free their values.
        t.release_value(gi);
        t.release_value(gh);
        h2
    }

    /// One step without a tape (acting): returns `h'`.
    #[must_use = "infer returns the new hidden state"]
    pub fn infer(&self, s: &ParamStore, x: ArrayView2<'_, Real>, h: ArrayView2<'_, Real>) -> Mat {
        let (b, hd) = (x.nrows(), self.hidden);
        let mut gi = Mat::zeros((b, 3 * hd));
        let mut gh = Mat::zeros((b, 3 * hd));
        let (b_ih, b_hh) = (bias_row(s, self.bias_ih), bias_row(s, self.bias_hh));
        gemm_bias(&x, &s.value(self.weight_ih).t(), Some(b_ih), &mut gi);
        gemm_bias(&h, &s.value(self.weight_hh).t(), Some(b_hh), &mut gh);
        let mut out = Mat::zeros((b, hd));
        for i in 0..b {
            for j in 0..hd {
                let r = sigmoid(gi[[i, j]] + gh[[i, j]]);
                let z = sigmoid(gi[[i, hd + j]] + gh[[i, hd + j]]);
                let n = (gi[[i, 2 * hd + j]] + r * gh[[i, 2 * hd + j]]).tanh();
                out[[i, j]] = n + z * (h[[i, j]] - n);
            }
        }
        out
    }
}

fn sigmoid(v: Real) -> Real {
    1.0 / (1.0 + (-v).exp())
}

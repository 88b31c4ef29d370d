//! `Linear`: `y = x·Wᵀ + b`, PyTorch's `nn.Linear` with its names and shapes.

use crate::init::{uniform, NnRng};
use crate::store::{Bound, ParamId, ParamStore};
use ndarray::ArrayView2;
use ovi_tape::flops::gemm_bias;
use ovi_tape::{Mat, Real, Tape, Var};

/// An affine layer with weight `[out, in]` and optional bias `[out]`, named
/// `{prefix}.weight` and `{prefix}.bias`.
#[derive(Clone, Debug)]
pub struct Linear {
    /// The weight `W: out × in`.
    pub weight: ParamId,
    /// The bias `b: out`, if the layer has one.
    pub bias: Option<ParamId>,
    /// Input width.
    pub in_dim: usize,
    /// Output width.
    pub out_dim: usize,
}

impl Linear {
    /// Registers a new layer in `store` with PyTorch's default initialisation,
    /// `U(−1/√in, 1/√in)` for weight and bias.
    pub fn new(
        store: &mut ParamStore,
        prefix: &str,
        in_dim: usize,
        out_dim: usize,
        bias: bool,
        rng: &mut NnRng,
    ) -> Self {
        let k = 1.0 / (in_dim as Real).sqrt();
        let weight = store.add(
            &format!("{prefix}.weight"),
            &[out_dim, in_dim],
            uniform(rng, out_dim, in_dim, k),
        );
        let bias = bias.then(|| {
            store.add(
                &format!("{prefix}.bias"),
                &[out_dim],
                uniform(rng, 1, out_dim, k),
            )
        });
        Linear {
            weight,
            bias,
            in_dim,
            out_dim,
        }
    }

    /// `Y = X·Wᵀ + b` on the tape, as one fused op.
    #[must_use = "forward returns the output node"]
    pub fn forward(&self, t: &mut Tape, p: &Bound, x: Var) -> Var {
        t.linear(x, p.var(self.weight), self.bias.map(|b| p.var(b)))
    }

    /// `Y = X·Wᵀ + b` without a tape (acting, targets): allocates only the output.
    #[must_use = "infer returns the output"]
    pub fn infer(&self, s: &ParamStore, x: ArrayView2<'_, Real>) -> Mat {
        let mut out = Mat::zeros((x.nrows(), self.out_dim));
        self.infer_into(s, x, &mut out);
        out
    }

    /// `out = X·Wᵀ + b` into a caller's buffer of shape `rows × out` (no allocation).
    pub fn infer_into(&self, s: &ParamStore, x: ArrayView2<'_, Real>, out: &mut Mat) {
        assert_eq!(
            (x.ncols(), out.dim()),
            (self.in_dim, (x.nrows(), self.out_dim)),
            "ovi-nn: Linear {}→{}: input {:?}, output buffer {:?}",
            self.in_dim,
            self.out_dim,
            x.dim(),
            out.dim()
        );
        let bias = self.bias.map(|b| bias_row(s, b));
        gemm_bias(&x, &s.value(self.weight).t(), bias, out);
    }
}

/// A bias parameter's values as one row (parameters are stored contiguously).
pub(crate) fn bias_row(s: &ParamStore, b: ParamId) -> &[Real] {
    s.value(b)
        .as_slice()
        .expect("ovi-nn: a bias parameter is one contiguous row")
}

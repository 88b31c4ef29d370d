//! The per-agent utility network of pymarl, `Qᵢ(τᵢ, ·)` (docs/reference/algorithms.md §1):
//! `x = ReLU(fc1(input))`, `h' = GRUCell(x, h)`, `Q = fc2(h')`, parameters shared by all
//! agents (the agent id is part of the input).

use crate::rebuild::{expect_shape, join, linear_from_store};
use crate::ShapeError;
use ndarray::ArrayView2;
use ovi_nn::{init::NnRng, Bound, GruCell, Linear, ParamStore};
use ovi_tape::{Mat, Real, Tape, Var};

/// The recurrent agent network (`fc1`, `rnn`, `fc2`).
#[derive(Clone, Debug)]
pub struct RnnAgent {
    /// `fc1: in → H`.
    pub fc1: Linear,
    /// `rnn: GRUCell(H, H)`.
    pub rnn: GruCell,
    /// `fc2: H → |A|`.
    pub fc2: Linear,
}

impl RnnAgent {
    /// Registers an agent network under `prefix` (`agent` → `agent.fc1.weight`, …; `""` →
    /// `fc1.weight`, …).
    pub fn new(
        store: &mut ParamStore,
        prefix: &str,
        in_dim: usize,
        hidden: usize,
        n_actions: usize,
        rng: &mut NnRng,
    ) -> Self {
        let fc1 = Linear::new(store, &join(prefix, "fc1"), in_dim, hidden, true, rng);
        let rnn = GruCell::new(store, &join(prefix, "rnn"), hidden, hidden, rng);
        let fc2 = Linear::new(store, &join(prefix, "fc2"), hidden, n_actions, true, rng);
        RnnAgent { fc1, rnn, fc2 }
    }

    /// Rebuilds from weights in `store`, inferring input, hidden and action widths.
    pub fn from_store(store: &ParamStore, prefix: &str) -> Result<Self, ShapeError> {
        let fc1 = linear_from_store(store, &join(prefix, "fc1"))?;
        let h = fc1.out_dim;
        let fc2 = linear_from_store(store, &join(prefix, "fc2"))?;
        expect_shape(store, &join(prefix, "fc2.weight"), &[fc2.out_dim, h])?;
        let r = join(prefix, "rnn");
        expect_shape(store, &format!("{r}.weight_ih"), &[3 * h, h])?;
        expect_shape(store, &format!("{r}.weight_hh"), &[3 * h, h])?;
        expect_shape(store, &format!("{r}.bias_ih"), &[3 * h])?;
        expect_shape(store, &format!("{r}.bias_hh"), &[3 * h])?;
        let id = |n: &str| store.id(&format!("{r}.{n}")).expect("checked");
        let rnn = GruCell {
            weight_ih: id("weight_ih"),
            weight_hh: id("weight_hh"),
            bias_ih: id("bias_ih"),
            bias_hh: id("bias_hh"),
            in_dim: h,
            hidden: h,
        };
        Ok(RnnAgent { fc1, rnn, fc2 })
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.fc1.in_dim
    }

    /// Hidden width `H`.
    pub fn hidden(&self) -> usize {
        self.rnn.hidden
    }

    /// Number of actions `|A|`.
    pub fn n_actions(&self) -> usize {
        self.fc2.out_dim
    }

    /// One step on the tape: `(Q: rows × |A|, h': rows × H)`.
    #[must_use = "returns (q, h')"]
    pub fn forward(&self, t: &mut Tape, p: &Bound, inputs: Var, h: Var) -> (Var, Var) {
        let x = self.fc1.forward(t, p, inputs);
        let x = t.relu(x);
        let h2 = self.rnn.forward(t, p, x, h);
        (self.fc2.forward(t, p, h2), h2)
    }

    /// The whole sequence on the tape: `inputs` holds `steps` time steps of `rows` rows each,
    /// stacked time-major (`steps·rows × in`), and `h0: rows × H` is the initial state.
    /// Returns the utilities and hidden states of every step.
    ///
    /// Only `h·W_hhᵀ` is sequential: `fc1` and the GRU's input products of all steps run as
    /// one matrix product each, and `fc2` over all hidden states at once — far fewer and
    /// larger products than stepping [`RnnAgent::forward`] (the same numbers).
    #[must_use = "returns (q per step, h per step)"]
    pub fn unroll(
        &self,
        t: &mut Tape,
        p: &Bound,
        inputs: Var,
        rows: usize,
        h0: Var,
    ) -> (Vec<Var>, Vec<Var>) {
        let steps = t.shape(inputs).0 / rows.max(1);
        let x = self.fc1.forward(t, p, inputs);
        let x = t.relu(x);
        let gi_all = t.linear(x, p.var(self.rnn.weight_ih), Some(p.var(self.rnn.bias_ih)));
        let mut h = h0;
        let mut hs = Vec::with_capacity(steps);
        for k in 0..steps {
            let gh = t.linear(h, p.var(self.rnn.weight_hh), Some(p.var(self.rnn.bias_hh)));
            // Step k's rows of the input products, read in place.
            h = ovi_nn::gru_gates_at(t, gi_all, k * rows, gh, h);
            // The gates saved what their backward rule needs (`gh_n` among it): the
            // recurrent products' values go back to the pool, their gradients still flow.
            t.release_value(gh);
            hs.push(h);
        }
        // Likewise the input products of every step, read only by the gates.
        t.release_value(gi_all);
        let h_all = t.concat_rows(&hs);
        let q_all = self.fc2.forward(t, p, h_all);
        let qs = (0..steps)
            .map(|k| t.slice_rows(q_all, k * rows, (k + 1) * rows))
            .collect();
        (qs, hs)
    }

    /// One step without a tape (acting): `(Q, h')`.
    #[must_use = "returns (q, h')"]
    pub fn infer(
        &self,
        s: &ParamStore,
        inputs: ArrayView2<'_, Real>,
        h: ArrayView2<'_, Real>,
    ) -> (Mat, Mat) {
        let mut x = self.fc1.infer(s, inputs);
        x.mapv_inplace(ovi_tape::scalar::relu);
        let h2 = self.rnn.infer(s, x.view(), h);
        (self.fc2.infer(s, h2.view()), h2)
    }
}

//! Fusing the hypernetworks' first layers. Every hypernetwork of a mixer reads the same
//! state `s`, so their first Linear layers form one wider layer: stacking their weights
//! `[W₁; W₂; …]` turns several narrow matrix products (`S → 32`, `S → 64`, `S → 1`) into
//! one `S → Σ outᵢ` product, which runs much closer to the machine's peak, forward and
//! backward. The numbers are the same as running the layers one by one.

use ovi_nn::{Bound, Linear, Mlp};
use ovi_tape::{Tape, Var};

/// One affine map `x·Wᵀ + b` given by tape nodes (a weight may be a slice of a larger one).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Affine {
    pub weight: Var,
    pub bias: Option<Var>,
}

impl Affine {
    /// The tape nodes of a Linear layer's parameters.
    pub(crate) fn of(l: &Linear, p: &Bound) -> Affine {
        Affine {
            weight: p.var(l.weight),
            bias: l.bias.map(|b| p.var(b)),
        }
    }
}

/// `x·Wₖᵀ + bₖ` for every `k`, computed as one product with the stacked weights; every map
/// must have a bias, or none may.
pub(crate) fn shared_input(t: &mut Tape, x: Var, maps: &[Affine]) -> Vec<Var> {
    if let [m] = maps {
        return vec![t.linear(x, m.weight, m.bias)];
    }
    let weights: Vec<Var> = maps.iter().map(|m| m.weight).collect();
    let w = t.concat_rows(&weights);
    let b = if maps.iter().all(|m| m.bias.is_some()) {
        let biases: Vec<Var> = maps.iter().map(|m| m.bias.expect("checked")).collect();
        Some(t.concat_cols(&biases))
    } else {
        assert!(
            maps.iter().all(|m| m.bias.is_none()),
            "shared_input: mixed biases"
        );
        None
    };
    let y = t.linear(x, w, b);
    let mut start = 0;
    maps.iter()
        .map(|m| {
            let width = t.shape(m.weight).0;
            let out = t.slice_cols(y, start, start + width);
            start += width;
            out
        })
        .collect()
}

/// The rest of an MLP after its first layer's output `first`: ReLU, Linear, ReLU, …
pub(crate) fn mlp_rest(t: &mut Tape, p: &Bound, mlp: &Mlp, first: Var) -> Var {
    let mut h = first;
    for l in &mlp.layers[1..] {
        h = t.relu(h);
        h = l.forward(t, p, h);
    }
    h
}

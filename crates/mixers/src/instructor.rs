//! OVI's optimistic instructors `Q_I^i(s, ·) ∈ R^|A|` (algorithms.md §4; paper Eq. 4–7):
//! one network shared by every agent, conditioned on the *state* (plus, by default, the
//! agent's present observation) and the agent's identity, never on its history.
//! Input `[s, oᵢ, onehot(i)]` (`instructor_input = "state_obs_id"`) or `[s, onehot(i)]`
//! (`"state_id"`); two ReLU hidden layers of 64.

use ovi_nn::{init::NnRng, Bound, Mlp, ParamStore};
use ovi_tape::{Tape, Var};

/// The shared instructor network (`instructor.0`, `.2`, `.4`).
#[derive(Clone, Debug)]
pub struct Instructor {
    /// `in → 64 → 64 → |A|`.
    pub net: Mlp,
}

impl Instructor {
    /// Registers the network for inputs of width `in_dim`.
    pub fn new(
        store: &mut ParamStore,
        prefix: &str,
        in_dim: usize,
        hidden: usize,
        n_actions: usize,
        rng: &mut NnRng,
    ) -> Self {
        Instructor {
            net: Mlp::new(store, prefix, &[in_dim, hidden, hidden, n_actions], rng),
        }
    }

    /// `Q_I^i(s, ·)` for instructor inputs `x: B·n × in` (one row per agent and sample);
    /// `B·n × |A|`.
    #[must_use = "returns the instructor values"]
    pub fn forward(&self, t: &mut Tape, p: &Bound, x: Var) -> Var {
        self.net.forward(t, p, x)
    }
}

//! PyTorch's default initialisation from a seeded RNG.
//!
//! `nn.Linear` draws weight and bias from `U(−1/√fan_in, 1/√fan_in)`; `nn.GRUCell` draws
//! every tensor from `U(−1/√H, 1/√H)`. The numbers differ from PyTorch's (another RNG), the
//! distributions do not.

use ndarray::Array2;
use ovi_tape::{Mat, Real};
use rand::Rng;
use rand_xoshiro::rand_core::SeedableRng;

/// The RNG of the whole stack: small, fast, and reproducible from a `u64` seed.
pub type NnRng = rand_xoshiro::Xoshiro256PlusPlus;

/// A seeded [`NnRng`].
pub fn rng(seed: u64) -> NnRng {
    NnRng::seed_from_u64(seed)
}

/// A `rows × cols` matrix with entries drawn from `U(−bound, bound)`, row-major order.
pub fn uniform(rng: &mut NnRng, rows: usize, cols: usize, bound: Real) -> Mat {
    Array2::from_shape_simple_fn((rows, cols), || rng.random_range(-bound..=bound))
}

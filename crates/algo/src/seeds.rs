//! Every random stream of a run is a pure function of `(seed, stream, counter)`: the
//! environment of episode k, the exploration of episode k, the batch of update u. A run
//! resumed from a checkpoint therefore needs no RNG state, only its counters, and replays
//! exactly what the uninterrupted run would have done.

use rand_xoshiro::rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The independent random streams of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Network initialisation.
    Init,
    /// Training episodes' environment dynamics.
    Env,
    /// Training episodes' ε-greedy choices.
    Explore,
    /// Replay sampling.
    Sample,
    /// Test episodes' environment dynamics.
    TestEnv,
}

/// A well-mixed 64-bit seed for `(seed, stream, k)` (SplitMix64 finaliser).
pub fn derive(seed: u64, stream: Stream, k: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((stream as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(k.wrapping_mul(0x94D0_49BB_1331_11EB));
    for _ in 0..2 {
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

/// An RNG for `(seed, stream, k)`.
pub fn rng(seed: u64, stream: Stream, k: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(derive(seed, stream, k))
}

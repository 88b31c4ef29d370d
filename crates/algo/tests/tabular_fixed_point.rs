//! Tabular OVI's fixed points on the paper's matrix game (docs/reference/algorithms.md §4).
//!
//! Under uniform exploration, agent i's instructor entry for action a sees the rewards of
//! row a, each with probability 1/3. Eq. 4 moves it by `α(r − Q)` when `r ≥ Q` and by
//! `αβ(r − Q)` otherwise, so its fixed point solves `Σ₊ (r − Q) + β Σ₋ (r − Q) = 0`:
//!
//! | entry | rewards | β = 0.1 | β = 0.3 |
//! |---|---|---|---|
//! | a1 | 8, −12, −12 | (8 − 24β)/(1 + 2β) = 4.67 | 0.5 |
//! | a2, a3 | 6, 0, −12 | (6 − 12β)/(1 + 2β) = 4.0 | 1.5 |
//!
//! so at β = 0.1 the instructors still prefer the optimum a1, and at β = 0.3 they do not.
//!
//! **Tolerance.** With a constant step α the entry fluctuates around its fixed point; we
//! average it over the last `M` updates. Linearised, `Q_{k+1} − Q* ≈ (1 − ακ)(Q_k − Q*) +
//! α·g_k` with `κ = P(r ≥ Q*) + β·P(r < Q*)` and `g_k` the zero-mean step noise of variance
//! `σ²`, so the time average has standard deviation ≈ `σ/(κ√M)`, whatever α. The worst entry
//! (a1 at β = 0.3: κ = 0.53, σ² = 28.1) after M ≈ 400 000 updates gives 0.016; the tolerance
//! 0.08 is five of those. The bias of a constant step is O(α) only where the fluctuations
//! reach a reward value (the kinks of Eq. 4); with α = 0.002 the snapshot's standard
//! deviation is ≤ 0.23, and every fixed point is ≥ 1.5 away from the rewards it sees.

use ovi_algo::batch::Batch;
use ovi_algo::buffer::{Episode, Packed};
use ovi_algo::tabular::TabularOvi;
use ovi_envs::EnvSpec;
use ovi_tape::Real;
use rand::Rng;
use rand_xoshiro::rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

const PAYOFF: [[f64; 3]; 3] = [[8.0, -12.0, -12.0], [-12.0, 6.0, 0.0], [-12.0, 0.0, 6.0]];
const ALPHA: f64 = 0.002;
const TOLERANCE: f64 = 0.08;

fn spec() -> EnvSpec {
    EnvSpec {
        n_agents: 2,
        n_actions: 3,
        obs_dim: 1,
        state_dim: 1,
        episode_limit: 1,
    }
}

/// Trains tabular OVI on uniformly random joint actions and returns the instructors'
/// entries averaged over the second half of training, and the final joint table.
fn train_uniform(beta: f64, seed: u64) -> ([[f64; 3]; 2], Vec<f64>) {
    const PER_BATCH: usize = 100;
    const BATCHES: usize = 13_000;
    const BURN_IN: usize = 1_000;
    let one = Episode {
        len: 1,
        n_agents: 2,
        obs: Packed::new(&[0.0; 4]),
        state: Packed::new(&[0.0; 2]),
        avail: Packed::new(&[1.0; 12]),
        actions: vec![0, 0],
        rewards: vec![0.0],
        terminated: true,
        noise: None,
    };
    let template = Batch::from_episodes(&vec![&one; PER_BATCH], spec());
    let mut tab = TabularOvi::new(spec(), ALPHA, beta);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut sum = [[0.0f64; 3]; 2];
    let mut count = 0usize;
    let mut batch = template.clone();
    for k in 0..BATCHES {
        for b in 0..PER_BATCH {
            let (a0, a1) = (rng.random_range(0..3), rng.random_range(0..3));
            batch.actions[0][2 * b] = a0;
            batch.actions[0][2 * b + 1] = a1;
            batch.rewards[[b, 0]] = PAYOFF[a0][a1] as Real;
        }
        tab.train(&batch);
        // Sampling the average every 100 samples is as good as every sample: the
        // correlation time of an entry is ~3000 samples.
        if k >= BURN_IN {
            let inst = tab.instructors();
            for i in 0..2 {
                for a in 0..3 {
                    sum[i][a] += inst[[i, a]] as f64;
                }
            }
            count += 1;
        }
    }
    let mean = sum.map(|r| r.map(|x| x / count as f64));
    (mean, tab.q_jt().iter().map(|&x| x as f64).collect())
}

fn fixed_point(beta: f64) -> (f64, f64) {
    (
        (8.0 - 24.0 * beta) / (1.0 + 2.0 * beta),
        (6.0 - 12.0 * beta) / (1.0 + 2.0 * beta),
    )
}

#[test]
fn the_closed_form_fixed_points_are_the_documented_numbers() {
    let (a1, a2) = fixed_point(0.1);
    assert!((a1 - 4.6667).abs() < 1e-4 && (a2 - 4.0).abs() < 1e-12);
    let (a1, a2) = fixed_point(0.3);
    assert!((a1 - 0.5).abs() < 1e-12 && (a2 - 1.5).abs() < 1e-12);
}

/// The fixed point of Eq. 4 against a uniform partner, found from its definition rather
/// than the closed form: the `Q` at which the expected update vanishes,
/// `Σⱼ wⱼ·(rⱼ − Q) = 0` with `wⱼ = 1` if `rⱼ ≥ Q` else β, by bisection over the payoff row
/// (the left side falls strictly as `Q` rises).
fn fixed_point_by_bisection(row: [f64; 3], beta: f64) -> f64 {
    let drift = |q: f64| -> f64 {
        row.iter()
            .map(|&r| if r >= q { r - q } else { beta * (r - q) })
            .sum()
    };
    let (mut lo, mut hi) = (-20.0, 20.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if drift(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn the_closed_form_solves_the_expected_update_equation() {
    // The closed form of a2/a3 assumes 0 ≤ Q ≤ 6 (the payoff 0 counted at weight β),
    // which holds for β ≤ 1/2; beyond, the payoff 0 is above Q and the fixed point is
    // (6 − 12β)/(2 + β) instead (β = 0.7: −0.889, not the closed form's −1).
    for beta in [0.01, 0.1, 0.3, 0.5] {
        let (a1, a23) = fixed_point(beta);
        let b1 = fixed_point_by_bisection([8.0, -12.0, -12.0], beta);
        let b2 = fixed_point_by_bisection([-12.0, 6.0, 0.0], beta);
        let b3 = fixed_point_by_bisection([-12.0, 0.0, 6.0], beta);
        assert!((a1 - b1).abs() < 1e-9, "β = {beta}: a1 {a1} vs {b1}");
        assert!((a23 - b2).abs() < 1e-9, "β = {beta}: a2 {a23} vs {b2}");
        assert!((a23 - b3).abs() < 1e-9, "β = {beta}: a3 {a23} vs {b3}");
    }
    let beta = 0.7;
    let b2 = fixed_point_by_bisection([-12.0, 6.0, 0.0], beta);
    assert!(
        (b2 - (6.0 - 12.0 * beta) / (2.0 + beta)).abs() < 1e-9,
        "{b2}"
    );
    assert!(
        (fixed_point(beta).1 - b2).abs() > 0.1,
        "the closed form's domain ends at 1/2"
    );
}

#[test]
fn instructor_prefers_a1_under_uniform_partner_at_beta_0_1() {
    let (q, q_jt) = train_uniform(0.1, 1);
    let (a1, a23) = fixed_point(0.1);
    for (i, row) in q.iter().enumerate() {
        assert!(
            (row[0] - a1).abs() < TOLERANCE,
            "agent {i} a1: {} vs {a1}",
            row[0]
        );
        assert!(
            (row[1] - a23).abs() < TOLERANCE,
            "agent {i} a2: {} vs {a23}",
            row[1]
        );
        assert!(
            (row[2] - a23).abs() < TOLERANCE,
            "agent {i} a3: {} vs {a23}",
            row[2]
        );
        assert!(
            row[0] > row[1] && row[0] > row[2],
            "agent {i} prefers a1: {row:?}"
        );
    }
    // Q_jt (Eq. 3 with γ = 0) is an average of a deterministic reward: it is the payoff.
    for (k, &v) in q_jt.iter().enumerate() {
        assert!((v - PAYOFF[k / 3][k % 3]).abs() < 1e-3, "Q_jt[{k}] = {v}");
    }
}

#[test]
fn instructor_no_longer_prefers_a1_at_beta_0_3() {
    let (q, _) = train_uniform(0.3, 2);
    let (a1, a23) = fixed_point(0.3);
    for (i, row) in q.iter().enumerate() {
        assert!(
            (row[0] - a1).abs() < TOLERANCE,
            "agent {i} a1: {} vs {a1}",
            row[0]
        );
        assert!(
            (row[1] - a23).abs() < TOLERANCE,
            "agent {i} a2: {} vs {a23}",
            row[1]
        );
        assert!(
            (row[2] - a23).abs() < TOLERANCE,
            "agent {i} a3: {} vs {a23}",
            row[2]
        );
        assert!(
            row[0] < row[1] && row[0] < row[2],
            "agent {i} prefers a2/a3: {row:?}"
        );
    }
}

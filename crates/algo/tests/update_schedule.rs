//! The update driver's schedule and step, for every deep learner that trains on a plain
//! batch (MAVEN's copy of the schedule is pinned in `maven_structure.rs`):
//!
//! - the hard target copy every `target_update_interval` = 200 episodes: training at
//!   episodes 199, 200, 201 and 400 must leave target ≠ online after 199 (and the target
//!   still the initial networks), target = online after 200, ≠ after 201, = after 400;
//! - one step against clip-then-RMSprop computed here by hand from the gradient of the
//!   total (docs/reference/algorithms.md §1): `ĝ = g·min(1, c/(‖g‖ + 1e-6))`,
//!   `v = (1 − α)ĝ²`, `θ ← θ − lr·ĝ/(√v + ε)`, with the clip active and inactive;
//! - the ties of the weights: ω (QMIX-OVI, Eq. 8) and CW-QMIX's w are 1 only where the
//!   target *beats* the reference value, `y > Q^−(s, â)`: at `y = Q^−(s, â)` exactly the
//!   weight is the low one. (The ties of OVI's wᵢ at δᵢ = 0 and of OW-QMIX's weight at
//!   `Q_tot = y` multiply a squared error that is 0 there, with a gradient 2wδ = 0: which
//!   weight a tie takes cannot change the update, so no test can tell `>=` from `>`.)

mod small_batch;

use ovi_algo::batch::Batch;
use ovi_algo::config::{Algo, LearnerConfig, OmegaRule};
use ovi_algo::learner::inspect::term_gradients;
use ovi_algo::learner::unroll::Unrolled;
use ovi_algo::learner::weights::reference_weight;
use ovi_algo::learner::{factored::Factored, ovi::Ovi, qtran::Qtran, wqmix::Wqmix};
use ovi_algo::learner::{Driver, Learner};
use ovi_nn::ParamStore;
use ovi_tape::{Mat, Real, Tape};
use small_batch::{batch, cfg, spec, N};

fn schedule<L: Learner<Batch = Batch>>(algo: Algo) {
    let mut c = cfg(algo);
    c.target_update_interval = 200;
    let mut d = Driver::<L>::new(&c, spec(), 5);
    let b = batch();
    let initial = d.params().clone();
    assert_eq!(d.target(), d.params(), "{algo:?}: targets start as copies");
    let expect = [(199u64, false), (200, true), (201, false), (400, true)];
    for (episode, equal) in expect {
        d.train(&b, episode).expect("finite");
        assert_eq!(
            d.target() == d.params(),
            equal,
            "{algo:?}: after training at episode {episode}, target == online should be {equal}"
        );
        if episode == 199 {
            assert_eq!(
                d.target(),
                &initial,
                "{algo:?}: no copy before 200 episodes"
            );
            assert_ne!(
                d.params(),
                &initial,
                "{algo:?}: the step moved the online networks"
            );
        }
        let last = if equal {
            episode
        } else {
            d.last_target_update()
        };
        assert_eq!(d.last_target_update(), last, "{algo:?}");
    }
    assert_eq!(d.last_target_update(), 400);
}

#[test]
fn targets_are_copied_every_200_episodes_for_every_learner() {
    schedule::<Factored>(Algo::Vdn);
    schedule::<Factored>(Algo::Qmix);
    schedule::<Factored>(Algo::Qplex);
    schedule::<Wqmix>(Algo::CwQmix);
    schedule::<Wqmix>(Algo::OwQmix);
    schedule::<Qtran>(Algo::Qtran);
    schedule::<Ovi>(Algo::QmixOvi);
    schedule::<Ovi>(Algo::QplexOvi);
}

#[test]
fn a_wrong_schedule_is_told_apart() {
    // Negative control: the same driver copied at 199 (an off-by-one interval of 199)
    // would make target == online after 199; ours does not.
    let mut c = cfg(Algo::Qmix);
    c.target_update_interval = 199;
    let mut d = Driver::<Factored>::new(&c, spec(), 5);
    d.train(&batch(), 199).unwrap();
    assert_eq!(d.target(), d.params(), "interval 199 copies at 199");
}

/// The parameters after one clip-then-RMSprop step on `g` from `theta`, by hand in f64.
fn by_hand(theta: &ParamStore, g: &[Mat], c: &LearnerConfig) -> Vec<Vec<f64>> {
    let norm: f64 = g
        .iter()
        .flat_map(|m| m.iter())
        .map(|&x| (x as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    let coef = (c.grad_clip / (norm + 1e-6)).min(1.0);
    theta
        .iter()
        .zip(g)
        .map(|((_, p), gm)| {
            p.value
                .iter()
                .zip(gm.iter())
                .map(|(&x, &gi)| {
                    let gh = gi as f64 * coef;
                    let v = (1.0 - c.rms_alpha) * gh * gh;
                    x as f64 - c.lr * gh / (v.sqrt() + c.rms_eps)
                })
                .collect()
        })
        .collect()
}

fn max_diff(store: &ParamStore, want: &[Vec<f64>]) -> f64 {
    store
        .iter()
        .zip(want)
        .flat_map(|((_, p), w)| p.value.iter().zip(w).map(|(&a, &b)| (a as f64 - b).abs()))
        .fold(0.0, f64::max)
}

fn one_step(algo: Algo, grad_clip: f64) -> (f64, f64, f64) {
    let mut c = cfg(algo);
    c.grad_clip = grad_clip;
    c.lr = 1e-2;
    let mut d = Driver::<Ovi>::new(&c, spec(), 9);
    let b = batch();
    let theta = d.params().clone();
    let g = term_gradients(&d, &b).unwrap();
    let total = g.term("loss").unwrap().0.clone();
    let want = by_hand(&theta, &total, &c);
    let mut unclipped = c.clone();
    unclipped.grad_clip = f64::INFINITY;
    let want_unclipped = by_hand(&theta, &total, &unclipped);
    let report = d.train(&b, 1).unwrap();
    let norm = g.term("loss").unwrap().global_norm() as f64;
    assert!(
        (report.grad_norm - norm).abs() <= 1e-5 * norm,
        "the report's grad_norm is the pre-clip norm"
    );
    (
        max_diff(d.params(), &want),
        max_diff(d.params(), &want_unclipped),
        norm,
    )
}

#[test]
fn one_step_is_clip_then_rmsprop() {
    // f32 rounds lr·ĝ/(√v + ε) to ~1e-7 of lr; f64 to ~1e-16.
    let tol = if cfg!(feature = "f64") { 1e-12 } else { 1e-6 };
    for algo in [Algo::QmixOvi, Algo::QplexOvi] {
        // Clip active: c = 1e-4 is far below the norm, ĝ ~ ε so the clipped and unclipped
        // steps differ by a large fraction of lr.
        let (d, d_unclipped, norm) = one_step(algo, 1e-4);
        assert!(
            norm > 1e-2,
            "{algo:?}: the clip must be active (norm {norm})"
        );
        assert!(
            d <= tol,
            "{algo:?}: step differs from clip-then-RMSprop by {d:e}"
        );
        assert!(
            d_unclipped > 1e-3,
            "{algo:?}: without the clip the step would be the same"
        );
        // Clip inactive: the same formula with coef 1.
        let (d, _, _) = one_step(algo, 1e9);
        assert!(d <= tol, "{algo:?}: unclipped step differs by {d:e}");
    }
}

/// ω of QMIX-OVI (and CW-QMIX's w, the same rule) at `y = Q^−(s, â)` exactly, just
/// above it and just below it, for samples whose taken joint action differs from `â`,
/// and on a sample whose taken joint action is `â`.
#[test]
fn the_weight_is_one_only_where_the_target_strictly_beats_the_reference() {
    let c = cfg(Algo::QmixOvi);
    let d = Driver::<Ovi>::new(&c, spec(), 2);
    let b = batch();
    let l = d.learner();
    let mut tape = Tape::new();
    let p = d.params().bind(&mut tape);
    let central = l.joint().central_agent();
    let u = Unrolled::new(&mut tape, &p, d.target(), l.agent(), central, false, &b);
    // The reference: every agent's action shifted by one, so no sample takes it.
    let reference: Vec<Vec<usize>> = b
        .actions
        .iter()
        .map(|a| a.iter().map(|&x| (x + 1) % 3).collect())
        .collect();
    let q_ref = l
        .joint()
        .target_at(&mut tape, d.target(), &b, &u, &reference);
    let low: Real = 0.2;
    let w_at = |tape: &mut Tape, y: &Mat, r: &[Vec<usize>]| {
        reference_weight(
            tape,
            d.target(),
            l.joint(),
            &b,
            &u,
            r,
            y,
            low,
            OmegaRule::Either,
        )
    };
    let tie = w_at(&mut tape, &q_ref, &reference);
    assert!(
        tie.iter().all(|&w| w == low),
        "a tie y = Q^-(s, â) must weigh λ: {tie:?}"
    );
    let above = q_ref.mapv(|q| q + q.abs().max(1.0) * 1e-3);
    let w = w_at(&mut tape, &above, &reference);
    assert!(
        w.iter().all(|&w| w == 1.0),
        "y > Q^-(s, â) must weigh 1: {w:?}"
    );
    let below = q_ref.mapv(|q| q - q.abs().max(1.0) * 1e-3);
    let w = w_at(&mut tape, &below, &reference);
    assert!(
        w.iter().all(|&w| w == low),
        "y < Q^-(s, â) must weigh λ: {w:?}"
    );
    // The taken joint action as reference: weight 1 whatever y (even below).
    let q_taken = l
        .joint()
        .target_at(&mut tape, d.target(), &b, &u, &b.actions);
    let below_taken = q_taken.mapv(|q| q - 1.0);
    let w = w_at(&mut tape, &below_taken, &b.actions);
    assert!(
        w.iter().all(|&w| w == 1.0),
        "the suggested joint action weighs 1: {w:?}"
    );
    // One agent of N differing is not the suggested joint action.
    let partial: Vec<Vec<usize>> = b
        .actions
        .iter()
        .map(|a| {
            a.iter()
                .enumerate()
                .map(|(r, &x)| if r % N == 0 { (x + 1) % 3 } else { x })
                .collect()
        })
        .collect();
    let q_partial = l.joint().target_at(&mut tape, d.target(), &b, &u, &partial);
    let w = w_at(&mut tape, &q_partial, &partial);
    assert!(w.iter().all(|&w| w == low), "every agent must match: {w:?}");
}

#[test]
fn the_weight_diagnostic_of_an_all_padding_batch_is_zero_not_nan() {
    use ovi_algo::learner::weights::weight_one_fraction;
    let mut b = batch();
    let w = Mat::from_elem(b.mask.dim(), 1.0);
    assert_eq!(weight_one_fraction(&w, &b), 1.0);
    b.mask.fill(0.0);
    assert_eq!(weight_one_fraction(&w, &b), 0.0);
}

/// A batch without one real step (every mask entry 0) divides no diagnostic by zero: the
/// fractions are 0, not NaN (`max(1)` guards the losses, these guards the fractions).
#[test]
fn ovi_diagnostics_of_an_all_padding_batch_are_zero_not_nan() {
    let mut b = batch();
    b.mask.fill(0.0);
    let mut d = Driver::<Ovi>::new(&cfg(Algo::QmixOvi), spec(), 5);
    let r = d.train(&b, 0).expect("finite");
    for key in ["instructor_agreement", "omega_one_frac"] {
        let v = r
            .diagnostics
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, v)| *v);
        assert_eq!(v, Some(0.0), "{key}");
    }
}

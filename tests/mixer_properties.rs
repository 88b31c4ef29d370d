//! Properties of the value-decomposition mixers, over random parameters, states and
//! utilities: QMIX is monotone in every agent's utility and satisfies IGM; QPLEX satisfies
//! IGM with non-positive advantages and a positive λ.

use ndarray::Array2;
use ovi_mixers::{QMixer, QmixConfig, QplexConfig, QplexMixer};
use ovi_nn::{init, ParamStore};
use ovi_tape::{Mat, Real, Tape};
use proptest::prelude::*;
use rand::Rng;

/// Every joint action of `n` agents with `a` actions each, in lexicographic order.
fn joint_actions(n: usize, a: usize) -> Vec<Vec<usize>> {
    let total = a.pow(n as u32);
    (0..total)
        .map(|mut k| {
            let mut ja = vec![0; n];
            for i in (0..n).rev() {
                ja[i] = k % a;
                k /= a;
            }
            ja
        })
        .collect()
}

fn random_mat(rng: &mut init::NnRng, r: usize, c: usize, scale: Real) -> Mat {
    Array2::from_shape_simple_fn((r, c), || rng.random_range(-scale..scale))
}

/// Per-agent greedy action of a utility table `n × |A|` (first maximum).
fn greedy(utilities: &Mat) -> Vec<usize> {
    utilities
        .rows()
        .into_iter()
        .map(|r| {
            let mut best = 0;
            for (j, &v) in r.iter().enumerate() {
                if v > r[best] {
                    best = j;
                }
            }
            best
        })
        .collect()
}

/// Monotonicity of a mixer at `qs`: every tape derivative `grad` = ∂Q_tot/∂qᵢ ≥ 0, and
/// raising one agent's utility by 0.5 (through `eval`, the forward) never lowers Q_tot.
/// The first violation, in words.
fn monotone_violation(grad: &Mat, eval: impl Fn(&Mat) -> Mat, qs: &Mat) -> Option<String> {
    if let Some(d) = grad.iter().find(|&&d| d < 0.0) {
        return Some(format!("negative ∂Q_tot/∂q: {d}"));
    }
    let base = eval(qs);
    for i in 0..qs.ncols() {
        let mut up = qs.clone();
        up.column_mut(i).mapv_inplace(|v| v + 0.5);
        let raised = eval(&up);
        for r in 0..qs.nrows() {
            let tol = 1e-5 * (1.0 + base[[r, 0]].abs());
            if raised[[r, 0]] < base[[r, 0]] - tol {
                return Some(format!(
                    "Q_tot fell from {} to {} when q_{i} rose",
                    base[[r, 0]],
                    raised[[r, 0]]
                ));
            }
        }
    }
    None
}

/// IGM on one state: `q_tot[k]` is Q_tot of `joints[k]`; the per-agent greedy joint action
/// of `utilities` must reach the maximum.
fn igm_violation(utilities: &Mat, joints: &[Vec<usize>], q_tot: &Mat) -> Option<String> {
    let g = greedy(utilities);
    let k_greedy = joints.iter().position(|ja| *ja == g).unwrap();
    let (k_best, best) =
        q_tot
            .column(0)
            .iter()
            .copied()
            .enumerate()
            .fold((0, Real::NEG_INFINITY), |acc, (k, v)| {
                if v > acc.1 {
                    (k, v)
                } else {
                    acc
                }
            });
    let tol = 1e-5 * (1.0 + best.abs());
    (q_tot[[k_greedy, 0]] < best - tol).then(|| {
        format!(
            "greedy {g:?} gives {} but {:?} gives {best}",
            q_tot[[k_greedy, 0]],
            joints[k_best]
        )
    })
}

/// QPLEX's premises of IGM: every advantage `Q'ᵢ − V'ᵢ ≤ 0` and every λ > 0.
fn qplex_premise_violation(advantage: &Mat, lambda: &Mat) -> Option<String> {
    if advantage.iter().any(|&x| x > 0.0) {
        return Some("an advantage Q'ᵢ − V'ᵢ is positive".into());
    }
    lambda
        .iter()
        .any(|&x| x <= 0.0)
        .then(|| "λ ≤ 0".to_string())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn qmix_is_monotone_in_every_agent_q(
        seed in 0u64..10_000, n in 1usize..5, s in 1usize..7, rows in 1usize..6, layers in 1usize..3,
    ) {
        let mut rng = init::rng(seed);
        let mut store = ParamStore::new();
        let cfg = QmixConfig { hypernet_layers: layers, ..QmixConfig::new(n, s) };
        let mixer = QMixer::new(&mut store, "mixer", cfg, &mut rng);
        let qs = random_mat(&mut rng, rows, n, 3.0);
        let st = random_mat(&mut rng, rows, s, 2.0);

        // From the tape: every ∂Q_tot/∂qᵢ ≥ 0 (rows are independent samples, so the
        // gradient of the sum holds each sample's own derivative).
        let mut t = Tape::new();
        let p = store.bind(&mut t);
        let q = t.variable(qs.clone());
        let sv = t.constant(st.clone());
        let y = mixer.forward(&mut t, &p, q, sv);
        let total = t.sum(y);
        t.backward(total);
        let g = t.grad(q).unwrap().clone();
        let eval = |qv: &Mat| {
            let mut t = Tape::new();
            t.set_grad_enabled(false);
            let p = store.bind(&mut t);
            let (a, b) = (t.constant(qv.clone()), t.constant(st.clone()));
            let y = mixer.forward(&mut t, &p, a, b);
            t.value(y).clone()
        };
        let v = monotone_violation(&g, eval, &qs);
        prop_assert!(v.is_none(), "{}", v.unwrap());
    }

    #[test]
    fn qmix_greedy_joint_action_maximises_q_tot(
        seed in 0u64..10_000, n in 1usize..4, a in 2usize..5, s in 1usize..6,
    ) {
        let mut rng = init::rng(seed);
        let mut store = ParamStore::new();
        let mixer = QMixer::new(&mut store, "mixer", QmixConfig::new(n, s), &mut rng);
        let utilities = random_mat(&mut rng, n, a, 3.0);
        let state = random_mat(&mut rng, 1, s, 2.0);
        let joints = joint_actions(n, a);
        let mut qs = Mat::zeros((joints.len(), n));
        for (k, ja) in joints.iter().enumerate() {
            for i in 0..n {
                qs[[k, i]] = utilities[[i, ja[i]]];
            }
        }
        let states = Mat::from_shape_fn((joints.len(), s), |(_, j)| state[[0, j]]);
        let mut t = Tape::new();
        t.set_grad_enabled(false);
        let p = store.bind(&mut t);
        let (qv, sv) = (t.constant(qs), t.constant(states));
        let y = mixer.forward(&mut t, &p, qv, sv);
        let v = igm_violation(&utilities, &joints, t.value(y));
        prop_assert!(v.is_none(), "{}", v.unwrap());
    }

    #[test]
    fn qplex_greedy_joint_action_maximises_q_tot_with_nonpositive_advantages(
        seed in 0u64..10_000, n in 1usize..4, a in 2usize..5, s in 1usize..6,
        kernels in 1usize..4, layers in 1usize..4,
    ) {
        let mut rng = init::rng(seed);
        let mut store = ParamStore::new();
        let cfg = QplexConfig { num_kernel: kernels, adv_hypernet_layers: layers, ..QplexConfig::new(n, a, s) };
        let mixer = QplexMixer::new(&mut store, "mixer", cfg, &mut rng);
        let utilities = random_mat(&mut rng, n, a, 3.0);
        let state = random_mat(&mut rng, 1, s, 2.0);
        let joints = joint_actions(n, a);
        let rows = joints.len();
        let mut qs = Mat::zeros((rows, n));
        let mut onehot = Mat::zeros((rows, n * a));
        for (k, ja) in joints.iter().enumerate() {
            for i in 0..n {
                qs[[k, i]] = utilities[[i, ja[i]]];
                onehot[[k, i * a + ja[i]]] = 1.0;
            }
        }
        let maxq = Mat::from_shape_fn((rows, n), |(_, i)| {
            utilities.row(i).iter().copied().fold(Real::NEG_INFINITY, Real::max)
        });
        let states = Mat::from_shape_fn((rows, s), |(_, j)| state[[0, j]]);

        let mut t = Tape::new();
        t.set_grad_enabled(false);
        let p = store.bind(&mut t);
        let (qv, sv, av, mv) = (t.constant(qs), t.constant(states), t.constant(onehot), t.constant(maxq));
        // The advantages and λ that the forward pass itself computed.
        let parts = mixer.forward_parts(&mut t, &p, qv, sv, av, mv);
        let v = qplex_premise_violation(t.value(parts.advantage), t.value(parts.lambda));
        prop_assert!(v.is_none(), "{}", v.unwrap());
        let v = igm_violation(&utilities, &joints, t.value(parts.q_tot));
        prop_assert!(v.is_none(), "{}", v.unwrap());
    }
}

#[test]
fn instructor_factored_forward_equals_the_full_input_forward() {
    use ovi_mixers::Instructor;
    let mut rng = init::rng(3);
    let mut store = ParamStore::new();
    let (b, n, s, o) = (4, 3, 6, 5);
    let inst = Instructor::new(&mut store, "instructor", s + o + n, 8, 4, &mut rng);
    let states = random_mat(&mut rng, b, s, 1.0);
    let obs = random_mat(&mut rng, b * n, o, 1.0);
    let full = Mat::from_shape_fn((b * n, s + o + n), |(r, c)| {
        if c < s {
            states[[r / n, c]]
        } else if c < s + o {
            obs[[r, c - s]]
        } else {
            (c - s - o == r % n) as u8 as Real
        }
    });
    let rest = Mat::from_shape_fn((b * n, o + n), |(r, c)| full[[r, s + c]]);
    let mut t = Tape::new();
    let p = store.bind(&mut t);
    let (x, sv, rv) = (t.constant(full), t.constant(states), t.constant(rest));
    let a = inst.forward(&mut t, &p, x);
    let f = inst.forward_factored(&mut t, &p, sv, rv, n);
    let diff = t.value(a) - t.value(f);
    assert!(diff.iter().all(|d| d.abs() < 1e-5), "{diff:?}");
}

#[test]
fn agent_unroll_equals_stepping_forward_values_and_gradients() {
    use ovi_mixers::RnnAgent;
    let mut rng = init::rng(4);
    let mut store = ParamStore::new();
    let (rows, inp, hidden, na, steps) = (6, 5, 4, 3, 4);
    let agent = RnnAgent::new(&mut store, "agent", inp, hidden, na, &mut rng);
    let xs: Vec<Mat> = (0..steps)
        .map(|_| random_mat(&mut rng, rows, inp, 1.0))
        .collect();
    let run = |stacked: bool| {
        let mut t = Tape::new();
        let p = store.bind(&mut t);
        let h0 = t.constant(Mat::zeros((rows, hidden)));
        let qs = if stacked {
            let views: Vec<_> = xs.iter().map(|m| m.view()).collect();
            let x = t.constant(ndarray::concatenate(ndarray::Axis(0), &views).unwrap());
            agent.unroll(&mut t, &p, x, rows, h0).0
        } else {
            let mut h = h0;
            let mut qs = Vec::new();
            for x in &xs {
                let xv = t.constant(x.clone());
                let (q, h2) = agent.forward(&mut t, &p, xv, h);
                qs.push(q);
                h = h2;
            }
            qs
        };
        let all = t.concat_rows(&qs);
        let value = t.value(all).clone();
        let sq = t.square(all);
        let loss = t.sum(sq);
        t.backward(loss);
        (value, store.grads(&t, &p).0)
    };
    let ((v1, g1), (v2, g2)) = (run(true), run(false));
    assert!((&v1 - &v2).iter().all(|d| d.abs() < 1e-6));
    for (a, b) in g1.iter().zip(&g2) {
        assert!((a - b)
            .iter()
            .all(|d| d.abs() < 1e-5 * (1.0 + b.iter().fold(0.0 as Real, |m, x| m.max(x.abs())))));
    }
}

// ------------------------------------------------------------------ tests of the tests
// Each property check above must fail on a case that breaks its property.

#[test]
fn the_monotonicity_check_fails_on_a_mixer_that_subtracts_the_utilities() {
    // Q_tot' = QMIX(q) − 100·Σ qᵢ: decreasing in every qᵢ.
    let mut rng = init::rng(3);
    let mut store = ParamStore::new();
    let mixer = QMixer::new(&mut store, "mixer", QmixConfig::new(3, 4), &mut rng);
    let qs = random_mat(&mut rng, 5, 3, 3.0);
    let st = random_mat(&mut rng, 5, 4, 2.0);
    let broken = |t: &mut Tape, q, s| {
        let p = store.bind(t);
        let y = mixer.forward(t, &p, q, s);
        let sum = t.row_sums(q);
        let down = t.scale(sum, -100.0);
        t.add(y, down)
    };
    let mut t = Tape::new();
    let q = t.variable(qs.clone());
    let sv = t.constant(st.clone());
    let y = broken(&mut t, q, sv);
    let total = t.sum(y);
    t.backward(total);
    let g = t.grad(q).unwrap().clone();
    let eval = |qv: &Mat| {
        let mut t = Tape::new();
        t.set_grad_enabled(false);
        let (a, b) = (t.constant(qv.clone()), t.constant(st.clone()));
        let y = broken(&mut t, a, b);
        t.value(y).clone()
    };
    assert!(monotone_violation(&g, eval, &qs).is_some());
    // The finite-difference half alone catches it too (a tape gradient that lied).
    let zero = Mat::zeros(qs.dim());
    assert!(monotone_violation(&zero, eval, &qs).is_some());
}

#[test]
fn the_igm_check_fails_on_a_value_that_prefers_the_worst_joint_action() {
    // Q_tot = −Σ qᵢ: the per-agent greedy joint action is the worst one.
    let utilities = Mat::from_shape_vec((2, 3), vec![1.0, -0.5, 0.2, 0.3, 2.0, -1.0]).unwrap();
    let joints = joint_actions(2, 3);
    let q_tot = Mat::from_shape_fn((joints.len(), 1), |(k, _)| {
        -(0..2).map(|i| utilities[[i, joints[k][i]]]).sum::<Real>()
    });
    assert!(igm_violation(&utilities, &joints, &q_tot).is_some());
    // And it passes on VDN, Σ qᵢ.
    let vdn = q_tot.mapv(|v| -v);
    assert!(igm_violation(&utilities, &joints, &vdn).is_none());
}

#[test]
fn the_qplex_premise_check_fails_on_advantages_built_from_a_wrong_maximum() {
    // Feeding the per-agent *minimum* as max_q_i makes Q'ᵢ − V'ᵢ positive for every
    // agent not at its minimum: the check must say so (it reads the forward's own
    // advantages, so a forward computing them wrongly is caught).
    let (n, a, s) = (2, 3, 4);
    let mut rng = init::rng(11);
    let mut store = ParamStore::new();
    let mixer = QplexMixer::new(&mut store, "mixer", QplexConfig::new(n, a, s), &mut rng);
    let utilities = random_mat(&mut rng, n, a, 3.0);
    let joints = joint_actions(n, a);
    let rows = joints.len();
    let mut qs = Mat::zeros((rows, n));
    let mut onehot = Mat::zeros((rows, n * a));
    for (k, ja) in joints.iter().enumerate() {
        for i in 0..n {
            qs[[k, i]] = utilities[[i, ja[i]]];
            onehot[[k, i * a + ja[i]]] = 1.0;
        }
    }
    let minq = Mat::from_shape_fn((rows, n), |(_, i)| {
        utilities
            .row(i)
            .iter()
            .copied()
            .fold(Real::INFINITY, Real::min)
    });
    let state = random_mat(&mut rng, 1, s, 2.0);
    let states = Mat::from_shape_fn((rows, s), |(_, j)| state[[0, j]]);
    let mut t = Tape::new();
    t.set_grad_enabled(false);
    let p = store.bind(&mut t);
    let (qv, sv, av, mv) = (
        t.constant(qs),
        t.constant(states),
        t.constant(onehot),
        t.constant(minq),
    );
    let parts = mixer.forward_parts(&mut t, &p, qv, sv, av, mv);
    let v = qplex_premise_violation(t.value(parts.advantage), t.value(parts.lambda));
    assert!(v.is_some_and(|m| m.contains("advantage")));
    // A λ ≤ 0 is caught as well.
    let adv = Mat::from_elem((1, n), -1.0);
    let lam = Mat::from_shape_vec((1, n), vec![0.5, 0.0]).unwrap();
    assert!(qplex_premise_violation(&adv, &lam).is_some_and(|m| m.contains('λ')));
}

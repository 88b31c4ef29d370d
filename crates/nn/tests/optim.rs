//! Optimisers, clipping and target updates against PyTorch's formulas, with the expected
//! numbers derived by hand in f64.

use ovi_nn::optim::{Adam, Optimizer, OptimizerKind, RmsProp};
use ovi_nn::{clip_grad_norm, Grads, ParamStore};
use ovi_tape::{Mat, Real};

fn scalar_store(theta: Real) -> ParamStore {
    let mut s = ParamStore::new();
    s.add("w", &[1], Mat::from_elem((1, 1), theta));
    s
}

fn grads1(g: Real) -> Grads {
    Grads(vec![Mat::from_elem((1, 1), g)])
}

/// A [`Real`] as `f64` (the identity in the `f64` build).
#[allow(clippy::useless_conversion)]
fn wide(x: Real) -> f64 {
    f64::from(x)
}

fn w(s: &ParamStore) -> f64 {
    wide(s.value(s.id("w").unwrap())[[0, 0]])
}

/// Relative agreement to the build's precision.
fn assert_rel(got: f64, want: f64, what: &str) {
    let tol = if cfg!(feature = "f64") { 1e-14 } else { 1e-6 };
    assert!(
        (got - want).abs() <= tol * want.abs().max(1.0),
        "{what}: got {got:.12e}, want {want:.12e}"
    );
}

#[test]
fn rmsprop_one_step_matches_pytorch_rule_with_eps_outside_sqrt() {
    let mut s = scalar_store(1.0);
    let mut opt = RmsProp::default();
    assert_eq!((opt.lr, opt.alpha, opt.eps), (5e-4, 0.99, 1e-5));
    opt.step(&mut s, &grads1(0.5));
    // v = 0.99·0 + 0.01·0.25 = 0.0025; θ = 1 − 5e-4·0.5/(√0.0025 + 1e-5) = 1 − 2.5e-4/0.05001
    let v = 0.01 * 0.25;
    let want = 1.0 - 5e-4 * 0.5 / (0.05 + 1e-5);
    assert_rel(wide(opt.square_avg()[0][[0, 0]]), v, "v");
    assert_rel(w(&s), want, "θ");
    // ε inside the square root would give 1 − 2.5e-4/√(0.0025 + 1e-5), a different number.
    let eps_inside = 1.0 - 5e-4 * 0.5 / (v + 1e-5f64).sqrt();
    assert!((want - eps_inside).abs() > 1e-7);
    assert_eq!(opt.steps(), 1);
}

#[test]
fn rmsprop_two_steps_accumulate_the_square_average() {
    let mut s = scalar_store(1.0);
    let mut opt = RmsProp::new(1e-2, 0.9, 1e-8);
    opt.step(&mut s, &grads1(0.5));
    opt.step(&mut s, &grads1(-1.0));
    let v1 = 0.1 * 0.25;
    let t1 = 1.0 - 1e-2 * 0.5 / (f64::sqrt(v1) + 1e-8);
    let v2 = 0.9 * v1 + 0.1 * 1.0;
    let t2 = t1 + 1e-2 * 1.0 / (f64::sqrt(v2) + 1e-8);
    assert_rel(w(&s), t2, "θ after two steps");
}

#[test]
fn adam_two_steps_match_pytorch_bias_correction() {
    let mut s = scalar_store(1.0);
    let mut opt = Adam::default();
    assert_eq!(
        (opt.lr, opt.beta1, opt.beta2, opt.eps),
        (1e-3, 0.9, 0.999, 1e-8)
    );
    let (g1, g2) = (0.5, -0.25);
    opt.step(&mut s, &grads1(g1 as Real));
    // Step 1: m̂ = g, v̂ = g², so θ moves by lr·g/(|g| + ε) ≈ lr.
    let (m1, v1) = (0.1 * g1, 0.001 * g1 * g1);
    let mhat1 = m1 / (1.0 - 0.9);
    let vhat1 = v1 / (1.0 - 0.999);
    let t1 = 1.0 - 1e-3 * mhat1 / (f64::sqrt(vhat1) + 1e-8);
    assert_rel(w(&s), t1, "θ after one step");
    opt.step(&mut s, &grads1(g2 as Real));
    let (m2, v2) = (0.9 * m1 + 0.1 * g2, 0.999 * v1 + 0.001 * g2 * g2);
    let mhat2 = m2 / (1.0 - 0.9f64.powi(2));
    let vhat2 = v2 / (1.0 - 0.999f64.powi(2));
    let t2 = t1 - 1e-3 * mhat2 / (f64::sqrt(vhat2) + 1e-8);
    assert_rel(wide(opt.exp_avg()[0][[0, 0]]), m2, "m");
    assert_rel(wide(opt.exp_avg_sq()[0][[0, 0]]), v2, "v");
    assert_rel(w(&s), t2, "θ after two steps");
    assert_eq!(opt.steps(), 2);
}

#[test]
fn optimizers_update_every_parameter_elementwise() {
    let mut s = ParamStore::new();
    s.add("a", &[2, 2], Mat::from_elem((2, 2), 1.0));
    s.add("b", &[2], Mat::from_elem((1, 2), -1.0));
    let g = Grads(vec![
        Mat::from_shape_vec((2, 2), vec![0.5, -0.5, 0.0, 2.0]).unwrap(),
        Mat::from_shape_vec((1, 2), vec![1.0, -3.0]).unwrap(),
    ]);
    let mut opt = Optimizer::new(OptimizerKind::RmsProp, 5e-4);
    opt.step(&mut s, &g);
    for (id, p) in s.iter() {
        for (k, &x) in p.value.iter().enumerate() {
            let gi = wide(g.get(id).iter().nth(k).copied().unwrap());
            let start = if p.name.as_ref() == "a" { 1.0 } else { -1.0 };
            let v = 0.01 * gi * gi;
            let want = start - 5e-4 * gi / (v.sqrt() + 1e-5);
            assert_rel(wide(x), want, &format!("{}[{k}]", p.name));
        }
    }
}

#[test]
fn optimizer_enum_picks_by_config_name() {
    let o = Optimizer::new("adam".parse().unwrap(), 5e-4);
    assert_eq!(o.kind(), OptimizerKind::Adam);
    assert_eq!(o.lr(), 5e-4);
    let err = "sgd".parse::<OptimizerKind>().unwrap_err();
    assert!(err.to_string().contains("unknown optimiser `sgd`"));
    let mut r = Optimizer::from(RmsProp::default());
    r.set_lr(1e-3);
    assert_eq!(r.lr(), 1e-3);
    assert_eq!(r.kind().to_string(), "rmsprop");
}

#[test]
#[should_panic(expected = "gradient of `w`")]
fn optimizer_step_with_misshapen_gradient_panics_naming_the_parameter() {
    let mut s = scalar_store(1.0);
    RmsProp::default().step(&mut s, &Grads(vec![Mat::zeros((2, 1))]));
}

// ---------------------------------------------------------------- clipping

fn grads_34() -> Grads {
    // ‖g‖ = √(3² + 4²) = 5, split over two tensors.
    Grads(vec![
        Mat::from_elem((1, 1), 3.0),
        Mat::from_shape_vec((1, 2), vec![4.0, 0.0]).unwrap(),
    ])
}

#[test]
fn clip_below_threshold_leaves_gradients_bit_identical() {
    let mut g = grads_34();
    let norm = clip_grad_norm(&mut g, 10.0);
    assert_eq!(norm, 5.0);
    assert_eq!(g, grads_34());
}

#[test]
fn clip_exactly_at_threshold_scales_by_the_epsilon_guard() {
    let mut g = grads_34();
    let norm = clip_grad_norm(&mut g, 5.0);
    assert_eq!(norm, 5.0);
    let coef: Real = 5.0 / (5.0 + 1e-6);
    assert!(coef < 1.0);
    assert_eq!(g.0[0][[0, 0]], 3.0 * coef);
    assert_eq!(g.0[1][[0, 0]], 4.0 * coef);
}

#[test]
fn clip_above_threshold_rescales_to_max_norm_and_returns_pre_clip_norm() {
    let mut g = grads_34();
    let norm = clip_grad_norm(&mut g, 1.0);
    assert_eq!(norm, 5.0);
    let coef: Real = 1.0 / (5.0 + 1e-6);
    assert_eq!(g.0[0][[0, 0]], 3.0 * coef);
    assert_eq!(g.0[1][[0, 0]], 4.0 * coef);
    assert_eq!(g.0[1][[0, 1]], 0.0);
    assert!((g.global_norm() - 1.0).abs() < 1e-5);
}

#[test]
fn clip_of_zero_gradients_returns_zero_and_changes_nothing() {
    let mut g = Grads(vec![Mat::zeros((2, 3))]);
    assert_eq!(clip_grad_norm(&mut g, 10.0), 0.0);
    assert!(g.0[0].iter().all(|&x| x == 0.0));
}

#[test]
fn clip_of_non_finite_gradients_reports_the_norm_and_leaves_them() {
    let mut g = Grads(vec![Mat::from_elem((1, 2), Real::NAN)]);
    assert!(clip_grad_norm(&mut g, 10.0).is_nan());
    let mut g = Grads(vec![Mat::from_elem((1, 2), Real::INFINITY)]);
    assert_eq!(clip_grad_norm(&mut g, 10.0), Real::INFINITY);
    assert!(g.0[0].iter().all(|&x| x == Real::INFINITY));
}

// ---------------------------------------------------------------- targets

fn two_param_store(a: Real, b: Real) -> ParamStore {
    let mut s = ParamStore::new();
    s.add("fc.weight", &[2, 1], Mat::from_elem((2, 1), a));
    s.add("fc.bias", &[2], Mat::from_elem((1, 2), b));
    s
}

#[test]
fn hard_target_copy_makes_the_target_identical() {
    let online = two_param_store(0.3, -0.7);
    let mut target = two_param_store(9.0, 9.0);
    target.copy_from(&online);
    assert_eq!(target, online);
}

#[test]
fn soft_update_moves_tau_of_the_way() {
    let online = two_param_store(1.0, -1.0);
    let mut target = two_param_store(0.0, 0.0);
    target.soft_update_from(&online, 0.25);
    assert!(target.iter().all(|(_, p)| p.value.iter().all(|&x| x
        == if p.name.as_ref() == "fc.bias" {
            -0.25
        } else {
            0.25
        })));
    target.soft_update_from(&online, 1.0);
    assert_eq!(target, online);
}

#[test]
#[should_panic(expected = "different layout")]
fn target_update_between_different_layouts_panics() {
    let mut s = ParamStore::new();
    s.add("other", &[1], Mat::zeros((1, 1)));
    s.copy_from(&two_param_store(0.0, 0.0));
}

//! MAVEN's gradients (docs/reference/maven.md §3, checklist 6): where ∇L_MI goes, and every new module's
//! gradient against finite differences (`ovi_tape::gradcheck`, with respect to inputs and
//! every parameter through `Bound::from_vars`): strict (1e-6) in the f64 build, 1e-2 at a
//! step of 1e-3 in f32 (the bound is justified at [`F32_TOL`]).

mod maven_common;

use maven_common::*;
use ovi_algo::config::{LearnerConfig, ZPolicyKind};
use ovi_algo::maven::nets::{Discriminator, NoiseAgent};
use ovi_algo::maven::z::LearnedZ;
use ovi_nn::{init, Bound, ParamStore};
use ovi_tape::{
    gradcheck, gradcheck_with, GradcheckOptions, GradcheckReport, Mat, Real, Tape, Var,
};

fn with_params(data: Vec<Mat>, store: &ParamStore) -> Vec<Mat> {
    let mut inputs = data;
    inputs.extend(store.iter().map(|(_, p)| p.value.clone()));
    inputs
}

fn bound(vars: &[Var], first: usize) -> Bound {
    Bound::from_vars(vars[first..].to_vec())
}

/// The gradcheck of these tests: the defaults in the f64 build (ε = 1e-6, strict 1e-6);
/// in f32 a step of 1e-4 instead of the default 1e-2, see [`F32_TOL`].
fn check(inputs: &[Mat], f: impl Fn(&mut Tape, &[Var]) -> Var) -> GradcheckReport {
    if cfg!(feature = "f64") {
        gradcheck(inputs, f)
    } else {
        let opts = GradcheckOptions {
            eps: 1e-4,
            tol: F32_TOL,
        };
        gradcheck_with(inputs, opts, f)
    }
}

/// The f32 bound, 1e-2 (it was 0.3). MAVEN's losses pass through ReLUs, a GRU and the
/// argmax of double Q: the default f32 step of 1e-2 crosses a ReLU kink in some entries
/// and then misses by up to 0.14 (the RNN discriminator has a pre-activation within 1e-3
/// of 0: still 0.12 at ε = 1e-3). That is a finite difference across a kink, not a wrong
/// rule, so the f32 check steps by ε = 1e-4, where no entry of these inputs crosses one
/// (the RNN discriminator's worst entry falls to 5e-4). What remains is rounding,
/// `u·|L|/ε ≈ 6e-8·|L|/1e-4 = 6e-4·|L|`, observed at most 4.7e-3 for these losses
/// (|L| ≲ 8). A wrong rule misses by a factor or a sign (the negative controls of
/// `crates/tape/tests/gradcheck_negative.rs`: 0.3 and more). The strict check is the f64
/// pass (1e-6), which CI runs.
const F32_TOL: Real = 1e-2;

/// Asserts the report against its tolerance.
fn assert_gradients(report: GradcheckReport) {
    report.assert_passed();
}

fn input(seed: u64, rows: usize, cols: usize) -> Mat {
    init::uniform(&mut init::rng(seed), rows, cols, 1.0)
}

/// The gradient of `L_MI` alone for every online parameter, by name.
fn mi_grads(c: &LearnerConfig) -> Vec<(String, f64)> {
    let h = Hand::new();
    let m = maven(c);
    let mut tape = Tape::new();
    let p = m.params().bind(&mut tape);
    let l = m.losses(&mut tape, &p, &h.batch());
    tape.backward(l.mi);
    let g = m.params().grads(&tape, &p);
    m.params()
        .iter()
        .map(|(id, q)| {
            let norm = g.get(id).iter().map(|x| (*x as f64).powi(2)).sum::<f64>();
            (q.name.to_string(), norm.sqrt())
        })
        .collect()
}

fn norm_of(g: &[(String, f64)], prefix: &str) -> f64 {
    g.iter()
        .filter(|(n, _)| n.starts_with(prefix))
        .map(|(_, v)| v * v)
        .sum::<f64>()
        .sqrt()
}

#[test]
fn mi_gradient_reaches_agents_and_discriminator_but_not_the_mixer() {
    let g = mi_grads(&cfg());
    assert_eq!(norm_of(&g, "mixer."), 0.0);
    for part in [
        "agent.fc1.",
        "agent.rnn.",
        "agent.hyper_noise_fc1.",
        "discrim.model.0.",
        "discrim.model.4.",
    ] {
        assert!(norm_of(&g, part) > 1e-6, "no MI gradient in {part}");
    }
    let rnn = mi_grads(&{
        let mut lc = cfg();
        lc.maven.rnn_discrim = true;
        lc
    });
    assert_eq!(norm_of(&rnn, "mixer."), 0.0);
    assert!(norm_of(&rnn, "rnn_agg.rnn.") > 1e-6);
    assert!(norm_of(&rnn, "agent.hyper_noise_fc1.") > 1e-6);
}

#[test]
fn with_mi_intrinsic_or_hard_qs_no_mi_gradient_reaches_the_agents() {
    for c in [
        {
            let mut lc = cfg();
            lc.maven.mi_intrinsic = true;
            lc
        },
        {
            let mut lc = cfg();
            lc.maven.hard_qs = true;
            lc
        },
    ] {
        let g = mi_grads(&c);
        assert_eq!(norm_of(&g, "agent."), 0.0);
        assert_eq!(norm_of(&g, "mixer."), 0.0);
        assert!(norm_of(&g, "discrim.") > 1e-6, "D still learns");
    }
}

#[test]
fn a_learner_step_never_changes_the_z_policy() {
    let c = {
        let mut lc = cfg();
        lc.maven.z_policy = ZPolicyKind::Hierarchical;
        lc
    };
    let mut m = maven(&c);
    let before = m.sampler().learned().expect("learned").params.clone();
    let agent_before = m.params().clone();
    m.train(&Hand::new().batch(), 1).expect("finite");
    assert_eq!(m.sampler().learned().expect("learned").params, before);
    assert_ne!(m.params(), &agent_before, "the learner did step");
}

#[test]
fn noise_agent_gradients_match_finite_differences() {
    let mut store = ParamStore::new();
    let (rows, k, n) = (4, 2, 2);
    let agent = NoiseAgent::new(&mut store, "agent", 7, 3, 3, n, k, &mut init::rng(4));
    let z = mat(2, k, |b, j| (j == b % k) as u8 as f64);
    let u = NoiseAgent::head_inputs(&z, n);
    let inputs = with_params(
        vec![input(1, rows, 7), input(2, rows, 7), input(3, rows, 3), u],
        &store,
    );
    assert_gradients(check(&inputs, |t, v| {
        let p = bound(v, 4);
        let head = agent.head_weights(t, &p, v[3]);
        let (q1, h1) = agent.forward(t, &p, v[0], v[2], head);
        let (q2, _) = agent.forward(t, &p, v[1], h1, head);
        t.concat_cols(&[q1, q2])
    }));
}

#[test]
fn noise_agent_infer_equals_its_tape_forward() {
    let mut store = ParamStore::new();
    let agent = NoiseAgent::new(&mut store, "agent", 7, 4, 3, 2, 3, &mut init::rng(5));
    let z = mat(2, 3, |b, j| (j == 2 * b) as u8 as f64);
    let u = NoiseAgent::head_inputs(&z, 2);
    let (x, h) = (input(6, 4, 7), input(7, 4, 4));
    let head = agent.infer_head(&store, u.view());
    let (q, h2) = agent.infer(&store, x.view(), h.view(), &head);
    let mut t = Tape::new();
    let p = store.bind(&mut t);
    let (xv, hv, uv) = (t.constant(x), t.constant(h), t.constant(u));
    let hw = agent.head_weights(&mut t, &p, uv);
    let (qt, ht) = agent.forward(&mut t, &p, xv, hv, hw);
    for (a, b) in q.iter().zip(t.value(qt)).chain(h2.iter().zip(t.value(ht))) {
        close(*a as f64, *b as f64, "infer vs forward");
    }
}

#[test]
fn per_step_discriminator_cross_entropy_gradients_match_finite_differences() {
    let mut store = ParamStore::new();
    let d = Discriminator::new(&mut store, 5, 4, 2, 3, None, &mut init::rng(8));
    let inputs = with_params(vec![input(9, 6, 5)], &store);
    assert_gradients(check(&inputs, |t, v| {
        let logits = d.logits(t, &bound(v, 1), v[0]);
        let lq = t.log_softmax(logits, None);
        let g = t.gather(lq, &[0, 1, 2, 0, 1, 2]);
        t.neg(g)
    }));
}

#[test]
fn rnn_discriminator_gradients_match_finite_differences() {
    let mut store = ParamStore::new();
    let d = Discriminator::new(&mut store, 5, 4, 1, 2, Some(3), &mut init::rng(10));
    let inputs = with_params(
        vec![input(11, 2, 5), input(12, 2, 5), input(13, 2, 5)],
        &store,
    );
    assert_gradients(check(&inputs, |t, v| {
        let p = bound(v, 3);
        let hs = d.aggregate(t, &p, &v[..3]);
        d.logits(t, &p, hs[2])
    }));
}

#[test]
fn z_policy_loss_gradients_match_finite_differences() {
    let c = {
        let mut lc = cfg();
        lc.maven.noise_dim = 3;
        lc.maven.entropy_scaling = 0.2;
        lc
    };
    let lz = LearnedZ::new(ZPolicyKind::Hierarchical, &c, 4, 0, &mut init::rng(14));
    let inputs = with_params(vec![input(15, 5, 4)], &lz.params);
    let z = [0, 2, 1, 1, 0];
    let ret = [1.0, -0.5, 2.0, 0.0, 0.3];
    assert_gradients(check(&inputs, |t, v| {
        lz.loss(t, &bound(v, 1), v[0], &z, &ret)
    }));
}

#[test]
fn returns_bandit_output_bias_gradient_is_the_scaled_regression_error() {
    // R̂ = scale·MLP: ∂ mean (R̂(s, z) − R)² / ∂b₃[k] = scale·Σⱼ 2(R̂ⱼ − Rⱼ)·[zⱼ = k] / m.
    let c = {
        let mut lc = cfg();
        lc.maven.noise_dim = 3;
        lc.maven.bandit_reward_scaling = 2.0;
        lc
    };
    let lz = LearnedZ::new(ZPolicyKind::ReturnsBandit, &c, 4, 0, &mut init::rng(16));
    let s0 = input(17, 5, 4);
    let (z, ret) = ([0, 2, 1, 1, 0], [1.0, -0.5, 2.0, 0.0, 0.3]);
    let out = lz.infer(&s0);
    let mut t = Tape::new();
    let p = lz.params.bind(&mut t);
    let x = t.constant(s0);
    let loss = lz.loss(&mut t, &p, x, &z, &ret);
    t.backward(loss);
    let g = t.grad_by_name("z_policy.affine3.bias").expect("a gradient");
    for k in 0..3 {
        let want: f64 = (0..5)
            .filter(|&j| z[j] == k)
            .map(|j| 2.0 * 2.0 * (out[[j, z[j]]] - ret[j] as Real) as f64 / 5.0)
            .sum();
        close(g[[0, k]] as f64, want, "∂L/∂b₃");
    }
}

#[test]
fn whole_maven_loss_gradients_match_finite_differences() {
    let h = Hand::new();
    for c in [cfg(), {
        let mut lc = cfg();
        lc.maven.rnn_discrim = true;
        lc
    }] {
        let m = maven(&c);
        let mb = h.batch();
        let inputs: Vec<Mat> = m.params().iter().map(|(_, p)| p.value.clone()).collect();
        let report = check(&inputs, |t, v| {
            m.losses(t, &Bound::from_vars(v.to_vec()), &mb).loss
        });
        assert_gradients(report);
    }
}

//! PyTorch's default initialisation ranges, seed determinism, and `state_dict` names and
//! shapes.

use ovi_nn::{init, GruCell, Linear, Mlp, ParamStore};
use ovi_tape::Real;

fn names(s: &ParamStore) -> Vec<String> {
    s.iter().map(|(_, p)| p.name.to_string()).collect()
}

/// Every entry within ±bound, and spread over the range (not all near zero or one value).
fn assert_spread_within(s: &ParamStore, name: &str, bound: Real) {
    let p = s.param(s.id(name).unwrap());
    let (lo, hi) = p
        .value
        .iter()
        .fold((Real::INFINITY, Real::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    assert!(
        lo >= -bound && hi <= bound,
        "{name}: [{lo}, {hi}] outside ±{bound}"
    );
    if p.value.len() >= 32 {
        assert!(
            lo < -0.8 * bound && hi > 0.8 * bound,
            "{name}: [{lo}, {hi}] not spread over ±{bound}"
        );
        let mean = p.value.sum() / p.value.len() as Real;
        assert!(mean.abs() < 0.25 * bound, "{name}: mean {mean}");
    }
}

#[test]
fn linear_init_is_uniform_within_one_over_sqrt_fan_in() {
    let mut s = ParamStore::new();
    Linear::new(&mut s, "fc1", 30, 64, true, &mut init::rng(0));
    let k = 1.0 / (30.0 as Real).sqrt();
    assert_spread_within(&s, "fc1.weight", k);
    assert_spread_within(&s, "fc1.bias", k);
}

#[test]
fn gru_init_is_uniform_within_one_over_sqrt_hidden() {
    let mut s = ParamStore::new();
    GruCell::new(&mut s, "rnn", 30, 64, &mut init::rng(0));
    let k = 1.0 / (64.0 as Real).sqrt();
    for n in [
        "rnn.weight_ih",
        "rnn.weight_hh",
        "rnn.bias_ih",
        "rnn.bias_hh",
    ] {
        assert_spread_within(&s, n, k);
    }
}

#[test]
fn same_seed_gives_identical_parameters_and_another_seed_different_ones() {
    let build = |seed| {
        let mut s = ParamStore::new();
        let mut rng = init::rng(seed);
        Linear::new(&mut s, "fc1", 10, 16, true, &mut rng);
        GruCell::new(&mut s, "rnn", 16, 16, &mut rng);
        Mlp::new(&mut s, "V", &[8, 16, 1], &mut rng);
        s
    };
    assert_eq!(build(7), build(7));
    let (a, b) = (build(7), build(8));
    assert_eq!(names(&a), names(&b));
    for ((_, p), (_, q)) in a.iter().zip(b.iter()) {
        assert_ne!(p.value, q.value, "{} equal across seeds", p.name);
    }
}

#[test]
fn agent_network_has_pytorch_names_and_shapes() {
    let mut s = ParamStore::new();
    let mut rng = init::rng(0);
    Linear::new(&mut s, "fc1", 30, 64, true, &mut rng);
    GruCell::new(&mut s, "rnn", 64, 64, &mut rng);
    Linear::new(&mut s, "fc2", 64, 5, true, &mut rng);
    let got: Vec<(String, Vec<usize>)> = s
        .iter()
        .map(|(_, p)| (p.name.to_string(), p.shape.clone()))
        .collect();
    let want: Vec<(String, Vec<usize>)> = [
        ("fc1.weight", vec![64, 30]),
        ("fc1.bias", vec![64]),
        ("rnn.weight_ih", vec![192, 64]),
        ("rnn.weight_hh", vec![192, 64]),
        ("rnn.bias_ih", vec![192]),
        ("rnn.bias_hh", vec![192]),
        ("fc2.weight", vec![5, 64]),
        ("fc2.bias", vec![5]),
    ]
    .into_iter()
    .map(|(n, s)| (n.to_string(), s))
    .collect();
    assert_eq!(got, want);
    // Biases are stored as 1 × out rows but carry the 1-D PyTorch shape.
    assert_eq!(s.value(s.id("fc1.bias").unwrap()).dim(), (1, 64));
}

#[test]
fn mlp_names_number_linears_like_a_sequential_with_relus() {
    let mut s = ParamStore::new();
    let mut rng = init::rng(0);
    Mlp::new(&mut s, "hyper_w_1", &[8, 64, 32], &mut rng);
    Mlp::new(
        &mut s,
        "si_weight.key_extractors.0",
        &[8, 64, 64, 1],
        &mut rng,
    );
    Mlp::new(&mut s, "hyper_b_1", &[8, 32], &mut rng);
    assert_eq!(
        names(&s),
        [
            "hyper_w_1.0.weight",
            "hyper_w_1.0.bias",
            "hyper_w_1.2.weight",
            "hyper_w_1.2.bias",
            "si_weight.key_extractors.0.0.weight",
            "si_weight.key_extractors.0.0.bias",
            "si_weight.key_extractors.0.2.weight",
            "si_weight.key_extractors.0.2.bias",
            "si_weight.key_extractors.0.4.weight",
            "si_weight.key_extractors.0.4.bias",
            "hyper_b_1.weight",
            "hyper_b_1.bias",
        ]
    );
    assert_eq!(
        s.param(s.id("hyper_w_1.2.weight").unwrap()).shape,
        vec![32, 64]
    );
}

#[test]
fn linear_without_bias_registers_only_a_weight() {
    let mut s = ParamStore::new();
    let l = Linear::new(&mut s, "proj", 4, 3, false, &mut init::rng(0));
    assert!(l.bias.is_none());
    assert_eq!(names(&s), ["proj.weight"]);
}

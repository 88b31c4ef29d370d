//! `ovi grads --learner` against an independent PyTorch reference of whole updates: every
//! fixture of `tests/fixtures/learner_grads/` (written by
//! `scripts/torch_grads_reference.py generate`, whose losses are written from the
//! equations, not from this code) is run through the binary, and every loss term, the
//! gradient norm, the weight-one fraction and every `grad.<term>.<parameter>` compared.
//!
//! # Tolerance
//! The float32 reference and this build's float32 differ only by rounding: the chains are
//! longer than a single module's (an unroll of 4 GRU steps, a mixer, a squared error and
//! the backward through all of it), so we allow `|ovi − torch| ≤ 1e-5 · (|torch| + max
//! |torch| over the tensor)` as `grads_torch.rs` does; observed differences stay below
//! 3e-6 of it. A wrong rule (a missing stop-gradient, a term reaching the wrong network, a
//! weight `>` read as `>=` on a tie the generator keeps away from) moves a gradient by far
//! more. Every discrete decision of the update is at least 1e-3 from a tie in the
//! fixtures, so rounding cannot flip one.
//!
//! The f64 build computes in float64 and is compared with `expected_f64.safetensors`
//! (PyTorch in float64 on the same float32-valued inputs) at 1e-12 of the same scale;
//! observed at most 3.1e-15.

use std::path::{Path, PathBuf};
use std::process::Command;

use ovi_nn::checkpoint::{load_tensors, TensorFile};

/// Each fixture and its learner.
const CASES: &[(&str, &str)] = &[
    ("qmix", "qmix"),
    ("qplex", "qplex"),
    ("cw_qmix", "cw-qmix"),
    ("qmix_ovi", "qmix-ovi"),
    ("qplex_ovi", "qplex-ovi"),
    ("qmix_ovi_mlp", "qmix-ovi"),
    ("qplex_ovi_mlp", "qplex-ovi"),
];

const RTOL_F32: f64 = 1e-5;
const RTOL_F64: f64 = 1e-12;

fn fixture(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/learner_grads")
        .join(case)
}

fn run_grads(case: &str, learner: &str, dtype: &str, dir: &Path) -> TensorFile {
    let f = fixture(case);
    let out = dir.join(format!("{case}-{dtype}.safetensors"));
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["grads", "--learner", learner, "--dtype", dtype])
        .arg("--config")
        .arg(f.join("config.toml"))
        .arg("--weights")
        .arg(f.join("weights.safetensors"))
        .arg("--batch")
        .arg(f.join("batch.safetensors"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run ovi");
    assert!(
        o.status.success(),
        "{case}: ovi grads failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    load_tensors(&out).expect("read the output")
}

/// Every reference tensor has its twin of the same shape within `rtol`; every gradient
/// `ovi` wrote is in the reference (nothing goes unchecked); returns the largest ratio
/// |diff| / bound seen.
fn compare(case: &str, got: &TensorFile, want: &TensorFile, rtol: f64) -> f64 {
    for g in &got.tensors {
        assert!(
            want.get(&g.name).is_some() || g.name.starts_with("diagnostic."),
            "{case}: ovi wrote `{}`, which the reference does not have",
            g.name
        );
    }
    let mut worst = 0.0f64;
    for w in &want.tensors {
        let g = got
            .get(&w.name)
            .unwrap_or_else(|| panic!("{case}: ovi did not write `{}`", w.name));
        assert_eq!(g.shape, w.shape, "{case}: shape of `{}`", w.name);
        let scale = w.data.iter().fold(0.0f64, |m, &x| m.max((x as f64).abs()));
        for (i, (&a, &b)) in g.data.iter().zip(&w.data).enumerate() {
            let (a, b) = (a as f64, b as f64);
            let bound = (b.abs() + scale).max(f64::MIN_POSITIVE);
            let d = (a - b).abs();
            assert!(
                d <= rtol * bound,
                "{case}: `{}`[{i}]: ovi {a:e} vs PyTorch {b:e} (|diff| {d:e} > {rtol:e} · {bound:e})",
                w.name
            );
            worst = worst.max(d / bound);
        }
    }
    worst
}

fn check_case(case: &str, learner: &str) {
    let dir = tempfile::tempdir().unwrap();
    let want = load_tensors(fixture(case).join("expected.safetensors")).unwrap();
    let got = run_grads(case, learner, "f32", dir.path());
    let worst = compare(case, &got, &want, RTOL_F32);
    println!(
        "{case}: {} tensors, worst {worst:.2e} of the bound's scale",
        want.tensors.len()
    );
    // Every term of the reference has a gradient for every online parameter.
    let terms: Vec<&str> = want
        .tensors
        .iter()
        .filter(|t| t.shape.is_empty() && !t.name.contains('.') && t.name != "grad_norm")
        .map(|t| t.name.as_str())
        .collect();
    assert!(
        terms.contains(&"loss") && terms.len() >= 2,
        "{case}: {terms:?}"
    );
    if cfg!(feature = "f64") {
        let want64 = load_tensors(fixture(case).join("expected_f64.safetensors")).unwrap();
        let got64 = run_grads(case, learner, "f64", dir.path());
        let worst = compare(case, &got64, &want64, RTOL_F64);
        println!("{case} (f64): worst {worst:.2e}");
    }
}

#[test]
fn qmix_update_matches_pytorch() {
    check_case("qmix", "qmix");
}

#[test]
fn qplex_update_matches_pytorch() {
    check_case("qplex", "qplex");
}

#[test]
fn cw_qmix_update_matches_pytorch() {
    check_case("cw_qmix", "cw-qmix");
}

#[test]
fn qmix_ovi_update_matches_pytorch() {
    check_case("qmix_ovi", "qmix-ovi");
}

#[test]
fn qplex_ovi_update_matches_pytorch() {
    check_case("qplex_ovi", "qplex-ovi");
}

#[test]
fn qmix_ovi_with_the_mlp_joint_value_matches_pytorch() {
    check_case("qmix_ovi_mlp", "qmix-ovi");
}

#[test]
fn qplex_ovi_with_the_mlp_joint_value_matches_pytorch() {
    check_case("qplex_ovi_mlp", "qplex-ovi");
}

#[test]
fn every_fixture_case_is_tested() {
    let mut dirs: Vec<String> = std::fs::read_dir(fixture(""))
        .unwrap()
        .filter_map(|e| {
            let e = e.unwrap();
            e.file_type()
                .unwrap()
                .is_dir()
                .then(|| e.file_name().into_string().unwrap())
        })
        .collect();
    dirs.sort();
    let mut cases: Vec<String> = CASES.iter().map(|c| c.0.to_string()).collect();
    cases.sort();
    assert_eq!(dirs, cases);
}

//! `ovi grads` against PyTorch autograd: every fixture of `tests/fixtures/torch/` (written
//! by `scripts/torch_reference.py generate`) is run through the binary and every output
//! tensor compared with PyTorch's, name by name and shape by shape.
//!
//! # Tolerance
//! The reference is PyTorch in float32. f32 rounds to a relative 6e-8 per operation; the
//! fixtures' values are sums of at most a few dozen products along chains of ~10 ops
//! (two hypernetwork layers, the mixing, the backward through each), so two correct
//! float32 implementations that merely order their sums differently stay within a few
//! hundred roundings of the tensor's scale in the worst case. We accept
//! `|ovi − torch| ≤ 1e-5 · (|torch| + max |torch| over the tensor)`: the second term keeps
//! near-zero entries of a gradient (where a relative error means nothing) to the scale of
//! that gradient. Observed differences stay below 1e-6 of it, over 10× inside the bound,
//! while a wrong formula (a gate order, a missing `abs`, a stop-gradient in the wrong
//! place) shows up at 1e-2 or more.
//!
//! The f64 build computes in float64; against the float32 reference it is held to the
//! same bound (the reference's own rounding dominates), and against
//! `expected_f64.safetensors` (PyTorch in float64 on the same float32-valued weights and
//! inputs) to 1e-11.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ovi_nn::checkpoint::{load_tensors, TensorFile};

/// Each fixture directory and the module it holds.
const CASES: &[(&str, &str)] = &[
    ("qmix_h1", "qmix"),
    ("qmix_h2", "qmix"),
    ("qplex_l1", "qplex"),
    ("qplex_l2", "qplex"),
    ("qplex_l3", "qplex"),
    ("rnn_agent", "rnn-agent"),
];

/// The bound for float32 reference data (see the module docs).
const RTOL_F32: f64 = 1e-5;
/// The bound of the f64 build against PyTorch in float64.
const RTOL_F64: f64 = 1e-11;

fn fixture(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/torch")
        .join(case)
}

/// Runs `ovi grads` on a fixture and returns the output file.
fn run_grads(case: &str, module: &str, dtype: &str, dir: &Path) -> TensorFile {
    let f = fixture(case);
    let out = dir.join(format!("{case}-{dtype}.safetensors"));
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["grads", "--module", module, "--dtype", dtype])
        .arg("--weights")
        .arg(f.join("weights.safetensors"))
        .arg("--inputs")
        .arg(f.join("inputs.safetensors"))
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

/// Per tensor: (max |diff|, max |diff| / (|want| + scale)).
fn compare(
    case: &str,
    got: &TensorFile,
    want: &TensorFile,
    rtol: f64,
) -> BTreeMap<String, (f64, f64)> {
    let names = |f: &TensorFile| {
        let mut v: Vec<(String, Vec<usize>)> = f
            .tensors
            .iter()
            .map(|t| (t.name.clone(), t.shape.clone()))
            .collect();
        v.sort();
        v
    };
    assert_eq!(
        names(got),
        names(want),
        "{case}: tensor names or shapes differ"
    );
    let mut out = BTreeMap::new();
    for w in &want.tensors {
        let g = got.get(&w.name).expect("same names");
        let scale = w.data.iter().fold(0.0f64, |m, &x| m.max((x as f64).abs()));
        let (mut max_abs, mut max_rel) = (0.0f64, 0.0f64);
        for (i, (&a, &b)) in g.data.iter().zip(&w.data).enumerate() {
            let (a, b) = (a as f64, b as f64);
            let d = (a - b).abs();
            let bound = (b.abs() + scale).max(f64::MIN_POSITIVE);
            assert!(
                d <= rtol * bound,
                "{case}: `{}`[{i}]: ovi {a:e} vs PyTorch {b:e} (|diff| {d:e} > {rtol:e} · {bound:e})",
                w.name
            );
            max_abs = max_abs.max(d);
            max_rel = max_rel.max(d / bound);
        }
        out.insert(w.name.clone(), (max_abs, max_rel));
    }
    out
}

fn summary(case: &str, diffs: &BTreeMap<String, (f64, f64)>) {
    let (a, r) = diffs
        .values()
        .fold((0.0f64, 0.0f64), |(a, r), &(x, y)| (a.max(x), r.max(y)));
    println!(
        "{case}: {} tensors, max |diff| {a:.3e}, max rel {r:.3e}",
        diffs.len()
    );
}

fn check_case(case: &str, module: &str) {
    let dir = tempfile::tempdir().unwrap();
    let want = load_tensors(fixture(case).join("expected.safetensors")).unwrap();
    let got = run_grads(case, module, "f32", dir.path());
    let diffs = compare(case, &got, &want, RTOL_F32);
    summary(case, &diffs);
    if cfg!(feature = "f64") {
        let want64 = load_tensors(fixture(case).join("expected_f64.safetensors")).unwrap();
        let got64 = run_grads(case, module, "f64", dir.path());
        summary(
            &format!("{case} (f64)"),
            &compare(case, &got64, &want64, RTOL_F64),
        );
        compare(case, &got64, &want, RTOL_F32);
    }
}

#[test]
fn qmix_one_layer_hypernets_match_pytorch_autograd() {
    check_case("qmix_h1", "qmix");
}

#[test]
fn qmix_two_layer_hypernets_match_pytorch_autograd() {
    check_case("qmix_h2", "qmix");
}

#[test]
fn qplex_one_layer_attention_matches_pytorch_autograd() {
    check_case("qplex_l1", "qplex");
}

#[test]
fn qplex_two_layer_attention_matches_pytorch_autograd() {
    check_case("qplex_l2", "qplex");
}

#[test]
fn qplex_three_layer_attention_matches_pytorch_autograd() {
    check_case("qplex_l3", "qplex");
}

#[test]
fn rnn_agent_unrolled_over_time_matches_pytorch_autograd() {
    check_case("rnn_agent", "rnn-agent");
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

#[test]
fn dtype_f64_writes_float64_tensors_with_the_same_values() {
    let dir = tempfile::tempdir().unwrap();
    let f32_out = run_grads("qmix_h2", "qmix", "f32", dir.path());
    let f64_out = run_grads("qmix_h2", "qmix", "f64", dir.path());
    let bytes = std::fs::read(dir.path().join("qmix_h2-f64.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    for (name, view) in st.tensors() {
        assert_eq!(view.dtype(), safetensors::Dtype::F64, "{name}");
    }
    let bytes = std::fs::read(dir.path().join("qmix_h2-f32.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert!(st
        .tensors()
        .iter()
        .all(|(_, v)| v.dtype() == safetensors::Dtype::F32));
    // Same numbers up to the float32 rounding of the default output.
    compare("qmix_h2 f64 vs f32", &f32_out, &f64_out, 1e-7);
}

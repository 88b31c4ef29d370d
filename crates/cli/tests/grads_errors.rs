//! `ovi grads` on bad input: every damaged file of this corpus exits with status 2, names
//! each problem tensor (or the file) with what was expected and what was found, and
//! writes no output file.

use std::path::{Path, PathBuf};
use std::process::Command;

use ovi_nn::checkpoint::{load_tensors, save_tensors, NamedTensor};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

fn fixture(case: &str, file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/torch")
        .join(case)
        .join(file)
}

fn tensors(case: &str, file: &str) -> Vec<NamedTensor> {
    load_tensors(fixture(case, file)).unwrap().into_tensors()
}

/// A temp dir with (possibly edited) copies of a fixture's weights and inputs.
struct Setup {
    dir: tempfile::TempDir,
    module: &'static str,
}

impl Setup {
    fn new(
        case: &str,
        module: &'static str,
        edit_weights: impl FnOnce(&mut Vec<NamedTensor>),
        edit_inputs: impl FnOnce(&mut Vec<NamedTensor>),
    ) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let mut w = tensors(case, "weights.safetensors");
        let mut i = tensors(case, "inputs.safetensors");
        edit_weights(&mut w);
        edit_inputs(&mut i);
        save_tensors(dir.path().join("w.safetensors"), &w).unwrap();
        save_tensors(dir.path().join("i.safetensors"), &i).unwrap();
        Setup { dir, module }
    }

    fn path(&self, f: &str) -> PathBuf {
        self.dir.path().join(f)
    }

    /// Runs `ovi grads` and returns (exit status, stderr).
    fn run(&self) -> (i32, String) {
        self.run_with(&self.path("w.safetensors"), &self.path("i.safetensors"))
    }

    fn run_with(&self, weights: &Path, inputs: &Path) -> (i32, String) {
        let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
            .args(["grads", "--module", self.module])
            .arg("--weights")
            .arg(weights)
            .arg("--inputs")
            .arg(inputs)
            .arg("--out")
            .arg(self.path("g.safetensors"))
            .output()
            .unwrap();
        (
            o.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    }

    /// Exit status 2, every `needle` in the message, no output file (nor a temporary one).
    fn assert_rejected(&self, needles: &[&str]) -> String {
        let (code, err) = self.run();
        self.assert_failed(code, &err, needles);
        err
    }

    fn assert_failed(&self, code: i32, err: &str, needles: &[&str]) {
        assert_eq!(code, 2, "exit status; stderr:\n{err}");
        for n in needles {
            assert!(err.contains(n), "`{n}` not in the message:\n{err}");
        }
        let left: Vec<_> = std::fs::read_dir(self.dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .filter(|n| n.starts_with("g.") || n.starts_with(".g."))
            .collect();
        assert!(
            left.is_empty(),
            "output written despite the error: {left:?}"
        );
    }
}

fn remove(v: &mut Vec<NamedTensor>, name: &str) {
    let before = v.len();
    v.retain(|t| t.name != name);
    assert_eq!(v.len() + 1, before, "{name} not in the fixture");
}

fn replace(v: &mut [NamedTensor], name: &str, shape: Vec<usize>) {
    let t = v.iter_mut().find(|t| t.name == name).unwrap();
    t.data = vec![0.25; shape.iter().product()];
    t.shape = shape;
}

fn keep(_: &mut Vec<NamedTensor>) {}

#[test]
fn the_unedited_fixture_is_accepted() {
    let s = Setup::new("qmix_h2", "qmix", keep, keep);
    let (code, err) = s.run();
    assert_eq!(code, 0, "{err}");
    assert!(s.path("g.safetensors").is_file());
}

#[test]
fn missing_weight_is_named_with_its_expected_shape() {
    let s = Setup::new("qmix_h2", "qmix", |w| remove(w, "hyper_b_1.bias"), keep);
    s.assert_rejected(&["missing tensor `hyper_b_1.bias`", "[8]", "w.safetensors"]);
}

#[test]
fn missing_agent_weight_is_named() {
    let s = Setup::new("rnn_agent", "rnn-agent", |w| remove(w, "rnn.bias_hh"), keep);
    s.assert_rejected(&["missing tensor `rnn.bias_hh`", "[18]"]);
}

#[test]
fn missing_input_is_named_with_its_expected_shape() {
    let s = Setup::new("qmix_h2", "qmix", keep, |i| remove(i, "states"));
    s.assert_rejected(&[
        "missing tensor `states`",
        "[4, 6]",
        "[B, S]",
        "i.safetensors",
    ]);
}

#[test]
fn missing_qplex_inputs_are_all_named() {
    let s = Setup::new("qplex_l1", "qplex", keep, |i| {
        remove(i, "actions");
        remove(i, "max_q_i");
    });
    s.assert_rejected(&[
        "2 problems",
        "missing tensor `actions` (expected shape [4, 9]",
        "missing tensor `max_q_i` (expected shape [4, 3]",
    ]);
}

#[test]
fn wrong_input_width_names_the_tensor_and_both_shapes() {
    let s = Setup::new("qmix_h2", "qmix", keep, |i| {
        replace(i, "states", vec![4, 7])
    });
    s.assert_rejected(&[
        "tensor `states` has shape [4, 7], expected [4, 6]",
        "S = 6 from the weights",
    ]);
}

#[test]
fn inconsistent_batch_sizes_name_the_tensor_and_the_source_of_b() {
    let s = Setup::new("qplex_l2", "qplex", keep, |i| {
        replace(i, "max_q_i", vec![3, 2])
    });
    s.assert_rejected(&[
        "tensor `max_q_i` has shape [3, 2], expected [4, 2]",
        "B = 4 from `agent_qs`",
    ]);
}

#[test]
fn agent_inputs_of_the_wrong_rank_are_rejected() {
    // [T·B, in] instead of [T, B, in].
    let s = Setup::new("rnn_agent", "rnn-agent", keep, |i| {
        replace(i, "inputs", vec![12, 5])
    });
    s.assert_rejected(&["tensor `inputs` has shape [12, 5], expected 3 dimensions [T, B, in]"]);
}

#[test]
fn wrong_hidden_width_is_rejected() {
    let s = Setup::new("rnn_agent", "rnn-agent", keep, |i| {
        replace(i, "hidden", vec![3, 5])
    });
    s.assert_rejected(&["tensor `hidden` has shape [3, 5], expected [3, 6]", "H = 6"]);
}

#[test]
fn weight_inconsistent_with_the_others_names_it_and_both_shapes() {
    // V's first layer must read the S = 6 state features hyper_b_1 reads.
    let s = Setup::new(
        "qmix_h2",
        "qmix",
        |w| replace(w, "V.0.weight", vec![8, 5]),
        keep,
    );
    s.assert_rejected(&["tensor `V.0.weight` has shape [8, 5], expected [8, 6]"]);
}

#[test]
fn gru_weight_of_the_wrong_shape_is_rejected() {
    let s = Setup::new(
        "rnn_agent",
        "rnn-agent",
        |w| replace(w, "rnn.weight_hh", vec![18, 5]),
        keep,
    );
    s.assert_rejected(&["tensor `rnn.weight_hh` has shape [18, 5], expected [18, 6]"]);
}

#[test]
fn qplex_action_extractor_of_the_wrong_width_is_rejected() {
    // S + n·|A| = 5 + 9 = 14 inputs; 15 is not S + a multiple of n.
    let s = Setup::new(
        "qplex_l1",
        "qplex",
        |w| replace(w, "si_weight.action_extractors.1.weight", vec![3, 15]),
        keep,
    );
    s.assert_rejected(&["si_weight.action_extractors.1.weight", "[3, 15]"]);
}

#[test]
fn bias_saved_as_a_row_is_rejected() {
    let s = Setup::new(
        "qmix_h1",
        "qmix",
        |w| replace(w, "hyper_b_1.bias", vec![1, 4]),
        keep,
    );
    s.assert_rejected(&["tensor `hyper_b_1.bias` has shape [1, 4], expected [4]"]);
}

#[test]
fn weight_of_rank_three_is_rejected() {
    let s = Setup::new(
        "qmix_h1",
        "qmix",
        |w| replace(w, "V.0.weight", vec![4, 5, 1]),
        keep,
    );
    s.assert_rejected(&["tensor `V.0.weight` has shape [4, 5, 1]", "2-D weight"]);
}

#[test]
fn extra_unknown_weight_is_rejected() {
    let s = Setup::new(
        "qmix_h2",
        "qmix",
        |w| {
            w.push(NamedTensor::new(
                "hyper_w_2.weight",
                vec![2, 6],
                vec![0.0; 12],
            ))
        },
        keep,
    );
    s.assert_rejected(&["unexpected tensor `hyper_w_2.weight` (shape [2, 6])"]);
}

#[test]
fn extra_layer_of_a_known_module_is_rejected() {
    // hyper_w_1 has `.0` and `.2`; a stray `.weight` beside them is not part of the mixer.
    let s = Setup::new(
        "qmix_h2",
        "qmix",
        |w| w.push(NamedTensor::new("hyper_b_1.extra", vec![8], vec![0.0; 8])),
        keep,
    );
    s.assert_rejected(&["unexpected tensor `hyper_b_1.extra` (shape [8])"]);
}

#[test]
fn extra_attention_kernel_beyond_a_gap_is_rejected() {
    // Kernels 0 and 1 exist; a lone kernel 5 is not read and must not be silently ignored.
    let s = Setup::new(
        "qplex_l1",
        "qplex",
        |w| {
            w.push(NamedTensor::new(
                "si_weight.key_extractors.5.weight",
                vec![1, 5],
                vec![0.0; 5],
            ))
        },
        keep,
    );
    s.assert_rejected(&["unexpected tensor `si_weight.key_extractors.5.weight`"]);
}

#[test]
fn extra_unknown_input_is_rejected() {
    let s = Setup::new("qmix_h1", "qmix", keep, |i| {
        i.push(NamedTensor::new("actions", vec![4, 9], vec![0.0; 36]))
    });
    s.assert_rejected(&[
        "unexpected tensor `actions` (shape [4, 9])",
        "`agent_qs`, `states`",
    ]);
}

#[test]
fn misspelt_input_is_reported_as_missing_and_unexpected() {
    let s = Setup::new("qmix_h1", "qmix", keep, |i| {
        i.iter_mut().find(|t| t.name == "agent_qs").unwrap().name = "agent_q".into()
    });
    s.assert_rejected(&["missing tensor `agent_qs`", "unexpected tensor `agent_q`"]);
}

/// A safetensors file holding one I32 (or F16) tensor among float32 ones.
// `Real` is f32 or f64 depending on the build, so the cast to f32 is a no-op in one of them.
#[allow(clippy::unnecessary_cast)]
fn with_tensor_of_dtype(
    path: &Path,
    floats: &[NamedTensor],
    name: &str,
    dtype: Dtype,
    shape: Vec<usize>,
) {
    let size = match dtype {
        Dtype::I32 => 4,
        Dtype::F16 => 2,
        _ => unreachable!(),
    };
    let bytes: Vec<Vec<u8>> = floats
        .iter()
        .map(|t| {
            t.data
                .iter()
                .flat_map(|&x| (x as f32).to_le_bytes())
                .collect()
        })
        .collect();
    let odd = vec![0u8; size * shape.iter().product::<usize>()];
    let mut views: Vec<(String, TensorView<'_>)> = floats
        .iter()
        .zip(&bytes)
        .filter(|(t, _)| t.name != name)
        .map(|(t, b)| {
            (
                t.name.clone(),
                TensorView::new(Dtype::F32, t.shape.clone(), b).unwrap(),
            )
        })
        .collect();
    views.push((
        name.to_string(),
        TensorView::new(dtype, shape, &odd).unwrap(),
    ));
    std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
}

#[test]
fn input_of_integer_dtype_is_named_with_its_dtype() {
    let s = Setup::new("qplex_l1", "qplex", keep, keep);
    let i = tensors("qplex_l1", "inputs.safetensors");
    with_tensor_of_dtype(
        &s.path("i.safetensors"),
        &i,
        "actions",
        Dtype::I32,
        vec![4, 9],
    );
    s.assert_rejected(&["tensor `actions` has dtype I32, expected F32 or F64"]);
}

#[test]
fn weight_of_half_precision_is_named_with_its_dtype() {
    let s = Setup::new("qmix_h1", "qmix", keep, keep);
    let w = tensors("qmix_h1", "weights.safetensors");
    with_tensor_of_dtype(
        &s.path("w.safetensors"),
        &w,
        "V.2.weight",
        Dtype::F16,
        vec![1, 4],
    );
    s.assert_rejected(&["tensor `V.2.weight` has dtype F16, expected F32 or F64"]);
}

#[test]
fn problems_in_both_files_are_reported_together() {
    let s = Setup::new(
        "qmix_h2",
        "qmix",
        |w| remove(w, "V.2.bias"),
        |i| replace(i, "states", vec![3, 6]),
    );
    let err = s.assert_rejected(&[
        "2 problems",
        "missing tensor `V.2.bias`",
        "tensor `states` has shape [3, 6], expected [4, 6]",
    ]);
    assert!(err.find("w.safetensors").unwrap() < err.find("i.safetensors").unwrap());
}

#[test]
fn several_weight_problems_are_reported_in_one_run() {
    let s = Setup::new(
        "rnn_agent",
        "rnn-agent",
        |w| {
            remove(w, "fc1.bias");
            remove(w, "rnn.bias_hh");
            replace(w, "fc2.weight", vec![3, 7]);
            replace(w, "rnn.weight_hh", vec![18, 5]);
        },
        |i| replace(i, "hidden", vec![3, 5]),
    );
    s.assert_rejected(&[
        "5 problems",
        "missing tensor `fc1.bias` (expected shape [6])",
        "missing tensor `rnn.bias_hh` (expected shape [18])",
        "tensor `fc2.weight` has shape [3, 7], expected [3, 6]",
        "tensor `rnn.weight_hh` has shape [18, 5], expected [18, 6]",
        "tensor `hidden` has shape [3, 5], expected [3, 6]",
    ]);
}

#[test]
fn weights_with_undeterminable_dimensions_still_get_their_inputs_checked() {
    // Without `fc1.weight` nothing fixes `in` or `H`, but B and T still must agree.
    let s = Setup::new(
        "rnn_agent",
        "rnn-agent",
        |w| remove(w, "fc1.weight"),
        |i| replace(i, "hidden", vec![2, 6]),
    );
    s.assert_rejected(&[
        "missing tensor `fc1.weight`",
        "tensor `hidden` has shape [2, 6], expected [3, H]",
        "B = 3 from `inputs`",
    ]);
}

#[test]
fn truncated_weights_file_is_rejected_naming_the_file() {
    let s = Setup::new("qmix_h2", "qmix", keep, keep);
    let p = s.path("w.safetensors");
    let bytes = std::fs::read(&p).unwrap();
    for cut in [bytes.len() - 3, bytes.len() / 2, 20, 5] {
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let (code, err) = s.run();
        s.assert_failed(
            code,
            &err,
            &["w.safetensors", "not a valid safetensors file"],
        );
    }
}

#[test]
fn truncated_data_section_names_the_cut_tensor() {
    let s = Setup::new("rnn_agent", "rnn-agent", keep, keep);
    let p = s.path("i.safetensors");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 8]).unwrap();
    // The last tensor in the data section is the one cut short.
    s.assert_rejected(&["i.safetensors", "tensor `", "data offsets"]);
}

#[test]
fn nonexistent_files_are_named() {
    let s = Setup::new("qmix_h1", "qmix", keep, keep);
    let (code, err) = s.run_with(&s.path("nope-w.safetensors"), &s.path("nope-i.safetensors"));
    s.assert_failed(
        code,
        &err,
        &["nope-w.safetensors", "nope-i.safetensors", "reading"],
    );
}

#[test]
fn component_prefixed_checkpoint_gets_a_hint() {
    let s = Setup::new(
        "qmix_h1",
        "qmix",
        |w| {
            w.iter_mut()
                .for_each(|t| t.name = format!("mixer.{}", t.name))
        },
        keep,
    );
    s.assert_rejected(&[
        "every tensor name starts with `mixer.`",
        "strip the component prefix",
    ]);
}

#[test]
fn weights_of_another_module_get_a_hint() {
    let s = Setup::new("qmix_h1", "qplex", keep, keep);
    s.assert_rejected(&["hyper_b_1", "`--module qmix` weights"]);
}

#[test]
fn out_equal_to_an_input_file_is_refused_and_the_file_kept() {
    let s = Setup::new("qmix_h1", "qmix", keep, keep);
    let w = s.path("w.safetensors");
    let before = std::fs::read(&w).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["grads", "--module", "qmix"])
        .arg("--weights")
        .arg(&w)
        .arg("--inputs")
        .arg(s.path("i.safetensors"))
        .arg("--out")
        .arg(&w)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is the --weights file"));
    assert_eq!(std::fs::read(&w).unwrap(), before);
}

#[test]
fn a_previous_output_survives_a_failed_run() {
    let s = Setup::new("qmix_h1", "qmix", keep, |i| remove(i, "states"));
    std::fs::write(s.path("g.safetensors"), b"old").unwrap();
    let (code, _) = s.run();
    assert_eq!(code, 2);
    assert_eq!(std::fs::read(s.path("g.safetensors")).unwrap(), b"old");
}

/// Issue 18, case 11: NaN weights are refused naming the tensor, unless asked for; with
/// `--allow-non-finite` NaN propagates to the output, as in PyTorch (ReLU keeps NaN).
#[test]
fn nan_weights_are_refused_unless_allowed_and_then_propagate() {
    let nan_fc1 = |w: &mut Vec<NamedTensor>| {
        let t = w.iter_mut().find(|t| t.name == "fc1.weight").unwrap();
        t.data.iter_mut().for_each(|x| *x = f32::NAN as _);
    };
    let s = Setup::new("rnn_agent", "rnn-agent", nan_fc1, keep);
    s.assert_rejected(&[
        "tensor `fc1.weight` holds NaN at index 0",
        "--allow-non-finite",
    ]);
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["grads", "--module", "rnn-agent", "--allow-non-finite"])
        .arg("--weights")
        .arg(s.path("w.safetensors"))
        .arg("--inputs")
        .arg(s.path("i.safetensors"))
        .arg("--out")
        .arg(s.path("g.safetensors"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = load_tensors(s.path("g.safetensors")).unwrap();
    let q = out.get("q").expect("the forward value");
    assert!(
        q.data.iter().all(|x| x.is_nan()),
        "NaN disappeared: {:?}",
        q.data
    );
}

//! `ovi grads --learner` on bad input: every bad or missing tensor of the batch and the
//! weights is named in one error, exit status 2, and nothing is written (an existing
//! `--out` is left as it was). Also: the per-term gradients add up to the total's.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ovi_nn::checkpoint::load_tensors;
use safetensors::{Dtype, SafeTensors, View};

fn fixture(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/learner_grads")
        .join(case)
}

/// A tensor to write: dtype, shape, raw bytes.
struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &Raw {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

fn read_raw(path: &Path) -> Vec<(String, Raw)> {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut v: Vec<(String, Raw)> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| {
            (
                n,
                Raw {
                    dtype: t.dtype(),
                    shape: t.shape().to_vec(),
                    bytes: t.data().to_vec(),
                },
            )
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn write_raw(path: &Path, tensors: &[(String, Raw)]) {
    let bytes = safetensors::serialize(tensors.iter().map(|(n, r)| (n.as_str(), r)), None).unwrap();
    std::fs::write(path, bytes).unwrap();
}

fn run(case: &str, learner: &str, weights: &Path, batch: &Path, out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["grads", "--learner", learner])
        .arg("--config")
        .arg(fixture(case).join("config.toml"))
        .arg("--weights")
        .arg(weights)
        .arg("--batch")
        .arg(batch)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run ovi")
}

fn assert_refused(o: &Output, needles: &[&str]) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr does not name {n}: {err}");
    }
    assert!(err.contains("nothing was written"), "{err}");
    err
}

#[test]
fn a_missing_and_a_misshapen_batch_tensor_are_both_named_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let mut batch = read_raw(&fixture("qmix").join("batch.safetensors"));
    batch.retain(|(n, _)| n != "filled");
    let obs = batch.iter_mut().find(|(n, _)| n == "obs").unwrap();
    // [B, T+1, n, obs_dim] with one column dropped: obs_dim 4 -> 3.
    let (b, t1, n, od) = (
        obs.1.shape[0],
        obs.1.shape[1],
        obs.1.shape[2],
        obs.1.shape[3],
    );
    let mut bytes = Vec::new();
    for (k, c) in obs.1.bytes.chunks_exact(4).enumerate() {
        if k % od != od - 1 {
            bytes.extend_from_slice(c);
        }
    }
    obs.1 = Raw {
        dtype: Dtype::F32,
        shape: vec![b, t1, n, od - 1],
        bytes,
    };
    let bad = dir.path().join("batch.safetensors");
    write_raw(&bad, &batch);
    let out = dir.path().join("g.safetensors");
    let o = run(
        "qmix",
        "qmix",
        &fixture("qmix").join("weights.safetensors"),
        &bad,
        &out,
    );
    let err = assert_refused(
        &o,
        &[
            "missing tensor `filled`",
            "tensor `obs` has shape [3, 4, 2, 3]",
        ],
    );
    assert!(err.contains("expected [3, 4, 2, 4]"), "{err}");
    assert!(!out.exists());
}

#[test]
fn an_action_out_of_range_and_a_non_flag_mask_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut batch = read_raw(&fixture("qmix").join("batch.safetensors"));
    let actions = batch.iter_mut().find(|(n, _)| n == "actions").unwrap();
    assert_eq!(actions.1.dtype, Dtype::I64);
    actions.1.bytes[..8].copy_from_slice(&3i64.to_le_bytes()); // |A| = 3
    let filled = batch.iter_mut().find(|(n, _)| n == "filled").unwrap();
    filled.1.bytes[0] = 2;
    let bad = dir.path().join("batch.safetensors");
    write_raw(&bad, &batch);
    let out = dir.path().join("g.safetensors");
    let o = run(
        "qmix",
        "qmix",
        &fixture("qmix").join("weights.safetensors"),
        &bad,
        &out,
    );
    assert_refused(
        &o,
        &[
            "tensor `actions`",
            "entry 0 is 3",
            "tensor `filled`",
            "expected 0 or 1",
        ],
    );
    assert!(!out.exists());
}

#[test]
fn weights_without_a_target_tensor_and_with_a_stray_one_are_refused_and_out_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = read_raw(&fixture("qmix_ovi").join("weights.safetensors"));
    let before = w.len();
    w.retain(|(n, _)| n != "target.instructor.2.weight");
    assert_eq!(w.len(), before - 1);
    w.push((
        "instructor.9.weight".into(),
        Raw {
            dtype: Dtype::F32,
            shape: vec![1],
            bytes: 1f32.to_le_bytes().to_vec(),
        },
    ));
    let bad = dir.path().join("weights.safetensors");
    write_raw(&bad, &w);
    let out = dir.path().join("g.safetensors");
    std::fs::write(&out, b"previous").unwrap();
    let batch = fixture("qmix_ovi").join("batch.safetensors");
    let o = run("qmix_ovi", "qmix-ovi", &bad, &batch, &out);
    assert_refused(&o, &["target.instructor.2.weight", "instructor.9.weight"]);
    assert_eq!(std::fs::read(&out).unwrap(), b"previous");
}

#[test]
fn weights_of_another_learner_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("g.safetensors");
    // QMIX's weights lack the central Q* of CW-QMIX.
    let o = run(
        "cw_qmix",
        "cw-qmix",
        &fixture("qmix").join("weights.safetensors"),
        &fixture("qmix").join("batch.safetensors"),
        &out,
    );
    assert_refused(
        &o,
        &[
            "central_mixer.net.0.weight",
            "target.central_agent.fc1.weight",
        ],
    );
    assert!(!out.exists());
}

#[test]
fn learner_without_config_and_batch_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("g.safetensors");
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["grads", "--learner", "qmix", "--weights"])
        .arg(fixture("qmix").join("weights.safetensors"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--config") && err.contains("--batch"), "{err}");
    assert!(!out.exists());
}

#[test]
fn the_term_gradients_add_up_to_the_total() {
    // QPLEX-OVI (Eq. 12): L = L_TD + L_TD^jt + kl_coef·L_l + L_opt, kl_coef 0.7 in the
    // fixture's config.
    let dir = tempfile::tempdir().unwrap();
    let f = fixture("qplex_ovi");
    let out = dir.path().join("g.safetensors");
    let o = run(
        "qplex_ovi",
        "qplex-ovi",
        &f.join("weights.safetensors"),
        &f.join("batch.safetensors"),
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let g = load_tensors(&out).unwrap();
    let v = |n: &str| g.get(n).unwrap().data[0] as f64;
    let sum = v("loss_td") + v("loss_td_jt") + 0.7 * v("loss_l") + v("loss_opt");
    assert!(
        (v("loss") - sum).abs() <= 1e-5 * v("loss").abs(),
        "{} vs {sum}",
        v("loss")
    );
    let mut checked = 0;
    for t in g
        .tensors
        .iter()
        .filter(|t| t.name.starts_with("grad.loss."))
    {
        let p = &t.name["grad.loss.".len()..];
        let part = |term: &str| g.get(&format!("grad.{term}.{p}")).unwrap();
        let scale = t.data.iter().fold(1e-6f64, |m, &x| m.max((x as f64).abs()));
        for (i, &total) in t.data.iter().enumerate() {
            let s = part("loss_td").data[i] as f64
                + part("loss_td_jt").data[i] as f64
                + 0.7 * part("loss_l").data[i] as f64
                + part("loss_opt").data[i] as f64;
            assert!(
                (total as f64 - s).abs() <= 1e-5 * scale,
                "{p}[{i}]: {total} vs {s}"
            );
        }
        checked += 1;
    }
    assert!(checked > 20, "{checked}");
}

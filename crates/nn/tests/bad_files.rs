//! A corpus of damaged or hostile safetensors files: each must be rejected with an error
//! (never a panic or a huge allocation) whose message says what is wrong, naming the
//! tensor and both shapes where one is concerned.

use ovi_nn::checkpoint::{load_into, load_tensors, save_params, CheckpointError, TensorProblem};
use ovi_nn::{init, GruCell, Linear, ParamStore};
use ovi_tape::Mat;
use std::path::{Path, PathBuf};

/// The agent network: fc1 → GRU → fc2, with its PyTorch names.
fn agent(seed: u64) -> ParamStore {
    let mut s = ParamStore::new();
    let mut rng = init::rng(seed);
    Linear::new(&mut s, "fc1", 6, 8, true, &mut rng);
    GruCell::new(&mut s, "rnn", 8, 8, &mut rng);
    Linear::new(&mut s, "fc2", 8, 3, true, &mut rng);
    s
}

fn dir() -> tempfile::TempDir {
    tempfile::tempdir().expect("a temporary directory")
}

/// A safetensors file from a raw header and data section (for damaged files).
fn raw_file(header: &str, data: &[u8]) -> Vec<u8> {
    let mut b = (header.len() as u64).to_le_bytes().to_vec();
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(data);
    b
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// The error of loading `path` into a store with one F32 tensor `w` of shape [2, 2].
fn load_err(path: &Path) -> String {
    let mut s = ParamStore::new();
    s.add("w", &[2, 2], Mat::zeros((2, 2)));
    let before = s.clone();
    let e = load_into(&mut s, path).expect_err("a bad file must not load");
    assert_eq!(s, before, "a failed load must leave the store unchanged");
    // The generic reader must reject framing errors too, and never panic.
    let _ = load_tensors(path);
    e.to_string()
}

fn f32_bytes(xs: &[f32]) -> Vec<u8> {
    xs.iter().flat_map(|x| x.to_le_bytes()).collect()
}

const W_OK: &str = r#"{"w":{"dtype":"F32","shape":[2,2],"data_offsets":[0,16]}}"#;

#[test]
fn bad_file_empty() {
    let d = dir();
    let p = write(d.path(), "empty.safetensors", b"");
    let m = load_err(&p);
    assert!(
        m.contains("0 bytes long, too short for the 8-byte header length"),
        "{m}"
    );
    assert!(m.contains("empty.safetensors"), "{m}");
}

#[test]
fn bad_file_truncated_header_length() {
    let d = dir();
    let p = write(d.path(), "short.safetensors", &[16, 0, 0]);
    let m = load_err(&p);
    assert!(m.contains("3 bytes long"), "{m}");
}

#[test]
fn bad_file_header_length_larger_than_file() {
    let d = dir();
    let mut b = raw_file(W_OK, &f32_bytes(&[0.0; 4]));
    b[..8].copy_from_slice(&1000u64.to_le_bytes());
    let p = write(d.path(), "long.safetensors", &b);
    let m = load_err(&p);
    let after = b.len() - 8;
    assert!(
        m.contains(&format!(
            "header length field says 1000 bytes but only {after} bytes follow"
        )),
        "{m}"
    );
}

#[test]
fn bad_file_oversized_header_length_is_refused_without_allocating() {
    let d = dir();
    let mut b = raw_file(W_OK, &f32_bytes(&[0.0; 4]));
    b[..8].copy_from_slice(&(1u64 << 60).to_le_bytes());
    let p = write(d.path(), "huge.safetensors", &b);
    let m = load_err(&p);
    assert!(m.contains(&format!("says {} bytes", 1u64 << 60)), "{m}");
    b[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    let p = write(d.path(), "max.safetensors", &b);
    assert!(load_err(&p).contains(&u64::MAX.to_string()));
}

#[test]
fn bad_file_invalid_json_header() {
    let d = dir();
    let p = write(
        d.path(),
        "json.safetensors",
        &raw_file(r#"{"w": {"dtype": "F32", "#, &[]),
    );
    let m = load_err(&p);
    assert!(m.contains("the header is not a JSON object"), "{m}");
    let p = write(d.path(), "array.safetensors", &raw_file("[1, 2, 3]", &[]));
    assert!(load_err(&p).contains("not a JSON object"));
    let p = write(
        d.path(),
        "utf8.safetensors",
        &[2, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xfe],
    );
    assert!(load_err(&p).contains("the header is not UTF-8"));
}

#[test]
fn bad_file_malformed_tensor_entry_names_the_tensor() {
    let d = dir();
    let h = r#"{"w":{"dtype":"Q7","shape":[2,2],"data_offsets":[0,16]}}"#;
    let p = write(d.path(), "entry.safetensors", &raw_file(h, &[0; 16]));
    let m = load_err(&p);
    assert!(
        m.contains("tensor `w`: bad header entry") && m.contains("Q7"),
        "{m}"
    );
    let h = r#"{"w":{"dtype":"F32","shape":[2,2]}}"#;
    let p = write(d.path(), "nooffsets.safetensors", &raw_file(h, &[0; 16]));
    assert!(load_err(&p).contains("data_offsets"));
}

#[test]
fn bad_file_wrong_dtype_i32_and_f16() {
    let d = dir();
    let h = r#"{"w":{"dtype":"I32","shape":[2,2],"data_offsets":[0,16]}}"#;
    let p = write(d.path(), "i32.safetensors", &raw_file(h, &[0; 16]));
    let m = load_err(&p);
    assert!(
        m.contains("tensor `w` has dtype I32, expected F32 or F64"),
        "{m}"
    );
    let e = load_tensors(&p).unwrap_err();
    assert_eq!(
        e.problems(),
        [TensorProblem::Dtype {
            name: "w".into(),
            found: "I32".into()
        }]
    );
    let h = r#"{"w":{"dtype":"F16","shape":[2,2],"data_offsets":[0,8]}}"#;
    let p = write(d.path(), "f16.safetensors", &raw_file(h, &[0; 8]));
    assert!(load_err(&p).contains("tensor `w` has dtype F16"));
}

#[test]
fn bad_file_data_offsets_out_of_range() {
    let d = dir();
    let h = r#"{"w":{"dtype":"F32","shape":[2,2],"data_offsets":[16,32]}}"#;
    let p = write(d.path(), "offsets.safetensors", &raw_file(h, &[0; 16]));
    let m = load_err(&p);
    assert!(
        m.contains("tensor `w`: data offsets [16, 32] lie outside the 16-byte data section"),
        "{m}"
    );
    let h = r#"{"w":{"dtype":"F32","shape":[2,2],"data_offsets":[8,0]}}"#;
    let p = write(d.path(), "reversed.safetensors", &raw_file(h, &[0; 16]));
    assert!(load_err(&p).contains("data offsets [8, 0]"));
}

#[test]
fn bad_file_offsets_disagree_with_shape() {
    let d = dir();
    let h = r#"{"w":{"dtype":"F32","shape":[2,2],"data_offsets":[0,8]}}"#;
    let p = write(d.path(), "span.safetensors", &raw_file(h, &[0; 16]));
    let m = load_err(&p);
    assert!(
        m.contains(
            "tensor `w`: F32 of shape [2, 2] needs 16 bytes but its data offsets [0, 8] span 8"
        ),
        "{m}"
    );
    let h = r#"{"w":{"dtype":"F32","shape":[4611686018427387904,8],"data_offsets":[0,16]}}"#;
    let p = write(d.path(), "overflow.safetensors", &raw_file(h, &[0; 16]));
    assert!(load_err(&p).contains("overflows"));
}

#[test]
fn bad_file_gap_in_data_section() {
    // Each tensor is self-consistent, but 8 bytes between them belong to nobody.
    let d = dir();
    let h = r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"w":{"dtype":"F32","shape":[2,2],"data_offsets":[16,32]}}"#;
    let p = write(d.path(), "gap.safetensors", &raw_file(h, &[0; 32]));
    let m = load_err(&p);
    assert!(
        m.contains("not a valid safetensors file") && m.contains("offset"),
        "{m}"
    );
}

#[test]
fn bad_file_missing_tensor() {
    let d = dir();
    let path = d.path().join("agent.safetensors");
    let mut fc = ParamStore::new();
    Linear::new(&mut fc, "fc1", 6, 8, true, &mut init::rng(0));
    save_params(&path, &fc).unwrap();
    let mut s = agent(1);
    let e = load_into(&mut s, &path).unwrap_err();
    let m = e.to_string();
    assert!(m.contains("6 tensor mismatches"), "{m}");
    assert!(
        m.contains("missing tensor `rnn.weight_ih` (expected shape [24, 8])"),
        "{m}"
    );
    assert!(
        m.contains("missing tensor `fc2.bias` (expected shape [3])"),
        "{m}"
    );
}

#[test]
fn bad_file_unexpected_extra_tensor() {
    let d = dir();
    let path = d.path().join("extra.safetensors");
    let mut big = agent(1);
    big.add("fc3.weight", &[2, 3], Mat::zeros((2, 3)));
    save_params(&path, &big).unwrap();
    let e = load_into(&mut agent(1), &path).unwrap_err();
    assert_eq!(
        e.problems(),
        [TensorProblem::Unexpected {
            name: "fc3.weight".into(),
            found: vec![2, 3]
        }]
    );
    assert!(e
        .to_string()
        .contains("1 tensor mismatch:\n  - unexpected tensor `fc3.weight` (shape [2, 3])"));
}

#[test]
fn bad_file_wrong_shape_including_bias_rank() {
    let d = dir();
    let path = d.path().join("shape.safetensors");
    let mut s = ParamStore::new();
    s.add("fc.weight", &[4, 3], Mat::zeros((4, 3)));
    s.add("fc.bias", &[1, 4], Mat::zeros((1, 4)));
    save_params(&path, &s).unwrap();
    let mut want = ParamStore::new();
    Linear::new(&mut want, "fc", 4, 3, true, &mut init::rng(0));
    let m = load_err_store(&mut want, &path);
    assert!(
        m.contains("tensor `fc.weight` has shape [4, 3], expected [3, 4]"),
        "{m}"
    );
    assert!(
        m.contains("tensor `fc.bias` has shape [1, 4], expected [3]"),
        "{m}"
    );
}

fn load_err_store(s: &mut ParamStore, path: &Path) -> String {
    let before = s.clone();
    let m = load_into(s, path).unwrap_err().to_string();
    assert_eq!(*s, before);
    m
}

#[test]
fn bad_file_every_mismatch_reported_at_once() {
    let d = dir();
    let h = r#"{"a":{"dtype":"I32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[3],"data_offsets":[8,20]},"zzz":{"dtype":"F32","shape":[1],"data_offsets":[20,24]}}"#;
    let p = write(d.path(), "many.safetensors", &raw_file(h, &[0; 24]));
    let mut s = ParamStore::new();
    s.add("a", &[2], Mat::zeros((1, 2)));
    s.add("b", &[4], Mat::zeros((1, 4)));
    s.add("c", &[5], Mat::zeros((1, 5)));
    let m = load_err_store(&mut s, &p);
    assert!(m.contains("4 tensor mismatches"), "{m}");
    for want in [
        "tensor `a` has dtype I32, expected F32 or F64",
        "tensor `b` has shape [3], expected [4]",
        "missing tensor `c` (expected shape [5])",
        "unexpected tensor `zzz` (shape [1])",
    ] {
        assert!(m.contains(want), "`{want}` not in {m}");
    }
}

#[test]
fn bad_file_truncated_data_section() {
    let d = dir();
    let path = d.path().join("agent.safetensors");
    save_params(&path, &agent(1)).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.truncate(bytes.len() - 4);
    let p = write(d.path(), "cut.safetensors", &bytes);
    let mut s = agent(2);
    let m = load_err_store(&mut s, &p);
    assert!(
        m.contains("lie outside the") && m.contains("data section"),
        "{m}"
    );
    // Every truncation point is an error, never a panic.
    let full = std::fs::read(&path).unwrap();
    for cut in (0..full.len()).step_by(7) {
        let p = write(d.path(), "cut.safetensors", &full[..cut]);
        assert!(
            load_tensors(&p).is_err(),
            "a file cut at {cut} bytes loaded"
        );
    }
}

#[test]
fn bad_file_trailing_bytes() {
    let d = dir();
    let mut b = raw_file(W_OK, &f32_bytes(&[0.0; 4]));
    b.extend_from_slice(&[0; 4]);
    let p = write(d.path(), "trailing.safetensors", &b);
    // The size check against the header refuses it before the data are read.
    let m = load_err(&p);
    assert!(m.contains("but its header describes"), "{m}");
}

#[test]
fn bad_file_directory_instead_of_file() {
    let d = dir();
    let m = load_err(d.path());
    assert!(m.contains("not a regular file (a directory)"), "{m}");
}

#[test]
fn bad_file_nonexistent_path() {
    let d = dir();
    let p = d.path().join("nope.safetensors");
    let m = load_err(&p);
    assert!(m.contains("nope.safetensors: reading:"), "{m}");
    let e = load_tensors(&p).unwrap_err();
    assert!(
        matches!(&e, CheckpointError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
    );
}

#[test]
fn good_raw_file_loads() {
    // The corpus's baseline: the hand-built header itself is valid.
    let d = dir();
    let p = write(
        d.path(),
        "ok.safetensors",
        &raw_file(W_OK, &f32_bytes(&[1.0, 2.0, 3.0, 4.0])),
    );
    let mut s = ParamStore::new();
    let id = s.add("w", &[2, 2], Mat::zeros((2, 2)));
    load_into(&mut s, &p).unwrap();
    assert_eq!(s.value(id)[[1, 0]], 3.0);
}

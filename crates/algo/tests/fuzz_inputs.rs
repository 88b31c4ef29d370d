//! Input decoding cannot panic (issue 18): the config parser, the replay-buffer reader,
//! the checkpoint loader and `state.json` are fed mutations (flipped, overwritten,
//! inserted and cut bytes) of a committed seed corpus, `tests/fixtures/fuzz/run/` (a
//! tiny matrix-game VDN run with its checkpoint), and must return `Ok` or an error, never
//! panic. A few hundred cases each, so it runs in seconds with `cargo test`.

use ovi_algo::run::validate::{check_buffer, check_state};
use ovi_algo::run::{checksum, decode_buffer, parse_state, Run};
use ovi_algo::Config;
use proptest::prelude::*;
use std::path::{Path, PathBuf};

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fuzz/run")
}

fn seed_file(rel: &str) -> Vec<u8> {
    std::fs::read(corpus().join(rel)).expect("the committed corpus")
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    Flip(usize, u8),
    Set(usize, u8),
    Insert(usize, Vec<u8>),
    Cut(usize),
    /// Overwrite 8 bytes with a little-endian u64 (lengths and counts live there).
    Word(usize, u64),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 1u8..).prop_map(|(p, b)| Edit::Flip(p, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(p, b)| Edit::Set(p, b)),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(p, v)| Edit::Insert(p, v)),
        any::<usize>().prop_map(Edit::Cut),
        (
            any::<usize>(),
            prop_oneof![
                Just(0u64),
                Just(u64::MAX),
                Just(1 << 40),
                Just(u32::MAX as u64),
                any::<u64>()
            ]
        )
            .prop_map(|(p, w)| Edit::Word(p, w)),
    ]
}

fn apply(mut b: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let n = b.len().max(1);
        match e {
            Edit::Flip(p, x) if !b.is_empty() => b[p % n] ^= x,
            Edit::Set(p, x) if !b.is_empty() => b[p % n] = *x,
            Edit::Insert(p, v) => {
                let at = p % (b.len() + 1);
                b.splice(at..at, v.iter().copied());
            }
            Edit::Cut(p) => b.truncate(p % (b.len() + 1)),
            Edit::Word(p, w) if b.len() >= 8 => {
                let at = p % (b.len() - 7);
                b[at..at + 8].copy_from_slice(&w.to_le_bytes());
            }
            _ => {}
        }
    }
    b
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    prop::collection::vec(edit(), 1..4)
}

fn spec() -> ovi_envs::EnvSpec {
    let cfg = Config::from_toml_str(
        &String::from_utf8(seed_file("config.toml")).unwrap(),
        "corpus",
    )
    .unwrap();
    cfg.env.build().unwrap().spec()
}

/// A copy of the corpus run in a fresh directory.
fn copy_run(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "ovi-fuzz-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("checkpoint")).unwrap();
    for f in ["config.toml", "metrics.jsonl"] {
        std::fs::copy(corpus().join(f), d.join(f)).unwrap();
    }
    for e in std::fs::read_dir(corpus().join("checkpoint")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), d.join("checkpoint").join(e.file_name())).unwrap();
    }
    d
}

#[test]
fn the_corpus_itself_resumes() {
    let d = copy_run("clean");
    let r = Run::resume(&d);
    assert!(r.is_ok(), "{:?}", r.err().map(|e| e.to_string()));
    std::fs::remove_dir_all(&d).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn the_config_parser_never_panics(e in edits()) {
        let text = String::from_utf8_lossy(&apply(seed_file("config.toml"), &e)).into_owned();
        let _ = Config::from_toml_str(&text, "fuzz");
    }

    #[test]
    fn the_buffer_reader_and_its_checks_never_panic(e in edits()) {
        let bytes = apply(seed_file("checkpoint/buffer.bin"), &e);
        if let Ok((buf, _)) = decode_buffer(&bytes) {
            let _ = check_buffer(&buf, &spec(), None);
        }
    }

    #[test]
    fn state_json_parsing_and_checks_never_panic(e in edits()) {
        let bytes = apply(seed_file("checkpoint/state.json"), &e);
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(s) = parse_state(Path::new("state.json"), &text) {
            let _ = check_state(&s, &seed_file("metrics.jsonl"));
        }
    }

    #[test]
    fn safetensors_loading_never_panics(e in edits(), which in 0usize..2) {
        let name = ["params.safetensors", "optim.safetensors"][which];
        let bytes = apply(seed_file(&format!("checkpoint/{name}")), &e);
        let d = tempfile_dir();
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        let _ = ovi_nn::checkpoint::load_tensors(&p);
        let _ = std::fs::remove_dir_all(&d);
    }
}

proptest! {
    // Each case builds a learner and loads a whole checkpoint: fewer cases.
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// A damaged file of a checkpoint, with the checksums written afresh over it (so the
    /// field-by-field checks are reached) or left as they were (so the checksums refuse).
    #[test]
    fn resuming_a_damaged_checkpoint_never_panics(
        e in edits(),
        which in 0usize..5,
        resum in any::<bool>(),
    ) {
        let files = [
            "checkpoint/buffer.bin",
            "checkpoint/state.json",
            "checkpoint/params.safetensors",
            "checkpoint/optim.safetensors",
            "checkpoint/config.toml",
        ];
        let d = copy_run("resume");
        let p = d.join(files[which]);
        let bytes = apply(std::fs::read(&p).unwrap(), &e);
        let changed = bytes != std::fs::read(&p).unwrap();
        std::fs::write(&p, bytes).unwrap();
        if resum {
            checksum::write_manifest(&d.join("checkpoint")).unwrap();
        }
        let r = Run::resume(&d);
        if changed && !resum {
            prop_assert!(r.is_err(), "a changed {} passed its checksum", files[which]);
        }
        let _ = std::fs::remove_dir_all(&d);
    }
}

fn tempfile_dir() -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "ovi-fuzz-st-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

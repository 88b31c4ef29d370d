//! Checkpoints are verified before they are used (issue 18, cases 4, 9, 10, 11, 13, 14):
//! a flipped byte, a file grown to 100 GB, a file added, a config edited in a key that
//! is not safe to change, or non-finite weights are each refused with exit 2 naming the
//! file, tensor or key, and nothing is changed; a safe key (`run.t_max`) may change.

use std::path::{Path, PathBuf};

mod common;
use common::{ovi, stderr};

fn trained(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ovi-integrity-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let o = ovi(&[
        "train",
        "--preset",
        "matrix-ovi/vdn",
        "--set",
        "run.t_max=500",
        "--set",
        "run.checkpoint_interval=250",
        "--out",
        d.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    d
}

/// `ovi train --resume` and `ovi eval` both exit 2 with `want` in the message, and
/// metrics.jsonl is unchanged.
fn refused(d: &Path, want: &str) {
    let before = std::fs::read(d.join("metrics.jsonl")).unwrap();
    let ds = d.to_str().unwrap();
    for args in [&["train", "--resume", ds, "--quiet"][..], &["eval", ds]] {
        let o = ovi(args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(want),
            "{args:?}: {err:?} should contain {want:?}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    assert_eq!(std::fs::read(d.join("metrics.jsonl")).unwrap(), before);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn a_flipped_byte_in_the_weights_is_refused() {
    let d = trained("flip");
    let p = d.join("checkpoint/params.safetensors");
    let mut bytes = std::fs::read(&p).unwrap();
    let k = bytes.len() - 3;
    bytes[k] ^= 0x10;
    std::fs::write(&p, bytes).unwrap();
    refused(&d, "params.safetensors: checksum mismatch");
}

#[test]
fn a_params_file_grown_to_100_gb_is_refused_unread() {
    let d = trained("huge");
    let p = d.join("checkpoint/params.safetensors");
    // `truncate -s 100G`: sparse, so the test uses no disk.
    let f = std::fs::OpenOptions::new().write(true).open(&p).unwrap();
    f.set_len(100 << 30).unwrap();
    let t0 = std::time::Instant::now();
    refused(
        &d,
        "params.safetensors: 107374182400 bytes, but the checkpoint wrote",
    );
    assert!(t0.elapsed() < std::time::Duration::from_secs(30));
}

#[test]
fn a_file_added_to_a_checkpoint_is_refused() {
    let d = trained("added");
    std::fs::write(d.join("checkpoint/extra.safetensors"), b"x").unwrap();
    refused(&d, "extra.safetensors: not part of the checkpoint");
}

#[test]
fn a_config_edited_in_an_unsafe_key_is_refused_naming_it() {
    let d = trained("edit-lr");
    let p = d.join("config.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("lr = "))
        .expect("an lr line")
        .to_string();
    std::fs::write(&p, text.replace(&line, "lr = 0.123")).unwrap();
    let o = ovi(&["train", "--resume", d.to_str().unwrap(), "--quiet"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("learner.lr is 0.123 here but") && err.contains("run.t_max"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_safe_key_may_change_on_resume() {
    let d = trained("edit-tmax");
    let p = d.join("config.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains("t_max = 500"), "{text}");
    std::fs::write(&p, text.replace("t_max = 500", "t_max = 700")).unwrap();
    let o = ovi(&["train", "--resume", d.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let metrics = std::fs::read_to_string(d.join("metrics.jsonl")).unwrap();
    let last: serde_json::Value = serde_json::from_str(metrics.lines().last().unwrap()).unwrap();
    assert!(last["t_env"].as_u64().unwrap() >= 700, "{last}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn non_finite_weights_are_refused_naming_the_tensor() {
    let d = trained("nan");
    let p = d.join("checkpoint/params.safetensors");
    // Overwrite the last 8 bytes of the data section (the last tensor's last value, f32 or
    // f64) with all ones, a NaN in either width, and remove the checksums, as if a
    // diverged run had written it.
    let mut bytes = std::fs::read(&p).unwrap();
    let k = bytes.len() - 8;
    bytes[k..].fill(0xff);
    std::fs::write(&p, bytes).unwrap();
    std::fs::remove_file(d.join("checkpoint/checksums.json")).unwrap();
    refused(&d, "holds NaN at index");
}

#[test]
fn eval_of_zero_episodes_is_an_error() {
    for n in ["0", "1e12", "1000000000000"] {
        let o = ovi(&["eval", "/nonexistent-ovi-run", "--episodes", n]);
        assert_eq!(o.status.code(), Some(2), "{n}: {}", stderr(&o));
        assert!(stderr(&o).contains("--episodes"), "{n}: {}", stderr(&o));
    }
}

#[test]
fn a_huge_payoff_is_refused_before_anything_is_written() {
    let d = std::env::temp_dir().join(format!("ovi-integrity-payoff-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let o = ovi(&[
        "train",
        "--preset",
        "matrix-ovi/vdn",
        "--set",
        "env.payoff=[[1.7e308, -12, -12], [-12, 0, 0], [-12, 0, 0]]",
        "--out",
        d.to_str().unwrap(),
        "--quiet",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("env.payoff[0][0]") && err.contains("1e15"),
        "{err}"
    );
    assert!(!d.exists(), "a run directory was created");
}

#[test]
fn the_largest_u64_seed_is_refused_with_its_limit_not_as_minus_one() {
    let o = ovi(&[
        "train",
        "--preset",
        "matrix-ovi/vdn",
        "--seed",
        "18446744073709551615",
        "--out",
        "/nonexistent-ovi-dir/x",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("2^63") && !err.contains("-1"), "{err}");
}

#[test]
fn a_huge_value_in_a_config_gives_a_short_message() {
    let d = std::env::temp_dir().join(format!("ovi-integrity-long-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let cfg = d.join("big.toml");
    let o = ovi(&["presets", "show", "matrix-ovi/vdn"]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let line = text
        .lines()
        .find(|l| l.starts_with("algo = "))
        .unwrap()
        .to_string();
    let huge = format!("algo = \"{}\"", "x".repeat(5_000_000));
    std::fs::write(&cfg, text.replace(&line, &huge)).unwrap();
    let out = d.join("run");
    let o = ovi(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        &stderr(&o)[..200.min(o.stderr.len())]
    );
    assert!(
        o.stderr.len() < 20_000,
        "{} bytes of message",
        o.stderr.len()
    );
    assert!(stderr(&o).contains("more characters"), "{}", stderr(&o));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&d);
}

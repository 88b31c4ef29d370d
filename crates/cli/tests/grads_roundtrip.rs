//! The other direction of the interop round trip: modules built by `ovi` (under the empty
//! prefix, so with their bare PyTorch names) and saved with `save_params` are read back by
//! `ovi grads`, which finds the same dimensions and the same numbers as the library.
//!
//! The same files load into the PyTorch reference modules with `strict=True`; CI has no
//! torch, so that half is manual: `OVI_ROUNDTRIP_DIR=/tmp/rt cargo test -p ovi-cli --test
//! grads_roundtrip` keeps the weight files, then
//! `python scripts/torch_reference.py check-load /tmp/rt/qmix_h2.safetensors --module qmix`.

use std::path::{Path, PathBuf};
use std::process::Command;

use ovi_mixers::{QMixer, QmixConfig, QplexConfig, QplexMixer, RnnAgent};
use ovi_nn::checkpoint::{load_tensors, save_params, save_tensors, NamedTensor};
use ovi_nn::{init, ParamStore};
use ovi_tape::{Mat, Real, Tape};

/// Where the weight files go: `$OVI_ROUNDTRIP_DIR` when set (kept), else a temp dir.
fn workdir() -> (Option<tempfile::TempDir>, PathBuf) {
    match std::env::var_os("OVI_ROUNDTRIP_DIR") {
        Some(d) => {
            std::fs::create_dir_all(&d).unwrap();
            (None, PathBuf::from(d))
        }
        None => {
            let t = tempfile::tempdir().unwrap();
            let p = t.path().to_path_buf();
            (Some(t), p)
        }
    }
}

fn random(rows: usize, cols: usize, seed: u64) -> Mat {
    init::uniform(&mut init::rng(seed), rows, cols, 1.0)
}

fn tensor(name: &str, shape: &[usize], m: &Mat) -> NamedTensor {
    NamedTensor::from_mat(name, shape, m)
}

/// Runs `ovi grads` and returns the output tensors.
fn grads(module: &str, weights: &Path, inputs: &Path, out: &Path) -> Vec<NamedTensor> {
    let o = Command::new(env!("CARGO_BIN_EXE_ovi"))
        .args(["grads", "--module", module])
        .arg("--weights")
        .arg(weights)
        .arg("--inputs")
        .arg(inputs)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{module}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    load_tensors(out).unwrap().into_tensors()
}

/// The output holds exactly the forward value, `grad.<param>` in the parameter's shape for
/// every parameter, and `grad.<input>` for the differentiated inputs.
fn assert_names(
    out: &[NamedTensor],
    store: &ParamStore,
    first: (&str, &[usize]),
    inputs: &[(&str, &[usize])],
) {
    let mut want: Vec<(String, Vec<usize>)> = vec![(first.0.to_string(), first.1.to_vec())];
    want.extend(
        store
            .iter()
            .map(|(_, p)| (format!("grad.{}", p.name), p.shape.clone())),
    );
    want.extend(
        inputs
            .iter()
            .map(|(n, s)| (format!("grad.{n}"), s.to_vec())),
    );
    want.sort();
    let mut got: Vec<(String, Vec<usize>)> = out
        .iter()
        .map(|t| (t.name.clone(), t.shape.clone()))
        .collect();
    got.sort();
    assert_eq!(got, want);
}

fn get<'a>(out: &'a [NamedTensor], name: &str) -> &'a NamedTensor {
    out.iter().find(|t| t.name == name).unwrap()
}

/// Equal up to the float32 rounding of the output file.
fn assert_close(name: &str, got: &[Real], want: impl IntoIterator<Item = Real>) {
    let want: Vec<Real> = want.into_iter().collect();
    assert_eq!(got.len(), want.len(), "{name}");
    let scale = want.iter().fold(0.0 as Real, |m, x| m.max(x.abs()));
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        assert!(
            (a - b).abs() <= 1e-6 * (b.abs() + scale),
            "{name}[{i}]: {a} vs {b}"
        );
    }
}

#[test]
fn ovi_saved_qmix_weights_are_read_back_by_ovi_grads() {
    let (_keep, dir) = workdir();
    for (layers, case) in [(1, "qmix_h1"), (2, "qmix_h2")] {
        let cfg = QmixConfig {
            hypernet_layers: layers,
            ..QmixConfig::new(3, 5)
        };
        let mut store = ParamStore::new();
        let mixer = QMixer::new(&mut store, "", cfg, &mut init::rng(7));
        assert!(store.id("hyper_b_1.weight").is_some(), "bare PyTorch names");
        let w = dir.join(format!("{case}.safetensors"));
        save_params(&w, &store).unwrap();
        let (qs, s) = (random(4, 3, 1), random(4, 5, 2));
        let i = dir.join(format!("{case}-inputs.safetensors"));
        save_tensors(
            &i,
            &[
                tensor("agent_qs", &[4, 3], &qs),
                tensor("states", &[4, 5], &s),
            ],
        )
        .unwrap();
        let out = grads(
            "qmix",
            &w,
            &i,
            &dir.join(format!("{case}-grads.safetensors")),
        );
        assert_names(
            &out,
            &store,
            ("q_tot", &[4, 1]),
            &[("agent_qs", &[4, 3]), ("states", &[4, 5])],
        );

        // The library on the same numbers.
        let mut t = Tape::new();
        let p = store.bind(&mut t);
        let (qv, sv) = (t.variable(qs), t.variable(s));
        let y = mixer.forward(&mut t, &p, qv, sv);
        let loss = t.sum(y);
        t.backward(loss);
        assert_close(
            "q_tot",
            &get(&out, "q_tot").data,
            t.value(y).iter().copied(),
        );
        assert_close(
            "grad.agent_qs",
            &get(&out, "grad.agent_qs").data,
            t.grad(qv).unwrap().iter().copied(),
        );
        assert_close(
            "grad.states",
            &get(&out, "grad.states").data,
            t.grad(sv).unwrap().iter().copied(),
        );
        let g = store.grads(&t, &p);
        for (id, param) in store.iter() {
            let name = format!("grad.{}", param.name);
            assert_close(&name, &get(&out, &name).data, g.get(id).iter().copied());
        }
    }
}

#[test]
fn ovi_saved_qplex_weights_are_read_back_by_ovi_grads() {
    let (_keep, dir) = workdir();
    for layers in 1..=3 {
        let case = format!("qplex_l{layers}");
        let cfg = QplexConfig {
            num_kernel: 2,
            adv_hypernet_layers: layers,
            hypernet_embed: 16,
            adv_hypernet_embed: 8,
            ..QplexConfig::new(3, 2, 4)
        };
        let mut store = ParamStore::new();
        let mixer = QplexMixer::new(&mut store, "", cfg, &mut init::rng(layers as u64));
        let w = dir.join(format!("{case}.safetensors"));
        save_params(&w, &store).unwrap();
        let (qs, s) = (random(4, 3, 3), random(4, 4, 4));
        let mut actions = Mat::zeros((4, 6));
        for b in 0..4 {
            for i in 0..3 {
                actions[[b, 2 * i + (b + i) % 2]] = 1.0;
            }
        }
        let max_q = &qs + &random(4, 3, 5).mapv(Real::abs);
        let i = dir.join(format!("{case}-inputs.safetensors"));
        save_tensors(
            &i,
            &[
                tensor("agent_qs", &[4, 3], &qs),
                tensor("states", &[4, 4], &s),
                tensor("actions", &[4, 6], &actions),
                tensor("max_q_i", &[4, 3], &max_q),
            ],
        )
        .unwrap();
        let out = grads(
            "qplex",
            &w,
            &i,
            &dir.join(format!("{case}-grads.safetensors")),
        );
        assert_names(
            &out,
            &store,
            ("q_tot", &[4, 1]),
            &[("agent_qs", &[4, 3]), ("states", &[4, 4])],
        );

        let mut t = Tape::new();
        let p = store.bind(&mut t);
        let (qv, sv) = (t.variable(qs), t.variable(s));
        let (av, mv) = (t.constant(actions), t.constant(max_q));
        let y = mixer.forward(&mut t, &p, qv, sv, av, mv);
        let loss = t.sum(y);
        t.backward(loss);
        assert_close(
            "q_tot",
            &get(&out, "q_tot").data,
            t.value(y).iter().copied(),
        );
        assert_close(
            "grad.agent_qs",
            &get(&out, "grad.agent_qs").data,
            t.grad(qv).unwrap().iter().copied(),
        );
        let g = store.grads(&t, &p);
        for (id, param) in store.iter() {
            let name = format!("grad.{}", param.name);
            assert_close(&name, &get(&out, &name).data, g.get(id).iter().copied());
        }
    }
}

#[test]
fn ovi_saved_rnn_agent_weights_are_read_back_by_ovi_grads() {
    let (_keep, dir) = workdir();
    let (steps, batch, inp, hid, acts) = (3, 2, 5, 4, 3);
    let mut store = ParamStore::new();
    let agent = RnnAgent::new(&mut store, "", inp, hid, acts, &mut init::rng(11));
    assert!(store.id("rnn.weight_ih").is_some() && store.id("fc2.bias").is_some());
    let w = dir.join("rnn_agent.safetensors");
    save_params(&w, &store).unwrap();
    let xs = random(steps * batch, inp, 6);
    let h0 = random(batch, hid, 7);
    let i = dir.join("rnn_agent-inputs.safetensors");
    save_tensors(
        &i,
        &[
            tensor("inputs", &[steps, batch, inp], &xs),
            tensor("hidden", &[batch, hid], &h0),
        ],
    )
    .unwrap();
    let out = grads(
        "rnn-agent",
        &w,
        &i,
        &dir.join("rnn_agent-grads.safetensors"),
    );
    assert_names(
        &out,
        &store,
        ("q", &[steps, batch, acts]),
        &[("inputs", &[steps, batch, inp]), ("hidden", &[batch, hid])],
    );

    // The tape-free agent gives the same forward values, step by step.
    let mut h = h0.clone();
    let mut q_all = Vec::new();
    for k in 0..steps {
        let x = xs.slice(ndarray::s![k * batch..(k + 1) * batch, ..]);
        let (q, h2) = agent.infer(&store, x, h.view());
        q_all.extend(q.iter().copied());
        h = h2;
    }
    assert_close("q", &get(&out, "q").data, q_all);
}

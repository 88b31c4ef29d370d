//! Mixer forward and forward+backward at the shapes of the paper's tasks, matching the ids
//! of the PyTorch baseline (`docs/reference/torch-baseline.md`, sections a and a2).
//!
//! Loss = mean of Q_tot²; throughput in rows (samples). Each iteration clears and reuses
//! one tape, binds the parameters (a copy into the tape, included in the time), and runs
//! the forward (in no-grad mode for `forward`) and, for `forward_backward`, the backward.

use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};
use ndarray::Array2;
use ovi_mixers::{QMixer, QmixConfig, QplexConfig, QplexMixer};
use ovi_nn::{init, ParamStore};
use ovi_tape::{Mat, Real, Tape};
use rand::Rng;
use std::hint::black_box;

/// (id, n agents, state dim, |A|, rows, QPLEX kernels, QPLEX adv layers)
const CASES: [(&str, usize, usize, usize, usize, usize, usize); 3] = [
    ("matrix", 2, 5, 3, 32, 10, 3),
    ("predprey", 8, 300, 6, 6400, 4, 1),
    ("smac8m", 8, 168, 14, 3840, 4, 1),
];

fn randn(rng: &mut init::NnRng, r: usize, c: usize) -> Mat {
    Array2::from_shape_simple_fn((r, c), || rng.random_range(-1.0..1.0 as Real))
}

fn qmix(c: &mut Criterion) {
    for (mode, backward) in [("qmix/forward", false), ("qmix/forward_backward", true)] {
        let mut g = c.benchmark_group(mode);
        for &(id, n, s, _, rows, _, _) in &CASES {
            let mut rng = init::rng(0);
            let mut store = ParamStore::new();
            let mixer = QMixer::new(&mut store, "mixer", QmixConfig::new(n, s), &mut rng);
            let (qs, st) = (randn(&mut rng, rows, n), randn(&mut rng, rows, s));
            let mut t = Tape::new();
            g.throughput(Throughput::Elements(rows as u64));
            g.bench_function(BenchmarkId::from_parameter(id), |b| {
                b.iter(|| {
                    t.clear();
                    t.set_grad_enabled(backward);
                    let p = store.bind(&mut t);
                    let q = t.variable(qs.clone());
                    let sv = t.constant_view(st.view());
                    let y = mixer.forward(&mut t, &p, q, sv);
                    if backward {
                        let y2 = t.square(y);
                        let loss = t.mean(y2);
                        t.backward(loss);
                        black_box(t.grad(q));
                    } else {
                        black_box(t.value(y));
                    }
                })
            });
        }
        g.finish();
    }
}

fn qplex(c: &mut Criterion) {
    let mut g = c.benchmark_group("qplex/forward_backward");
    for &(id, n, s, a, rows, kernels, layers) in &CASES {
        let mut rng = init::rng(0);
        let mut store = ParamStore::new();
        let cfg = QplexConfig {
            num_kernel: kernels,
            adv_hypernet_layers: layers,
            ..QplexConfig::new(n, a, s)
        };
        let mixer = QplexMixer::new(&mut store, "mixer", cfg, &mut rng);
        let qs = randn(&mut rng, rows, n);
        let st = randn(&mut rng, rows, s);
        let mut acts = Mat::zeros((rows, n * a));
        for r in 0..rows {
            for i in 0..n {
                acts[[r, i * a + rng.random_range(0..a)]] = 1.0;
            }
        }
        let maxq = qs.mapv(|q| q + 0.5);
        let mut t = Tape::new();
        g.throughput(Throughput::Elements(rows as u64));
        g.bench_function(BenchmarkId::from_parameter(id), |b| {
            b.iter(|| {
                t.clear();
                let p = store.bind(&mut t);
                let q = t.variable(qs.clone());
                let sv = t.constant_view(st.view());
                let av = t.constant_view(acts.view());
                let mv = t.constant_view(maxq.view());
                let y = mixer.forward(&mut t, &p, q, sv, av, mv);
                let y2 = t.square(y);
                let loss = t.mean(y2);
                t.backward(loss);
                black_box(t.grad(q));
            })
        });
    }
    g.finish();
}

criterion_group!(benches, qmix, qplex);
// `criterion_main!`, after naming the dense kernel (`OVI_BENCH_DENSE=mm` or `ovi` chooses it).
fn main() {
    if let Ok(k) = std::env::var("OVI_BENCH_DENSE") {
        ovi_tape::dense::set_kernel_by_name(&k).expect("OVI_BENCH_DENSE");
    }
    eprintln!("dense products: {}", ovi_tape::dense::kernel().name());
    benches();
    Criterion::default().configure_from_args().final_summary();
}

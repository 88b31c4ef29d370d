//! Tape overhead: how much the bookkeeping of recording and walking the tape costs.
//!
//! - `tape/chain100`: 100 small elementwise ops on a 4 × 4 matrix, where the arithmetic is
//!   small and much of the time is the tape's own bookkeeping (pushing nodes, pooled
//!   buffers, the backward walk). Throughput is in ops.
//! - `tape/mlp`: a 128 → 256 → 256 → 1 ReLU MLP on 256 rows, where the matrix products
//!   dominate. Throughput is in samples (rows).
//!
//! Both reuse one tape and `clear()` it between iterations, as a training loop does.
//! Smoke run: `cargo bench -p ovi --bench tape -- --test`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ovi_tape::{Mat, Real, Tape, Var};
use std::hint::black_box;

/// A deterministic matrix with entries in `[-scale, scale]` (no RNG needed for a bench).
fn filled(rows: usize, cols: usize, seed: usize, scale: Real) -> Mat {
    Mat::from_shape_fn((rows, cols), |(i, j)| {
        let k = (seed * 7919 + i * 131 + j * 17) as Real;
        scale * (k * 0.618_034).sin()
    })
}

/// The chain's length: every step below is one op.
const CHAIN_OPS: usize = 100;

/// Records exactly `CHAIN_OPS` ops from the param `w`: 99 elementwise steps and a `sum`.
/// The steps keep the values bounded (|w| ≤ 1, then squashing), so nothing overflows.
fn chain(t: &mut Tape, x: &Mat, w: &Mat) -> Var {
    let w = t.param("w", w.view());
    let mut h = t.constant_view(x.view());
    for k in 0..CHAIN_OPS - 1 {
        h = match k % 4 {
            0 => t.mul(h, w),
            1 => t.tanh(h),
            2 => t.add_scalar(h, 0.1),
            _ => t.sigmoid(h),
        };
    }
    t.sum(h)
}

fn bench_chain(c: &mut Criterion) {
    let x = filled(4, 4, 1, 1.0);
    let w = filled(4, 4, 2, 1.0);
    let mut group = c.benchmark_group("tape/chain100");
    group.throughput(Throughput::Elements(CHAIN_OPS as u64));
    let mut tape = Tape::new();
    group.bench_function("forward", |b| {
        b.iter(|| {
            tape.clear();
            let out = chain(&mut tape, black_box(&x), &w);
            black_box(tape.scalar_value(out))
        })
    });
    group.bench_function("forward_backward", |b| {
        b.iter(|| {
            tape.clear();
            let out = chain(&mut tape, black_box(&x), &w);
            tape.backward(out);
            black_box(tape.grad_by_name("w").map(|g| g[[0, 0]]))
        })
    });
    group.finish();
}

/// The MLP's parameters in PyTorch shapes (`weight: out × in`, `bias: 1 × out`).
struct Mlp {
    layers: Vec<(String, Mat, String, Mat)>,
}

impl Mlp {
    fn new(sizes: &[usize]) -> Mlp {
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(l, io)| {
                let (fan_in, fan_out) = (io[0], io[1]);
                let scale = (1.0 / fan_in as Real).sqrt();
                (
                    format!("fc{l}.weight"),
                    filled(fan_out, fan_in, 10 + l, scale),
                    format!("fc{l}.bias"),
                    filled(1, fan_out, 20 + l, scale),
                )
            })
            .collect();
        Mlp { layers }
    }

    /// `mean(f(x)²)` with ReLU between the layers.
    fn loss(&self, t: &mut Tape, x: &Mat) -> Var {
        let mut h = t.constant_view(x.view());
        for (l, (wn, w, bn, b)) in self.layers.iter().enumerate() {
            let w = t.param(wn.as_str(), w.view());
            let b = t.param(bn.as_str(), b.view());
            h = t.linear(h, w, Some(b));
            if l + 1 < self.layers.len() {
                h = t.relu(h);
            }
        }
        let sq = t.square(h);
        t.mean(sq)
    }
}

fn bench_mlp(c: &mut Criterion) {
    const ROWS: usize = 256;
    let mlp = Mlp::new(&[128, 256, 256, 1]);
    let x = filled(ROWS, 128, 3, 1.0);
    let mut group = c.benchmark_group("tape/mlp");
    group.throughput(Throughput::Elements(ROWS as u64));
    // About a millisecond per iteration: 50 samples fit criterion's default 5 s window.
    group.sample_size(50);
    let mut tape = Tape::new();
    group.bench_function("forward", |b| {
        b.iter(|| {
            tape.clear();
            let loss = mlp.loss(&mut tape, black_box(&x));
            black_box(tape.scalar_value(loss))
        })
    });
    group.bench_function("forward_backward", |b| {
        b.iter(|| {
            tape.clear();
            let loss = mlp.loss(&mut tape, black_box(&x));
            tape.backward(loss);
            black_box(tape.scalar_value(loss))
        })
    });
    group.finish();
}

criterion_group!(benches, bench_chain, bench_mlp);
criterion_main!(benches);

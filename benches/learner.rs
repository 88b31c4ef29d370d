//! The learner's hot paths at the paper's shapes, matching the ids of the PyTorch baseline
//! (`docs/reference/torch-baseline.md` sections b and d) where it has them:
//!
//! - `agent/bptt/smac8m`: the GRU agent unrolled over T = 120 for 256 rows (32 episodes × 8
//!   agents), input 102, hidden 64, |A| 14; forward + backward of a Q-learning-style loss.
//! - `learner/qmix_step/smac8m`: one full QMIX update on a synthetic batch of 32 episodes ×
//!   120 steps (agent and target unrolls, mixers, loss, backward, clipping, RMSprop).
//! - `learner/qmix_ovi_step/predprey`: one QMIX-OVI update (the `pred-prey/qmix-ovi`
//!   preset) on a real batch: 32 episodes × 200 steps collected from the environment with
//!   uniform exploration (ε = 1, as in the first updates of a run), so the 0/1 observations
//!   and states have their real sparsity. `learner/qmix_ovi_step/predprey_dense` is the
//!   same update on dense random inputs of the same shape.
//! - `…_2threads`: the QMIX and QMIX-OVI updates data-parallel over two threads (the
//!   batch's episodes split in two, as `ovi train --threads 2` does).
//! - `machine/peak`: the machine's f32 peak (an FMA loop on AVX-512 and/or AVX2, whichever
//!   the CPU has, named in the id), matrixmultiply on a 1024² square (`sgemm_1024`) and the
//!   same product on the stack's dense kernel (`sgemm_1024_stack`, `ovi_tape::dense`), for
//!   the fraction-of-peak figures of docs/07-performance.md.
//!
//! The run starts by naming the dense kernel the products take; `OVI_BENCH_DENSE=mm`
//! (or `ovi`) chooses it, so that the two can be compared by the same binary.
//!
//! Throughput is in rows (samples) for the agent, in updates for learner steps, and in
//! floating-point operations for `machine/peak`. At the end, a table gives each agent and
//! learner bench's matrix-product flops per iteration (counted by `ovi_tape::flops`), their
//! rate at criterion's median time, and that rate as a fraction of the FMA peak measured in
//! the same run.

use criterion::{criterion_group, Criterion, Throughput};
use ndarray::Array2;
use ovi_algo::batch::Batch;
use ovi_algo::buffer::{Episode, Packed};
use ovi_algo::config::{Algo, Config, LearnerConfig};
use ovi_algo::learner::{factored::Factored, ovi::Ovi, Driver, Learner};
use ovi_algo::presets;
use ovi_algo::runner::{run_episode, Actor};
use ovi_envs::EnvSpec;
use ovi_mixers::RnnAgent;
use ovi_nn::{init, ParamStore};
use ovi_tape::{Mat, Real, Tape};
use rand::Rng;
use std::hint::black_box;
use std::time::Duration;

fn synthetic_batch(spec: EnvSpec, episodes: usize, binary: bool, seed: u64) -> Batch {
    let mut rng = init::rng(seed);
    let (n, a, t) = (spec.n_agents, spec.n_actions, spec.episode_limit);
    let value = |rng: &mut init::NnRng| -> f32 {
        if binary {
            (rng.random::<f32>() < 0.1) as u8 as f32
        } else {
            rng.random_range(-1.0..1.0)
        }
    };
    let eps: Vec<Episode> = (0..episodes)
        .map(|_| Episode {
            len: t,
            n_agents: n,
            obs: Packed::new(
                &(0..(t + 1) * n * spec.obs_dim)
                    .map(|_| value(&mut rng))
                    .collect::<Vec<_>>(),
            ),
            state: Packed::new(
                &(0..(t + 1) * spec.state_dim)
                    .map(|_| value(&mut rng))
                    .collect::<Vec<_>>(),
            ),
            avail: Packed::new(&vec![1.0; (t + 1) * n * a]),
            actions: (0..t * n).map(|_| rng.random_range(0..a) as u16).collect(),
            rewards: (0..t).map(|_| rng.random_range(-1.0..1.0)).collect(),
            terminated: false,
            noise: None,
        })
        .collect();
    let refs: Vec<&Episode> = eps.iter().collect();
    Batch::from_episodes(&refs, spec)
}

const SMAC8M: EnvSpec = EnvSpec {
    n_agents: 8,
    n_actions: 14,
    obs_dim: 80,
    state_dim: 168,
    episode_limit: 120,
};
const PREDPREY: EnvSpec = EnvSpec {
    n_agents: 8,
    n_actions: 6,
    obs_dim: 75,
    state_dim: 300,
    episode_limit: 200,
};

fn agent_bptt(c: &mut Criterion) {
    let mut g = c.benchmark_group("agent/bptt");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    let (rows, inp, hidden, na, steps) = (256, 102, 64, 14, 120);
    let mut rng = init::rng(0);
    let mut store = ParamStore::new();
    let agent = RnnAgent::new(&mut store, "agent", inp, hidden, na, &mut rng);
    let inputs: Vec<Mat> = (0..steps)
        .map(|_| Array2::from_shape_simple_fn((rows, inp), || rng.random_range(-1.0..1.0 as Real)))
        .collect();
    let actions: Vec<Vec<usize>> = (0..steps)
        .map(|_| (0..rows).map(|_| rng.random_range(0..na)).collect())
        .collect();
    let targets: Vec<Mat> = (0..steps)
        .map(|_| Array2::from_shape_simple_fn((rows, 1), || rng.random_range(-1.0..1.0 as Real)))
        .collect();
    let views: Vec<_> = inputs.iter().map(|m| m.view()).collect();
    let stacked = ndarray::concatenate(ndarray::Axis(0), &views).expect("equal widths");
    let mut t = Tape::new();
    g.throughput(Throughput::Elements((rows * steps) as u64));
    let mut step = || {
        t.clear();
        let p = store.bind(&mut t);
        let h0 = t.constant(Mat::zeros((rows, hidden)));
        let x = t.constant_view(stacked.view());
        let (qs, _) = agent.unroll(&mut t, &p, x, rows, h0);
        let mut sq = Vec::with_capacity(steps);
        for (k, &q) in qs.iter().enumerate() {
            let chosen = t.gather(q, &actions[k]);
            let y = t.constant_view(targets[k].view());
            let d = t.sub(chosen, y);
            sq.push(t.square(d));
        }
        let all = t.concat_rows(&sq);
        let loss = t.mean(all);
        t.backward(loss);
        black_box(store.grads(&t, &p));
    };
    record_flops("agent_bptt/smac8m", "agent/bptt/smac8m", &mut step);
    g.bench_function("smac8m", |b| b.iter(&mut step));
    g.finish();
}

/// `episodes` episodes of the preset's environment, collected with ε = 1 by an untrained
/// learner's actor (the actions do not depend on it at ε = 1).
fn collected_batch(preset: &str, episodes: usize, seed: u64) -> (Config, Batch) {
    let cfg = presets::config(preset).expect("a built-in preset");
    let mut env = cfg.env.build().expect("a valid preset env");
    let spec = env.spec();
    let mut rng = init::rng(seed);
    let mut actor = Uniform(spec.n_actions);
    let eps: Vec<Episode> = (0..episodes as u64)
        .map(|k| {
            run_episode(env.as_mut(), &mut actor, seed + k, 1.0, &mut rng)
                .expect("env")
                .0
        })
        .collect();
    let refs: Vec<&Episode> = eps.iter().collect();
    let batch = Batch::from_episodes(&refs, spec);
    let density = |ms: &[Mat]| {
        let nz: usize = ms
            .iter()
            .map(|m| m.iter().filter(|&&x| x != 0.0).count())
            .sum();
        nz as f64 / ms.iter().map(Mat::len).sum::<usize>() as f64
    };
    let inputs: Vec<Mat> = (0..=batch.t).map(|k| batch.agent_inputs(k)).collect();
    eprintln!(
        "{preset}: nonzero fraction of observations {:.3}, states {:.3}, agent inputs {:.3}",
        density(&batch.obs),
        density(&batch.states),
        density(&inputs)
    );
    (cfg, batch)
}

/// An actor whose utilities are all zero (at ε = 1 they are never read).
struct Uniform(usize);

impl Actor for Uniform {
    fn reset(&mut self, _n_agents: usize) {}
    fn utilities(&mut self, inputs: &Mat) -> Mat {
        Mat::zeros((inputs.nrows(), self.0))
    }
}

fn learner_steps(c: &mut Criterion) {
    let mut g = c.benchmark_group("learner");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    g.throughput(Throughput::Elements(1));
    let cfg = LearnerConfig {
        algo: Algo::Qmix,
        ..LearnerConfig::default()
    };
    let batch = synthetic_batch(SMAC8M, 32, false, 1);
    bench_step::<Factored>(&mut g, "qmix_step/smac8m", &cfg, SMAC8M, &batch);
    let mut two = Driver::<Factored>::with_rng(&cfg, SMAC8M, 0, &mut init::rng(2));
    two.set_threads(2).expect("two threads");
    g.bench_function("qmix_step/smac8m_2threads", |b| {
        b.iter(|| black_box(two.train(&batch, 0).expect("finite")))
    });
    let (preset, real) = collected_batch("pred-prey/qmix-ovi", 32, 1);
    assert_eq!(real.spec, PREDPREY, "the preset's predator-prey shape");
    bench_step::<Ovi>(
        &mut g,
        "qmix_ovi_step/predprey",
        &preset.learner,
        PREDPREY,
        &real,
    );
    // The same update data-parallel over two threads (`ovi train --threads 2`); its flops
    // are the one-thread bench's (the count is per thread, so it is not taken here).
    let mut two = Driver::<Ovi>::with_rng(&preset.learner, PREDPREY, 0, &mut init::rng(2));
    two.set_threads(2).expect("two threads");
    g.bench_function("qmix_ovi_step/predprey_2threads", |b| {
        b.iter(|| black_box(two.train(&real, 0).expect("finite")))
    });
    let dense = synthetic_batch(PREDPREY, 32, false, 1);
    bench_step::<Ovi>(
        &mut g,
        "qmix_ovi_step/predprey_dense",
        &preset.learner,
        PREDPREY,
        &dense,
    );
    g.finish();
}

/// One learner step of family `L` on `batch`.
fn bench_step<L: Learner<Batch = Batch>>(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    id: &str,
    cfg: &LearnerConfig,
    spec: EnvSpec,
    batch: &Batch,
) {
    let mut learner = Driver::<L>::with_rng(cfg, spec, 0, &mut init::rng(2));
    let mut step = || black_box(learner.train(batch, 0).expect("finite"));
    record_flops(
        &format!("learner/{}", id.replace('/', "_")),
        &format!("learner/{id}"),
        &mut step,
    );
    g.bench_function(id, |b| b.iter(&mut step));
}

/// Matrix-product flops of one iteration of each bench, by criterion's directory of it.
static FLOPS: std::sync::Mutex<Vec<(String, String, u64)>> = std::sync::Mutex::new(Vec::new());

/// Runs `step` once, counting its matrix-product flops (`ovi_tape::flops`), for the
/// fraction-of-peak table printed at the end.
fn record_flops<R>(dir: &str, id: &str, step: &mut impl FnMut() -> R) {
    ovi_tape::flops::reset();
    black_box(step());
    let flops = ovi_tape::flops::product_flops();
    FLOPS.lock().unwrap().push((dir.into(), id.into(), flops));
}

/// Criterion's median time of the bench in `target/criterion/<dir>`, in seconds, if it was
/// measured by this process (a filtered run leaves older results in place).
fn median_s(dir: &str, since: std::time::SystemTime) -> Option<f64> {
    let root = std::env::var_os("CRITERION_HOME")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(
                std::env::var_os("CARGO_TARGET_DIR").unwrap_or_else(|| "target".into()),
            )
            .join("criterion")
        });
    let path = root.join(dir).join("new/estimates.json");
    if std::fs::metadata(&path).ok()?.modified().ok()? < since {
        return None;
    }
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    Some(v["median"]["point_estimate"].as_f64()? * 1e-9)
}

/// After every bench has run: each bench's matrix-product rate as a fraction of the FMA
/// peak measured in the same run (`machine/peak`).
fn fraction_of_peak(since: std::time::SystemTime) {
    // Flops per iteration of each FMA loop: chains × lanes × 2, 2^20 iterations.
    let peaks = [
        (
            "AVX-512 FMA",
            "machine_peak/fma_avx512_f32",
            16 * 16 * 2 * (1u64 << 20),
        ),
        (
            "AVX2+FMA",
            "machine_peak/fma_avx2_f32",
            12 * 8 * 2 * (1u64 << 20),
        ),
    ];
    let peak = peaks
        .iter()
        .filter_map(|&(name, dir, flops)| median_s(dir, since).map(|t| (name, flops as f64 / t)))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    let rows: Vec<_> = FLOPS
        .lock()
        .unwrap()
        .iter()
        .filter_map(|(dir, id, flops)| median_s(dir, since).map(|t| (id.clone(), *flops, t)))
        .collect();
    if rows.is_empty() {
        return;
    }
    match peak {
        Some((name, p)) => println!(
            "\nmatrix-product flops against the {name} peak of one core, {:.1} GFLOP/s (medians of this run):",
            p * 1e-9
        ),
        None => println!(
            "\nmatrix-product flops (machine/peak was not run, so no fraction of peak):"
        ),
    }
    for (id, flops, t) in rows {
        let rate = flops as f64 / t;
        let frac = peak.map_or(String::new(), |(_, p)| {
            format!(" = {:.0} % of peak", 100.0 * rate / p)
        });
        println!(
            "  {id:<34} {:>8.3} GFLOP per iteration in {:>9.2} ms: {:>5.1} GFLOP/s{frac}",
            flops as f64 * 1e-9,
            t * 1e3,
            rate * 1e-9
        );
    }
}

/// 16 independent AVX-512 FMA chains: 16 × 16 lanes × 2 flops per iteration.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_loop_avx512(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let mut acc = [_mm512_set1_ps(0.0); 16];
    let a = _mm512_set1_ps(0.999_999);
    let b = _mm512_set1_ps(1e-7);
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm512_fmadd_ps(*x, a, b);
        }
    }
    let mut s = _mm512_setzero_ps();
    for x in acc {
        s = _mm512_add_ps(s, x);
    }
    _mm512_reduce_add_ps(s)
}

/// 12 independent AVX2 FMA chains (enough to cover the FMA latency on two ports):
/// 12 × 8 lanes × 2 flops per iteration.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop_avx2(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let mut acc = [_mm256_set1_ps(0.0); 12];
    let a = _mm256_set1_ps(0.999_999);
    let b = _mm256_set1_ps(1e-7);
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let mut s = _mm256_setzero_ps();
    for x in acc {
        s = _mm256_add_ps(s, x);
    }
    let mut out = [0f32; 8];
    // SAFETY: `out` holds 8 f32, the width of the store.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
    out.iter().sum()
}

/// The core's f32 FMA peak with each vector unit the CPU has (AVX-512 and/or AVX2, detected
/// at run time; the id names it), and `matrixmultiply` on a 1024² square for comparison. docs/07 divides each
/// learner bench's matrix-product flops by this peak.
fn machine_peak(c: &mut Criterion) {
    let mut g = c.benchmark_group("machine/peak");
    g.sample_size(10).measurement_time(Duration::from_secs(3));
    #[cfg(target_arch = "x86_64")]
    {
        let iters = 1 << 20;
        if std::is_x86_feature_detected!("avx512f") {
            g.throughput(Throughput::Elements((iters * 16 * 16 * 2) as u64));
            // SAFETY: the CPU supports AVX-512F (checked just above).
            g.bench_function("fma_avx512_f32", |b| {
                b.iter(|| black_box(unsafe { fma_loop_avx512(black_box(iters)) }))
            });
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            g.throughput(Throughput::Elements((iters * 12 * 8 * 2) as u64));
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            g.bench_function("fma_avx2_f32", |b| {
                b.iter(|| black_box(unsafe { fma_loop_avx2(black_box(iters)) }))
            });
        }
    }
    let n = 1024;
    let mut rng = init::rng(3);
    let x = Array2::from_shape_simple_fn((n, n), || rng.random_range(-1.0..1.0f32));
    let y = Array2::from_shape_simple_fn((n, n), || rng.random_range(-1.0..1.0f32));
    let mut z = Array2::<f32>::zeros((n, n));
    g.throughput(Throughput::Elements((2 * n * n * n) as u64));
    g.bench_function("sgemm_1024", |b| {
        b.iter(|| ndarray::linalg::general_mat_mul(1.0, &x, &y, 0.0, &mut z));
    });
    // The same product on the kernel the stack's products take (`ovi_tape::dense`).
    g.bench_function("sgemm_1024_stack", |b| {
        b.iter(|| ovi_tape::flops::gemm(1.0, &x, &y, 0.0, &mut z));
    });
    g.finish();
}

criterion_group!(benches, agent_bptt, learner_steps, machine_peak);

// `criterion_main!`, followed by the fraction-of-peak table.
fn main() {
    if let Ok(k) = std::env::var("OVI_BENCH_DENSE") {
        ovi_tape::dense::set_kernel_by_name(&k).expect("OVI_BENCH_DENSE");
    }
    eprintln!("dense products: {}", ovi_tape::dense::kernel().name());
    let since = std::time::SystemTime::now();
    benches();
    Criterion::default().configure_from_args().final_summary();
    fraction_of_peak(since);
}

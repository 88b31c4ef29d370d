//! Our dense kernel (`src/dense_avx2.rs`) against matrixmultiply and against the plain loops
//! of `dense::reference_gemm`: the same bits for every shape, layout and `β`.

use ndarray::linalg::general_mat_mul;
use ndarray::{s, ArrayView2, ShapeBuilder};
use ovi_tape::dense::{self, DenseKernel, KC};
use ovi_tape::{Mat, Real};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn can_run_ours() -> bool {
    cfg!(not(feature = "f64"))
        && cfg!(target_arch = "x86_64")
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
}

fn random(rng: &mut Xoshiro256PlusPlus, shape: (usize, usize)) -> Mat {
    Mat::from_shape_fn(shape, |_| rng.random_range(-1.0..1.0))
}

/// `A` as an `m×k` view of a row-major `m×k` matrix, or (`transposed`) of the transpose of
/// a row-major `k×m` one — how `Gᵀ` reaches a weight gradient.
fn layout(x: &Mat, transposed: bool) -> ArrayView2<'_, Real> {
    if transposed {
        x.t()
    } else {
        x.view()
    }
}

fn bits(x: &Mat) -> Vec<u64> {
    x.iter().map(|v| v.to_bits() as u64).collect()
}

/// Runs every kernel on one case and asserts the same bits.
fn check(m: usize, k: usize, n: usize, at: bool, bt: bool, seed: u64) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let a_store = if at {
        random(&mut rng, (k, m))
    } else {
        random(&mut rng, (m, k))
    };
    let b_store = if bt {
        random(&mut rng, (n, k))
    } else {
        random(&mut rng, (k, n))
    };
    let c0 = random(&mut rng, (m, n));
    let (a, b) = (layout(&a_store, at), layout(&b_store, bt));
    for accumulate in [false, true] {
        let beta = if accumulate { 1.0 } else { 0.0 };
        let mut by_mm = c0.clone();
        general_mat_mul(1.0, &a, &b, beta, &mut by_mm);
        let mut by_ref = c0.clone();
        dense::reference_gemm(&a, &b, accumulate, &mut by_ref, true);
        let mut by_gemm = c0.clone();
        ovi_tape::flops::gemm(1.0, &a, &b, beta, &mut by_gemm);
        let case = format!("{m}×{k}·{k}×{n}, A transposed {at}, B transposed {bt}, β = {beta}");
        if can_run_ours() {
            let mut by_ours = c0.clone();
            assert!(
                dense::own_kernel(&a, &b, accumulate, &mut by_ours),
                "{case}: did not run"
            );
            assert_eq!(
                bits(&by_ours),
                bits(&by_mm),
                "{case}: ours against matrixmultiply"
            );
        }
        assert_eq!(
            bits(&by_gemm),
            bits(&by_mm),
            "{case}: flops::gemm against matrixmultiply"
        );
        // matrixmultiply fuses where the CPU has FMA (its AVX-512 and AVX2 kernels).
        if cfg!(target_arch = "x86_64") && std::is_x86_feature_detected!("fma") {
            assert_eq!(
                bits(&by_ref),
                bits(&by_mm),
                "{case}: reference loops against matrixmultiply"
            );
        }
    }
}

#[test]
fn every_edge_of_the_tiles_and_blocks_gives_matrixmultiplys_bits() {
    // Rows around the 6-row tile and the 96-row block, columns around the 16-wide panel,
    // terms around the 256-term block.
    let mut seed = 0;
    for m in [1, 5, 6, 7, 95, 96, 97] {
        for k in [1, 3, KC - 1, KC, KC + 1, 2 * KC + 7] {
            for n in [1, 15, 16, 17, 40] {
                for (at, bt) in [(false, false), (false, true), (true, false), (true, true)] {
                    seed += 1;
                    check(m, k, n, at, bt, seed);
                }
            }
        }
    }
}

#[test]
fn the_papers_shapes_give_matrixmultiplys_bits() {
    // GRU step (h·W_hhᵀ, G·W_hh, Gᵀ·H) at 32 episodes × 8 agents; a hypernetwork on 6400
    // states; a weight gradient over 20 steps of 256 rows.
    check(256, 64, 192, false, true, 1);
    check(256, 192, 64, false, false, 2);
    check(192, 256, 64, true, false, 3);
    check(6400, 300, 192, false, true, 4);
    check(192, 5120, 64, true, false, 5);
}

/// `X·Wᵀ + 1·bᵀ` through `flops::gemm_bias` (and our kernel directly) against the plain
/// formulation: bias rows, then matrixmultiply with β = 1.
fn check_bias(m: usize, k: usize, n: usize, seed: u64) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let x = random(&mut rng, (m, k));
    let w = random(&mut rng, (n, k));
    let bias: Vec<Real> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut by_mm = Mat::zeros((m, n));
    for mut row in by_mm.rows_mut() {
        row.assign(&ArrayView2::from_shape((1, n), &bias).unwrap().row(0));
    }
    general_mat_mul(1.0, &x, &w.t(), 1.0, &mut by_mm);
    let mut by_gemm = Mat::from_elem((m, n), Real::NAN);
    ovi_tape::flops::gemm_bias(&x, &w.t(), Some(&bias), &mut by_gemm);
    assert_eq!(
        bits(&by_gemm),
        bits(&by_mm),
        "{m}×{k}·{k}×{n} + bias: flops::gemm_bias"
    );
    if can_run_ours() {
        let mut by_ours = Mat::from_elem((m, n), Real::NAN);
        assert!(dense::own_kernel_bias(
            &x,
            &w.t(),
            false,
            Some(&bias),
            &mut by_ours
        ));
        assert_eq!(bits(&by_ours), bits(&by_mm), "{m}×{k}·{k}×{n} + bias: ours");
    }
}

#[test]
fn a_bias_added_as_outputs_are_stored_gives_the_bits_of_bias_rows_and_beta_one() {
    let mut seed = 100;
    for m in [1, 6, 7, 97] {
        for k in [1, 64, KC + 1, 2 * KC + 3] {
            for n in [1, 14, 16, 33, 192] {
                seed += 1;
                check_bias(m, k, n, seed);
            }
        }
    }
}

#[test]
fn an_underflowed_minus_zero_is_stored_as_plus_zero_as_matrixmultiply_does() {
    // 1e-30 · -1e-30 rounds to -0 in f32 (and is -1e-60 in f64). matrixmultiply writes
    // `α·s + β·C` with `β·C = +0` for β = 0, which turns -0 into +0.
    let a = Mat::from_elem((7, 1), 1e-30);
    let b = Mat::from_elem((1, 17), -1e-30);
    let mut by_mm = Mat::from_elem((7, 17), 5.0);
    general_mat_mul(1.0, &a, &b, 0.0, &mut by_mm);
    let mut by_gemm = Mat::from_elem((7, 17), 5.0);
    ovi_tape::flops::gemm(1.0, &a, &b, 0.0, &mut by_gemm);
    assert_eq!(bits(&by_gemm), bits(&by_mm));
    if can_run_ours() {
        assert!(
            by_mm.iter().all(|v| v.to_bits() == 0),
            "matrixmultiply gives +0"
        );
        let mut by_ours = Mat::from_elem((7, 17), 5.0);
        assert!(dense::own_kernel(&a, &b, false, &mut by_ours));
        assert_eq!(bits(&by_ours), bits(&by_mm));
    }
}

#[test]
fn strided_views_of_a_b_and_c_give_matrixmultiplys_bits() {
    // Column slices (row stride larger than the width) and a C that is a block of a wider
    // matrix, as products on parts of concatenated inputs see them.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
    let a_wide = random(&mut rng, (50, 80));
    let b_wide = random(&mut rng, (90, 40));
    let a = a_wide.slice(s![.., 3..73]);
    let b = b_wide.slice(s![10..80, 5..38]);
    let mut by_mm = random(&mut rng, (60, 50));
    let mut by_gemm = by_mm.clone();
    general_mat_mul(1.0, &a, &b, 1.0, &mut by_mm.slice_mut(s![4..54, 7..40]));
    ovi_tape::flops::gemm(1.0, &a, &b, 1.0, &mut by_gemm.slice_mut(s![4..54, 7..40]));
    assert_eq!(bits(&by_gemm), bits(&by_mm));
}

#[test]
fn a_column_major_output_is_left_to_matrixmultiply_and_agrees() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(10);
    let a = random(&mut rng, (20, 30));
    let b = random(&mut rng, (30, 25));
    let mut c_f = Mat::zeros((20, 25).f());
    let mut c = Mat::zeros((20, 25));
    ovi_tape::flops::gemm(1.0, &a, &b, 0.0, &mut c_f);
    general_mat_mul(1.0, &a, &b, 0.0, &mut c);
    assert!(
        !dense::own_kernel(&a, &b, false, &mut c_f.clone()),
        "C's columns are strided"
    );
    assert_eq!(bits(&c_f.as_standard_layout().to_owned()), bits(&c));
}

#[test]
fn the_kernel_is_ours_exactly_where_the_cpu_has_avx2_and_fma_but_not_avx512() {
    let expected = if cfg!(target_arch = "x86_64")
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
        && !std::is_x86_feature_detected!("avx512f")
    {
        DenseKernel::Avx2Fma6x16
    } else {
        DenseKernel::Matrixmultiply
    };
    assert_eq!(dense::kernel(), expected, "{}", dense::kernel().name());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn random_shapes_give_matrixmultiplys_bits(
        m in 1usize..140, k in 1usize..600, n in 1usize..70,
        at in any::<bool>(), bt in any::<bool>(), seed in any::<u64>(),
    ) {
        check(m, k, n, at, bt, seed);
    }
}

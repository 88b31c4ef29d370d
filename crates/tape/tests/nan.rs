//! NaN through the tape's ReLU, as PyTorch: `relu(NaN) = NaN` forward, and the backward
//! `threshold_backward(g, y, 0) = (y ≤ 0 ? 0 : g)`, so the gradient passes at NaN.

use ovi_tape::{Mat, Real, Tape};

const NAN: Real = Real::NAN;

/// Long enough (37 entries) that the vectorised loops run their bodies and remainders,
/// with NaN, negative zero and the kink at both.
fn inputs() -> Vec<Real> {
    (0..37)
        .map(|k| match k % 6 {
            0 => NAN,
            1 => -1.5,
            2 => 0.0,
            3 => -0.0,
            4 => 0.25 * k as Real,
            _ => -(k as Real),
        })
        .collect()
}

#[test]
fn relu_passes_nan_forward_and_its_gradient_follows_pytorch() {
    let xs = inputs();
    let n = xs.len();
    let mut t = Tape::new();
    let x = t.variable(Mat::from_shape_vec((1, n), xs.clone()).unwrap());
    let w = t.constant(Mat::from_shape_fn((1, n), |(_, j)| 1.0 + j as Real));
    // Two consumers of x: the first contribution overwrites a fresh buffer, the second adds.
    let y1 = t.relu(x);
    let y2 = t.relu(x);
    let p1 = t.mul(y1, w);
    let p2 = t.mul(y2, w);
    let (s1, s2) = (t.sum(p1), t.sum(p2));
    let loss = t.add(s1, s2);
    t.backward(loss);
    let (y, g) = (t.value(y1), t.grad(x).unwrap());
    for (j, &v) in xs.iter().enumerate() {
        let wj = 1.0 + j as Real;
        if v.is_nan() {
            assert!(y[[0, j]].is_nan(), "relu(NaN) at {j} is {}", y[[0, j]]);
            assert_eq!(
                g[[0, j]],
                2.0 * wj,
                "the gradient passes at NaN (entry {j})"
            );
        } else if v > 0.0 {
            assert_eq!(y[[0, j]], v);
            assert_eq!(g[[0, j]], 2.0 * wj);
        } else {
            assert_eq!(y[[0, j]], 0.0);
            assert!(y[[0, j]].is_sign_positive(), "relu(-0) is +0");
            assert_eq!(g[[0, j]], 0.0, "no gradient where x ≤ 0 (entry {j})");
        }
    }
}

#[test]
fn the_scalar_relu_of_the_infer_paths_agrees_with_the_tape_bit_for_bit() {
    let xs = inputs();
    let mut t = Tape::new();
    let x = t.constant(Mat::from_shape_vec((1, xs.len()), xs.clone()).unwrap());
    let y = t.relu(x);
    let mut m = Mat::from_shape_vec((1, xs.len()), xs).unwrap();
    m.mapv_inplace(ovi_tape::scalar::relu);
    for (a, b) in m.iter().zip(t.value(y).iter()) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
}

/// Issue 18, case 2: a row of (log-)softmax whose allowed entries are all NaN or −∞ (a
/// diverged network's logits) gives NaN, as PyTorch does, instead of a panic; a row with
/// one NaN among finite entries is NaN throughout; a fully masked row still panics (a
/// programming error), see `panics.rs`.
#[test]
fn softmax_of_nan_or_minus_infinity_rows_is_nan_not_a_panic() {
    let rows = [
        [NAN, NAN, NAN],
        [Real::NEG_INFINITY, Real::NEG_INFINITY, Real::NEG_INFINITY],
        [1.0, NAN, 2.0],
    ];
    for log in [false, true] {
        for row in rows {
            let mut t = Tape::new();
            let x = t.variable(Mat::from_shape_vec((1, 3), row.to_vec()).unwrap());
            let y = if log {
                t.log_softmax(x, None)
            } else {
                t.softmax(x, None)
            };
            let v = t.value(y);
            assert!(v.iter().all(|z| z.is_nan()), "{row:?} (log {log}): {v:?}");
            let s = t.sum(y);
            t.backward(s);
        }
        // Masked entries stay 0; the allowed ones are NaN.
        let mut t = Tape::new();
        let x = t.constant(Mat::from_shape_vec((1, 3), vec![NAN, 5.0, NAN]).unwrap());
        let mask = ndarray::Array2::from_shape_vec((1, 3), vec![true, false, true]).unwrap();
        let y = if log {
            t.log_softmax(x, Some(&mask))
        } else {
            t.softmax(x, Some(&mask))
        };
        let v = t.value(y);
        assert!(
            v[[0, 0]].is_nan() && v[[0, 2]].is_nan() && v[[0, 1]] == 0.0,
            "{v:?}"
        );
    }
}

/// Issue 18, case 11: the vectorised `exp` of the fused kernels (GRU gates) and `clamp`
/// keep NaN, as libm and PyTorch do, instead of clamping it into a number.
#[test]
fn fast_exp_and_clamp_keep_nan() {
    assert!(ovi_tape::fastmath::exp(NAN).is_nan());
    assert!(ovi_tape::fastmath::exp(-1000.0) >= 0.0);
    assert!((ovi_tape::fastmath::exp(1.0) - std::f64::consts::E as Real).abs() < 1e-5);
    let mut t = Tape::new();
    let x = t.constant(Mat::from_shape_vec((1, 3), vec![NAN, -5.0, 5.0]).unwrap());
    let y = t.clamp(x, -1.0, 1.0);
    let v = t.value(y);
    assert!(v[[0, 0]].is_nan());
    assert_eq!((v[[0, 1]], v[[0, 2]]), (-1.0, 1.0));
}

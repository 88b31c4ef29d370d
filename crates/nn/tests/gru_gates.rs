//! The fused GRU gates (`ovi_nn::gru_gates`, a custom tape op): the gradient against
//! finite differences, and the values against the same cell built from plain tape ops.

use ovi_nn::gru_gates;
use ovi_tape::{gradcheck, Mat, Real, Tape};
use proptest::prelude::*;

fn mat(r: usize, c: usize, vals: &[f64]) -> Mat {
    Mat::from_shape_fn((r, c), |(i, j)| vals[(i * c + j) % vals.len()] as Real)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn gru_gates_gradients_match_finite_differences(
        b in 1usize..5, h in 1usize..5,
        vals in proptest::collection::vec(-2.0f64..2.0, 64),
    ) {
        let gi = mat(b, 3 * h, &vals);
        let gh = mat(b, 3 * h, &vals[7..]);
        let h0 = mat(b, h, &vals[19..]);
        gradcheck(&[gi, gh, h0], |t, v| gru_gates(t, v[0], v[1], v[2])).assert_passed();
    }

    #[test]
    fn gru_gates_equals_the_unfused_cell(
        b in 1usize..4, h in 1usize..4,
        vals in proptest::collection::vec(-2.0f64..2.0, 64),
    ) {
        let (gi, gh, h0) = (mat(b, 3 * h, &vals), mat(b, 3 * h, &vals[5..]), mat(b, h, &vals[11..]));
        let mut t = Tape::new();
        let (a, c, hv) = (t.constant(gi), t.constant(gh), t.constant(h0));
        let fused = gru_gates(&mut t, a, c, hv);
        let (ar, cr) = (t.slice_cols(a, 0, h), t.slice_cols(c, 0, h));
        let (az, cz) = (t.slice_cols(a, h, 2 * h), t.slice_cols(c, h, 2 * h));
        let (an, cn) = (t.slice_cols(a, 2 * h, 3 * h), t.slice_cols(c, 2 * h, 3 * h));
        let r_pre = t.add(ar, cr);
        let r = t.sigmoid(r_pre);
        let z_pre = t.add(az, cz);
        let z = t.sigmoid(z_pre);
        let rc = t.mul(r, cn);
        let n_pre = t.add(an, rc);
        let n = t.tanh(n_pre);
        let one_minus_z = t.scale(z, -1.0);
        let one_minus_z = t.add_scalar(one_minus_z, 1.0);
        let left = t.mul(one_minus_z, n);
        let right = t.mul(z, hv);
        let unfused = t.add(left, right);
        let diff = t.value(fused) - t.value(unfused);
        prop_assert!(diff.iter().all(|d| d.abs() < 1e-5));
    }
}

/// Only `h` requires a gradient: the rule must skip `gi` and `gh` and still give `h` its
/// share `G ⊙ z`.
#[test]
fn gru_gates_gives_a_gradient_only_where_one_is_wanted() {
    let mut t = Tape::new();
    let gi = t.constant(Mat::from_elem((2, 6), 0.3));
    let gh = t.constant(Mat::from_elem((2, 6), -0.2));
    let h = t.variable(Mat::from_elem((2, 2), 0.5));
    let y = gru_gates(&mut t, gi, gh, h);
    assert_eq!(t.op_name(y), "gru_gates");
    let loss = t.sum(y);
    t.backward(loss);
    let z = 1.0 / (1.0 + (-(0.3 - 0.2) as Real).exp());
    for &g in t.grad(h).unwrap() {
        assert!((g - z).abs() < 1e-6, "∂L/∂h = z = {z}, got {g}");
    }
    assert!(t.grad(gi).is_none() && t.grad(gh).is_none());
}

/// `gru_gates_at` reads a step's rows of the stacked input products in place: the same
/// values and the same gradients (of the stacked products, `gh` and `h`) as slicing the
/// rows out and calling `gru_gates`, bit for bit.
#[test]
fn gru_gates_at_equals_slicing_the_rows_out() {
    use ovi_nn::gru_gates_at;
    let (b, h, steps) = (3, 4, 3);
    let vals: Vec<f64> = (0..97)
        .map(|i| ((i * 37) % 41) as f64 / 10.0 - 2.0)
        .collect();
    let run = |in_place: bool| {
        let mut t = Tape::new();
        let gi_all = t.variable(mat(steps * b, 3 * h, &vals));
        let gh = t.variable(mat(b, 3 * h, &vals[3..]));
        let mut hv = t.variable(mat(b, h, &vals[9..]));
        let h0 = hv;
        let mut outs = Vec::new();
        for k in 0..steps {
            hv = if in_place {
                gru_gates_at(&mut t, gi_all, k * b, gh, hv)
            } else {
                let gi = t.slice_rows(gi_all, k * b, (k + 1) * b);
                gru_gates(&mut t, gi, gh, hv)
            };
            outs.push(hv);
        }
        let all = t.concat_rows(&outs);
        let sq = t.square(all);
        let loss = t.sum(sq);
        t.backward(loss);
        let bits = |m: &Mat| m.iter().map(|v| (*v as f64).to_bits()).collect::<Vec<_>>();
        let grads: Vec<Vec<u64>> = [gi_all, gh, h0]
            .iter()
            .map(|&v| bits(t.grad(v).expect("grad")))
            .collect();
        (bits(t.value(all)), grads)
    };
    assert_eq!(run(true), run(false));
}

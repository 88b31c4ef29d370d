//! `Tape::release_value`: a node's value freed while its gradient still flows. The
//! gradients must be the same bits as without the release, and every misuse must fail
//! loudly rather than compute with a missing value.

use ovi_tape::{Mat, Real, Tape, Var};

fn filled(r: usize, c: usize, seed: u32) -> Mat {
    Mat::from_shape_fn((r, c), |(i, j)| {
        let k = (i * 31 + j * 7) as u32 ^ seed.wrapping_mul(2_654_435_761);
        (k % 97) as Real / 48.0 - 1.0
    })
}

/// `L = Σ tanh(Y[1..4]) + Σ concat(Y, Y) · ½` with `Y = X·Wᵀ + b`: the product's value is
/// read by nobody's backward rule (the slice, the concatenation and the sum need only its
/// shape), so it may be freed once its consumers are recorded.
fn graph(t: &mut Tape, release: bool) -> (Var, Var, Var, Var) {
    let x = t.variable(filled(6, 5, 1));
    let w = t.param("w", filled(4, 5, 2).view());
    let b = t.param("b", filled(1, 4, 3).view());
    let y = t.linear(x, w, Some(b));
    let part = t.slice_rows(y, 1, 4);
    let part = t.tanh(part);
    let part = t.sum(part);
    let both = t.concat_rows(&[y, y]);
    let both = t.sum(both);
    let both = t.scale(both, 0.5);
    if release {
        t.release_value(y);
        assert_eq!(t.shape(y), (0, 0), "a released value reads as empty");
        assert_eq!(t.op_name(y), "released");
    }
    let loss = t.add(part, both);
    (loss, x, w, b)
}

#[test]
fn a_released_value_leaves_every_gradient_bit_for_bit() {
    let (mut kept, mut freed) = (Tape::new(), Tape::new());
    let a = graph(&mut kept, false);
    let f = graph(&mut freed, true);
    let bits = |m: &Mat| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    kept.backward(a.0);
    freed.backward(f.0);
    assert_eq!(kept.scalar_value(a.0), freed.scalar_value(f.0));
    for (k, v) in [(a.1, f.1), (a.2, f.2), (a.3, f.3)] {
        let (gk, gf) = (kept.grad(k).unwrap(), freed.grad(v).unwrap());
        assert_eq!(gk.dim(), gf.dim());
        assert_eq!(bits(gk), bits(gf));
    }
    // And the gradients are not all zero: the test compares real numbers.
    assert!(freed.grad(f.2).unwrap().iter().any(|v| *v != 0.0));
}

#[test]
#[should_panic(expected = "freed by release_value")]
fn a_backward_rule_that_reads_a_released_value_panics() {
    let mut t = Tape::new();
    let x = t.variable(filled(3, 2, 4));
    let w = t.param("w", filled(2, 2, 5).view());
    let y = t.linear(x, w, None);
    let c = t.constant(filled(3, 2, 6));
    // The product `y ⊙ c` needs `y`'s value for `c`'s side of the rule.
    let z = t.mul(y, c);
    let loss = t.sum(z);
    t.release_value(y);
    t.backward(loss);
}

#[test]
#[should_panic(expected = "reads its output")]
fn an_op_whose_rule_reads_its_own_output_is_not_released() {
    let mut t = Tape::new();
    let x = t.variable(filled(3, 2, 7));
    let y = t.tanh(x);
    t.release_value(y);
}

#[test]
fn releasing_twice_or_releasing_a_no_grad_value_is_harmless() {
    let mut t = Tape::new();
    let x = t.constant(filled(3, 2, 8));
    let w = t.constant(filled(2, 2, 9));
    let y = t.linear(x, w, None);
    t.release_value(y);
    t.release_value(y);
    assert_eq!(t.shape(y), (0, 0));
    t.clear();
    assert!(t.is_empty());
}

//! Anomaly mode and misuse: the tape stops with a message naming the op and the shapes.

use ovi_tape::{Mat, Real, Tape};

fn m(rows: usize, cols: usize, v: &[Real]) -> Mat {
    Mat::from_shape_vec((rows, cols), v.to_vec()).unwrap()
}

// ------------------------------------------------------------------ anomaly mode

#[test]
#[should_panic(expected = "op `log` produced a non-finite value")]
fn anomaly_mode_names_log_when_its_value_is_not_finite() {
    let mut t = Tape::new();
    t.set_anomaly_mode(true);
    let x = t.variable(m(1, 2, &[1.0, -1.0]));
    let _ = t.log(x);
}

#[test]
#[should_panic(expected = "the backward rule of op `powf`")]
fn anomaly_mode_names_powf_when_its_gradient_is_not_finite() {
    // √x at 0 is a finite 0, but its derivative ½x^(-½) is infinite.
    let mut t = Tape::new();
    t.set_anomaly_mode(true);
    let x = t.variable(m(1, 2, &[0.0, 1.0]));
    let y = t.powf(x, 0.5);
    assert_eq!(t.value(y).as_slice().unwrap(), &[0.0, 1.0]);
    let loss = t.sum(y);
    t.backward(loss);
}

#[test]
fn without_anomaly_mode_non_finite_values_pass_silently() {
    let mut t = Tape::new();
    let x = t.variable(m(1, 2, &[0.0, 1.0]));
    let y = t.powf(x, 0.5);
    let loss = t.sum(y);
    t.backward(loss);
    let g = t.grad(x).unwrap();
    assert!(g[[0, 0]].is_infinite());
    assert_eq!(g[[0, 1]], 0.5);
    let c = t.constant(m(1, 1, &[-1.0]));
    let l = t.log(c);
    assert!(t.scalar_value(l).is_nan());
}

// ------------------------------------------------------------------ misuse

#[test]
#[should_panic(
    expected = "`matmul`: inner dimensions differ: node #0 (variable, 2×3) · node #1 (variable, 4×5)"
)]
fn matmul_shape_mismatch_names_the_op_and_both_shapes() {
    let mut t = Tape::new();
    let a = t.variable(Mat::zeros((2, 3)));
    let b = t.variable(Mat::zeros((4, 5)));
    let _ = t.matmul(a, b);
}

#[test]
#[should_panic(
    expected = "`add`: shapes do not broadcast: node #0 'q' (constant, 2×3) and node #1 (constant, 3×2)"
)]
fn broadcast_mismatch_names_the_op_the_node_names_and_both_shapes() {
    let mut t = Tape::new();
    let a = t.constant(Mat::zeros((2, 3)));
    let a = t.name(a, "q");
    let b = t.constant(Mat::zeros((3, 2)));
    let _ = t.add(a, b);
}

#[test]
#[should_panic(expected = "`linear`: bias must be 1×4")]
fn linear_with_a_wrongly_shaped_bias_panics() {
    let mut t = Tape::new();
    let x = t.constant(Mat::zeros((2, 3)));
    let w = t.param("fc.weight", Mat::zeros((4, 3)).view());
    let b = t.param("fc.bias", Mat::zeros((4, 1)).view());
    let _ = t.linear(x, w, Some(b));
}

#[test]
#[should_panic(expected = "`gather`: index 3 in row 1 is out of range")]
fn gather_out_of_range_names_the_row_and_index() {
    let mut t = Tape::new();
    let x = t.constant(Mat::zeros((2, 3)));
    let _ = t.gather(x, &[0, 3]);
}

#[test]
#[should_panic(expected = "backward needs a 1×1 loss, but node #1 (square, 2×3) is 2×3")]
fn backward_of_a_non_scalar_panics() {
    let mut t = Tape::new();
    let x = t.variable(Mat::zeros((2, 3)));
    let y = t.square(x);
    t.backward(y);
}

#[test]
#[should_panic(expected = "row 0 of node #0 (constant, 1×2) has no allowed entry")]
fn softmax_of_a_row_with_nothing_allowed_panics() {
    let mut t = Tape::new();
    let x = t.constant(Mat::zeros((1, 2)));
    let mask = ndarray::Array2::from_elem((1, 2), false);
    let _ = t.softmax(x, Some(&mask));
}

#[test]
#[should_panic(expected = "does not exist (the tape has 0 nodes; was it cleared?)")]
fn using_a_handle_after_clear_panics() {
    let mut t = Tape::new();
    let x = t.constant(Mat::zeros((1, 1)));
    t.clear();
    let _ = t.value(x);
}

//! The shape checks of the ops, one condition at a time: each misuse alone must be
//! refused (cargo-mutants showed that a check whose `||` became `&&` survived while only
//! the combined misuses were tested; docs/results/mutants.md).

use ovi_tape::{Mat, Tape};

fn t_with(q: (usize, usize), w: (usize, usize)) -> (Tape, ovi_tape::Var, ovi_tape::Var) {
    let mut t = Tape::new();
    let qv = t.variable(Mat::zeros(q));
    let wv = t.variable(Mat::zeros(w));
    (t, qv, wv)
}

#[test]
#[should_panic(expected = "`batched_vec_mat`: needs Q: B×n and W: B×(n·E)")]
fn batched_vec_mat_refuses_different_batch_sizes_alone() {
    // n = 2 divides n·E = 6; only B differs (3 vs 4).
    let (mut t, q, w) = t_with((3, 2), (4, 6));
    let _ = t.batched_vec_mat(q, w);
}

#[test]
#[should_panic(expected = "`batched_vec_mat`: needs Q: B×n and W: B×(n·E)")]
fn batched_vec_mat_refuses_a_width_that_is_not_a_multiple_of_n_alone() {
    // Same B; 7 is not a multiple of n = 2.
    let (mut t, q, w) = t_with((3, 2), (3, 7));
    let _ = t.batched_vec_mat(q, w);
}

#[test]
fn batched_vec_mat_accepts_consistent_shapes() {
    let (mut t, q, w) = t_with((3, 2), (3, 6));
    let y = t.batched_vec_mat(q, w);
    assert_eq!(t.shape(y), (3, 3));
}

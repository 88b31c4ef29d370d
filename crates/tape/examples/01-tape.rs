//! 01-tape: record a tiny network on the tape, differentiate it, read the gradients.
//!
//! Run with `cargo run -p ovi-tape --example 01-tape`. The walk-through is in
//! `docs/01-autodiff.md`, whose code blocks are excerpts of this file.

use ovi_tape::{gradcheck, Mat, Real, Tape, Var};

/// A 2 → 3 → 1 network: `y = tanh(x·W₁ᵀ + b₁)·W₂ᵀ + b₂`, one output row per sample.
fn net(t: &mut Tape, x: Var, [w1, b1, w2, b2]: [Var; 4]) -> Var {
    let z = t.linear(x, w1, Some(b1));
    let h = t.tanh(z);
    let h = t.name(h, "hidden");
    let y = t.linear(h, w2, Some(b2));
    t.name(y, "y")
}

/// The mean squared error `L = (1/n) Σᵢ (yᵢ − targetᵢ)²`, a 1 × 1 node.
fn mse(t: &mut Tape, y: Var, target: Var) -> Var {
    let d = t.sub(y, target);
    let d2 = t.square(d);
    let loss = t.mean(d2);
    t.name(loss, "loss")
}

fn main() {
    // Four samples (rows) of two features, and one regression target per sample.
    let x = Mat::from_shape_vec((4, 2), vec![0.5, -1.0, 1.5, 0.2, -0.3, 0.8, 1.0, 1.0]).unwrap();
    let target = Mat::from_shape_vec((4, 1), vec![1.0, -0.5, 0.25, 0.0]).unwrap();

    // Parameters live outside the tape, in PyTorch shapes: weight is out × in, bias 1 × out.
    let w1 = Mat::from_shape_vec((3, 2), vec![0.4, -0.2, 0.1, 0.7, -0.5, 0.3]).unwrap();
    let b1 = Mat::from_shape_vec((1, 3), vec![0.0, 0.1, -0.1]).unwrap();
    let w2 = Mat::from_shape_vec((1, 3), vec![0.6, -0.4, 0.9]).unwrap();
    let b2 = Mat::from_shape_vec((1, 1), vec![0.05]).unwrap();

    // The forward pass records one node per op. Parameters enter as named leaves (copied
    // into the tape's pooled storage); the data and the target are constants.
    let mut tape = Tape::new();
    let xv = tape.constant(x.clone());
    let tv = tape.constant(target.clone());
    let params = [
        tape.param("fc1.weight", w1.view()),
        tape.param("fc1.bias", b1.view()),
        tape.param("fc2.weight", w2.view()),
        tape.param("fc2.bias", b2.view()),
    ];
    let y = net(&mut tape, xv, params);
    let loss = mse(&mut tape, y, tv);

    // Intermediate gradients are recycled during backward unless we ask to keep them.
    let hidden = tape.find("hidden").unwrap();
    tape.retain_grad(hidden);

    // One reverse walk over the tape fills in ∂L/∂(every param).
    tape.backward(loss);
    println!("loss = {:.6}", tape.scalar_value(loss));
    println!("{}", tape.report_named());

    // Check ∂L/∂W₂ by hand. With r = y − target and n samples, ∂L/∂y = (2/n)·r, and for
    // y = h·W₂ᵀ + b₂ the matmul rule gives ∂L/∂W₂ = (∂L/∂y)ᵀ·h.
    let n = x.nrows() as Real;
    let dy = (tape.value(y) - &target) * (2.0 / n);
    let by_hand = dy.t().dot(tape.value(hidden));
    let from_tape = tape.grad_by_name("fc2.weight").unwrap();
    println!("∂L/∂fc2.weight by hand: {by_hand}");
    println!("∂L/∂fc2.weight on tape: {from_tape}");
    for (a, b) in by_hand.iter().zip(from_tape) {
        assert!(
            (a - b).abs() < 1e-5,
            "hand-derived and tape gradients differ"
        );
    }

    // Every parameter gradient against central finite differences.
    let report = gradcheck(&[w1, b1, w2, b2], |t, p| {
        let xv = t.constant(x.clone());
        let tv = t.constant(target.clone());
        let y = net(t, xv, [p[0], p[1], p[2], p[3]]);
        mse(t, y, tv)
    });
    report.assert_passed();
    println!(
        "gradcheck: {} entries, worst mixed error {:.2e} (tolerance {:.0e})",
        report.checked, report.max_error, report.tol
    );
}

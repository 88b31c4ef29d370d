//! `ovi-tape`: reverse-mode automatic differentiation over 2-D matrices.
//!
//! A [`Tape`] is a Wengert list: every op appends one node holding its value and what its
//! backward rule needs; a [`Var`] is an index into that list. [`Tape::backward`] walks the
//! list once in reverse, applying each op's vector–Jacobian product (VJP). Every value is
//! an `ndarray` matrix whose rows are samples; scalars are 1 × 1.
//!
//! Three ideas, named as in the docs (`docs/01-autodiff.md`):
//! 1. **What the forward saves**: [`Tape`] stores each node's value; an op saves extra
//!    state only when its VJP needs more than its inputs and output (the argmax of
//!    `max_rows`, the indices of `gather`), and declares the matrices it saved so that
//!    [`Tape::clear`] recycles them.
//! 2. **The forward/backward pair**: the ops are grouped as in candle (unary, binary,
//!    reduce, softmax, index, matmul, …); each file in `src/ops/` holds a group's forward
//!    methods and VJPs side by side, with the formula in the doc comment.
//! 3. **The tape walk**: `src/backward.rs`, one loop in reverse creation order, and the one
//!    `match` that reaches every group's backward rule.
//!
//! Ops with their own backward rule can live in other crates: implement [`CustomOp`] and
//! record the node with [`Tape::custom`] (the fused GRU gates of `ovi-nn` and QMIX's
//! products in `ovi-mixers` do).
//!
//! # A tour
//! ```
//! use ovi_tape::{Mat, Tape};
//! let mut t = Tape::new();
//! // A Linear layer y = x·Wᵀ + b on two samples, then a scalar loss.
//! let x = t.constant(Mat::from_shape_vec((2, 3), vec![1.0, 2.0, 3.0, 0.5, -1.0, 0.0]).unwrap());
//! let w = t.param("fc.weight", Mat::from_elem((1, 3), 0.1).view());
//! let b = t.param("fc.bias", Mat::from_elem((1, 1), 0.2).view());
//! let y = t.linear(x, w, Some(b));
//! let y2 = t.square(y);
//! let loss = t.mean(y2);
//! t.backward(loss);
//! // ∂L/∂b = mean of 2y over the two samples: y = (0.8, 0.15).
//! let db = t.grad_by_name("fc.bias").unwrap()[[0, 0]];
//! assert!((db - (0.8 + 0.15)).abs() < 1e-6);
//! println!("{}", t.report_named());
//! ```
#![warn(missing_docs)]
#![doc(test(attr(deny(warnings))))]

mod backward;
mod custom;
pub mod dense;
#[cfg(target_arch = "x86_64")]
mod dense_avx2;
pub mod fastmath;
pub mod flops;
mod gradcheck;
pub(crate) mod ops;
mod pool;
mod report;
pub mod scalar;
mod tape;

pub use custom::{CustomOp, GradAcc, Recycler};
pub use gradcheck::{gradcheck, gradcheck_with, GradcheckOptions, GradcheckReport};
pub use report::{Report, ReportRow};
pub use tape::{Tape, Var};

/// The scalar type of the whole stack: `f32`, or `f64` with the cargo feature `f64`
/// (for finite-difference gradient checks at 1e-6).
#[cfg(not(feature = "f64"))]
pub type Real = f32;
/// The scalar type of the whole stack: `f32`, or `f64` with the cargo feature `f64`
/// (for finite-difference gradient checks at 1e-6).
#[cfg(feature = "f64")]
pub type Real = f64;

/// A matrix of [`Real`]s; rows are samples.
pub type Mat = ndarray::Array2<Real>;

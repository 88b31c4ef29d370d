//! `ovi-nn`: layers, parameters, optimisers and checkpoints on top of `ovi-tape`, with
//! PyTorch's semantics, names and shapes so that weights and results carry over from the
//! PyTorch reference code.
//!
//! # A tour
//! ```
//! use ovi_nn::{init, Mlp, ParamStore};
//! use ovi_tape::{Mat, Tape};
//! let mut rng = init::rng(0);
//! let mut store = ParamStore::new();
//! let mlp = Mlp::new(&mut store, "V", &[5, 32, 1], &mut rng); // V.0.*, V.2.*
//! assert!(store.id("V.2.bias").is_some());
//!
//! let mut t = Tape::new();
//! let p = store.bind(&mut t);
//! let x = t.constant(Mat::ones((4, 5)));
//! let v = mlp.forward(&mut t, &p, x);
//! let loss = t.mean(v);
//! t.backward(loss);
//! let grads = store.grads(&t, &p);
//! assert_eq!(grads.get(store.id("V.0.weight").unwrap()).dim(), (32, 5));
//! // The tape-free forward agrees with the tape's.
//! let v2 = mlp.infer(&store, Mat::ones((4, 5)).view());
//! assert!((&v2 - t.value(v)).iter().all(|d| d.abs() < 1e-5));
//! ```
#![warn(missing_docs)]
#![doc(test(attr(deny(warnings))))]

mod gru;
pub mod init;
mod linear;
mod mlp;
mod store;

pub use gru::GruCell;
pub use linear::Linear;
pub use mlp::Mlp;
pub use store::{Bound, Grads, Param, ParamId, ParamStore};

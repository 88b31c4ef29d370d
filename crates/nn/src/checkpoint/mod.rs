//! Checkpoints: safetensors files with PyTorch names and shapes, written atomically and
//! read defensively.
//!
//! # Format
//! A safetensors file is an 8-byte little-endian header length `N`, `N` bytes of JSON
//! header, then the data section. The header maps each tensor name to its `dtype`,
//! `shape` and `data_offsets` (a byte range of the data section), plus an optional
//! `__metadata__` map of strings. Tensors are little-endian and row-major.
//!
//! - **Parameters** ([`save_params`], [`save_prefixed`]): one tensor per parameter under
//!   its PyTorch `state_dict` name and PyTorch shape (Linear weight `[out, in]`, biases
//!   1-D `[out]`), dtype `F32` (`F64` in the `f64` build), metadata `{"format": "pt"}`.
//!   PyTorch loads it with `load_state_dict(safetensors.torch.load_file(p), strict=True)`.
//! - **Optimiser state** ([`crate::optim::Optimizer::save_state`]): a separate file, so that
//!   the parameter file stays a plain `state_dict`. Tensors are PyTorch's state names after
//!   the parameter's: `{param}.square_avg` (RMSprop) or `{param}.exp_avg` and
//!   `{param}.exp_avg_sq` (Adam), in the parameter's shape. Metadata: `format =
//!   "ovi-optim"`, `version = "1"`, `kind = "rmsprop" | "adam"`, `step` (the number of
//!   steps taken, decimal) and the hyper-parameters for the record (`lr`, `alpha`, `eps`,
//!   `beta1`, `beta2`, printed so that they parse back exactly).
//! - **Any tensors** ([`save_tensors`], [`load_tensors`]): inputs and gradient dumps.
//!
//! # Reading defensively
//! Loading accepts `F32` or `F64` and converts to [`ovi_tape::Real`]. Before the header is
//! read, its length field is checked against the file size (a field claiming 2⁶⁰ bytes is an
//! error, not an allocation). Each tensor's offsets are checked against the data section
//! and its dtype and shape, naming the tensor; then the safetensors crate validates the
//! layout as a whole. A loader that expects particular tensors lists **every** missing,
//! unexpected, misshapen or wrongly typed tensor in one [`CheckpointError::Tensors`].
//!
//! # Writing atomically
//! See [`write_atomic`]: the destination holds either the old file or the complete new one.

mod atomic;
mod error;
mod params;
mod tensors;

pub use atomic::write_atomic;
pub use error::{CheckpointError, TensorProblem};
pub use params::{load_into, load_prefixed, save_params, save_prefixed, store_tensors};
pub use tensors::{
    load_tensors, save_tensors, save_tensors_with_metadata, NamedTensor, TensorFile, REAL_DTYPE,
};

/// The safetensors element type, re-exported for [`REAL_DTYPE`].
pub use safetensors::Dtype;

pub(crate) use tensors::compare;

//! Errors when a mixer is rebuilt from loaded weights.

/// Why a set of weights does not describe a valid module.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShapeError {
    /// A tensor the module needs is absent.
    #[error("missing tensor `{0}`")]
    Missing(String),
    /// A tensor the module needs is absent, and the other tensors fix its shape.
    #[error("missing tensor `{name}` (expected shape {expected:?})")]
    MissingWithShape {
        /// The tensor.
        name: String,
        /// The shape the other tensors imply.
        expected: Vec<usize>,
    },
    /// A tensor's shape disagrees with what the other tensors imply.
    #[error("tensor `{name}` has shape {found:?}, expected {expected}")]
    Shape {
        /// The tensor.
        name: String,
        /// Its shape.
        found: Vec<usize>,
        /// What the other tensors imply, in words (`[64, 5]`, `[n·E, H] with n·E divisible by E = 32`).
        expected: String,
    },
}

//! The typed errors of checkpoint reading and writing.

use std::fmt;
use std::path::{Path, PathBuf};

/// One way a tensor in a file disagrees with what the reader expected.
///
/// A [`CheckpointError::Tensors`] lists every problem of a file at once, so that a user
/// fixing a converted checkpoint sees the whole picture in one run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TensorProblem {
    /// A tensor the reader needs is not in the file.
    Missing {
        /// The tensor's name.
        name: String,
        /// The shape the reader expected, when it knows one.
        expected: Option<Vec<usize>>,
    },
    /// The file holds a tensor the reader has no place for.
    Unexpected {
        /// The tensor's name.
        name: String,
        /// Its shape in the file.
        found: Vec<usize>,
    },
    /// The tensor is there with another shape.
    Shape {
        /// The tensor's name.
        name: String,
        /// The shape the reader expected.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// The tensor's element type is not F32 or F64.
    Dtype {
        /// The tensor's name.
        name: String,
        /// The dtype in the file, as safetensors spells it (`I32`, `F16`, ...).
        found: String,
    },
}

impl TensorProblem {
    /// The name of the tensor concerned.
    pub fn name(&self) -> &str {
        match self {
            TensorProblem::Missing { name, .. }
            | TensorProblem::Unexpected { name, .. }
            | TensorProblem::Shape { name, .. }
            | TensorProblem::Dtype { name, .. } => name,
        }
    }
}

impl fmt::Display for TensorProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TensorProblem::Missing {
                name,
                expected: Some(shape),
            } => write!(f, "missing tensor `{name}` (expected shape {shape:?})"),
            TensorProblem::Missing {
                name,
                expected: None,
            } => write!(f, "missing tensor `{name}`"),
            TensorProblem::Unexpected { name, found } => {
                write!(f, "unexpected tensor `{name}` (shape {found:?})")
            }
            TensorProblem::Shape {
                name,
                expected,
                found,
            } => write!(
                f,
                "tensor `{name}` has shape {found:?}, expected {expected:?}"
            ),
            TensorProblem::Dtype { name, found } => {
                write!(f, "tensor `{name}` has dtype {found}, expected F32 or F64")
            }
        }
    }
}

/// Everything that can go wrong reading or writing a tensor file.
///
/// Every variant names the file; [`CheckpointError::Tensors`] names every tensor that does
/// not fit. User files never cause a panic: a damaged or hostile file is one of these.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CheckpointError {
    /// The operating system refused (missing file, permissions, full disk, ...).
    #[error("{}: {action}: {source}", .path.display())]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// What was being done (`reading`, `renaming the temporary file into place`, ...).
        action: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The path exists but is not a regular file.
    #[error("{}: not a regular file ({what})", .path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is instead (`a directory`, ...).
        what: &'static str,
    },
    /// The bytes are not a well-formed safetensors file (truncated, corrupt header, bad
    /// offsets, ...).
    #[error("{}: not a valid safetensors file: {reason}", .path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the tensor when one is concerned.
        reason: String,
    },
    /// The file is well formed but its tensors do not match what was expected.
    #[error("{}: {}", .path.display(), list_problems(.problems))]
    Tensors {
        /// The file.
        path: PathBuf,
        /// Every problem found, in a stable order.
        problems: Vec<TensorProblem>,
    },
    /// The `__metadata__` map lacks an entry or holds a wrong one (e.g. optimiser state of
    /// another kind).
    #[error("{}: metadata: {reason}", .path.display())]
    Metadata {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A tensor handed to a writer is inconsistent (data length vs shape, duplicate name).
    #[error("{}: cannot save tensor `{name}`: {reason}", .path.display())]
    InvalidTensor {
        /// The destination file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// What is wrong.
        reason: String,
    },
}

impl CheckpointError {
    /// The tensor problems, if this is a [`CheckpointError::Tensors`] (empty otherwise).
    pub fn problems(&self) -> &[TensorProblem] {
        match self {
            CheckpointError::Tensors { problems, .. } => problems,
            _ => &[],
        }
    }

    pub(crate) fn io(path: &Path, action: &'static str, source: std::io::Error) -> Self {
        CheckpointError::Io {
            path: path.to_path_buf(),
            action,
            source,
        }
    }

    pub(crate) fn format(path: &Path, reason: impl Into<String>) -> Self {
        CheckpointError::Format {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }

    pub(crate) fn metadata(path: &Path, reason: impl Into<String>) -> Self {
        CheckpointError::Metadata {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}

fn list_problems(problems: &[TensorProblem]) -> String {
    let mut s = match problems.len() {
        1 => String::from("1 tensor mismatch:"),
        n => format!("{n} tensor mismatches:"),
    };
    for p in problems {
        s.push_str("\n  - ");
        s.push_str(&p.to_string());
    }
    s
}

//! Writing the result of `ovi grads`: safetensors in the dtype asked for (whatever this
//! build's `Real` is), atomically.

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;

use ovi_nn::checkpoint::write_atomic;
use safetensors::{Dtype as StDtype, View};

use super::check::Job;
use super::compute::Output;
use super::{Dtype, ModuleArgs as Args};
use crate::CliError;

/// One tensor's little-endian bytes in the output dtype.
struct Encoded<'a> {
    dtype: StDtype,
    shape: &'a [usize],
    bytes: Vec<u8>,
}

impl View for &Encoded<'_> {
    fn dtype(&self) -> StDtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Refuses an `--out` that is one of the input files (it would be replaced).
pub(crate) fn refuse_overwriting_inputs(args: &Args) -> Result<(), CliError> {
    refuse_overwriting(
        &args.out,
        &[("--weights", &args.weights), ("--inputs", &args.inputs)],
    )
}

/// Refuses an `out` that is one of the `(flag, path)` input files.
pub(crate) fn refuse_overwriting(out: &Path, inputs: &[(&str, &Path)]) -> Result<(), CliError> {
    let Ok(canon) = std::fs::canonicalize(out) else {
        return Ok(()); // does not exist yet
    };
    for (flag, path) in inputs {
        if std::fs::canonicalize(path).is_ok_and(|p| p == canon) {
            return Err(CliError::input(format!(
                "--out {} is the {flag} file; refusing to overwrite it",
                out.display()
            )));
        }
    }
    Ok(())
}

/// Writes every tensor of `out` to `--out` in `--dtype`, with a small `__metadata__`
/// (module, loss, the inferred dimensions, the precision of the computation).
pub(crate) fn write(args: &Args, job: &Job, out: &Output) -> Result<(), String> {
    let metadata = HashMap::from([
        ("producer".to_string(), "ovi grads".to_string()),
        ("module".to_string(), args.module.name().to_string()),
        ("dims".to_string(), job.describe()),
        (
            "loss".to_string(),
            format!("sum({})", args.module.output_name()),
        ),
        (
            "computed_in".to_string(),
            std::any::type_name::<ovi_tape::Real>().to_string(),
        ),
    ]);
    write_tensors(&args.out, args.dtype, &out.tensors, metadata)
}

/// Writes `tensors` to `path` in `dtype` with `metadata`, atomically (a failed write
/// leaves no file behind).
// `Real` is f32 or f64 depending on the build, so one of the two casts is a no-op.
#[allow(clippy::unnecessary_cast)]
pub(crate) fn write_tensors(
    path: &Path,
    dtype: Dtype,
    tensors: &[ovi_nn::checkpoint::NamedTensor],
    metadata: HashMap<String, String>,
) -> Result<(), String> {
    let st_dtype = match dtype {
        Dtype::F32 => StDtype::F32,
        Dtype::F64 => StDtype::F64,
    };
    let encoded: Vec<(&str, Encoded<'_>)> = tensors
        .iter()
        .map(|t| {
            let bytes = match dtype {
                Dtype::F32 => t
                    .data
                    .iter()
                    .flat_map(|&x| (x as f32).to_le_bytes())
                    .collect(),
                Dtype::F64 => t
                    .data
                    .iter()
                    .flat_map(|&x| (x as f64).to_le_bytes())
                    .collect(),
            };
            (
                t.name.as_str(),
                Encoded {
                    dtype: st_dtype,
                    shape: &t.shape,
                    bytes,
                },
            )
        })
        .collect();
    let bytes = safetensors::serialize(encoded.iter().map(|(n, e)| (*n, e)), Some(metadata))
        .map_err(|e| format!("{}: serialising failed: {e}", path.display()))?;
    write_atomic(path, &bytes).map_err(|e| e.to_string())
}

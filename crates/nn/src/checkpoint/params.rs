//! Parameter checkpoints: a [`ParamStore`] as a safetensors file with PyTorch names and
//! shapes, loadable by `load_state_dict(strict=True)`.

use super::tensors::{compare, serialize, RawFile};
use super::{write_atomic, CheckpointError, NamedTensor};
use crate::store::ParamStore;
use std::collections::BTreeMap;
use std::path::Path;

/// Every parameter of `store` as a tensor named `{prefix}{name}`, in its PyTorch shape
/// (biases 1-D), in store order.
pub fn store_tensors(store: &ParamStore, prefix: &str) -> Vec<NamedTensor> {
    store
        .iter()
        .map(|(_, p)| NamedTensor::from_mat(format!("{prefix}{}", p.name), &p.shape, &p.value))
        .collect()
}

/// Saves every parameter of `store` under its own name (atomically; F32, or F64 in the
/// `f64` build).
///
/// ```
/// use ovi_nn::{checkpoint, init, GruCell, ParamStore};
/// let dir = std::env::temp_dir().join(format!("ovi-doc-params-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// let path = dir.join("agent.safetensors");
/// let mut store = ParamStore::new();
/// GruCell::new(&mut store, "rnn", 4, 8, &mut init::rng(1));
/// checkpoint::save_params(&path, &store).unwrap();
///
/// let mut other = ParamStore::new();
/// GruCell::new(&mut other, "rnn", 4, 8, &mut init::rng(2));
/// checkpoint::load_into(&mut other, &path).unwrap();
/// assert_eq!(other, store);
///
/// let mut wrong = ParamStore::new();
/// GruCell::new(&mut wrong, "rnn", 4, 6, &mut init::rng(2));
/// let err = checkpoint::load_into(&mut wrong, &path).unwrap_err();
/// assert!(err.to_string().contains("tensor `rnn.weight_hh` has shape [24, 8], expected [18, 6]"));
/// std::fs::remove_dir_all(&dir).unwrap();
/// ```
pub fn save_params(path: impl AsRef<Path>, store: &ParamStore) -> Result<(), CheckpointError> {
    save_prefixed(path, &[("", store)])
}

/// Saves several stores into one file, each parameter named `{prefix}{name}` — a
/// learner's checkpoint with `agent.`, `mixer.`, `target.agent.`, ... components.
pub fn save_prefixed(
    path: impl AsRef<Path>,
    parts: &[(&str, &ParamStore)],
) -> Result<(), CheckpointError> {
    let path = path.as_ref();
    let tensors: Vec<NamedTensor> = parts
        .iter()
        .flat_map(|&(prefix, store)| store_tensors(store, prefix))
        .collect();
    // `format: pt` is what `safetensors.torch.save_file` writes; tools look for it.
    let metadata = BTreeMap::from([("format".to_string(), "pt".to_string())]);
    let bytes = serialize(path, &tensors, &metadata)?;
    write_atomic(path, &bytes)
}

/// Loads a file written by [`save_params`] (or by PyTorch) into `store`.
///
/// Strict, like `load_state_dict(strict=True)`: every parameter must be present with its
/// exact PyTorch shape and an F32 or F64 dtype, and the file must hold nothing else. Every
/// mismatch is reported in one [`CheckpointError::Tensors`]; on any error `store` is left
/// unchanged.
pub fn load_into(store: &mut ParamStore, path: impl AsRef<Path>) -> Result<(), CheckpointError> {
    load_prefixed(path, &mut [("", store)])
}

/// Loads a file written by [`save_prefixed`] into several stores; strict over the union
/// (every tensor of the file must belong to one of the parts). On error no store changes.
pub fn load_prefixed(
    path: impl AsRef<Path>,
    parts: &mut [(&str, &mut ParamStore)],
) -> Result<(), CheckpointError> {
    let raw = RawFile::read(path.as_ref())?;
    let names: Vec<(String, Vec<usize>)> = parts
        .iter()
        .flat_map(|(prefix, store)| {
            store
                .iter()
                .map(move |(_, p)| (format!("{prefix}{}", p.name), p.shape.clone()))
        })
        .collect();
    let expected: Vec<(&str, &[usize])> = names
        .iter()
        .map(|(n, s)| (n.as_str(), s.as_slice()))
        .collect();
    let found: Vec<_> = raw
        .entries
        .iter()
        .map(|e| (e.name.as_str(), e.shape.as_slice(), Some(e.dtype)))
        .collect();
    let problems = compare(&found, &expected, false);
    if !problems.is_empty() {
        return Err(CheckpointError::Tensors {
            path: raw.path,
            problems,
        });
    }
    let mut k = 0;
    for (_, store) in parts.iter_mut() {
        for value in store.values_mut() {
            let entry = raw.entry(&names[k].0).expect("checked present by compare");
            let data = raw.decode(entry);
            value.iter_mut().zip(data).for_each(|(v, x)| *v = x);
            k += 1;
        }
    }
    Ok(())
}

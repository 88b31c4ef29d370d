//! Optimisers with PyTorch's exact update rules: [`RmsProp`] (pymarl's choice) and
//! [`Adam`], behind the [`Optimizer`] enum a learner picks by config.
//!
//! An optimiser holds one state tensor (or two) per parameter, in store order, allocated
//! as zeros at the first step. [`Optimizer::save_state`] and [`Optimizer::load_state`]
//! write and read that state (format in [`crate::checkpoint`]) so that a resumed run
//! continues bit for bit as if it had never stopped.
//!
//! ```
//! use ovi_nn::optim::{Optimizer, OptimizerKind};
//! let kind: OptimizerKind = "rmsprop".parse().unwrap();
//! let opt = Optimizer::new(kind, 5e-4);
//! assert_eq!(opt.kind().name(), "rmsprop");
//! assert_eq!(opt.steps(), 0);
//! ```

mod adam;
mod rmsprop;

pub use adam::Adam;
pub use rmsprop::RmsProp;

use crate::checkpoint::{
    compare, load_tensors, save_tensors_with_metadata, CheckpointError, NamedTensor, TensorFile,
};
use crate::store::{Grads, ParamStore};
use ovi_tape::Mat;
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// Which optimiser: the config value `"rmsprop"` or `"adam"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OptimizerKind {
    /// [`RmsProp`].
    RmsProp,
    /// [`Adam`].
    Adam,
}

impl OptimizerKind {
    /// The config spelling: `"rmsprop"` or `"adam"`.
    pub fn name(self) -> &'static str {
        match self {
            OptimizerKind::RmsProp => "rmsprop",
            OptimizerKind::Adam => "adam",
        }
    }
}

impl fmt::Display for OptimizerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The error of parsing an [`OptimizerKind`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown optimiser `{0}` (expected `rmsprop` or `adam`)")]
pub struct UnknownOptimizer(pub String);

impl FromStr for OptimizerKind {
    type Err = UnknownOptimizer;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "rmsprop" => Ok(OptimizerKind::RmsProp),
            "adam" => Ok(OptimizerKind::Adam),
            _ => Err(UnknownOptimizer(s.to_string())),
        }
    }
}

/// RMSprop or Adam, chosen at run time.
#[derive(Clone, Debug, PartialEq)]
pub enum Optimizer {
    /// PyTorch's RMSprop.
    RmsProp(RmsProp),
    /// PyTorch's Adam.
    Adam(Adam),
}

impl From<RmsProp> for Optimizer {
    fn from(o: RmsProp) -> Self {
        Optimizer::RmsProp(o)
    }
}

impl From<Adam> for Optimizer {
    fn from(o: Adam) -> Self {
        Optimizer::Adam(o)
    }
}

impl Optimizer {
    /// An optimiser of `kind` with learning rate `lr` and the other settings at their
    /// defaults (RMSprop: pymarl's α 0.99, ε 1e-5; Adam: PyTorch's β (0.9, 0.999), ε 1e-8).
    pub fn new(kind: OptimizerKind, lr: f64) -> Self {
        match kind {
            OptimizerKind::RmsProp => Optimizer::RmsProp(RmsProp {
                lr,
                ..RmsProp::default()
            }),
            OptimizerKind::Adam => Optimizer::Adam(Adam {
                lr,
                ..Adam::default()
            }),
        }
    }

    /// Which optimiser this is.
    pub fn kind(&self) -> OptimizerKind {
        match self {
            Optimizer::RmsProp(_) => OptimizerKind::RmsProp,
            Optimizer::Adam(_) => OptimizerKind::Adam,
        }
    }

    /// One update of every parameter of `store` (see [`RmsProp::step`], [`Adam::step`]).
    pub fn step(&mut self, store: &mut ParamStore, grads: &Grads) {
        match self {
            Optimizer::RmsProp(o) => o.step(store, grads),
            Optimizer::Adam(o) => o.step(store, grads),
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        match self {
            Optimizer::RmsProp(o) => o.steps,
            Optimizer::Adam(o) => o.steps,
        }
    }

    /// The learning rate.
    pub fn lr(&self) -> f64 {
        match self {
            Optimizer::RmsProp(o) => o.lr,
            Optimizer::Adam(o) => o.lr,
        }
    }

    /// Sets the learning rate (for schedules); the state is kept.
    pub fn set_lr(&mut self, lr: f64) {
        match self {
            Optimizer::RmsProp(o) => o.lr = lr,
            Optimizer::Adam(o) => o.lr = lr,
        }
    }

    /// The state as named tensors (`{param}.square_avg`, or `{param}.exp_avg` and
    /// `{param}.exp_avg_sq`, in the parameters' PyTorch shapes; zeros before the first
    /// step) and the metadata map (`format`, `version`, `kind`, `step`, hyper-parameters).
    pub fn state_tensors(
        &self,
        store: &ParamStore,
    ) -> (Vec<NamedTensor>, BTreeMap<String, String>) {
        let mut meta = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            meta.insert(k.to_string(), v);
        };
        put("format", STATE_FORMAT.to_string());
        put("version", STATE_VERSION.to_string());
        put("kind", self.kind().name().to_string());
        put("step", self.steps().to_string());
        let mut tensors = Vec::new();
        match self {
            Optimizer::RmsProp(o) => {
                put("lr", o.lr.to_string());
                put("alpha", o.alpha.to_string());
                put("eps", o.eps.to_string());
                push_state(&mut tensors, store, "square_avg", &o.square_avg);
            }
            Optimizer::Adam(o) => {
                put("lr", o.lr.to_string());
                put("beta1", o.beta1.to_string());
                put("beta2", o.beta2.to_string());
                put("eps", o.eps.to_string());
                push_state(&mut tensors, store, "exp_avg", &o.exp_avg);
                push_state(&mut tensors, store, "exp_avg_sq", &o.exp_avg_sq);
            }
        }
        (tensors, meta)
    }

    /// Restores the state from tensors and metadata as written by
    /// [`Optimizer::state_tensors`], for the parameters of `store`.
    ///
    /// The kind must match this optimiser's; the hyper-parameters stay this optimiser's
    /// (the file's are a record). Every missing, unexpected or misshapen state tensor is
    /// reported in one error; on error the optimiser is unchanged.
    pub fn restore(
        &mut self,
        file: &TensorFile,
        store: &ParamStore,
    ) -> Result<(), CheckpointError> {
        let meta = |key: &str| {
            file.meta(key).ok_or_else(|| {
                CheckpointError::metadata(
                    &file.path,
                    format!("no `{key}` entry (not an ovi optimiser state file?)"),
                )
            })
        };
        if meta("format")? != STATE_FORMAT {
            return Err(CheckpointError::metadata(
                &file.path,
                format!(
                    "`format` is `{}`, expected `{STATE_FORMAT}`",
                    meta("format")?
                ),
            ));
        }
        if meta("version")? != STATE_VERSION {
            return Err(CheckpointError::metadata(
                &file.path,
                format!(
                    "`version` is `{}`, this build reads `{STATE_VERSION}`",
                    meta("version")?
                ),
            ));
        }
        let kind = meta("kind")?;
        if kind != self.kind().name() {
            return Err(CheckpointError::metadata(
                &file.path,
                format!(
                    "the state is for `{kind}`, this optimiser is `{}`",
                    self.kind()
                ),
            ));
        }
        let step: u64 = meta("step")?.parse().map_err(|_| {
            CheckpointError::metadata(
                &file.path,
                format!(
                    "`step` is `{}`, not a count",
                    file.meta("step").unwrap_or("")
                ),
            )
        })?;
        let suffixes: &[&str] = match self {
            Optimizer::RmsProp(_) => &["square_avg"],
            Optimizer::Adam(_) => &["exp_avg", "exp_avg_sq"],
        };
        let names: Vec<(String, Vec<usize>)> = suffixes
            .iter()
            .flat_map(|s| {
                store
                    .iter()
                    .map(move |(_, p)| (format!("{}.{s}", p.name), p.shape.clone()))
            })
            .collect();
        let expected: Vec<(&str, &[usize])> = names
            .iter()
            .map(|(n, s)| (n.as_str(), s.as_slice()))
            .collect();
        let found: Vec<_> = file
            .tensors
            .iter()
            .map(|t| (t.name.as_str(), t.shape.as_slice(), None))
            .collect();
        let problems = compare(&found, &expected, false);
        if !problems.is_empty() {
            return Err(CheckpointError::Tensors {
                path: file.path.clone(),
                problems,
            });
        }
        let read = |suffix: &str| -> Vec<Mat> {
            store
                .iter()
                .map(|(_, p)| {
                    let t = file
                        .get(&format!("{}.{suffix}", p.name))
                        .expect("checked by compare");
                    Mat::from_shape_vec(p.value.dim(), t.data.clone()).expect("checked by compare")
                })
                .collect()
        };
        match self {
            Optimizer::RmsProp(o) => {
                o.square_avg = read("square_avg");
                o.steps = step;
            }
            Optimizer::Adam(o) => {
                o.exp_avg = read("exp_avg");
                o.exp_avg_sq = read("exp_avg_sq");
                o.steps = step;
            }
        }
        Ok(())
    }

    /// Writes the state for the parameters of `store` to `path` (atomically).
    pub fn save_state(
        &self,
        path: impl AsRef<Path>,
        store: &ParamStore,
    ) -> Result<(), CheckpointError> {
        let (tensors, meta) = self.state_tensors(store);
        save_tensors_with_metadata(path, &tensors, &meta)
    }

    /// Reads the state written by [`Optimizer::save_state`] (see [`Optimizer::restore`]).
    pub fn load_state(
        &mut self,
        path: impl AsRef<Path>,
        store: &ParamStore,
    ) -> Result<(), CheckpointError> {
        let file = load_tensors(path)?;
        self.restore(&file, store)
    }
}

/// The `format` metadata value of optimiser state files.
pub const STATE_FORMAT: &str = "ovi-optim";
/// The `version` metadata value of optimiser state files this build writes and reads.
pub const STATE_VERSION: &str = "1";

fn push_state(out: &mut Vec<NamedTensor>, store: &ParamStore, suffix: &str, state: &[Mat]) {
    for (id, p) in store.iter() {
        let name = format!("{}.{suffix}", p.name);
        out.push(match state.get(id.index()) {
            Some(m) => NamedTensor::from_mat(name, &p.shape, m),
            None => NamedTensor::new(name, p.shape.clone(), vec![0.0; p.value.len()]),
        });
    }
}

/// Zero state shaped like every parameter.
fn zeros_like(store: &ParamStore) -> Vec<Mat> {
    store
        .iter()
        .map(|(_, p)| Mat::zeros(p.value.dim()))
        .collect()
}

/// Panics unless `grads` (and `state`, once allocated) match `store` tensor for tensor.
fn check_layout(opt: &str, store: &ParamStore, grads: &Grads, state: &[Mat]) {
    assert_eq!(
        grads.len(),
        store.len(),
        "ovi-nn: {opt} step with {} gradients for {} parameters",
        grads.len(),
        store.len()
    );
    assert!(
        state.is_empty() || state.len() == store.len(),
        "ovi-nn: {opt} state has {} tensors but the store {} parameters (another store?)",
        state.len(),
        store.len()
    );
    for (id, p) in store.iter() {
        let g = grads.get(id).dim();
        assert_eq!(
            g,
            p.value.dim(),
            "ovi-nn: {opt}: gradient of `{}` is {g:?}, the parameter {:?}",
            p.name,
            p.value.dim()
        );
        if let Some(s) = state.get(id.index()) {
            assert_eq!(
                s.dim(),
                p.value.dim(),
                "ovi-nn: {opt}: state of `{}` is {:?}, the parameter {:?} (another store?)",
                p.name,
                s.dim(),
                p.value.dim()
            );
        }
    }
}

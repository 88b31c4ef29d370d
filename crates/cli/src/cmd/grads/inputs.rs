//! The inputs file: the tensors each module takes, and their check against the dimensions
//! the weights fix. The batch size `B` (and `T` for the agent) comes from the first input
//! that has the right rank.

use std::collections::HashMap;

use ovi_nn::checkpoint::{NamedTensor, TensorFile};

use super::Module;

/// One dimension of an input tensor.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Dim {
    /// The batch size `B`, shared by every input.
    Batch,
    /// The number of time steps `T` (the agent's `inputs`).
    Time,
    /// A width the weights fix, by its symbol (`n`, `S`, `n·|A|`, `in`, `H`).
    Width(&'static str),
}

/// An input tensor a module takes.
#[derive(Debug)]
pub(crate) struct InputSpec {
    /// Its name in the inputs file.
    pub name: &'static str,
    /// Its shape, symbolically.
    pub dims: &'static [Dim],
    /// Whether `grad.<name>` is written (only float inputs that are differentiated).
    pub differentiated: bool,
}

const QMIX_INPUTS: &[InputSpec] = &[
    InputSpec {
        name: "agent_qs",
        dims: &[Dim::Batch, Dim::Width("n")],
        differentiated: true,
    },
    InputSpec {
        name: "states",
        dims: &[Dim::Batch, Dim::Width("S")],
        differentiated: true,
    },
];

const QPLEX_INPUTS: &[InputSpec] = &[
    InputSpec {
        name: "agent_qs",
        dims: &[Dim::Batch, Dim::Width("n")],
        differentiated: true,
    },
    InputSpec {
        name: "states",
        dims: &[Dim::Batch, Dim::Width("S")],
        differentiated: true,
    },
    InputSpec {
        name: "actions",
        dims: &[Dim::Batch, Dim::Width("n·|A|")],
        differentiated: false,
    },
    InputSpec {
        name: "max_q_i",
        dims: &[Dim::Batch, Dim::Width("n")],
        differentiated: false,
    },
];

const AGENT_INPUTS: &[InputSpec] = &[
    InputSpec {
        name: "inputs",
        dims: &[Dim::Time, Dim::Batch, Dim::Width("in")],
        differentiated: true,
    },
    InputSpec {
        name: "hidden",
        dims: &[Dim::Batch, Dim::Width("H")],
        differentiated: true,
    },
];

/// The inputs `module` takes, in the order its forward takes them.
pub(crate) fn input_specs(module: Module) -> &'static [InputSpec] {
    match module {
        Module::Qmix => QMIX_INPUTS,
        Module::Qplex => QPLEX_INPUTS,
        Module::RnnAgent => AGENT_INPUTS,
    }
}

/// A value of `B` or `T` and the input it was read from.
type Source = Option<(usize, &'static str)>;

/// Checks the inputs against `specs` and the widths the weights fix (unknown when the
/// weights are unusable: then only names, ranks and the shared `B`/`T` are checked).
pub(crate) fn check_inputs(
    module: Module,
    specs: &'static [InputSpec],
    file: TensorFile,
    widths: Option<&[(&'static str, usize)]>,
    problems: &mut Vec<String>,
) -> HashMap<String, NamedTensor> {
    let wanted: Vec<&str> = specs.iter().map(|s| s.name).collect();
    for t in &file.tensors {
        if !wanted.contains(&t.name.as_str()) {
            problems.push(format!(
                "unexpected tensor `{}` (shape {:?}): `--module {}` takes {}",
                t.name,
                t.shape,
                module.name(),
                wanted
                    .iter()
                    .map(|n| format!("`{n}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }
    let usable = |spec: &InputSpec| {
        file.get(spec.name)
            .filter(|t| t.shape.len() == spec.dims.len() && !t.shape.contains(&0))
    };
    // B and T from the first input of the right rank that has them.
    let (mut batch, mut time): (Source, Source) = (None, None);
    for spec in specs {
        if let Some(t) = usable(spec) {
            for (d, &v) in spec.dims.iter().zip(&t.shape) {
                match d {
                    Dim::Batch if batch.is_none() => batch = Some((v, spec.name)),
                    Dim::Time if time.is_none() => time = Some((v, spec.name)),
                    _ => {}
                }
            }
        }
    }
    let width = |sym: &str| widths.and_then(|w| w.iter().find(|(s, _)| *s == sym).map(|p| p.1));
    let value = |d: &Dim| match d {
        Dim::Batch => batch.map(|b| b.0),
        Dim::Time => time.map(|t| t.0),
        Dim::Width(s) => width(s),
    };
    let symbol = |d: &Dim| match d {
        Dim::Batch => "B",
        Dim::Time => "T",
        Dim::Width(s) => s,
    };
    let mut inputs = HashMap::new();
    for spec in specs {
        let symbolic = format!(
            "[{}]",
            spec.dims.iter().map(symbol).collect::<Vec<_>>().join(", ")
        );
        let concrete = format!(
            "[{}]",
            spec.dims
                .iter()
                .map(|d| value(d).map_or_else(|| symbol(d).to_string(), |v| v.to_string()))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let Some(t) = file.get(spec.name) else {
            problems.push(if concrete == symbolic {
                format!("missing tensor `{}` (expected shape {symbolic})", spec.name)
            } else {
                format!(
                    "missing tensor `{}` (expected shape {concrete}, that is {symbolic})",
                    spec.name
                )
            });
            continue;
        };
        if t.shape.len() != spec.dims.len() {
            problems.push(format!(
                "tensor `{}` has shape {:?}, expected {} dimensions {symbolic}{}",
                spec.name,
                t.shape,
                spec.dims.len(),
                if concrete == symbolic {
                    String::new()
                } else {
                    format!(" = {concrete}")
                }
            ));
            continue;
        }
        if t.shape.contains(&0) {
            problems.push(format!(
                "tensor `{}` has shape {:?}, expected no zero-sized dimension",
                spec.name, t.shape
            ));
            continue;
        }
        let fits = spec
            .dims
            .iter()
            .zip(&t.shape)
            .all(|(d, &found)| value(d).is_none_or(|v| v == found));
        if !fits {
            let why: Vec<String> = spec
                .dims
                .iter()
                .filter_map(|d| match d {
                    Dim::Batch => batch.map(|(v, from)| format!("B = {v} from `{from}`")),
                    Dim::Time => time.map(|(v, from)| format!("T = {v} from `{from}`")),
                    Dim::Width(s) => width(s).map(|v| format!("{s} = {v} from the weights")),
                })
                .collect();
            problems.push(format!(
                "tensor `{}` has shape {:?}, expected {concrete} ({symbolic} with {})",
                spec.name,
                t.shape,
                why.join(", ")
            ));
            continue;
        }
        inputs.insert(spec.name.to_string(), t.clone());
    }
    inputs
}

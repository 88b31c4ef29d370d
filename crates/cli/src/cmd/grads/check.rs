//! Reading and checking both files of `ovi grads` before anything is computed.
//!
//! Every problem found, in either file, is collected and reported at once: a user fixing
//! a converted checkpoint sees the whole picture in one run. The module's dimensions come
//! from the weight shapes (`from_store`); the inputs' batch size `B` (and `T` for the
//! agent) come from the first input tensor that has the right rank.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use ovi_mixers::{QMixer, QplexMixer, RnnAgent, ShapeError};
use ovi_nn::checkpoint::{load_tensors, NamedTensor, TensorFile};
use ovi_nn::{Linear, Mlp, ParamId, ParamStore};

use super::{Args, Module};
use crate::CliError;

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

/// The first components of the parameter names of each module.
fn top_level_names(module: Module) -> &'static [&'static str] {
    match module {
        Module::Qmix => &["hyper_w_1", "hyper_w_final", "hyper_b_1", "V"],
        Module::Qplex => &["hyper_w_final", "V", "si_weight"],
        Module::RnnAgent => &["fc1", "rnn", "fc2"],
    }
}

/// The component prefixes of a learner's checkpoint (interop.md), for a hint.
const COMPONENTS: &[&str] = &[
    "agent",
    "mixer",
    "central_agent",
    "central_mixer",
    "joint",
    "instructor",
    "target",
];

fn top(name: &str) -> &str {
    name.split('.').next().unwrap_or(name)
}

/// A module rebuilt from its weights.
#[derive(Debug)]
pub(crate) enum Model {
    /// `--module qmix`.
    Qmix(QMixer),
    /// `--module qplex`.
    Qplex(QplexMixer),
    /// `--module rnn-agent`.
    Agent(RnnAgent),
}

/// Everything `ovi grads` computes from, checked.
#[derive(Debug)]
pub(crate) struct Job {
    /// The parameters under their file names, in file order.
    pub store: ParamStore,
    /// The module they describe.
    pub model: Model,
    /// The inputs by name, each with the shape its [`InputSpec`] asks for.
    pub inputs: HashMap<String, NamedTensor>,
    /// The module's inputs.
    pub specs: &'static [InputSpec],
    /// The module, as given on the command line.
    pub module: Module,
}

impl Job {
    /// The inferred dimensions in words (`n = 3, S = 5, E = 32, hypernet_layers = 2, ...`).
    pub fn describe(&self) -> String {
        match &self.model {
            Model::Qmix(m) => {
                let c = m.config;
                let mut s = format!(
                    "n = {}, S = {}, E = {}, hypernet_layers = {}",
                    c.n_agents, c.state_dim, c.embed_dim, c.hypernet_layers
                );
                if c.hypernet_layers == 2 {
                    s += &format!(", hypernet_embed = {}", c.hypernet_embed);
                }
                s
            }
            Model::Qplex(m) => {
                let c = m.config;
                let mut s = format!(
                    "n = {}, |A| = {}, S = {}, hypernet_embed = {}, num_kernel = {}, \
                     adv_hypernet_layers = {}",
                    c.n_agents,
                    c.n_actions,
                    c.state_dim,
                    c.hypernet_embed,
                    c.num_kernel,
                    c.adv_hypernet_layers
                );
                if c.adv_hypernet_layers > 1 {
                    s += &format!(", adv_hypernet_embed = {}", c.adv_hypernet_embed);
                }
                s
            }
            Model::Agent(a) => format!(
                "in = {}, H = {}, |A| = {}",
                a.in_dim(),
                a.hidden(),
                a.n_actions()
            ),
        }
    }

    /// The input tensor named `name` (checked present by [`load`]).
    pub fn input(&self, name: &str) -> &NamedTensor {
        &self.inputs[name]
    }
}

/// Reads both files and checks every tensor; on any problem, one [`CliError::Input`]
/// listing them all.
pub(crate) fn load(args: &Args) -> Result<Job, CliError> {
    let mut weight_problems = Vec::new();
    let mut input_problems = Vec::new();
    let weights = read(&args.weights, &mut weight_problems);
    let inputs = read(&args.inputs, &mut input_problems);
    let built = weights.and_then(|f| build(args.module, &f, &mut weight_problems));
    let widths = built.as_ref().map(|b| widths(&b.model));
    let specs = input_specs(args.module);
    let inputs = inputs.map(|f| {
        check_inputs(
            args.module,
            specs,
            f,
            widths.as_deref(),
            &mut input_problems,
        )
    });
    match (built, inputs) {
        (Some(b), Some(inputs)) if b.clean && input_problems.is_empty() => {
            debug_assert!(weight_problems.is_empty());
            Ok(Job {
                store: b.store,
                model: b.model,
                inputs,
                specs,
                module: args.module,
            })
        }
        _ => Err(report(args, &weight_problems, &input_problems)),
    }
}

fn read(path: &Path, problems: &mut Vec<String>) -> Option<TensorFile> {
    match load_tensors(path) {
        Ok(f) => Some(f),
        Err(e) => {
            let listed: Vec<String> = e.problems().iter().map(ToString::to_string).collect();
            if listed.is_empty() {
                problems.push(e.to_string());
            } else {
                problems.extend(listed);
            }
            None
        }
    }
}

fn report(args: &Args, weights: &[String], inputs: &[String]) -> CliError {
    let n = weights.len() + inputs.len();
    let mut msg = format!(
        "`ovi grads --module {}`: {n} problem{} with the tensors; nothing was written",
        args.module.name(),
        if n == 1 { "" } else { "s" }
    );
    for (what, path, problems) in [
        ("weights", &args.weights, weights),
        ("inputs", &args.inputs, inputs),
    ] {
        if problems.is_empty() {
            continue;
        }
        msg += &format!("\n  {what} {}:", path.display());
        for p in problems {
            msg += &format!("\n    - {}", p.replace('\n', "\n      "));
        }
    }
    CliError::input(msg)
}

// ------------------------------------------------------------------------ weights

/// The module rebuilt from the weights, and whether the weights were flawless.
struct Built {
    /// The parameters (with placeholders for repaired tensors when not `clean`).
    store: ParamStore,
    /// The module they describe; its dimensions are right even when not `clean`, so the
    /// inputs can still be checked against them.
    model: Model,
    /// No problem was found in the weights.
    clean: bool,
}

/// Rebuilds the module from the weight file, recording every problem found.
fn build(module: Module, file: &TensorFile, problems: &mut Vec<String>) -> Option<Built> {
    let before = problems.len();
    if let Some(hint) = component_prefix(module, file) {
        problems.push(hint);
        return None;
    }
    let tops = top_level_names(module);
    let mut hint = other_module_hint(module, file);
    let mut store = ParamStore::new();
    let mut unknown: Vec<&NamedTensor> = Vec::new();
    let mut malformed = false;
    for t in &file.tensors {
        if !tops.contains(&top(&t.name)) {
            unknown.push(t);
        } else if !matches!(t.shape.len(), 1 | 2) {
            problems.push(format!(
                "tensor `{}` has shape {:?}, expected a 2-D weight [out, in] or a 1-D bias [out]",
                t.name, t.shape
            ));
            malformed = true;
        } else if t.shape.contains(&0) {
            problems.push(format!(
                "tensor `{}` has shape {:?}, expected no zero-sized dimension",
                t.name, t.shape
            ));
            malformed = true;
        } else {
            store.add(&t.name, &t.shape, t.to_mat());
        }
    }
    if !unknown.is_empty() {
        report_unknown(module, &unknown, &std::mem::take(&mut hint), problems);
    }
    if malformed {
        return None; // the dimensions cannot be inferred from an incomplete store
    }
    let (repaired, model) = infer(module, store.clone(), &hint, problems)?;
    let used: HashSet<&str> = param_ids(&model)
        .into_iter()
        .map(|id| &*repaired.param(id).name)
        .collect();
    for (_, p) in store.iter() {
        if !used.contains(&*p.name) {
            problems.push(format!(
                "unexpected tensor `{}` (shape {:?}): not part of the {} the other tensors \
                 describe",
                p.name,
                p.shape,
                module.name()
            ));
        }
    }
    Some(Built {
        clean: problems.len() == before,
        store: repaired,
        model,
    })
}

/// `from_store`, which stops at the first problem; when that problem fixes a definite
/// shape (a missing bias, a weight disagreeing with the others), the tensor is replaced by
/// a placeholder of that shape and the inference runs again, so that one run reports
/// every problem. Returns the (possibly patched) store and the module, or `None` when a
/// problem leaves the dimensions undetermined.
fn infer(
    module: Module,
    mut store: ParamStore,
    hint: &str,
    problems: &mut Vec<String>,
) -> Option<(ParamStore, Model)> {
    let mut patched: HashSet<String> = HashSet::new();
    loop {
        match from_store(module, &store) {
            Ok(m) => return Some((store, m)),
            Err(e) => {
                let hint = if patched.is_empty() { hint } else { "" };
                problems.push(format!("{e}{hint}"));
                let (name, shape) = definite_shape(&e)?;
                if !patched.insert(name.clone()) {
                    return None;
                }
                store = with_placeholder(&store, &name, &shape)?;
            }
        }
    }
}

/// The tensor and the exact shape a [`ShapeError`] asks for, when it asks for one.
fn definite_shape(e: &ShapeError) -> Option<(String, Vec<usize>)> {
    match e {
        ShapeError::MissingWithShape { name, expected } => Some((name.clone(), expected.clone())),
        ShapeError::Shape { name, expected, .. } => {
            // `expected` is words; it is a definite shape when it reads `[a, b]`.
            let inner = expected.strip_prefix('[')?.strip_suffix(']')?;
            let dims: Option<Vec<usize>> =
                inner.split(',').map(|d| d.trim().parse().ok()).collect();
            dims.map(|d| (name.clone(), d))
        }
        _ => None,
    }
}

/// A copy of `store` in which `name` (present or not) is zeros of `shape`.
fn with_placeholder(store: &ParamStore, name: &str, shape: &[usize]) -> Option<ParamStore> {
    if !matches!(shape.len(), 1 | 2) || shape.contains(&0) {
        return None;
    }
    let rows = if shape.len() == 1 { 1 } else { shape[0] };
    let placeholder = ovi_tape::Mat::zeros((rows, shape[shape.len() - 1]));
    let mut out = ParamStore::new();
    for (_, p) in store.iter().filter(|(_, p)| &*p.name != name) {
        out.add(&p.name, &p.shape, p.value.clone());
    }
    out.add(name, shape, placeholder);
    Some(out)
}

/// One problem per unknown top-level name, naming every tensor under it.
fn report_unknown(
    module: Module,
    unknown: &[&NamedTensor],
    hint: &str,
    problems: &mut Vec<String>,
) {
    let mut groups: Vec<(&str, Vec<&NamedTensor>)> = Vec::new();
    for t in unknown {
        match groups.iter_mut().find(|(g, _)| *g == top(&t.name)) {
            Some((_, v)) => v.push(t),
            None => groups.push((top(&t.name), vec![t])),
        }
    }
    for (i, (group, ts)) in groups.iter().enumerate() {
        let hint = if i == 0 { hint } else { "" };
        let msg = if let [t] = ts.as_slice() {
            format!(
                "unexpected tensor `{}` (shape {:?}): `--module {}` has no parameter under \
                 `{group}.`{hint}",
                t.name,
                t.shape,
                module.name()
            )
        } else {
            format!(
                "unexpected tensors under `{group}.` (`--module {}` has no parameter there): \
                 {}{hint}",
                module.name(),
                ts.iter()
                    .map(|t| format!("`{}` {:?}", t.name, t.shape))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        problems.push(msg);
    }
}

fn from_store(module: Module, store: &ParamStore) -> Result<Model, ShapeError> {
    Ok(match module {
        Module::Qmix => Model::Qmix(QMixer::from_store(store, "")?),
        Module::Qplex => Model::Qplex(QplexMixer::from_store(store, "")?),
        Module::RnnAgent => Model::Agent(RnnAgent::from_store(store, "")?),
    })
}

/// When every name carries the same learner component prefix (`mixer.hyper_b_1.weight`),
/// one problem saying so instead of one per tensor.
fn component_prefix(module: Module, file: &TensorFile) -> Option<String> {
    let first = top(&file.tensors.first()?.name);
    let tops = top_level_names(module);
    let all_prefixed = !tops.contains(&first)
        && file
            .tensors
            .iter()
            .all(|t| top(&t.name) == first && t.name.len() > first.len() + 1);
    if !all_prefixed {
        return None;
    }
    // Every name is `{first}.{rest}` with a non-empty rest.
    let strips_to_module = file
        .tensors
        .iter()
        .any(|t| tops.contains(&top(&t.name[first.len() + 1..])));
    (strips_to_module || COMPONENTS.contains(&first)).then(|| {
        format!(
            "every tensor name starts with `{first}.` (e.g. `{}`): `ovi grads` reads a \
             module's own state_dict names ({}); strip the component prefix",
            file.tensors[0].name,
            tops.iter()
                .map(|t| format!("`{t}.…`"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    })
}

/// `" (these names look like `--module qplex` weights)"` when they do.
fn other_module_hint(module: Module, file: &TensorFile) -> String {
    let names: HashSet<&str> = file.tensors.iter().map(|t| top(&t.name)).collect();
    [Module::Qmix, Module::Qplex, Module::RnnAgent]
        .into_iter()
        .filter(|&m| m != module)
        .find(|&m| {
            let tops = top_level_names(m);
            !names.is_empty() && names.iter().all(|n| tops.contains(n))
        })
        .map(|m| format!(" (these names look like `--module {}` weights)", m.name()))
        .unwrap_or_default()
}

fn linear_ids(l: &Linear) -> impl Iterator<Item = ParamId> {
    std::iter::once(l.weight).chain(l.bias)
}

fn mlp_ids(m: &Mlp) -> impl Iterator<Item = ParamId> + '_ {
    m.layers.iter().flat_map(linear_ids)
}

/// Every parameter the module reads.
fn param_ids(model: &Model) -> Vec<ParamId> {
    match model {
        Model::Qmix(m) => mlp_ids(&m.hyper_w_1)
            .chain(mlp_ids(&m.hyper_w_final))
            .chain(linear_ids(&m.hyper_b_1))
            .chain(mlp_ids(&m.v))
            .collect(),
        Model::Qplex(m) => mlp_ids(&m.hyper_w_final)
            .chain(mlp_ids(&m.v))
            .chain(m.keys.iter().flat_map(mlp_ids))
            .chain(m.agents.iter().flat_map(mlp_ids))
            .chain(m.actions.iter().flat_map(mlp_ids))
            .collect(),
        Model::Agent(a) => linear_ids(&a.fc1)
            .chain([
                a.rnn.weight_ih,
                a.rnn.weight_hh,
                a.rnn.bias_ih,
                a.rnn.bias_hh,
            ])
            .chain(linear_ids(&a.fc2))
            .collect(),
    }
}

/// The widths the weights fix, by symbol.
fn widths(model: &Model) -> Vec<(&'static str, usize)> {
    match model {
        Model::Qmix(m) => vec![("n", m.config.n_agents), ("S", m.config.state_dim)],
        Model::Qplex(m) => vec![
            ("n", m.config.n_agents),
            ("S", m.config.state_dim),
            ("n·|A|", m.config.n_agents * m.config.n_actions),
        ],
        Model::Agent(a) => vec![("in", a.in_dim()), ("H", a.hidden())],
    }
}

// ------------------------------------------------------------------------ inputs

/// A value of `B` or `T` and the input it was read from.
type Source = Option<(usize, &'static str)>;

/// Checks the inputs against `specs` and the widths the weights fix (unknown when the
/// weights are unusable: then only names, ranks and the shared `B`/`T` are checked).
fn check_inputs(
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

//! `ovi grads`: dump a module's forward value and every gradient, for comparison with
//! PyTorch autograd tensor by tensor (`docs/reference/interop.md`).
//!
//! ```text
//! ovi grads --module qmix|qplex|rnn-agent --weights W.safetensors --inputs I.safetensors \
//!           --out G.safetensors [--dtype f32|f64]
//! ```
//!
//! - `W` holds the module's parameters under their PyTorch `state_dict` names, without a
//!   component prefix (`hyper_w_1.0.weight`, `si_weight.key_extractors.0.weight`,
//!   `rnn.weight_ih`), in PyTorch shapes (biases 1-D). Every dimension is inferred from
//!   the shapes ([`QMixer::from_store`](ovi_mixers::QMixer::from_store) and its twins).
//! - `I` holds the inputs: qmix `agent_qs [B, n]`, `states [B, S]`; qplex also
//!   `actions [B, n·|A|]` (one-hot joint action) and `max_q_i [B, n]`; rnn-agent
//!   `inputs [T, B, in]` and `hidden [B, H]` (the initial hidden state; the agent is
//!   unrolled over the T steps).
//! - `G` receives the forward value (`q_tot [B, 1]`, or `q [T, B, |A|]` for the agent) and
//!   the gradients of `L = sum of that output`: `grad.<parameter>` in the parameter's
//!   PyTorch shape and `grad.<input>` for every differentiated input (qmix and qplex:
//!   `agent_qs`, `states`; rnn-agent: `inputs`, `hidden`). It is written atomically, in
//!   float32 (default) or float64; the numbers are computed in this build's `Real`.
//!
//! ```text
//! ovi grads --learner ALGO --config C.toml --weights W.safetensors --batch B.safetensors \
//!           --out G.safetensors [--dtype f32|f64]
//! ```
//!
//! differentiates one whole update of a learner instead ([`learner`]): `W` holds the
//! online and `target.` networks under their checkpoint names, `B` a batch in pymarl's
//! `EpisodeBatch` layout ([`batch`]); `G` receives every loss term and
//! `grad.<term>.<parameter>` for the total and for every term alone
//! (`docs/reference/interop.md` §5).
//!
//! Both input files are checked completely before anything is computed: every missing,
//! unexpected, misshapen or wrongly typed tensor, in either file, is listed in one error
//! (exit status 2) naming the tensor and the expected and found shapes, and no output
//! file is written.

mod batch;
mod check;
mod compute;
mod inputs;
mod learner;
mod output;
mod weights;

use std::path::PathBuf;

use crate::CliError;

/// The modules `ovi grads` can differentiate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Module {
    /// QMIX's monotonic hypernetwork mixer (hypernet_layers 1 or 2).
    Qmix,
    /// QPLEX's duplex dueling mixer with the `si_weight` attention (1 to 3 layers).
    Qplex,
    /// The GRU agent network `fc1 → ReLU → GRUCell → fc2`, unrolled over T steps.
    RnnAgent,
}

impl Module {
    /// The name as given on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Module::Qmix => "qmix",
            Module::Qplex => "qplex",
            Module::RnnAgent => "rnn-agent",
        }
    }

    /// The name of the forward value in the output file.
    pub fn output_name(self) -> &'static str {
        match self {
            Module::Qmix | Module::Qplex => "q_tot",
            Module::RnnAgent => "q",
        }
    }
}

/// The element type of the output file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Dtype {
    /// float32 (PyTorch's default).
    F32,
    /// float64.
    F64,
}

/// The learners `ovi grads --learner` can differentiate (every learner whose update reads
/// a plain batch: MAVEN's batch carries its latent z, tabular OVI has no gradient).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LearnerName {
    /// VDN.
    Vdn,
    /// QMIX.
    Qmix,
    /// QPLEX.
    Qplex,
    /// CW-QMIX.
    CwQmix,
    /// OW-QMIX.
    OwQmix,
    /// QTRAN.
    Qtran,
    /// QMIX-OVI.
    QmixOvi,
    /// QPLEX-OVI.
    QplexOvi,
}

impl LearnerName {
    /// The algorithm of `learner.algo`.
    pub fn algo(self) -> ovi_algo::config::Algo {
        use ovi_algo::config::Algo;
        match self {
            LearnerName::Vdn => Algo::Vdn,
            LearnerName::Qmix => Algo::Qmix,
            LearnerName::Qplex => Algo::Qplex,
            LearnerName::CwQmix => Algo::CwQmix,
            LearnerName::OwQmix => Algo::OwQmix,
            LearnerName::Qtran => Algo::Qtran,
            LearnerName::QmixOvi => Algo::QmixOvi,
            LearnerName::QplexOvi => Algo::QplexOvi,
        }
    }
}

/// Arguments of `ovi grads`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The module the weights describe (with --inputs).
    #[arg(
        long,
        value_enum,
        required_unless_present = "learner",
        conflicts_with = "learner"
    )]
    pub module: Option<Module>,
    /// The learner whose whole update is differentiated (with --config and --batch).
    #[arg(long, value_enum, requires_all = ["config", "batch"])]
    pub learner: Option<LearnerName>,
    /// With --learner: the TOML run config (as `ovi train --config`) fixing the
    /// environment and the learner's settings; its `learner.algo` is replaced by --learner.
    #[arg(long, requires = "learner")]
    pub config: Option<PathBuf>,
    /// With --learner: the batch (safetensors, pymarl EpisodeBatch layout).
    #[arg(long, requires = "learner")]
    pub batch: Option<PathBuf>,
    /// safetensors file of the parameters (--module: the module's PyTorch names, no
    /// component prefix; --learner: online and `target.` networks under their checkpoint
    /// names).
    #[arg(long)]
    pub weights: PathBuf,
    /// With --module: safetensors file of the inputs (qmix: agent_qs, states; qplex: also
    /// actions, max_q_i; rnn-agent: inputs [T, B, in], hidden).
    #[arg(long, required_unless_present = "learner", conflicts_with = "learner")]
    pub inputs: Option<PathBuf>,
    /// Where to write the forward value and the gradients (safetensors, atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Element type of the output file.
    #[arg(long, value_enum, default_value_t = Dtype::F32)]
    pub dtype: Dtype,
    /// Differentiate weights that hold NaN or infinity (refused otherwise); NaN then
    /// propagates as in PyTorch.
    #[arg(long)]
    pub allow_non_finite: bool,
}

/// The arguments of `ovi grads --module`.
#[derive(Debug)]
pub(crate) struct ModuleArgs {
    pub module: Module,
    pub weights: PathBuf,
    pub inputs: PathBuf,
    pub out: PathBuf,
    pub dtype: Dtype,
    pub allow_non_finite: bool,
}

/// Runs `ovi grads`: checks every file, computes, writes `--out`, prints a summary line.
///
/// # Errors
/// [`CliError::Input`] (exit status 2) when a file cannot be read or its tensors do not
/// describe the module (or learner) and its inputs (every problem is listed), or when
/// `--out` names one of the input files; [`CliError::Other`] (exit status 1) when the
/// output cannot be written.
pub fn run(args: Args) -> Result<(), CliError> {
    match (args.learner, args.module, args.inputs) {
        (Some(learner), _, _) => learner::run(learner::LearnerArgs {
            learner,
            config: args.config.expect("clap requires --config"),
            batch: args.batch.expect("clap requires --batch"),
            weights: args.weights,
            out: args.out,
            dtype: args.dtype,
        }),
        (None, Some(module), Some(inputs)) => run_module(ModuleArgs {
            module,
            weights: args.weights,
            inputs,
            out: args.out,
            dtype: args.dtype,
            allow_non_finite: args.allow_non_finite,
        }),
        _ => Err(CliError::input(
            "give --module M --inputs I, or --learner L --config C --batch B",
        )),
    }
}

fn run_module(args: ModuleArgs) -> Result<(), CliError> {
    output::refuse_overwriting_inputs(&args)?;
    let job = check::load(&args)?;
    let result = compute::run(&job);
    output::write(&args, &job, &result)
        .map_err(|e| CliError::Other(anyhow::anyhow!("cannot write the gradients: {e}")))?;
    println!(
        "ovi grads: {} ({}): wrote {} with `{}` {:?} and {} gradients ({})",
        args.module.name(),
        job.describe(),
        args.out.display(),
        args.module.output_name(),
        result.tensors[0].shape,
        result.tensors.len() - 1,
        match args.dtype {
            Dtype::F32 => "float32",
            Dtype::F64 => "float64",
        }
    );
    Ok(())
}

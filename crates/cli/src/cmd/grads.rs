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
//! Both input files are checked completely before anything is computed: every missing,
//! unexpected, misshapen or wrongly typed tensor, in either file, is listed in one error
//! (exit status 2) naming the tensor and the expected and found shapes, and no output
//! file is written.

mod check;
mod compute;
mod inputs;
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

/// Arguments of `ovi grads`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The module the weights describe.
    #[arg(long, value_enum)]
    pub module: Module,
    /// safetensors file of the module's parameters (PyTorch names, no component prefix).
    #[arg(long)]
    pub weights: PathBuf,
    /// safetensors file of the inputs (qmix: agent_qs, states; qplex: also actions,
    /// max_q_i; rnn-agent: inputs [T, B, in], hidden).
    #[arg(long)]
    pub inputs: PathBuf,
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

/// Runs `ovi grads`: checks both files, computes, writes `--out`, prints a summary line.
///
/// # Errors
/// [`CliError::Input`] (exit status 2) when a file cannot be read or its tensors do not
/// describe the module and its inputs (every problem is listed), or when `--out` names one
/// of the input files; [`CliError::Other`] (exit status 1) when the output cannot be
/// written.
pub fn run(args: Args) -> Result<(), CliError> {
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

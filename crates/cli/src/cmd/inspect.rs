//! `ovi inspect DIR`: a run's loss terms at its last checkpoint, and how strongly each
//! term pulls on each network.
//!
//! The batches are drawn from the checkpoint's replay buffer as the run draws its own:
//! uniformly, batch `k` with the run's sampling stream of update `updates + k`
//! (`seeds::rng(seed, Sample, u)`), so the same checkpoint always gives the same batches.
//! They are not exactly the run's next batches, which it draws after adding its next
//! episode to the buffer. Every batch is evaluated at the checkpoint's parameters;
//! nothing is stepped. Each term is differentiated alone ([`term_gradients`]) and its
//! gradient's L2 norm is taken over the parameters of each component, the first segment
//! of a parameter's checkpoint name (`agent`, `mixer`, `instructor`, `central_agent`, …).
//! The norms are of each term unscaled, as reported (QPLEX-OVI's `loss_l` before
//! `kl_coef`); the `loss` row is the total the optimiser sees, before clipping.
//!
//! This answers the questions a loss value alone cannot: which networks a term reaches
//! (a zero is a stop-gradient), and whether a constraint is weak because it is satisfied
//! or because its gradient is small beside the TD loss's (`docs/05-ovi.md` §5.9).

use crate::cmd::train::run_error;
use crate::CliError;
use ovi_algo::buffer::Episode;
use ovi_algo::learner::factored::Factored;
use ovi_algo::learner::inspect::{term_gradients, TermGradients};
use ovi_algo::learner::ovi::Ovi;
use ovi_algo::learner::qtran::Qtran;
use ovi_algo::learner::wqmix::Wqmix;
use ovi_algo::learner::{Driver, Learner};
use ovi_algo::run::{load_checkpoint, read_run_config, AnyLearner};
use ovi_algo::seeds::{self, Stream};
use ovi_envs::EnvSpec;
use ovi_nn::{Grads, ParamStore};
use serde::Serialize;
use std::path::PathBuf;

/// Arguments of `ovi inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The run directory (its last checkpoint is read).
    pub dir: PathBuf,
    /// How many of the run's next batches to average over (1 ..= 1000).
    #[arg(long, default_value_t = 4,
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub batches: u32,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One loss term: its value and its gradient's norm per component, averaged over the
/// batches.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TermRow {
    /// The term's name (`loss`, `loss_td`, `loss_l`, …).
    pub term: &'static str,
    /// Its mean value.
    pub value: f64,
    /// The mean L2 norm of its gradient over every parameter (summed in f64, so it can
    /// differ from the f32 build's logged `grad_norm` in the fourth digit).
    pub grad_norm: f64,
    /// The mean L2 norm of its gradient over each component's parameters, in
    /// [`Inspection::components`] order.
    pub by_component: Vec<f64>,
}

/// What `ovi inspect` reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Inspection {
    /// `learner.algo`.
    pub algo: &'static str,
    /// The checkpoint's environment steps.
    pub t_env: u64,
    /// The checkpoint's update counter: the first batch is drawn with this update's
    /// sampling stream.
    pub first_update: u64,
    /// Batches averaged over.
    pub batches: usize,
    /// Episodes per batch (`learner.batch_size`).
    pub batch_size: usize,
    /// The components, in the order of the parameter store.
    pub components: Vec<String>,
    /// Every term, `loss` first.
    pub terms: Vec<TermRow>,
    /// The learner's diagnostics, averaged over the batches.
    pub diagnostics: Vec<(&'static str, f64)>,
}

/// Runs `ovi inspect`.
pub fn run(args: Args) -> Result<(), CliError> {
    let cfg = read_run_config(&args.dir).map_err(run_error)?;
    let env = cfg.env.build().map_err(CliError::input)?;
    let spec = env.spec();
    let mut learner = AnyLearner::new(&cfg.learner, spec, cfg.seed);
    let (state, buffer) = load_checkpoint(&args.dir, &mut learner).map_err(run_error)?;
    let algo = cfg.learner.algo.name();
    let bs = cfg.learner.batch_size;
    if !buffer.can_sample(bs) {
        return Err(CliError::input(format!(
            "{}: the checkpoint's replay buffer holds {} episodes, fewer than \
             learner.batch_size = {bs}: the run has no batch to inspect yet",
            args.dir.display(),
            buffer.len()
        )));
    }
    let batches: Vec<Vec<&Episode>> = (0..args.batches as u64)
        .map(|k| {
            buffer.sample(
                bs,
                &mut seeds::rng(cfg.seed, Stream::Sample, state.updates + k),
            )
        })
        .collect();
    let found = each::<Factored>(&learner, &batches, spec)
        .or_else(|| each::<Wqmix>(&learner, &batches, spec))
        .or_else(|| each::<Qtran>(&learner, &batches, spec))
        .or_else(|| each::<Ovi>(&learner, &batches, spec));
    let Some((store, results)) = found else {
        return Err(CliError::input(format!(
            "{}: learner.algo = \"{algo}\": ovi inspect differentiates the learners whose \
             update reads a plain batch (vdn, qmix, qplex, cw-qmix, ow-qmix, qtran, qmix-ovi, \
             qplex-ovi); MAVEN's batch carries its latent and tabular OVI has no gradient",
            args.dir.display()
        )));
    };
    let results = results.map_err(|e| {
        CliError::Other(anyhow::anyhow!(
            "{}: the loss at the checkpoint is not finite: {e}",
            args.dir.display()
        ))
    })?;
    let run = RunFields {
        algo,
        t_env: state.t_env,
        first_update: state.updates,
        batch_size: bs,
    };
    let inspection = summarise(run, &store, &results);
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&inspection).expect("json")
        );
    } else {
        print!("{}", format_table(&inspection));
    }
    Ok(())
}

/// The online store and every batch's term gradients, when `learner` is a `Driver<L>`.
#[allow(clippy::type_complexity)]
fn each<L: Learner + 'static>(
    learner: &AnyLearner,
    batches: &[Vec<&Episode>],
    spec: EnvSpec,
) -> Option<(
    ParamStore,
    Result<Vec<TermGradients>, ovi_algo::learner::NonFiniteLoss>,
)> {
    let driver = learner.downcast_ref::<Driver<L>>()?;
    let results = batches
        .iter()
        .map(|eps| term_gradients(driver, &driver.learner().batch(eps, spec)))
        .collect();
    Some((driver.params().clone(), results))
}

/// The component of a parameter: its name up to the first `.`.
fn component(name: &str) -> &str {
    name.split('.').next().unwrap_or(name)
}

/// The L2 norm of `g` over the parameters of each of `components` (`of[k]` is parameter
/// `k`'s component index), summed in f64 (`Real` is f32 or, with `--features f64`, f64).
#[allow(clippy::unnecessary_cast)]
fn norms(g: &Grads, of: &[usize], n: usize) -> Vec<f64> {
    let mut sq = vec![0.0f64; n];
    for (m, &c) in g.0.iter().zip(of) {
        sq[c] += m.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>();
    }
    sq.into_iter().map(f64::sqrt).collect()
}

/// The fields of an [`Inspection`] that come from the run rather than from the batches.
struct RunFields {
    algo: &'static str,
    t_env: u64,
    first_update: u64,
    batch_size: usize,
}

/// Averages the batches' terms, norms and diagnostics. `results` is not empty
/// (`--batches` is at least 1).
fn summarise(run: RunFields, store: &ParamStore, results: &[TermGradients]) -> Inspection {
    let mut components: Vec<String> = Vec::new();
    let of: Vec<usize> = store
        .iter()
        .map(|(_, p)| {
            let c = component(&p.name);
            components.iter().position(|x| x == c).unwrap_or_else(|| {
                components.push(c.to_string());
                components.len() - 1
            })
        })
        .collect();
    let n = results.len() as f64;
    let first = &results[0];
    let terms = first
        .report
        .terms
        .iter()
        .enumerate()
        .map(|(k, &(term, _))| {
            let mut row = TermRow {
                term,
                value: 0.0,
                grad_norm: 0.0,
                by_component: vec![0.0; components.len()],
            };
            for r in results {
                row.value += r.report.terms[k].1 / n;
                let parts = norms(&r.grads[k].1, &of, components.len());
                row.grad_norm += parts.iter().map(|v| v * v).sum::<f64>().sqrt() / n;
                for (acc, v) in row.by_component.iter_mut().zip(parts) {
                    *acc += v / n;
                }
            }
            row
        })
        .collect();
    let diagnostics = first
        .report
        .diagnostics
        .iter()
        .enumerate()
        .map(|(k, &(name, _))| {
            let mean = results
                .iter()
                .map(|r| r.report.diagnostics[k].1)
                .sum::<f64>()
                / n;
            (name, mean)
        })
        .collect();
    Inspection {
        algo: run.algo,
        t_env: run.t_env,
        first_update: run.first_update,
        batches: results.len(),
        batch_size: run.batch_size,
        components,
        terms,
        diagnostics,
    }
}

/// The inspection as a table: one row per term, its value and its gradient norms.
fn format_table(i: &Inspection) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} at t_env {}: {} batches of {} episodes from the checkpoint's replay buffer \
         (sampling streams of updates {}..{}), at the checkpoint's parameters",
        i.algo,
        i.t_env,
        i.batches,
        i.batch_size,
        i.first_update,
        i.first_update + i.batches as u64,
    );
    let _ = writeln!(
        s,
        "gradient L2 norms of each term alone (unscaled), per component; means over the batches"
    );
    let w = i
        .components
        .iter()
        .map(String::len)
        .max()
        .unwrap_or(0)
        .max(10);
    let _ = write!(s, "{:<12} {:>12} {:>12}", "term", "value", "‖∇‖ all");
    for c in &i.components {
        let _ = write!(s, " {c:>w$}");
    }
    s.push('\n');
    for r in &i.terms {
        let _ = write!(s, "{:<12} {:>12.6} {:>12.6}", r.term, r.value, r.grad_norm);
        for v in &r.by_component {
            let _ = write!(s, " {v:>w$.6}");
        }
        s.push('\n');
    }
    if !i.diagnostics.is_empty() {
        let d: Vec<String> = i
            .diagnostics
            .iter()
            .map(|(n, v)| format!("{n} = {v:.6}"))
            .collect();
        let _ = writeln!(s, "diagnostics: {}", d.join(", "));
    }
    s
}

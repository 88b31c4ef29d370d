//! The one pipeline behind `ovi reproduce`: plan the experiment's runs, execute them
//! (`--jobs` at a time, finished ones skipped, partial ones resumed), collect the results
//! from the runs' own metrics, print them, write `results.json` and draw the figure.
//! With `--ledger`, only the runs the ledger lacks are planned, each is added to it as
//! it finishes, and the results are those of everything the ledger holds.

use crate::cmd::emit::{create_dirs, Jobs};
use crate::cmd::eval::format_tables;
use crate::cmd::ledger::{print_status, time_budget};
use crate::cmd::reproduce::{invocation, machine, Common};
use crate::plot::figures;
use crate::CliError;
use ovi_algo::eval::matrix_tables;
use ovi_algo::experiment::ledger::budget::{estimate, take, Budget};
use ovi_algo::experiment::ledger::Ledger;
use ovi_algo::experiment::plan::check_existing;
use ovi_algo::experiment::table::{Experiment, ExperimentError, Print, SelectError, Selection};
use ovi_algo::experiment::{
    collect, execute, failures, update_threads, Failure, Member, Outcome, PlanError, PlannedRun,
    Results,
};
use ovi_algo::run::{load_checkpoint, AnyLearner};
use ovi_envs::EnvConfig;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Runs an experiment of the table with the shared options.
pub fn run(exp: &Experiment, sel: &Selection, common: &Common) -> Result<(), CliError> {
    let seeds: Vec<u64> = (0..common.seeds.unwrap_or(exp.seeds)).collect();
    let out = common
        .out
        .clone()
        .unwrap_or_else(|| format!("runs/reproduce-{}", exp.name).into());
    let threads = common.threads as usize;
    let jobs = common.jobs.unwrap_or_else(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        (cores / threads).max(1)
    });
    match &common.ledger {
        None => plain(exp, sel, common, &seeds, &out, jobs),
        Some(dir) => with_ledger(exp, sel, common, &seeds, &out, jobs, dir),
    }
}

/// An experiment error with the flag it came from.
pub fn plan_error(e: ExperimentError) -> CliError {
    match e {
        ExperimentError::Select(s @ SelectError::Algo { .. }) => {
            CliError::input(format!("--algos: {s}"))
        }
        ExperimentError::Select(s @ SelectError::Map { .. }) => {
            CliError::input(format!("--maps: {s}"))
        }
        ExperimentError::Plan(p) => existing_error(p),
    }
}

/// A plan error, the work directory's flag named.
pub fn existing_error(e: PlanError) -> CliError {
    match e {
        PlanError::DifferentConfig(_) => {
            CliError::input(format!("{e}; remove it or choose another --out"))
        }
        other => CliError::input(other),
    }
}

/// Executes `runs`, printing progress; `then` is called for each finished run and may
/// return a problem to report. Returns the failures.
fn execute_runs(
    runs: &[PlannedRun],
    (jobs, threads): (usize, usize),
    quiet: bool,
    then: &(dyn Fn(&PlannedRun) -> Result<String, String> + Sync),
) -> Vec<Failure> {
    let extra = Mutex::new(Vec::new());
    let outcomes = execute(runs, jobs, threads, &|r: &PlannedRun, o: &Outcome| {
        let note = match o {
            Outcome::Failed(_) => Ok(String::new()),
            _ => then(r),
        };
        if let Err(e) = &note {
            extra.lock().expect("failures").push(Failure {
                label: r.label.clone(),
                message: e.clone(),
            });
        }
        if !quiet {
            let note = note.unwrap_or_default();
            match o {
                Outcome::Failed(e) => eprintln!("  failed {}: {e}", r.label),
                Outcome::AlreadyDone => eprintln!("  done   {} (already){note}", r.label),
                _ => eprintln!("  done   {}{note}", r.label),
            }
        }
    });
    let mut all = failures(runs, &outcomes);
    all.extend(extra.into_inner().expect("failures"));
    all
}

fn failed(f: &[Failure]) -> CliError {
    CliError::Other(anyhow::anyhow!(
        "{} run(s) failed:\n  {}",
        f.len(),
        f.iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("\n  ")
    ))
}

fn other(e: impl std::fmt::Display) -> CliError {
    CliError::Other(anyhow::anyhow!("{e}"))
}

fn plain(
    exp: &Experiment,
    sel: &Selection,
    common: &Common,
    seeds: &[u64],
    out: &Path,
    jobs: usize,
) -> Result<(), CliError> {
    let runs = exp.plan(sel, seeds, out).map_err(plan_error)?;
    check_existing(&runs).map_err(existing_error)?;
    if !common.emit.is_empty() {
        return emit_jobs(exp, &runs, common, out);
    }
    std::fs::create_dir_all(out).map_err(|e| other(format!("{}: {e}", out.display())))?;
    if !common.quiet {
        eprintln!(
            "ovi: {} runs ({} groups × {} seeds), {jobs} at a time, into {}",
            runs.len(),
            runs.len() / seeds.len().max(1),
            seeds.len(),
            out.display()
        );
    }
    let workers = (jobs, common.threads as usize);
    let f = execute_runs(&runs, workers, common.quiet, &|_| Ok(String::new()));
    if !f.is_empty() {
        return Err(failed(&f));
    }
    let members: Vec<Member> = runs
        .iter()
        .map(|r| Member {
            group: r.group.clone(),
            seed: r.seed,
            dir: r.dir.clone(),
            finished: true,
        })
        .collect();
    let c = Collected::of(exp, |key| collect(&members, key))?;
    report(exp, &c, seeds, out, out, common.quiet, json!({}))
}

/// `--emit`: creates each run's directory with its `config.toml` and writes the job
/// files that run them (`crates/cli/src/cmd/emit.rs`), instead of running them. The same
/// command without `--emit` then finds them finished (or resumes what a job left) and
/// adds them to the ledger.
fn emit_jobs(
    exp: &Experiment,
    runs: &[PlannedRun],
    common: &Common,
    out: &Path,
) -> Result<(), CliError> {
    if runs.is_empty() {
        eprintln!("ovi: no runs to write jobs for");
        return Ok(());
    }
    let out = create_dirs(runs, out)?;
    let abs = |p: &Path| {
        p.canonicalize()
            .map_err(|e| other(format!("{}: {e}", p.display())))
    };
    let exe = std::env::current_exe()
        .map_err(|e| other(format!("the path of this ovi executable: {e}")))?;
    let jobs = Jobs {
        exe: &exe,
        out: &out,
        runs: runs.iter().map(|r| abs(&r.dir)).collect::<Result<_, _>>()?,
        threads: runs
            .iter()
            .map(|r| update_threads(&r.config, common.threads as usize))
            .collect(),
        name: &format!("ovi-{}", exp.name),
        origin: format!(
            "Written by `ovi reproduce {}` for {}: task k runs the k-th run below",
            exp.name,
            out.display()
        ),
        limit: common.jobs.map(|j| j as u64),
        sbatch: &common.sbatch,
    };
    for line in jobs.write(&common.emit, SBATCH)? {
        eprintln!("{line}");
    }
    eprintln!(
        "ovi: {} to run; when {} finished, the same command without --emit {}",
        match runs.len() {
            1 => "1 run".to_string(),
            n => format!("{n} runs"),
        },
        if runs.len() == 1 {
            "it has"
        } else {
            "they have"
        },
        match (common.ledger.is_some(), runs.len()) {
            (true, 1) => "adds it to the ledger and draws the figure",
            (true, _) => "adds them to the ledger and draws the figure",
            (false, 1) => "collects it and draws the figure",
            (false, _) => "collects them and draws the figure",
        }
    );
    Ok(())
}

/// The Slurm job array `ovi reproduce --emit slurm` writes into the work directory.
pub const SBATCH: &str = "reproduce.sbatch";

/// An experiment's results: of its metric and, when its figure draws one, of a second
/// (SMAC-lite's test return under its win rate).
struct Collected {
    results: Results,
    second: Option<Results>,
}

impl Collected {
    /// Collects with `by_metric` the experiment's metric and its figure's second.
    fn of(
        exp: &Experiment,
        by_metric: impl Fn(&str) -> Result<Results, ovi_algo::run::RunError>,
    ) -> Result<Self, CliError> {
        Ok(Collected {
            results: by_metric(exp.metric.key).map_err(CliError::input)?,
            second: exp
                .figure
                .second_metric()
                .map(|m| by_metric(m.key))
                .transpose()
                .map_err(CliError::input)?,
        })
    }
}

#[allow(clippy::too_many_arguments)]
fn with_ledger(
    exp: &Experiment,
    sel: &Selection,
    common: &Common,
    seeds: &[u64],
    out: &Path,
    jobs: usize,
    dir: &Path,
) -> Result<(), CliError> {
    let ledger = Ledger::new(dir);
    let state = ledger.state(exp, sel, seeds, out).map_err(plan_error)?;
    let entries = ledger.entries(exp.name).map_err(other)?;
    if common.status {
        print_status(exp, &state, &entries);
        return Ok(());
    }
    for m in &state.mismatched {
        eprintln!(
            "ovi: ledger entry {}: {} (left out, not rerun; remove it to rerun)",
            m.entry.dir.display(),
            m.problem
        );
    }
    let costs: Vec<f64> = state
        .missing
        .iter()
        .map(|r| estimate(exp, &entries, r))
        .collect();
    let budget = Budget {
        max_runs: common.max_runs.map(|m| m as usize),
        seconds: common.time_budget.as_deref().map(time_budget).transpose()?,
        jobs,
        threads: common.threads as usize,
    };
    let taken = take(&state.missing, &costs, budget);
    let runs: Vec<PlannedRun> = taken.iter().map(|&k| state.missing[k].clone()).collect();
    if !common.quiet {
        let hours = taken.iter().map(|&k| costs[k]).fold(0.0, |a, b| a + b) / 3600.0;
        eprintln!(
            "ovi: the ledger {} holds {} of {} runs of {}; {} {} of the {} missing \
             (~{hours:.2} core-hours), {jobs} at a time, in {}",
            dir.display(),
            state.wanted.len() - state.missing.len(),
            state.wanted.len(),
            exp.name,
            if common.emit.is_empty() {
                "running"
            } else {
                "writing jobs for"
            },
            runs.len(),
            state.missing.len(),
            out.display()
        );
    }
    check_existing(&runs).map_err(existing_error)?;
    if !common.emit.is_empty() {
        return emit_jobs(exp, &runs, common, out);
    }
    let f = if runs.is_empty() {
        Vec::new()
    } else {
        std::fs::create_dir_all(out).map_err(|e| other(format!("{}: {e}", out.display())))?;
        // Each finished run is added and the figure redrawn at once, so that an
        // invocation stopped before its last run (a session's end, Ctrl-C) leaves the
        // ledger's figure and results.json up to date with what it finished.
        let redraw = Mutex::new(());
        execute_runs(&runs, (jobs, common.threads as usize), common.quiet, &|r| {
            let added = ledger
                .add(exp, &r.group, r.seed, &r.dir, &sel.overrides)
                .map(|p| format!(", added {}", p.display()))
                .map_err(|e| format!("adding to the ledger: {e}"))?;
            let _one_at_a_time = redraw.lock().unwrap_or_else(|e| e.into_inner());
            Ok(
                match ledger_results(&ledger, exp, sel, seeds, out, dir).and_then(|(c, extra)| {
                    write_results(exp, &c, seeds, &dir.join(exp.name), out, extra)
                }) {
                    Ok(_) => format!("{added}, figure redrawn"),
                    Err(e) => format!("{added} (figure not redrawn: {e})"),
                },
            )
        })
    };
    let (c, extra) = ledger_results(&ledger, exp, sel, seeds, out, dir)?;
    if c.results.groups.iter().any(|g| !g.runs.is_empty()) {
        report(
            exp,
            &c,
            seeds,
            &dir.join(exp.name),
            out,
            common.quiet,
            extra,
        )?;
    } else if !common.quiet {
        eprintln!(
            "ovi: the ledger holds no run of {} yet: no figure",
            exp.name
        );
    }
    if !f.is_empty() {
        return Err(failed(&f));
    }
    Ok(())
}

/// The results of everything the ledger holds for `exp`, and the ledger's part of
/// `results.json` (what is missing, what is left out and why).
fn ledger_results(
    ledger: &Ledger,
    exp: &Experiment,
    sel: &Selection,
    seeds: &[u64],
    out: &Path,
    dir: &Path,
) -> Result<(Collected, Value), CliError> {
    let state = ledger.state(exp, sel, seeds, out).map_err(plan_error)?;
    let c = Collected::of(exp, |key| state.results(key))?;
    let mismatched: Vec<Value> = state
        .mismatched
        .iter()
        .map(|m| json!({ "dir": m.entry.dir, "keys": m.keys, "problem": m.problem }))
        .collect();
    let extra = json!({ "missing": state.missing.len(), "mismatched": mismatched, "ledger": dir });
    Ok((c, extra))
}

/// Prints the finals, writes `results.json` and the figure into `dir`, and prints the
/// experiment's extras (the learned tables, read from the runs in `work`).
fn report(
    exp: &Experiment,
    c: &Collected,
    seeds: &[u64],
    dir: &Path,
    work: &Path,
    quiet: bool,
    extra: Value,
) -> Result<(), CliError> {
    print_finals(&c.results, seeds);
    if let (Some(second), Some(m)) = (&c.second, exp.figure.second_metric()) {
        println!("\nfinal {}:", m.label);
        print_finals(second, seeds);
    }
    let (path, fig) = write_results(exp, c, seeds, dir, work, extra)?;
    if let Print::MatrixTables(algos) = exp.print {
        print_tables(work, &c.results, algos)?;
    }
    if !quiet {
        eprintln!("ovi: wrote {} and {}", path.display(), fig.display());
    }
    Ok(())
}

/// Writes `results.json` and the figure into `dir`; returns their paths.
fn write_results(
    exp: &Experiment,
    c: &Collected,
    seeds: &[u64],
    dir: &Path,
    work: &Path,
    extra: Value,
) -> Result<(PathBuf, PathBuf), CliError> {
    let results = &c.results;
    let mut doc = results.to_json();
    if let Some(second) = &c.second {
        // The runs are the same: only the metric's part.
        let s = second.to_json();
        doc["second_metric"] = json!({
            "metric": s["metric"],
            "statistic": s["statistic"],
            "algorithms": s["algorithms"],
        });
    }
    let path = dir.join("results.json");
    let before: Option<Value> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    for g in &results.groups {
        for (k, r) in g.runs.iter().enumerate() {
            let at = work.join(&g.name).join(format!("seed{}", r.seed));
            let entry = &mut doc["algorithms"][&g.name]["seeds"][k];
            if let Some(ja) = greedy_joint_action(&at)? {
                entry["greedy_joint_action"] = json!(ja);
            } else if let Some(ja) = kept_joint_action(before.as_ref(), &g.name, entry) {
                // The ledger keeps no checkpoints: a redraw without the run's work
                // directory keeps what the last results.json read from it.
                entry["greedy_joint_action"] = ja;
            }
        }
    }
    let head = json!({
        "experiment": exp.name,
        "title": exp.title,
        "seeds": seeds.len(),
        "machine": machine(),
        "command": invocation(),
        "commit": ovi_algo::experiment::ledger::info::git_commit(),
    });
    for (k, v) in head
        .as_object()
        .into_iter()
        .flatten()
        .chain(extra.as_object().into_iter().flatten())
    {
        doc[k] = v.clone();
    }
    std::fs::create_dir_all(dir).map_err(|e| other(format!("{}: {e}", dir.display())))?;
    let text = serde_json::to_string_pretty(&doc).expect("json") + "\n";
    ovi_nn::checkpoint::write_atomic(&path, text.as_bytes()).map_err(other)?;
    let fig = figures::draw(exp, results, c.second.as_ref(), dir).map_err(other)?;
    Ok((path, fig))
}

/// The greedy joint action an earlier `results.json` gave the same run: same group and
/// seed, and the same curve, so a changed run does not inherit another run's action.
fn kept_joint_action(before: Option<&Value>, group: &str, entry: &Value) -> Option<Value> {
    let seeds = before?["algorithms"][group]["seeds"].as_array()?;
    let old = seeds
        .iter()
        .find(|o| o["seed"] == entry["seed"] && o["curve"] == entry["curve"])?;
    old.get("greedy_joint_action").cloned()
}

/// One row per group: each seed's final value and the median.
fn print_finals(results: &Results, seeds: &[u64]) {
    println!(
        "{:<24} {} {:>8} {:>8} {:>8}",
        "algorithm",
        seeds
            .iter()
            .map(|s| format!("{:>8}", format!("seed{s}")))
            .collect::<String>(),
        "median",
        "mean",
        "s.e."
    );
    let cell = |x: f64| {
        if x.is_finite() {
            format!("{x:>8.2}")
        } else {
            format!("{:>8}", "-")
        }
    };
    for g in &results.groups {
        let per_seed: String = seeds
            .iter()
            .map(|s| {
                g.runs
                    .iter()
                    .find(|r| r.seed == *s)
                    .map_or(format!("{:>8}", "-"), |r| cell(r.final_value))
            })
            .collect();
        println!(
            "{:<24} {per_seed} {} {} {}",
            g.name,
            cell(g.median()),
            cell(g.mean()),
            // One seed has no standard error: a dash, not 0.00.
            cell(if g.runs.len() < 2 {
                f64::NAN
            } else {
                g.std_error()
            })
        );
    }
}

/// For a matrix-game run with a checkpoint in `dir`: the greedy joint action.
fn greedy_joint_action(dir: &Path) -> Result<Option<Vec<usize>>, CliError> {
    let Some(learner) = matrix_learner(dir)? else {
        return Ok(None);
    };
    let (cfg, payoff, learner) = learner;
    let mut env = cfg.env.build().map_err(CliError::input)?;
    Ok(Some(
        matrix_tables(&learner, env.as_mut(), &|a| payoff.get(a)).greedy,
    ))
}

type MatrixRun = (ovi_algo::Config, ovi_envs::Payoff, AnyLearner);

/// The config, payoff and learner of a finished matrix-game run in `dir`, if it is one.
fn matrix_learner(dir: &Path) -> Result<Option<MatrixRun>, CliError> {
    if !dir.join(ovi_algo::run::CHECKPOINT_DIR).exists() {
        return Ok(None);
    }
    let cfg = ovi_algo::run::read_run_config(dir).map_err(crate::cmd::train::run_error)?;
    let EnvConfig::Matrix(m) = &cfg.env else {
        return Ok(None);
    };
    let payoff = m.validated_payoff().map_err(CliError::input)?;
    let env = cfg.env.build().map_err(CliError::input)?;
    let mut learner = AnyLearner::new(&cfg.learner, env.spec(), cfg.seed);
    load_checkpoint(dir, &mut learner).map_err(crate::cmd::train::run_error)?;
    Ok(Some((cfg, payoff, learner)))
}

/// Prints the learned tables (seed 0) of the named algorithms, Table 1 style.
fn print_tables(work: &Path, results: &Results, algos: &[&str]) -> Result<(), CliError> {
    for algo in algos {
        let dir: PathBuf = work.join(algo).join("seed0");
        if results.group(algo).is_none() {
            continue;
        }
        let Some((cfg, payoff, learner)) = matrix_learner(&dir)? else {
            continue;
        };
        let mut env = cfg.env.build().map_err(CliError::input)?;
        let t = matrix_tables(&learner, env.as_mut(), &|a| payoff.get(a));
        println!(
            "\n{algo} (seed 0), learned values:\n{}",
            format_tables(&t, env.spec().n_actions)
        );
    }
    Ok(())
}

//! `ovi sweep`: a grid of configs × seeds as one run directory each, run here (`--run
//! local`) or handed to a scheduler (`--emit slurm`, `--emit commands`).
//!
//! The sweep directory holds `sweep.json` (the grid, the runs and their status), one
//! `<point>/seed<k>/` run directory per point and seed with its resolved `config.toml`, and
//! the emitted `sweep.sbatch` / `commands.txt`. Every emitted command is
//! `ovi train --config <run>/config.toml --out <run> --resume-or-start`, so a scheduler
//! that reruns a task, or a sweep restarted after a kill, skips finished runs and resumes
//! partial ones from their checkpoints; runs are deterministic, so where a run was
//! executed never changes its `metrics.jsonl`.

use crate::cmd::emit::{create_dirs, Emit, Jobs};
use crate::cmd::pipeline::existing_error;
use crate::cmd::train::resolve_config;
use crate::CliError;
use ovi_algo::experiment::plan::check_existing;
use ovi_algo::experiment::{
    execute, expand, failures, grid_points, run_status, GridAxis, GridError, GridPoint, Outcome,
    PlannedRun as SweepRun,
};
use ovi_algo::run::RunLock;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Arguments of `ovi sweep`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The base config: a built-in preset (`ovi presets` lists them).
    #[arg(long, conflicts_with = "config", required_unless_present = "config")]
    pub preset: Option<String>,
    /// The base config: a TOML file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// A grid axis: a dotted config key and its comma-separated values (repeatable; the
    /// grid is the product of the axes): `--grid learner.ovi.beta=0.1,0.3`.
    #[arg(long = "grid", value_name = "KEY=V1,V2,...")]
    pub grid: Vec<String>,
    /// Override a base config value for every run: `--set run.t_max=300` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Seeds per grid point (seeds 0, 1, …, N−1).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub seeds: u64,
    /// The sweep directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Run the sweep on this machine.
    #[arg(long, value_enum, conflicts_with = "emit")]
    pub run: Option<Where>,
    /// Runs at a time (`--run local`: default the number of cores; `--emit slurm`: the
    /// array's limit of simultaneous tasks, default none). Each run is single-threaded.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub jobs: Option<u64>,
    /// Write job files for a scheduler instead of running (repeatable).
    #[arg(long, value_enum)]
    pub emit: Vec<Emit>,
    /// An extra `#SBATCH` option for `sweep.sbatch` (repeatable): `--sbatch=--time=2:00:00`.
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// No per-run progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// The memory one run may need (`32G`; default: this machine's memory divided among
    /// `--jobs`); every point's estimate is checked before anything is written.
    #[arg(long, value_name = "SIZE", value_parser = crate::cmd::train::parse_max_memory)]
    pub max_memory: Option<f64>,
}

/// The most runs one sweep may hold (points × seeds), checked before it is expanded.
pub const MAX_RUNS: u64 = 100_000;

/// Where `--run` runs the sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Where {
    /// On this machine, `--jobs` runs at a time.
    Local,
}

/// The file names inside a sweep directory.
pub const SWEEP_JSON: &str = "sweep.json";
/// The Slurm job array.
pub const SBATCH: &str = "sweep.sbatch";

/// A sweep, expanded: its grid, points and runs.
struct Plan {
    base: Value,
    set: Vec<String>,
    axes: Vec<GridAxis>,
    seeds: u64,
    points: Vec<GridPoint>,
    runs: Vec<SweepRun>,
    /// The index of each run's point.
    point_of: Vec<usize>,
    /// Each run's directory relative to the sweep directory (`<point>/seed<k>`).
    rel: Vec<PathBuf>,
}

/// Runs `ovi sweep`.
pub fn run(args: Args) -> Result<(), CliError> {
    let plan = plan(&args)?;
    // The grid is valid. The sweep directory's lock is held from here until the sweep
    // ends, so the same sweep cannot run twice at once, and the existing runs are read
    // under it (each run directory has its own lock as well, for scheduler tasks).
    let fresh = !args.out.exists();
    let _lock = RunLock::acquire(&args.out).map_err(crate::cmd::train::run_error)?;
    if let Err(e) = check_existing(&plan.runs) {
        if fresh {
            let _ = std::fs::remove_dir_all(&args.out);
        }
        return Err(existing_error(e));
    }
    let out = create_dirs(&plan.runs, &args.out)?;
    let statuses: Vec<&'static str> = plan
        .runs
        .iter()
        .map(|r| run_status(&r.dir, &r.config).word())
        .collect();
    write_sweep_json(&out, &plan, &statuses)?;
    let say = |s: String| {
        if !args.quiet {
            eprintln!("{s}");
        }
    };
    say(format!(
        "ovi: sweep of {} runs ({} points × {} seeds) in {}",
        plan.runs.len(),
        plan.points.len(),
        plan.seeds,
        out.display()
    ));
    let exe = std::env::current_exe()
        .map_err(|e| CliError::Other(anyhow::anyhow!("the path of this ovi executable: {e}")))?;
    let jobs = Jobs {
        exe: &exe,
        out: &out,
        runs: plan.rel.iter().map(|rel| out.join(rel)).collect(),
        threads: vec![1; plan.runs.len()],
        name: "ovi-sweep",
        origin: format!(
            "Written by `ovi sweep` for {}: task k runs run k of sweep.json",
            out.display()
        ),
        limit: args.jobs,
        sbatch: &args.sbatch,
    };
    for line in jobs.write(&args.emit, SBATCH)? {
        say(line);
    }
    if args.run == Some(Where::Local) {
        run_local(&out, &plan, statuses, args.jobs, args.quiet)?;
    } else if args.emit.is_empty() {
        say("ovi: nothing run; add --run local, or --emit slurm / --emit commands".into());
    }
    Ok(())
}

/// Parses the grid, resolves the base config and expands every run (validated).
fn plan(args: &Args) -> Result<Plan, CliError> {
    let axes = args
        .grid
        .iter()
        .map(|g| GridAxis::parse(g))
        .collect::<Result<Vec<_>, _>>()
        .map_err(grid_error)?;
    for (k, a) in axes.iter().enumerate() {
        if axes[..k].iter().any(|b| b.key == a.key) {
            return Err(CliError::input(format!(
                "--grid {}: the key is given twice",
                a.key
            )));
        }
    }
    let (cfg, _) = resolve_config(
        args.preset.as_deref(),
        args.config.as_deref(),
        None,
        &args.set,
    )
    .map_err(CliError::input)?;
    let table: toml::Table = cfg
        .to_toml_string()
        .parse()
        .expect("a serialised config parses");
    // The size first, by arithmetic: a grid of 10^9 runs is refused at once.
    let n_points = axes
        .iter()
        .try_fold(1u64, |p, a| p.checked_mul(a.values.len() as u64));
    let n_runs = n_points.and_then(|p| p.checked_mul(args.seeds));
    if n_runs.is_none_or(|n| n > MAX_RUNS) {
        return Err(CliError::input(format!(
            "--grid/--seeds: the sweep would hold {} runs ({} points × {} seeds), more than \
             the {MAX_RUNS} one sweep may hold; split it into several sweeps",
            n_runs.map_or("over 2^64".to_string(), |n| n.to_string()),
            n_points.map_or("over 2^64".to_string(), |n| n.to_string()),
            args.seeds
        )));
    }
    let points = grid_points(&axes);
    let runs = expand(&table, &points, args.seeds, &args.out).map_err(grid_error)?;
    // Memory: each of the `--jobs` runs at a time must fit.
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    let limit = args.max_memory.or_else(|| {
        ovi_algo::run::resources::machine_memory().map(|m| m / jobs.min(runs.len()).max(1) as f64)
    });
    // Emitted job files run elsewhere: only a local sweep (or an explicit limit) is checked.
    let check = args.run.is_some() || args.max_memory.is_some();
    for r in runs
        .iter()
        .step_by(per_point_seeds(args.seeds))
        .filter(|_| check)
    {
        crate::cmd::train::check_resources(&r.config, limit)
            .map_err(|e| CliError::input(format!("{}: {e}", r.group)))?;
    }
    let per_point = args.seeds as usize;
    let point_of = (0..runs.len()).map(|k| k / per_point).collect();
    let rel = runs
        .iter()
        .map(|r| {
            r.dir
                .strip_prefix(&args.out)
                .expect("runs are under --out")
                .to_path_buf()
        })
        .collect();
    let base = match (&args.preset, &args.config) {
        (Some(p), _) => json!({ "preset": p }),
        (_, Some(c)) => json!({ "config": std::path::absolute(c).unwrap_or(c.clone()) }),
        _ => unreachable!("clap requires one of --preset and --config"),
    };
    Ok(Plan {
        base,
        set: args.set.clone(),
        axes,
        seeds: args.seeds,
        points,
        runs,
        point_of,
        rel,
    })
}

fn per_point_seeds(seeds: u64) -> usize {
    seeds.max(1) as usize
}

/// A grid error with the flags named.
fn grid_error(e: GridError) -> CliError {
    match e {
        GridError::SeedAxis => CliError::input(format!("--grid {e}; use --seeds N")),
        GridError::Axis(_) => CliError::input(format!("--grid {e}")),
    }
}

/// Writes `sweep.json`: the base, overrides, grid, points and every run with its status.
fn write_sweep_json(out: &Path, plan: &Plan, statuses: &[&str]) -> Result<(), CliError> {
    let doc = SweepFile {
        format: "ovi-sweep/1",
        base: &plan.base,
        set: &plan.set,
        grid: plan
            .axes
            .iter()
            .map(|a| AxisEntry {
                key: &a.key,
                values: &a.values,
            })
            .collect(),
        seeds: plan.seeds,
        points: plan
            .points
            .iter()
            .map(|p| PointEntry {
                name: &p.name,
                values: p
                    .values
                    .iter()
                    .map(|(k, v)| (k.as_str(), v.as_str()))
                    .collect(),
            })
            .collect(),
        runs: plan
            .runs
            .iter()
            .enumerate()
            .map(|(k, r)| RunEntry {
                task: k,
                point: &plan.points[plan.point_of[k]].name,
                seed: r.config.seed,
                dir: &plan.rel[k],
                t_max: r.config.run.t_max,
                status: statuses[k],
            })
            .collect(),
        command: super::reproduce::invocation(),
    };
    let text = serde_json::to_string_pretty(&doc).expect("json") + "\n";
    write(&out.join(SWEEP_JSON), text.as_bytes())
}

/// `sweep.json`, fields in this order.
#[derive(serde::Serialize)]
struct SweepFile<'a> {
    /// `ovi-sweep/1`.
    format: &'static str,
    /// `{"preset": NAME}` or `{"config": FILE}`.
    base: &'a Value,
    /// The `--set` overrides of every run.
    set: &'a [String],
    /// The axes.
    grid: Vec<AxisEntry<'a>>,
    /// Seeds per point.
    seeds: u64,
    /// The points, in task order.
    points: Vec<PointEntry<'a>>,
    /// The runs, in task order (task `k` of the Slurm array is run `k`).
    runs: Vec<RunEntry<'a>>,
    /// The command line that wrote the file.
    command: String,
}

#[derive(serde::Serialize)]
struct AxisEntry<'a> {
    key: &'a str,
    values: &'a [String],
}

#[derive(serde::Serialize)]
struct PointEntry<'a> {
    name: &'a str,
    values: std::collections::BTreeMap<&'a str, &'a str>,
}

#[derive(serde::Serialize)]
struct RunEntry<'a> {
    task: usize,
    point: &'a str,
    seed: u64,
    dir: &'a Path,
    t_max: u64,
    status: &'a str,
}

/// Runs the sweep here, `jobs` at a time, keeping `sweep.json`'s statuses current.
fn run_local(
    out: &Path,
    plan: &Plan,
    statuses: Vec<&'static str>,
    jobs: Option<u64>,
    quiet: bool,
) -> Result<(), CliError> {
    let jobs = jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    let todo = statuses.iter().filter(|s| **s != "done").count();
    if !quiet {
        eprintln!(
            "ovi: running {todo} of {} runs here, {jobs} at a time",
            plan.runs.len()
        );
    }
    let statuses = Mutex::new(statuses);
    let index_of = |r: &SweepRun| plan.runs.iter().position(|q| q.dir == r.dir);
    let write_error = Mutex::new(None);
    let outcomes = execute(&plan.runs, jobs, 1, &|r: &SweepRun, o: &Outcome| {
        if !quiet {
            match o {
                Outcome::Failed(e) => eprintln!("  failed  {}: {e}", r.label),
                Outcome::AlreadyDone => eprintln!("  done    {} (already)", r.label),
                Outcome::Resumed => eprintln!("  done    {} (resumed)", r.label),
                Outcome::Completed => eprintln!("  done    {}", r.label),
            }
        }
        let mut s = statuses.lock().expect("statuses");
        if let Some(k) = index_of(r) {
            s[k] = o.status();
        }
        if let Err(e) = write_sweep_json(out, plan, &s) {
            *write_error.lock().expect("error slot") = Some(e);
        }
    });
    if let Some(e) = write_error.into_inner().expect("error slot") {
        return Err(e);
    }
    let failed: Vec<String> = failures(&plan.runs, &outcomes)
        .iter()
        .map(ToString::to_string)
        .collect();
    if !failed.is_empty() {
        return Err(CliError::Other(anyhow::anyhow!(
            "{} of {} runs failed:\n  {}",
            failed.len(),
            plan.runs.len(),
            failed.join("\n  ")
        )));
    }
    if !quiet {
        eprintln!(
            "ovi: sweep finished; summarise with `ovi aggregate {}`",
            out.display()
        );
    }
    Ok(())
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    ovi_nn::checkpoint::write_atomic(path, bytes).map_err(|e| CliError::Other(e.into()))
}

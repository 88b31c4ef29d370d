//! `ovi aggregate DIR`: the results of a sweep, per grid point, measured from the runs' own
//! `metrics.jsonl`: a table of the median and standard error over seeds of the final test
//! return, `DIR/summary.json`, and `DIR/figure.svg` with one median ± s.e. curve per point.
//! Runs that have not finished are listed and left out.

use crate::cmd::sweep::SWEEP_JSON;
use crate::plot::{curves, Axes, Series};
use crate::CliError;
use ovi_algo::experiment::results::finite;
use ovi_algo::experiment::{collect, run_status, Member, RunStatus};
use ovi_algo::run::read_run_config;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Arguments of `ovi aggregate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A sweep directory (written by `ovi sweep`, holding `sweep.json`).
    pub dir: PathBuf,
    /// The metric whose last value is the run's result, and whose curve is drawn.
    #[arg(long, default_value = "test_return_mean")]
    pub metric: String,
}

/// The summary file.
pub const SUMMARY_JSON: &str = "summary.json";
/// The figure.
pub const FIGURE: &str = "figure.svg";

/// One run as `sweep.json` lists it.
struct SweepMember {
    point: String,
    seed: u64,
    dir: PathBuf,
}

/// Runs `ovi aggregate`.
pub fn run(args: Args) -> Result<(), CliError> {
    let (points, members) = read_sweep(&args.dir)?;
    let mut collected: Vec<Member> = Vec::new();
    let mut seen = std::collections::HashMap::new();
    for m in &members {
        // Each seed of a point counts once: a run listed twice, or copied under another
        // seed, would pass for an extra seed and shrink the standard error.
        let canonical = m.dir.canonicalize().unwrap_or_else(|_| m.dir.clone());
        for key in [
            format!("{}\u{0}{}", m.point, m.seed),
            canonical.display().to_string(),
        ] {
            if let Some(first) = seen.insert(key, m.dir.clone()) {
                return Err(CliError::input(format!(
                    "{}: point `{}` seed {} (in {}) is listed twice in {SWEEP_JSON} (also {}); \
                     each run counts once",
                    args.dir.display(),
                    m.point,
                    m.seed,
                    m.dir.display(),
                    first.display()
                )));
            }
        }
        let cfg = read_run_config(&m.dir).map_err(CliError::input)?;
        if cfg.seed != m.seed {
            return Err(CliError::input(format!(
                "{}: holds a run of seed {}, but {SWEEP_JSON} lists it as seed {} (a copied \
                 run directory?); each run counts once",
                m.dir.display(),
                cfg.seed,
                m.seed
            )));
        }
        collected.push(Member {
            group: m.point.clone(),
            seed: m.seed,
            dir: m.dir.clone(),
            finished: run_status(&m.dir, &cfg) == RunStatus::Done,
        });
    }
    let results = collect(&collected, &args.metric).map_err(CliError::input)?;
    let unfinished: Vec<String> = results
        .unfinished
        .iter()
        .map(|d| d.display().to_string())
        .collect();
    let mut summary = Vec::new();
    let mut series = Vec::new();
    println!(
        "{:<32} {:>7} {:>10} {:>9}  final {} per seed",
        "point", "seeds", "median", "s.e.", args.metric
    );
    for (name, values) in &points {
        let Some(g) = results.group(name) else {
            continue;
        };
        let finals = g.finals();
        let (med, se) = (g.median(), g.std_error());
        let points_: Vec<(f64, f64, f64)> = g
            .curve()
            .iter()
            .map(|p| (p.t_env, p.median, p.std_error))
            .collect();
        println!(
            "{:<32} {:>7} {} {}  {}",
            name,
            format!("{}/{}", finals.len(), g.planned),
            cell(med, 10),
            cell(se, 9),
            finals
                .iter()
                .map(|f| format!("{f:.3}"))
                .collect::<Vec<_>>()
                .join(" ")
        );
        summary.push(PointSummary {
            name: name.clone(),
            values: values.clone(),
            runs: g.planned,
            finished: finals.len(),
            median: finite(med),
            std_error: finite(se),
            seeds: g
                .runs
                .iter()
                .map(|r| json!({ "seed": r.seed, "final": r.final_value }))
                .collect(),
            curve: points_.iter().map(|&(t, m, s)| [t, m, s]).collect(),
        });
        if !points_.is_empty() {
            series.push(Series {
                label: name.clone(),
                points: points_,
            });
        }
    }
    if !unfinished.is_empty() {
        eprintln!(
            "ovi: {} run(s) not finished, left out:\n  {}",
            unfinished.len(),
            unfinished.join("\n  ")
        );
    }
    let doc = Summary {
        metric: args.metric.clone(),
        statistic: "median and standard error over seeds of the metric's last value",
        points: summary,
        unfinished,
    };
    let path = args.dir.join(SUMMARY_JSON);
    let text = serde_json::to_string_pretty(&doc).expect("json") + "\n";
    ovi_nn::checkpoint::write_atomic(&path, text.as_bytes())
        .map_err(|e| CliError::Other(e.into()))?;
    if series.is_empty() {
        return Err(CliError::input(format!(
            "{}: no finished run to draw (wrote {})",
            args.dir.display(),
            path.display()
        )));
    }
    let fig = args.dir.join(FIGURE);
    let axes = Axes {
        x: "environment steps",
        y: &args.metric,
        x_steps: true,
        y_range: None,
        x_from: None,
    };
    curves(
        &fig,
        &format!(
            "Sweep {}: {} by grid point (median ± s.e. over seeds)",
            args.dir.display(),
            args.metric
        ),
        axes,
        &series,
    )
    .map_err(|e| CliError::Other(anyhow::anyhow!(e)))?;
    eprintln!("ovi: wrote {} and {}", path.display(), fig.display());
    Ok(())
}

/// `summary.json`, fields in this order.
#[derive(serde::Serialize)]
struct Summary {
    /// The metric summarised.
    metric: String,
    /// What `median` and `std_error` are.
    statistic: &'static str,
    /// One entry per grid point, in `sweep.json`'s order.
    points: Vec<PointSummary>,
    /// Run directories left out because they have not finished.
    unfinished: Vec<String>,
}

/// The result of one grid point.
#[derive(serde::Serialize)]
struct PointSummary {
    name: String,
    values: Value,
    runs: usize,
    finished: usize,
    median: Value,
    std_error: Value,
    /// `{seed, final}` of every finished run.
    seeds: Vec<Value>,
    /// `[t_env, median, std_error]` at every log point.
    curve: Vec<[f64; 3]>,
}

/// Reads `sweep.json`: the points `(name, values)` in order, and every run.
fn read_sweep(dir: &Path) -> Result<(Vec<(String, Value)>, Vec<SweepMember>), CliError> {
    let path = dir.join(SWEEP_JSON);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        CliError::input(format!(
            "{}: not a sweep directory ({SWEEP_JSON}: {e})",
            dir.display()
        ))
    })?;
    let bad = |what: &str| CliError::input(format!("{}: {what}", path.display()));
    let doc: Value = serde_json::from_str(&text).map_err(|e| bad(&e.to_string()))?;
    let points = doc["points"]
        .as_array()
        .ok_or_else(|| bad("no `points` array"))?
        .iter()
        .map(|p| {
            let name = p["name"]
                .as_str()
                .ok_or_else(|| bad("a point has no name"))?;
            Ok((name.to_string(), p["values"].clone()))
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    let members = doc["runs"]
        .as_array()
        .ok_or_else(|| bad("no `runs` array"))?
        .iter()
        .map(|r| {
            let (Some(point), Some(seed), Some(rel)) =
                (r["point"].as_str(), r["seed"].as_u64(), r["dir"].as_str())
            else {
                return Err(bad("a run lacks `point`, `seed` or `dir`"));
            };
            Ok(SweepMember {
                point: point.to_string(),
                seed,
                dir: dir.join(rel),
            })
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    Ok((points, members))
}

/// A right-aligned number, `-` for none.
fn cell(x: f64, width: usize) -> String {
    if x.is_finite() {
        format!("{x:>width$.3}")
    } else {
        format!("{:>width$}", "-")
    }
}

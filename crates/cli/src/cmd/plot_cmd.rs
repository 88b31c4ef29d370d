//! `ovi plot DIR...`: redraw figures from run directories (one curve per run) or from a
//! `reproduce` output directory (its `results.json`).

use crate::plot::{aggregate, curves, Axes, Series};
use crate::CliError;
use ovi_algo::experiment::{curve, read_metrics};
use std::path::PathBuf;

/// Arguments of `ovi plot`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run directories, or `reproduce` output directories (with `results.json`).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// The SVG to write (default `plot.svg`, or `figure.svg` inside a single results dir).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The metric to plot.
    #[arg(long, default_value = "test_return_mean")]
    pub metric: String,
}

/// Runs `ovi plot`.
pub fn run(args: Args) -> Result<(), CliError> {
    let mut series = Vec::new();
    let mut default_out = PathBuf::from("plot.svg");
    for dir in &args.dirs {
        let results = dir.join("results.json");
        if results.exists() {
            let text = std::fs::read_to_string(&results)
                .map_err(|e| CliError::input(format!("{}: {e}", results.display())))?;
            let v: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| CliError::input(format!("{}: {e}", results.display())))?;
            let algos = v
                .get("algorithms")
                .and_then(|a| a.as_object())
                .ok_or_else(|| {
                    CliError::input(format!("{}: no `algorithms` object", results.display()))
                })?;
            for (name, g) in algos {
                let curves_: Vec<Vec<(f64, f64)>> = g
                    .get("seeds")
                    .and_then(|s| s.as_array())
                    .map(|seeds| {
                        seeds
                            .iter()
                            .filter_map(|s| s.get("curve")?.as_array().cloned())
                            .map(|c| {
                                c.iter()
                                    .filter_map(|p| {
                                        Some((p.get(0)?.as_f64()?, p.get(1)?.as_f64()?))
                                    })
                                    .collect()
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                series.push(Series {
                    label: name.clone(),
                    points: aggregate(&curves_),
                });
            }
            if args.dirs.len() == 1 {
                default_out = dir.join("figure.svg");
            }
        } else {
            let m = read_metrics(dir).map_err(CliError::input)?;
            let c = curve(&m, &args.metric);
            if c.is_empty() {
                return Err(CliError::input(format!(
                    "{}: no `{}` in metrics.jsonl",
                    dir.display(),
                    args.metric
                )));
            }
            series.push(Series {
                label: dir.display().to_string(),
                points: c.into_iter().map(|(x, y)| (x, y, 0.0)).collect(),
            });
        }
    }
    let out = args.out.unwrap_or(default_out);
    let axes = Axes {
        x: "environment steps",
        y: &args.metric,
        x_steps: true,
        y_range: None,
        x_from: None,
    };
    curves(&out, &args.metric, axes, &series).map_err(|e| CliError::Other(anyhow::anyhow!(e)))?;
    eprintln!("ovi: wrote {}", out.display());
    Ok(())
}

//! The figure of each kind of experiment, drawn from its collected results.

use super::bars::{seed_final_panels, seed_finals, BarPanel, Bars};
use super::{panels, Axes, Panel, Series};
use ovi_algo::experiment::table::{algorithm_of, map_of, Detail, Experiment, Figure, Metric};
use ovi_algo::experiment::{GroupResult, Results};
use std::path::{Path, PathBuf};

/// The figure's file name in a results directory.
pub const FIGURE: &str = "figure.svg";

/// How many seeds the figure's groups hold: `"3 seeds"` when every group has the same
/// number, else `"1–3 seeds"`, and whether they differ. Where they differ each legend
/// entry names its own count (`qmix-ovi (1 seed)`), so a curve from fewer seeds is not
/// read under a title that counts the most any algorithm has.
fn seed_counts(results: &Results) -> (String, bool) {
    let (lo, hi) = count_range(results.groups.iter());
    (seeds(lo, hi), lo != hi)
}

/// The fewest and most runs of the groups that have any (`(0, 0)` for none).
fn count_range<'a>(groups: impl Iterator<Item = &'a GroupResult>) -> (usize, usize) {
    groups
        .map(|g| g.runs.len())
        .filter(|&n| n > 0)
        .fold(None, |r: Option<(usize, usize)>, n| {
            Some(r.map_or((n, n), |(lo, hi)| (lo.min(n), hi.max(n))))
        })
        .unwrap_or((0, 0))
}

/// `1 seed`, `3 seeds`, `1–3 seeds`.
fn seeds(lo: usize, hi: usize) -> String {
    match (lo == hi, hi == 1) {
        (true, true) => "1 seed".to_string(),
        (true, false) => format!("{hi} seeds"),
        (false, _) => format!("{lo}–{hi} seeds"),
    }
}

/// A legend label with the group's seed count, when the figure's groups differ in it.
fn with_count(label: String, runs: usize, differ: bool) -> String {
    if differ {
        format!("{label} ({})", seeds(runs, runs))
    } else {
        label
    }
}

/// Every group's mean ± standard error curve, labelled `label(group)` (with its seed
/// count when `differ`).
fn series_of<'a>(
    groups: impl Iterator<Item = &'a ovi_algo::experiment::GroupResult>,
    label: impl Fn(&str) -> String,
    differ: bool,
) -> Vec<Series> {
    groups
        .filter(|g| !g.runs.is_empty())
        .map(|g| Series {
            label: with_count(label(&g.name), g.runs.len(), differ),
            points: g
                .curve()
                .iter()
                .map(|p| (p.t_env, p.mean, p.std_error))
                .collect(),
        })
        .collect()
}

/// The axes of a metric against environment steps; rates share one scale, `0..1`,
/// across panels and figures.
fn steps_axes(metric: &Metric) -> Axes<'_> {
    Axes {
        x: "environment steps",
        y: metric.label,
        x_steps: true,
        y_range: metric.key.contains("won").then_some((0.0, 1.0)),
        x_from: None,
    }
}

/// Figure 4's panels: every curve in full, and with `detail`, below it the same curves
/// from `detail.from` on within `detail.y_range` (the first tests' deep dips would
/// otherwise flatten the rest).
fn curve_panels<'a>(
    metric: &'a Metric,
    series: Vec<Series>,
    detail: Option<Detail>,
) -> Vec<Panel<'a>> {
    let Some(d) = detail else {
        return vec![Panel {
            name: String::new(),
            axes: steps_axes(metric),
            series,
        }];
    };
    let from = d.from as f64;
    let later: Vec<Series> = series
        .iter()
        .map(|s| Series {
            label: s.label.clone(),
            points: s.points.iter().copied().filter(|p| p.0 >= from).collect(),
        })
        .collect();
    vec![
        Panel {
            name: "every test".into(),
            axes: steps_axes(metric),
            series,
        },
        Panel {
            name: format!(
                "from {} steps on, y from {} to {} (tests beyond: marked on the edge)",
                super::ticks::steps(from),
                super::ticks::number(d.y_range.0),
                super::ticks::number(d.y_range.1),
            ),
            axes: Axes {
                x_from: Some(from),
                y_range: Some(d.y_range),
                ..steps_axes(metric)
            },
            series: later,
        },
    ]
}

/// Figure 5's grid: a row of one panel per map (maps in the order the groups first
/// name them) of `metric`, and, with `second`, the same maps again below, of the second
/// metric. Each row is padded with blank cells to a whole number of `columns`, so that
/// a map's two panels stand in the same column. Returns the panels and `columns`.
fn map_panels<'a>(
    metric: &'a Metric,
    results: &Results,
    second: Option<(&'a Metric, &Results)>,
    differ: bool,
) -> (Vec<Panel<'a>>, usize) {
    let mut maps: Vec<&str> = Vec::new();
    for g in &results.groups {
        let m = map_of(&g.name).unwrap_or("");
        if !maps.contains(&m) {
            maps.push(m);
        }
    }
    let columns = maps.len().clamp(1, 3);
    // One legend entry per algorithm: where the seed counts differ, each algorithm's
    // label gives the range of its counts over the maps (`qmix-ovi (1–2 seeds)`).
    let label = |group: &str| {
        let algo = algorithm_of(group);
        if !differ {
            return algo.to_string();
        }
        let of_algo = results
            .groups
            .iter()
            .filter(|g| algorithm_of(&g.name) == algo);
        let (lo, hi) = count_range(of_algo);
        format!("{algo} ({})", seeds(lo, hi))
    };
    let row = |metric: &'a Metric, results: &Results| {
        let mut row: Vec<Panel<'a>> = maps
            .iter()
            .map(|m| {
                let of_map = results
                    .groups
                    .iter()
                    .filter(|g| map_of(&g.name).unwrap_or("") == *m);
                Panel {
                    name: format!("map {m}"),
                    axes: steps_axes(metric),
                    series: series_of(of_map, label, false),
                }
            })
            .collect();
        while !row.len().is_multiple_of(columns) {
            row.push(Panel {
                name: String::new(),
                axes: steps_axes(metric),
                series: Vec::new(),
            });
        }
        row
    };
    let mut grid = row(metric, results);
    if let Some((m, r)) = second {
        grid.extend(row(m, r));
    }
    (grid, columns)
}

/// Draws the experiment's figure into `dir`; returns its path. `second` holds the
/// results of the figure's second metric ([`Figure::second_metric`]), when it has one.
pub fn draw(
    exp: &Experiment,
    results: &Results,
    second: Option<&Results>,
    dir: &Path,
) -> Result<PathBuf, String> {
    let path = dir.join(FIGURE);
    let (seeds, differ) = seed_counts(results);
    match exp.figure {
        Figure::Curves { detail } => {
            let s = series_of(results.groups.iter(), str::to_string, differ);
            let title = format!("{}: {} (mean ± s.e., {seeds})", exp.title, exp.metric.label);
            panels(&path, &title, &curve_panels(&exp.metric, s, detail), 1)?;
        }
        Figure::MapPanels { second_row } => {
            let both = second_row.as_ref().zip(second);
            let (grid, columns) = map_panels(&exp.metric, results, both, differ);
            let what = match both {
                Some((m, _)) => format!("{} (top) and {} (bottom)", exp.metric.label, m.label),
                None => exp.metric.label.to_string(),
            };
            let title = format!("{}: {what} per map (mean ± s.e., {seeds})", exp.title);
            panels(&path, &title, &grid, columns)?;
        }
        Figure::SeedFinals => {
            let bars: Vec<Bars> = results
                .groups
                .iter()
                .filter(|g| !g.runs.is_empty())
                .map(|g| Bars {
                    label: g.name.clone(),
                    seeds: g.runs.iter().map(|r| (r.seed, r.final_value)).collect(),
                })
                .collect();
            let title = format!(
                "{}: final {} per seed ({seeds})",
                exp.title, exp.metric.label
            );
            seed_finals(&path, &title, &format!("final {}", exp.metric.label), &bars)?;
        }
        Figure::GridFinals => {
            // One panel per algorithm, a group of per-seed bars per grid value: a mean
            // over a handful of seeds hides that one seed failed outright.
            let axis = exp
                .grid
                .map_or("value", |a| a.key.rsplit('.').next().unwrap_or(a.key));
            let mut algos: Vec<&str> = Vec::new();
            for g in &results.groups {
                if !algos.contains(&algorithm_of(&g.name)) {
                    algos.push(algorithm_of(&g.name));
                }
            }
            let panels: Vec<BarPanel> = algos
                .iter()
                .map(|a| {
                    let mut groups: Vec<(f64, Bars)> = results
                        .groups
                        .iter()
                        .filter(|g| algorithm_of(&g.name) == *a && !g.runs.is_empty())
                        .filter_map(|g| {
                            let v = g.name.rsplit_once('=')?.1;
                            let bars = Bars {
                                label: format!("{axis} = {v}"),
                                seeds: g.runs.iter().map(|r| (r.seed, r.final_value)).collect(),
                            };
                            Some((v.parse::<f64>().ok()?, bars))
                        })
                        .collect();
                    groups.sort_by(|p, q| p.0.total_cmp(&q.0));
                    BarPanel {
                        name: a.to_string(),
                        colour_of: Some(a.to_string()),
                        groups: groups.into_iter().map(|g| g.1).collect(),
                    }
                })
                .collect();
            let title = format!(
                "{}: final {} per seed against {axis} ({seeds})",
                exp.title, exp.metric.label
            );
            let x = format!("{axis} (one bar per seed, seeds in order; dashed line: mean)");
            seed_final_panels(
                &path,
                &title,
                &format!("final {}", exp.metric.label),
                &x,
                &panels,
            )?;
        }
    }
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ovi_algo::experiment::{GroupResult, RunResult};

    fn group(name: &str, seeds: u64) -> GroupResult {
        GroupResult {
            name: name.into(),
            runs: (0..seeds)
                .map(|seed| RunResult {
                    seed,
                    dir: PathBuf::new(),
                    final_value: 1.0,
                    curve: vec![(0.0, 0.0), (10.0, 1.0)],
                })
                .collect(),
            planned: 3,
        }
    }

    fn results(groups: Vec<GroupResult>) -> Results {
        Results {
            metric: "test_return_mean".into(),
            groups,
            unfinished: vec![],
            duplicates: vec![],
            failures: vec![],
        }
    }

    #[test]
    fn figure_4_draws_every_test_and_below_them_the_later_tests_in_a_fixed_range() {
        use ovi_algo::experiment::table::TEST_RETURN;
        let curve = |label: &str| Series {
            label: label.into(),
            points: vec![
                (0.0, -395.0, 10.0),
                (50_000.0, -40.0, 1.0),
                (100_000.0, 12.0, 1.0),
                (150_000.0, -137.0, 0.5),
                (200_000.0, 30.0, 0.5),
            ],
        };
        let s = vec![curve("qmix-ovi"), curve("cw-qmix")];
        let one = curve_panels(&TEST_RETURN, s.clone(), None);
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].series[0].points, s[0].points);
        assert_eq!((one[0].axes.x_from, one[0].axes.y_range), (None, None));

        let detail = Detail {
            from: 100_000,
            y_range: (-10.0, 42.0),
        };
        let two = curve_panels(&TEST_RETURN, s.clone(), Some(detail));
        assert_eq!(two.len(), 2);
        assert_eq!(
            two[0].series[1].points, s[1].points,
            "the top panel has every test"
        );
        assert_eq!(two[0].axes.y_range, None);
        assert_eq!(two[1].axes.x_from, Some(100_000.0));
        assert_eq!(two[1].axes.y_range, Some((-10.0, 42.0)));
        for (later, full) in two[1].series.iter().zip(&s) {
            assert_eq!(later.label, full.label);
            assert_eq!(
                later.points,
                full.points[2..],
                "only the tests from 100k on"
            );
        }
        // Drawn, the two panels stack in one column, and the dip to −137 is marked on
        // the detail panel's floor with its value.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.svg");
        panels(&path, "t", &two, 1).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.contains("every test") && svg.contains("from 100k steps on"));
        assert!(
            svg.lines().any(|l| l.trim() == "-137"),
            "the out-of-range test's value is written"
        );

        // Over 100k–1M the detail panel's first tick label is its left edge, 100k.
        let long = Series {
            label: "qmix".into(),
            points: (1..=10).map(|k| (k as f64 * 1e5, 30.0, 1.0)).collect(),
        };
        let two = curve_panels(&TEST_RETURN, vec![long], Some(detail));
        panels(&path, "t", &two[1..], 1).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let labels: Vec<&str> = svg
            .lines()
            .map(str::trim)
            .filter(|l| l.ends_with('k') || *l == "1M")
            .collect();
        assert_eq!(labels.first(), Some(&"100k"), "{labels:?}");
        assert_eq!(labels.last(), Some(&"1M"), "{labels:?}");
    }

    #[test]
    fn unequal_seed_counts_are_named_per_algorithm() {
        let r = results(vec![
            group("qmix", 3),
            group("qmix-ovi", 1),
            group("vdn", 0),
        ]);
        assert_eq!(seed_counts(&r), ("1–3 seeds".to_string(), true));
        let s = series_of(r.groups.iter(), str::to_string, true);
        let labels: Vec<&str> = s.iter().map(|s| s.label.as_str()).collect();
        assert_eq!(labels, ["qmix (3 seeds)", "qmix-ovi (1 seed)"]);
        // The note does not change an algorithm's colour.
        assert_eq!(
            super::super::colours(&labels),
            super::super::colours(&["qmix", "qmix-ovi"])
        );
    }

    #[test]
    fn equal_seed_counts_keep_plain_labels() {
        let r = results(vec![group("qmix", 2), group("qmix-ovi", 2)]);
        assert_eq!(seed_counts(&r), ("2 seeds".to_string(), false));
        let r = results(vec![group("qmix", 1)]);
        assert_eq!(seed_counts(&r), ("1 seed".to_string(), false));
        let s = series_of(r.groups.iter(), str::to_string, false);
        assert_eq!(s[0].label, "qmix");
    }

    #[test]
    fn map_panels_put_the_second_metric_in_a_row_below_in_the_same_columns() {
        use ovi_algo::experiment::table::{TEST_RETURN, TEST_WIN_RATE};
        let r = results(vec![
            group("5m_vs_6m/qmix", 2),
            group("5m_vs_6m/cw-qmix", 2),
            group("3s_vs_5z/qmix", 2),
        ]);
        let (grid, columns) = map_panels(&TEST_WIN_RATE, &r, Some((&TEST_RETURN, &r)), false);
        assert_eq!(columns, 2);
        let names: Vec<&str> = grid.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "map 5m_vs_6m",
                "map 3s_vs_5z",
                "map 5m_vs_6m",
                "map 3s_vs_5z"
            ]
        );
        let ys: Vec<&str> = grid.iter().map(|p| p.axes.y).collect();
        assert_eq!(
            ys,
            [
                "test win rate",
                "test win rate",
                "greedy test return",
                "greedy test return"
            ]
        );
        // The rate keeps its fixed scale; the return is fitted.
        assert_eq!(grid[0].axes.y_range, Some((0.0, 1.0)));
        assert_eq!(grid[2].axes.y_range, None);
        let curves: Vec<usize> = grid.iter().map(|p| p.series.len()).collect();
        assert_eq!(curves, [2, 1, 2, 1]);
        // Without a second metric, one row.
        let (grid, _) = map_panels(&TEST_WIN_RATE, &r, None, false);
        assert_eq!(grid.len(), 2);
    }

    #[test]
    fn an_algorithm_with_different_seed_counts_per_map_keeps_one_label_and_colour() {
        use ovi_algo::experiment::table::TEST_WIN_RATE;
        let r = results(vec![
            group("5m_vs_6m/qmix", 2),
            group("5m_vs_6m/qmix-ovi", 1),
            group("3s_vs_5z/qmix", 2),
            group("3s_vs_5z/qmix-ovi", 2),
        ]);
        let (_, differ) = seed_counts(&r);
        let (grid, _) = map_panels(&TEST_WIN_RATE, &r, None, differ);
        let labels: Vec<Vec<&str>> = grid
            .iter()
            .map(|p| p.series.iter().map(|s| s.label.as_str()).collect())
            .collect();
        let both = ["qmix (2 seeds)", "qmix-ovi (1–2 seeds)"];
        assert_eq!(labels, [both, both]);
        // And a note never splits an algorithm's colour.
        let c = super::super::colours(&["qmix-ovi (1 seed)", "qmix-ovi (2 seeds)", "qmix"]);
        assert_eq!(c[0], c[1]);
        assert_eq!(c, super::super::colours(&["qmix-ovi", "qmix-ovi", "qmix"]));
        assert_eq!(c[2], super::super::palette::colour("qmix", 0));
    }

    #[test]
    fn a_row_of_map_panels_is_padded_to_whole_columns() {
        use ovi_algo::experiment::table::{TEST_RETURN, TEST_WIN_RATE};
        let r = results((0..4).map(|k| group(&format!("m{k}/qmix"), 1)).collect());
        let (grid, columns) = map_panels(&TEST_WIN_RATE, &r, Some((&TEST_RETURN, &r)), false);
        assert_eq!(columns, 3);
        // Two rows of rates (m0 m1 m2 / m3 and two blanks), then two rows of returns.
        assert_eq!(grid.len(), 12);
        assert_eq!(grid[3].name, "map m3");
        assert!(grid[4].name.is_empty() && grid[4].series.is_empty());
        assert!(grid[5].series.is_empty());
        assert_eq!(grid[6].name, "map m0");
        assert_eq!(grid[6].axes.y, "greedy test return");
        assert_eq!(grid[9].name, "map m3");
    }
}

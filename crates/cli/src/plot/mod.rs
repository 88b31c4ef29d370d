//! SVG figures (plotters): learning curves (mean or median ± standard error) in one
//! panel or a grid of panels, and bars of every seed's final value. Colours come from
//! one [`palette`], environment steps read `0, 200k, …, 1M` ([`ticks`]), the legend
//! sits outside the curves, on the right.

pub mod bars;
pub mod clip;
pub mod figures;
pub mod palette;
pub mod ticks;

use ovi_algo::experiment::table::algorithm_of;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One curve of a figure.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label (an algorithm, or a group named after one, picks its colour).
    pub label: String,
    /// `(x, centre, standard error)` points.
    pub points: Vec<(f64, f64, f64)>,
}

/// The axes of a panel.
#[derive(Clone, Copy, Debug)]
pub struct Axes<'a> {
    /// The x label.
    pub x: &'a str,
    /// The y label.
    pub y: &'a str,
    /// Whether x counts environment steps (ticks `200k`, `1M`).
    pub x_steps: bool,
    /// A fixed y range (a win rate's `0..1`), else fitted to the data. Curves are cut
    /// where they leave it, and a test beyond it is marked on the edge with its value.
    pub y_range: Option<(f64, f64)>,
    /// Where the x axis starts, when not at 0 (or the data's least x, if that is below
    /// 0).
    pub x_from: Option<f64>,
}

/// One panel of a grid: its title, axes and curves.
#[derive(Clone, Debug)]
pub struct Panel<'a> {
    /// The panel's title (`map 5m_vs_6m`); empty for none.
    pub name: String,
    /// Its axes.
    pub axes: Axes<'a>,
    /// Its curves (none: the cell stays blank, to keep a row's panels aligned).
    pub series: Vec<Series>,
}

pub(crate) type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

pub(crate) fn err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> String + '_ {
    move |e| format!("{}: {e}", path.display())
}

/// The colour of every label: its algorithm's when no two labels of different names
/// share an algorithm (grid points `qmix-ovi@beta=0.1` and `qmix-ovi@beta=0.3` do), else
/// one colour per label in order. A parenthesised note after the name (`qmix-ovi (1
/// seed)`) does not change the colour.
pub fn colours(labels: &[&str]) -> Vec<RGBColor> {
    let names: Vec<&str> = labels
        .iter()
        .map(|l| l.split(" (").next().unwrap_or(l))
        .collect();
    let algos: Vec<&str> = names.iter().map(|n| algorithm_of(n)).collect();
    let distinct =
        (0..algos.len()).all(|k| (0..k).all(|j| algos[j] != algos[k] || names[j] == names[k]));
    algos
        .iter()
        .enumerate()
        .map(|(k, a)| palette::colour(if distinct { a } else { "" }, k))
        .collect()
}

/// Draws `series` into one panel of an SVG at `path`, the legend to its right.
pub fn curves(path: &Path, title: &str, axes: Axes<'_>, series: &[Series]) -> Result<(), String> {
    let one = Panel {
        name: String::new(),
        axes,
        series: series.to_vec(),
    };
    panels(path, title, &[one], 1)
}

/// Draws a grid of panels (`columns` wide, filled row by row), sharing one legend of
/// every label on the right.
pub fn panels(
    path: &Path,
    title: &str,
    panels: &[Panel<'_>],
    columns: usize,
) -> Result<(), String> {
    let e = err(path);
    if panels
        .iter()
        .all(|p| p.series.iter().all(|s| s.points.is_empty()))
    {
        return Err(format!("{}: nothing to plot", path.display()));
    }
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns);
    let (w, h) = (
        (160 + 620 * columns as u32).max(1000),
        70 + 420 * rows as u32,
    );
    let root = SVGBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (head, body) = root.split_vertically(50);
    head.titled(title, ("sans-serif", 22)).map_err(|x| e(&x))?;
    let (plots, legend_area) = body.split_horizontally(w - 200);
    let mut labels: Vec<&str> = Vec::new();
    for p in panels {
        for s in &p.series {
            if !labels.contains(&s.label.as_str()) {
                labels.push(&s.label);
            }
        }
    }
    let palette = colours(&labels);
    let colour_of = |l: &str| palette[labels.iter().position(|x| *x == l).expect("label")];
    for (area, p) in plots.split_evenly((rows, columns)).iter().zip(panels) {
        panel(area, &p.name, p.axes, &p.series, &colour_of).map_err(|x| e(&x))?;
    }
    legend(&legend_area, &labels, &palette).map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

fn panel(
    area: &Area<'_>,
    name: &str,
    axes: Axes<'_>,
    series: &[Series],
    colour_of: &dyn Fn(&str) -> RGBColor,
) -> Result<(), String> {
    let pts = || {
        series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.1.is_finite())
    };
    let x0 = axes
        .x_from
        .unwrap_or_else(|| pts().map(|p| p.0).fold(f64::INFINITY, f64::min).min(0.0));
    let mut x1 = pts().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    let y0 = pts().map(|p| p.1 - p.2).fold(f64::INFINITY, f64::min);
    let y1 = pts().map(|p| p.1 + p.2).fold(f64::NEG_INFINITY, f64::max);
    if !x1.is_finite() {
        return Ok(());
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.06)
        .max(0.03 * y0.abs().max(y1.abs()))
        .max(0.05);
    let (y0, y1) = axes
        .y_range
        .map_or((y0 - pad, y1 + pad), |(a, b)| (a - 0.02, b + 0.02));
    let mut chart = ChartBuilder::on(area)
        .caption(name, ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    let x_fmt = |v: &f64| {
        if axes.x_steps {
            ticks::steps(*v)
        } else {
            ticks::number(*v)
        }
    };
    chart
        .configure_mesh()
        .x_desc(axes.x)
        .y_desc(axes.y)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&|v| ticks::number(*v))
        // A panel that starts past 0 labels its start (100k, 200k, … over 100k–1M);
        // six labels there would begin at 200k and leave the left edge unnamed.
        .x_labels(if axes.x_from.is_some() { 10 } else { 6 })
        .light_line_style(BLACK.mix(0.04))
        .bold_line_style(BLACK.mix(0.1))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())?;
    for s in series {
        let c = colour_of(&s.label);
        let band: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|&(x, m, se)| (x, m + se))
            .chain(s.points.iter().rev().map(|&(x, m, se)| (x, m - se)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                clip::polygon(&band, y0, y1),
                c.mix(0.18).filled(),
            )))
            .map_err(|e| e.to_string())?;
        let line: Vec<(f64, f64)> = s.points.iter().map(|&(x, m, _)| (x, m)).collect();
        for piece in clip::polyline(&line, y0, y1) {
            chart
                .draw_series(LineSeries::new(piece, c.stroke_width(2)))
                .map_err(|e| e.to_string())?;
        }
        // A test beyond a fixed range: a triangle on the edge, pointing out, and its value.
        for &(x, m) in line.iter().filter(|p| p.1 < y0 || p.1 > y1) {
            let (edge, size, dy) = if m < y0 { (y0, -7, -20) } else { (y1, 7, 8) };
            chart
                .draw_series(std::iter::once(TriangleMarker::new(
                    (x, edge),
                    size,
                    c.filled(),
                )))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((x, edge))
                        + Text::new(
                            ticks::number(m),
                            (12, dy),
                            ("sans-serif", 13).into_font().color(&c),
                        ),
                ))
                .map_err(|e| e.to_string())?;
        }
        if s.points.len() < 12 {
            chart
                .draw_series(
                    s.points
                        .iter()
                        .filter(|p| (y0..=y1).contains(&p.1))
                        .map(|&(x, m, _)| Circle::new((x, m), 3, c.filled())),
                )
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// One line per label: a coloured stroke and the label.
pub(crate) fn legend(area: &Area<'_>, labels: &[&str], colours: &[RGBColor]) -> Result<(), String> {
    for (k, (l, c)) in labels.iter().zip(colours).enumerate() {
        let y = 40 + 24 * k as i32;
        area.draw(&PathElement::new(vec![(10, y), (36, y)], c.stroke_width(3)))
            .map_err(|e| e.to_string())?;
        area.draw(&Text::new(
            l.to_string(),
            (44, y - 8),
            ("sans-serif", 15).into_font(),
        ))
        .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Median and standard error across seeds of curves logged at the same log points
/// (the k-th point of every seed; x is the mean `t_env` of the k-th points).
pub fn aggregate(curves: &[Vec<(f64, f64)>]) -> Vec<(f64, f64, f64)> {
    use ovi_algo::experiment::{mean, median, std_error};
    let len = curves.iter().map(Vec::len).min().unwrap_or(0);
    (0..len)
        .map(|k| {
            let xs: Vec<f64> = curves.iter().map(|c| c[k].0).collect();
            let ys: Vec<f64> = curves.iter().map(|c| c[k].1).collect();
            (mean(&xs), median(&ys), std_error(&ys))
        })
        .collect()
}

//! Charts: stress-strain curves, histograms, lines, scatter and the reach chart.

use super::{legend, plot_err};
use crate::error::Result;
use crate::io::write_atomic;
use plotters::prelude::*;
use std::path::Path;

/// A bar histogram: `counts[k]` over bins of width `width` starting at `start`.
pub fn histogram_svg(
    path: &Path,
    title: &str,
    x_desc: &str,
    start: f64,
    width: f64,
    counts: &[usize],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let ymax = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.05;
        let end = start + width * counts.len() as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(start..end, 0.0..ymax)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("count")
            .draw()
            .map_err(|e| plot_err(path, e))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &c)| {
                let a = start + width * k as f64;
                Rectangle::new(
                    [(a, 0.0), (a + width, c as f64)],
                    RGBColor(60, 110, 190).filled(),
                )
            }))
            .map_err(|e| plot_err(path, e))?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, svg.as_bytes())
}

/// Stress-strain curves: stress in MPa against the platen strain in %, one line per
/// curve (the first drawn strongest), the broken-bond fraction (%) of the first curve on
/// a second axis, and the initial modulus `e_pa` (Pa, read on the gauge section) as a
/// dashed line from the origin, drawn with the slope it has on the platen strain.
pub fn curve_svg(
    path: &Path,
    title: &str,
    curves: &[(String, &crate::loading::Curve)],
    e_pa: Option<f64>,
    target: Option<(f64, f64)>,
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let xmax = curves
            .iter()
            .flat_map(|(_, c)| c.points.iter().map(|p| p.strain * 100.0))
            .fold(0.0f64, f64::max)
            .max(1e-6);
        let ymax = curves
            .iter()
            .flat_map(|(_, c)| c.points.iter().map(|p| p.stress_pa / 1e6))
            .fold(0.0f64, f64::max)
            .max(target.map_or(0.0, |t| t.1 / 1e6))
            .max(1e-9)
            * 1.1;
        let dmax = curves
            .first()
            .map(|(_, c)| {
                c.points
                    .iter()
                    .map(|p| p.broken_fraction * 100.0)
                    .fold(0.0f64, f64::max)
            })
            .unwrap_or(0.0)
            .max(1e-3)
            * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .right_y_label_area_size(70)
            .build_cartesian_2d(0.0..xmax, 0.0..ymax)
            .map_err(|e| plot_err(path, e))?
            .set_secondary_coord(0.0..xmax, 0.0..dmax);
        chart
            .configure_mesh()
            .x_desc("strain (%)")
            .y_desc("stress (MPa)")
            .draw()
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_secondary_axes()
            .y_desc("broken bonds (%)")
            .draw()
            .map_err(|e| plot_err(path, e))?;
        for (k, (label, c)) in curves.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            let style = if k == 0 {
                colour.stroke_width(2)
            } else {
                colour.mix(0.5).stroke_width(1)
            };
            chart
                .draw_series(LineSeries::new(
                    c.points
                        .iter()
                        .map(|p| (p.strain * 100.0, p.stress_pa / 1e6)),
                    style,
                ))
                .map_err(|e| plot_err(path, e))?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        if let Some((_, c)) = curves.first() {
            let grey = RGBColor(120, 120, 120);
            chart
                .draw_secondary_series(LineSeries::new(
                    c.points
                        .iter()
                        .map(|p| (p.strain * 100.0, p.broken_fraction * 100.0)),
                    grey.stroke_width(1),
                ))
                .map_err(|e| plot_err(path, e))?
                .label("broken bonds (%), right axis")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(1))
                });
        }
        // The strain axis is the platen strain; a modulus read on the gauge section is
        // drawn with the slope it has on that axis (the curves' mean ratio of the platen
        // modulus to the gauge modulus).
        let ratios: Vec<f64> = curves
            .iter()
            .map(|(_, c)| c.probe_modulus_pa / c.probe_gauge_modulus_pa)
            .filter(|r| r.is_finite() && *r > 0.0)
            .collect();
        let on_axis = if ratios.is_empty() {
            1.0
        } else {
            ratios.iter().sum::<f64>() / ratios.len() as f64
        };
        if let Some(e_gauge) = e_pa {
            // The initial modulus up to the peak stress.
            let e = e_gauge * on_axis;
            let x_end = (ymax / 1.1) / (e / 1e6) * 100.0;
            let pts: Vec<(f64, f64)> = (0..=20)
                .map(|k| k as f64 / 20.0 * x_end.min(xmax))
                .map(|x| (x, e / 1e6 * x / 100.0))
                .collect();
            chart
                .draw_series(
                    pts.chunks(2)
                        .map(|w| PathElement::new(w.to_vec(), BLACK.stroke_width(1))),
                )
                .map_err(|e| plot_err(path, e))?
                .label(format!(
                    "initial modulus E = {:.1} GPa (gauge section; {:.1} GPa on the platen strain)",
                    e_gauge / 1e9,
                    e / 1e9
                ))
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1))
                });
        }
        if let Some((te_gauge, ts)) = target {
            // The material's target: its modulus as a slope up to its strength (on the
            // platen strain, like the measured one), and the strength as a horizontal line.
            let red = RGBColor(200, 30, 30);
            let te = te_gauge * on_axis;
            let x_end = (ts / te * 100.0).min(xmax);
            chart
                .draw_series(LineSeries::new(
                    [(0.0, 0.0), (x_end, te / 1e6 * x_end / 100.0)],
                    red.stroke_width(2),
                ))
                .map_err(|e| plot_err(path, e))?
                .label(format!("target E = {:.0} GPa", te_gauge / 1e9))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(2))
                });
            let dashes: Vec<(f64, f64)> = (0..=40)
                .map(|k| (k as f64 / 40.0 * xmax, ts / 1e6))
                .collect();
            chart
                .draw_series(
                    dashes
                        .chunks(2)
                        .map(|w| PathElement::new(w.to_vec(), red.stroke_width(2))),
                )
                .map_err(|e| plot_err(path, e))?
                .label(format!("target strength = {:.0} MPa", ts / 1e6))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 8, y)], red.stroke_width(2))
                });
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, path)?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, svg.as_bytes())
}

/// Error against cost on log-log axes: one marked line per series of (seconds, error).
pub fn pareto_svg(
    path: &Path,
    title: &str,
    x_desc: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let all: Vec<(f64, f64)> = series.iter().flat_map(|(_, p)| p.iter().copied()).collect();
        let (x0, x1) = all.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
        let (y0, y1) = all.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (x0 * 0.8..x1 * 1.25).log_scale(),
                (y0 * 0.5..y1 * 2.0).log_scale(),
            )
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("worst relative error")
            .draw()
            .map_err(|e| plot_err(path, e))?;
        for (k, (label, pts)) in series.iter().enumerate() {
            let c = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(|e| plot_err(path, e))?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(|e| plot_err(path, e))?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, path)?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, svg.as_bytes())
}

/// Stress-strain lines (stress in MPa against strain in %), one per series of
/// (strain, stress in Pa).
pub fn lines_svg(path: &Path, title: &str, series: &[(String, Vec<(f64, f64)>)]) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let xmax = series
            .iter()
            .flat_map(|(_, p)| p.iter().map(|q| q.0 * 100.0))
            .fold(1e-6, f64::max);
        let ymax = series
            .iter()
            .flat_map(|(_, p)| p.iter().map(|q| q.1 / 1e6))
            .fold(1e-9, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..xmax, 0.0..ymax)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("strain (%)")
            .y_desc("stress (MPa)")
            .draw()
            .map_err(|e| plot_err(path, e))?;
        for (k, (label, pts)) in series.iter().enumerate() {
            let c = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|q| (q.0 * 100.0, q.1 / 1e6)),
                    c.stroke_width(2),
                ))
                .map_err(|e| plot_err(path, e))?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, path)?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, svg.as_bytes())
}

/// The reachable region: model points (label, σt/E, σc/E) as dots with their labels, and
/// the targets (name, σt/E, σc/E) as crosses, on log-log axes.
pub fn reach_svg(
    path: &Path,
    points: &[(String, f64, f64)],
    targets: &[(String, f64, f64)],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let all: Vec<(f64, f64)> = points
            .iter()
            .map(|p| (p.1, p.2))
            .chain(targets.iter().map(|t| (t.1, t.2)))
            .collect();
        let (x0, x1) = all.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
        let (y0, y1) = all.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Reachable region (2D, relaxed packings): strengths over the compressive modulus",
                ("sans-serif", 16),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (x0 * 0.7..x1 * 1.5).log_scale(),
                (y0 * 0.7..y1 * 1.5).log_scale(),
            )
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("σt / E_c")
            .y_desc("σc / E_c")
            .draw()
            .map_err(|e| plot_err(path, e))?;
        let blue = RGBColor(40, 90, 190);
        chart
            .draw_series(
                points
                    .iter()
                    .map(|p| Circle::new((p.1, p.2), 4, blue.filled())),
            )
            .map_err(|e| plot_err(path, e))?
            .label("model (Θ, α/β, γ)")
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, blue.filled()));
        chart
            .draw_series(
                points
                    .iter()
                    .map(|p| Text::new(p.0.clone(), (p.1, p.2), ("sans-serif", 10))),
            )
            .map_err(|e| plot_err(path, e))?;
        let red = RGBColor(200, 30, 30);
        chart
            .draw_series(
                targets
                    .iter()
                    .map(|t| Cross::new((t.1, t.2), 7, red.stroke_width(3))),
            )
            .map_err(|e| plot_err(path, e))?
            .label("targets (materials/*.json)")
            .legend(move |(x, y)| Cross::new((x + 10, y), 5, red.stroke_width(2)));
        chart
            .draw_series(targets.iter().map(|t| {
                Text::new(
                    t.0.clone(),
                    (t.1 * 1.05, t.2),
                    ("sans-serif", 14).into_font().color(&red),
                )
            }))
            .map_err(|e| plot_err(path, e))?;
        legend(&mut chart, SeriesLabelPosition::UpperLeft, path)?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, svg.as_bytes())
}

/// Plain x-y lines with the given axis labels (no unit scaling).
pub fn xy_svg(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let pts = series.iter().flat_map(|(_, p)| p.iter());
        let (mut xa, mut xb, mut ya, mut yb) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64, 0.0f64);
        for &(x, y) in pts {
            xa = xa.min(x);
            xb = xb.max(x);
            ya = ya.min(y);
            yb = yb.max(y);
        }
        if xa.partial_cmp(&xb) != Some(std::cmp::Ordering::Less) {
            xa = 0.0;
            xb = 1.0;
        }
        if ya.partial_cmp(&yb) != Some(std::cmp::Ordering::Less) {
            yb = ya + 1.0;
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(xa..xb, ya..yb * 1.05)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .draw()
            .map_err(|e| plot_err(path, e))?;
        for (k, (label, p)) in series.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(p.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| plot_err(path, e))?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft, path)?;
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, svg.as_bytes())
}

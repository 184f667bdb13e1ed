//! SVG figures (plotters' SVG backend: real `<text>` elements, no font library needed).
//! Every figure is rendered to memory and written atomically.

use crate::dim::Vector;
use crate::error::{DemError, Result};
use crate::io::write_atomic;
use plotters::prelude::*;
use std::path::Path;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> DemError {
    DemError::Parse {
        path: path.display().to_string(),
        message: format!("plotting failed: {e}"),
    }
}

/// Draws the series legend of `chart` at `pos`, on a white box with a black border.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
    path: &Path,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(pos)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(|e| plot_err(path, e))
}

/// Colour of coordination number `z` (paper Fig. 3b: blue 0, green 2, yellow 4, then
/// orange and red for 6 and 8 or more).
pub fn coordination_colour(z: usize) -> RGBColor {
    const STOPS: [(u8, u8, u8); 6] = [
        (40, 60, 200),  // 0: blue
        (40, 150, 220), // 1
        (40, 170, 70),  // 2: green
        (150, 200, 40), // 3
        (240, 210, 30), // 4: yellow
        (245, 140, 30), // 5
    ];
    match z {
        0..=5 => {
            let (r, g, b) = STOPS[z];
            RGBColor(r, g, b)
        }
        6 | 7 => RGBColor(230, 80, 30),
        _ => RGBColor(190, 20, 30),
    }
}

/// Draws particles (x-y projection in 3D) as discs of radius `r0` (m), particle i in
/// `colour(i)`, with a legend of coloured dots in the right margin (an optional header
/// line first). Axes in mm. The one disc plot that `particles_svg` and `field_svg` share.
fn discs_svg<const D: usize>(
    path: &Path,
    title: &str,
    x: &[Vector<D>],
    r0: f64,
    colour: impl Fn(usize) -> RGBColor,
    header: Option<&str>,
    legend_items: &[(RGBColor, String)],
) -> Result<()> {
    let (mut lo, mut hi) = (
        Vector::<D>::repeat(f64::INFINITY),
        Vector::<D>::repeat(f64::NEG_INFINITY),
    );
    for p in x {
        for k in 0..D {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let (w, h) = (
        (hi[0] - lo[0] + 2.0 * r0) * 1e3,
        (hi[1] - lo[1] + 2.0 * r0) * 1e3,
    );
    let px_w = 800u32;
    let px_h = ((px_w as f64) * h / w).clamp(200.0, 1600.0) as u32 + 60;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (px_w + 140, px_h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let (x0, x1) = ((lo[0] - r0) * 1e3, (hi[0] + r0) * 1e3);
        let (y0, y1) = ((lo[1] - r0) * 1e3, (hi[1] + r0) * 1e3);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .margin_right(150)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (mm)")
            .y_desc("y (mm)")
            .draw()
            .map_err(|e| plot_err(path, e))?;
        let plot_w = chart.plotting_area().dim_in_pixel().0 as f64;
        let radius_px = ((r0 * 1e3) / (x1 - x0) * plot_w).max(0.5);
        chart
            .draw_series(x.iter().enumerate().map(|(i, p)| {
                Circle::new(
                    (p[0] * 1e3, p[1] * 1e3),
                    radius_px,
                    colour(i).mix(0.85).filled(),
                )
            }))
            .map_err(|e| plot_err(path, e))?;
        // Legend in the right margin, outside the particles.
        let lx = px_w as i32 + 10;
        let mut y = 20;
        if let Some(hd) = header {
            root.draw(&Text::new(hd.to_string(), (lx, y - 7), ("sans-serif", 14)))
                .map_err(|e| plot_err(path, e))?;
            y += 24;
        }
        for (c, label) in legend_items {
            root.draw(&Circle::new((lx + 6, y), 6, c.filled()))
                .map_err(|e| plot_err(path, e))?;
            root.draw(&Text::new(
                label.clone(),
                (lx + 18, y - 7),
                ("sans-serif", 13),
            ))
            .map_err(|e| plot_err(path, e))?;
            y += 22;
        }
        root.present().map_err(|e| plot_err(path, e))?;
    }
    write_atomic(path, svg.as_bytes())
}

/// Draws particles (x-y projection in 3D) as discs of radius `r0` (m), coloured by their
/// bond count `z`, with a legend of coordination numbers. Axes in mm.
pub fn particles_svg<const D: usize>(
    path: &Path,
    title: &str,
    x: &[Vector<D>],
    r0: f64,
    z: &[usize],
) -> Result<()> {
    let zmax = z.iter().copied().max().unwrap_or(0).min(9);
    let items: Vec<(RGBColor, String)> = (0..=zmax)
        .map(|zz| {
            (
                coordination_colour(zz),
                format!("z = {zz}{}", if zz == 9 { "+" } else { "" }),
            )
        })
        .collect();
    discs_svg(
        path,
        title,
        x,
        r0,
        |i| coordination_colour(z[i]),
        None,
        &items,
    )
}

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

/// A colour ramp for a value in [0, 1]: blue, green, yellow, red.
pub fn ramp_colour(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 4] = [
        (40.0, 60.0, 200.0),
        (40.0, 170.0, 70.0),
        (240.0, 210.0, 30.0),
        (210.0, 30.0, 30.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * 3.0;
    let k = (t.floor() as usize).min(2);
    let f = t - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |p: f64, q: f64| (p + (q - p) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Particles (2D, or the x-y projection in 3D) coloured by a scalar per particle on a
/// ramp from 0 to `vmax`, with a colour bar labelled `label` (in the scalar's units).
pub fn field_svg<const D: usize>(
    path: &Path,
    title: &str,
    x: &[Vector<D>],
    r0: f64,
    values: &[f64],
    vmax: f64,
    label: &str,
) -> Result<()> {
    let vmax = if vmax > 0.0 && vmax.is_finite() {
        vmax
    } else {
        1.0
    };
    let items: Vec<(RGBColor, String)> = (0..=5)
        .rev()
        .map(|k| {
            let t = k as f64 / 5.0;
            (ramp_colour(t), format!("{:.3e}", t * vmax))
        })
        .collect();
    discs_svg(
        path,
        title,
        x,
        r0,
        |i| ramp_colour(values[i] / vmax),
        Some(label),
        &items,
    )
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

/// Particles (2D, or the x-y projection in 3D) as a PNG image of `width` pixels,
/// coloured by a scalar per particle on the ramp from 0 to `vmax`, with a colour bar on
/// the right (no text: the scale goes in the caller's log or file name). Discs are
/// rasterised directly, so 10⁵ particles make an image of a few hundred kB where an SVG
/// would take 10 MB.
pub fn field_png<const D: usize>(
    path: &Path,
    x: &[Vector<D>],
    r0: f64,
    values: &[f64],
    vmax: f64,
    width: u32,
) -> Result<()> {
    let vmax = if vmax > 0.0 && vmax.is_finite() {
        vmax
    } else {
        1.0
    };
    let order: Vec<usize> = (0..x.len()).collect();
    discs_png(
        path,
        x,
        r0,
        [0, 1],
        &order,
        |i| ramp_colour(values[i] / vmax),
        width,
        true,
    )
}

/// The view of a 3D scene seen from the side of an impact along `dir`: the horizontal
/// axis (the one least aligned with `dir`), the vertical axis (the one most aligned) and
/// the depth axis (the third), so the impact runs up or down the image.
pub fn side_view(dir: &[f64]) -> [usize; 3] {
    let d = dir.len();
    if d < 3 {
        return [0, 1, 2];
    }
    let mut axes: Vec<usize> = (0..3).collect();
    axes.sort_by(|&a, &b| dir[a].abs().total_cmp(&dir[b].abs()));
    // Least aligned horizontal, most aligned vertical, the middle one is the depth.
    [axes[0], axes[2], axes[1]]
}

/// Colour of body `b` in [`bodies_png`]: the target grey, the impactor red (the paper's
/// Fig. 7), further bodies blue.
pub fn body_colour(b: u8) -> RGBColor {
    match b {
        0 => RGBColor(150, 150, 150),
        1 => RGBColor(210, 30, 30),
        _ => RGBColor(40, 90, 200),
    }
}

/// A side view of 3D particles (or the x-y plane of 2D ones) coloured by body (see
/// [`body_colour`]): axes `view` = [horizontal, vertical, depth] (from [`side_view`]);
/// the nearer particles (smaller depth coordinate) are drawn over the farther ones and
/// shaded lighter, so the cloud's shape reads as in a photograph.
pub fn bodies_png<const D: usize>(
    path: &Path,
    x: &[Vector<D>],
    r0: f64,
    body: &[u8],
    view: [usize; 3],
    width: u32,
) -> Result<()> {
    let depth = |i: usize| if D > 2 { x[i][view[2]] } else { 0.0 };
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| depth(b).total_cmp(&depth(a)));
    let (dlo, dhi) = order
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &i| {
            (a.min(depth(i)), b.max(depth(i)))
        });
    let span = (dhi - dlo).max(1e-30);
    discs_png(
        path,
        x,
        r0,
        [view[0], view[1]],
        &order,
        |i| {
            let c = body_colour(body[i]);
            // Nearer is lighter: 0.55 at the back to 1.0 at the front.
            let t = 0.55 + 0.45 * (dhi - depth(i)) / span;
            RGBColor(
                (c.0 as f64 * t) as u8,
                (c.1 as f64 * t) as u8,
                (c.2 as f64 * t) as u8,
            )
        },
        width,
        false,
    )
}

/// Rasterises discs of radius `r0` (m) at the particles' coordinates on `axes`
/// (horizontal, vertical), drawn in `order` (later over earlier), into a PNG of `width`
/// pixels plus an optional colour bar of the ramp on the right.
#[allow(clippy::too_many_arguments)]
fn discs_png<const D: usize>(
    path: &Path,
    x: &[Vector<D>],
    r0: f64,
    axes: [usize; 2],
    order: &[usize],
    colour: impl Fn(usize) -> RGBColor,
    width: u32,
    colour_bar: bool,
) -> Result<()> {
    let [ha, va] = axes;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in x {
        for (k, a) in [ha, va].into_iter().enumerate() {
            lo[k] = lo[k].min(p[a] - r0);
            hi[k] = hi[k].max(p[a] + r0);
        }
    }
    let w_m = (hi[0] - lo[0]).max(1e-30);
    let h_m = (hi[1] - lo[1]).max(1e-30);
    let bar = if colour_bar { 24u32 } else { 0 };
    let plot_w = width.max(16);
    let plot_h = ((plot_w as f64 * h_m / w_m).round() as u32).clamp(16, 4 * plot_w);
    let (iw, ih) = (plot_w + if colour_bar { bar + 8 } else { 0 }, plot_h);
    let mut img = vec![255u8; (iw * ih * 3) as usize];
    let scale = (plot_w as f64 / w_m).min(plot_h as f64 / h_m);
    let rad = (r0 * scale).max(0.5);
    let mut put = |px: i64, py: i64, c: RGBColor| {
        if px >= 0 && py >= 0 && (px as u32) < iw && (py as u32) < ih {
            let o = ((py as u32 * iw + px as u32) * 3) as usize;
            img[o] = c.0;
            img[o + 1] = c.1;
            img[o + 2] = c.2;
        }
    };
    for &i in order {
        let p = &x[i];
        let c = colour(i);
        let cx = (p[ha] - lo[0]) * scale;
        let cy = (hi[1] - p[va]) * scale;
        let r = rad.ceil() as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let (fx, fy) = (dx as f64, dy as f64);
                if fx * fx + fy * fy <= rad * rad {
                    put(cx as i64 + dx, cy as i64 + dy, c);
                }
            }
        }
    }
    if colour_bar {
        for py in 0..ih {
            let c = ramp_colour(1.0 - py as f64 / (ih.max(2) - 1) as f64);
            for px in plot_w + 8..iw {
                put(px as i64, py as i64, c);
            }
        }
    }
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, iw, ih);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| DemError::Parse {
            path: path.display().to_string(),
            message: format!("cannot encode the PNG: {e}"),
        };
        let mut wr = enc.write_header().map_err(err)?;
        wr.write_image_data(&img).map_err(err)?;
    }
    write_atomic(path, &bytes)
}

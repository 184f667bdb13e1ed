//! Pictures of particles: discs coloured by a per-particle value, in SVG or PNG.

use super::plot_err;
use super::{body_colour, coordination_colour, ramp_colour};
use crate::dim::Vector;
use crate::error::{DemError, Result};
use crate::io::write_atomic;
use plotters::prelude::*;
use std::path::Path;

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

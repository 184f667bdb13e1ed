//! Figures: SVG through plotters' SVG backend (real `<text>` elements, no font library
//! needed), and PNG for particle pictures too large for SVG. Every figure is rendered to
//! memory and written atomically. [`charts`] holds the line and scatter charts,
//! [`particles`] the pictures of particles; this module their shared pieces.

mod charts;
mod particles;

pub use charts::*;
pub use particles::*;

use crate::error::{DemError, Result};
use plotters::prelude::*;
use std::path::Path;

pub(crate) fn plot_err(path: &Path, e: impl std::fmt::Display) -> DemError {
    DemError::Parse {
        path: path.display().to_string(),
        message: format!("plotting failed: {e}"),
    }
}

/// Draws the series legend of `chart` at `pos`, on a white box with a black border.
pub(crate) fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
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

/// Colour of body `b` in [`bodies_png`]: the target grey, the impactor red (the paper's
/// Fig. 7), further bodies blue.
pub fn body_colour(b: u8) -> RGBColor {
    match b {
        0 => RGBColor(150, 150, 150),
        1 => RGBColor(210, 30, 30),
        _ => RGBColor(40, 90, 200),
    }
}

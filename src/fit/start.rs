//! Stage 1: the region a fit searches and its start point, from the bundled chart at no
//! simulation cost (2D, and 3D bidisperse), from a small simulated grid (a 3D protocol
//! without a chart), or from the measured slopes of model options.

use super::chart::{self, ChartPoint};
use super::evaluator::Evaluator;
use super::history::History;
use super::objective::Scaled;
use super::search::Progress;
use super::shape::{Bounds, Free, ShapeParams};
use super::{FitOptions, OPTIONS_ALPHA_OVER_BETA, OPTIONS_THETA, options_slopes};
use crate::error::{DemError, Result};
use crate::model::ModelOptions;
use crate::packing::Protocol;
use std::sync::Mutex;

/// What a fit may move, and within which bounds.
pub(super) struct Region {
    /// The bundled chart's points (None: a fit of options, or a 3D protocol without a
    /// chart).
    pub(super) chart: Option<Vec<ChartPoint>>,
    /// A fit of model options: ε_t and γ at a fixed packing and α/β.
    pub(super) options_fit: bool,
    /// The search's bounds.
    pub(super) bounds: Bounds,
    /// The parameters the simplex moves.
    pub(super) free: Free,
}

/// The Θ values of the simulated 3D start grid of a protocol.
fn grid_3d_thetas(protocol: Protocol) -> [f64; 3] {
    match protocol {
        Protocol::Bidisperse { .. } => [1.0, 1.2, 1.5],
        _ => [0.75, 0.8, 0.85],
    }
}

/// The Θ bounds of the 3D search of a protocol.
pub fn grid_3d_bounds(protocol: Protocol) -> [f64; 2] {
    match protocol {
        Protocol::Bidisperse { .. } => [0.9, 2.0],
        _ => [0.72, 0.9],
    }
}

/// The region of a fit: checks the protocol and the model, reads the bundled chart
/// where there is one, and sets the bounds and the free parameters.
pub(super) fn region<const D: usize>(opt: &FitOptions) -> Result<Region> {
    opt.protocol.validate()?;
    opt.model.validate_named(ModelOptions::FLAGS)?;
    // A fit of model options moves ε_t and γ on the bidisperse packing.
    let options_fit = !opt.model.is_paper();
    if options_fit {
        if opt.model.tensile_strain().is_none() {
            return Err(DemError::invalid(
                "--model",
                "options under Eq. 3",
                "the paper's model, or model options with a bond strain (--model extended, or --tensile-strain): the fit of options moves ε_t and γ",
            ));
        }
        if !matches!(opt.protocol, Protocol::Bidisperse { .. }) {
            return Err(DemError::invalid(
                "--packing",
                opt.protocol.name(),
                "bidisperse for a fit of model options (their start was measured there)",
            ));
        }
    }
    // 2D fits of the paper's model need a bundled chart; a 3D fit without one starts
    // from a simulated grid; a fit of options starts from the measured slopes.
    let chart = if options_fit {
        None
    } else {
        match chart::bundled(D, opt.protocol) {
            Ok((text, name)) => Some(chart::parse(text, name)?),
            Err(e) if D == 2 => return Err(e),
            Err(_) => None,
        }
    };
    let ln_strain = [(1e-5f64).ln(), (0.1f64).ln()];
    let bounds = match &chart {
        _ if options_fit => Bounds {
            theta: [OPTIONS_THETA; 2],
            ln_ratio: [OPTIONS_ALPHA_OVER_BETA.ln(); 2],
            gamma: [0.5, 0.9995],
            ln_strain,
        },
        Some(pts) => Bounds {
            theta: [
                pts.iter().map(|p| p.theta).fold(f64::INFINITY, f64::min),
                pts.iter().map(|p| p.theta).fold(0.0, f64::max),
            ],
            ln_ratio: [(1e-3f64).ln(), (1e3f64).ln()],
            gamma: [0.5, 0.995],
            ln_strain,
        },
        None => Bounds {
            theta: grid_3d_bounds(opt.protocol),
            ln_ratio: [(1e-3f64).ln(), (1e3f64).ln()],
            gamma: [0.5, 0.995],
            ln_strain,
        },
    };
    let free = if options_fit {
        Free {
            theta: false,
            ratio: false,
            gamma: true,
            strain: true,
        }
    } else {
        Free {
            theta: !(opt.fix_theta && chart.is_some()),
            ratio: true,
            gamma: opt.fit_gamma,
            strain: false,
        }
    };
    Ok(Region {
        chart,
        options_fit,
        bounds,
        free,
    })
}

/// The start point of the search in `region`. A chart's point or a grid's points go to
/// the history.
pub(super) fn start<const D: usize>(
    region: &Region,
    opt: &FitOptions,
    targets: &[f64; 4],
    evaluator: &Evaluator<D>,
    history: &Mutex<History>,
    progress: &Progress,
) -> Result<ShapeParams> {
    let m = &opt.material;
    let record = |stage: &str, shape: ShapeParams, s: Option<Scaled>| -> Result<()> {
        let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
        h.push(evaluator.row(stage, 0, shape, s));
        h.write()
    };
    match &region.chart {
        _ if region.options_fit => {
            // σt/E ≈ 0.70 ε_t and σc/E ≈ 0.73 (1 − γ) at the options' packing in 2D,
            // 0.84 and 0.76 in 3D.
            let p = &m.properties;
            let e = p.youngs_modulus.value;
            let (strain_slope, gamma_slope) = options_slopes(D);
            let shape = ShapeParams {
                theta: OPTIONS_THETA,
                alpha_over_beta: OPTIONS_ALPHA_OVER_BETA,
                gamma: 1.0 - p.compressive_strength.value / e / gamma_slope,
                tensile_strain: Some(p.tensile_strength.value / e / strain_slope),
            };
            if region.bounds.excess(&shape) > 0.0 {
                return Err(DemError::invalid(
                    "the material's targets",
                    format!(
                        "σt/E = {:.3e}, σc/E = {:.3e}",
                        p.tensile_strength.value / e,
                        p.compressive_strength.value / e
                    ),
                    "ratios that put the options' start (ε_t, γ) inside 10⁻⁵ ≤ ε_t ≤ 0.1 and 0.5 ≤ γ ≤ 0.9995",
                ));
            }
            Ok(shape)
        }
        Some(pts) => {
            let (p, s) = chart::best(pts, targets, &opt.weights)
                .ok_or_else(|| DemError::Numerical("no charted point can be scored".into()))?;
            let shape = ShapeParams {
                theta: p.theta,
                alpha_over_beta: p.alpha_over_beta,
                gamma: p.gamma,
                tensile_strain: None,
            };
            record("chart", shape, Some(s))?;
            Ok(shape)
        }
        None => {
            // No bundled chart for this protocol: a small simulated grid.
            let mut best: Option<(ShapeParams, Scaled)> = None;
            for theta in grid_3d_thetas(opt.protocol) {
                for ratio in [0.1, 1.0, 10.0] {
                    let shape = ShapeParams {
                        theta,
                        alpha_over_beta: ratio,
                        gamma: 0.9,
                        tensile_strain: None,
                    };
                    let s = evaluator.score(shape)?;
                    record("grid", shape, s)?;
                    if let Some(s) = s
                        && best.is_none_or(|b| s.cost < b.1.cost)
                    {
                        best = Some((shape, s));
                    }
                    progress.update(evaluator, best.map_or(f64::INFINITY, |b| b.1.cost));
                }
            }
            Ok(best
                .ok_or_else(|| {
                    DemError::Packing("no grid point of the 3D start grid is a rigid solid".into())
                })?
                .0)
        }
    }
}

//! Stage 1b of a fit of the extended model: the angle stiffness κ from the target
//! Poisson's ratio.
//!
//! At small strain the extended model is a network of central springs (the repulsion
//! starts below λ·d0) and three-body angle springs, so its Poisson's ratio depends on the
//! packing and on κ alone: β scales every stiffness (the angle springs' K = κβR0³ too),
//! and α, γ and ε_t act only beyond the elastic range. κ is therefore fitted first, on
//! the elastic probes of the fit's own packings (one relaxation per realisation at a
//! strain of 10⁻⁶, no increment), and the simplex then moves ε_t and γ at that κ. ν falls
//! with κ (measured at Θ = 1.2 in 2D: 0.40 at κ = 0, 0.235 at 0.1, −0.07 at 0.5); the root
//! is bracketed in [0, [`KAPPA_MAX`]] and found by the Illinois variant of regula falsi.

use super::evaluator::Evaluator;
use super::shape::ShapeParams;
use crate::error::{DemError, Result};

/// The largest κ the stage tries: ν is about −0.07 there in 2D (auxetic), below every
/// engineering solid's.
pub const KAPPA_MAX: f64 = 0.5;

/// The stage stops once the mean ν of the probes is within this fraction of the target.
pub const NU_REL_TOLERANCE: f64 = 0.01;

/// The most probe rounds (each: one relaxation per realisation) the stage runs.
pub const MAX_ROUNDS: usize = 24;

/// What the stage found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KappaFit {
    /// The fitted angle stiffness κ (dimensionless).
    pub kappa: f64,
    /// The mean Poisson's ratio of the probes at κ.
    pub poissons_ratio: f64,
    /// The target.
    pub target: f64,
    /// Probe rounds run.
    pub rounds: usize,
    /// Whether the target lies within what κ ∈ [0, KAPPA_MAX] reaches (false: κ is the
    /// nearest end).
    pub reached: bool,
}

/// κ such that the mean elastic-probe ν of `shape` on the evaluator's realisations is the
/// target `nu` (the nearest end of [0, [`KAPPA_MAX`]] where it is out of reach), starting
/// from `kappa0`.
pub(super) fn fit_kappa<const D: usize>(
    evaluator: &Evaluator<D>,
    shape: ShapeParams,
    nu: f64,
    kappa0: f64,
) -> Result<KappaFit> {
    let rounds = std::cell::Cell::new(0usize);
    let f = |k: f64| -> Result<f64> {
        rounds.set(rounds.get() + 1);
        let v = evaluator.probe_poissons_ratio(shape, k)?;
        if !v.is_finite() {
            return Err(DemError::Numerical(format!(
                "the elastic probes gave a Poisson's ratio of {v} at κ = {k}"
            )));
        }
        Ok(v - nu)
    };
    let tol = NU_REL_TOLERANCE * nu.abs().max(0.01);
    let done = |k: f64, fk: f64, rounds: usize, reached: bool| KappaFit {
        kappa: k,
        poissons_ratio: fk + nu,
        target: nu,
        rounds,
        reached,
    };
    // Bracket: ν falls with κ, so f > 0 means κ is too small.
    let mut a = kappa0.clamp(0.0, KAPPA_MAX);
    let mut fa = f(a)?;
    if fa.abs() <= tol {
        return Ok(done(a, fa, rounds.get(), true));
    }
    let (mut b, mut fb);
    loop {
        b = if fa > 0.0 {
            (2.0 * a).clamp(0.05, KAPPA_MAX)
        } else {
            0.5 * a
        };
        if b < 0.01 {
            b = 0.0;
        }
        fb = f(b)?;
        if fb.abs() <= tol {
            return Ok(done(b, fb, rounds.get(), true));
        }
        if fa.signum() != fb.signum() {
            break;
        }
        if b == KAPPA_MAX || b == 0.0 {
            // Out of reach: the nearest end.
            return Ok(done(b, fb, rounds.get(), false));
        }
        (a, fa) = (b, fb);
    }
    // Illinois regula falsi on [a, b].
    let mut side = 0i8;
    while rounds.get() < MAX_ROUNDS {
        let c = (a * fb - b * fa) / (fb - fa);
        let fc = f(c)?;
        if fc.abs() <= tol {
            return Ok(done(c, fc, rounds.get(), true));
        }
        if fc.signum() == fb.signum() {
            (b, fb) = (c, fc);
            if side == -1 {
                fa *= 0.5;
            }
            side = -1;
        } else {
            (a, fa) = (c, fc);
            if side == 1 {
                fb *= 0.5;
            }
            side = 1;
        }
    }
    Err(DemError::Numerical(format!(
        "the angle stiffness κ did not reach the target Poisson's ratio {nu} within \
         {MAX_ROUNDS} probe rounds (bracket κ ∈ [{:.4}, {:.4}])",
        a.min(b),
        a.max(b)
    )))
}

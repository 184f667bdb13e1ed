//! Stage 3: the best shape rerun at the card's own α and β, so that the card's
//! predictions are exactly what `dem-fit curve --card` computes for the same seeds and N.

use super::evaluator::{Evaluation, Evaluator};
use super::history::History;
use super::objective::{Scaled, Weights};
use super::search::Found;
use crate::error::{DemError, Result};
use crate::loading;
use std::sync::Mutex;

/// The card's own predictions.
pub(super) struct Verified {
    /// The tests at the card's α and β.
    pub(super) evaluation: Evaluation,
    /// β (Pa).
    pub(super) beta: f64,
    /// α (Pa).
    pub(super) alpha: f64,
    /// Means of E_t, E_c, σt, σc (Pa) over the realisations.
    pub(super) mean: [f64; 4],
    /// Their sample standard deviations (Pa).
    pub(super) std: [f64; 4],
    /// mean/target − 1.
    pub(super) rel: [f64; 4],
    /// Tension tests whose stress fell after its peak (a brittle failure); the others
    /// ended at the strain limit still rising, and their σt is the stress there.
    pub(super) tension_peaks: usize,
    /// Mean strain at the highest tensile stress.
    pub(super) tension_strain: f64,
}

/// Reruns `found.best` at its closed-form β and records the `verify` row.
pub(super) fn verify<const D: usize>(
    evaluator: &Evaluator<D>,
    found: &Found,
    targets: &[f64; 4],
    weights: &Weights,
    history: &Mutex<History>,
) -> Result<Verified> {
    let best = found.best;
    let beta = found.scaled.beta;
    let alpha = best.alpha_over_beta * beta;
    let ev = evaluator.evaluate(best, beta)?.ok_or_else(|| {
        DemError::Packing(format!("the fitted shape {best:?} is not a rigid solid"))
    })?;
    let (mean, std) = ev.mean_std();
    let rel: [f64; 4] = std::array::from_fn(|k| mean[k] / targets[k] - 1.0);
    let tension_peaks = ev
        .tension
        .iter()
        .filter(|c| loading::analyse(c).peak_reached)
        .count();
    let tension_strain = ev
        .tension
        .iter()
        .map(|c| loading::analyse(c).strain_at_peak)
        .sum::<f64>()
        / ev.tension.len().max(1) as f64;
    let final_scaled = Scaled {
        beta,
        cost: (0..4)
            .map(|k| weights.0[k] * (mean[k] / targets[k]).ln().powi(2))
            .sum::<f64>()
            / weights.0.iter().sum::<f64>(),
        rel_err: rel,
    };
    let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
    h.push(evaluator.row("verify", found.iterations, best, Some(final_scaled)));
    h.write()?;
    Ok(Verified {
        evaluation: ev,
        beta,
        alpha,
        mean,
        std,
        rel,
        tension_peaks,
        tension_strain,
    })
}

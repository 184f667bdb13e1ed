//! The card a fit writes: its parameters, the targets, the predictions with their
//! scatter, the checks and the record of the fit.

use super::FitOptions;
use super::checks::Checks;
use super::evaluator::Evaluator;
use super::search::Found;
use super::shape::Free;
use super::verify::Verified;
use crate::card::{
    CardPacking, CardTargets, FitLoads, FitRecord, FitStart, MaterialCard, MeanStd, PerTarget,
    Predicted, RelativeError,
};

/// What the card is assembled from.
pub(super) struct Parts<'a, const D: usize> {
    /// The fit's options.
    pub(super) opt: &'a FitOptions,
    /// The fit's evaluator (its counters and refused shapes).
    pub(super) evaluator: &'a Evaluator<D>,
    /// The parameters the search moved.
    pub(super) free: Free,
    /// The search's result.
    pub(super) found: &'a Found,
    /// The card's own predictions.
    pub(super) verified: &'a Verified,
    /// The checks.
    pub(super) checks: Checks,
    /// The targets more than 5 % off.
    pub(super) out_of_reach: Vec<String>,
    /// The notes.
    pub(super) notes: Vec<String>,
    /// The fit's wall time up to the verification (s).
    pub(super) fit_seconds: f64,
    /// The fit's wall time with the checks (s).
    pub(super) seconds: f64,
    /// Whether κ was fitted to the target Poisson's ratio (`fit.free` then names
    /// `angle_stiffness` first).
    pub(super) kappa_fitted: bool,
}

/// The card of a fit.
pub(super) fn assemble<const D: usize>(parts: Parts<D>) -> MaterialCard {
    let Parts {
        opt,
        evaluator,
        free,
        found,
        verified,
        checks,
        out_of_reach,
        notes,
        fit_seconds,
        seconds,
        kappa_fitted,
    } = parts;
    let m = &opt.material;
    let name = m.material.clone();
    let (best, start) = (found.best, found.start);
    let (mean, std, rel) = (verified.mean, verified.std, verified.rel);
    let ev = &verified.evaluation;
    let samples = &evaluator.samples;
    let (n, realizations, load) = (samples.n, samples.realizations, samples.load);
    let p = &m.properties;
    // Poisson's ratio of each test (the elastic probe's, on the middle third), reported
    // against the target (the fit aims at it where `fit_poisson`).
    let [nu_t, nu_c] = ev.poissons_ratios();
    let nu_target = p.poissons_ratio.value;
    MaterialCard {
        schema: "dem-fit/card/1".into(),
        material: name.clone(),
        dim: D,
        alpha_pa: verified.alpha,
        beta_pa: verified.beta,
        gamma: best.gamma,
        // None for the paper's model (its cards are written as they always were).
        model: crate::card::CardModel::of(best.options(opt.model)),
        packing: CardPacking::of(opt.protocol, best.theta),
        density_kg_m3: p.density.value,
        targets: Some(CardTargets {
            name: m.name.clone(),
            youngs_modulus_pa: p.youngs_modulus.value,
            tensile_strength_pa: p.tensile_strength.value,
            tensile_strength_kind: p.tensile_strength.kind.clone(),
            compressive_strength_pa: p.compressive_strength.value,
            density_kg_m3: p.density.value,
            poissons_ratio: p.poissons_ratio.value,
            source: format!("materials/{name}.json"),
        }),
        predicted: Some(Predicted {
            values: PerTarget::from_array(std::array::from_fn(|k| MeanStd {
                mean: mean[k],
                std: std[k],
            })),
            poissons_ratio_tension: Some(nu_t.into()),
            poissons_ratio_compression: Some(nu_c.into()),
        }),
        relative_error: Some(RelativeError {
            values: PerTarget::from_array(rel),
            poissons_ratio_tension: Some(nu_t.0 / nu_target - 1.0),
            poissons_ratio_compression: Some(nu_c.0 / nu_target - 1.0),
        }),
        out_of_reach,
        size_dependent: checks.size_dependent,
        seed_dependent: checks.seed_dependent,
        check: checks.check,
        fit: Some(FitRecord {
            n: ev.n_or(n),
            n_requested: n,
            realizations,
            seed: opt.seed,
            accuracy: opt.accuracy,
            simulations: evaluator.simulations(),
            refused_shapes: evaluator.refused(),
            evaluations: evaluator.evaluations(),
            iterations: found.iterations,
            fit_gamma: opt.fit_gamma,
            fix_theta: !free.theta,
            tension_peaks_reached: Some(verified.tension_peaks),
            tension_strain_at_peak: Some(verified.tension_strain),
            seconds,
            fit_seconds,
            sample_size_m: opt.size,
            weights: PerTarget::from_array(opt.weights.0),
            objective: "weighted mean of ln²(predicted/target); β closed-form".into(),
            objective_value: found.scaled.cost,
            start: FitStart {
                theta: start.theta,
                alpha_over_beta: start.alpha_over_beta,
                gamma: start.gamma,
                tensile_strain: start.tensile_strain,
            },
            free: Some(
                kappa_fitted
                    .then(|| "angle_stiffness".to_string())
                    .into_iter()
                    .chain(free.names())
                    .collect(),
            ),
            alpha_over_beta: best.alpha_over_beta,
            load: FitLoads {
                tension: Some(load[0]),
                compression: Some(load[1]),
            },
        }),
        notes,
        version: env!("CARGO_PKG_VERSION").into(),
    }
}

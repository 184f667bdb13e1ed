//! Stage 4: the card on fresh seeds, at the fitted N (how much of the fit is the fitted
//! seeds' luck) and at `factor` × N (the size check), each with at least
//! [`CHECK_MIN_REALIZATIONS`] realisations.
//!
//! A prediction holds when it passes the bar: [`CHECK_TOLERANCE`] at N; at factor × N,
//! E_t, E_c and σt within the tolerance and σc no weaker than a Weibull modulus of
//! [`WEIBULL_MIN`] allows. The spread rule (the means differ by at most
//! 2·sqrt(std² + std²)) is reported beside it: a wide spread never passes a check by
//! itself.

use super::evaluator::{Evaluator, Samples};
use super::objective::{TARGET_NAMES, Weights};
use super::shape::ShapeParams;
use super::verify::Verified;
use super::{
    CHECK_MAX_CV, CHECK_MIN_REALIZATIONS, CHECK_SEED_OFFSET, CHECK_TOLERANCE, WEIBULL_MIN,
    size_check_compression_realizations, size_check_stop_fraction,
};
use crate::card::{
    CardCheck, CheckCv, CheckPredicted, Checked, MeanStd, PerTarget, PoissonCheck, Strengths,
};
use crate::error::{DemError, Result};
use crate::loading::LoadSpec;
use std::time::Instant;

/// The checks' findings.
pub(super) struct Checks {
    /// The size check, holding the fresh-seed check (None: not run).
    pub(super) check: Option<CardCheck>,
    /// Predictions that failed the fresh-seed check.
    pub(super) seed_dependent: Vec<String>,
    /// Predictions that failed the size check.
    pub(super) size_dependent: Vec<String>,
    /// Realisations of each check.
    pub(super) realizations: usize,
    /// The checks' readings that no isotropic elastic solid gives, in words
    /// ([`super::evaluator::Evaluation::flagged`]).
    pub(super) flagged: Vec<String>,
}

/// Runs the fresh-seed check at N and the size check at `factor` × N (none when
/// `factor` is 0), counting their tests as the fit's. Poisson's ratio is checked beside
/// the four targets, and decides like them where it was fitted (`nu_fitted`).
pub(super) fn check<const D: usize>(
    fit: &Evaluator<D>,
    best: ShapeParams,
    verified: &Verified,
    factor: usize,
    nu_fitted: bool,
    progress: bool,
) -> Result<Checks> {
    let realizations = fit.samples.realizations.max(CHECK_MIN_REALIZATIONS);
    let mut seed_dependent = Vec::new();
    let mut size_dependent = Vec::new();
    let mut flagged = Vec::new();
    let check = if factor > 0 {
        let mut run = |factor, reference, failed: &mut Vec<String>| {
            let load = fit.samples.load.map(|l| LoadSpec {
                stop_fraction: size_check_stop_fraction(
                    l.stop_fraction,
                    factor,
                    &fit.samples.model,
                ),
                ..l
            });
            let samples = Samples {
                n: fit.samples.n * factor,
                realizations,
                compression_realizations: size_check_compression_realizations(
                    realizations,
                    factor,
                    &fit.samples.model,
                ),
                seed: fit.samples.seed + CHECK_SEED_OFFSET,
                load,
                ..fit.samples
            };
            let c = recheck::<D>(
                samples,
                best,
                verified,
                factor,
                reference,
                failed,
                nu_fitted,
                progress,
                fit.stop.clone(),
                fit.log.clone(),
            )?;
            fit.add_simulations(c.2);
            flagged.extend(c.3);
            let mut check = c.0;
            let stop = load[1].stop_fraction;
            check.stop_fraction = (stop != fit.samples.load[1].stop_fraction).then_some(stop);
            Ok::<_, DemError>((check, c.1))
        };
        let (fresh, fresh_mean) = run(1, None, &mut seed_dependent)?;
        let (mut c, _) = run(factor, Some(&fresh_mean), &mut size_dependent)?;
        c.fresh_seeds = Some(Box::new(fresh));
        Some(c)
    } else {
        None
    };
    Ok(Checks {
        check,
        seed_dependent,
        size_dependent,
        realizations,
        flagged,
    })
}

/// One check: the card (`best` at the verified β) on `samples`, with `reference` the
/// fresh-seed means at N for the size check. Returns the check, its means (Pa) and the
/// tests it ran; the names of the failed predictions go to `failed` (Poisson's ratio's
/// only where `nu_fitted`).
#[allow(clippy::too_many_arguments)]
fn recheck<const D: usize>(
    samples: Samples,
    best: ShapeParams,
    verified: &Verified,
    factor: usize,
    reference: Option<&[f64; 4]>,
    failed: &mut Vec<String>,
    nu_fitted: bool,
    progress: bool,
    stop: crate::stop::StopFlag,
    log: Option<std::sync::Arc<super::log::EvalLog>>,
) -> Result<(CardCheck, [f64; 4], usize, Vec<String>)> {
    let t = Instant::now();
    // The objective is not used: a check only evaluates.
    let big = Evaluator::<D>::new(samples, [1.0; 4], Weights::default(), stop, log);
    let n = samples.n;
    if progress {
        eprintln!(
            "{}: the card at N = {n} on seeds {}..{} ...",
            if factor == 1 {
                "fresh-seed check"
            } else {
                "size check"
            },
            samples.seed,
            samples.seed + samples.realizations as u64 - 1
        );
    }
    let ev_big = big.evaluate(best, verified.beta)?.ok_or_else(|| {
        DemError::Packing(format!(
            "the fitted shape {best:?} is not a rigid solid at N = {n}"
        ))
    })?;
    let (mean, std) = (&verified.mean, &verified.std);
    let (m2, s2) = ev_big.mean_std();
    let mut holds = [false; 4];
    let mut bar = [false; 4];
    let mut spread = [false; 4];
    let mut predicted = [Checked {
        value: MeanStd {
            mean: 0.0,
            std: 0.0,
        },
        change: 0.0,
    }; 4];
    let sc_floor = (factor as f64).powf(-1.0 / WEIBULL_MIN) - 1.0;
    for k in 0..4 {
        let band = 2.0 * (std[k] * std[k] + s2[k] * s2[k]).sqrt();
        let in_spread = (m2[k] - mean[k]).abs() <= band;
        let change = m2[k] / mean[k] - 1.0;
        // σc's fall with N is weakest-link scaling, so it is measured like with like:
        // this check's fresh seeds against the fresh seeds at N (both with
        // CHECK_MIN_REALIZATIONS), not against the fit's own few packings.
        let in_bar = match (k, factor, reference) {
            (3, f, Some(r)) if f > 1 => m2[k] / r[k] - 1.0 >= sc_floor,
            _ => change.abs() <= CHECK_TOLERANCE,
        };
        // The bar decides; the spread rule is reported beside it (with the tight spreads
        // of an unordered packing it flags changes of a few per cent, and with the wide
        // ones of a polycrystal it passes anything).
        if !in_bar {
            failed.push(TARGET_NAMES[k].to_string());
        }
        holds[k] = in_bar;
        bar[k] = in_bar;
        spread[k] = in_spread;
        predicted[k] = Checked {
            value: MeanStd {
                mean: m2[k],
                std: s2[k],
            },
            change,
        };
    }
    // Poisson's ratio against the card's (the fitted packings'), per test.
    let card_nu = verified.evaluation.poissons_ratios();
    let nu = ev_big.poissons_ratios();
    let change = |k: usize| nu[k].0 / card_nu[k].0 - 1.0;
    let nu_holds = (0..2).all(|k| change(k).abs() <= CHECK_TOLERANCE);
    if nu_fitted && !nu_holds {
        failed.push("poissons_ratio".to_string());
    }
    let poissons_ratio = PoissonCheck {
        tension: nu[0].0,
        tension_std: nu[0].1,
        tension_change: change(0),
        compression: nu[1].0,
        compression_std: nu[1].1,
        compression_change: change(1),
        holds: nu_holds,
    };
    let cv_sc = s2[3] / m2[3];
    if factor == 1 && cv_sc > CHECK_MAX_CV {
        failed.push("compressive_strength_cv".to_string());
    }
    // σ ∝ N^x at a fixed specimen size, from the fresh-seed means at N.
    let size_exponent = reference.map(|r| {
        let x = |k: usize| (m2[k] / r[k]).ln() / (factor as f64).ln();
        Strengths {
            tensile_strength: x(2),
            compressive_strength: x(3),
        }
    });
    let c = CardCheck {
        n: ev_big.n_or(n),
        factor,
        seeds: (0..samples.realizations as u64)
            .map(|k| samples.seed + k)
            .collect(),
        predicted: CheckPredicted(PerTarget::from_array(predicted)),
        cv: Some(CheckCv {
            youngs_modulus_compression: s2[1] / m2[1],
            tensile_strength: s2[2] / m2[2],
            compressive_strength: cv_sc,
        }),
        holds: PerTarget::from_array(holds),
        within_bar: Some(PerTarget::from_array(bar)),
        within_spread: Some(PerTarget::from_array(spread)),
        rule: if factor == 1 {
            format!(
                "holds when the mean is within {:.0} % of the card (E_t, E_c, σt, σc; poissons_ratio.holds: ν in both tests, deciding where ν was fitted); the per-realisation CV of σc must be ≤ {:.0} %; within_spread reports |mean − card| ≤ 2·sqrt(std² + std²) beside it",
                CHECK_TOLERANCE * 100.0,
                CHECK_MAX_CV * 100.0
            )
        } else {
            format!(
                "holds when E_t, E_c and σt (and ν, poissons_ratio.holds) are within {:.0} % of the card and σc no more than {:.1} % below its fresh-seed mean at N (Weibull modulus ≥ {WEIBULL_MIN} over {factor}× N); within_spread reports |mean − card| ≤ 2·sqrt(std² + std²) beside it",
                CHECK_TOLERANCE * 100.0,
                -sc_floor * 100.0
            )
        },
        seconds: t.elapsed().as_secs_f64(),
        size_exponent,
        fresh_seeds: None,
        poissons_ratio: Some(poissons_ratio),
        stop_fraction: None,
        compression_realizations: (samples.compression_realizations < samples.realizations)
            .then_some(samples.compression_realizations),
    };
    let flagged = ev_big.flagged(samples.seed, D);
    Ok((c, m2, big.simulations(), flagged))
}

//! The card's notes in plain words: what was matched, what was not and why (with the
//! chart's reachable ranges), what the fitted packings' noise resolves, what γ does, and
//! what the checks found.

use super::chart;
use super::checks::Checks;
use super::objective::{TARGET_NAMES, Weights};
use super::shape::ShapeParams;
use super::verify::Verified;
use super::{CHECK_MAX_CV, CHECK_TOLERANCE, FitOptions, REACH_TOLERANCE, WEIBULL_MIN};
use crate::card::{CardCheck, Strengths};
use crate::loading::{LoadSpec, TestKind};
use crate::material::MaterialTargets;
use crate::packing::Protocol;

/// Everything the notes speak of.
pub(super) struct Findings<'a> {
    /// The fit's options.
    pub(super) opt: &'a FitOptions,
    /// The bundled chart's points, if the fit started from a chart.
    pub(super) chart: &'a Option<Vec<chart::ChartPoint>>,
    /// The fitted shape.
    pub(super) best: ShapeParams,
    /// The card's predictions.
    pub(super) verified: &'a Verified,
    /// The targets more than [`REACH_TOLERANCE`] off.
    pub(super) out_of_reach: &'a [String],
    /// Realisations of the fit.
    pub(super) realizations: usize,
    /// Shapes the search refused.
    pub(super) refused: &'a [String],
    /// The checks.
    pub(super) checks: &'a Checks,
    /// The angle stiffness fitted to the target ν, if it was.
    pub(super) kappa: Option<super::poisson::KappaFit>,
}

/// The card's notes, in this order: reach ([`explain`]), noise, refused shapes, ductile
/// tension, model options, the fresh-seed check and the size check.
pub(super) fn notes<const D: usize>(f: &Findings) -> Vec<String> {
    let (opt, v) = (f.opt, f.verified);
    let (mean, std, rel) = (&v.mean, &v.std, &v.rel);
    let (out_of_reach, realizations, best) = (f.out_of_reach, f.realizations, f.best);
    let (tension_peaks, tension_strain) = (v.tension_peaks, v.tension_strain);
    let tests = v.evaluation.tension.len();
    let (check, check_realizations) = (&f.checks.check, f.checks.realizations);
    let (seed_dependent, size_dependent) = (&f.checks.seed_dependent, &f.checks.size_dependent);
    let mut notes = explain(
        &opt.material,
        f.chart,
        mean,
        rel,
        f.out_of_reach,
        &opt.weights,
        D,
        opt.protocol,
    );
    // A miss that the fit's own realisations cannot resolve is noise, not reach.
    let k = realizations as f64;
    let unresolved: Vec<String> = (0..4)
        .filter(|&i| {
            out_of_reach.contains(&TARGET_NAMES[i].to_string())
                && opt.weights.0[i] > 0.0
                && realizations > 1
                && rel[i].abs() <= 2.0 * std[i] / mean[i] / k.sqrt()
        })
        .map(|i| {
            format!(
                "{} ({:+.1} %, standard error {:.1} %)",
                TARGET_NAMES[i],
                rel[i] * 100.0,
                100.0 * std[i] / mean[i] / k.sqrt()
            )
        })
        .collect();
    if !unresolved.is_empty() {
        notes.push(format!(
            "Within the noise: the miss of {} is at most two standard errors of the {realizations}-realisation mean, so at this N and number of realisations the fit cannot tell it from a match (the packings' scatter, not the model's reach, limits it): fit with more realisations or a larger N to resolve it.",
            unresolved.join(", ")
        ));
    }
    let refused = f.refused;
    if let Some(first) = refused.first() {
        notes.push(format!(
            "{} shape(s) were refused during the search because a quasi-static test failed numerically (treated as infeasible, like a packing that is not rigid; the card's own shape was rerun without failure); the first: {first}. All are in fit.refused_shapes.",
            refused.len()
        ));
    }
    if tension_peaks < tests {
        notes.push(format!(
            "Ductile tension: {} of {} tension tests ended at the strain limit ({:.0} %) with the stress still rising, so σt is the stress at that strain, a lower bound of the model's tensile strength, not a brittle failure (mean strain at the highest stress {:.1} %; a ceramic fails at σt/E ≈ 10⁻³). Eq. 3's gap 2R0 − d0 is wide in an unordered packing; brittle tension is a model option beyond the paper (`--model extended`).",
            tests - tension_peaks,
            tests,
            LoadSpec::new(TestKind::Tension).max_strain * 100.0,
            tension_strain * 100.0
        ));
    }
    if let Some(e) = best.tensile_strain {
        notes.push(format!(
            "Model options beyond the paper: repulsion onset λ = {}, bond-strain tension ε_t = {e:.4e} (fitted), angle springs κ = {} and γ = {:.5} (fitted) on the bidisperse packing at Θ = {} with α/β = {}; E_t and E_c are one modulus at small strain, weighed against the one E.",
            opt.model.repulsion_onset, opt.model.angle_stiffness, best.gamma, best.theta, best.alpha_over_beta
        ));
    }
    if let Some(k) = f.kappa {
        notes.push(if k.reached {
            format!(
                "κ = {:.5} was fitted to the target Poisson's ratio {} before the strengths: the elastic probes of the fitted packings gave ν = {:.4} ({} probe rounds). At small strain ν depends on κ and the packing alone.",
                k.kappa, k.target, k.poissons_ratio, k.rounds
            )
        } else {
            format!(
                "The target Poisson's ratio {} is out of reach of κ ∈ [0, {}] on this packing: κ = {} (the nearest end) gives ν = {:.4}.",
                k.target,
                super::poisson::KAPPA_MAX,
                k.kappa,
                k.poissons_ratio
            )
        });
    }
    if check.is_none() {
        notes.push("No fresh-seed or size check was run (--check 0 or --accuracy quick): the predictions are those of the fitted packings only.".into());
    }
    if let Some(c) = check {
        let changes_of = |c: &CardCheck| -> Vec<String> {
            let mut v: Vec<String> = TARGET_NAMES
                .iter()
                .zip(c.predicted.0.to_array())
                .map(|(name, p)| format!("{name} {:+.0} %", p.change * 100.0))
                .collect();
            if let Some(nu) = c.poissons_ratio {
                v.push(format!(
                    "poissons_ratio_tension {:+.0} %, poissons_ratio_compression {:+.0} %",
                    nu.tension_change * 100.0,
                    nu.compression_change * 100.0
                ));
            }
            v
        };
        let fresh = c.fresh_seeds.as_deref().unwrap_or(c);
        let cv = fresh.cv.map_or(f64::NAN, |cv| cv.compressive_strength);
        if seed_dependent.is_empty() {
            notes.push(format!(
                "Fresh-seed check passed: at the fitted N = {} on {check_realizations} fresh seeds ({}) E_t, E_c, σt and σc are within {:.0} % of the card, and one realisation's σc scatters by {:.1} % (≤ {:.0} %).",
                fresh.n,
                changes_of(fresh).join(", "),
                CHECK_TOLERANCE * 100.0,
                cv * 100.0,
                CHECK_MAX_CV * 100.0,
            ));
        } else {
            notes.push(format!(
                "Seed scatter: at the fitted N = {} on {check_realizations} fresh seeds the predictions change by {} (σc's per-realisation CV {:.1} %); {} failed the bar (within {:.0} % of the card; CV of σc ≤ {:.0} %). The fit's {} realisation(s) do not describe every packing of the card: fit with more realisations (--realizations or --accuracy precise) or a larger N.",
                fresh.n,
                changes_of(fresh).join(", "),
                cv * 100.0,
                seed_dependent.join(", "),
                CHECK_TOLERANCE * 100.0,
                CHECK_MAX_CV * 100.0,
                realizations
            ));
        }
        let changes = changes_of(c);
        let ex = c.size_exponent.unwrap_or(Strengths {
            tensile_strength: f64::NAN,
            compressive_strength: f64::NAN,
        });
        let exponents = format!(
            "σt ∝ N^{:.3}, σc ∝ N^{:.3} at a fixed specimen size",
            ex.tensile_strength, ex.compressive_strength
        );
        if size_dependent.is_empty() {
            notes.push(format!(
                "Size check passed: at N = {} on {check_realizations} fresh seeds ({}) E_t, E_c and σt stay within {:.0} % and σc falls from its fresh-seed mean at N by no more than a Weibull modulus of {WEIBULL_MIN} allows; {exponents}.",
                c.n,
                changes.join(", "),
                CHECK_TOLERANCE * 100.0
            ));
        } else {
            notes.push(format!(
                "Size effect: at N = {} on {check_realizations} fresh seeds the predictions change by {}; {} failed the bar ({exponents}). These predictions hold only at the fitted N (the model's strengths depend on how many particles span a specimen): use the card at its calibration R0, or fit at the resolution of the scene (--n).",
                c.n,
                changes.join(", "),
                size_dependent.join(", ")
            ));
        }
    }
    // Readings no isotropic elastic solid gives: named, and kept in the means.
    let mut flagged = v.evaluation.flagged(opt.seed, D);
    flagged.extend(f.checks.flagged.iter().cloned());
    if !flagged.is_empty() {
        notes.push(format!(
            "Warning: {} reading(s) of the card's tests are not those of an isotropic elastic solid, and the means include them: {}.",
            flagged.len(),
            flagged.join("; ")
        ));
    }
    notes
}

/// Plain-words notes for the card: what was matched, what was not and why (with the
/// chart's reachable ranges), and what γ does.
#[allow(clippy::too_many_arguments)]
fn explain(
    m: &MaterialTargets,
    chart_points: &Option<Vec<chart::ChartPoint>>,
    mean: &[f64; 4],
    rel: &[f64; 4],
    out: &[String],
    w: &Weights,
    dim: usize,
    protocol: Protocol,
) -> Vec<String> {
    let chart_name = chart::bundled(dim, protocol).map_or("", |c| c.1);
    let p = &m.properties;
    let e = p.youngs_modulus.value;
    let (st, sc) = (p.tensile_strength.value, p.compressive_strength.value);
    let mut notes = Vec::new();
    if out.is_empty() {
        notes.push(format!(
            "All four targets are within {:.0} % (E_t, E_c against one E; σt; σc).",
            REACH_TOLERANCE * 100.0
        ));
    } else {
        let units = |k: usize, v: f64| {
            if k < 2 {
                format!("{:.0} GPa", v / 1e9)
            } else {
                format!("{:.0} MPa", v / 1e6)
            }
        };
        let t = [e, e, st, sc];
        let parts: Vec<String> = (0..4)
            .filter(|k| out.contains(&TARGET_NAMES[*k].to_string()))
            .map(|k| {
                format!(
                    "{} is {} against {} ({:+.0} %, weight {})",
                    TARGET_NAMES[k],
                    units(k, mean[k]),
                    units(k, t[k]),
                    rel[k] * 100.0,
                    w.0[k]
                )
            })
            .collect();
        notes.push(format!(
            "Out of reach: {}. The fit kept the nearest reachable point (lowest weighted log-error).",
            parts.join("; ")
        ));
    }
    if let Some(pts) = chart_points {
        let r = chart::ratio_ranges(pts);
        notes.push(format!(
            "{} needs σt/E = {:.2e}, σc/E = {:.2e}, σc/σt = {:.1} and E_c/E_t = 1. The charted {dim}D region ({} packings, {}) reaches σt/E_c {:.1e}-{:.1e}, σc/E_c {:.1e}-{:.1e}, σc/σt {:.1}-{:.1} and E_c/E_t {:.2}-{:.0}, but not every combination: {}.",
            m.name,
            st / e,
            sc / e,
            sc / st,
            protocol.name(),
            chart_name,
            r[0][0],
            r[0][1],
            r[1][0],
            r[1][1],
            r[2][0],
            r[2][1],
            r[3][0],
            r[3][1],
            match protocol {
                Protocol::Bidisperse { .. } => "σc/σt rises mainly with Θ, α/β sets σt/E_c at nearly fixed σc/σt, and a large α/β makes the model strongly bimodular (E_c ≫ E_t)",
                _ => "a high σc/σt needs a large α/β, which makes the model strongly bimodular (E_c ≫ E_t) and lowers σt/E_c",
            }
        ));
        // The chart's answer for this material: the largest σc/σt among the points whose
        // σt/E_c is within 30 % of the target's σt/E.
        let band = pts
            .iter()
            .filter(|p| (p.ratios()[0] / (st / e)).ln().abs() <= 1.3f64.ln())
            .max_by(|a, b| a.ratios()[2].total_cmp(&b.ratios()[2]));
        if let Some(p) = band {
            let verdict = if p.ratios()[2] >= sc / st {
                "so the pair is reachable on the chart's means"
            } else {
                "so the chart's means cannot give both strengths at once"
            };
            notes.push(format!(
                "Where σt/E_c is within 30 % of the target's {:.2e}, the chart's largest σc/σt is {:.1} (Θ = {}, α/β = {}, mean of its seeds), against the target's {:.1}: {verdict}.",
                st / e,
                p.ratios()[2],
                p.theta,
                p.alpha_over_beta,
                sc / st
            ));
        }
        // γ sensitivity from the chart's γ variations.
        let mut spread: Option<(f64, f64, f64)> = None;
        for a in pts {
            for b in pts {
                if a.theta == b.theta && a.alpha_over_beta == b.alpha_over_beta && a.gamma < b.gamma
                {
                    let d = (b.per_beta[3] / a.per_beta[3] - 1.0).abs();
                    if spread.is_none_or(|s| d > s.2) {
                        spread = Some((a.gamma, b.gamma, d));
                    }
                }
            }
        }
        if let Some((g0, g1, d)) = spread {
            notes.push(format!(
                "γ is weakly identifiable from uniaxial tests: between γ = {g0} and {g1} the charted σc changes by at most {:.1} % (lateral bonds break in tension before any bond is compressed to γ·d0); it acts under confinement, as in an impact.",
                d * 100.0
            ));
        }
    }
    if rel[0].abs() > REACH_TOLERANCE && rel[1].abs() <= REACH_TOLERANCE {
        notes.push(
            "E_c follows the target and E_t does not: the compressive modulus sets an impact's wave speed, so this is the useful card when both cannot be matched (MODEL.md)."
                .into(),
        );
    }
    if p.tensile_strength.kind.as_deref() == Some("flexural") {
        notes.push(
            "The tensile target is a flexural strength (higher than a direct tensile strength)."
                .into(),
        );
    }
    notes
}

//! Reading Young's modulus, strength and damage from a stress-strain curve.

use super::Curve;
use serde::{Deserialize, Serialize};

/// What a curve says about the material.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct CurveSummary {
    /// Young's modulus E (Pa): the elastic probe's stress over the strain of the gauge
    /// section, the central half of the free length (an extensometer; see
    /// [`super::Curve::probe_gauge_modulus_pa`]). The initial tangent at zero strain.
    pub youngs_modulus_pa: f64,
    /// The same probe's stress over the platen strain (platen displacement over the
    /// sample's length, the strain axis of the curve) (Pa). Above E by the platens' end
    /// zones' share of the length: a few per cent at N = 800 in 2D, falling as N^(−1/D).
    pub youngs_modulus_platen_pa: f64,
    /// Modulus fitted to the recorded curve (Pa): least-squares slope through the origin
    /// over the pre-damage part (see [`analyse`]). Equal to E for a sample that stays
    /// intact at small strains; lower when bonds break from the first increments.
    pub youngs_modulus_fit_pa: f64,
    /// Interior modulus (Pa) from the elastic probe: virial stress over strain in the
    /// central window of the sample (see [`super::Curve::probe_bulk_modulus_pa`]).
    pub youngs_modulus_bulk_pa: f64,
    /// Poisson's ratio at zero strain: the elastic probe's lateral over axial strain on
    /// the middle third of the free length (see [`super::Curve::probe_poissons_ratio`]).
    pub poissons_ratio: f64,
    /// Peak stress, the strength (Pa).
    pub strength_pa: f64,
    /// Strain at the peak.
    pub strain_at_peak: f64,
    /// Whether the stress fell below [`PEAK_DROP`] of the peak after it: the sample
    /// failed, and `strength_pa` is a strength. False when the test ended at its strain
    /// limit while the stress still rose (a ductile sample): `strength_pa` is then only
    /// the stress at that strain, a lower bound of the strength.
    pub peak_reached: bool,
    /// Broken-bond fraction at the peak.
    pub broken_fraction_at_peak: f64,
    /// Broken-bond fraction at the end of the test.
    pub broken_fraction_end: f64,
    /// Number of points used for E.
    pub modulus_points: usize,
}

/// A peak counts as the sample's failure when a later point's stress is below this
/// fraction of it.
pub const PEAK_DROP: f64 = 0.9;

/// Analyses a curve.
///
/// E is the initial tangent modulus from the elastic probe (one relaxation at strain
/// 10⁻⁶ with failure off, before the test), read on the gauge section. It is exact for the intact network, whereas
/// a relaxed packing breaks its most stretched bonds (d0 within 0.1 % of 2R0) from the
/// first strain increments, which leaves no damage-free part of the curve to fit.
///
/// The pre-damage part, over which E is fitted, is every point before the first broken
/// bond whose stress is at most half the peak stress (so that the fit stays in the linear
/// range even for a sample that breaks its first bond only at the peak); if that leaves
/// fewer than two loaded points, the first two loaded points are used. The fit is the
/// least-squares slope through the origin, E = Σσε / Σε², since the unloaded sample is
/// stress-free.
pub fn analyse(c: &Curve) -> CurveSummary {
    let pts = &c.points;
    let (ipk, peak) = pts
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |(bi, bv), (i, p)| {
            if p.stress_pa > bv {
                (i, p.stress_pa)
            } else {
                (bi, bv)
            }
        });
    let mut used: Vec<usize> = pts
        .iter()
        .enumerate()
        .skip(1)
        .take_while(|(_, p)| p.broken_bonds == 0)
        .filter(|(_, p)| p.stress_pa <= 0.5 * peak)
        .map(|(i, _)| i)
        .collect();
    if used.len() < 2 {
        used = (1..pts.len().min(3)).collect();
    }
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for &i in &used {
        sxy += pts[i].strain * pts[i].stress_pa;
        sxx += pts[i].strain * pts[i].strain;
    }
    let e = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    CurveSummary {
        youngs_modulus_pa: c.probe_gauge_modulus_pa,
        youngs_modulus_platen_pa: c.probe_modulus_pa,
        youngs_modulus_fit_pa: e,
        youngs_modulus_bulk_pa: c.probe_bulk_modulus_pa,
        poissons_ratio: c.probe_poissons_ratio,
        strength_pa: peak.max(0.0),
        strain_at_peak: pts[ipk].strain,
        peak_reached: pts[ipk..].iter().any(|p| p.stress_pa < PEAK_DROP * peak),
        broken_fraction_at_peak: pts[ipk].broken_fraction,
        broken_fraction_end: pts.last().map(|p| p.broken_fraction).unwrap_or(0.0),
        modulus_points: used.len(),
    }
}

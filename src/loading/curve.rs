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

/// A reading of a [`CurveSummary`] that no isotropic elastic solid can give: a sign that
/// the sample's response is not that of a continuum (a network at its rigidity threshold,
/// whose strain field localises away from the gauge section, or too few particles in it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Flag {
    /// The summary's field: `youngs_modulus_pa`, `youngs_modulus_bulk_pa`,
    /// `poissons_ratio` or `gauge_over_platen` (the gauge modulus over the platen
    /// modulus, dimensionless).
    pub reading: String,
    /// Its value (Pa for the moduli, 1 for the ratios).
    pub value: f64,
    /// What a valid reading is.
    pub expected: String,
}

impl std::fmt::Display for Flag {
    /// `reading = value, expected …`, as warnings and card notes print it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} = {:.4e}, expected {}",
            self.reading, self.value, self.expected
        )
    }
}

/// The gauge modulus may differ from the platen modulus by at most this factor (the
/// platens' end zones make them differ by a few per cent in 2D and up to 30 % in 3D at
/// N = 800).
pub const GAUGE_PLATEN_FACTOR: f64 = 2.0;

/// The readings of `s` (a `dim`-dimensional test's) that no isotropic elastic solid
/// gives: E or the interior modulus not positive, Poisson's ratio outside the isotropic
/// range (−1 < ν < 1 in 2D, −1 < ν < 1/2 in 3D), or a gauge modulus more than
/// [`GAUGE_PLATEN_FACTOR`] from the platen modulus. An interior modulus of NaN (a window
/// without particles) is not flagged: it is reported as null.
pub fn flags(s: &CurveSummary, dim: usize) -> Vec<Flag> {
    let mut out = Vec::new();
    let mut flag = |reading: &str, value: f64, expected: String| {
        out.push(Flag {
            reading: reading.to_string(),
            value,
            expected,
        })
    };
    if !(s.youngs_modulus_pa > 0.0 && s.youngs_modulus_pa.is_finite()) {
        flag("youngs_modulus_pa", s.youngs_modulus_pa, "> 0".into());
    }
    let eb = s.youngs_modulus_bulk_pa;
    if !(eb.is_nan() || eb > 0.0 && eb.is_finite()) {
        flag("youngs_modulus_bulk_pa", eb, "> 0".into());
    }
    let nu_max = if dim == 3 { 0.5 } else { 1.0 };
    if !(s.poissons_ratio > -1.0 && s.poissons_ratio < nu_max) {
        flag(
            "poissons_ratio",
            s.poissons_ratio,
            format!("between -1 and {nu_max} (an isotropic solid in {dim}D)"),
        );
    }
    let ratio = s.youngs_modulus_pa / s.youngs_modulus_platen_pa;
    if s.youngs_modulus_pa > 0.0
        && !(1.0 / GAUGE_PLATEN_FACTOR..=GAUGE_PLATEN_FACTOR).contains(&ratio)
    {
        flag(
            "gauge_over_platen",
            ratio,
            format!("within a factor {GAUGE_PLATEN_FACTOR} of 1"),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solid() -> CurveSummary {
        CurveSummary {
            youngs_modulus_pa: 400e9,
            youngs_modulus_platen_pa: 420e9,
            youngs_modulus_fit_pa: 400e9,
            youngs_modulus_bulk_pa: 390e9,
            poissons_ratio: 0.16,
            strength_pa: 1e8,
            strain_at_peak: 1e-3,
            peak_reached: true,
            broken_fraction_at_peak: 0.0,
            broken_fraction_end: 0.0,
            modulus_points: 2,
        }
    }

    #[test]
    fn only_readings_no_isotropic_solid_gives_are_flagged() {
        assert!(flags(&solid(), 2).is_empty());
        assert!(flags(&solid(), 3).is_empty());
        // ν = 0.7 is a 2D solid's (−1 < ν < 1), not a 3D one's (ν < 1/2).
        let s = CurveSummary {
            poissons_ratio: 0.7,
            ..solid()
        };
        assert!(flags(&s, 2).is_empty());
        assert_eq!(flags(&s, 3)[0].reading, "poissons_ratio");
        let s = CurveSummary {
            youngs_modulus_pa: -3.0,
            youngs_modulus_bulk_pa: f64::NAN,
            ..solid()
        };
        let f = flags(&s, 2);
        assert_eq!(f.len(), 1, "{f:?}");
        assert_eq!(
            (f[0].reading.as_str(), f[0].value),
            ("youngs_modulus_pa", -3.0)
        );
        let s = CurveSummary {
            youngs_modulus_pa: 900e9,
            youngs_modulus_bulk_pa: -9e9,
            poissons_ratio: f64::NAN,
            ..solid()
        };
        let names: Vec<String> = flags(&s, 2).into_iter().map(|f| f.reading).collect();
        assert_eq!(
            names,
            [
                "youngs_modulus_bulk_pa",
                "poissons_ratio",
                "gauge_over_platen"
            ]
        );
    }
}

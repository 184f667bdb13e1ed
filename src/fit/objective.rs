//! The calibration objective: four targets, their weights, and the closed-form stress
//! scale that homogeneity gives.
//!
//! Forces are linear in (α, β) and failure is geometric, so at a fixed shape (Θ, α/β, γ)
//! every stress the model predicts is β times a number a_k that does not depend on β. The
//! objective is the weighted mean of squared log-ratios,
//! J = Σ w_k ln²(β·a_k / t_k) / Σ w_k, whose minimum over β is closed-form:
//! ln β* = Σ w_k ln(t_k / a_k) / Σ w_k. The optimiser therefore only sees the shape.

use crate::error::{DemError, Result};
use crate::material::MaterialTargets;
use serde::Serialize;

/// The four fitted quantities, in this order everywhere in the calibration.
pub const TARGET_NAMES: [&str; 4] = [
    "youngs_modulus_tension",
    "youngs_modulus_compression",
    "tensile_strength",
    "compressive_strength",
];

/// Short names accepted by `--weights` (same order as [`TARGET_NAMES`]).
pub const WEIGHT_KEYS: [&str; 4] = ["et", "ec", "st", "sc"];

/// Relative weights of the four targets (dimensionless, ≥ 0, not all 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Weights(pub [f64; 4]);

impl Default for Weights {
    /// E_t 0, E_c 1, σt 1, σc 1. The model is bimodular: where σc/σt reaches a
    /// ceramic's 8-12, E_c is about 20 E_t (fits/reach-2d.csv), so one E cannot match both
    /// moduli, and any weight on E_t drags all the other targets off (docs/calibration.md,
    /// "Calibration"). E_c sets an impact's wave speed, so it is the modulus fitted; E_t
    /// is still predicted and reported.
    fn default() -> Self {
        Weights([0.0, 1.0, 1.0, 1.0])
    }
}

impl Weights {
    /// The default weights of a fit of `model`: [`Weights::default`] for the paper's
    /// model, all 1 for model options (E_t and E_c are one modulus there).
    pub fn for_model(model: &crate::model::ModelOptions) -> Self {
        if model.is_paper() {
            Weights::default()
        } else {
            Weights([1.0; 4])
        }
    }

    /// Parses `et=0,ec=1,st=1,sc=1` (any subset; the rest keep their defaults).
    pub fn parse(s: &str) -> Result<Self> {
        Self::parse_over(s, Weights::default())
    }

    /// [`Weights::parse`] over `base` (the keys not named keep `base`'s weights).
    pub fn parse_over(s: &str, base: Weights) -> Result<Self> {
        let mut w = base;
        for part in s.split(',').filter(|p| !p.trim().is_empty()) {
            let (k, v) = part.split_once('=').ok_or_else(|| {
                DemError::invalid("--weights", part, "KEY=VALUE pairs, keys et, ec, st, sc")
            })?;
            let idx = WEIGHT_KEYS
                .iter()
                .position(|&n| n == k.trim())
                .ok_or_else(|| DemError::invalid("--weights", k, "one of et, ec, st, sc"))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| DemError::invalid("--weights", part, "a number after ="))?;
            if !(v.is_finite() && v >= 0.0) {
                return Err(DemError::invalid("--weights", part, "a weight ≥ 0"));
            }
            w.0[idx] = v;
        }
        if w.0.iter().sum::<f64>() <= 0.0 {
            return Err(DemError::invalid("--weights", s, "at least one weight > 0"));
        }
        Ok(w)
    }
}

/// The target values t_k (Pa) of a material, in [`TARGET_NAMES`] order: the one Young's
/// modulus serves both moduli.
pub fn target_values(t: &MaterialTargets) -> [f64; 4] {
    let p = &t.properties;
    [
        p.youngs_modulus.value,
        p.youngs_modulus.value,
        p.tensile_strength.value,
        p.compressive_strength.value,
    ]
}

/// The best stress scale for given per-β predictions and its objective value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scaled {
    /// β* (Pa): the closed-form optimal β for this shape.
    pub beta: f64,
    /// J at β*: weighted mean of squared log-ratios (dimensionless).
    pub cost: f64,
    /// Relative errors β*·a_k / t_k − 1.
    pub rel_err: [f64; 4],
}

/// The closed-form optimum over β for predictions `a` (stress per unit β) against
/// targets `t` (Pa). None when a prediction is not a positive finite number (a sample
/// that did not fail, or did not load).
pub fn scale(a: &[f64; 4], t: &[f64; 4], w: &Weights) -> Option<Scaled> {
    if a.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return None;
    }
    let ws: f64 = w.0.iter().sum();
    let ln_beta = (0..4).map(|k| w.0[k] * (t[k] / a[k]).ln()).sum::<f64>() / ws;
    let beta = ln_beta.exp();
    let cost = (0..4)
        .map(|k| w.0[k] * (beta * a[k] / t[k]).ln().powi(2))
        .sum::<f64>()
        / ws;
    let rel_err = std::array::from_fn(|k| beta * a[k] / t[k] - 1.0);
    Some(Scaled {
        beta,
        cost,
        rel_err,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_is_exact_when_reachable() {
        // a = t / 7 for all k: β* = 7 and every error vanishes.
        let t = [400e9, 400e9, 300e6, 3e9];
        let a = t.map(|v| v / 7.0);
        let s = scale(&a, &t, &Weights([1.0; 4])).unwrap();
        assert!((s.beta - 7.0).abs() < 1e-12);
        assert!(s.cost < 1e-24);
        assert!(s.rel_err.iter().all(|e| e.abs() < 1e-12));
    }

    #[test]
    fn scale_minimises_the_objective() {
        let t = [400e9, 400e9, 300e6, 3e9];
        let a = [2.0, 6.0, 4e-3, 1e-2];
        let w = Weights::default();
        let s = scale(&a, &t, &w).unwrap();
        let j = |b: f64| {
            (0..4)
                .map(|k| w.0[k] * (b * a[k] / t[k]).ln().powi(2))
                .sum::<f64>()
                / w.0.iter().sum::<f64>()
        };
        assert!((j(s.beta) - s.cost).abs() < 1e-12);
        for f in [0.9, 0.99, 1.01, 1.1] {
            assert!(j(s.beta * f) > s.cost);
        }
    }

    #[test]
    fn weights_parse_and_reject() {
        let w = Weights::parse("et=0,sc=2").unwrap();
        assert_eq!(w.0, [0.0, 1.0, 1.0, 2.0]);
        assert_eq!(Weights::parse("et=1").unwrap().0, [1.0; 4]);
        for bad in ["et", "xx=1", "st=-1", "st=abc", "et=0,ec=0,st=0,sc=0"] {
            let e = Weights::parse(bad).unwrap_err().to_string();
            assert!(e.contains("--weights"), "{bad}: {e}");
        }
        assert!(scale(&[1.0, 0.0, 1.0, 1.0], &[1.0; 4], &w).is_none());
    }
}

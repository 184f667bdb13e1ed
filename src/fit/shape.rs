//! The shape of the model that the search moves (everything but the stress scale), which
//! of its parameters are free, and the search's bounds.

use crate::model::{ModelOptions, TensileCriterion};
use serde::Serialize;

/// Which shape parameters the simplex moves; the others keep the start's values.
///
/// A fit of the paper's model moves ln α/β (and Θ, γ as asked). A fit of model options
/// with a bond strain ([`super::FitOptions::model`]) moves ln ε_t and ln(1 − γ) at the fixed
/// packing and α/β of [`super::OPTIONS_THETA`] and [`super::OPTIONS_ALPHA_OVER_BETA`]: there σt/E
/// follows ε_t and σc/E follows 1 − γ, nearly in proportion.
#[derive(Clone, Copy, Debug)]
pub(super) struct Free {
    /// Θ (a new packing per value).
    pub(super) theta: bool,
    /// ln α/β.
    pub(super) ratio: bool,
    /// γ, or ln(1 − γ) in a fit of options.
    pub(super) gamma: bool,
    /// ln ε_t.
    pub(super) strain: bool,
}

impl Free {
    /// The names of the free parameters, in the optimiser vector's order (the card's
    /// `fit.free`).
    pub(super) fn names(self) -> Vec<String> {
        [
            (self.theta, "theta"),
            (self.ratio, "alpha_over_beta"),
            (self.gamma, "gamma"),
            (self.strain, "tensile_strain"),
        ]
        .iter()
        .filter(|f| f.0)
        .map(|f| f.1.to_string())
        .collect()
    }

    /// Whether γ's coordinate is ln(1 − γ) (the options' fit) rather than γ.
    pub(super) fn log_gamma(self) -> bool {
        self.strain
    }
}

/// A shape of the model: everything but the stress scale.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ShapeParams {
    /// Packing fraction Θ.
    pub theta: f64,
    /// α/β.
    pub alpha_over_beta: f64,
    /// γ.
    pub gamma: f64,
    /// The bond strain ε_t of the tensile criterion (None: Eq. 3, the paper's).
    pub tensile_strain: Option<f64>,
}

impl ShapeParams {
    /// The optimiser's vector: [Θ, ln α/β, γ or ln(1 − γ), ln ε_t] without the
    /// parameters that are not free.
    pub(super) fn to_vec(self, free: Free) -> Vec<f64> {
        let mut v = Vec::with_capacity(4);
        if free.theta {
            v.push(self.theta);
        }
        if free.ratio {
            v.push(self.alpha_over_beta.ln());
        }
        if free.gamma {
            v.push(if free.log_gamma() {
                (1.0 - self.gamma).ln()
            } else {
                self.gamma
            });
        }
        if free.strain {
            v.push(self.tensile_strain.unwrap_or(f64::NAN).ln());
        }
        v
    }
    /// The shape of an optimiser vector; `base`'s values where a parameter is not free.
    pub(super) fn from_slice(p: &[f64], free: Free, base: ShapeParams) -> Self {
        let mut it = p.iter().copied();
        let mut next = |on: bool, v: f64| if on { it.next().unwrap_or(v) } else { v };
        let theta = next(free.theta, base.theta);
        let ln_ratio = next(free.ratio, base.alpha_over_beta.ln());
        let gamma = if free.log_gamma() {
            1.0 - next(free.gamma, (1.0 - base.gamma).ln()).exp()
        } else {
            next(free.gamma, base.gamma)
        };
        let tensile_strain = base.tensile_strain.map(|e| next(free.strain, e.ln()).exp());
        ShapeParams {
            theta,
            // Unchanged when not free (exp(ln r) may differ from r in the last bit).
            alpha_over_beta: if free.ratio {
                ln_ratio.exp()
            } else {
                base.alpha_over_beta
            },
            gamma,
            tensile_strain,
        }
    }
    pub(super) fn key(self) -> [u64; 4] {
        [
            self.theta.to_bits(),
            self.alpha_over_beta.to_bits(),
            self.gamma.to_bits(),
            self.tensile_strain.map_or(0, f64::to_bits),
        ]
    }
    /// The model options of this shape: `base` with its bond strain.
    pub fn options(self, base: ModelOptions) -> ModelOptions {
        ModelOptions {
            tension: self
                .tensile_strain
                .map_or(base.tension, TensileCriterion::Strain),
            ..base
        }
    }
}

/// Bounds of the shape search.
#[derive(Clone, Copy, Debug)]
pub(super) struct Bounds {
    pub(super) theta: [f64; 2],
    pub(super) ln_ratio: [f64; 2],
    pub(super) gamma: [f64; 2],
    /// ln ε_t.
    pub(super) ln_strain: [f64; 2],
}

impl Bounds {
    /// Distance outside the bounds (0 inside).
    pub(super) fn excess(&self, s: &ShapeParams) -> f64 {
        let out = |v: f64, [a, b]: [f64; 2]| (a - v).max(0.0) + (v - b).max(0.0);
        out(s.theta, self.theta)
            + out(s.alpha_over_beta.ln(), self.ln_ratio)
            + out(s.gamma, self.gamma)
            + s.tensile_strain
                .map_or(0.0, |e| out(e.ln(), self.ln_strain))
    }
}

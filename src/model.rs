//! The seed model's pair interactions, Eqs. 1-4 of Steinhauser's paper, with the R0
//! prefactors that make stresses independent of R0 (and hence of N at fixed sample size).
//!
//! For a pair at distance d with reference distance d0:
//! - repulsion (Eq. 1), for d ≤ d0: $V_R = \alpha R_0^3 [(d_0/d)^{12} - 2 (d_0/d)^6 + 1]$;
//! - cohesion (Eq. 2), while the bond is intact: $V_C = \beta R_0 (d - d_0)^2$;
//! - failure: tension when $d > 2R_0$ (Eq. 3), compression when $d < \gamma d_0$ (Eq. 4).
//!
//! With particles of several radii (the `polydisperse` packing), Eq. 3's 2R0 becomes
//! R_i + R_j per pair (the bond network holds it), and the prefactors keep the one R0:
//! the mean radius.
//!
//! Model options beyond the paper ([`ModelOptions`], a card's `model`): the repulsion's
//! onset at λ·d0 for the pairs that were bonded (Eq. 1 with d0 replaced by λd0, continuous
//! in energy and force), a bond-strain tensile criterion d > (1 + ε_t)·d0 in place of
//! Eq. 3, and three-body bond-angle springs of stiffness κ (`engine::angles`). The
//! defaults (λ = 1, Eq. 3, κ = 0) are the paper's model, bit for bit;
//! [`ModelOptions::EXTENDED`] are the options the fit calibrates with `--model extended`.
//!
//! Forces are returned as a coefficient `c` such that the force on particle i from j is
//! `c · (x_j − x_i)` (N), i.e. `c = V'(d)/d` (N/m).

use crate::error::{DemError, Result};
use serde::{Deserialize, Serialize};

/// The tensile failure criterion of a bond.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum TensileCriterion {
    /// Eq. 3: d > 2R0 (R_i + R_j with several radii).
    Contact,
    /// A bond strain: d > (1 + ε_t)·d0, ε_t > 0 (dimensionless).
    Strain(f64),
}

/// Model options beyond the paper's Eqs. 1-4. [`ModelOptions::PAPER`] is the paper's model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelOptions {
    /// Repulsion onset λ (dimensionless, 0 < λ ≤ 1): a pair that was bonded repels below
    /// λ·d0 (Eq. 1 with d0 → λd0). 1 is the paper's Eq. 1. Pairs that meet later repel
    /// from 2R0 (R_i + R_j) whatever λ.
    pub repulsion_onset: f64,
    /// The tensile criterion.
    pub tension: TensileCriterion,
    /// Bond-angle stiffness κ (dimensionless, ≥ 0; 0: none, the paper's): three-body
    /// springs K·(cos θ − cos θ⁰)² with K = κ·β·R0³ on every pair of intact bonds that
    /// share a particle (see `engine::angles`).
    pub angle_stiffness: f64,
}

impl ModelOptions {
    /// The paper's model: λ = 1 and Eq. 3.
    pub const PAPER: ModelOptions = ModelOptions {
        repulsion_onset: 1.0,
        tension: TensileCriterion::Contact,
        angle_stiffness: 0.0,
    };

    /// The options `dem-fit --material M --model extended` calibrates: λ = 0.97, a bond
    /// strain (the fit moves ε_t; 10⁻³ is only its placeholder) and angle springs with
    /// κ = 0.1, the start of the fit of κ to the target ν (and its value with
    /// `--no-fit-poisson`). Chosen on the SiC trial cards (docs/model.md, "Model options
    /// beyond the paper"): λ = 0.97 gives E_t = E_c, κ = 0.1 stops the lateral splitting
    /// that caps σc/σt near 3 and gives ν ≈ 0.24, the oxide ceramics' value.
    pub const EXTENDED: ModelOptions = ModelOptions {
        repulsion_onset: 0.97,
        tension: TensileCriterion::Strain(1e-3),
        angle_stiffness: 0.1,
    };

    /// The bond strain ε_t of the tensile criterion (None under Eq. 3).
    pub fn tensile_strain(&self) -> Option<f64> {
        match self.tension {
            TensileCriterion::Contact => None,
            TensileCriterion::Strain(e) => Some(e),
        }
    }

    /// Whether these are the paper's model.
    pub fn is_paper(&self) -> bool {
        *self == Self::PAPER
    }

    /// The command-line options of λ, ε_t and κ, for [`ModelOptions::validate_named`].
    pub const FLAGS: [&'static str; 3] =
        ["--repulsion-onset", "--tensile-strain", "--angle-stiffness"];

    /// Checks 0 < λ ≤ 1, 0 < ε_t ≤ 1 and 0 ≤ κ ≤ 100, naming the card's field
    /// (`model.repulsion_onset`, `model.tensile_strain`, `model.angle_stiffness`).
    pub fn validate(&self) -> Result<()> {
        self.validate_named([
            "model.repulsion_onset",
            "model.tensile_strain",
            "model.angle_stiffness",
        ])
    }

    /// [`ModelOptions::validate`], naming λ, ε_t and κ by `names` (for example the
    /// command-line options).
    pub fn validate_named(&self, names: [&str; 3]) -> Result<()> {
        let l = self.repulsion_onset;
        if !(l > 0.0 && l <= 1.0) {
            return Err(DemError::invalid(
                names[0],
                l,
                "a ratio λ with 0 < λ ≤ 1 (1: the paper's Eq. 1)",
            ));
        }
        if let TensileCriterion::Strain(e) = self.tension
            && !(e > 0.0 && e <= 1.0)
        {
            return Err(DemError::invalid(
                names[1],
                e,
                "a bond strain ε_t with 0 < ε_t ≤ 1",
            ));
        }
        let k = self.angle_stiffness;
        if !(0.0..=100.0).contains(&k) {
            return Err(DemError::invalid(
                names[2],
                k,
                "an angle stiffness κ with 0 ≤ κ ≤ 100 (0: no angle springs)",
            ));
        }
        Ok(())
    }
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self::PAPER
    }
}

/// α of the reference material (Pa): the paper's scale, with [`REFERENCE_BETA_PA`],
/// [`REFERENCE_GAMMA`] and [`REFERENCE_DENSITY_KG_M3`] the defaults of `dem-fit curve`
/// and the studies without a card, the benchmark's material and the fit's β scale.
pub const REFERENCE_ALPHA_PA: f64 = 20e9;
/// β of the reference material (Pa).
pub const REFERENCE_BETA_PA: f64 = 350e9;
/// γ of the reference material.
pub const REFERENCE_GAMMA: f64 = 0.9;
/// Density of the reference material (kg/m³; SiC's).
pub const REFERENCE_DENSITY_KG_M3: f64 = 3210.0;

/// The three fitted parameters, the particle radius and the model options.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelParams {
    /// Repulsion prefactor α (Pa).
    pub alpha: f64,
    /// Cohesion prefactor β (Pa).
    pub beta: f64,
    /// Compressive failure ratio γ (dimensionless, 0 < γ < 1).
    pub gamma: f64,
    /// Particle radius R0 (m).
    pub r0: f64,
    /// Options beyond the paper (default: the paper's model).
    #[serde(default)]
    pub options: ModelOptions,
}

impl ModelParams {
    /// Checks that α > 0, β > 0, 0 < γ < 1, R0 > 0 and the options, naming the offending
    /// parameter.
    pub fn validate(&self) -> Result<()> {
        if !crate::error::limits::within(self.alpha, crate::error::limits::STRESS_PA) {
            return Err(DemError::invalid(
                "alpha",
                self.alpha,
                "a stress in Pa from 1 Pa to 1e15 Pa",
            ));
        }
        if !crate::error::limits::within(self.beta, crate::error::limits::STRESS_PA) {
            return Err(DemError::invalid(
                "beta",
                self.beta,
                "a stress in Pa from 1 Pa to 1e15 Pa",
            ));
        }
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            return Err(DemError::invalid(
                "gamma",
                self.gamma,
                "a ratio with 0 < gamma < 1",
            ));
        }
        if !(self.r0.is_finite() && self.r0 > 0.0) {
            return Err(DemError::invalid("r0", self.r0, "a positive radius in m"));
        }
        self.options.validate()
    }

    /// The precomputed constants the force kernel needs.
    pub fn kernel(&self) -> PairKernel {
        PairKernel {
            k_spring: 2.0 * self.beta * self.r0,
            e_spring: self.beta * self.r0,
            k_rep: 12.0 * self.alpha * self.r0.powi(3),
            e_rep: self.alpha * self.r0.powi(3),
            gamma_sq: self.gamma * self.gamma,
            onset_sq: self.options.repulsion_onset * self.options.repulsion_onset,
            k_angle: self.options.angle_stiffness * self.beta * self.r0.powi(3),
        }
    }

    /// Stiffness (N/m) of the stiffest pair at rest distance `d0_min` (m): spring 2βR0 plus
    /// repulsion 72αR0³/(λd0)² (the repulsion acts in compression only; with λ < 1 from
    /// λd0 on, where its stiffness is that).
    pub fn max_pair_stiffness(&self, d0_min: f64) -> f64 {
        let d = self.options.repulsion_onset * d0_min;
        2.0 * self.beta * self.r0 + 72.0 * self.alpha * self.r0.powi(3) / (d * d)
    }

    /// Tensile failure threshold on d² (m²) of a bond of rest length `d0` (m) whose pair's
    /// contact distance is `contact` (m: 2R0, or R_i + R_j): `contact`² under Eq. 3,
    /// ((1 + ε_t)·d0)² under a bond strain.
    pub fn tension_cut2(&self, d0: f64, contact: f64) -> f64 {
        match self.options.tension {
            TensileCriterion::Contact => contact * contact,
            TensileCriterion::Strain(e) => {
                let c = (1.0 + e) * d0;
                c * c
            }
        }
    }
}

/// Precomputed constants of the pair interactions (see [`ModelParams::kernel`]).
#[derive(Clone, Copy, Debug)]
pub struct PairKernel {
    /// 2βR0 (N/m): spring stiffness.
    pub k_spring: f64,
    /// βR0 (N/m): spring energy prefactor.
    pub e_spring: f64,
    /// 12αR0³ (J): repulsion force prefactor.
    pub k_rep: f64,
    /// αR0³ (J): repulsion energy prefactor.
    pub e_rep: f64,
    /// γ² (dimensionless): compressive failure threshold is d² < γ²·d0².
    pub gamma_sq: f64,
    /// λ² (dimensionless): a pair that was bonded repels below d² < λ²·d0² (1: Eq. 1).
    pub onset_sq: f64,
    /// K = κβR0³ (J): the bond-angle springs' energy prefactor (0: none).
    pub k_angle: f64,
}

impl PairKernel {
    /// Spring force coefficient V_C'(d)/d (N/m) at distance `r` (with `inv_r` = 1/r).
    #[inline(always)]
    pub fn spring_coef(&self, d0: f64, inv_r: f64) -> f64 {
        self.k_spring * (1.0 - d0 * inv_r)
    }

    /// Spring energy V_C (J) at distance `r`.
    #[inline(always)]
    pub fn spring_energy(&self, d0: f64, r: f64) -> f64 {
        let dr = r - d0;
        self.e_spring * dr * dr
    }

    /// Repulsion force coefficient V_R'(d)/d (N/m) at squared distance `r2`, zero for
    /// d > d0. Needs no square root.
    #[inline(always)]
    pub fn repulsion_coef(&self, d0sq: f64, r2: f64) -> f64 {
        if r2 < d0sq {
            let s = d0sq / r2;
            let s3 = s * s * s;
            self.k_rep * (s3 - s3 * s3) / r2
        } else {
            0.0
        }
    }

    /// Repulsion energy V_R (J) at squared distance `r2`, zero for d > d0.
    #[inline(always)]
    pub fn repulsion_energy(&self, d0sq: f64, r2: f64) -> f64 {
        if r2 < d0sq {
            // (s³ − 1)² with s − 1 = (d0² − r²)/r², free of cancellation (see the kernel).
            let s = d0sq / r2;
            let t = (d0sq - r2) / r2;
            let t3 = t * (s * s + s + 1.0);
            self.e_rep * t3 * t3
        } else {
            0.0
        }
    }

    /// Whether an intact bond with rest length² `d0sq` and tensile threshold² `cut2`
    /// ((R_i + R_j)², 4R0² for one radius) fails at squared distance `r2`: tension
    /// d > R_i + R_j (Eq. 3) or compression d < γ·d0 (Eq. 4).
    #[inline(always)]
    pub fn fails(&self, d0sq: f64, r2: f64, cut2: f64) -> bool {
        r2 > cut2 || r2 < self.gamma_sq * d0sq
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ModelParams {
        ModelParams {
            alpha: 20e9,
            beta: 350e9,
            gamma: 0.9,
            r0: 1e-4,
            options: ModelOptions::PAPER,
        }
    }

    #[test]
    fn force_is_minus_energy_gradient_for_both_potentials() {
        let k = params().kernel();
        let d0 = 1.7e-4;
        for &r in &[1.2e-4, 1.5e-4, 1.69e-4, 1.75e-4, 1.95e-4] {
            let h = 1e-10;
            let de_s = (k.spring_energy(d0, r + h) - k.spring_energy(d0, r - h)) / (2.0 * h);
            let c_s = k.spring_coef(d0, 1.0 / r) * r;
            assert!(
                (de_s - c_s).abs() <= 1e-6 * c_s.abs().max(1.0),
                "spring at {r}"
            );
            let de_r = (k.repulsion_energy(d0 * d0, (r + h) * (r + h))
                - k.repulsion_energy(d0 * d0, (r - h) * (r - h)))
                / (2.0 * h);
            let c_r = k.repulsion_coef(d0 * d0, r * r) * r;
            assert!(
                (de_r - c_r).abs() <= 1e-5 * c_r.abs().max(1.0),
                "repulsion at {r}: {de_r} vs {c_r}"
            );
        }
    }

    #[test]
    fn both_potentials_vanish_at_rest_distance() {
        let k = params().kernel();
        let d0 = 1.7e-4;
        assert_eq!(k.spring_coef(d0, 1.0 / d0), 0.0);
        assert_eq!(k.repulsion_coef(d0 * d0, d0 * d0), 0.0);
        assert_eq!(k.repulsion_energy(d0 * d0, d0 * d0), 0.0);
    }

    /// Just inside the onset the repulsion energy is e_rep·(s³ − 1)² with s − 1 ≈
    /// 2·(1 − d/d0) tiny: it must keep its digits there (the expanded polynomial
    /// s⁶ − 2s³ + 1 cancels to round-off, 10 % wrong at a compression of 10⁻⁸).
    #[test]
    fn repulsion_energy_keeps_its_digits_at_the_onset() {
        let k = params().kernel();
        let d0 = 1.7e-4;
        for c in [1e-4, 1e-6, 1e-8] {
            let r = d0 * (1.0 - c);
            // s − 1 = (d0/r)² − 1 and s³ − 1 to second order in c.
            let t = 2.0 * c + 3.0 * c * c;
            let t3 = 3.0 * t + 3.0 * t * t;
            let expected = k.e_rep * t3 * t3;
            let got = k.repulsion_energy(d0 * d0, r * r);
            assert!(
                (got / expected - 1.0).abs() < 1e-6 + 20.0 * c,
                "compression {c}: {got} against {expected}"
            );
        }
    }

    #[test]
    fn repulsion_stiffness_matches_72_alpha_r0_cubed_over_d0_squared() {
        let p = params();
        let k = p.kernel();
        let d0 = 1.7e-4;
        let h = 1e-9;
        let f = |r: f64| k.repulsion_coef(d0 * d0, r * r) * r;
        let stiff = (f(d0 - h) - f(d0 - 2.0 * h)) / h;
        let expected = 72.0 * p.alpha * p.r0.powi(3) / (d0 * d0);
        assert!(
            (stiff - expected).abs() < 1e-3 * expected,
            "{stiff} vs {expected}"
        );
    }

    #[test]
    fn failure_thresholds() {
        let k = params().kernel();
        let d0 = 1.5e-4;
        let cut2 = (2.0e-4f64).powi(2);
        assert!(!k.fails(d0 * d0, d0 * d0, cut2));
        assert!(k.fails(d0 * d0, (2.0001e-4f64).powi(2), cut2));
        assert!(!k.fails(d0 * d0, (1.9999e-4f64).powi(2), cut2));
        assert!(k.fails(d0 * d0, (0.899 * d0).powi(2), cut2));
        assert!(!k.fails(d0 * d0, (0.901 * d0).powi(2), cut2));
    }

    #[test]
    fn validation_names_the_parameter() {
        let mut p = params();
        p.gamma = 1.0;
        assert!(p.validate().unwrap_err().to_string().contains("gamma"));
        let mut p = params();
        p.alpha = -1.0;
        assert!(p.validate().unwrap_err().to_string().contains("alpha"));
        let mut p = params();
        p.beta = 0.0;
        assert!(p.validate().unwrap_err().to_string().contains("beta"));
    }
}

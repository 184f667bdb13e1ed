//! The typed report sections of a material card: `targets`, `predicted`,
//! `relative_error`, `check` and `fit`. Each section is a struct, so that the fit writes
//! them and every reader (the CLI, the impact runner, the studies, the tests) reads them
//! through fields, never by string key.
//!
//! The file format is flat and its keys are sorted (for example `predicted` holds
//! `tensile_strength_pa` and `tensile_strength_pa_std`); the in-memory types group what
//! belongs together ([`MeanStd`], [`PerTarget`]) and convert to and from private flat
//! records at the serde boundary. A NaN (a Poisson's ratio the probe could not measure)
//! is written as `null` and read back as absent.

use crate::loading::LoadSpec;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A mean over realisations and its sample standard deviation (n − 1), in the quantity's
/// unit. One realisation has `std` = 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation.
    pub std: f64,
}

impl MeanStd {
    /// The coefficient of variation std/mean.
    pub fn cv(&self) -> f64 {
        self.std / self.mean
    }
}

impl From<(f64, f64)> for MeanStd {
    fn from((mean, std): (f64, f64)) -> Self {
        MeanStd { mean, std }
    }
}

/// One value per fitted target, in the order of [`crate::fit::TARGET_NAMES`]: E in
/// tension, E in compression, σt, σc.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PerTarget<T> {
    /// Young's modulus from the tension test.
    pub youngs_modulus_tension: T,
    /// Young's modulus from the compression test.
    pub youngs_modulus_compression: T,
    /// Tensile strength.
    pub tensile_strength: T,
    /// Compressive strength.
    pub compressive_strength: T,
}

impl<T: Copy> PerTarget<T> {
    /// From the values in [`crate::fit::TARGET_NAMES`] order.
    pub fn from_array(v: [T; 4]) -> Self {
        PerTarget {
            youngs_modulus_tension: v[0],
            youngs_modulus_compression: v[1],
            tensile_strength: v[2],
            compressive_strength: v[3],
        }
    }

    /// The values in [`crate::fit::TARGET_NAMES`] order.
    pub fn to_array(&self) -> [T; 4] {
        [
            self.youngs_modulus_tension,
            self.youngs_modulus_compression,
            self.tensile_strength,
            self.compressive_strength,
        ]
    }
}

/// The two strengths (size exponents of the size check).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Strengths {
    /// Tensile strength.
    pub tensile_strength: f64,
    /// Compressive strength.
    pub compressive_strength: f64,
}

/// `targets`: the material's target properties, as the fit read them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CardTargets {
    /// Full name and grade.
    pub name: String,
    /// Young's modulus (Pa).
    pub youngs_modulus_pa: f64,
    /// Tensile strength (Pa).
    pub tensile_strength_pa: f64,
    /// `tensile` or `flexural`: the test the tensile strength comes from.
    pub tensile_strength_kind: Option<String>,
    /// Compressive strength (Pa).
    pub compressive_strength_pa: f64,
    /// Density (kg/m³).
    pub density_kg_m3: f64,
    /// Poisson's ratio.
    pub poissons_ratio: f64,
    /// The target file, relative to the checkout (`materials/sic.json`).
    pub source: String,
}

impl CardTargets {
    /// E, σt, σc as the four fitted targets (E for both moduli), in Pa.
    pub fn values(&self) -> PerTarget<f64> {
        PerTarget::from_array([
            self.youngs_modulus_pa,
            self.youngs_modulus_pa,
            self.tensile_strength_pa,
            self.compressive_strength_pa,
        ])
    }
}

/// `predicted`: the card's predictions on the fit's own packings, mean ± std over the
/// realisations (moduli and strengths in Pa; Poisson's ratio from the elastic probe).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(from = "PredictedFile", into = "PredictedFile")]
pub struct Predicted {
    /// E_t, E_c, σt, σc (Pa).
    pub values: PerTarget<MeanStd>,
    /// Poisson's ratio in tension (absent in cards written without it, or not measured).
    pub poissons_ratio_tension: Option<MeanStd>,
    /// Poisson's ratio in compression.
    pub poissons_ratio_compression: Option<MeanStd>,
}

/// `relative_error`: prediction/target − 1 of each fitted target and of Poisson's ratio.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(from = "RelativeErrorFile", into = "RelativeErrorFile")]
pub struct RelativeError {
    /// E_t, E_c, σt, σc.
    pub values: PerTarget<f64>,
    /// Poisson's ratio in tension against the target ν.
    pub poissons_ratio_tension: Option<f64>,
    /// Poisson's ratio in compression against the target ν.
    pub poissons_ratio_compression: Option<f64>,
}

/// One prediction of a check: mean ± std on the check's packings and its change from the
/// card (mean/card − 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Checked {
    /// Mean ± std (Pa).
    pub value: MeanStd,
    /// mean/card − 1.
    pub change: f64,
}

/// The predictions of a check, per target.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(from = "CheckedFile", into = "CheckedFile")]
pub struct CheckPredicted(pub PerTarget<Checked>);

/// Per-realisation coefficients of variation of a check (E_c, σt, σc).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CheckCv {
    /// Of E_c.
    pub youngs_modulus_compression: f64,
    /// Of σt.
    pub tensile_strength: f64,
    /// Of σc.
    pub compressive_strength: f64,
}

/// `check`: the card on fresh seeds at `factor` × the fitted N (the size check), with the
/// fresh-seed check at the fitted N in `fresh_seeds`. Which predictions hold is decided
/// by the bar ([`crate::fit`]); the spread rule is reported beside it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CardCheck {
    /// Particles per realisation.
    pub n: usize,
    /// N / the fitted N (1 for the fresh-seed check).
    pub factor: usize,
    /// The packings' seeds (of the tension test; the compression test's are the first
    /// `compression_realizations` of them).
    pub seeds: Vec<u64>,
    /// Compression tests where fewer than `seeds` (absent: one per seed): the size check
    /// of the extended model runs ⌈K/√factor⌉ of them
    /// ([`crate::fit::size_check_compression_realizations`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compression_realizations: Option<usize>,
    /// Mean ± std and change from the card, per target.
    pub predicted: CheckPredicted,
    /// Per-realisation CVs (absent in cards written without them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cv: Option<CheckCv>,
    /// Whether each prediction holds.
    pub holds: PerTarget<bool>,
    /// Whether each prediction is within the bar.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within_bar: Option<PerTarget<bool>>,
    /// Whether |mean − card| ≤ 2·sqrt(std² + std²) (reported, not decisive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within_spread: Option<PerTarget<bool>>,
    /// The rule, in words.
    pub rule: String,
    /// Wall time of the check (s).
    pub seconds: f64,
    /// Size check only: σ ∝ N^x at a fixed specimen size, from the fresh-seed means at N.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_exponent: Option<Strengths>,
    /// Size check only: the fresh-seed check at the fitted N.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fresh_seeds: Option<Box<CardCheck>>,
    /// Poisson's ratio of the check's tests against the card's (absent in cards written
    /// without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poissons_ratio: Option<PoissonCheck>,
    /// The stop fraction of the check's tests where it differs from the fit's
    /// (`fit.load`): the size check of the extended model stops at
    /// 1 − (1 − f)/√factor of the peak ([`crate::fit::size_check_stop_fraction`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_fraction: Option<f64>,
}

/// `check.poissons_ratio`: the elastic probes' Poisson's ratio (dimensionless) on a
/// check's packings, per test, against the card's (the fitted packings').
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PoissonCheck {
    /// Mean ν of the tension tests.
    pub tension: f64,
    /// Standard deviation of ν in tension over the check's realisations.
    pub tension_std: f64,
    /// Change of ν in tension from the card: mean/card − 1.
    pub tension_change: f64,
    /// Mean ν of the compression tests.
    pub compression: f64,
    /// Standard deviation of ν in compression.
    pub compression_std: f64,
    /// Change of ν in compression from the card: mean/card − 1.
    pub compression_change: f64,
    /// Whether both changes are within the check's tolerance (the bar of E_t, E_c, σt).
    pub holds: bool,
}

/// `fit.start`: the chart's starting point.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FitStart {
    /// Packing fraction Θ.
    pub theta: f64,
    /// α/β.
    pub alpha_over_beta: f64,
    /// γ.
    pub gamma: f64,
    /// Bond strain ε_t of the extended model's tensile criterion.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensile_strain: Option<f64>,
}

/// `fit.load`: the settings of the calibration's quasi-static tests (a test without
/// them runs with the defaults).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FitLoads {
    /// The tension test.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tension: Option<LoadSpec>,
    /// The compression test (its `platens` are the card's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compression: Option<LoadSpec>,
}

/// `fit`: how the card was fitted. The calibration writes every field; in a hand-written
/// card any may be left out (numbers default to 0, lists to empty), so that a card can
/// give its test settings (`load`) alone.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct FitRecord {
    /// Particles per realisation.
    pub n: usize,
    /// Particles asked for (the packing may hold a few more or fewer).
    pub n_requested: usize,
    /// Realisations per evaluation.
    pub realizations: usize,
    /// Seed of the first realisation.
    pub seed: u64,
    /// Accuracy level (`quick`, `standard`, `precise`).
    pub accuracy: crate::fit::Accuracy,
    /// Quasi-static tests run.
    pub simulations: usize,
    /// Shapes refused because a test failed numerically.
    pub refused_shapes: Vec<String>,
    /// Evaluations of the objective.
    pub evaluations: usize,
    /// Search iterations (secant steps, then Nelder-Mead iterations where the secant
    /// search handed over).
    pub iterations: u64,
    /// Whether γ was a free parameter.
    pub fit_gamma: bool,
    /// Whether Θ was held at the chart's value.
    pub fix_theta: bool,
    /// Tension tests whose stress fell after its peak.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tension_peaks_reached: Option<usize>,
    /// Mean strain at the tension tests' highest stress.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tension_strain_at_peak: Option<f64>,
    /// Wall time of the fit and its checks (s).
    pub seconds: f64,
    /// Wall time of the fit without its checks (s).
    pub fit_seconds: f64,
    /// Side of the square (cube) calibration sample (m).
    pub sample_size_m: f64,
    /// Weight of each target in the objective.
    pub weights: PerTarget<f64>,
    /// The objective, in words.
    pub objective: String,
    /// The objective at the card.
    pub objective_value: f64,
    /// The chart's starting point.
    pub start: FitStart,
    /// The free parameters of the search (absent in cards written without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free: Option<Vec<String>>,
    /// The card's α/β.
    pub alpha_over_beta: f64,
    /// The quasi-static tests' settings.
    pub load: FitLoads,
}

// The file's flat records. Field order does not matter: the card writes its sections
// with sorted keys (see `MaterialCard`).

/// `predicted` as written: mean and standard deviation of each quantity.
#[derive(Clone, Copy, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct PredictedFile {
    /// Mean Young's modulus in tension over the realisations (Pa).
    youngs_modulus_tension_pa: f64,
    /// Standard deviation of the Young's modulus in tension (Pa).
    youngs_modulus_tension_pa_std: f64,
    /// Mean Young's modulus in compression over the realisations (Pa).
    youngs_modulus_compression_pa: f64,
    /// Standard deviation of the Young's modulus in compression (Pa).
    youngs_modulus_compression_pa_std: f64,
    /// Mean tensile strength over the realisations (Pa).
    tensile_strength_pa: f64,
    /// Standard deviation of the tensile strength (Pa).
    tensile_strength_pa_std: f64,
    /// Mean compressive strength over the realisations (Pa).
    compressive_strength_pa: f64,
    /// Standard deviation of the compressive strength (Pa).
    compressive_strength_pa_std: f64,
    /// Mean Poisson's ratio in tension.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    poissons_ratio_tension: Option<f64>,
    /// Standard deviation of the Poisson's ratio in tension.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    poissons_ratio_tension_std: Option<f64>,
    /// Mean Poisson's ratio in compression.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    poissons_ratio_compression: Option<f64>,
    /// Standard deviation of the Poisson's ratio in compression.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    poissons_ratio_compression_std: Option<f64>,
}

fn pair(m: Option<f64>, s: Option<f64>) -> Option<MeanStd> {
    Some(MeanStd { mean: m?, std: s? })
}

impl From<PredictedFile> for Predicted {
    fn from(f: PredictedFile) -> Self {
        Predicted {
            values: PerTarget::from_array([
                (f.youngs_modulus_tension_pa, f.youngs_modulus_tension_pa_std).into(),
                (
                    f.youngs_modulus_compression_pa,
                    f.youngs_modulus_compression_pa_std,
                )
                    .into(),
                (f.tensile_strength_pa, f.tensile_strength_pa_std).into(),
                (f.compressive_strength_pa, f.compressive_strength_pa_std).into(),
            ]),
            poissons_ratio_tension: pair(f.poissons_ratio_tension, f.poissons_ratio_tension_std),
            poissons_ratio_compression: pair(
                f.poissons_ratio_compression,
                f.poissons_ratio_compression_std,
            ),
        }
    }
}

impl From<Predicted> for PredictedFile {
    fn from(p: Predicted) -> Self {
        let v = p.values;
        PredictedFile {
            youngs_modulus_tension_pa: v.youngs_modulus_tension.mean,
            youngs_modulus_tension_pa_std: v.youngs_modulus_tension.std,
            youngs_modulus_compression_pa: v.youngs_modulus_compression.mean,
            youngs_modulus_compression_pa_std: v.youngs_modulus_compression.std,
            tensile_strength_pa: v.tensile_strength.mean,
            tensile_strength_pa_std: v.tensile_strength.std,
            compressive_strength_pa: v.compressive_strength.mean,
            compressive_strength_pa_std: v.compressive_strength.std,
            poissons_ratio_tension: p.poissons_ratio_tension.map(|x| x.mean),
            poissons_ratio_tension_std: p.poissons_ratio_tension.map(|x| x.std),
            poissons_ratio_compression: p.poissons_ratio_compression.map(|x| x.mean),
            poissons_ratio_compression_std: p.poissons_ratio_compression.map(|x| x.std),
        }
    }
}

/// `relative_error` as written.
#[derive(Clone, Copy, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct RelativeErrorFile {
    /// Young's modulus in tension: prediction/target − 1.
    youngs_modulus_tension: f64,
    /// Young's modulus in compression: prediction/target − 1.
    youngs_modulus_compression: f64,
    /// Tensile strength: prediction/target − 1.
    tensile_strength: f64,
    /// Compressive strength: prediction/target − 1.
    compressive_strength: f64,
    /// Poisson's ratio in tension: prediction/target − 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    poissons_ratio_tension: Option<f64>,
    /// Poisson's ratio in compression: prediction/target − 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    poissons_ratio_compression: Option<f64>,
}

impl From<RelativeErrorFile> for RelativeError {
    fn from(f: RelativeErrorFile) -> Self {
        RelativeError {
            values: PerTarget::from_array([
                f.youngs_modulus_tension,
                f.youngs_modulus_compression,
                f.tensile_strength,
                f.compressive_strength,
            ]),
            poissons_ratio_tension: f.poissons_ratio_tension,
            poissons_ratio_compression: f.poissons_ratio_compression,
        }
    }
}

impl From<RelativeError> for RelativeErrorFile {
    fn from(r: RelativeError) -> Self {
        let [e_t, e_c, s_t, s_c] = r.values.to_array();
        RelativeErrorFile {
            youngs_modulus_tension: e_t,
            youngs_modulus_compression: e_c,
            tensile_strength: s_t,
            compressive_strength: s_c,
            poissons_ratio_tension: r.poissons_ratio_tension,
            poissons_ratio_compression: r.poissons_ratio_compression,
        }
    }
}

/// A check's `predicted` as written.
#[derive(Clone, Copy, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct CheckedFile {
    /// Mean Young's modulus in tension on the check's packings (Pa).
    youngs_modulus_tension_pa: f64,
    /// Standard deviation of the Young's modulus in tension (Pa).
    youngs_modulus_tension_pa_std: f64,
    /// Change of the Young's modulus in tension from the card: mean/card − 1.
    youngs_modulus_tension_change: f64,
    /// Mean Young's modulus in compression on the check's packings (Pa).
    youngs_modulus_compression_pa: f64,
    /// Standard deviation of the Young's modulus in compression (Pa).
    youngs_modulus_compression_pa_std: f64,
    /// Change of the Young's modulus in compression from the card: mean/card − 1.
    youngs_modulus_compression_change: f64,
    /// Mean tensile strength on the check's packings (Pa).
    tensile_strength_pa: f64,
    /// Standard deviation of the tensile strength (Pa).
    tensile_strength_pa_std: f64,
    /// Change of the tensile strength from the card: mean/card − 1.
    tensile_strength_change: f64,
    /// Mean compressive strength on the check's packings (Pa).
    compressive_strength_pa: f64,
    /// Standard deviation of the compressive strength (Pa).
    compressive_strength_pa_std: f64,
    /// Change of the compressive strength from the card: mean/card − 1.
    compressive_strength_change: f64,
}

impl From<CheckedFile> for CheckPredicted {
    fn from(f: CheckedFile) -> Self {
        let c = |mean, std, change| Checked {
            value: MeanStd { mean, std },
            change,
        };
        CheckPredicted(PerTarget::from_array([
            c(
                f.youngs_modulus_tension_pa,
                f.youngs_modulus_tension_pa_std,
                f.youngs_modulus_tension_change,
            ),
            c(
                f.youngs_modulus_compression_pa,
                f.youngs_modulus_compression_pa_std,
                f.youngs_modulus_compression_change,
            ),
            c(
                f.tensile_strength_pa,
                f.tensile_strength_pa_std,
                f.tensile_strength_change,
            ),
            c(
                f.compressive_strength_pa,
                f.compressive_strength_pa_std,
                f.compressive_strength_change,
            ),
        ]))
    }
}

impl From<CheckPredicted> for CheckedFile {
    fn from(CheckPredicted(p): CheckPredicted) -> Self {
        let [e_t, e_c, s_t, s_c] = p.to_array();
        CheckedFile {
            youngs_modulus_tension_pa: e_t.value.mean,
            youngs_modulus_tension_pa_std: e_t.value.std,
            youngs_modulus_tension_change: e_t.change,
            youngs_modulus_compression_pa: e_c.value.mean,
            youngs_modulus_compression_pa_std: e_c.value.std,
            youngs_modulus_compression_change: e_c.change,
            tensile_strength_pa: s_t.value.mean,
            tensile_strength_pa_std: s_t.value.std,
            tensile_strength_change: s_t.change,
            compressive_strength_pa: s_c.value.mean,
            compressive_strength_pa_std: s_c.value.std,
            compressive_strength_change: s_c.change,
        }
    }
}

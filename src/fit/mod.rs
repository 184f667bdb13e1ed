//! Calibration: `dem-fit --material M` fits α, β, γ and the packing Θ so that the model
//! reproduces a material's Young's modulus, tensile strength and compressive strength.
//!
//! Stages:
//! 1. **Packing and start point** from the charted reachable region ([`chart`]), scored
//!    with the closed-form stress scale at no simulation cost (2D, and 3D bidisperse; for
//!    a 3D protocol without a chart a small grid is simulated).
//! 2. **Nelder-Mead** (argmin) over ln α/β (from a chart, its Θ is kept unless
//!    `fix_theta` is off; from a simulated grid: over Θ and ln α/β), and γ with
//!    `fit_gamma`. Each evaluation runs the
//!    tension and the compression test on K packings with fixed seeds (common random
//!    numbers, so the objective is a deterministic function of the shape), at a reference
//!    β; β itself is the closed-form optimum ([`objective::scale`]).
//! 3. **Verification**: the best shape is rerun at the card's own α and β, so that the
//!    card's predictions are exactly what `dem-fit curve --card` computes for the same
//!    seeds and N. Targets still more than 5 % off are listed in `out_of_reach`, with
//!    the chart's reachable range as the reason.
//!
//! With model options that have a bond strain ([`FitOptions::model`], `--model
//! extended`), stage 1 is the start the measured slopes give ([`OPTIONS_STRAIN_SLOPE`],
//! [`OPTIONS_GAMMA_SLOPE`]) at Θ = [`OPTIONS_THETA`] and α/β = [`OPTIONS_ALPHA_OVER_BETA`],
//! and stage 2 moves ln ε_t and ln(1 − γ); the other stages are the same.

pub mod chart;
mod history;
pub mod objective;

use crate::card::{
    CardCheck, CardPacking, CardTargets, CheckCv, CheckPredicted, Checked, FitLoads, FitRecord,
    FitStart, MaterialCard, MeanStd, PerTarget, Predicted, RelativeError, Strengths,
};
use crate::dim::Vector;
use crate::error::{DemError, Result};
use crate::io::write_json;
use crate::loading::{self, Curve, LoadSpec, TestKind};
use crate::material::MaterialTargets;
use crate::model::{ModelOptions, TensileCriterion};
use crate::packing::{Packing, PackingSpec, Protocol, Shape};
use argmin::core::observers::ObserverMode;
use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use history::{History, Row};
use objective::{Scaled, TARGET_NAMES, Weights, scale, target_values};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The reference β (Pa) of the shape evaluations (any value gives the same shape).
pub const BETA_REF: f64 = crate::model::REFERENCE_BETA_PA;

/// The default packing protocol of a fit (docs/calibration.md, "Calibration": chosen by
/// measurement in 2D and in 3D): the unordered network of the bidisperse quench.
pub const DEFAULT_PROTOCOL: Protocol = Protocol::Bidisperse {
    radius_ratio: crate::packing::DEFAULT_RADIUS_RATIO,
};

/// The default packing protocol of a fit in `dim` dimensions: [`DEFAULT_PROTOCOL`] in 2D
/// and in 3D. In 3D the relaxed quench of monodisperse spheres is unordered too, but its
/// σc/σt is 2.3-2.6 (Θ 0.8-0.9, α/β 1-30, frictionless platens, 8 seeds), against
/// 5.9-8.7 for the bidisperse one at Θ 2.0-3.0 and the ceramics' 7-12.
pub fn default_protocol(_dim: usize) -> Protocol {
    DEFAULT_PROTOCOL
}

/// The force tolerance f_tol/(βR0²) of a fit's tests on the bidisperse packing. Against
/// the tests' default 2·10⁻⁴ it changes no mean strength of the three ceramic cards by
/// more than about one standard error (8 paired seeds each: SiC 0.00 / +0.01 %, Al₂O₃
/// −0.05 / +0.02 %, AlON −0.09 / +0.47 ± 0.42 % in σt / σc) and E not at all (the elastic
/// probe has its own tolerance), with 33-53 % fewer FIRE iterations
/// (docs/calibration.md, "`dem-fit study paired`").
pub const BIDISPERSE_F_TOL_REL: f64 = 1e-3;

/// The default force tolerance f_tol/(βR0²) of a fit's tests for a protocol:
/// [`BIDISPERSE_F_TOL_REL`] on the bidisperse packing, where it was measured, and the
/// tests' default ([`LoadSpec::new`]) on the others.
pub fn default_f_tol_rel(protocol: Protocol) -> f64 {
    match protocol {
        Protocol::Bidisperse { .. } => BIDISPERSE_F_TOL_REL,
        _ => LoadSpec::new(TestKind::Tension).f_tol_rel,
    }
}

/// A target is reached when its relative error is within this.
pub const REACH_TOLERANCE: f64 = 0.05;

/// Cost of a shape whose packing is not a rigid solid or cannot be made.
const PENALTY_NOT_RIGID: f64 = 50.0;

/// Cost of a shape outside the bounds (plus the distance to them).
const PENALTY_OUT_OF_BOUNDS: f64 = 100.0;

/// Accuracy levels of the fit (docs/calibration.md, "Calibration", has their measured cost and error).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Accuracy {
    /// N = 800, 2 realisations, the charted start alone (no Nelder-Mead), no checks: a
    /// first look in about 16 s (SiC on 2 cores). Its card is the chart's point with the
    /// closed-form β; on fresh packings SiC's was 8 % off in σc and its E_c failed the
    /// fresh-seed bar (docs/performance.md, "What each accuracy level buys").
    Quick,
    /// N = 800, 8 realisations, ≤ 8 iterations, fresh-seed and size checks (8
    /// realisations each, at N and 4 N). The checks cost about 400 s (SiC, 8 packings each),
    /// and 8 realisations instead of 4 add 140 s to the fit but halve the error on fresh
    /// packings (SiC: worst of E_c, σt, σc 3.5 % against 7.6 %), so the default has 8.
    #[default]
    Standard,
    /// N = 800, 16 realisations, ≤ 15 iterations, checks on 16 fresh packings at N and
    /// 4 N: means with 1/√2 of `standard`'s standard error, for about 1.7 × its time.
    Precise,
}

/// What an accuracy level sets.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AccuracySettings {
    /// Particles per sample.
    pub n: usize,
    /// Realisations (packing seeds) per evaluation.
    pub realizations: usize,
    /// Nelder-Mead iteration limit.
    pub max_iters: u64,
    /// Size check at this many times N (0: none).
    pub check_factor: usize,
}

impl Accuracy {
    /// Parses `quick`, `standard` or `precise`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "quick" => Ok(Accuracy::Quick),
            "standard" => Ok(Accuracy::Standard),
            "precise" => Ok(Accuracy::Precise),
            _ => Err(DemError::invalid(
                "--accuracy",
                s,
                "quick, standard or precise",
            )),
        }
    }

    /// The level's name.
    pub fn name(self) -> &'static str {
        match self {
            Accuracy::Quick => "quick",
            Accuracy::Standard => "standard",
            Accuracy::Precise => "precise",
        }
    }

    /// The level's settings.
    pub fn settings(self) -> AccuracySettings {
        match self {
            Accuracy::Quick => AccuracySettings {
                n: 800,
                realizations: 2,
                max_iters: 0,
                check_factor: 0,
            },
            Accuracy::Standard => AccuracySettings {
                n: 800,
                realizations: 8,
                max_iters: 8,
                check_factor: 4,
            },
            Accuracy::Precise => AccuracySettings {
                n: 800,
                realizations: 16,
                max_iters: 15,
                check_factor: 4,
            },
        }
    }
}

/// Options of a fit.
#[derive(Clone, Debug)]
pub struct FitOptions {
    /// The material's targets.
    pub material: MaterialTargets,
    /// Dimension (2 or 3).
    pub dim: usize,
    /// Accuracy level.
    pub accuracy: Accuracy,
    /// Overrides of the level's settings.
    pub n: Option<usize>,
    /// Override of the level's realisations.
    pub realizations: Option<usize>,
    /// Override of the level's iteration limit.
    pub max_iters: Option<u64>,
    /// Seed of the first realisation (the others use seed + 1, …).
    pub seed: u64,
    /// Packing protocol of the calibration samples (2D: it picks the bundled chart).
    pub protocol: Protocol,
    /// Target weights.
    pub weights: Weights,
    /// Output folder (fits/).
    pub out: PathBuf,
    /// Edge length of the square or cubic sample (m).
    pub size: f64,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Size check: rerun the card with this many times N on fresh seeds (0 = skip; None:
    /// the level's).
    pub check_factor: Option<usize>,
    /// Put γ into the simplex. By default γ comes from stage 1 (the chart), since
    /// uniaxial tests hardly depend on it (docs/calibration.md, "Calibration").
    pub fit_gamma: bool,
    /// Keep Θ at the chart's value (the packing is then chosen from the chart alone,
    /// and the simplex moves α/β, and γ with `fit_gamma`). A change of Θ makes new
    /// packings, so a simplex that moves Θ can pick the packings that happen to fit;
    /// measured on 16 fresh packings, moving Θ fits no better and costs twice the
    /// evaluations (docs/calibration.md, "Calibration"). A 3D protocol without a chart
    /// always has Θ in the simplex: its simulated start grid is three values of Θ wide.
    pub fix_theta: bool,
    /// Force tolerance f_tol/(βR0²) of the tests (None: [`default_f_tol_rel`]); the card
    /// records it in `fit.load`, and `dem-fit curve --card` uses it.
    pub f_tol_rel: Option<f64>,
    /// The model: [`ModelOptions::PAPER`] (the paper's Eqs. 1-4: the fit moves α/β from
    /// the bundled chart), or options with a bond strain ε_t, whose ε_t (the start's
    /// value is ignored) and γ the fit moves at Θ = [`OPTIONS_THETA`] and α/β =
    /// [`OPTIONS_ALPHA_OVER_BETA`], keeping λ and κ. Options under Eq. 3 are refused.
    pub model: ModelOptions,
}

/// Which shape parameters the simplex moves; the others keep the start's values.
///
/// A fit of the paper's model moves ln α/β (and Θ, γ as asked). A fit of model options
/// with a bond strain ([`FitOptions::model`]) moves ln ε_t and ln(1 − γ) at the fixed
/// packing and α/β of [`OPTIONS_THETA`] and [`OPTIONS_ALPHA_OVER_BETA`]: there σt/E
/// follows ε_t and σc/E follows 1 − γ, nearly in proportion.
#[derive(Clone, Copy, Debug)]
struct Free {
    theta: bool,
    ratio: bool,
    gamma: bool,
    strain: bool,
}

impl Free {
    /// Whether γ's coordinate is ln(1 − γ) (the options' fit) rather than γ.
    fn log_gamma(self) -> bool {
        self.strain
    }
}

/// The bidisperse packing fraction Θ of a fit of model options. At Θ = 1.2 with
/// λ = 0.97, κ = 0.1 and α/β = 4 a hand-placed SiC card matched E, σt and σc within 5 %
/// with σc's scatter at 1-3 % per realisation and no size effect from N = 800 to 3200
/// (docs/model.md, "Model options beyond the paper").
pub const OPTIONS_THETA: f64 = 1.2;

/// α/β of a fit of model options: with λ < 1 the repulsion acts only beyond a bond's
/// 3 % compression, and α/β between 4 and 30 changes σc/σt by about 1 %
/// (docs/model.md, "What the options reach").
pub const OPTIONS_ALPHA_OVER_BETA: f64 = 4.0;

/// The start of a 2D fit of model options: ε_t = (σt/E)/this. Measured on the SiC trial
/// card (Θ 1.2, λ 0.97, κ 0.1, ε_t 1.05·10⁻³, 8 seeds): σt/E = 7.34·10⁻⁴.
pub const OPTIONS_STRAIN_SLOPE: f64 = 0.70;

/// The start of a 2D fit of model options: 1 − γ = (σc/E)/this. Measured on the SiC trial
/// card (γ 0.988, 8 seeds): σc/E = 8.77·10⁻³.
pub const OPTIONS_GAMMA_SLOPE: f64 = 0.73;

/// The start of a 3D fit of model options: ε_t = (σt/E)/this. Measured with the SiC
/// extended card (`fits/extended/sic.json`) in 3D at N = 800, one realisation.
pub const OPTIONS_STRAIN_SLOPE_3D: f64 = 0.84;

/// The start of a 3D fit of model options: 1 − γ = (σc/E)/this, measured as
/// [`OPTIONS_STRAIN_SLOPE_3D`].
pub const OPTIONS_GAMMA_SLOPE_3D: f64 = 0.76;

/// The slopes (σt/E per ε_t, σc/E per 1 − γ) a fit of options starts from in `dim`.
pub fn options_slopes(dim: usize) -> (f64, f64) {
    if dim == 3 {
        (OPTIONS_STRAIN_SLOPE_3D, OPTIONS_GAMMA_SLOPE_3D)
    } else {
        (OPTIONS_STRAIN_SLOPE, OPTIONS_GAMMA_SLOPE)
    }
}

/// The card's checks run at least this many realisations (fresh seeds).
pub const CHECK_MIN_REALIZATIONS: usize = 8;
/// The bar of a check: a mean on fresh seeds within this fraction of the card's
/// prediction.
pub const CHECK_TOLERANCE: f64 = 0.10;
/// The bar of the fresh-seed check: per-realisation coefficient of variation of σc.
pub const CHECK_MAX_CV: f64 = 0.10;
/// The bar of the size check: σc may fall with N no faster than weakest-link scaling with
/// this Weibull modulus, σc ∝ N^(−1/m) at a fixed specimen size (13 % per 4× N).
pub const WEIBULL_MIN: f64 = 10.0;

/// Seeds of the size check start here (fresh: the fit uses seed, seed + 1, …).
pub const CHECK_SEED_OFFSET: u64 = 1000;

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
    fn to_vec(self, free: Free) -> Vec<f64> {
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
    fn from_slice(p: &[f64], free: Free, base: ShapeParams) -> Self {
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
    fn key(self) -> [u64; 4] {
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
struct Bounds {
    theta: [f64; 2],
    ln_ratio: [f64; 2],
    gamma: [f64; 2],
    /// ln ε_t.
    ln_strain: [f64; 2],
}

impl Bounds {
    /// Distance outside the bounds (0 inside).
    fn excess(&self, s: &ShapeParams) -> f64 {
        let out = |v: f64, [a, b]: [f64; 2]| (a - v).max(0.0) + (v - b).max(0.0);
        out(s.theta, self.theta)
            + out(s.alpha_over_beta.ln(), self.ln_ratio)
            + out(s.gamma, self.gamma)
            + s.tensile_strain
                .map_or(0.0, |e| out(e.ln(), self.ln_strain))
    }
}

/// The results of one shape at one β: per realisation, E_t, E_c, σt, σc (Pa) and the
/// two curves.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The shape.
    pub shape: ShapeParams,
    /// β (Pa) it ran at.
    pub beta: f64,
    /// E_t, E_c, σt, σc (Pa) of each realisation.
    pub samples: Vec<[f64; 4]>,
    /// Tension and compression curve of each realisation.
    pub curves: Vec<(Curve, Curve)>,
}

impl Evaluation {
    /// Means and sample standard deviations over realisations (Pa).
    pub fn mean_std(&self) -> ([f64; 4], [f64; 4]) {
        let mut m = [0.0; 4];
        let mut s = [0.0; 4];
        for k in 0..4 {
            let v: Vec<f64> = self.samples.iter().map(|x| x[k]).collect();
            (m[k], s[k]) = crate::app::curve::mean_std(&v);
        }
        (m, s)
    }
}

/// State shared by the objective, the observer and the driver.
struct Shared<const D: usize> {
    n: usize,
    realizations: usize,
    seed: u64,
    protocol: Protocol,
    size: f64,
    density: f64,
    targets: [f64; 4],
    weights: Weights,
    bounds: Bounds,
    /// The tension and compression test settings.
    load: [LoadSpec; 2],
    /// The model options (a shape's ε_t replaces their tensile criterion).
    model: ModelOptions,
    packings: Mutex<HashMap<(u64, u64), Arc<Packing<D>>>>,
    memo: Mutex<HashMap<[u64; 4], Option<Scaled>>>,
    simulations: AtomicUsize,
    evaluations: AtomicUsize,
    start: Instant,
    bar: Option<indicatif::ProgressBar>,
    best: Mutex<f64>,
    /// Shapes the search refused because a test of theirs failed numerically (see
    /// [`refusal`]), in plain words.
    refused: Mutex<Vec<String>>,
}

/// Whether an evaluation's error only refuses its shape: a numerical failure of one
/// quasi-static test (a relaxation that diverged, or the blow-up guard) marks that shape
/// infeasible for the search, as a packing that is not rigid does, and the fit goes on;
/// every other error (files, settings) stops the fit. The fitted shape itself is rerun
/// in stage 3, where any error stops the fit, so a card never rests on a failed test.
fn refusal(e: DemError) -> std::result::Result<String, DemError> {
    match e {
        DemError::Numerical(msg) => Ok(msg),
        e => Err(e),
    }
}

impl<const D: usize> Shared<D> {
    /// The packing of (Θ, seed), made once.
    fn packing(&self, theta: f64, seed: u64) -> Result<Arc<Packing<D>>> {
        let key = (theta.to_bits(), seed);
        if let Some(p) = self
            .packings
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&key)
        {
            return Ok(p.clone());
        }
        let size = Vector::<D>::repeat(self.size);
        let spec = PackingSpec {
            theta,
            protocol: self.protocol,
            seed,
        };
        let p = Arc::new(Packing::<D>::generate(
            &Shape::sized_box(size),
            self.n,
            &spec,
        )?);
        p.check_rigid()?;
        self.packings
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key, p.clone());
        Ok(p)
    }

    /// Runs both tests on every realisation at (shape, β). None when the packing is not
    /// a rigid solid or cannot be made.
    fn evaluate(&self, shape: ShapeParams, beta: f64) -> Result<Option<Evaluation>> {
        let tasks: Vec<(usize, TestKind)> = (0..self.realizations)
            .flat_map(|k| [TestKind::Tension, TestKind::Compression].map(|t| (k, t)))
            .collect();
        let size = Vector::<D>::repeat(self.size);
        let runs: Vec<Result<Option<Curve>>> = tasks
            .par_iter()
            .map(|&(k, kind)| {
                let p = match self.packing(shape.theta, self.seed + k as u64) {
                    Ok(p) => p,
                    Err(DemError::NotRigid { .. } | DemError::Packing(_)) => return Ok(None),
                    Err(e) => return Err(e),
                };
                let mut sys = p.to_system_with(
                    shape.alpha_over_beta * beta,
                    beta,
                    shape.gamma,
                    self.density,
                    shape.options(self.model),
                )?;
                let load = &self.load[usize::from(kind == TestKind::Compression)];
                let c = loading::run(&mut sys, Vector::<D>::zeros(), size, load)?;
                self.simulations.fetch_add(1, Ordering::Relaxed);
                Ok(Some(c))
            })
            .collect();
        let mut curves: Vec<Option<Curve>> = Vec::new();
        for r in runs {
            curves.push(r?);
        }
        if curves.iter().any(|c| c.is_none()) {
            return Ok(None);
        }
        // Tasks come in (tension, compression) pairs per realisation: move them, no copy.
        let mut it = curves.into_iter().flatten();
        let mut samples = Vec::new();
        let mut pairs = Vec::new();
        while let (Some(t), Some(c)) = (it.next(), it.next()) {
            let (st, sc) = (loading::analyse(&t), loading::analyse(&c));
            samples.push([
                st.youngs_modulus_pa,
                sc.youngs_modulus_pa,
                st.strength_pa,
                sc.strength_pa,
            ]);
            pairs.push((t, c));
        }
        Ok(Some(Evaluation {
            shape,
            beta,
            samples,
            curves: pairs,
        }))
    }

    /// The objective of a shape (memoised): the closed-form scale and its cost.
    fn score(&self, shape: ShapeParams) -> Result<Option<Scaled>> {
        if let Some(s) = self
            .memo
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&shape.key())
        {
            return Ok(*s);
        }
        let s = match self.evaluate(shape, BETA_REF) {
            Ok(ev) => ev.and_then(|ev| {
                let (m, _) = ev.mean_std();
                scale(&m.map(|v| v / BETA_REF), &self.targets, &self.weights)
            }),
            Err(e) => {
                let msg = refusal(e)?;
                self.refused
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(format!(
                        "Θ = {:.5}, α/β = {:.4}, γ = {:.5}{}: {msg}",
                        shape.theta,
                        shape.alpha_over_beta,
                        shape.gamma,
                        shape
                            .tensile_strain
                            .map_or(String::new(), |e| format!(", ε_t = {e:.4e}"))
                    ));
                None
            }
        };
        self.memo
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(shape.key(), s);
        let n = self.evaluations.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(s) = s {
            let mut b = self.best.lock().unwrap_or_else(|e| e.into_inner());
            *b = b.min(s.cost);
        }
        if let Some(bar) = &self.bar {
            bar.set_position(n as u64);
            bar.set_message(format!(
                "best J = {:.4}, {} simulations",
                *self.best.lock().unwrap_or_else(|e| e.into_inner()),
                self.simulations.load(Ordering::Relaxed)
            ));
        }
        Ok(s)
    }

    fn row(&self, stage: &str, iter: u64, shape: ShapeParams, s: Option<Scaled>) -> Row {
        Row {
            stage: stage.to_string(),
            iteration: iter,
            evaluations: self.evaluations.load(Ordering::Relaxed),
            simulations: self.simulations.load(Ordering::Relaxed),
            seconds: self.start.elapsed().as_secs_f64(),
            shape,
            scaled: s,
        }
    }
}

/// The argmin problem: cost of a shape vector [Θ, ln α/β, γ] (the free ones), with the
/// start's values of the others.
struct Problem<const D: usize>(Arc<Shared<D>>, Free, ShapeParams);

impl<const D: usize> CostFunction for Problem<D> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        let shape = ShapeParams::from_slice(p, self.1, self.2);
        let excess = self.0.bounds.excess(&shape);
        if excess > 0.0 || !p.iter().all(|v| v.is_finite()) {
            return Ok(PENALTY_OUT_OF_BOUNDS + excess);
        }
        match self.0.score(shape) {
            Ok(Some(s)) => Ok(s.cost),
            Ok(None) => Ok(PENALTY_NOT_RIGID),
            Err(e) => Err(argmin::core::Error::msg(e.to_string())),
        }
    }
}

/// The observer: one history row per Nelder-Mead iteration (the best shape so far),
/// written to the history CSV at once, so that a killed fit leaves a complete history.
struct Observer<const D: usize> {
    shared: Arc<Shared<D>>,
    history: Arc<Mutex<History>>,
    free: Free,
    base: ShapeParams,
}

type NmState = argmin::core::IterState<Vec<f64>, (), (), (), (), f64>;

impl<const D: usize> Observer<D> {
    /// Appends the best shape of `state` to the history and rewrites the file.
    fn record(
        &mut self,
        state: &NmState,
        stage: &str,
    ) -> std::result::Result<(), argmin::core::Error> {
        let Some(p) = state.get_best_param() else {
            return Ok(());
        };
        let shape = ShapeParams::from_slice(p, self.free, self.base);
        let s = self
            .shared
            .memo
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&shape.key())
            .copied()
            .flatten();
        let row = self.shared.row(stage, state.get_iter(), shape, s);
        let mut h = self.history.lock().unwrap_or_else(|e| e.into_inner());
        h.push(row);
        h.write()
            .map_err(|e| argmin::core::Error::msg(e.to_string()))
    }
}

impl<const D: usize> argmin::core::observers::Observe<NmState> for Observer<D> {
    /// The initial simplex, evaluated.
    fn observe_init(
        &mut self,
        _name: &str,
        state: &NmState,
        _kv: &argmin::core::KV,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.record(state, "simplex")
    }

    fn observe_iter(
        &mut self,
        state: &NmState,
        _kv: &argmin::core::KV,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.record(state, "nelder-mead")
    }
}

/// What a fit produced.
#[derive(Clone, Debug)]
pub struct FitResult {
    /// The card (also written to `DIR/<material>.json`).
    pub card: MaterialCard,
    /// The verification run at the card's α and β.
    pub evaluation: Evaluation,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Runs the calibration and writes `DIR/<m>.json`, `DIR/<m>-tension.svg`,
/// `DIR/<m>-compression.svg` and `DIR/<m>-history.csv`. The card is written last, atomically.
/// The Θ values of the simulated 3D start grid of a protocol.
fn grid_3d_thetas(protocol: Protocol) -> [f64; 3] {
    match protocol {
        Protocol::Bidisperse { .. } => [1.0, 1.2, 1.5],
        _ => [0.75, 0.8, 0.85],
    }
}

/// The Θ bounds of the 3D search of a protocol.
pub fn grid_3d_bounds(protocol: Protocol) -> [f64; 2] {
    match protocol {
        Protocol::Bidisperse { .. } => [0.9, 2.0],
        _ => [0.72, 0.9],
    }
}

pub fn run(opt: &FitOptions) -> Result<FitResult> {
    crate::by_dim!(opt.dim, run_dim(opt))
}

fn run_dim<const D: usize>(opt: &FitOptions) -> Result<FitResult> {
    let set = opt.accuracy.settings();
    let n = opt.n.unwrap_or(set.n);
    let realizations = opt.realizations.unwrap_or(set.realizations);
    let max_iters = opt.max_iters.unwrap_or(set.max_iters);
    let check_factor = opt.check_factor.unwrap_or(set.check_factor);
    if realizations == 0 {
        return Err(DemError::invalid("--realizations", 0, "at least 1"));
    }
    if !(opt.size.is_finite() && opt.size > 0.0) {
        return Err(DemError::invalid(
            "--size",
            opt.size,
            "a positive length in m",
        ));
    }
    let f_tol_rel = opt.f_tol_rel.unwrap_or(default_f_tol_rel(opt.protocol));
    let load = [TestKind::Tension, TestKind::Compression].map(|kind| LoadSpec {
        f_tol_rel,
        ..LoadSpec::new(kind)
    });
    load[0].validate()?;
    let m = &opt.material;
    let targets = target_values(m);
    let name = m.material.clone();
    let history_path = opt.out.join(format!("{name}-history.csv"));
    let history = Arc::new(Mutex::new(History::new(history_path.clone(), targets)));

    // Stage 1: the packing and a start point.
    opt.protocol.validate()?;
    opt.model.validate_named(ModelOptions::FLAGS)?;
    // A fit of model options moves ε_t and γ on the bidisperse packing.
    let options_fit = !opt.model.is_paper();
    if options_fit {
        if opt.model.tensile_strain().is_none() {
            return Err(DemError::invalid(
                "--model",
                "options under Eq. 3",
                "the paper's model, or model options with a bond strain (--model extended, or --tensile-strain): the fit of options moves ε_t and γ",
            ));
        }
        if !matches!(opt.protocol, Protocol::Bidisperse { .. }) {
            return Err(DemError::invalid(
                "--packing",
                opt.protocol.name(),
                "bidisperse for a fit of model options (their start was measured there)",
            ));
        }
    }
    // 2D fits of the paper's model need a bundled chart; a 3D fit without one starts
    // from a simulated grid; a fit of options starts from the measured slopes.
    let chart_points = if options_fit {
        None
    } else {
        match chart::bundled(D, opt.protocol) {
            Ok((text, name)) => Some(chart::parse(text, name)?),
            Err(e) if D == 2 => return Err(e),
            Err(_) => None,
        }
    };
    let ln_strain = [(1e-5f64).ln(), (0.1f64).ln()];
    let bounds = match &chart_points {
        _ if options_fit => Bounds {
            theta: [OPTIONS_THETA; 2],
            ln_ratio: [OPTIONS_ALPHA_OVER_BETA.ln(); 2],
            gamma: [0.5, 0.9995],
            ln_strain,
        },
        Some(pts) => Bounds {
            theta: [
                pts.iter().map(|p| p.theta).fold(f64::INFINITY, f64::min),
                pts.iter().map(|p| p.theta).fold(0.0, f64::max),
            ],
            ln_ratio: [(1e-3f64).ln(), (1e3f64).ln()],
            gamma: [0.5, 0.995],
            ln_strain,
        },
        None => Bounds {
            theta: grid_3d_bounds(opt.protocol),
            ln_ratio: [(1e-3f64).ln(), (1e3f64).ln()],
            gamma: [0.5, 0.995],
            ln_strain,
        },
    };
    let bar = opt.progress.then(|| {
        let b = indicatif::ProgressBar::new(max_iters * 2 + 8);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos} evaluations, {elapsed}, {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("fit {name} {D}D N={n} K={realizations}"));
        b
    });
    let shared = Arc::new(Shared::<D> {
        n,
        realizations,
        seed: opt.seed,
        protocol: opt.protocol,
        size: opt.size,
        density: m.properties.density.value,
        targets,
        weights: opt.weights,
        bounds,
        load,
        model: opt.model,
        packings: Mutex::new(HashMap::new()),
        memo: Mutex::new(HashMap::new()),
        simulations: AtomicUsize::new(0),
        evaluations: AtomicUsize::new(0),
        start: Instant::now(),
        bar,
        best: Mutex::new(f64::INFINITY),
        refused: Mutex::new(Vec::new()),
    });
    let start = match &chart_points {
        _ if options_fit => {
            // σt/E ≈ 0.70 ε_t and σc/E ≈ 0.73 (1 − γ) at the options' packing in 2D,
            // 0.84 and 0.76 in 3D.
            let p = &m.properties;
            let e = p.youngs_modulus.value;
            let (strain_slope, gamma_slope) = options_slopes(D);
            let shape = ShapeParams {
                theta: OPTIONS_THETA,
                alpha_over_beta: OPTIONS_ALPHA_OVER_BETA,
                gamma: 1.0 - p.compressive_strength.value / e / gamma_slope,
                tensile_strain: Some(p.tensile_strength.value / e / strain_slope),
            };
            if bounds.excess(&shape) > 0.0 {
                return Err(DemError::invalid(
                    "the material's targets",
                    format!(
                        "σt/E = {:.3e}, σc/E = {:.3e}",
                        p.tensile_strength.value / e,
                        p.compressive_strength.value / e
                    ),
                    "ratios that put the options' start (ε_t, γ) inside 10⁻⁵ ≤ ε_t ≤ 0.1 and 0.5 ≤ γ ≤ 0.9995",
                ));
            }
            shape
        }
        Some(pts) => {
            let (p, s) = chart::best(pts, &targets, &opt.weights)
                .ok_or_else(|| DemError::Numerical("no charted point can be scored".into()))?;
            let shape = ShapeParams {
                theta: p.theta,
                alpha_over_beta: p.alpha_over_beta,
                gamma: p.gamma,
                tensile_strain: None,
            };
            let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
            h.push(shared.row("chart", 0, shape, Some(s)));
            h.write()?;
            shape
        }
        None => {
            // No bundled chart for this protocol: a small simulated grid.
            let mut best: Option<(ShapeParams, Scaled)> = None;
            for theta in grid_3d_thetas(opt.protocol) {
                for ratio in [0.1, 1.0, 10.0] {
                    let shape = ShapeParams {
                        theta,
                        alpha_over_beta: ratio,
                        gamma: 0.9,
                        tensile_strain: None,
                    };
                    let s = shared.score(shape)?;
                    let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
                    h.push(shared.row("grid", 0, shape, s));
                    h.write()?;
                    if let Some(s) = s
                        && best.is_none_or(|b| s.cost < b.1.cost)
                    {
                        best = Some((shape, s));
                    }
                }
            }
            best.ok_or_else(|| {
                DemError::Packing("no grid point of the 3D start grid is a rigid solid".into())
            })?
            .0
        }
    };

    // Stage 2: Nelder-Mead over the shape.
    // The simplex spans half a chart cell in Θ and a factor 1.5 in α/β (and 0.04 in γ).
    let free = if options_fit {
        Free {
            theta: false,
            ratio: false,
            gamma: true,
            strain: true,
        }
    } else {
        Free {
            theta: !(opt.fix_theta && chart_points.is_some()),
            ratio: true,
            gamma: opt.fit_gamma,
            strain: false,
        }
    };
    let x0 = start.to_vec(free);
    // The start as the optimiser sees it (exp(ln r) may differ from r in the last bit),
    // so that its evaluation is shared through the memo.
    let start = ShapeParams::from_slice(&x0, free, start);
    // With no iteration (quick), the start alone is scored: the chart's point with its
    // closed-form β; otherwise argmin's Nelder-Mead from a simplex around it.
    let (mut best, iterations) = if max_iters == 0 {
        (start, 0)
    } else {
        let dtheta = if start.theta + 0.01 <= bounds.theta[1] {
            0.01
        } else {
            -0.01
        };
        // One vertex per free parameter, each moved along its own axis; the options' ε_t
        // and 1 − γ by 10 %, about twice the start's error on the SiC trial card.
        let mut steps = Vec::with_capacity(4);
        if free.theta {
            steps.push(dtheta);
        }
        if free.ratio {
            steps.push(1.5f64.ln());
        }
        if free.gamma {
            steps.push(if free.log_gamma() { 1.1f64.ln() } else { -0.04 });
        }
        if free.strain {
            steps.push(1.1f64.ln());
        }
        let mut simplex = vec![x0.clone(); x0.len() + 1];
        for (k, d) in steps.into_iter().enumerate() {
            simplex[k + 1][k] += d;
        }
        // The initial simplex is evaluated here (the memo shares the results with the
        // optimiser), so that an error of the samples themselves, for example a sample too
        // small for its platens, is returned as an error: argmin's Nelder-Mead unwraps the
        // costs of its initial vertices.
        for v in &simplex {
            let shape = ShapeParams::from_slice(v, free, start);
            if shared.bounds.excess(&shape) == 0.0 && v.iter().all(|x| x.is_finite()) {
                shared.score(shape)?;
            }
        }
        let solver = NelderMead::new(simplex)
            .with_sd_tolerance(1e-4)
            .map_err(|e| DemError::Numerical(e.to_string()))?;
        let observer = Observer {
            shared: shared.clone(),
            history: history.clone(),
            free,
            base: start,
        };
        let res = Executor::new(Problem(shared.clone(), free, start), solver)
            .configure(|s| s.max_iters(max_iters))
            .add_observer(observer, ObserverMode::Always)
            .run()
            .map_err(|e| DemError::Numerical(format!("the optimiser failed: {e}")))?;
        let best_vec = res
            .state
            .get_best_param()
            .cloned()
            .unwrap_or_else(|| x0.clone());
        (
            ShapeParams::from_slice(&best_vec, free, start),
            res.state.get_iter(),
        )
    };
    let mut best_scaled = shared.score(best)?;
    let start_scaled = shared.score(start)?;
    if max_iters == 0 {
        let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
        h.push(shared.row("start", 0, start, start_scaled));
        h.write()?;
    }
    // The simplex can only improve on the start; keep the start if it was better.
    if let (Some(b), Some(s0)) = (best_scaled, start_scaled)
        && s0.cost < b.cost
    {
        best = start;
        best_scaled = Some(s0);
    }
    let scaled = best_scaled.ok_or_else(|| {
        DemError::Packing(format!(
            "the fit ended on a shape that is not a rigid solid ({best:?})"
        ))
    })?;

    // Stage 3: verification at the card's own α and β.
    let beta = scaled.beta;
    let alpha = best.alpha_over_beta * beta;
    let ev = shared.evaluate(best, beta)?.ok_or_else(|| {
        DemError::Packing(format!("the fitted shape {best:?} is not a rigid solid"))
    })?;
    let (mean, std) = ev.mean_std();
    let rel: [f64; 4] = std::array::from_fn(|k| mean[k] / targets[k] - 1.0);
    // Whether the tension tests failed (the stress fell after its peak) or ended at the
    // strain limit still rising: then σt is the stress there, not a strength.
    let tension_peaks = ev
        .curves
        .iter()
        .filter(|c| loading::analyse(&c.0).peak_reached)
        .count();
    let tension_strain = ev
        .curves
        .iter()
        .map(|c| loading::analyse(&c.0).strain_at_peak)
        .sum::<f64>()
        / ev.curves.len().max(1) as f64;
    {
        let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
        let final_scaled = Scaled {
            beta,
            cost: (0..4)
                .map(|k| opt.weights.0[k] * (mean[k] / targets[k]).ln().powi(2))
                .sum::<f64>()
                / opt.weights.0.iter().sum::<f64>(),
            rel_err: rel,
        };
        h.push(shared.row("verify", iterations, best, Some(final_scaled)));
        h.write()?;
    }
    if let Some(b) = &shared.bar {
        b.finish_and_clear();
    }
    let fit_seconds = shared.start.elapsed().as_secs_f64();

    // Stage 4: the card on fresh seeds, at the fitted N (how much of the fit is the
    // fitted seeds' luck) and at check_factor × N (the size check), each with at least
    // CHECK_MIN_REALIZATIONS realisations. A prediction holds when it passes both the
    // spread rule (the means differ by at most 2·sqrt(std² + std²)) and the bar
    // ([`CHECK_TOLERANCE`] at N; at check_factor × N E_c and σt within the tolerance and
    // σc no weaker than a Weibull modulus of [`WEIBULL_MIN`] allows): a wide spread
    // never passes a check by itself.
    let mut size_dependent = Vec::new();
    let mut seed_dependent: Vec<String> = Vec::new();
    let check_realizations = realizations.max(CHECK_MIN_REALIZATIONS);
    let recheck = |factor: usize,
                   reference: Option<&[f64; 4]>,
                   failed: &mut Vec<String>|
     -> Result<(CardCheck, [f64; 4])> {
        let t = Instant::now();
        let big = Shared::<D> {
            n: n * factor,
            realizations: check_realizations,
            seed: opt.seed + CHECK_SEED_OFFSET,
            bar: None,
            packings: Mutex::new(HashMap::new()),
            memo: Mutex::new(HashMap::new()),
            simulations: AtomicUsize::new(0),
            evaluations: AtomicUsize::new(0),
            start: Instant::now(),
            best: Mutex::new(f64::INFINITY),
            refused: Mutex::new(Vec::new()),
            ..*shared
        };
        if opt.progress {
            eprintln!(
                "{}: the card at N = {} on seeds {}..{} ...",
                if factor == 1 {
                    "fresh-seed check"
                } else {
                    "size check"
                },
                big.n,
                big.seed,
                big.seed + check_realizations as u64 - 1
            );
        }
        let ev_big = big.evaluate(best, beta)?.ok_or_else(|| {
            DemError::Packing(format!(
                "the fitted shape {best:?} is not a rigid solid at N = {}",
                big.n
            ))
        })?;
        shared
            .simulations
            .fetch_add(big.simulations.load(Ordering::Relaxed), Ordering::Relaxed);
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
            // The bar: at N every prediction within the tolerance; at factor × N, E_t,
            // E_c and σt within it and σc no faster than the Weibull floor.
            // σc's fall with N is weakest-link scaling, so it is measured like with like:
            // this check's fresh seeds against the fresh seeds at N (both with
            // CHECK_MIN_REALIZATIONS), not against the fit's own few packings.
            let in_bar = match (k, factor, reference) {
                (3, f, Some(r)) if f > 1 => m2[k] / r[k] - 1.0 >= sc_floor,
                _ => change.abs() <= CHECK_TOLERANCE,
            };
            // The bar decides; the spread rule is reported beside it (with the tight
            // spreads of an unordered packing it flags changes of a few per cent, and with
            // the wide ones of a polycrystal it passes anything).
            let ok = in_bar;
            if !ok {
                failed.push(TARGET_NAMES[k].to_string());
            }
            holds[k] = ok;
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
            n: ev_big.curves.first().map_or(big.n, |c| c.0.n),
            factor,
            seeds: (0..check_realizations as u64)
                .map(|k| big.seed + k)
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
                    "holds when the mean is within {:.0} % of the card (E_t, E_c, σt, σc); the per-realisation CV of σc must be ≤ {:.0} %; within_spread reports |mean − card| ≤ 2·sqrt(std² + std²) beside it",
                    CHECK_TOLERANCE * 100.0,
                    CHECK_MAX_CV * 100.0
                )
            } else {
                format!(
                    "holds when E_t, E_c and σt are within {:.0} % of the card and σc no more than {:.1} % below its fresh-seed mean at N (Weibull modulus ≥ {WEIBULL_MIN} over {factor}× N); within_spread reports |mean − card| ≤ 2·sqrt(std² + std²) beside it",
                    CHECK_TOLERANCE * 100.0,
                    -sc_floor * 100.0
                )
            },
            seconds: t.elapsed().as_secs_f64(),
            size_exponent,
            fresh_seeds: None,
        };
        Ok((c, m2))
    };
    let check = if check_factor > 0 {
        let (fresh, fresh_mean) = recheck(1, None, &mut seed_dependent)?;
        let (mut c, _) = recheck(check_factor, Some(&fresh_mean), &mut size_dependent)?;
        c.fresh_seeds = Some(Box::new(fresh));
        Some(c)
    } else {
        None
    };
    let seconds = shared.start.elapsed().as_secs_f64();
    let simulations = shared.simulations.load(Ordering::Relaxed);

    // Out of reach, in plain words.
    let out_of_reach: Vec<String> = (0..4)
        .filter(|&k| rel[k].abs() > REACH_TOLERANCE)
        .map(|k| TARGET_NAMES[k].to_string())
        .collect();
    let mut notes = explain(
        m,
        &chart_points,
        &mean,
        &rel,
        &out_of_reach,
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
    let refused = shared
        .refused
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .clone();
    if let Some(first) = refused.first() {
        notes.push(format!(
            "{} shape(s) were refused during the search because a quasi-static test failed numerically (treated as infeasible, like a packing that is not rigid; the card's own shape was rerun without failure); the first: {first}. All are in fit.refused_shapes.",
            refused.len()
        ));
    }
    if tension_peaks < ev.curves.len() {
        notes.push(format!(
            "Ductile tension: {} of {} tension tests ended at the strain limit ({:.0} %) with the stress still rising, so σt is the stress at that strain, a lower bound of the model's tensile strength, not a brittle failure (mean strain at the highest stress {:.1} %; a ceramic fails at σt/E ≈ 10⁻³). Eq. 3's gap 2R0 − d0 is wide in an unordered packing; brittle tension is a model option beyond the paper (`--model extended`).",
            ev.curves.len() - tension_peaks,
            ev.curves.len(),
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
    if check.is_none() {
        notes.push("No fresh-seed or size check was run (--check 0 or --accuracy quick): the predictions are those of the fitted packings only.".into());
    }
    if let Some(c) = &check {
        let changes_of = |c: &CardCheck| -> Vec<String> {
            TARGET_NAMES
                .iter()
                .zip(c.predicted.0.to_array())
                .map(|(name, p)| format!("{name} {:+.0} %", p.change * 100.0))
                .collect()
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
    let p = &m.properties;
    // Poisson's ratio of each test (the elastic probe's, on the middle third), reported
    // against the target; the fit does not aim at it.
    let nu = |pick: fn(&(Curve, Curve)) -> &Curve| {
        crate::app::curve::mean_std(
            &ev.curves
                .iter()
                .map(|c| loading::analyse(pick(c)).poissons_ratio)
                .collect::<Vec<_>>(),
        )
    };
    let (nu_t, nu_c) = (nu(|c| &c.0), nu(|c| &c.1));
    let nu_target = p.poissons_ratio.value;
    let free_names: Vec<&str> = [
        (free.theta, "theta"),
        (free.ratio, "alpha_over_beta"),
        (free.gamma, "gamma"),
        (free.strain, "tensile_strain"),
    ]
    .iter()
    .filter(|f| f.0)
    .map(|f| f.1)
    .collect();
    let card = MaterialCard {
        schema: "dem-fit/card/1".into(),
        material: name.clone(),
        dim: D,
        alpha_pa: alpha,
        beta_pa: beta,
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
        size_dependent,
        seed_dependent,
        check,
        fit: Some(FitRecord {
            n: ev.curves.first().map_or(n, |c| c.0.n),
            n_requested: n,
            realizations,
            seed: opt.seed,
            accuracy: opt.accuracy,
            simulations,
            refused_shapes: refused,
            evaluations: shared.evaluations.load(Ordering::Relaxed),
            iterations,
            fit_gamma: opt.fit_gamma,
            fix_theta: !free.theta,
            tension_peaks_reached: Some(tension_peaks),
            tension_strain_at_peak: Some(tension_strain),
            seconds,
            fit_seconds,
            sample_size_m: opt.size,
            weights: PerTarget::from_array(opt.weights.0),
            objective: "weighted mean of ln²(predicted/target); β closed-form".into(),
            objective_value: scaled.cost,
            start: FitStart {
                theta: start.theta,
                alpha_over_beta: start.alpha_over_beta,
                gamma: start.gamma,
                tensile_strain: start.tensile_strain,
            },
            free: Some(free_names.iter().map(|f| f.to_string()).collect()),
            alpha_over_beta: best.alpha_over_beta,
            load: FitLoads {
                tension: Some(load[0]),
                compression: Some(load[1]),
            },
        }),
        notes,
        version: env!("CARGO_PKG_VERSION").into(),
    };

    // Figures, then the card last (atomically), so that a card always has its figures.
    let mut files = vec![history_path];
    for (kind, idx, target_strength) in [
        (TestKind::Tension, 0usize, p.tensile_strength.value),
        (TestKind::Compression, 1, p.compressive_strength.value),
    ] {
        let path = opt.out.join(format!("{name}-{}.svg", kind.name()));
        let curves: Vec<(String, &Curve)> = ev
            .curves
            .iter()
            .enumerate()
            .map(|(k, c)| {
                (
                    format!("seed {}", opt.seed + k as u64),
                    if idx == 0 { &c.0 } else { &c.1 },
                )
            })
            .collect();
        let options = match best.tensile_strain {
            None => String::new(),
            Some(e) => format!(
                ", ε_t = {e:.3e}, λ = {}, κ = {}",
                opt.model.repulsion_onset, opt.model.angle_stiffness
            ),
        };
        let title = format!(
            "{name} {D}D {}: fitted α = {:.3e} Pa, β = {:.3e} Pa, γ = {:.*}, Θ = {:.4}{options}, N = {}",
            kind.name(),
            alpha,
            beta,
            if best.tensile_strain.is_some() { 4 } else { 3 },
            best.gamma,
            best.theta,
            ev.curves.first().map_or(n, |c| c.0.n),
        );
        crate::plot::curve_svg(
            &path,
            &title,
            &curves,
            Some(mean[idx]),
            Some((p.youngs_modulus.value, target_strength)),
        )?;
        files.push(path);
    }
    let card_path = opt.out.join(format!("{name}.json"));
    write_json(&card_path, &card)?;
    files.push(card_path);
    Ok(FitResult {
        card,
        evaluation: ev,
        files,
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A numerical failure refuses its shape (the search goes on); any other error
    /// stops the fit.
    #[test]
    fn only_numerical_failures_refuse_a_shape() {
        let msg = refusal(DemError::Numerical("the relaxation diverged".into()));
        assert_eq!(msg.unwrap(), "the relaxation diverged");
        let e = refusal(DemError::invalid("density", -1.0, "a positive density"));
        assert!(matches!(e, Err(DemError::InvalidParameter { .. })), "{e:?}");
    }
}

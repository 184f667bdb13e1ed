//! Calibration: `dem-fit --material M` fits α, β, γ and the packing Θ so that the model
//! reproduces a material's Young's modulus, tensile strength and compressive strength.
//!
//! Stages, one module each, run in order by [`run`]:
//! 1. **Region and start point** ([`start`]): from the charted reachable region
//!    ([`chart`]), scored with the closed-form stress scale at no simulation cost (2D, and
//!    3D bidisperse; for a 3D protocol without a chart a small grid is simulated).
//! 2. **Search** ([`search`]): Nelder-Mead (argmin) over ln α/β (from a chart, its Θ is
//!    kept unless `fix_theta` is off; from a simulated grid: over Θ and ln α/β), and γ
//!    with `fit_gamma`. Each evaluation ([`evaluator`]) runs the tension and the
//!    compression test on K packings with fixed seeds (common random numbers, so the
//!    objective is a deterministic function of the shape), at a reference β; β itself is
//!    the closed-form optimum ([`objective::scale`]). The history CSV and the progress
//!    bar are the argmin observer's.
//! 3. **Verification** ([`verify`]): the best shape is rerun at the card's own α and β,
//!    so that the card's predictions are exactly what `dem-fit curve --card` computes for
//!    the same seeds and N. Targets still more than 5 % off are listed in `out_of_reach`,
//!    with the chart's reachable range as the reason.
//! 4. **Checks** ([`checks`]): the card on fresh seeds at N and at a multiple of N.
//! 5. **Card and report**: the notes in plain words ([`notes`]), the card's sections
//!    ([`card`]), the figures and the card, written last ([`report`]).
//!
//! With model options that have a bond strain ([`FitOptions::model`], `--model
//! extended`), stage 1 is the start the measured slopes give ([`OPTIONS_STRAIN_SLOPE`],
//! [`OPTIONS_GAMMA_SLOPE`]) at Θ = [`OPTIONS_THETA`] and α/β = [`OPTIONS_ALPHA_OVER_BETA`],
//! and stage 2 moves ln ε_t and ln(1 − γ); the other stages are the same.

mod card;
pub mod chart;
mod checks;
mod evaluator;
mod history;
pub mod log;
mod notes;
pub mod objective;
pub mod poisson;
mod report;
mod search;
mod secant;
mod shape;
mod start;
mod verify;

pub use evaluator::Evaluation;
pub use shape::ShapeParams;
pub use start::grid_3d_bounds;

use crate::card::{CardModel, MaterialCard};
use crate::error::{DemError, Result};
use crate::loading::{LoadSpec, TestKind};
use crate::material::MaterialTargets;
use crate::model::ModelOptions;
use crate::packing::Protocol;
use evaluator::{Evaluator, Samples};
use history::History;
use objective::{TARGET_NAMES, Weights, target_values};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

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

/// The force tolerance f_tol/(βR0²) of a fit's tests of the paper's model on the
/// bidisperse packing. Converged: on the SiC card's packings (8 paired seeds, N = 800,
/// Newton) no mean strength moves by more than 0.08 ± 0.08 % between 10⁻³ and 10⁻⁶
/// (docs/performance.md, "Converged tolerances").
pub const BIDISPERSE_F_TOL_REL: f64 = 1e-3;

/// The force tolerance f_tol/(βR0²) of a fit's tests of the extended model (λ < 1, a bond
/// strain, angle springs) on the bidisperse packing: both strengths within 1 % of the
/// converged (10⁻⁶) values on the mean (σt +0.79 ± 0.80 %, σc −0.52 ± 0.65 %; at 10⁻³ σc
/// −1.07 ± 0.65 %; extended SiC card, 8 paired seeds, N = 800, Newton;
/// docs/performance.md, "Converged tolerances").
pub const EXTENDED_F_TOL_REL: f64 = 1e-4;

/// The default force tolerance f_tol/(βR0²) of a fit's tests for a protocol and model:
/// [`BIDISPERSE_F_TOL_REL`] or [`EXTENDED_F_TOL_REL`] on the bidisperse packing, where
/// they were measured, and the tests' default ([`LoadSpec::new`]) on the others.
pub fn default_f_tol_rel(protocol: Protocol, model: &ModelOptions) -> f64 {
    match protocol {
        Protocol::Bidisperse { .. } if model.is_paper() => BIDISPERSE_F_TOL_REL,
        Protocol::Bidisperse { .. } => EXTENDED_F_TOL_REL,
        _ => LoadSpec::new(TestKind::Tension).f_tol_rel,
    }
}

/// The stop fraction of a fit's tests of the extended model on the bidisperse packing:
/// a test ends at the first relaxed state whose stress is below 0.8 of its peak, a 20 %
/// drop from the peak load (a testing machine's break detection). No stress of a test
/// before its peak falls below 0.95 of the peak so far (extended SiC card, compression,
/// N = 800 seeds 1-16 and N = 3200 seeds 1001-1007: the least ratio 0.952), so the rule
/// ends a test only inside its final collapse; against 0.6 it moves no strength and
/// saves the collapse's rounds from 0.8 to 0.6 of the peak, half of a compression test's
/// time at N = 800 and a third at N = 3200 (docs/performance.md, "The final collapse").
pub const EXTENDED_STOP_FRACTION: f64 = 0.8;

/// The default stop fraction of a fit's tests: [`EXTENDED_STOP_FRACTION`] for the
/// extended model on the bidisperse packing, where it was measured, and the tests'
/// default ([`LoadSpec::new`]: 0.6) otherwise (the paper model's compression and a
/// metal's necking were not measured against it).
pub fn default_stop_fraction(protocol: Protocol, model: &ModelOptions) -> f64 {
    match protocol {
        Protocol::Bidisperse { .. } if !model.is_paper() => EXTENDED_STOP_FRACTION,
        _ => LoadSpec::new(TestKind::Tension).stop_fraction,
    }
}

/// The stop fraction of the size check's tests at `factor` × the fitted N, for a fit of
/// the extended model whose tests stop at `f`: 1 − (1 − f)/√factor (0.9 at 4 N for the
/// fits' 0.8). The dips of the stress before its peak, the partial avalanches a stop rule
/// must not take for the final collapse, shrink with N about as 1/√N: the least ratio of
/// a relaxed stress to the peak so far, before the peak, over the committed cards'
/// compression tests, was 0.910 (AlON), 0.917 (Al₂O₃) and 0.951 (SiC) at N = 800 (24
/// seeds each) and 0.953 (AlON) and 0.986 (SiC) at N = 3200 (8 seeds each); tension has
/// none (1.000, 24 seeds each). The stop thus keeps twice the deepest dip's depth at 4 N
/// as at N, and the collapse's rounds below it, a third of a compression test at 4 N,
/// are not run (docs/performance.md, "The final collapse"). The paper's model keeps its
/// fraction (its dips were not measured).
pub fn size_check_stop_fraction(f: f64, factor: usize, model: &ModelOptions) -> f64 {
    if model.is_paper() || factor <= 1 {
        f
    } else {
        1.0 - (1.0 - f) / (factor as f64).sqrt()
    }
}

/// Compression tests of the size check at `factor` × the fitted N, for a fit of the
/// extended model whose checks run `k` realisations: ⌈k/√factor⌉ (4 of 8 at 4 N), on the
/// first of the tension test's packings; tension runs all `k`. An extended card's σc
/// averages over its sample: its per-realisation CV falls as 1/√N (the committed cards'
/// fresh-seed CV at N = 800 against the size check's at 3200, 8 seeds each: SiC 4.7 and
/// 2.2 %, Al₂O₃ 3.9 and 2.5 %, AlON 4.7 and 1.7 %), so ⌈k/√factor⌉ tests at factor × N
/// give a standard error of the mean f^(−1/4) of the fresh-seed check's at N (SiC: 1.1
/// against 1.7 %). σt is a weakest-link strength whose CV does not fall with N (5.9 and
/// 7.4 % for SiC) and keeps all k tests, which cost a tenth of a compression test at 4 N.
/// The paper's model keeps k (its CVs at 4 N are 0.5-1.2 of those at N).
pub fn size_check_compression_realizations(k: usize, factor: usize, model: &ModelOptions) -> usize {
    if model.is_paper() || factor <= 1 {
        k
    } else {
        ((k as f64 / (factor as f64).sqrt()).ceil() as usize).clamp(1, k)
    }
}

/// A target is reached when its relative error is within this.
pub const REACH_TOLERANCE: f64 = 0.05;

/// Accuracy levels of the fit (docs/calibration.md, "Calibration", has their measured cost and error).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Accuracy {
    /// N = 800, 2 realisations, the charted start alone (no Nelder-Mead), no checks: a
    /// first look in about 10 s (SiC on 2 cores). Its card is the chart's point with the
    /// closed-form β; on fresh packings SiC's was 8 % off in σc and its E_c failed the
    /// fresh-seed bar (docs/performance.md, "What each accuracy level buys").
    Quick,
    /// N = 800, 8 realisations, ≤ 8 iterations, fresh-seed and size checks (8
    /// realisations each, at N and 4 N). The checks cost about 380 s (SiC, 8 packings each),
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
    /// Search iteration limit (Nelder-Mead's; the secant search of the extended model
    /// takes at most 4 of them).
    pub max_iters: u64,
    /// Size check at this many times N (0: none).
    pub check_factor: usize,
}

impl Accuracy {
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
    /// Show progress on stderr: a bar on a terminal, a line every
    /// 30 s otherwise, and the checks' stages.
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
    /// The relaxation of the tests (FIRE or Newton); the card records it in `fit.load`.
    pub solver: crate::loading::Solver,
    /// The model: [`ModelOptions::PAPER`] (the paper's Eqs. 1-4: the fit moves α/β from
    /// the bundled chart), or options with a bond strain ε_t, whose ε_t (the start's
    /// value is ignored) and γ the fit moves at Θ = [`OPTIONS_THETA`] and α/β =
    /// [`OPTIONS_ALPHA_OVER_BETA`], keeping λ and κ. Options under Eq. 3 are refused.
    pub model: ModelOptions,
    /// Fit the angle stiffness κ of the extended model to the target Poisson's ratio
    /// before the strengths ([`poisson`]); false keeps `model`'s κ. Ignored for the
    /// paper's model.
    pub fit_poisson: bool,
    /// The stop request (SIGINT or SIGTERM in the binary): the fit stops at the next
    /// strain increment of any test, marks its history `interrupted` and writes no card.
    pub stop: crate::stop::StopFlag,
    /// Keep the evaluation log `OUT/<m>-evaluations.log` beside the history ([`log`]):
    /// a fit started again after a kill or a stop replays the evaluations it holds and
    /// writes the same card (wall times apart). The log is removed once the card is
    /// written. False: no log is read or written.
    pub resume: bool,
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
/// extended card (`fits/sic.json`) in 3D at N = 800, one realisation.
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
/// `DIR/<m>-compression.svg` and `DIR/<m>-history.csv`. The card is written last,
/// atomically.
pub fn run(opt: &FitOptions) -> Result<FitResult> {
    crate::by_dim!(opt.dim, run_dim(opt))
}

/// A fit never replaces a card of another model in its folder (a paper card over an
/// extended one, or the reverse): the error names the card, its model and this fit's.
fn refuse_another_model(opt: &FitOptions) -> Result<()> {
    let path = opt.out.join(format!("{}.json", opt.material.material));
    // No card there, or a file that is not one: nothing to mix.
    let Ok(card) = MaterialCard::read(&path) else {
        return Ok(());
    };
    let name = |m: Option<&CardModel>| m.map_or("paper", |m| m.name.as_str()).to_string();
    let held = name(card.model.as_ref());
    let ours = name(CardModel::of(opt.model).as_ref());
    if held == ours {
        return Ok(());
    }
    Err(DemError::invalid(
        "--out",
        opt.out.display(),
        format!(
            "a folder without a card of another model: {} is a card of the {held} model and \
             this fit is of the {ours} model (give another --out, or remove that card)",
            path.display()
        ),
    ))
}

/// The stages in order: region and start ([`start`]), search ([`search`]), verification
/// ([`verify`]), checks ([`checks`]), notes and card ([`notes`], [`card`]), outputs
/// ([`report`]).
fn run_dim<const D: usize>(opt: &FitOptions) -> Result<FitResult> {
    let set = opt.accuracy.settings();
    let n = opt.n.unwrap_or(set.n);
    let realizations = opt.realizations.unwrap_or(set.realizations);
    let max_iters = opt.max_iters.unwrap_or(set.max_iters);
    let check_factor = opt.check_factor.unwrap_or(set.check_factor);
    if realizations == 0 {
        return Err(DemError::invalid("--realizations", 0, "at least 1"));
    }
    refuse_another_model(opt)?;
    if !(opt.size.is_finite() && opt.size > 0.0) {
        return Err(DemError::invalid(
            "--size",
            opt.size,
            "a positive length in m",
        ));
    }
    let f_tol_rel = opt
        .f_tol_rel
        .unwrap_or(default_f_tol_rel(opt.protocol, &opt.model));
    let stop_fraction = default_stop_fraction(opt.protocol, &opt.model);
    let load = [TestKind::Tension, TestKind::Compression].map(|kind| LoadSpec {
        f_tol_rel,
        stop_fraction,
        solver: opt.solver,
        ..LoadSpec::new(kind)
    });
    load[0].validate()?;
    let targets = target_values(&opt.material);
    let history_path = opt
        .out
        .join(format!("{}-history.csv", opt.material.material));
    let history = Arc::new(Mutex::new(History::new(history_path.clone(), targets)));
    let log = if opt.resume {
        let path = opt
            .out
            .join(format!("{}-evaluations.log", opt.material.material));
        let log = log::EvalLog::open(&path, |w| eprintln!("warning: {w}"))?;
        if log.reused > 0 {
            eprintln!(
                "fit {}: replaying {} evaluations from {}",
                opt.material.material,
                log.reused,
                path.display()
            );
        }
        Some(Arc::new(log))
    } else {
        None
    };
    let clock = std::time::Instant::now();
    let plan = Plan {
        n,
        realizations,
        max_iters,
        check_factor,
        load,
        targets,
    };
    let result = stages::<D>(opt, &plan, &history, history_path, log.clone());
    if result.is_ok()
        && let Some(l) = &log
    {
        l.remove();
    }
    // A stopped fit flags its history and writes no card.
    if matches!(result, Err(DemError::Interrupted(_))) {
        let mut h = history.lock().unwrap_or_else(|e| e.into_inner());
        h.mark_interrupted(clock.elapsed().as_secs_f64());
        h.write()?;
    }
    result
}

/// The resolved settings of a fit.
struct Plan {
    n: usize,
    realizations: usize,
    max_iters: u64,
    check_factor: usize,
    /// The tension and compression test settings.
    load: [LoadSpec; 2],
    /// E_t, E_c, σt, σc (Pa).
    targets: [f64; 4],
}

/// The stages of [`run_dim`], writing the history to `history_path`.
fn stages<const D: usize>(
    opt: &FitOptions,
    plan: &Plan,
    history: &Arc<Mutex<History>>,
    history_path: PathBuf,
    log: Option<Arc<log::EvalLog>>,
) -> Result<FitResult> {
    let Plan {
        n,
        realizations,
        max_iters,
        check_factor,
        load,
        targets,
    } = *plan;
    let m = &opt.material;
    let name = &m.material;

    // Stage 1: the region and the start point.
    let region = start::region::<D>(opt)?;
    let samples = Samples {
        n,
        realizations,
        compression_realizations: realizations,
        seed: opt.seed,
        protocol: opt.protocol,
        size: opt.size,
        density: m.properties.density.value,
        load,
        model: opt.model,
    };
    let progress = search::Progress::new(
        opt.progress,
        max_iters * 2 + 8,
        format!("fit {name} {D}D N={n} K={realizations}"),
    );
    let mut evaluator = Evaluator::<D>::new(samples, targets, opt.weights, opt.stop.clone(), log);
    let start = start::start(&region, opt, &targets, &evaluator, history, &progress)?;
    // Stage 1b (extended model): κ from the target Poisson's ratio, on the elastic probes
    // of the fit's own packings (the evaluator's, made once); the rest of the fit runs at
    // that κ. The options' start evaluates nothing, so no score is held at the old κ.
    let fitted_kappa;
    let kappa = if opt.fit_poisson && region.options_fit {
        debug_assert_eq!(evaluator.evaluations(), 0);
        let k = poisson::fit_kappa(
            &evaluator,
            start,
            m.properties.poissons_ratio.value,
            opt.model.angle_stiffness,
        )?;
        if opt.progress {
            eprintln!(
                "fit {name}: angle stiffness κ = {:.5} gives ν = {:.4} (target {}; {} probe rounds{})",
                k.kappa,
                k.poissons_ratio,
                k.target,
                k.rounds,
                if k.reached {
                    ""
                } else {
                    ", the nearest end: out of reach"
                }
            );
        }
        fitted_kappa = FitOptions {
            model: ModelOptions {
                angle_stiffness: k.kappa,
                ..opt.model
            },
            ..opt.clone()
        };
        evaluator.samples.model = fitted_kappa.model;
        Some(k)
    } else {
        fitted_kappa = opt.clone();
        None
    };
    let opt = &fitted_kappa;
    let evaluator = Arc::new(evaluator);

    // Stage 2: Nelder-Mead over the shape.
    let found = search::search(
        &evaluator,
        region.bounds,
        region.free,
        start,
        max_iters,
        history,
        &progress,
    )?;

    // Stage 3: verification at the card's own α and β.
    let verified = verify::verify(&evaluator, &found, &targets, &opt.weights, history)?;
    progress.finish();
    let fit_seconds = evaluator.seconds();

    // Stage 4: the card on fresh seeds at N and at check_factor × N.
    let checks = checks::check(
        &evaluator,
        found.best,
        &verified,
        check_factor,
        kappa.is_some(),
        opt.progress,
    )?;
    let seconds = evaluator.seconds();

    // The card and its notes.
    let out_of_reach: Vec<String> = (0..4)
        .filter(|&k| verified.rel[k].abs() > REACH_TOLERANCE)
        .map(|k| TARGET_NAMES[k].to_string())
        .collect();
    let refused = evaluator.refused();
    let notes = notes::notes::<D>(&notes::Findings {
        opt,
        chart: &region.chart,
        best: found.best,
        verified: &verified,
        out_of_reach: &out_of_reach,
        realizations,
        refused: &refused,
        checks: &checks,
        kappa,
    });
    let card = card::assemble(card::Parts {
        opt,
        evaluator: &evaluator,
        free: region.free,
        found: &found,
        verified: &verified,
        checks,
        out_of_reach,
        notes,
        fit_seconds,
        seconds,
        kappa_fitted: kappa.is_some(),
    });

    // Figures, then the card last (atomically).
    let files = report::write::<D>(opt, &verified, found.best, &card, history_path)?;
    Ok(FitResult {
        card,
        evaluation: verified.evaluation,
        files,
    })
}

#[cfg(test)]
mod tests {
    use super::evaluator::refusal;
    use super::*;

    #[test]
    fn the_size_check_of_the_extended_model_stops_at_the_scaled_depth() {
        let ext = ModelOptions::EXTENDED;
        assert_eq!(size_check_stop_fraction(0.8, 1, &ext), 0.8);
        assert!((size_check_stop_fraction(0.8, 4, &ext) - 0.9).abs() < 1e-15);
        assert!((size_check_stop_fraction(0.8, 2, &ext) - (1.0 - 0.2 / 2f64.sqrt())).abs() < 1e-15);
        assert_eq!(
            size_check_stop_fraction(0.6, 4, &ModelOptions::default()),
            0.6
        );
    }

    #[test]
    fn the_size_check_of_the_extended_model_runs_k_over_root_factor_compression_tests() {
        let ext = ModelOptions::EXTENDED;
        assert_eq!(size_check_compression_realizations(8, 1, &ext), 8);
        assert_eq!(size_check_compression_realizations(8, 4, &ext), 4);
        assert_eq!(size_check_compression_realizations(8, 9, &ext), 3);
        assert_eq!(size_check_compression_realizations(9, 4, &ext), 5);
        assert_eq!(size_check_compression_realizations(1, 100, &ext), 1);
        assert_eq!(
            size_check_compression_realizations(8, 4, &ModelOptions::default()),
            8
        );
    }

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

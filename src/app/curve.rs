//! `dem-fit curve`: quasi-static tension or compression tests over K realisations, with
//! the curve, its summary and a figure.

use crate::dim::Vector;
use crate::error::{DemError, Result};
use crate::io::{write_atomic, write_json};
use crate::loading::{self, Curve, CurveSummary, LoadSpec};
use crate::model::ModelOptions;
use crate::packing::{Packing, PackingSpec, Shape};
use crate::plot;
use crate::stats::mean_std;
use serde::Serialize;
use std::path::PathBuf;

/// Options of `dem-fit curve`.
#[derive(Clone, Debug)]
pub struct CurveOptions {
    /// Number of particles.
    pub n: usize,
    /// Packing (Θ, protocol, seed of the first realisation).
    pub packing: PackingSpec,
    /// Sample size per axis (m).
    pub size: Vec<f64>,
    /// α (Pa).
    pub alpha: f64,
    /// β (Pa).
    pub beta: f64,
    /// γ.
    pub gamma: f64,
    /// Density (kg/m³).
    pub density: f64,
    /// Model options beyond the paper (default: the paper's model).
    pub model: ModelOptions,
    /// Test settings.
    pub load: LoadSpec,
    /// Number of realisations (seeds seed, seed + 1, …), run in parallel.
    pub realizations: usize,
    /// Output folder.
    pub out: PathBuf,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// The stop request the tests poll at every strain increment.
    pub stop: crate::stop::StopFlag,
}

/// One realisation's result.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Realization {
    /// The curve.
    pub curve: Curve,
    /// Its analysis.
    pub summary: CurveSummary,
    /// Wall time (s).
    pub seconds: f64,
}

/// Runs one realisation with packing seed `seed`.
pub fn run_one<const D: usize>(opt: &CurveOptions, seed: u64) -> Result<Realization> {
    let t = std::time::Instant::now();
    let size = super::pack::size_vector::<D>(&opt.size)?;
    let shape = Shape::sized_box(size);
    let spec = PackingSpec {
        seed,
        ..opt.packing
    };
    let packing = Packing::<D>::generate(&shape, opt.n, &spec)?;
    packing.check_rigid()?;
    let mut sys = packing.to_system_with(opt.alpha, opt.beta, opt.gamma, opt.density, opt.model)?;
    sys.stop = opt.stop.clone();
    let curve = loading::run(&mut sys, Vector::<D>::zeros(), size, &opt.load)?;
    let summary = loading::analyse(&curve);
    Ok(Realization {
        curve,
        summary,
        seconds: t.elapsed().as_secs_f64(),
    })
}

/// Runs `opt.realizations` realisations in parallel, in seed order.
pub fn run_all<const D: usize>(opt: &CurveOptions) -> Result<Vec<Realization>> {
    if opt.realizations == 0 {
        return Err(DemError::invalid("--realizations", 0, "at least 1"));
    }
    let bar = opt.progress.then(|| {
        let b = indicatif::ProgressBar::new(opt.realizations as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} realisations, {elapsed} elapsed, ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("{} N={}", opt.load.kind.name(), opt.n));
        b
    });
    let seeds: Vec<u64> = (0..opt.realizations as u64)
        .map(|k| opt.packing.seed + k)
        .collect();
    // Spread over the ranks of an MPI job and this rank's threads.
    let results: Vec<Result<Realization>> = crate::cluster::map(&seeds, |&seed| {
        let r = run_one::<D>(opt, seed);
        if let Some(b) = &bar {
            b.inc(1);
        }
        r
    })?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    results.into_iter().collect()
}

/// What `summary.json` holds: means over realisations under the summary's names, and
/// standard deviations under `<name>_std`.
#[derive(Serialize)]
struct SummaryFile {
    schema: &'static str,
    version: &'static str,
    /// The build ([`crate::provenance::BUILD_ID`]).
    build: &'static str,
    /// How the process was started (command line, threads, ranks).
    invocation: crate::provenance::Invocation,
    /// The sample's size per axis (m).
    size_m: Vec<f64>,
    test: &'static str,
    dim: usize,
    n: usize,
    bonds: usize,
    realizations: usize,
    alpha_pa: f64,
    beta_pa: f64,
    gamma: f64,
    /// The card's `model` section (absent for the paper's model).
    #[serde(skip_serializing_if = "Option::is_none")]
    model: Option<crate::card::CardModel>,
    density_kg_m3: f64,
    packing: PackingSpec,
    load: LoadSpec,
    youngs_modulus_pa: f64,
    youngs_modulus_pa_std: f64,
    youngs_modulus_platen_pa: f64,
    youngs_modulus_platen_pa_std: f64,
    youngs_modulus_fit_pa: f64,
    youngs_modulus_fit_pa_std: f64,
    youngs_modulus_bulk_pa: f64,
    youngs_modulus_bulk_pa_std: f64,
    poissons_ratio: f64,
    poissons_ratio_std: f64,
    strength_pa: f64,
    strength_pa_std: f64,
    strain_at_peak: f64,
    strain_at_peak_std: f64,
    /// Realisations whose stress fell after the peak (the others ended at the strain
    /// limit while still rising: their strength is the stress there, a lower bound).
    peak_reached: usize,
    broken_fraction_at_peak: f64,
    broken_fraction_at_peak_std: f64,
    broken_fraction_end: f64,
    broken_fraction_end_std: f64,
    unconverged_relaxations: usize,
    /// The largest residual an unconverged relaxation left, over the force tolerance
    /// (0 when all converged).
    worst_residual_over_tol: f64,
    fire_iterations: usize,
    /// The Newton solver's iterations, factorisations (failed ones included), shifted
    /// factorisations, symbolic analyses and FIRE fallbacks (zeros under FIRE).
    newton: crate::loading::NewtonCounts,
    neighbour_builds: u64,
    relaxations: usize,
    predictor_fallbacks: usize,
    /// Readings that no isotropic elastic solid gives ([`loading::flags`]), per
    /// realisation. The means above include the flagged realisations.
    warnings: Vec<Warning>,
    /// Realisations with at least one flagged reading.
    flagged_realizations: usize,
    /// The means over the realisations without a flag (absent when none or all are
    /// flagged): the study's other reading, beside the means over all.
    #[serde(skip_serializing_if = "Option::is_none")]
    unflagged: Option<Unflagged>,
    seconds: f64,
}

/// A flagged reading of one realisation.
#[derive(Serialize)]
struct Warning {
    /// The realisation's packing seed.
    seed: u64,
    #[serde(flatten)]
    flag: loading::Flag,
}

/// Means and sample standard deviations over the realisations without a flag.
#[derive(Serialize)]
struct Unflagged {
    realizations: usize,
    youngs_modulus_pa: f64,
    youngs_modulus_pa_std: f64,
    poissons_ratio: f64,
    poissons_ratio_std: f64,
    strength_pa: f64,
    strength_pa_std: f64,
}

/// Mean and sample standard deviation of one reading over realisations.
fn column(rs: &[&Realization], f: impl Fn(&CurveSummary) -> f64) -> (f64, f64) {
    mean_std(&rs.iter().map(|r| f(&r.summary)).collect::<Vec<_>>())
}

/// Flagged readings printed in full; the rest are counted.
const MAX_PRINTED_WARNINGS: usize = 10;

/// Runs the realisations and writes DIR/curve.csv (first realisation), DIR/summary.json
/// and DIR/curve.svg. Returns the summary's mean values.
pub fn run<const D: usize>(opt: &CurveOptions) -> Result<CurveSummary> {
    let t = std::time::Instant::now();
    let rs = run_all::<D>(opt)?;
    // A curve built from relaxations that stopped above the tolerance says so.
    let unconverged: usize = rs.iter().map(|r| r.curve.unconverged_relaxations).sum();
    if let Some((k, w)) = rs.iter().enumerate().max_by(|a, b| {
        a.1.curve
            .worst_residual_over_tol
            .total_cmp(&b.1.curve.worst_residual_over_tol)
    }) && unconverged > 0
    {
        eprintln!(
            "warning: {unconverged} relaxation(s) stopped above the force tolerance (the worst \
             at {:.3}x the tolerance, strain {:.5}, seed {}): the curve is less accurate \
             there (summary.json: unconverged_relaxations)",
            w.curve.worst_residual_over_tol,
            w.curve.worst_residual_strain,
            opt.packing.seed + k as u64
        );
    }
    // Readings no isotropic solid gives: flagged, printed and counted, never dropped.
    let flagged: Vec<Vec<loading::Flag>> =
        rs.iter().map(|r| loading::flags(&r.summary, D)).collect();
    let warnings: Vec<Warning> = flagged
        .iter()
        .enumerate()
        .flat_map(|(k, f)| {
            f.iter().map(move |flag| Warning {
                seed: opt.packing.seed + k as u64,
                flag: flag.clone(),
            })
        })
        .collect();
    for w in warnings.iter().take(MAX_PRINTED_WARNINGS) {
        eprintln!(
            "warning: seed {}: {}: not the reading of an isotropic elastic solid \
             (summary.json: warnings)",
            w.seed, w.flag
        );
    }
    if warnings.len() > MAX_PRINTED_WARNINGS {
        eprintln!(
            "warning: {} more flagged readings in summary.json",
            warnings.len() - MAX_PRINTED_WARNINGS
        );
    }
    let clean: Vec<&Realization> = rs
        .iter()
        .zip(&flagged)
        .filter(|(_, f)| f.is_empty())
        .map(|(r, _)| r)
        .collect();
    let flagged_realizations = rs.len() - clean.len();
    let unflagged = (flagged_realizations > 0 && !clean.is_empty()).then(|| {
        let (e, e_s) = column(&clean, |s| s.youngs_modulus_pa);
        let (nu, nu_s) = column(&clean, |s| s.poissons_ratio);
        let (st, st_s) = column(&clean, |s| s.strength_pa);
        Unflagged {
            realizations: clean.len(),
            youngs_modulus_pa: e,
            youngs_modulus_pa_std: e_s,
            poissons_ratio: nu,
            poissons_ratio_std: nu_s,
            strength_pa: st,
            strength_pa_std: st_s,
        }
    });
    if flagged_realizations > 0 {
        eprintln!(
            "warning: {flagged_realizations} of {} realisation(s) flagged; the means include \
             them (summary.json: unflagged holds the means without them)",
            rs.len()
        );
    }
    let seconds = t.elapsed().as_secs_f64();
    let all: Vec<&Realization> = rs.iter().collect();
    let col = |f: &dyn Fn(&CurveSummary) -> f64| column(&all, f);
    let (e, e_s) = col(&|s| s.youngs_modulus_pa);
    let (ep, ep_s) = col(&|s| s.youngs_modulus_platen_pa);
    let (ef, ef_s) = col(&|s| s.youngs_modulus_fit_pa);
    let (eb, eb_s) = col(&|s| s.youngs_modulus_bulk_pa);
    let (nu, nu_s) = col(&|s| s.poissons_ratio);
    let (st, st_s) = col(&|s| s.strength_pa);
    let (sp, sp_s) = col(&|s| s.strain_at_peak);
    let (bp, bp_s) = col(&|s| s.broken_fraction_at_peak);
    let (be, be_s) = col(&|s| s.broken_fraction_end);
    let first = &rs[0];
    let file = SummaryFile {
        schema: "dem-fit/curve-summary/1",
        version: env!("CARGO_PKG_VERSION"),
        build: crate::provenance::BUILD_ID,
        invocation: crate::provenance::Invocation::here(crate::cluster::ranks().size),
        size_m: super::pack::size_vector::<D>(&opt.size)?
            .iter()
            .copied()
            .collect(),
        test: opt.load.kind.name(),
        dim: D,
        n: first.curve.n,
        bonds: first.curve.bonds,
        realizations: rs.len(),
        alpha_pa: opt.alpha,
        beta_pa: opt.beta,
        gamma: opt.gamma,
        model: crate::card::CardModel::of(opt.model),
        density_kg_m3: opt.density,
        packing: opt.packing,
        load: opt.load,
        youngs_modulus_pa: e,
        youngs_modulus_pa_std: e_s,
        youngs_modulus_platen_pa: ep,
        youngs_modulus_platen_pa_std: ep_s,
        youngs_modulus_fit_pa: ef,
        youngs_modulus_fit_pa_std: ef_s,
        youngs_modulus_bulk_pa: eb,
        youngs_modulus_bulk_pa_std: eb_s,
        poissons_ratio: nu,
        poissons_ratio_std: nu_s,
        strength_pa: st,
        strength_pa_std: st_s,
        strain_at_peak: sp,
        strain_at_peak_std: sp_s,
        peak_reached: rs.iter().filter(|r| r.summary.peak_reached).count(),
        broken_fraction_at_peak: bp,
        broken_fraction_at_peak_std: bp_s,
        broken_fraction_end: be,
        broken_fraction_end_std: be_s,
        unconverged_relaxations: unconverged,
        worst_residual_over_tol: rs
            .iter()
            .map(|r| r.curve.worst_residual_over_tol)
            .fold(0.0, f64::max),
        fire_iterations: rs.iter().map(|r| r.curve.fire_iterations).sum(),
        newton: rs
            .iter()
            .fold(crate::loading::NewtonCounts::default(), |a, r| {
                a.plus(&r.curve.newton)
            }),
        neighbour_builds: rs.iter().map(|r| r.curve.neighbour_builds).sum(),
        relaxations: rs.iter().map(|r| r.curve.relaxations).sum(),
        predictor_fallbacks: rs.iter().map(|r| r.curve.predictor_fallbacks).sum(),
        warnings,
        flagged_realizations,
        unflagged,
        seconds,
    };
    write_atomic(
        &opt.out.join("curve.csv"),
        curve_csv(&first.curve).as_bytes(),
    )?;
    write_json(&opt.out.join("summary.json"), &file)?;
    let title = format!(
        "{}D {}: N = {}, Θ = {}, α = {:.3e} Pa, β = {:.3e} Pa, γ = {}",
        D,
        opt.load.kind.name(),
        first.curve.n,
        opt.packing.theta,
        opt.alpha,
        opt.beta,
        opt.gamma
    );
    let curves: Vec<(String, &Curve)> = rs
        .iter()
        .enumerate()
        .map(|(k, r)| (format!("seed {}", opt.packing.seed + k as u64), &r.curve))
        .collect();
    plot::curve_svg(&opt.out.join("curve.svg"), &title, &curves, Some(e), None)?;
    Ok(CurveSummary {
        youngs_modulus_pa: e,
        youngs_modulus_platen_pa: ep,
        youngs_modulus_fit_pa: ef,
        youngs_modulus_bulk_pa: eb,
        poissons_ratio: nu,
        strength_pa: st,
        strain_at_peak: sp,
        peak_reached: rs.iter().all(|r| r.summary.peak_reached),
        broken_fraction_at_peak: bp,
        broken_fraction_end: be,
        modulus_points: first.summary.modulus_points,
    })
}

/// The CSV of a curve: `strain,stress_pa,broken_bonds,broken_fraction,spring_j,
/// repulsion_j,dissipated_j,fire_iterations`.
pub fn curve_csv(c: &Curve) -> String {
    let mut t = crate::io::CsvTable::new(&[
        "strain",
        "stress_pa",
        "broken_bonds",
        "broken_fraction",
        "spring_j",
        "repulsion_j",
        "dissipated_j",
        "fire_iterations",
    ]);
    for p in &c.points {
        t.row(&[
            &p.strain,
            &p.stress_pa,
            &p.broken_bonds,
            &p.broken_fraction,
            &p.spring_j,
            &p.repulsion_j,
            &p.dissipated_j,
            &p.fire_iterations,
        ]);
    }
    t.text()
}

//! `dem-fit curve`: one quasi-static tension or compression test.

use super::*;
use anyhow::Context;

#[derive(Args, Debug)]
pub(crate) struct CurveArgs {
    /// Test: tension or compression.
    #[arg(long, value_enum, default_value = "tension")]
    pub(crate) test: TestArg,
    /// Take α, β, γ, the packing, the density and the dimension from a material card;
    /// the other options still override.
    #[arg(long)]
    pub(crate) card: Option<PathBuf>,
    /// Dimension: 2 or 3 (default 2, or the card's).
    #[arg(long)]
    pub(crate) dim: Option<usize>,
    /// Number of particles.
    #[arg(long, default_value_t = 2500)]
    pub(crate) n: usize,
    /// Packing fraction Θ (default 0.9 in 2D, 0.75 in 3D for `relaxed`; 1.5 for `random`).
    #[arg(long)]
    pub(crate) theta: Option<f64>,
    /// Placement protocol (default relaxed, or the card's).
    #[command(flatten)]
    pub(crate) pk: PackingArgs,
    /// Model options beyond the paper (default: the card's, else the paper's model).
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// Repulsion prefactor α (Pa; default 20e9).
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) alpha: Option<f64>,
    /// Cohesion prefactor β (Pa; default 350e9).
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) beta: Option<f64>,
    /// Compressive failure ratio γ, 0 < γ < 1 (default 0.9).
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) gamma: Option<f64>,
    /// Density (kg/m³; default 3210).
    #[arg(long)]
    pub(crate) density: Option<f64>,
    /// Sample size in m: one value or one per axis (loaded along the last axis).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.01",
        allow_negative_numbers = true
    )]
    pub(crate) size: Vec<f64>,
    /// Seed of the first realisation (the others use seed + 1, seed + 2, ...).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Number of realisations, run in parallel; the summary holds means and `_std`.
    #[arg(long, default_value_t = 1)]
    pub(crate) realizations: usize,
    /// Strain per increment. Default: the card's `fit.load`, else 2e-4.
    #[arg(long)]
    pub(crate) strain_increment: Option<f64>,
    /// Force tolerance of the relaxations relative to β·R0². Default: the card's
    /// `fit.load`, else 2e-4.
    #[arg(long)]
    pub(crate) f_tol: Option<f64>,
    /// The relaxation: newton (Newton's method with the exact sparse Hessian) or fire
    /// (dynamic relaxation). Default: the card's, else newton.
    #[arg(long, value_enum)]
    pub(crate) solver: Option<dem_fit::loading::Solver>,
    /// Strain at which the test stops at the latest. Default: the card's `fit.load`,
    /// else 0.1 in tension and 0.3 in compression.
    #[arg(long)]
    pub(crate) max_strain: Option<f64>,
    /// Stop once the strain passes this many times the strain at the peak (after the
    /// first break; 0 = off). Default 2: a later, higher peak of a multi-crack tail is
    /// missed beyond it (docs/calibration.md, `dem-fit curve`, for the cost of lower values).
    #[arg(long)]
    pub(crate) peak_strain_factor: Option<f64>,
    /// Stop once the stress has fallen below this fraction of its peak (after the first
    /// break). Default: the card's `fit.load`, else 0.6 (docs/calibration.md: no strength changed in 87 of 88 paired samples against
    /// 0.3).
    #[arg(long)]
    pub(crate) stop_fraction: Option<f64>,
    /// Platens: frictionless (axial coordinate held, free to slide across) or clamped
    /// (every coordinate held). Default: the card's calibration platens, else
    /// frictionless.
    #[arg(long, value_enum)]
    pub(crate) platens: Option<PlatensArg>,
    /// Output folder.
    #[arg(long, default_value = "out/curve")]
    pub(crate) out: PathBuf,
}

pub(crate) fn curve_cmd(a: &CurveArgs) -> Result<()> {
    use dem_fit::app::curve::{self, CurveOptions};
    use dem_fit::loading::LoadSpec;
    use dem_fit::packing::PackingSpec;
    use std::io::IsTerminal;
    let card = match &a.card {
        Some(p) => Some(dem_fit::card::MaterialCard::read(p).context("--card")?),
        None => None,
    };
    let dim = a.dim.or(card.as_ref().map(|c| c.dim)).unwrap_or(2);
    check_dim(dim)?;
    let kind = dem_fit::loading::TestKind::from(a.test);
    let card_protocol = card.as_ref().map(|c| c.protocol()).transpose()?;
    let protocol = a.pk.protocol(ProtocolArg::Relaxed, card_protocol)?;
    let theta = a
        .theta
        .or(card.as_ref().map(|c| c.packing.theta))
        .unwrap_or(default_theta_for(protocol, dim));
    let alpha = a
        .alpha
        .or(card.as_ref().map(|c| c.alpha_pa))
        .unwrap_or(dem_fit::model::REFERENCE_ALPHA_PA);
    let beta = a
        .beta
        .or(card.as_ref().map(|c| c.beta_pa))
        .unwrap_or(dem_fit::model::REFERENCE_BETA_PA);
    let gamma = a
        .gamma
        .or(card.as_ref().map(|c| c.gamma))
        .unwrap_or(dem_fit::model::REFERENCE_GAMMA);
    let density = a
        .density
        .or(card.as_ref().map(|c| c.density_kg_m3))
        .unwrap_or(dem_fit::model::REFERENCE_DENSITY_KG_M3);
    let mut load = card
        .as_ref()
        .map_or_else(|| LoadSpec::new(kind), |c| c.calibration_load(kind));
    if let Some(v) = a.strain_increment {
        load.strain_increment = v;
    }
    if let Some(v) = a.f_tol {
        load.f_tol_rel = v;
    }
    if let Some(v) = a.solver {
        load.solver = v;
    }
    if let Some(v) = a.max_strain {
        load.max_strain = v;
    }
    if let Some(v) = a.peak_strain_factor {
        load.peak_strain_factor = v;
    }
    if let Some(v) = a.stop_fraction {
        load.stop_fraction = v;
    }
    if let Some(p) = a.platens {
        load.platens = p.platens();
    }
    validate_load(&load)?;
    dem_fit::model::ModelParams {
        alpha,
        beta,
        gamma,
        r0: 1.0,
        options: ModelOptions::PAPER,
    }
    .validate()
    .map_err(|e| {
        as_flag(
            e,
            &[
                ("alpha", "--alpha"),
                ("beta", "--beta"),
                ("gamma", "--gamma"),
            ],
        )
    })?;
    let opt = CurveOptions {
        n: a.n,
        packing: PackingSpec {
            theta,
            protocol,
            seed: a.seed,
        },
        size: a.size.clone(),
        alpha,
        beta,
        gamma,
        density,
        model: a.model.options(card.as_ref())?,
        load,
        realizations: a.realizations,
        out: a.out.clone(),
        progress: std::io::stderr().is_terminal(),
        stop: stop_on_signals(),
    };
    let t = std::time::Instant::now();
    let s = dem_fit::by_dim!(dim, curve::run(&opt)).with_context(|| {
        format!(
            "dem-fit curve --test {} --dim {} --n {}",
            kind.name(),
            dim,
            a.n
        )
    })?;
    eprintln!(
        "{} {}D N = {}: E = {}, ν = {:.4}, strength = {} at strain {:.4} %, {} realisation(s) in {:.2} s; wrote {}",
        kind.name(),
        dim,
        a.n,
        stress(s.youngs_modulus_pa, 1e9, "GPa"),
        s.poissons_ratio,
        stress(s.strength_pa, 1e6, "MPa"),
        s.strain_at_peak * 100.0,
        a.realizations,
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// A stress `v` (Pa) in `unit` (`scale` Pa) with four decimals, or in Pa in scientific
/// notation where it is below a thousandth of the unit (a sample of Pa-level moduli).
fn stress(v: f64, scale: f64, unit: &str) -> String {
    if v == 0.0 || v.abs() >= 1e-3 * scale || !v.is_finite() {
        format!("{:.4} {unit}", v / scale)
    } else {
        format!("{v:.4e} Pa")
    }
}

//! `dem-fit --material M` and `dem-fit fit`: the calibration.

use super::*;
use anyhow::Context;

#[derive(Args, Debug)]
pub(crate) struct FitArgs {
    /// Material to calibrate: a target file materials/M.json (sic, al2o3, alon, ...).
    #[arg(long)]
    pub(crate) material: Option<String>,
    /// Accuracy: quick (N = 800, 2 realisations, the charted start alone, no checks),
    /// standard (N = 800, 8 realisations, 8 iterations) or precise (N = 800, 16
    /// realisations, 15 iterations); both with 8-realisation checks at N and 4 N.
    #[arg(
        long,
        value_enum,
        default_value = "standard",
        hide_possible_values = true
    )]
    pub(crate) accuracy: AccuracyArg,
    /// Dimension: 2 or 3.
    #[arg(long, default_value_t = 2)]
    pub(crate) dim: usize,
    /// Seed of the first packing realisation (common random numbers: seed, seed + 1, ...).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Target weights, e.g. `et=0,ec=1,st=1,sc=1` (tensile and compressive modulus,
    /// tensile and compressive strength; unnamed keys keep their defaults).
    #[arg(long, default_value = "")]
    pub(crate) weights: String,
    /// Override the level's particles per sample.
    #[arg(long)]
    pub(crate) n: Option<usize>,
    /// Override the level's realisations per evaluation.
    #[arg(long)]
    pub(crate) realizations: Option<usize>,
    /// Override the level's search iteration limit (Nelder-Mead's; the extended model's
    /// secant search takes at most 4 of them).
    #[arg(long)]
    pub(crate) max_iters: Option<u64>,
    /// Size check: rerun the fitted card at this many times N on fresh seeds and record
    /// which predictions hold, after the same check on fresh seeds at N (0 skips both;
    /// default 4, and 0 for --accuracy quick).
    #[arg(long)]
    pub(crate) check: Option<usize>,
    /// Put γ into the optimiser's simplex (by default γ comes from the chart: uniaxial
    /// tests hardly depend on it).
    #[arg(long)]
    pub(crate) fit_gamma: bool,
    /// Extended model: fit the angle stiffness κ to the target Poisson's ratio first (on
    /// the elastic probes of the fit's packings; at small strain ν depends on κ and the
    /// packing alone), then ε_t and γ at that κ. The default for the extended model
    /// unless --angle-stiffness fixes κ; the flag only says so.
    #[arg(long, conflicts_with_all = ["angle_stiffness", "no_fit_poisson"])]
    pub(crate) fit_poisson: bool,
    /// Extended model: keep κ = 0.1 (or --angle-stiffness) instead of fitting it to the
    /// target Poisson's ratio.
    #[arg(long)]
    pub(crate) no_fit_poisson: bool,
    /// Put the packing fraction Θ into the optimiser's simplex as well (by default the
    /// chart chooses the packing and the simplex moves α/β, and γ with --fit-gamma; a 3D
    /// protocol without a bundled chart always has Θ in the simplex).
    #[arg(long)]
    pub(crate) free_theta: bool,
    /// Start afresh: remove the evaluation log OUT/M-evaluations.log that an unfinished
    /// run of this fit left (by default a fit started again after a kill or a stop
    /// replays it, and writes the same card).
    #[arg(long)]
    pub(crate) fresh: bool,
    /// Force tolerance of the tests' relaxations, relative to β·R0² (default: 1e-3 on the
    /// bidisperse packing, 2e-4 on the others); the card records it.
    #[arg(long)]
    pub(crate) f_tol: Option<f64>,
    /// The relaxation of the tests: newton (Newton's method with the exact sparse
    /// Hessian, the default) or fire (dynamic relaxation, 3-5× slower on the SiC card at
    /// the same strengths); the card records it.
    #[arg(long, value_enum, default_value = "newton")]
    pub(crate) solver: dem_fit::loading::Solver,
    /// Packing protocol of the calibration samples (default: bidisperse in 2D, relaxed in
    /// 3D; 2D needs a protocol with a bundled chart: relaxed or bidisperse).
    #[command(flatten)]
    pub(crate) pk: PackingArgs,
    /// Folder of target files to read instead of the bundled ones (materials/, embedded in
    /// the binary).
    #[arg(long)]
    pub(crate) materials: Option<PathBuf>,
    /// Output folder: DIR/M.json (the card), M-tension.svg, M-compression.svg, M-history.csv.
    /// The default lies outside the versioned tree, so that a fit never replaces a bundled
    /// card (`--out fits` does, on purpose).
    #[arg(long, default_value = "out/fits")]
    pub(crate) out: PathBuf,
    /// The model to calibrate: extended (the default for a ceramic: λ = 0.97, a bond
    /// strain ε_t, angle springs κ fitted to the target ν; the fit then moves ε_t and γ on
    /// the bidisperse packing at Θ = 1.2 and weighs E_t, E_c, σt, σc alike) or paper (Steinhauser's Eqs.
    /// 1-4, the default for a metal; the fit moves α/β from the bundled chart). The
    /// target file's `class` decides the default. --repulsion-onset and --angle-stiffness
    /// override λ and κ; --tensile-strain alone also makes a fit of options (its value is
    /// only the criterion's kind: the fit moves ε_t).
    #[arg(long, value_enum)]
    pub(crate) model: Option<ModelArg>,
    #[command(flatten)]
    pub(crate) options: ModelArgs,
}

pub(crate) fn fit_cmd(a: &FitArgs) -> Result<()> {
    use dem_fit::fit::{self, Accuracy, FitOptions, objective::Weights};
    let Some(m) = &a.material else {
        bail!("missing --material: name a target file of materials/ (e.g. --material sic)");
    };
    check_dim(a.dim)?;
    let accuracy = Accuracy::from(a.accuracy);
    let material = dem_fit::material::MaterialTargets::named(m, a.materials.as_deref())?;
    let model = a.options.over(ModelArg::options(a.model, &material))?;
    if a.fit_poisson && model.is_paper() {
        bail!(
            "--fit-poisson needs the extended model (--model extended): the paper's model has no \
             angle springs to fit"
        );
    }
    let weights = Weights::parse_over(&a.weights, Weights::for_model(&model))?;
    if a.n == Some(0) {
        bail!("invalid --n 0: expected at least 1 particle");
    }
    let opt = FitOptions {
        material,
        dim: a.dim,
        accuracy,
        n: a.n,
        realizations: a.realizations,
        max_iters: a.max_iters,
        seed: a.seed,
        protocol: a
            .pk
            .protocol(ProtocolArg::of(dem_fit::fit::default_protocol(a.dim)), None)?,
        weights,
        out: a.out.clone(),
        size: 0.01,
        // A bar on a terminal, a line every 30 s otherwise (fit::search::Progress).
        progress: true,
        check_factor: a.check,
        fit_gamma: a.fit_gamma,
        fix_theta: !a.free_theta,
        f_tol_rel: a.f_tol,
        solver: a.solver,
        model,
        fit_poisson: a.options.fits_poisson(&model, a.no_fit_poisson),
        stop: stop_on_signals(),
        resume: true,
    };
    if a.fresh && dem_fit::cluster::writes_files() {
        let log = opt
            .out
            .join(format!("{}-evaluations.log", opt.material.material));
        if log.exists() {
            std::fs::remove_file(&log)
                .with_context(|| format!("--fresh: removing {}", log.display()))?;
        }
    }
    let set = accuracy.settings();
    eprintln!(
        "fit {m} ({}D, {} accuracy: N = {}, {} realisations, <= {} iterations; weights E_t {}, E_c {}, σt {}, σc {})",
        a.dim,
        accuracy.name(),
        a.n.unwrap_or(set.n),
        a.realizations.unwrap_or(set.realizations),
        a.max_iters.unwrap_or(set.max_iters),
        weights.0[0],
        weights.0[1],
        weights.0[2],
        weights.0[3]
    );
    let r = fit::run(&opt).with_context(|| format!("dem-fit --material {m}"))?;
    let c = &r.card;
    println!(
        "{m}: alpha = {:.4e} Pa, beta = {:.4e} Pa, gamma = {:.4}, {} theta = {:.4}",
        c.alpha_pa, c.beta_pa, c.gamma, c.packing.protocol, c.packing.theta
    );
    if let (Some(p), Some(e)) = (c.predicted, c.relative_error) {
        let (p, e) = (p.values.to_array(), e.values.to_array());
        for (k, (label, unit, scale)) in [
            ("E (tension)", "GPa", 1e9),
            ("E (compression)", "GPa", 1e9),
            ("tensile strength", "MPa", 1e6),
            ("compressive strength", "MPa", 1e6),
        ]
        .into_iter()
        .enumerate()
        {
            println!(
                "  {label:<21} {:>9.1} ± {:>7.1} {unit}  ({:+.1} %)",
                p[k].mean / scale,
                p[k].std / scale,
                e[k] * 100.0
            );
        }
    }
    if !c.out_of_reach.is_empty() {
        eprintln!("out of reach: {}", c.out_of_reach.join(", "));
    }
    let check = c.check.as_ref();
    let fresh = check.and_then(|c| c.fresh_seeds.as_deref());
    if !c.seed_dependent.is_empty() {
        eprintln!(
            "seed-dependent (failed the bar on {} fresh seeds at N = {}): {}",
            fresh.map_or(0, |f| f.seeds.len()),
            fresh.map_or(0, |f| f.n),
            c.seed_dependent.join(", ")
        );
    }
    if !c.size_dependent.is_empty() {
        eprintln!(
            "size-dependent (failed the bar on {} fresh seeds at N = {}): {}",
            check.map_or(0, |c| c.seeds.len()),
            check.map_or(0, |c| c.n),
            c.size_dependent.join(", ")
        );
    }
    for n in &c.notes {
        eprintln!("note: {n}");
    }
    eprintln!(
        "{} simulations in {:.1} s; wrote {}",
        c.fit.as_ref().map_or(0, |f| f.simulations),
        c.fit.as_ref().map_or(0.0, |f| f.seconds),
        r.files
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

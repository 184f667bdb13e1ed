//! `dem-fit study`: the measured studies (accuracy, Fig. 4, size, paired, levels).

use super::*;
use anyhow::Context;
use clap::Subcommand;

#[derive(Args, Debug)]
pub(crate) struct StudyArgs {
    #[command(subcommand)]
    pub(crate) which: Study,
}

/// The studies.
#[derive(Subcommand, Debug)]
pub(crate) enum Study {
    /// Error of E, σt, σc against wall time for each accuracy knob of a quasi-static test;
    /// with `--material`, what each accuracy level of the fit buys and costs
    #[command(
        after_help = "Examples:\n  dem-fit study accuracy --out out/accuracy\n  dem-fit study accuracy --material sic --out out/levels\n  dem-fit study accuracy --material sic --levels quick,standard --out out/levels"
    )]
    Accuracy(AccuracyArgs),
    /// The paper's Fig. 4b: mean tension curves for N = 625, 2500, 10⁴ and the moduli
    #[command(
        after_help = "Examples:\n  dem-fit study fig4 --out docs\n  dem-fit study fig4 --quick --seeds 1 --moduli-seeds 3 --out out/fig4"
    )]
    Fig4(Fig4Args),
    /// E and the strengths on fresh packings at N, 4 N and 16 N (does a card hold at
    /// other N?)
    #[command(
        after_help = "Examples:\n  dem-fit study size --card fits/sic.json --seeds 8 --out out/size\n  dem-fit study size --card fits/sic.json --ns 800,3200 --seeds 8 --out out/size"
    )]
    Size(SizeArgs),
    /// One test knob's values on the same packings: strength changes seed by seed
    #[command(
        after_help = "Examples:\n  dem-fit study paired --knob f_tol_rel --values 1e-3,2e-4 --seeds 8 --out out/paired\n  dem-fit study paired --card fits/sic.json --knob strain_increment --values 2e-4,1e-4 --out out/paired\n  dem-fit study paired --card fits/paper/sic.json --knob solver --values 0,1 --seeds 16 --out out/solver"
    )]
    Paired(PairedArgs),
}

/// Options every study takes.
#[derive(Args, Debug)]
pub(crate) struct CommonArgs {
    /// Packing seeds per setting.
    #[arg(long, default_value_t = 2)]
    pub(crate) seeds: usize,
    /// Output folder.
    #[arg(long, default_value = "out/study")]
    pub(crate) out: PathBuf,
}

/// The sample of `study fig4`, `size` and `paired`: the `dem-fit curve` defaults, a
/// card's sample and model where one is given, then these options.
#[derive(Args, Debug)]
pub(crate) struct SampleArgs {
    /// The sample and model from a material card (its fitted N unless `--n`).
    #[arg(long)]
    pub(crate) card: Option<PathBuf>,
    /// Particles per sample (default: the study's, or the card's fitted N).
    #[arg(long)]
    pub(crate) n: Option<usize>,
    /// Placement protocol (default relaxed, or the card's).
    #[command(flatten)]
    pub(crate) pk: PackingArgs,
    /// Model options beyond the paper (default: the card's, else the paper's model).
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// Packing fraction Θ (default: the card's, or the protocol's default; Fig. 4: 0.9).
    #[arg(long)]
    pub(crate) theta: Option<f64>,
    /// Repulsion prefactor α (Pa; default the card's or 20e9).
    #[arg(long)]
    pub(crate) alpha: Option<f64>,
    /// Cohesion prefactor β (Pa; default the card's or 350e9).
    #[arg(long)]
    pub(crate) beta: Option<f64>,
    /// Platens (default the card's calibration platens, else frictionless).
    #[arg(long, value_enum)]
    pub(crate) platens: Option<PlatensArg>,
    /// The relaxation of the tests (default: the card's, or newton without a card).
    #[arg(long, value_enum)]
    pub(crate) solver: Option<dem_fit::loading::Solver>,
}

/// Options of `study accuracy`.
#[derive(Args, Debug)]
pub(crate) struct AccuracyArgs {
    #[command(flatten)]
    pub(crate) common: CommonArgs,
    /// A small, fast version (N = 400-800), for a quick look or a test.
    #[arg(long)]
    pub(crate) quick: bool,
    /// Fit this material (a bundled target file) at each of `--levels`, check every card
    /// on max(8, K) fresh packings at N and 4 N, and report what each level buys and
    /// costs: DIR/levels.csv, DIR/levels.svg, DIR/<level>/ (the cards).
    #[arg(long)]
    pub(crate) material: Option<String>,
    /// With `--material`: folder of target files to read instead of the bundled ones.
    #[arg(long)]
    pub(crate) materials: Option<PathBuf>,
    /// With `--material`: the levels to compare.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "quick,standard,precise"
    )]
    pub(crate) levels: Vec<AccuracyArg>,
    /// With `--material`: particles per sample of every level (default: the levels').
    #[arg(long)]
    pub(crate) n: Option<usize>,
    /// With `--material`: the model the levels fit, as `dem-fit --material M --model`
    /// (default: the target file's class decides, extended for a ceramic).
    #[arg(long = "model", value_enum)]
    pub(crate) model_kind: Option<ModelArg>,
    /// With `--material` and `--tensile-strain`: the levels fit the model options (ε_t
    /// and γ, as `dem-fit --material M --tensile-strain …` does; `--repulsion-onset 0.97
    /// --tensile-strain 1e-3 --angle-stiffness 0.1` is `--model extended`).
    #[command(flatten)]
    pub(crate) model: ModelArgs,
}

/// Options of `study fig4`.
#[derive(Args, Debug)]
pub(crate) struct Fig4Args {
    #[command(flatten)]
    pub(crate) common: CommonArgs,
    /// N = 400 and 1600 instead of 625, 2500 and 10⁴.
    #[arg(long)]
    pub(crate) quick: bool,
    /// Seeds of the modulus table (the seeds beyond --seeds run the elastic probe only;
    /// default: --seeds).
    #[arg(long)]
    pub(crate) moduli_seeds: Option<usize>,
    #[command(flatten)]
    pub(crate) sample: SampleArgs,
}

/// Options of `study size`.
#[derive(Args, Debug)]
pub(crate) struct SizeArgs {
    #[command(flatten)]
    pub(crate) common: CommonArgs,
    /// The first packing seed (the others follow it: seed, seed + 1, …). A card's own
    /// checks use 1001… (fresh: its fit used 1…).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Particle counts (default: N, 4 N and 16 N of the card's or --n's N).
    #[arg(long, value_delimiter = ',')]
    pub(crate) ns: Vec<usize>,
    #[command(flatten)]
    pub(crate) sample: SampleArgs,
}

/// Options of `study paired`.
#[derive(Args, Debug)]
pub(crate) struct PairedArgs {
    #[command(flatten)]
    pub(crate) common: CommonArgs,
    /// The test knob: f_tol_rel, strain_increment, peak_strain_factor, stop_fraction or
    /// solver (values 0 = fire, 1 = newton).
    #[arg(long, default_value = "f_tol_rel")]
    pub(crate) knob: String,
    /// The knob's values, comma-separated; the first is the reference.
    #[arg(long, value_delimiter = ',', default_values_t = [1e-4, 2e-4, 3e-4])]
    pub(crate) values: Vec<f64>,
    #[command(flatten)]
    pub(crate) sample: SampleArgs,
}

/// The sample of `study paired`, `size` and `fig4`: the `dem-fit curve` defaults with
/// `n` particles, the card's sample and model where one is given, then the options.
pub(crate) fn study_base(
    a: &SampleArgs,
    out: &std::path::Path,
    n: usize,
) -> Result<(usize, dem_fit::app::curve::CurveOptions)> {
    use dem_fit::packing::PackingSpec;
    let card = match &a.card {
        Some(p) => Some(dem_fit::card::MaterialCard::read(p).context("--card")?),
        None => None,
    };
    let dim = card.as_ref().map_or(2, |c| c.dim);
    let card_protocol = card.as_ref().map(|c| c.protocol()).transpose()?;
    let protocol = a.pk.protocol(ProtocolArg::Relaxed, card_protocol)?;
    let n =
        a.n.or(card
            .as_ref()
            .and_then(|c| c.fit.as_ref())
            .map(|f| f.n)
            .filter(|&n| n > 0))
            .unwrap_or(n);
    let mut base = dem_fit::app::study::reference_sample(n);
    base.packing.protocol = protocol;
    if let Some(c) = &card {
        base.packing = PackingSpec {
            theta: c.packing.theta,
            protocol,
            seed: 1,
        };
        if let Some(size) = c.fit.as_ref().map(|f| f.sample_size_m).filter(|&s| s > 0.0) {
            base.size = vec![size];
        }
        (base.alpha, base.beta, base.gamma, base.density) =
            (c.alpha_pa, c.beta_pa, c.gamma, c.density_kg_m3);
        base.load = c.calibration_load(dem_fit::loading::TestKind::Tension);
    } else if a.pk.packing.is_some() && a.theta.is_none() {
        base.packing.theta = default_theta_for(protocol, dim);
    }
    if let Some(t) = a.theta {
        base.packing.theta = t;
    }
    if let Some(v) = a.alpha {
        base.alpha = v;
    }
    if let Some(v) = a.beta {
        base.beta = v;
    }
    if let Some(p) = a.platens {
        base.load.platens = p.platens();
    }
    if let Some(v) = a.solver {
        base.load.solver = v;
    }
    base.model = a.model.options(card.as_ref())?;
    base.out = out.to_path_buf();
    Ok((dim, base))
}

/// `dem-fit study size`: E and the strengths on fresh packings at N, 4 N and 16 N.
fn size_cmd(a: &SizeArgs) -> Result<()> {
    use dem_fit::app::study;
    let (seeds, out) = (a.common.seeds, &a.common.out);
    let (dim, base) = study_base(&a.sample, out, 800)?;
    let ns: Vec<usize> = if a.ns.is_empty() {
        vec![base.n, 4 * base.n, 16 * base.n]
    } else {
        a.ns.clone()
    };
    let t = std::time::Instant::now();
    let rows = dem_fit::by_dim!(dim, study::size(&base, &ns, a.seed, seeds))
        .context("dem-fit study size")?;
    dem_fit::io::write_atomic(&out.join("size.csv"), study::size_csv(&rows).as_bytes())?;
    println!(
        "{:>7} {:>5} {:>18} {:>18} {:>18} {:>18}   (mean ± standard error; CV per realisation)",
        "N", "seeds", "E_t GPa", "E_c GPa", "σt MPa", "σc MPa"
    );
    for r in &rows {
        let (cv, se) = (r.cv(), r.rsem());
        let cell = |k: usize, unit: f64| {
            format!(
                "{:.4} ± {:.1}% ({:.0}%)",
                r.mean[k] / unit,
                100.0 * se[k],
                100.0 * cv[k]
            )
        };
        println!(
            "{:>7} {:>5} {:>18} {:>18} {:>18} {:>18}",
            r.n,
            r.seeds,
            cell(0, 1e9),
            cell(1, 1e9),
            cell(2, 1e6),
            cell(3, 1e6)
        );
    }
    for (k, name) in [(1, "E_c"), (2, "σt"), (3, "σc")] {
        if let Some((x, se)) = study::size_exponent(&rows, k) {
            println!("size exponent of {name}: N^({x:.3} ± {se:.3})");
        }
    }
    eprintln!(
        "study size ({} {}, Θ = {}, α/β = {:.3}) in {:.1} s; wrote {}",
        base.packing.protocol.name(),
        dim,
        base.packing.theta,
        base.alpha / base.beta,
        t.elapsed().as_secs_f64(),
        out.join("size.csv").display()
    );
    Ok(())
}

/// `dem-fit study paired`.
fn paired_cmd(a: &PairedArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.values.is_empty() {
        bail!("invalid --values: expected at least one value");
    }
    let (seeds, out) = (a.common.seeds, &a.common.out);
    let (dim, base) = study_base(&a.sample, out, 2500)?;
    let t = std::time::Instant::now();
    let rows = dem_fit::by_dim!(dim, study::paired(&base, &a.knob, &a.values, seeds))
        .map_err(|e| as_flag(e, &[("knob", "--knob")]))
        .context("dem-fit study paired")?;
    study::write_paired(out, &rows)?;
    println!(
        "{:<12} {:>10} {:>12} {:>9} {:>16} {:>16} {:>8} {:>12} {:>9}",
        "test",
        a.knob,
        "strength MPa",
        "sd %",
        "paired change %",
        "E change %",
        "changed",
        "iterations",
        "seconds"
    );
    for r in &rows {
        let (m, s) = dem_fit::stats::mean_std(&r.strengths);
        println!(
            "{:<12} {:>10} {:>12.1} {:>9.1} {:>8.2} ± {:<5.2} {:>8.3} ± {:<5.3} {:>8} {:>12} {:>9.1}",
            r.test.name(),
            r.value,
            m / 1e6,
            100.0 * s / m,
            100.0 * r.diff_mean,
            100.0 * r.diff_se,
            100.0 * r.modulus_diff_mean,
            100.0 * r.modulus_diff_se,
            format!("{}/{}", r.changed, r.strengths.len()),
            r.fire_iterations + r.newton_iterations,
            r.seconds
        );
    }
    eprintln!(
        "study paired ({}D, N = {}, {} seeds) in {:.1} s; wrote {}",
        dim,
        base.n,
        seeds,
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

pub(crate) fn study_cmd(a: &StudyArgs) -> Result<()> {
    let common = match &a.which {
        Study::Accuracy(x) => &x.common,
        Study::Fig4(x) => &x.common,
        Study::Size(x) => &x.common,
        Study::Paired(x) => &x.common,
    };
    if common.seeds == 0 {
        bail!("invalid --seeds 0: expected at least 1");
    }
    match &a.which {
        Study::Accuracy(x) => match &x.material {
            Some(m) => levels_cmd(x, m),
            None => accuracy_cmd(x),
        },
        Study::Fig4(x) => fig4_cmd(x),
        Study::Size(x) => size_cmd(x),
        Study::Paired(x) => paired_cmd(x),
    }
}

/// `dem-fit study fig4`.
fn fig4_cmd(a: &Fig4Args) -> Result<()> {
    use dem_fit::app::study;
    let (seeds, out) = (a.common.seeds, &a.common.out);
    let t = std::time::Instant::now();
    let ns: &[usize] = if a.quick {
        &[400, 1600]
    } else {
        &[625, 2500, 10_000]
    };
    let (dim, base) = study_base(&a.sample, out, ns[0])?;
    if dim != 2 {
        bail!("dem-fit study fig4 is the paper's 2D figure: the card is 3D");
    }
    let rows = study::fig4(&base, ns, seeds, a.moduli_seeds.unwrap_or(seeds))
        .context("dem-fit study fig4")?;
    study::write_fig4(out, &rows, &base)?;
    for r in &rows {
        let k = (r.seeds as f64).sqrt();
        println!(
            "N = {}: E = {:.1} ± {:.1} GPa (standard deviation over {} seeds; standard error {:.1} GPa), interior E = {:.1} ± {:.1} GPa (standard error {:.1}){}",
            r.n,
            r.e / 1e9,
            r.e_std / 1e9,
            r.seeds,
            r.e_std / 1e9 / k,
            r.e_bulk / 1e9,
            r.e_bulk_std / 1e9,
            r.e_bulk_std / 1e9 / k,
            if r.skipped > 0 {
                format!("; {} seed(s) skipped: packing not rigid", r.skipped)
            } else {
                String::new()
            },
        );
        if r.flagged > 0 {
            println!(
                "  {} of the {} realisations flagged (a reading no isotropic solid gives; \
                 included above): E = {:.1} ± {:.1} GPa without them",
                r.flagged,
                r.seeds,
                r.e_unflagged / 1e9,
                r.e_unflagged_std / 1e9
            );
        }
    }
    if let Some((e_inf, a_s)) = study::fig4_surface_fit(&rows) {
        println!(
            "surface-layer fit E(N) = E∞ (1 − a/√N): E∞ = {:.1} GPa, a = {a_s:.2}",
            e_inf / 1e9
        );
    }
    eprintln!(
        "study fig4 in {:.1} s; wrote {}",
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

/// `dem-fit study accuracy` (without `--material`): each test knob's error against
/// wall time.
fn accuracy_cmd(a: &AccuracyArgs) -> Result<()> {
    use dem_fit::app::study;
    let t = std::time::Instant::now();
    let rows = study::accuracy(a.quick, a.common.seeds).context("dem-fit study accuracy")?;
    study::write_accuracy(&a.common.out, &rows)?;
    let mut table = dem_fit::io::CsvTable::new(&[
        "knob",
        "value",
        "seconds",
        "err_E",
        "err_sigma_t",
        "err_sigma_c",
    ]);
    for r in &rows {
        table.row(&[
            &r.knob,
            &r.value,
            &format!("{:.2}", r.seconds),
            &format!("{:.4}", r.err[0]),
            &format!("{:.4}", r.err[1]),
            &format!("{:.4}", r.err[2]),
        ]);
    }
    print!("{}", table.text());
    eprintln!(
        "study accuracy: {} settings in {:.1} s; wrote {}",
        rows.len(),
        t.elapsed().as_secs_f64(),
        a.common.out.display()
    );
    Ok(())
}

/// `dem-fit study accuracy --material M`: the fit's accuracy levels, measured.
fn levels_cmd(a: &AccuracyArgs, m: &str) -> Result<()> {
    use dem_fit::app::levels::{self, LevelRow};
    use dem_fit::fit::{Accuracy, FitOptions, objective::Weights};
    let levels_list: Vec<Accuracy> = a.levels.iter().map(|&l| l.into()).collect();
    let t = std::time::Instant::now();
    let material = dem_fit::material::MaterialTargets::named(m, a.materials.as_deref())?;
    // The model, and the flags over it, as `dem-fit --material M` takes them.
    let model = a.model.over(ModelArg::options(a.model_kind, &material))?;
    // As `dem-fit --material M` fits: κ to ν for the extended model.
    let fit_poisson = a.model.fits_poisson(&model, false);
    let base = FitOptions {
        material,
        dim: 2,
        accuracy: Accuracy::Standard,
        n: a.n,
        realizations: None,
        max_iters: None,
        seed: 1,
        protocol: dem_fit::fit::default_protocol(2),
        weights: Weights::for_model(&model),
        out: a.common.out.clone(),
        size: 0.01,
        progress: true,
        check_factor: None,
        fit_gamma: false,
        fix_theta: true,
        f_tol_rel: None,
        solver: dem_fit::loading::Solver::Newton,
        model,
        fit_poisson,
        stop: stop_on_signals(),
        resume: true,
    };
    let rows =
        levels::levels(&base, &levels_list, &a.common.out).context("dem-fit study accuracy")?;
    levels::write_levels(&a.common.out, &rows)?;
    let mut table = dem_fit::io::CsvTable::new(&[
        "level",
        "level_s",
        "worst_err_card",
        "worst_err_fresh",
        "worst_err_4n",
        "seed_dependent",
        "size_dependent",
    ]);
    for r in &rows {
        table.row(&[
            &r.level.name(),
            &format!("{:.1}", r.level_s),
            &format!("{:.4}", LevelRow::worst(&r.err_card)),
            &format!("{:.4}", LevelRow::worst(&r.err_fresh)),
            &format!("{:.4}", LevelRow::worst(&r.err_4n)),
            &r.seed_dependent.join(" "),
            &r.size_dependent.join(" "),
        ]);
    }
    print!("{}", table.text());
    eprintln!(
        "study accuracy --material {m}: {} levels in {:.1} s; wrote {}",
        rows.len(),
        t.elapsed().as_secs_f64(),
        a.common.out.display()
    );
    Ok(())
}

//! `dem-fit study`: the measured studies (accuracy, Fig. 4, size, paired, levels).

use super::*;
use anyhow::Context;

#[derive(Args, Debug)]
pub(crate) struct StudyArgs {
    /// Which study: `accuracy` (error against wall time per knob; with `--material`, per
    /// accuracy level of the fit), `fig4` (the paper's
    /// Fig. 4b: mean tension curves for N = 625, 2500, 10⁴) or `paired` (one knob's
    /// values on the same packings, strength changes seed by seed).
    pub(crate) which: String,
    /// `paired`: the test knob (f_tol_rel, strain_increment, peak_strain_factor or
    /// stop_fraction).
    #[arg(long, default_value = "f_tol_rel")]
    pub(crate) knob: String,
    /// `paired`: the knob's values, comma-separated; the first is the reference.
    #[arg(long, value_delimiter = ',', default_values_t = [1e-4, 2e-4, 3e-4])]
    pub(crate) values: Vec<f64>,
    /// `paired`: the sample and model from a material card (its fitted N unless `--n`);
    /// default: the `dem-fit curve` defaults.
    #[arg(long)]
    pub(crate) card: Option<PathBuf>,
    /// `paired`: particles per sample (default 2500, or the card's fitted N).
    #[arg(long)]
    pub(crate) n: Option<usize>,
    /// A small, fast version (N = 400-800), for a quick look or a test.
    #[arg(long)]
    pub(crate) quick: bool,
    /// `accuracy`: fit this material (a bundled target file) at each of `--levels`, check
    /// every card on max(8, K) fresh packings at N and 4 N, and report what each level buys and
    /// costs: DIR/levels.csv, DIR/levels.svg, DIR/<level>/ (the cards).
    #[arg(long)]
    pub(crate) material: Option<String>,
    /// `accuracy --material`: folder of target files to read instead of the bundled ones.
    #[arg(long)]
    pub(crate) materials: Option<std::path::PathBuf>,
    /// `accuracy --material`: the levels to compare.
    #[arg(long, value_delimiter = ',', default_value = "quick,standard,precise")]
    pub(crate) levels: Vec<String>,
    /// Packing seeds per setting.
    #[arg(long, default_value_t = 2)]
    pub(crate) seeds: usize,
    /// `size`: the first packing seed (the others follow it: seed, seed + 1, …). A
    /// card's own checks use 1001… (fresh: its fit used 1…).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// `fig4`: seeds of the modulus table (the seeds beyond --seeds run the elastic
    /// probe only; default: --seeds).
    #[arg(long)]
    pub(crate) moduli_seeds: Option<usize>,
    /// `size`: particle counts (default: N, 4 N and 16 N of the card's or --n's N).
    #[arg(long, value_delimiter = ',')]
    pub(crate) ns: Vec<usize>,
    /// `fig4`, `paired`, `size`: placement protocol (default relaxed, or the card's).
    #[command(flatten)]
    pub(crate) pk: PackingArgs,
    /// `fig4`, `paired`, `size`: model options beyond the paper (default: the card's, else
    /// the paper's model). `accuracy --material`: with --tensile-strain the levels fit
    /// the options (ε_t and γ, as `dem-fit --material M --tensile-strain …` does;
    /// `--repulsion-onset 0.97 --tensile-strain 1e-3 --angle-stiffness 0.1` is
    /// `--model extended`).
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// `fig4`, `paired`, `size`: packing fraction Θ (default: the card's, or the
    /// protocol's default; Fig. 4: 0.9).
    #[arg(long)]
    pub(crate) theta: Option<f64>,
    /// `fig4`, `paired`, `size`: repulsion prefactor α (Pa; default the card's or 20e9).
    #[arg(long)]
    pub(crate) alpha: Option<f64>,
    /// `fig4`, `paired`, `size`: cohesion prefactor β (Pa; default the card's or 350e9).
    #[arg(long)]
    pub(crate) beta: Option<f64>,
    /// `fig4`, `paired`, `size`: platens (default the card's calibration platens, else
    /// frictionless).
    #[arg(long, value_enum)]
    pub(crate) platens: Option<PlatensArg>,
    /// Output folder.
    #[arg(long, default_value = "out/study")]
    pub(crate) out: PathBuf,
}

/// The sample of `study paired`, `size` and `fig4`: the `dem-fit curve` defaults with
/// `n` particles, the card's sample and model where one is given, then the options.
pub(crate) fn study_base(
    a: &StudyArgs,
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
    base.model = a.model.options(card.as_ref())?;
    base.out = a.out.clone();
    Ok((dim, base))
}

/// `dem-fit study size`: E and the strengths on fresh packings at N, 4 N and 16 N.
pub(crate) fn size_cmd(a: &StudyArgs) -> Result<()> {
    use dem_fit::app::study;
    let (dim, base) = study_base(a, 800)?;
    let ns: Vec<usize> = if a.ns.is_empty() {
        vec![base.n, 4 * base.n, 16 * base.n]
    } else {
        a.ns.clone()
    };
    let t = std::time::Instant::now();
    let rows = dem_fit::by_dim!(dim, study::size(&base, &ns, a.seed, a.seeds))
        .context("dem-fit study size")?;
    dem_fit::io::write_atomic(&a.out.join("size.csv"), study::size_csv(&rows).as_bytes())?;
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
        a.out.join("size.csv").display()
    );
    Ok(())
}

/// `dem-fit study paired`.
pub(crate) fn paired_cmd(a: &StudyArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.values.is_empty() {
        bail!("invalid --values: expected at least one value");
    }
    let (dim, base) = study_base(a, 2500)?;
    let t = std::time::Instant::now();
    let rows = dem_fit::by_dim!(dim, study::paired(&base, &a.knob, &a.values, a.seeds))
        .map_err(|e| as_flag(e, &[("knob", "--knob")]))
        .context("dem-fit study paired")?;
    study::write_paired(&a.out, &rows)?;
    println!(
        "{:<12} {:>10} {:>12} {:>9} {:>16} {:>8} {:>12} {:>9}",
        "test",
        a.knob,
        "strength MPa",
        "sd %",
        "paired change %",
        "changed",
        "iterations",
        "seconds"
    );
    for r in &rows {
        let (m, s) = dem_fit::app::curve::mean_std(&r.strengths);
        println!(
            "{:<12} {:>10} {:>12.1} {:>9.1} {:>8.2} ± {:<5.2} {:>8} {:>12} {:>9.1}",
            r.test.name(),
            r.value,
            m / 1e6,
            100.0 * s / m,
            100.0 * r.diff_mean,
            100.0 * r.diff_se,
            format!("{}/{}", r.changed, r.strengths.len()),
            r.fire_iterations,
            r.seconds
        );
    }
    eprintln!(
        "study paired ({}D, N = {}, {} seeds) in {:.1} s; wrote {}",
        dim,
        base.n,
        a.seeds,
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

pub(crate) fn study_cmd(a: &StudyArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.seeds == 0 {
        bail!("invalid --seeds 0: expected at least 1");
    }
    if a.moduli_seeds.is_some() && a.which != "fig4" {
        bail!("--moduli-seeds is an option of `study fig4` only");
    }
    if a.which == "fig4" {
        let t = std::time::Instant::now();
        let ns: &[usize] = if a.quick {
            &[400, 1600]
        } else {
            &[625, 2500, 10_000]
        };
        let (dim, base) = study_base(a, ns[0])?;
        if dim != 2 {
            bail!("dem-fit study fig4 is the paper's 2D figure: the card is 3D");
        }
        let rows = study::fig4(&base, ns, a.seeds, a.moduli_seeds.unwrap_or(a.seeds))
            .context("dem-fit study fig4")?;
        study::write_fig4(&a.out, &rows, &base)?;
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
                }
            );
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
            a.out.display()
        );
        return Ok(());
    }
    if a.which == "paired" {
        return paired_cmd(a);
    }
    if a.which == "size" {
        return size_cmd(a);
    }
    if a.which != "accuracy" {
        bail!(
            "unknown study {:?}: expected accuracy, fig4, paired or size",
            a.which
        );
    }
    if let Some(m) = &a.material {
        return levels_cmd(a, m);
    }
    let t = std::time::Instant::now();
    let rows = study::accuracy(a.quick, a.seeds).context("dem-fit study accuracy")?;
    study::write_accuracy(&a.out, &rows)?;
    println!("knob,value,seconds,err_E,err_sigma_t,err_sigma_c");
    for r in &rows {
        println!(
            "{},{},{:.2},{:.4},{:.4},{:.4}",
            r.knob, r.value, r.seconds, r.err[0], r.err[1], r.err[2]
        );
    }
    eprintln!(
        "study accuracy: {} settings in {:.1} s; wrote {}",
        rows.len(),
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// `dem-fit study accuracy --material M`: the fit's accuracy levels, measured.
pub(crate) fn levels_cmd(a: &StudyArgs, m: &str) -> Result<()> {
    use dem_fit::app::levels::{self, LevelRow};
    use dem_fit::fit::{Accuracy, FitOptions, objective::Weights};
    let levels_list = a
        .levels
        .iter()
        .map(|l| {
            Accuracy::parse(l).map_err(|_| {
                anyhow::anyhow!("invalid --levels {l:?}: expected quick, standard or precise")
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let t = std::time::Instant::now();
    // With --tensile-strain the levels fit the model options, as `dem-fit fit` does.
    let model = a.model.over(ModelOptions::PAPER)?;
    let base = FitOptions {
        material: match &a.materials {
            Some(dir) => dem_fit::material::MaterialTargets::load(m, dir)?,
            None => dem_fit::material::MaterialTargets::bundled(m)?,
        },
        dim: 2,
        accuracy: Accuracy::Standard,
        n: a.n,
        realizations: None,
        max_iters: None,
        seed: 1,
        protocol: dem_fit::fit::default_protocol(2),
        weights: Weights::for_model(&model),
        out: a.out.clone(),
        size: 0.01,
        progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
        check_factor: None,
        fit_gamma: false,
        fix_theta: true,
        f_tol_rel: None,
        model,
    };
    let rows = levels::levels(&base, &levels_list, &a.out).context("dem-fit study accuracy")?;
    levels::write_levels(&a.out, &rows)?;
    println!(
        "level,level_s,worst_err_card,worst_err_fresh,worst_err_4n,seed_dependent,size_dependent"
    );
    for r in &rows {
        println!(
            "{},{:.1},{:.4},{:.4},{:.4},{},{}",
            r.level.name(),
            r.level_s,
            LevelRow::worst(&r.err_card),
            LevelRow::worst(&r.err_fresh),
            LevelRow::worst(&r.err_4n),
            r.seed_dependent.join(" "),
            r.size_dependent.join(" ")
        );
    }
    eprintln!(
        "study accuracy --material {m}: {} levels in {:.1} s; wrote {}",
        rows.len(),
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

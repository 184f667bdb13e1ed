//! The `dem-fit` command line: parses arguments, sets up the thread pool, calls the
//! library and reports errors with context. All the work happens in the library.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use dem_fit::app::pack::{self, PackOptions};
use dem_fit::bench::{self, BenchSpec};
use dem_fit::packing::{Protocol, default_theta};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "dem-fit",
    version,
    about = "Steinhauser's discrete particle model of brittle ceramics: packings, engine benchmark, quasi-static tests and calibration"
)]
struct Cli {
    /// Worker threads (default: all cores). Results are identical for any count.
    #[arg(long, global = true, value_name = "T")]
    threads: Option<usize>,
    /// Material to calibrate (the default action, `dem-fit fit --material M`).
    #[arg(long)]
    material: Option<String>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Make a packing: DIR/packing.json, particles.csv, packing.svg, d0-histogram.svg.
    Pack(PackArgs),
    /// Time S dynamic steps of a relaxed bonded packing; prints one JSON line.
    Bench(BenchArgs),
    /// Quasi-static tension or compression test: DIR/curve.csv, summary.json, curve.svg.
    Curve(CurveArgs),
    /// Measured studies: `study accuracy` (error of E, σt, σc against wall time) and
    /// `study fig4` (the paper's Fig. 4b).
    Study(StudyArgs),
    /// Chart the reachable region: σt/E and σc/E over Θ, α/β and γ (2D), with the
    /// ceramics' targets marked: DIR/reach.csv, reach.svg.
    Reach(ReachArgs),
}

#[derive(Args, Debug)]
struct ReachArgs {
    /// Dimension (2 only for now).
    #[arg(long, default_value_t = 2)]
    dim: usize,
    /// Particles per sample.
    #[arg(long, default_value_t = 800)]
    n: usize,
    /// Packing seeds per point.
    #[arg(long, default_value_t = 2)]
    seeds: usize,
    /// A 4-point grid instead of 18.
    #[arg(long)]
    quick: bool,
    /// Output folder.
    #[arg(long, default_value = "out/reach")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct StudyArgs {
    /// Which study: `accuracy` (error against wall time per knob) or `fig4` (the paper's
    /// Fig. 4b: mean tension curves for N = 625, 2500, 10⁴).
    which: String,
    /// A small, fast version (N = 400-800), for a quick look or a test.
    #[arg(long)]
    quick: bool,
    /// Packing seeds per setting.
    #[arg(long, default_value_t = 2)]
    seeds: usize,
    /// Output folder.
    #[arg(long, default_value = "out/study")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct CurveArgs {
    /// Test: tension or compression.
    #[arg(long, default_value = "tension")]
    test: String,
    /// Take α, β, γ, the packing, the density and the dimension from a material card;
    /// the other options still override.
    #[arg(long)]
    card: Option<PathBuf>,
    /// Dimension: 2 or 3 (default 2, or the card's).
    #[arg(long)]
    dim: Option<usize>,
    /// Number of particles.
    #[arg(long, default_value_t = 2500)]
    n: usize,
    /// Packing fraction Θ (default 0.9 in 2D, 0.75 in 3D for `relaxed`; 1.5 for `random`).
    #[arg(long)]
    theta: Option<f64>,
    /// Placement protocol (default relaxed).
    #[arg(long, value_enum)]
    packing: Option<ProtocolArg>,
    /// Minimum centre distance of the `random` protocol, in units of R0 (default 1).
    #[arg(long)]
    d_min: Option<f64>,
    /// Repulsion prefactor α (Pa; default 20e9).
    #[arg(long, allow_negative_numbers = true)]
    alpha: Option<f64>,
    /// Cohesion prefactor β (Pa; default 350e9).
    #[arg(long, allow_negative_numbers = true)]
    beta: Option<f64>,
    /// Compressive failure ratio γ, 0 < γ < 1 (default 0.9).
    #[arg(long, allow_negative_numbers = true)]
    gamma: Option<f64>,
    /// Density (kg/m³; default 3210).
    #[arg(long)]
    density: Option<f64>,
    /// Sample size in m: one value or one per axis (loaded along the last axis).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.01",
        allow_negative_numbers = true
    )]
    size: Vec<f64>,
    /// Seed of the first realisation (the others use seed + 1, seed + 2, ...).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of realisations, run in parallel; the summary holds means and `_std`.
    #[arg(long, default_value_t = 1)]
    realizations: usize,
    /// Strain per increment.
    #[arg(long)]
    strain_increment: Option<f64>,
    /// FIRE force tolerance relative to β·R0².
    #[arg(long)]
    f_tol: Option<f64>,
    /// Strain at which the test stops at the latest.
    #[arg(long)]
    max_strain: Option<f64>,
    /// Output folder.
    #[arg(long, default_value = "out/curve")]
    out: PathBuf,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ProtocolArg {
    Random,
    Relaxed,
}

#[derive(Args, Debug)]
struct PackArgs {
    /// Dimension: 2 (discs) or 3 (spheres).
    #[arg(long, default_value_t = 2)]
    dim: usize,
    /// Number of particles.
    #[arg(long, default_value_t = 2500)]
    n: usize,
    /// Packing fraction Θ = N·v(R0)/V (default: 0.9 in 2D, 0.75 in 3D for `relaxed`;
    /// 1.5 for `random`).
    #[arg(long)]
    theta: Option<f64>,
    /// Placement protocol.
    #[arg(long, value_enum, default_value_t = ProtocolArg::Relaxed)]
    packing: ProtocolArg,
    /// Minimum centre distance of the `random` protocol, in units of R0.
    #[arg(long, default_value_t = 1.0)]
    d_min: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Sample size in m: one value (square or cube) or one per axis, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.01",
        allow_negative_numbers = true
    )]
    size: Vec<f64>,
    /// Output folder.
    #[arg(long, default_value = "out/pack")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// Dimension: 2 or 3.
    #[arg(long, default_value_t = 2)]
    dim: usize,
    /// Number of particles.
    #[arg(long, default_value_t = 100_000)]
    n: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 200)]
    steps: usize,
    /// Packing fraction Θ (default 0.9 in 2D, 0.75 in 3D).
    #[arg(long)]
    theta: Option<f64>,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder that caches relaxed packings between runs.
    #[arg(long, default_value = ".dem-fit-cache")]
    cache: PathBuf,
    /// Make a new packing even if one is cached.
    #[arg(long)]
    no_cache: bool,
    /// Time one quasi-static test (`tension` or `compression`) at the default accuracy
    /// instead of dynamic steps (use with e.g. `--n 2500`).
    #[arg(long)]
    curve: Option<String>,
}

/// The default Θ of a protocol: 1.5 for `random`, the relaxed default of the dimension.
fn default_theta_for(protocol: Protocol, dim: usize) -> f64 {
    match (protocol, dim) {
        (Protocol::Random { .. }, _) => 1.5,
        (Protocol::Relaxed, 2) => default_theta::<2>(),
        _ => default_theta::<3>(),
    }
}

fn check_dim(dim: usize) -> Result<()> {
    if dim != 2 && dim != 3 {
        bail!("invalid --dim {dim}: expected 2 (discs) or 3 (spheres)");
    }
    Ok(())
}

fn pack_cmd(a: &PackArgs) -> Result<()> {
    check_dim(a.dim)?;
    let protocol = match a.packing {
        ProtocolArg::Random => Protocol::Random { d_min_r0: a.d_min },
        ProtocolArg::Relaxed => Protocol::Relaxed,
    };
    let theta = a.theta.unwrap_or(default_theta_for(protocol, a.dim));
    let opt = PackOptions {
        n: a.n,
        theta,
        protocol,
        seed: a.seed,
        size: a.size.clone(),
        out: a.out.clone(),
    };
    let stats = if a.dim == 2 {
        pack::run::<2>(&opt)
    } else {
        pack::run::<3>(&opt)
    }
    .with_context(|| format!("dem-fit pack --dim {} --n {} --theta {theta}", a.dim, a.n))?;
    eprintln!(
        "packing: N = {}, bonds = {}, mean z = {:.3}, d0 = {:.3e} ± {:.2e} m; wrote {}",
        stats.n,
        stats.bonds,
        stats.mean_z,
        stats.d0_mean,
        stats.d0_std,
        a.out.display()
    );
    Ok(())
}

fn curve_cmd(a: &CurveArgs) -> Result<()> {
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
    let kind = curve::test_kind(&a.test)?;
    let card_protocol = card.as_ref().map(|c| c.protocol()).transpose()?;
    let protocol = match (a.packing, card_protocol) {
        (Some(ProtocolArg::Random), _) => Protocol::Random {
            d_min_r0: a.d_min.unwrap_or(1.0),
        },
        (Some(ProtocolArg::Relaxed), _) => Protocol::Relaxed,
        (None, Some(Protocol::Random { d_min_r0 })) => Protocol::Random {
            d_min_r0: a.d_min.unwrap_or(d_min_r0),
        },
        (None, Some(p)) => p,
        (None, None) => Protocol::Relaxed,
    };
    let theta = a
        .theta
        .or(card.as_ref().map(|c| c.packing.theta))
        .unwrap_or(default_theta_for(protocol, dim));
    let alpha = a
        .alpha
        .or(card.as_ref().map(|c| c.alpha_pa))
        .unwrap_or(20e9);
    let beta = a.beta.or(card.as_ref().map(|c| c.beta_pa)).unwrap_or(350e9);
    let gamma = a.gamma.or(card.as_ref().map(|c| c.gamma)).unwrap_or(0.9);
    let density = a
        .density
        .or(card.as_ref().map(|c| c.density_kg_m3))
        .unwrap_or(3210.0);
    let mut load = LoadSpec::new(kind);
    if let Some(v) = a.strain_increment {
        load.strain_increment = v;
    }
    if let Some(v) = a.f_tol {
        load.f_tol_rel = v;
    }
    if let Some(v) = a.max_strain {
        load.max_strain = v;
    }
    load.validate().map_err(|e| {
        anyhow::anyhow!(
            "{}",
            e.to_string()
                .replace("invalid strain_increment", "invalid --strain-increment")
                .replace("invalid f_tol_rel", "invalid --f-tol")
                .replace("invalid max_strain", "invalid --max-strain")
        )
    })?;
    dem_fit::model::ModelParams {
        alpha,
        beta,
        gamma,
        r0: 1.0,
    }
    .validate()
    .map_err(|e| {
        anyhow::anyhow!(
            "{}",
            e.to_string()
                .replace("invalid alpha", "invalid --alpha")
                .replace("invalid beta", "invalid --beta")
                .replace("invalid gamma", "invalid --gamma")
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
        load,
        realizations: a.realizations,
        out: a.out.clone(),
        progress: std::io::stderr().is_terminal(),
    };
    let t = std::time::Instant::now();
    let s = if dim == 2 {
        curve::run::<2>(&opt)
    } else {
        curve::run::<3>(&opt)
    }
    .with_context(|| format!("dem-fit curve --test {} --dim {} --n {}", a.test, dim, a.n))?;
    eprintln!(
        "{} {}D N = {}: E = {:.4} GPa, strength = {:.4} MPa at strain {:.4} %, {} realisation(s) in {:.2} s; wrote {}",
        a.test,
        dim,
        a.n,
        s.youngs_modulus_pa / 1e9,
        s.strength_pa / 1e6,
        s.strain_at_peak * 100.0,
        a.realizations,
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

fn study_cmd(a: &StudyArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.seeds == 0 {
        bail!("invalid --seeds 0: expected at least 1");
    }
    if a.which == "fig4" {
        let t = std::time::Instant::now();
        let ns: &[usize] = if a.quick {
            &[400, 1600]
        } else {
            &[625, 2500, 10_000]
        };
        let rows = study::fig4(ns, a.seeds).context("dem-fit study fig4")?;
        study::write_fig4(&a.out, &rows)?;
        for (n, _, e, es) in &rows {
            println!("N = {n}: E = {:.1} ± {:.1} GPa", e / 1e9, es / 1e9);
        }
        eprintln!(
            "study fig4 in {:.1} s; wrote {}",
            t.elapsed().as_secs_f64(),
            a.out.display()
        );
        return Ok(());
    }
    if a.which != "accuracy" {
        bail!("unknown study {:?}: expected accuracy or fig4", a.which);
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

fn reach_cmd(a: &ReachArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.dim != 2 {
        bail!(
            "invalid --dim {}: the reach chart is 2D only in this version",
            a.dim
        );
    }
    if a.seeds == 0 {
        bail!("invalid --seeds 0: expected at least 1");
    }
    let t = std::time::Instant::now();
    let pts = study::reach(a.quick, a.n, a.seeds).context("dem-fit reach")?;
    study::write_reach(&a.out, &pts)?;
    print!("{}", study::reach_csv(&pts));
    eprintln!(
        "reach: {} points in {:.1} s; wrote {}",
        pts.len(),
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

fn bench_cmd(a: &BenchArgs) -> Result<()> {
    check_dim(a.dim)?;
    let theta = a
        .theta
        .unwrap_or(default_theta_for(Protocol::Relaxed, a.dim));
    let spec = BenchSpec {
        cache: if a.no_cache {
            None
        } else {
            Some(a.cache.clone())
        },
        n: a.n,
        steps: a.steps,
        theta,
        seed: a.seed,
    };
    if let Some(kind) = &a.curve {
        let kind = dem_fit::app::curve::test_kind(kind).map_err(|_| {
            anyhow::anyhow!("invalid --curve {kind:?}: expected tension or compression")
        })?;
        let r = if a.dim == 2 {
            bench::run_curve::<2>(&spec, kind)
        } else {
            bench::run_curve::<3>(&spec, kind)
        }
        .context("dem-fit bench --curve")?;
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    let r = if a.dim == 2 {
        bench::run::<2>(&spec)
    } else {
        bench::run::<3>(&spec)
    }
    .context("dem-fit bench")?;
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = (|| -> Result<()> {
        let mut builder = rayon::ThreadPoolBuilder::new();
        if let Some(t) = cli.threads {
            if t == 0 {
                bail!("invalid --threads 0: expected at least 1");
            }
            builder = builder.num_threads(t);
        }
        let pool = builder.build().context("cannot start the thread pool")?;
        pool.install(|| match (&cli.command, &cli.material) {
            (Some(_), Some(_)) => bail!("--material belongs to the default action (`dem-fit --material M`), not to a subcommand"),
            (Some(Command::Pack(a)), None) => pack_cmd(a),
            (Some(Command::Bench(a)), None) => bench_cmd(a),
            (Some(Command::Curve(a)), None) => curve_cmd(a),
            (Some(Command::Study(a)), None) => study_cmd(a),
            (Some(Command::Reach(a)), None) => reach_cmd(a),
            (None, Some(m)) => {
                // The targets are read and checked now; the fit itself is issue 4's.
                let dir = dem_fit::material::default_dir();
                let t = dem_fit::material::MaterialTargets::load(m, &dir)?;
                bail!(
                    "calibration (`dem-fit --material {m}`) is not implemented yet in this version (targets for {} read from {}): see README.md, 'Status'",
                    t.name,
                    dir.join(format!("{m}.json")).display()
                )
            }
            (None, None) => {
                use clap::CommandFactory;
                Cli::command().print_help()?;
                println!();
                Ok(())
            }
        })
    })();
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

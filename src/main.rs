//! The `dem-fit` command line: parses arguments, sets up the thread pool, calls the
//! library and reports errors with context. All the work happens in the library.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use dem_fit::app::pack::{self, PackOptions};
use dem_fit::bench::{self, BenchSpec};
use dem_fit::model::{ModelOptions, TensileCriterion};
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
    /// The default action (`dem-fit --material M ...`, same as `dem-fit fit`).
    #[command(flatten)]
    fit: FitArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Args, Debug)]
struct FitArgs {
    /// Material to calibrate: a target file materials/M.json (sic, al2o3, alon, ...).
    #[arg(long)]
    material: Option<String>,
    /// Accuracy: quick (N = 800, 2 realisations, the charted start alone, no checks),
    /// standard (N = 800, 8 realisations, 8 iterations) or precise (N = 800, 16
    /// realisations, 15 iterations); both with 8-realisation checks at N and 4 N.
    #[arg(long, default_value = "standard")]
    accuracy: String,
    /// Dimension: 2 or 3.
    #[arg(long, default_value_t = 2)]
    dim: usize,
    /// Seed of the first packing realisation (common random numbers: seed, seed + 1, ...).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Target weights, e.g. `et=0,ec=1,st=1,sc=1` (tensile and compressive modulus,
    /// tensile and compressive strength; unnamed keys keep their defaults).
    #[arg(long, default_value = "")]
    weights: String,
    /// Override the level's particles per sample.
    #[arg(long)]
    n: Option<usize>,
    /// Override the level's realisations per evaluation.
    #[arg(long)]
    realizations: Option<usize>,
    /// Override the level's Nelder-Mead iteration limit.
    #[arg(long)]
    max_iters: Option<u64>,
    /// Size check: rerun the fitted card at this many times N on fresh seeds and record
    /// which predictions hold, after the same check on fresh seeds at N (0 skips both;
    /// default 4, and 0 for --accuracy quick).
    #[arg(long)]
    check: Option<usize>,
    /// Put γ into the optimiser's simplex (by default γ comes from the chart: uniaxial
    /// tests hardly depend on it).
    #[arg(long)]
    fit_gamma: bool,
    /// Put the packing fraction Θ into the optimiser's simplex as well (by default the
    /// chart chooses the packing and the simplex moves α/β, and γ with --fit-gamma; a 3D
    /// protocol without a bundled chart always has Θ in the simplex).
    #[arg(long)]
    free_theta: bool,
    /// FIRE force tolerance of the tests, relative to β·R0² (default: 1e-3 on the
    /// bidisperse packing, 2e-4 on the others); the card records it.
    #[arg(long)]
    f_tol: Option<f64>,
    /// Packing protocol of the calibration samples (default: bidisperse in 2D, relaxed in
    /// 3D; 2D needs a protocol with a bundled chart: relaxed or bidisperse).
    #[command(flatten)]
    pk: PackingArgs,
    /// Folder of target files to read instead of the bundled ones (materials/, embedded in
    /// the binary).
    #[arg(long)]
    materials: Option<PathBuf>,
    /// Output folder: DIR/M.json (the card), M-tension.svg, M-compression.svg, M-history.csv.
    #[arg(long, default_value = "fits")]
    out: PathBuf,
    /// The model to calibrate: paper (Eqs. 1-4; the fit moves α/β from the bundled chart)
    /// or extended (λ = 0.97, a bond strain ε_t, angle springs κ = 0.1: the fit moves ε_t
    /// and γ on the bidisperse packing at Θ = 1.2, and weighs E_t, E_c, σt, σc alike).
    /// --repulsion-onset and --angle-stiffness override λ and κ; --tensile-strain alone
    /// also makes a fit of options (its value is only the criterion's kind: the fit
    /// moves ε_t).
    #[arg(long, value_enum, default_value = "paper")]
    model: ModelArg,
    #[command(flatten)]
    options: ModelArgs,
}

/// The model a fit calibrates.
#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum ModelArg {
    /// The paper's Eqs. 1-4.
    Paper,
    /// λ = 0.97, a fitted bond strain ε_t and angle springs κ = 0.1.
    Extended,
}

impl FitArgs {
    /// Whether any fit option differs from its default (given on the command line).
    fn given(&self) -> bool {
        self.material.is_some()
            || self.accuracy != "standard"
            || self.dim != 2
            || self.seed != 1
            || !self.weights.is_empty()
            || self.n.is_some()
            || self.realizations.is_some()
            || self.max_iters.is_some()
            || self.materials.is_some()
            || self.check.is_some()
            || self.fit_gamma
            || self.free_theta
            || self.f_tol.is_some()
            || self.pk.given()
            || self.out != std::path::Path::new("fits")
            || self.model != ModelArg::Paper
            || self.options.given()
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Calibrate a material (same as the default action `dem-fit --material M`).
    Fit(FitArgs),
    /// Run an impact scene (scenes/*.json): DIR/summary.json and the scene's outputs.
    Impact(ImpactArgs),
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
struct ImpactArgs {
    /// The scene file (schema dem-fit/scene/1); not needed with --sweep.
    scene: Option<PathBuf>,
    /// The paper's Fig. 6b: the broken-bond ratio at 3 μs for scenes/eoi-sic.json and
    /// scenes/eoi-al2o3.json over --velocities and --ns: DIR/sweep.csv, sweep.svg.
    #[arg(long)]
    sweep: bool,
    /// Impact speeds of the sweep (m/s).
    #[arg(long, value_delimiter = ',', default_value = "50,100,150,200,300")]
    velocities: Vec<f64>,
    /// Particle counts of the sweep.
    #[arg(long, value_delimiter = ',', default_value = "10000,40000,100000")]
    ns: Vec<usize>,
    /// Override the target's particle count.
    #[arg(long)]
    n: Option<usize>,
    /// Folder that caches packings between runs.
    #[arg(long, default_value = ".dem-fit-cache")]
    cache: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out/impact")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct ReachArgs {
    /// Dimension, 2 or 3.
    #[arg(long, default_value_t = 2)]
    dim: usize,
    /// Particles per sample.
    #[arg(long, default_value_t = 800)]
    n: usize,
    /// Packing seeds per point (8 for the bundled chart: the standard error of σc's mean
    /// is then about 12 % at N = 800, against 25 % with 2).
    #[arg(long, default_value_t = 8)]
    seeds: usize,
    /// A 4-point grid instead of the full one: in 2D 73 points (relaxed) or 46
    /// (bidisperse), in 3D 6 (relaxed) or 9 (bidisperse).
    #[arg(long)]
    quick: bool,
    /// Chart these Θ values (with --ratios) instead of the bundled grid.
    #[arg(long, value_delimiter = ',', requires = "ratios")]
    thetas: Vec<f64>,
    /// Chart these α/β values (with --thetas).
    #[arg(long, value_delimiter = ',', requires = "thetas")]
    ratios: Vec<f64>,
    /// Chart these γ values (with --thetas; default 0.9).
    #[arg(long, value_delimiter = ',', requires = "thetas")]
    gammas: Vec<f64>,
    /// Placement protocol of the charted packings (default bidisperse).
    #[command(flatten)]
    pk: PackingArgs,
    /// Model options beyond the paper (default: the paper's model).
    #[command(flatten)]
    model: ModelArgs,
    /// Output folder.
    #[arg(long, default_value = "out/reach")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct StudyArgs {
    /// Which study: `accuracy` (error against wall time per knob; with `--material`, per
    /// accuracy level of the fit), `fig4` (the paper's
    /// Fig. 4b: mean tension curves for N = 625, 2500, 10⁴) or `paired` (one knob's
    /// values on the same packings, strength changes seed by seed).
    which: String,
    /// `paired`: the test knob (f_tol_rel, strain_increment, peak_strain_factor or
    /// stop_fraction).
    #[arg(long, default_value = "f_tol_rel")]
    knob: String,
    /// `paired`: the knob's values, comma-separated; the first is the reference.
    #[arg(long, value_delimiter = ',', default_values_t = [1e-4, 2e-4, 3e-4])]
    values: Vec<f64>,
    /// `paired`: the sample and model from a material card (its fitted N unless `--n`);
    /// default: the `dem-fit curve` defaults.
    #[arg(long)]
    card: Option<PathBuf>,
    /// `paired`: particles per sample (default 2500, or the card's fitted N).
    #[arg(long)]
    n: Option<usize>,
    /// A small, fast version (N = 400-800), for a quick look or a test.
    #[arg(long)]
    quick: bool,
    /// `accuracy`: fit this material (a bundled target file) at each of `--levels`, check
    /// every card on max(8, K) fresh packings at N and 4 N, and report what each level buys and
    /// costs: DIR/levels.csv, DIR/levels.svg, DIR/<level>/ (the cards).
    #[arg(long)]
    material: Option<String>,
    /// `accuracy --material`: the levels to compare.
    #[arg(long, value_delimiter = ',', default_value = "quick,standard,precise")]
    levels: Vec<String>,
    /// Packing seeds per setting.
    #[arg(long, default_value_t = 2)]
    seeds: usize,
    /// `size`: the first packing seed (the others follow it: seed, seed + 1, …). A
    /// card's own checks use 1001… (fresh: its fit used 1…).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// `fig4`: seeds of the modulus table (the seeds beyond --seeds run the elastic
    /// probe only; default: --seeds).
    #[arg(long)]
    moduli_seeds: Option<usize>,
    /// `size`: particle counts (default: N, 4 N and 16 N of the card's or --n's N).
    #[arg(long, value_delimiter = ',')]
    ns: Vec<usize>,
    /// `fig4`, `paired`, `size`: placement protocol (default relaxed, or the card's).
    #[command(flatten)]
    pk: PackingArgs,
    /// `fig4`, `paired`, `size`: model options beyond the paper (default: the card's, else
    /// the paper's model). `accuracy --material`: with --tensile-strain the levels fit
    /// the options (ε_t and γ, as `dem-fit --material M --tensile-strain …` does;
    /// `--repulsion-onset 0.97 --tensile-strain 1e-3 --angle-stiffness 0.1` is
    /// `--model extended`).
    #[command(flatten)]
    model: ModelArgs,
    /// `fig4`, `paired`, `size`: packing fraction Θ (default: the card's, or the
    /// protocol's default; Fig. 4: 0.9).
    #[arg(long)]
    theta: Option<f64>,
    /// `fig4`, `paired`, `size`: repulsion prefactor α (Pa; default the card's or 20e9).
    #[arg(long)]
    alpha: Option<f64>,
    /// `fig4`, `paired`, `size`: cohesion prefactor β (Pa; default the card's or 350e9).
    #[arg(long)]
    beta: Option<f64>,
    /// `fig4`, `paired`, `size`: platens (default the card's calibration platens, else
    /// frictionless).
    #[arg(long, value_enum)]
    platens: Option<PlatensArg>,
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
    /// Placement protocol (default relaxed, or the card's).
    #[command(flatten)]
    pk: PackingArgs,
    /// Model options beyond the paper (default: the card's, else the paper's model).
    #[command(flatten)]
    model: ModelArgs,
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
    /// Stop once the strain passes this many times the strain at the peak (after the
    /// first break; 0 = off). Default 2: a later, higher peak of a multi-crack tail is
    /// missed beyond it (docs/reference.md, `dem-fit curve`, for the cost of lower values).
    #[arg(long)]
    peak_strain_factor: Option<f64>,
    /// Stop once the stress has fallen below this fraction of its peak (after the first
    /// break). Default 0.6 (docs/reference.md: no strength changed in 87 of 88 paired samples against
    /// 0.3).
    #[arg(long)]
    stop_fraction: Option<f64>,
    /// Platens: frictionless (axial coordinate held, free to slide across) or clamped
    /// (every coordinate held). Default: the card's calibration platens, else
    /// frictionless.
    #[arg(long, value_enum)]
    platens: Option<PlatensArg>,
    /// Output folder.
    #[arg(long, default_value = "out/curve")]
    out: PathBuf,
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum PlatensArg {
    Frictionless,
    Clamped,
}

impl PlatensArg {
    fn platens(self) -> dem_fit::loading::Platens {
        match self {
            PlatensArg::Frictionless => dem_fit::loading::Platens::Frictionless,
            PlatensArg::Clamped => dem_fit::loading::Platens::Clamped,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum ProtocolArg {
    /// Random sequential addition with a minimum distance (--d-min).
    Random,
    /// FIRE quench of monodisperse soft discs: a polycrystal.
    Relaxed,
    /// FIRE quench of a 50:50 mixture of soft discs of radii R0 and R0/--radius-ratio;
    /// bonds and potentials with the one R0: an unordered network.
    Bidisperse,
    /// FIRE quench of particles of radii uniform in R0·[1 − w, 1 + w] (--width), which
    /// keep their radii: bonds and Eq. 3 at R_i + R_j.
    Polydisperse,
}

impl ProtocolArg {
    fn of(p: Protocol) -> Self {
        match p {
            Protocol::Random { .. } => ProtocolArg::Random,
            Protocol::Relaxed => ProtocolArg::Relaxed,
            Protocol::Bidisperse { .. } => ProtocolArg::Bidisperse,
            Protocol::Polydisperse { .. } => ProtocolArg::Polydisperse,
        }
    }
    fn name(self) -> &'static str {
        match self {
            ProtocolArg::Random => "random",
            ProtocolArg::Relaxed => "relaxed",
            ProtocolArg::Bidisperse => "bidisperse",
            ProtocolArg::Polydisperse => "polydisperse",
        }
    }
}

/// Model options beyond the paper's Eqs. 1-4 (default: the card's `model`, else the
/// paper's model).
#[derive(Args, Debug, Clone)]
struct ModelArgs {
    /// Repulsion onset λ, 0 < λ ≤ 1: a pair that was bonded repels below λ·d0 (Eq. 1 with
    /// d0 → λd0; 1 is the paper's). λ < 1 removes the repulsion's stiffness at rest, so
    /// the tension and compression moduli are equal at small strain.
    #[arg(long, allow_negative_numbers = true)]
    repulsion_onset: Option<f64>,
    /// Tensile criterion by bond strain: a bond breaks when d > (1 + ε_t)·d0, 0 < ε_t ≤ 1
    /// (default: Eq. 3, d > 2R0).
    #[arg(long, allow_negative_numbers = true)]
    tensile_strain: Option<f64>,
    /// Bond-angle stiffness κ ≥ 0: three-body springs κ·β·R0³·(cos θ − cos θ⁰)² on every
    /// pair of intact bonds sharing a particle (default 0: none, the paper's model).
    #[arg(long, allow_negative_numbers = true)]
    angle_stiffness: Option<f64>,
}

impl ModelArgs {
    /// Whether any of the flags was given.
    fn given(&self) -> bool {
        self.repulsion_onset.is_some()
            || self.tensile_strain.is_some()
            || self.angle_stiffness.is_some()
    }

    /// These flags over `base` (an error names a flag: `base` is valid, a card's having
    /// been checked when it was read).
    fn over(&self, base: ModelOptions) -> Result<ModelOptions> {
        let mut o = base;
        if let Some(l) = self.repulsion_onset {
            o.repulsion_onset = l;
        }
        if let Some(e) = self.tensile_strain {
            o.tension = TensileCriterion::Strain(e);
        }
        if let Some(k) = self.angle_stiffness {
            o.angle_stiffness = k;
        }
        o.validate_named(ModelOptions::FLAGS)?;
        Ok(o)
    }

    /// The options: these flags over the card's `model` over the paper's model.
    fn options(&self, card: Option<&dem_fit::card::MaterialCard>) -> Result<ModelOptions> {
        self.over(match card {
            Some(c) => c.model_options()?,
            None => ModelOptions::PAPER,
        })
    }
}

/// The packing options every command shares.
#[derive(Args, Debug, Clone)]
struct PackingArgs {
    /// Placement protocol: relaxed (a polycrystal), bidisperse (an unordered network of
    /// one radius), polydisperse (radii R0·[1 − w, 1 + w]) or random.
    #[arg(long, value_enum)]
    packing: Option<ProtocolArg>,
    /// Minimum centre distance of the `random` protocol, in units of R0 (default 1).
    #[arg(long)]
    d_min: Option<f64>,
    /// Radius ratio of the `bidisperse` protocol's quench (default 1.4).
    #[arg(long)]
    radius_ratio: Option<f64>,
    /// Relative half-width w of the `polydisperse` protocol's radii (default 0.25).
    #[arg(long)]
    width: Option<f64>,
}

impl PackingArgs {
    /// Whether any packing option was given.
    fn given(&self) -> bool {
        self.packing.is_some()
            || self.d_min.is_some()
            || self.radius_ratio.is_some()
            || self.width.is_some()
    }

    /// The protocol of `--packing` (or `default` without it, or the card's `base`) with
    /// its options; an option the protocol does not take is an error naming it.
    fn protocol(&self, default: ProtocolArg, base: Option<Protocol>) -> Result<Protocol> {
        let arg = self.packing.unwrap_or(match base {
            Some(p) => ProtocolArg::of(p),
            None => default,
        });
        let base = base.filter(|p| ProtocolArg::of(*p) == arg);
        for (given, option, takes) in [
            (self.d_min.is_some(), "--d-min", ProtocolArg::Random),
            (
                self.radius_ratio.is_some(),
                "--radius-ratio",
                ProtocolArg::Bidisperse,
            ),
            (self.width.is_some(), "--width", ProtocolArg::Polydisperse),
        ] {
            if given && arg != takes {
                bail!(
                    "{option} is an option of --packing {} only (the protocol here is {})",
                    takes.name(),
                    arg.name()
                );
            }
        }
        let p = match arg {
            ProtocolArg::Random => Protocol::Random {
                d_min_r0: self.d_min.unwrap_or(match base {
                    Some(Protocol::Random { d_min_r0 }) => d_min_r0,
                    _ => 1.0,
                }),
            },
            ProtocolArg::Relaxed => Protocol::Relaxed,
            ProtocolArg::Bidisperse => Protocol::Bidisperse {
                radius_ratio: self.radius_ratio.unwrap_or(match base {
                    Some(Protocol::Bidisperse { radius_ratio }) => radius_ratio,
                    _ => dem_fit::packing::DEFAULT_RADIUS_RATIO,
                }),
            },
            ProtocolArg::Polydisperse => Protocol::Polydisperse {
                width: self.width.unwrap_or(match base {
                    Some(Protocol::Polydisperse { width }) => width,
                    _ => dem_fit::packing::DEFAULT_WIDTH,
                }),
            },
        };
        p.validate().map_err(|e| {
            anyhow::anyhow!(
                "{}",
                e.to_string()
                    .replace("invalid d_min", "invalid --d-min")
                    .replace("invalid radius_ratio", "invalid --radius-ratio")
                    .replace("invalid width", "invalid --width")
            )
        })?;
        Ok(p)
    }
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
    /// Placement protocol (default relaxed).
    #[command(flatten)]
    pk: PackingArgs,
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
    /// Model options beyond the paper, to time what each term costs (default: the
    /// paper's model).
    #[command(flatten)]
    model: ModelArgs,
    /// With `--curve`: the stop rule's factor on the strain at the peak (default 2; see
    /// `dem-fit curve --peak-strain-factor`).
    #[arg(long, requires = "curve")]
    peak_strain_factor: Option<f64>,
    /// With `--curve`: the stop fraction of the peak stress (default 0.6; see `dem-fit
    /// curve --stop-fraction`).
    #[arg(long, requires = "curve")]
    stop_fraction: Option<f64>,
    /// Time an impact scene (scenes/*.json) at its own resolution with every output but
    /// the summary switched off; prints steps, seconds, particle-steps/s and the stages.
    #[arg(long)]
    scene: Option<PathBuf>,
}

/// Checks test settings taken from the command line, naming the option in the error.
fn validate_load(load: &dem_fit::loading::LoadSpec) -> Result<()> {
    load.validate().map_err(|e| {
        anyhow::anyhow!(
            "{}",
            e.to_string()
                .replace("invalid strain_increment", "invalid --strain-increment")
                .replace("invalid f_tol_rel", "invalid --f-tol")
                .replace("invalid max_strain", "invalid --max-strain")
                .replace("invalid peak_strain_factor", "invalid --peak-strain-factor")
                .replace("invalid stop_fraction", "invalid --stop-fraction")
        )
    })
}

/// The default Θ of a protocol: 1.5 for `random`, the bidisperse default of the
/// dimension, or the relaxed one.
fn default_theta_for(protocol: Protocol, dim: usize) -> f64 {
    match (protocol, dim) {
        (Protocol::Random { .. }, _) => 1.5,
        (Protocol::Bidisperse { .. }, 2) => dem_fit::packing::default_bidisperse_theta::<2>(),
        (Protocol::Bidisperse { .. }, _) => dem_fit::packing::default_bidisperse_theta::<3>(),
        (Protocol::Polydisperse { .. }, 2) => dem_fit::packing::default_polydisperse_theta::<2>(),
        (Protocol::Polydisperse { .. }, _) => dem_fit::packing::default_polydisperse_theta::<3>(),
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
    let protocol = a.pk.protocol(ProtocolArg::Relaxed, None)?;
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
    let protocol = a.pk.protocol(ProtocolArg::Relaxed, card_protocol)?;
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
    let mut load = card
        .as_ref()
        .map_or_else(|| LoadSpec::new(kind), |c| c.calibration_load(kind));
    if let Some(v) = a.strain_increment {
        load.strain_increment = v;
    }
    if let Some(v) = a.f_tol {
        load.f_tol_rel = v;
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
        model: a.model.options(card.as_ref())?,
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
        "{} {}D N = {}: E = {:.4} GPa, ν = {:.4}, strength = {:.4} MPa at strain {:.4} %, {} realisation(s) in {:.2} s; wrote {}",
        a.test,
        dim,
        a.n,
        s.youngs_modulus_pa / 1e9,
        s.poissons_ratio,
        s.strength_pa / 1e6,
        s.strain_at_peak * 100.0,
        a.realizations,
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// The sample of `study paired`, `size` and `fig4`: the `dem-fit curve` defaults with
/// `n` particles, the card's sample and model where one is given, then the options.
fn study_base(a: &StudyArgs, n: usize) -> Result<(usize, dem_fit::app::curve::CurveOptions)> {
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
            .and_then(|c| c.fit.get("n")?.as_u64())
            .map(|n| n as usize))
            .unwrap_or(n);
    let mut base = dem_fit::app::study::reference_sample(n);
    base.packing.protocol = protocol;
    if let Some(c) = &card {
        base.packing = PackingSpec {
            theta: c.packing.theta,
            protocol,
            seed: 1,
        };
        if let Some(size) = c.fit.get("sample_size_m").and_then(|v| v.as_f64()) {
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
fn size_cmd(a: &StudyArgs) -> Result<()> {
    use dem_fit::app::study;
    let (dim, base) = study_base(a, 800)?;
    let ns: Vec<usize> = if a.ns.is_empty() {
        vec![base.n, 4 * base.n, 16 * base.n]
    } else {
        a.ns.clone()
    };
    let t = std::time::Instant::now();
    let rows = if dim == 2 {
        study::size::<2>(&base, &ns, a.seed, a.seeds)
    } else {
        study::size::<3>(&base, &ns, a.seed, a.seeds)
    }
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
fn paired_cmd(a: &StudyArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.values.is_empty() {
        bail!("invalid --values: expected at least one value");
    }
    let (dim, base) = study_base(a, 2500)?;
    let t = std::time::Instant::now();
    let rows = if dim == 2 {
        study::paired::<2>(&base, &a.knob, &a.values, a.seeds)
    } else {
        study::paired::<3>(&base, &a.knob, &a.values, a.seeds)
    }
    .map_err(|e| {
        anyhow::anyhow!(
            "{}",
            e.to_string().replace("invalid knob", "invalid --knob")
        )
    })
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

fn study_cmd(a: &StudyArgs) -> Result<()> {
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
fn levels_cmd(a: &StudyArgs, m: &str) -> Result<()> {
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
        material: dem_fit::material::MaterialTargets::bundled(m)?,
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

fn reach_cmd(a: &ReachArgs) -> Result<()> {
    use dem_fit::app::study;
    if a.dim != 2 && a.dim != 3 {
        bail!("invalid --dim {}: expected 2 or 3", a.dim);
    }
    if a.seeds == 0 {
        bail!("invalid --seeds 0: expected at least 1");
    }
    let t = std::time::Instant::now();
    let protocol = a.pk.protocol(ProtocolArg::Bidisperse, None)?;
    if matches!(protocol, Protocol::Random { .. }) {
        bail!("invalid --packing random: the reach chart is made for the quenched protocols");
    }
    let grid = if a.thetas.is_empty() {
        if a.dim == 3 {
            study::reach_grid_3d(a.quick, protocol)
        } else {
            study::reach_grid(a.quick, protocol)
        }
    } else {
        if a.gammas.iter().any(|g| !(*g > 0.0 && *g < 1.0)) {
            bail!("invalid --gammas: expected ratios 0 < γ < 1");
        }
        let gammas = if a.gammas.is_empty() {
            vec![0.9]
        } else {
            a.gammas.clone()
        };
        study::custom_grid(&a.thetas, &a.ratios, &gammas)
    };
    let pts = study::reach(a.dim, &grid, a.n, a.seeds, protocol, a.model.options(None)?)
        .context("dem-fit reach")?;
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

fn fit_cmd(a: &FitArgs) -> Result<()> {
    use dem_fit::fit::{self, Accuracy, FitOptions, objective::Weights};
    use std::io::IsTerminal;
    let Some(m) = &a.material else {
        bail!("missing --material: name a target file of materials/ (e.g. --material sic)");
    };
    check_dim(a.dim)?;
    let accuracy = Accuracy::parse(&a.accuracy)?;
    let model = a.options.over(match a.model {
        ModelArg::Paper => ModelOptions::PAPER,
        ModelArg::Extended => ModelOptions::EXTENDED,
    })?;
    let weights = Weights::parse_over(&a.weights, Weights::for_model(&model))?;
    let material = match &a.materials {
        Some(dir) => dem_fit::material::MaterialTargets::load(m, dir)?,
        None => dem_fit::material::MaterialTargets::bundled(m)?,
    };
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
        progress: std::io::stderr().is_terminal(),
        check_factor: a.check,
        fit_gamma: a.fit_gamma,
        fix_theta: !a.free_theta,
        f_tol_rel: a.f_tol,
        model,
    };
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
    let pred = |k: &str| c.predicted[k].as_f64().unwrap_or(f64::NAN);
    let err = |k: &str| c.relative_error[k].as_f64().unwrap_or(f64::NAN) * 100.0;
    println!(
        "{m}: alpha = {:.4e} Pa, beta = {:.4e} Pa, gamma = {:.4}, {} theta = {:.4}",
        c.alpha_pa, c.beta_pa, c.gamma, c.packing.protocol, c.packing.theta
    );
    for (label, key, unit, scale) in [
        ("E (tension)", "youngs_modulus_tension", "GPa", 1e9),
        ("E (compression)", "youngs_modulus_compression", "GPa", 1e9),
        ("tensile strength", "tensile_strength", "MPa", 1e6),
        ("compressive strength", "compressive_strength", "MPa", 1e6),
    ] {
        println!(
            "  {label:<21} {:>9.1} ± {:>7.1} {unit}  ({:+.1} %)",
            pred(&format!("{key}_pa")) / scale,
            pred(&format!("{key}_pa_std")) / scale,
            err(key)
        );
    }
    if !c.out_of_reach.is_empty() {
        eprintln!("out of reach: {}", c.out_of_reach.join(", "));
    }
    if !c.seed_dependent.is_empty() {
        eprintln!(
            "seed-dependent (failed the bar on {} fresh seeds at N = {}): {}",
            c.check["fresh_seeds"]["seeds"]
                .as_array()
                .map_or(0, Vec::len),
            c.check["fresh_seeds"]["n"],
            c.seed_dependent.join(", ")
        );
    }
    if !c.size_dependent.is_empty() {
        eprintln!(
            "size-dependent (failed the bar on {} fresh seeds at N = {}): {}",
            c.check["seeds"].as_array().map_or(0, Vec::len),
            c.check["n"],
            c.size_dependent.join(", ")
        );
    }
    for n in &c.notes {
        eprintln!("note: {n}");
    }
    eprintln!(
        "{} simulations in {:.1} s; wrote {}",
        c.fit["simulations"],
        c.fit["seconds"].as_f64().unwrap_or(0.0),
        r.files
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

fn impact_cmd(a: &ImpactArgs) -> Result<()> {
    use dem_fit::impact::{self, ImpactOptions, scene::Scene};
    use std::io::IsTerminal;
    if a.sweep {
        return sweep_cmd(a);
    }
    let Some(scene_path) = &a.scene else {
        bail!("missing SCENE: name a scene file (e.g. scenes/eoi-sic.json), or use --sweep");
    };
    let (scene, card, card_path) = Scene::read(scene_path)?;
    eprintln!(
        "impact {}: {}D, card {} (α = {:.3e} Pa, β = {:.3e} Pa, γ = {}), N = {}, {:.3e} s; active effects: {}; outputs: {}",
        scene.name,
        scene.dim,
        card_path.display(),
        card.alpha_pa,
        card.beta_pa,
        card.gamma,
        a.n.unwrap_or(scene.target.n),
        scene.duration_s,
        scene.effects.join(", "),
        {
            let o = &scene.outputs;
            let mut v = vec!["summary"];
            if o.damage_history {
                v.push("damage history");
            }
            if o.energy_ledger {
                v.push("energy ledger");
            }
            if o.wave_front {
                v.push("wave front");
            }
            if o.snapshots_every_s.is_some() {
                v.push("snapshots");
            }
            if o.fragments {
                v.push("fragments");
            }
            if o.leading_edge {
                v.push("leading edge");
            }
            if o.vtk_every_s.is_some() {
                v.push("VTK");
            }
            v.join(", ")
        }
    );
    if let Some(card_r0) = card.calibration_r0_m() {
        let r0 = dem_fit::dim::radius_for_theta_dyn(
            scene.dim,
            a.n.unwrap_or(scene.target.n),
            card.packing.theta,
            scene.target.size_m.iter().product(),
        );
        let ratio = r0 / card_r0;
        let expected = match card.strengths_at_r0(r0) {
            Some((st, sc)) if ratio != 1.0 => format!(
                "; by the size exponents the card measured, expect σt ≈ {:.0} MPa and σc ≈ {:.0} MPa at this R0",
                st / 1e6,
                sc / 1e6
            ),
            _ => String::new(),
        };
        if !(0.8..=1.25).contains(&ratio) {
            eprintln!(
                "warning: the card was calibrated with R0 = {:.3e} m (N = {} in a {} mm sample) and this run has R0 = {:.3e} m ({:.2}x); the model's strengths depend on how many particles span a specimen, so the card's strengths hold at its own R0 (docs/reference.md, Calibration: size effect){expected}",
                card_r0,
                card.fit.get("n").and_then(|v| v.as_u64()).unwrap_or(0),
                card.fit
                    .get("sample_size_m")
                    .and_then(|v| v.as_f64())
                    .unwrap_or(0.0)
                    * 1e3,
                r0,
                ratio
            );
        } else if !expected.is_empty() {
            eprintln!(
                "note: this run has R0 = {r0:.3e} m, the card's calibration R0 = {card_r0:.3e} m ({ratio:.2}x){expected}"
            );
        }
    }
    let opt = ImpactOptions {
        scene: scene_path.clone(),
        out: a.out.clone(),
        n: a.n,
        progress: std::io::stderr().is_terminal(),
        cache: Some(a.cache.clone()),
    };
    let s =
        impact::run(&opt).with_context(|| format!("dem-fit impact {}", scene_path.display()))?;
    let t = &s.stage_seconds;
    eprintln!(
        "{} steps of {:.3e} s, {:.3e} s simulated; broken fraction {:.4}; energy balance {:.2e}, momentum {:.2e} (relative)",
        s.steps,
        s.dt_s,
        s.time_s,
        s.broken_fraction,
        s.energy_balance_rel_error,
        s.momentum_rel_error
    );
    if let Some(v) = s.wave_speed_m_s {
        eprintln!(
            "wave front {:.0} m/s (card's √(E_c/ρ) {:.0} m/s)",
            v,
            s.bar_wave_speed_m_s.unwrap_or(f64::NAN)
        );
    }
    if let (Some(k), Some(k2), Some(lf)) = (
        s.fragments,
        s.fragments_of_two_or_more,
        s.largest_fragment_mass_fraction,
    ) {
        eprintln!(
            "fragments: {k} ({k2} of two or more particles), the largest {:.1} % of the mass",
            100.0 * lf
        );
    }
    if let (Some(v), Some(q)) = (
        s.leading_edge_velocity_m_s,
        s.leading_edge_p999_velocity_m_s,
    ) {
        eprintln!(
            "debris cloud leading edge {v:.0} m/s (foremost particle), {q:.0} m/s (1/1000 foremost)"
        );
    }
    eprintln!(
        "time: setup {:.2} s, force {:.2} s, neighbour {:.2} s, breaking {:.2} s, integrate {:.2} s, outputs {:.2} s; total {:.2} s ({:.1} M particle-steps/s); wrote {}",
        t.setup,
        t.force,
        t.neighbour,
        t.breaking,
        t.integrate,
        t.outputs,
        s.seconds,
        s.particle_steps_per_s / 1e6,
        a.out.display()
    );
    Ok(())
}

fn sweep_cmd(a: &ImpactArgs) -> Result<()> {
    use std::fmt::Write as _;
    if a.velocities.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        bail!("invalid --velocities: expected positive speeds in m/s");
    }
    if a.ns.iter().any(|&n| n < 10) {
        bail!("invalid --ns: expected particle counts of at least 10");
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenes: Vec<PathBuf> = ["eoi-sic", "eoi-al2o3"]
        .iter()
        .map(|s| {
            let local = PathBuf::from(format!("scenes/{s}.json"));
            if local.exists() {
                local
            } else {
                root.join(format!("scenes/{s}.json"))
            }
        })
        .collect();
    let t = std::time::Instant::now();
    let pts = dem_fit::impact::sweep(
        &scenes,
        &a.velocities,
        &a.ns,
        3e-6,
        Some(a.cache.clone()),
        true,
    )
    .context("dem-fit impact --sweep")?;
    let mut csv = String::from("scene,n,velocity_m_s,broken_fraction_3us,seconds\n");
    for p in &pts {
        let _ = writeln!(
            csv,
            "{},{},{},{},{:.3}",
            p.scene, p.n, p.velocity_m_s, p.broken_fraction, p.seconds
        );
    }
    dem_fit::io::write_atomic(&a.out.join("sweep.csv"), csv.as_bytes())?;
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for p in &pts {
        let label = format!("{} N = {}", p.scene, p.n);
        match series.iter_mut().find(|s| s.0 == label) {
            Some(s) => s.1.push((p.velocity_m_s, p.broken_fraction * 100.0)),
            None => series.push((label, vec![(p.velocity_m_s, p.broken_fraction * 100.0)])),
        }
    }
    dem_fit::plot::xy_svg(
        &a.out.join("sweep.svg"),
        "broken bonds at 3 μs (edge-on impact, rigid steel projectile)",
        "impact speed (m/s)",
        "broken bonds (%)",
        &series,
    )?;
    print!("{csv}");
    eprintln!(
        "sweep: {} runs in {:.1} s; wrote {}",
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
        model: a.model.options(None)?,
    };
    if let Some(path) = &a.scene {
        use dem_fit::impact::{self, ImpactOptions, scene::Scene};
        let (mut scene, card, _) = Scene::read(path)?;
        scene.outputs = dem_fit::impact::scene::Outputs::none(scene.duration_s);
        let out = std::env::temp_dir().join(format!("dem-fit-bench-{}", std::process::id()));
        let s = impact::run_scene(
            &scene,
            &card,
            &ImpactOptions {
                scene: path.clone(),
                out: out.clone(),
                n: None,
                progress: false,
                cache: (!a.no_cache).then(|| a.cache.clone()),
            },
        )
        .with_context(|| format!("dem-fit bench --scene {}", path.display()))?;
        let _ = std::fs::remove_dir_all(&out);
        println!(
            "{}",
            serde_json::json!({
                "scene": s.scene,
                "dim": scene.dim,
                "n": s.n_target + s.n_projectile,
                "steps": s.steps,
                "threads": rayon::current_num_threads(),
                "seconds": s.seconds,
                "particle_steps_per_s": s.particle_steps_per_s,
                "stage_seconds": s.stage_seconds,
                "broken_fraction": s.broken_fraction,
                "energy_balance_rel_error": s.energy_balance_rel_error,
            })
        );
        return Ok(());
    }
    if let Some(kind) = &a.curve {
        let kind = dem_fit::app::curve::test_kind(kind).map_err(|_| {
            anyhow::anyhow!("invalid --curve {kind:?}: expected tension or compression")
        })?;
        let mut load = dem_fit::loading::LoadSpec::new(kind);
        if let Some(v) = a.peak_strain_factor {
            load.peak_strain_factor = v;
        }
        if let Some(v) = a.stop_fraction {
            load.stop_fraction = v;
        }
        validate_load(&load)?;
        let r = if a.dim == 2 {
            bench::run_curve::<2>(&spec, &load)
        } else {
            bench::run_curve::<3>(&spec, &load)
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
        if cli.command.is_some() && cli.fit.given() {
            bail!(
                "the fit options (--material, --accuracy, --dim, ...) before a subcommand belong to the default action `dem-fit --material M`: put the subcommand's options after its name"
            );
        }
        pool.install(|| match (&cli.command, &cli.fit.material) {
            (Some(Command::Fit(a)), _) => fit_cmd(a),
            (Some(Command::Impact(a)), _) => impact_cmd(a),
            (Some(Command::Pack(a)), _) => pack_cmd(a),
            (Some(Command::Bench(a)), _) => bench_cmd(a),
            (Some(Command::Curve(a)), _) => curve_cmd(a),
            (Some(Command::Study(a)), _) => study_cmd(a),
            (Some(Command::Reach(a)), _) => reach_cmd(a),
            (None, Some(_)) => fit_cmd(&cli.fit),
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

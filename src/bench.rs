//! The throughput benchmark behind `dem-fit bench`: a relaxed, bonded packing with small
//! random velocities, stepped with Eqs. 1-4 all active. Set-up is excluded from the timing.

use crate::dim::Vector;
use crate::engine::{System, verlet};
use crate::error::Result;
use crate::packing::{Packing, PackingSpec, Protocol, Shape, default_theta};
use rand::{RngExt, SeedableRng};
use serde::Serialize;
use std::time::Instant;

/// Settings of one benchmark run.
#[derive(Clone, Debug)]
pub struct BenchSpec {
    /// Folder caching packings between runs (`None`: always make a new one).
    pub cache: Option<std::path::PathBuf>,
    /// Number of particles.
    pub n: usize,
    /// Number of timed steps.
    pub steps: usize,
    /// Packing fraction Θ.
    pub theta: f64,
    /// Packing protocol (the default: relaxed).
    pub protocol: Protocol,
    /// Random seed.
    pub seed: u64,
    /// Model options beyond the paper (the benchmark of each term's cost).
    pub model: crate::model::ModelOptions,
}

/// The figures `dem-fit bench` prints as one JSON line.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    /// Dimension.
    pub dim: usize,
    /// The model options timed (absent: the paper's model).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<crate::card::CardModel>,
    /// Particles.
    pub n: usize,
    /// Bonds.
    pub bonds: usize,
    /// Mean coordination.
    pub mean_z: f64,
    /// Timed steps.
    pub steps: usize,
    /// Worker threads.
    pub threads: usize,
    /// Wall time of the timed steps (s).
    pub seconds: f64,
    /// Throughput: particles × steps / seconds.
    pub particle_steps_per_s: f64,
    /// Time step (s).
    pub dt_s: f64,
    /// Bonds broken during the timed steps.
    pub broken: usize,
    /// Contact-list builds during the timed steps.
    pub neighbour_builds: u64,
    /// Seconds spent making the packing (not timed).
    pub setup_seconds: f64,
    /// Relative change of the ledger total over the run.
    pub energy_drift_rel: f64,
    /// Never-bonded pairs in the contact list, per particle.
    pub contacts_per_particle: f64,
    /// Seconds per stage during the timed steps: force, neighbour, breaking, integrate.
    pub stage_seconds: [f64; 4],
    /// Peak resident size of the process (bytes), making the packing included (None
    /// where the system does not report it).
    pub peak_rss_bytes: Option<u64>,
    /// `peak_rss_bytes` per particle.
    pub peak_bytes_per_particle: Option<f64>,
    /// [`crate::memory::estimate_bytes`] of this N and bond count (bytes), without the
    /// check's margin.
    pub estimated_bytes: f64,
}

/// α of the benchmark (Pa): the reference material, SiC-like density and a card of the
/// paper's scale.
pub const BENCH_ALPHA: f64 = crate::model::REFERENCE_ALPHA_PA;
/// β of the benchmark (Pa).
pub const BENCH_BETA: f64 = crate::model::REFERENCE_BETA_PA;
/// γ of the benchmark.
pub const BENCH_GAMMA: f64 = crate::model::REFERENCE_GAMMA;
/// Density of the benchmark (kg/m³).
pub const BENCH_DENSITY: f64 = crate::model::REFERENCE_DENSITY_KG_M3;

/// The benchmark sample at rest: a relaxed, rigid packing of a 10 mm square (cube),
/// taken from the cache when `spec.cache` is set, with the benchmark's material.
fn bench_system<const D: usize>(spec: &BenchSpec) -> Result<System<D>> {
    let shape = Shape::sized_box(Vector::<D>::repeat(BENCH_SIZE));
    let pspec = PackingSpec {
        theta: spec.theta,
        protocol: spec.protocol,
        seed: spec.seed,
    };
    let packing = match &spec.cache {
        Some(dir) => Packing::<D>::generate_cached(&shape, spec.n, &pspec, dir)?,
        None => Packing::<D>::generate(&shape, spec.n, &pspec)?,
    };
    packing.check_rigid()?;
    packing.to_system_with(
        BENCH_ALPHA,
        BENCH_BETA,
        BENCH_GAMMA,
        BENCH_DENSITY,
        spec.model,
    )
}

/// Side of the benchmark sample (m).
pub const BENCH_SIZE: f64 = 0.01;

/// Builds the benchmark system: a relaxed square (cube) sample of side 10 mm, particles
/// given random velocities of 1 m/s scale so that bonds stretch and some break.
pub fn setup<const D: usize>(spec: &BenchSpec) -> Result<System<D>> {
    let mut sys = bench_system::<D>(spec)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed ^ 0xBE4C);
    for v in &mut sys.v {
        *v = Vector::<D>::from_fn(|_, _| rng.random_range(-1.0..1.0));
    }
    Ok(sys)
}

/// Runs the benchmark in the current rayon pool.
pub fn run<const D: usize>(spec: &BenchSpec) -> Result<BenchResult> {
    let t0 = Instant::now();
    let mut sys = setup::<D>(spec)?;
    let dt = sys.default_dt(crate::engine::DEFAULT_DT_FACTOR);
    sys.refresh_energies();
    let e0 = sys.ledger.total();
    let builds0 = sys.contacts.builds();
    let setup_seconds = t0.elapsed().as_secs_f64();
    sys.times = Default::default();
    let t = Instant::now();
    let broken = verlet::run(&mut sys, dt, spec.steps);
    let seconds = t.elapsed().as_secs_f64();
    let st = sys.times;
    sys.refresh_energies();
    let e1 = sys.ledger.total();
    Ok(BenchResult {
        dim: D,
        model: crate::card::CardModel::of(spec.model),
        n: sys.len(),
        bonds: sys.network.bonds.len(),
        mean_z: sys.network.mean_coordination(),
        steps: spec.steps,
        threads: rayon::current_num_threads(),
        seconds,
        particle_steps_per_s: (sys.len() * spec.steps) as f64 / seconds,
        dt_s: dt,
        broken,
        neighbour_builds: sys.contacts.builds() - builds0,
        setup_seconds,
        energy_drift_rel: (e1 - e0) / e0.abs().max(f64::MIN_POSITIVE),
        contacts_per_particle: sys.contacts.neighbours.len() as f64 / sys.len() as f64,
        stage_seconds: [
            st.force.as_secs_f64(),
            st.neighbour.as_secs_f64(),
            st.breaking.as_secs_f64(),
            st.integrate.as_secs_f64(),
        ],
        peak_rss_bytes: crate::memory::peak_rss_bytes(),
        peak_bytes_per_particle: crate::memory::peak_rss_bytes()
            .map(|b| b as f64 / sys.len() as f64),
        estimated_bytes: crate::memory::estimate_bytes(
            D,
            sys.len(),
            sys.network.bonds.len() as f64,
        ),
    })
}

/// Default benchmark settings for dimension `D`.
pub fn default_spec<const D: usize>() -> BenchSpec {
    BenchSpec {
        cache: None,
        n: 100_000,
        steps: 200,
        theta: default_theta::<D>(),
        protocol: Protocol::Relaxed,
        seed: 1,
        model: crate::model::ModelOptions::PAPER,
    }
}

/// The figures `dem-fit bench --curve KIND` prints: one quasi-static test at the default
/// accuracy on a (cached) relaxed packing, timed without making the packing.
#[derive(Clone, Debug, Serialize)]
pub struct CurveBenchResult {
    /// `tension` or `compression`.
    pub curve: &'static str,
    /// Dimension.
    pub dim: usize,
    /// The model options timed (absent: the paper's model).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<crate::card::CardModel>,
    /// Particles.
    pub n: usize,
    /// Bonds.
    pub bonds: usize,
    /// Worker threads.
    pub threads: usize,
    /// Wall time of the test (s), without making the packing.
    pub seconds: f64,
    /// Seconds spent making (or loading) the packing.
    pub setup_seconds: f64,
    /// FIRE iterations.
    pub fire_iterations: usize,
    /// FIRE relaxations.
    pub relaxations: usize,
    /// Throughput of the relaxations: particles × FIRE iterations / seconds.
    pub particle_iterations_per_s: f64,
    /// The strength the test measured (Pa), to check that a faster run measures the same.
    pub strength_pa: f64,
    /// Of `seconds`: the force evaluations (bond forces and gather, s).
    pub force_seconds: f64,
    /// Of `seconds`: contact-list checks and rebuilds outside the relaxations' move
    /// phase (s).
    pub neighbour_seconds: f64,
    /// Of `seconds`: the bond-breaking passes (s).
    pub breaking_seconds: f64,
}

/// Runs one quasi-static test with the test settings `load` on the sample of
/// `dem-fit curve`'s defaults (10 mm sample, α = 20 GPa, β = 350 GPa, γ = 0.9,
/// ρ = 3210 kg/m³).
pub fn run_curve<const D: usize>(
    spec: &BenchSpec,
    load: &crate::loading::LoadSpec,
) -> Result<CurveBenchResult> {
    use crate::loading;
    let kind = load.kind;
    let t0 = Instant::now();
    let size = Vector::<D>::repeat(BENCH_SIZE);
    let mut sys = bench_system::<D>(spec)?;
    let setup_seconds = t0.elapsed().as_secs_f64();
    sys.times = Default::default();
    let t = Instant::now();
    let c = loading::run(&mut sys, Vector::<D>::zeros(), size, load)?;
    let seconds = t.elapsed().as_secs_f64();
    let st = sys.times;
    Ok(CurveBenchResult {
        curve: kind.name(),
        dim: D,
        model: crate::card::CardModel::of(spec.model),
        n: sys.len(),
        bonds: sys.network.bonds.len(),
        threads: rayon::current_num_threads(),
        seconds,
        setup_seconds,
        fire_iterations: c.fire_iterations,
        relaxations: c.relaxations,
        particle_iterations_per_s: (sys.len() * c.fire_iterations) as f64 / seconds,
        strength_pa: loading::analyse(&c).strength_pa,
        force_seconds: st.force.as_secs_f64(),
        neighbour_seconds: st.neighbour.as_secs_f64(),
        breaking_seconds: st.breaking.as_secs_f64(),
    })
}

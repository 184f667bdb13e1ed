//! `dem-fit bench`: the engine, curve and scene benchmarks.

use super::*;
use anyhow::Context;
use dem_fit::bench::{self, BenchSpec};

#[derive(Args, Debug)]
pub(crate) struct BenchArgs {
    /// Dimension: 2 or 3.
    #[arg(long, default_value_t = 2)]
    pub(crate) dim: usize,
    /// Number of particles.
    #[arg(long, default_value_t = 100_000)]
    pub(crate) n: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 200)]
    pub(crate) steps: usize,
    /// Packing fraction Θ (default 0.9 in 2D, 0.75 in 3D).
    #[arg(long)]
    pub(crate) theta: Option<f64>,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Folder that caches relaxed packings between runs.
    #[arg(long, default_value = ".dem-fit-cache")]
    pub(crate) cache: PathBuf,
    /// Make a new packing even if one is cached.
    #[arg(long)]
    pub(crate) no_cache: bool,
    /// Time one quasi-static test (`tension` or `compression`) at the default accuracy
    /// instead of dynamic steps (use with e.g. `--n 2500`).
    #[arg(long, value_enum)]
    pub(crate) curve: Option<TestArg>,
    /// Model options beyond the paper, to time what each term costs (default: the
    /// paper's model).
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// With `--curve`: the stop rule's factor on the strain at the peak (default 2; see
    /// `dem-fit curve --peak-strain-factor`).
    #[arg(long, requires = "curve")]
    pub(crate) peak_strain_factor: Option<f64>,
    /// With `--curve`: the stop fraction of the peak stress (default 0.6; see `dem-fit
    /// curve --stop-fraction`).
    #[arg(long, requires = "curve")]
    pub(crate) stop_fraction: Option<f64>,
    /// With `--curve`: the relaxation, newton or fire (default newton).
    #[arg(long, value_enum)]
    pub(crate) solver: Option<dem_fit::loading::Solver>,
    /// Time an impact scene (scenes/*.json) at its own resolution with every output but
    /// the summary switched off; prints steps, seconds, particle-steps/s and the stages.
    #[arg(long)]
    pub(crate) scene: Option<PathBuf>,
    /// The benchmark's packing (default: relaxed; `random` makes N = 10⁶ in seconds, for
    /// the memory figures).
    #[command(flatten)]
    pub(crate) pk: PackingArgs,
}

pub(crate) fn bench_cmd(a: &BenchArgs) -> Result<()> {
    check_dim(a.dim)?;
    let protocol = a.pk.protocol(ProtocolArg::Relaxed, None)?;
    let theta = a.theta.unwrap_or(default_theta_for(protocol, a.dim));
    let spec = BenchSpec {
        cache: if a.no_cache {
            None
        } else {
            Some(a.cache.clone())
        },
        n: a.n,
        steps: a.steps,
        theta,
        protocol,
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
                stop: dem_fit::stop::StopFlag::new(),
                checkpoint_every_s: None,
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
    if let Some(kind) = a.curve {
        let kind = dem_fit::loading::TestKind::from(kind);
        let mut load = dem_fit::loading::LoadSpec::new(kind);
        if let Some(v) = a.peak_strain_factor {
            load.peak_strain_factor = v;
        }
        if let Some(v) = a.stop_fraction {
            load.stop_fraction = v;
        }
        if let Some(v) = a.solver {
            load.solver = v;
        }
        validate_load(&load)?;
        let r = dem_fit::by_dim!(a.dim, bench::run_curve(&spec, &load))
            .context("dem-fit bench --curve")?;
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    let r = dem_fit::by_dim!(a.dim, bench::run(&spec)).context("dem-fit bench")?;
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}

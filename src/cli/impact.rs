//! `dem-fit impact`: a scene, or the Fig. 6b sweep.

use super::*;
use anyhow::Context;

#[derive(Args, Debug)]
pub(crate) struct ImpactArgs {
    /// The scene file (schema dem-fit/scene/1); not needed with --sweep.
    pub(crate) scene: Option<PathBuf>,
    /// The paper's Fig. 6b: the broken-bond ratio at 3 μs for each of --scenes over
    /// --velocities and --ns: DIR/sweep.csv, sweep.svg.
    #[arg(long)]
    pub(crate) sweep: bool,
    /// Scenes of the sweep (default: the bundled scenes/eoi-sic.json and
    /// scenes/eoi-al2o3.json, the extended cards; scenes/paper/ has them with the paper's).
    #[arg(long, value_delimiter = ',', requires = "sweep")]
    pub(crate) scenes: Vec<PathBuf>,
    /// Impact speeds of the sweep (m/s).
    #[arg(long, value_delimiter = ',', default_value = "50,100,150,200,300")]
    pub(crate) velocities: Vec<f64>,
    /// Particle counts of the sweep.
    #[arg(long, value_delimiter = ',', default_value = "10000,40000,100000")]
    pub(crate) ns: Vec<usize>,
    /// Override the target's particle count.
    #[arg(long)]
    pub(crate) n: Option<usize>,
    /// Folder that caches packings between runs.
    #[arg(long, default_value = ".dem-fit-cache")]
    pub(crate) cache: PathBuf,
    /// Output folder.
    #[arg(long, default_value = "out/impact")]
    pub(crate) out: PathBuf,
    /// Wall time between checkpoints (s): OUT/checkpoint.bin, written atomically, and also
    /// when SIGINT or SIGTERM stops the run; removed when the run completes. 0: none.
    #[arg(long, default_value_t = dem_fit::impact::checkpoint::DEFAULT_CHECKPOINT_EVERY_S)]
    pub(crate) checkpoint_every_s: f64,
    /// Continue the run whose checkpoint is in DIR, with its scene, N, cache and
    /// checkpoint interval; the outputs go on in DIR as if the run had not stopped.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["scene", "sweep", "n", "out"])]
    pub(crate) resume: Option<PathBuf>,
}

pub(crate) fn impact_cmd(a: &ImpactArgs) -> Result<()> {
    use dem_fit::impact::{self, ImpactOptions, scene::Scene};
    use std::io::IsTerminal;
    if a.sweep {
        return sweep_cmd(a);
    }
    if !(a.checkpoint_every_s.is_finite() && a.checkpoint_every_s >= 0.0) {
        return Err(dem_fit::DemError::invalid(
            "--checkpoint-every-s",
            a.checkpoint_every_s,
            "a wall time in seconds, at least 0 (0: no checkpoints)",
        )
        .into());
    }
    if let Some(dir) = &a.resume {
        let ck = dir.join(impact::checkpoint::CHECKPOINT_FILE);
        eprintln!("impact: resuming the run of {}", ck.display());
        let s = impact::resume(dir, std::io::stderr().is_terminal(), stop_on_signals())
            .with_context(|| format!("dem-fit impact --resume {}", dir.display()))?;
        if let Some(c) = &s.checkpoints {
            eprintln!(
                "resumed at step {} of {}",
                c.resumed_at_steps.last().copied().unwrap_or(0),
                s.steps
            );
        }
        report(&s, dir);
        return Ok(());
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
        scene
            .effects
            .iter()
            .map(|e| e.name())
            .collect::<Vec<_>>()
            .join(", "),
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
                "warning: the card was calibrated with R0 = {:.3e} m (N = {} in a {} mm sample) and this run has R0 = {:.3e} m ({:.2}x); the model's strengths depend on how many particles span a specimen, so the card's strengths hold at its own R0 (docs/calibration.md, Calibration: size effect){expected}",
                card_r0,
                card.fit.as_ref().map_or(0, |f| f.n),
                card.fit.as_ref().map_or(0.0, |f| f.sample_size_m) * 1e3,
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
        stop: stop_on_signals(),
        checkpoint_every_s: Some(a.checkpoint_every_s),
    };
    let s =
        impact::run(&opt).with_context(|| format!("dem-fit impact {}", scene_path.display()))?;
    report(&s, &a.out);
    Ok(())
}

/// Velocity Verlet's stability limit on dt·ω_max.
const STABLE_DT_OMEGA: f64 = 2.0;

/// The end-of-run lines on stderr.
fn report(s: &dem_fit::impact::ImpactSummary, out: &std::path::Path) {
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
    if s.dt_omega_max > STABLE_DT_OMEGA {
        eprintln!(
            "warning: at t = {:.3e} s the step times the state's highest frequency bound was dt·ω_max = {:.2}, above velocity Verlet's stability limit {STABLE_DT_OMEGA} (pairs compressed deep into the repulsion): the run may not be stable; set the scene's dt_s lower",
            s.dt_omega_max_time_s, s.dt_omega_max
        );
    }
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
        out.display()
    );
    if let Some(c) = s.checkpoints.as_ref().filter(|c| c.written > 0) {
        eprintln!(
            "checkpoints: {} written in {:.2} s (every {} s of wall time)",
            c.written, c.seconds, c.every_s
        );
    }
}

pub(crate) fn sweep_cmd(a: &ImpactArgs) -> Result<()> {
    if a.velocities.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        bail!("invalid --velocities: expected positive speeds in m/s");
    }
    if a.ns.iter().any(|&n| n < 10) {
        bail!("invalid --ns: expected particle counts of at least 10");
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let scenes: Vec<PathBuf> = if a.scenes.is_empty() {
        ["eoi-sic", "eoi-al2o3"]
            .iter()
            .map(|s| {
                let local = PathBuf::from(format!("scenes/{s}.json"));
                if local.exists() {
                    local
                } else {
                    root.join(format!("scenes/{s}.json"))
                }
            })
            .collect()
    } else {
        a.scenes.clone()
    };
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
    let mut csv = dem_fit::io::CsvTable::new(&[
        "scene",
        "n",
        "velocity_m_s",
        "broken_fraction_3us",
        "seconds",
    ]);
    for p in &pts {
        csv.row(&[
            &p.scene,
            &p.n,
            &p.velocity_m_s,
            &p.broken_fraction,
            &format!("{:.3}", p.seconds),
        ]);
    }
    csv.write(&a.out.join("sweep.csv"))?;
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
    print!("{}", csv.text());
    eprintln!(
        "sweep: {} runs in {:.1} s; wrote {}",
        pts.len(),
        t.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

//! The impact runner: `dem-fit impact SCENE --out DIR`. A scene declares its effects and
//! outputs ([`scene`]); the runner assembles only the declared interactions and computes
//! only the requested outputs.
//!
//! The target is a box of the card's material: a relaxed (or random) packing at the
//! card's Θ with the card's α, β, γ and density, bonded and force-free. The projectile is
//! rigid: particles of the target's radius on a square lattice of spacing 2R0 (touching,
//! so force-free among themselves) filling its box, moving as one body whose mass is the
//! projectile's (ρ·volume; 2D bodies are plates of thickness 2R0). They act on the
//! target through the repulsion (new contacts, d0 = 2R0); the body's velocity is
//! integrated with the same velocity-Verlet halves from the sum of the forces on its
//! particles, so momentum and energy stay balanced.
//!
//! The run has four stages: assemble (the bodies, the network and the time step, in
//! `run_dim`), step (velocity Verlet with the rigid body's kicks), record (the recorders
//! in `record.rs`, one per declared output, each with its own buffers and files)
//! and summarise ([`ImpactSummary`]). This file is over 600 lines because the summary's
//! fields are documented one by one and the assembly of a rigid or a particle projectile
//! is one sequence of steps.

mod damage;
pub mod fragments;
mod record;
pub mod scene;
pub mod vtk;

pub use damage::{damage_profile, particle_damage};

use crate::dim::{self, Vector};
use crate::engine::verlet::{drift, half_kick};
use crate::engine::{BondNetwork, DEFAULT_DT_FACTOR, EnergyLedger, Interactions, System};
use crate::error::{DemError, Result};
use crate::io::write_json;
use crate::model::ModelParams;
use crate::packing::{Packing, PackingSpec, Shape};
use scene::Scene;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Snapshots are SVG up to this many particles, PNG above (an SVG of 10⁵ discs is 10 MB).
pub const SVG_SNAPSHOT_LIMIT: usize = 20_000;

/// Largest displacement per step at the projectile's speed, in units of R0.
pub const MAX_STEP_DISPLACEMENT_R0: f64 = 0.01;

/// From this projectile speed (m/s) on, the default Verlet skin is 0.8 R0 instead of 0.3.
pub const FAST_SPEED_M_S: f64 = 1000.0;

/// Options of a run.
#[derive(Clone, Debug)]
pub struct ImpactOptions {
    /// The scene file.
    pub scene: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Override of the target's particle count.
    pub n: Option<usize>,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Folder that caches packings between runs (None: no cache).
    pub cache: Option<PathBuf>,
}

/// Wall time per stage (s).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StageSeconds {
    /// Making the packing and the system.
    pub setup: f64,
    /// Force evaluation (bonds, contacts).
    pub force: f64,
    /// Neighbour (contact) lists.
    pub neighbour: f64,
    /// Breaking bonds.
    pub breaking: f64,
    /// Integration, including the rigid projectile.
    pub integrate: f64,
    /// Requested outputs (time series, snapshots).
    pub outputs: f64,
}

/// `summary.json` of a run.
#[derive(Clone, Debug, Serialize)]
pub struct ImpactSummary {
    /// `dem-fit/impact-summary/1`.
    pub schema: &'static str,
    /// Scene name.
    pub scene: String,
    /// The effects assembled (the scene's declaration).
    pub active_effects: Vec<scene::Effect>,
    /// Target particles.
    pub n_target: usize,
    /// Projectile particles.
    pub n_projectile: usize,
    /// Particle radius R0 (m).
    pub r0_m: f64,
    /// Time step (s).
    pub dt_s: f64,
    /// Steps run.
    pub steps: usize,
    /// Simulated time (s).
    pub time_s: f64,
    /// Wall time of the whole run (s).
    pub seconds: f64,
    /// Throughput: particles × steps / seconds of stepping.
    pub particle_steps_per_s: f64,
    /// Broken-bond fraction at the end.
    pub broken_fraction: f64,
    /// How far the projectile was moved back along its velocity so that it starts 2R0
    /// from the target (m).
    pub projectile_shift_m: f64,
    /// Projectile velocity at the end (m/s; its centre of mass for a `particles`
    /// projectile), if any.
    pub projectile_velocity_m_s: Option<Vec<f64>>,
    /// Fragments at the end (connected components of intact bonds, single particles
    /// included), with `fragments` output.
    pub fragments: Option<usize>,
    /// Fragments of two or more particles.
    pub fragments_of_two_or_more: Option<usize>,
    /// Mass of the largest fragment over the total mass.
    pub largest_fragment_mass_fraction: Option<f64>,
    /// Fitted speed (m/s) of the debris cloud's leading edge (the foremost particle past
    /// the target's rear face), with `leading_edge` output.
    pub leading_edge_velocity_m_s: Option<f64>,
    /// The same for the edge set by the 1/1000 foremost particle (the 100th of 10⁵): a
    /// front that a few stray fast particles do not set.
    pub leading_edge_p999_velocity_m_s: Option<f64>,
    /// Energy ledger at the start (J).
    pub energy_start: EnergyLedger,
    /// Energy ledger at the end (J).
    pub energy_end: EnergyLedger,
    /// Smallest distance between any two particles at the end, in units of R0 (the
    /// repulsion keeps it well above 0: no particle passes through another).
    pub min_pair_distance_r0: f64,
    /// Target particles inside the projectile's body at the end (0 unless one passed
    /// through the projectile's face).
    pub target_inside_projectile: usize,
    /// |E_end − E_start| / E_start of kinetic + potential + dissipated.
    pub energy_balance_rel_error: f64,
    /// |P_end − P_start| / Σ m|v| at the start.
    pub momentum_rel_error: f64,
    /// Fraction of the particle chunks awake at the end (1 without `skip_at_rest`).
    pub awake_fraction: f64,
    /// Fitted speed of the wave front (m/s), with `wave_front` output.
    pub wave_speed_m_s: Option<f64>,
    /// √(E_c/ρ) of the card (m/s), the longitudinal bar-wave speed to compare with.
    pub bar_wave_speed_m_s: Option<f64>,
    /// R0 (m) of the card's calibration samples ([`MaterialCard::calibration_r0_m`]).
    ///
    /// [`MaterialCard::calibration_r0_m`]: crate::card::MaterialCard::calibration_r0_m
    pub card_r0_m: Option<f64>,
    /// This run's R0 over the card's: the card's strengths hold where this is near 1
    /// (the model's strengths depend on the particles per specimen; see docs/calibration.md,
    /// Calibration).
    pub r0_over_card_r0: Option<f64>,
    /// The σt and σc (Pa) to expect from the card at this run's R0, from the size
    /// exponents its size check measured (None when the card has none).
    pub expected_strengths_pa: Option<(f64, f64)>,
    /// Wall time per stage.
    pub stage_seconds: StageSeconds,
    /// Files written.
    pub files: Vec<String>,
}

/// Runs a scene.
pub fn run(opt: &ImpactOptions) -> Result<ImpactSummary> {
    let (scene, card, _) = Scene::read(&opt.scene)?;
    run_scene(&scene, &card, opt)
}

/// Runs an already read and checked scene with its card (`opt.scene` is not read).
pub fn run_scene(
    scene: &Scene,
    card: &crate::card::MaterialCard,
    opt: &ImpactOptions,
) -> Result<ImpactSummary> {
    if opt.n == Some(0) {
        return Err(DemError::invalid("--n", 0, "at least 10 particles"));
    }
    crate::by_dim!(scene.dim, run_dim(scene, card, opt))
}

/// One point of `dem-fit impact --sweep` (the paper's Fig. 6b).
#[derive(Clone, Debug, Serialize)]
pub struct SweepPoint {
    /// Scene name.
    pub scene: String,
    /// Target particles.
    pub n: usize,
    /// Impact speed (m/s).
    pub velocity_m_s: f64,
    /// Broken-bond fraction at the end (3 μs).
    pub broken_fraction: f64,
    /// Wall time (s).
    pub seconds: f64,
}

/// The broken-bond ratio at `time_s` for each scene, speed and N: the scene's projectile
/// speed is replaced (same direction), its outputs switched off, its duration set.
pub fn sweep(
    scenes: &[PathBuf],
    speeds: &[f64],
    ns: &[usize],
    time_s: f64,
    cache: Option<PathBuf>,
    progress: bool,
) -> Result<Vec<SweepPoint>> {
    let mut out = Vec::new();
    for path in scenes {
        let (mut scene, card, _) = Scene::read(path)?;
        let Some(p) = scene.projectile.clone() else {
            return Err(DemError::Parse {
                path: path.display().to_string(),
                message: "field `projectile`: a sweep needs a scene with a projectile".into(),
            });
        };
        let v0: f64 = p.velocity_m_s.iter().map(|c| c * c).sum::<f64>().sqrt();
        scene.duration_s = time_s;
        scene.outputs = scene::Outputs::none(time_s);
        for &n in ns {
            for &v in speeds {
                let mut sc = scene.clone();
                if let Some(q) = &mut sc.projectile {
                    q.velocity_m_s = p
                        .velocity_m_s
                        .iter()
                        .map(|c| c / v0.max(1e-300) * v)
                        .collect();
                }
                let dir =
                    std::env::temp_dir().join(format!("dem-fit-sweep-{}", std::process::id()));
                let s = run_scene(
                    &sc,
                    &card,
                    &ImpactOptions {
                        scene: path.clone(),
                        out: dir.clone(),
                        n: Some(n),
                        progress: false,
                        cache: cache.clone(),
                    },
                )?;
                let _ = std::fs::remove_dir_all(&dir);
                if progress {
                    eprintln!(
                        "sweep {}: N = {n}, {v} m/s: broken fraction {:.4} at {:.1} μs ({:.1} s)",
                        scene.name,
                        s.broken_fraction,
                        time_s * 1e6,
                        s.seconds
                    );
                }
                out.push(SweepPoint {
                    scene: scene.name.clone(),
                    n: s.n_target,
                    velocity_m_s: v,
                    broken_fraction: s.broken_fraction,
                    seconds: s.seconds,
                });
            }
        }
    }
    Ok(out)
}

fn run_dim<const D: usize>(
    scene: &Scene,
    card: &crate::card::MaterialCard,
    opt: &ImpactOptions,
) -> Result<ImpactSummary> {
    let t0 = Instant::now();
    let n = opt.n.unwrap_or(scene.target.n);
    let size = Vector::<D>::from_column_slice(&scene.target.size_m);
    let spec = PackingSpec {
        theta: card.packing.theta,
        protocol: card.protocol()?,
        seed: scene.target.seed,
    };
    let shape = Shape::sized_box(size);
    let packing = match &opt.cache {
        Some(dir) => Packing::<D>::generate_cached(&shape, n, &spec, dir)?,
        None => Packing::<D>::generate(&shape, n, &spec)?,
    };
    packing.check_rigid()?;
    let r0 = packing.r0;
    let n_t = packing.len();
    let mut x = packing.x.clone();
    let mut mass = vec![packing.particle_mass(card.density_kg_m3); n_t];
    let mut body_of = vec![0u8; n_t];
    // Particle radii (m): the target's (all R0 but for a polydisperse card), then the
    // projectile's.
    let mut radius = packing.network.radius.clone();
    // The largest radius sets the clearance of the projectile (R0 for one radius).
    let rmax = packing.network.max_radius();
    let mut pairs: Vec<(u32, u32, f64)> = packing
        .network
        .bonds
        .iter()
        .map(|b| (b.i, b.j, b.d0))
        .collect();
    // The projectile: a rigid body, or bonded particles of the card.
    let mut body: Option<(Vec<usize>, f64, Vector<D>)> = None;
    let mut projectile_shift = 0.0;
    let mut n_p = 0;
    if let Some(p) = &scene.projectile {
        let region = p.region();
        let first = x.len();
        let rho = p.density_kg_m3.unwrap_or(card.density_kg_m3);
        let v = Vector::<D>::from_column_slice(&p.velocity_m_s);
        if p.kind == scene::ProjectileKind::Rigid {
            let spacing = 2.0 * r0 * (1.0 + 1e-9);
            let (lo, hi) = region.bounds::<D>();
            let counts: Vec<usize> = (0..D)
                .map(|k| (((hi[k] - lo[k]) / spacing).floor() as usize).max(1))
                .collect();
            let total: usize = counts.iter().product();
            for idx in 0..total {
                let mut rem = idx;
                let mut q = Vector::<D>::zeros();
                for k in 0..D {
                    let c = rem % counts[k];
                    rem /= counts[k];
                    q[k] = lo[k] + r0 + c as f64 * spacing;
                }
                if region.contains(&q) {
                    x.push(q);
                }
            }
            if x.len() == first {
                return Err(DemError::invalid(
                    "projectile",
                    format!("{region:?}"),
                    format!("a projectile wider than 2R0 = {:.3e} m", 2.0 * r0),
                ));
            }
            let m_body = rho * dim::volume::<D>(region.measure::<D>(), r0);
            let k = x.len() - first;
            radius.extend(std::iter::repeat_n(r0, k));
            mass.extend(std::iter::repeat_n(m_body / k as f64, k));
            body = Some(((first..x.len()).collect(), m_body, v));
        } else {
            // A packing of the card at the target's R0: N from the volume ratio, then
            // scaled about its centre to R0 exactly (positions and rest lengths together,
            // so it stays force-free and no new pair comes within 2R0).
            let target_measure: f64 = scene.target.size_m.iter().product();
            let want = ((n_t as f64) * region.measure::<D>() / target_measure)
                .round()
                .max(1.0) as usize;
            let pspec = PackingSpec {
                seed: p.seed,
                ..spec
            };
            let pk = match &opt.cache {
                Some(dir) => Packing::<D>::generate_cached(&region, want, &pspec, dir)?,
                None => Packing::<D>::generate(&region, want, &pspec)?,
            };
            let scale = r0 / pk.r0;
            let c = Vector::<D>::from_column_slice(&p.center_m);
            for q in &pk.x {
                x.push(c + (q - c) * scale);
            }
            let m = rho * dim::volume::<D>(region.measure::<D>() * scale.powi(D as i32), r0)
                / pk.len() as f64;
            mass.extend(std::iter::repeat_n(m, pk.len()));
            radius.extend(pk.network.radius.iter().map(|r| r * scale));
            pairs.extend(
                pk.network
                    .bonds
                    .iter()
                    .map(|b| (b.i + first as u32, b.j + first as u32, b.d0 * scale)),
            );
        }
        n_p = x.len() - first;
        body_of.extend(std::iter::repeat_n(1u8, n_p));
        // Force-free start: no projectile particle within 2R0 of a target particle. A
        // projectile placed touching the target is moved back along its velocity until
        // that holds (the shift is reported), so a scene works at any N.
        let back = if v.norm() > 0.0 {
            -v / v.norm()
        } else {
            Vector::<D>::zeros()
        };
        let near: Vec<Vector<D>> = {
            let (mut blo, mut bhi) = (x[first], x[first]);
            for q in &x[first..] {
                for k in 0..D {
                    blo[k] = blo[k].min(q[k]);
                    bhi[k] = bhi[k].max(q[k]);
                }
            }
            let pad = 8.0 * r0;
            x[..n_t]
                .iter()
                .filter(|t| (0..D).all(|k| t[k] > blo[k] - pad && t[k] < bhi[k] + pad))
                .copied()
                .collect()
        };
        let mut shift = 0.0;
        for _ in 0..8 {
            let mut min_d = f64::INFINITY;
            for q in &x[first..] {
                for t in &near {
                    min_d = min_d.min((q - t).norm());
                }
            }
            if min_d >= 2.0 * rmax || back.norm() == 0.0 {
                if min_d < 2.0 * rmax {
                    return Err(DemError::invalid(
                        "projectile.center_m",
                        format!("{:?}", p.center_m),
                        "a projectile at least 2R0 from the target (bodies must not overlap)",
                    ));
                }
                break;
            }
            let ds = (2.0 * rmax - min_d) * (1.0 + 1e-6) + 1e-12;
            for q in &mut x[first..] {
                *q += back * ds;
            }
            shift += ds;
        }
        projectile_shift = shift;
    }
    let projectile_v = scene
        .projectile
        .as_ref()
        .map(|p| Vector::<D>::from_column_slice(&p.velocity_m_s));
    let network = BondNetwork::from_pairs(radius, &pairs);
    let params = ModelParams {
        alpha: card.alpha_pa,
        beta: card.beta_pa,
        gamma: card.gamma,
        r0,
        options: card.model_options()?,
    };
    params.validate()?;
    let mut sys = System::new(x, mass, network, params);
    sys.interactions = Interactions {
        cohesion: scene.has(scene::Effect::Cohesion),
        repulsion: scene.has(scene::Effect::Repulsion),
        failure: scene.has(scene::Effect::Failure),
    };
    if let Some(v) = projectile_v {
        for i in n_t..sys.len() {
            sys.v[i] = v;
        }
    }
    if let Some((ids, _, _)) = &body {
        for &i in ids {
            sys.inv_mass[i] = 0.0;
        }
    }
    let speed = projectile_v.map_or(0.0, |v| v.norm());
    let skin = scene
        .skin_r0
        .unwrap_or(if speed < FAST_SPEED_M_S { 0.3 } else { 0.8 });
    sys.contacts = crate::engine::ContactList::new(2.0 * sys.network.max_radius(), skin * r0);
    let dt = match scene.dt_s {
        Some(dt) => dt,
        None => {
            let stiff = sys.default_dt(DEFAULT_DT_FACTOR);
            if speed > 0.0 {
                stiff.min(MAX_STEP_DISPLACEMENT_R0 * r0 / speed)
            } else {
                stiff
            }
        }
    };
    let steps = (scene.duration_s / dt).ceil().max(1.0) as usize;
    let dt = scene.duration_s / steps as f64;
    // Recording and snapshot times are k·interval; a step records when it reaches the
    // next such time (within half a step), so the last snapshot is at the end.
    let rec_dt = scene.outputs.record_every_s;
    let snap_dt = scene.outputs.snapshots_every_s;
    let mut next_rec = rec_dt;
    let mut next_snap = snap_dt.unwrap_or(f64::INFINITY);
    let mut snap_idx = 0usize;
    let vtk_dt = scene.outputs.vtk_every_s;
    let mut next_vtk = vtk_dt.unwrap_or(f64::INFINITY);
    let mut vtk_idx = 0usize;
    sys.evaluate(true);
    sys.ledger.kinetic = sys.kinetic_energy();
    if scene.skip_at_rest {
        sys.enable_sleep();
    }
    let wake_threshold = scene.wake_speed_fraction * speed;
    let e0 = sys.ledger;
    let p0 = sys.momentum();
    let p_scale: f64 = (0..sys.len()).map(|i| sys.mass[i] * sys.v[i].norm()).sum();
    let setup = t0.elapsed().as_secs_f64();
    let mut outputs_s = 0.0;
    let mut rigid_s = 0.0;
    let mut files = Vec::new();
    let bar = opt.progress.then(|| {
        let b = indicatif::ProgressBar::new(steps as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} steps, {elapsed}, ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("impact {}", scene.name));
        b
    });
    let want_energy = scene.outputs.energy_ledger;
    let dir = projectile_v.map_or(Vector::<D>::zeros(), |v| v / v.norm().max(1e-300));
    // The target's extent along the impact direction: the impact face (the wave front and
    // the damage profile are measured from it) and the rear face (the debris cloud's
    // leading edge is).
    let along = |f: fn(f64, f64) -> f64, start: f64| {
        sys.x[..n_t].iter().map(|p| p.dot(&dir)).fold(start, f)
    };
    let (face, rear) = (
        along(f64::min, f64::INFINITY),
        along(f64::max, f64::NEG_INFINITY),
    );
    let setting = record::Setting {
        scene,
        out: &opt.out,
        n_t,
        r0,
        body_of: &body_of,
        dir,
        speed,
        face,
        rear,
        dt,
    };
    let mut recorders = record::recorders(&setting)?;
    let rigid_kick = |sys: &mut System<D>, body: &mut Option<(Vec<usize>, f64, Vector<D>)>| {
        if let Some((ids, m, v)) = body {
            let mut f = Vector::<D>::zeros();
            for &i in ids.iter() {
                f += sys.f[i];
            }
            *v += f * (0.5 * dt / *m);
            for &i in ids.iter() {
                sys.v[i] = *v;
            }
        }
    };
    let t_loop = Instant::now();
    let mut record = |sys: &System<D>, at: record::Frame, out_s: &mut f64| -> Result<()> {
        let t = Instant::now();
        for r in recorders.iter_mut() {
            r.record(sys, at, &setting, &mut files)?;
        }
        *out_s += t.elapsed().as_secs_f64();
        Ok(())
    };
    record(
        &sys,
        record::Frame {
            snap: snap_dt.map(|_| 0),
            vtk: vtk_dt.map(|_| 0),
        },
        &mut outputs_s,
    )?;
    for step in 1..=steps {
        let t_next = step as f64 * dt;
        let is_snap = t_next >= next_snap - 0.5 * dt || (snap_dt.is_some() && step == steps);
        let is_vtk = t_next >= next_vtk - 0.5 * dt || (vtk_dt.is_some() && step == steps);
        let is_rec = t_next >= next_rec - 0.5 * dt || is_snap || is_vtk || step == steps;
        let energy_now = (want_energy && is_rec) || step == steps;
        half_kick(&mut sys, dt);
        let t = Instant::now();
        rigid_kick(&mut sys, &mut body);
        rigid_s += t.elapsed().as_secs_f64();
        drift(&mut sys, dt, None);
        let t = Instant::now();
        sys.wake_reached(wake_threshold);
        rigid_s += t.elapsed().as_secs_f64();
        sys.evaluate(energy_now);
        half_kick(&mut sys, dt);
        let t = Instant::now();
        rigid_kick(&mut sys, &mut body);
        rigid_s += t.elapsed().as_secs_f64();
        sys.time += dt;
        if energy_now {
            sys.ledger.kinetic = sys.kinetic_energy();
        }
        if !sys
            .v
            .iter()
            .take(64)
            .all(|v| v.iter().all(|c| c.is_finite()))
        {
            return Err(DemError::Numerical(format!(
                "non-finite velocity at step {step} (t = {:.3e} s)",
                sys.time
            )));
        }
        if is_rec {
            while next_rec <= t_next + 0.5 * dt {
                next_rec += rec_dt;
            }
            let snap = is_snap.then(|| {
                snap_idx += 1;
                while next_snap <= t_next + 0.5 * dt {
                    next_snap += snap_dt.unwrap_or(f64::INFINITY);
                }
                snap_idx
            });
            let vtk = is_vtk.then(|| {
                vtk_idx += 1;
                while next_vtk <= t_next + 0.5 * dt {
                    next_vtk += vtk_dt.unwrap_or(f64::INFINITY);
                }
                vtk_idx
            });
            record(&sys, record::Frame { snap, vtk }, &mut outputs_s)?;
        }
        if let Some(b) = &bar
            && step % 256 == 0
        {
            b.set_position(step as u64);
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let loop_s = t_loop.elapsed().as_secs_f64();
    if sys.x.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(DemError::Numerical("non-finite position at the end".into()));
    }
    let mut found = record::Findings::default();
    for r in recorders.iter_mut() {
        r.finish(&sys, &setting, &mut files, &mut found)?;
    }
    let frags = found.fragments;
    let e_c = card
        .predicted
        .map(|p| p.values.youngs_modulus_compression.mean);
    let c_l = e_c.map(|e| (e / card.density_kg_m3).sqrt());
    let e1 = sys.ledger;
    let p1 = sys.momentum();
    let min_pair = crate::engine::pairs_within(&sys.x, 2.0 * r0)
        .iter()
        .map(|p| p.2)
        .fold(2.0 * r0, f64::min)
        / r0;
    let inside = match &body {
        Some((ids, _, _)) => {
            let (mut blo, mut bhi) = (sys.x[ids[0]], sys.x[ids[0]]);
            for &i in ids {
                for k in 0..D {
                    blo[k] = blo[k].min(sys.x[i][k]);
                    bhi[k] = bhi[k].max(sys.x[i][k]);
                }
            }
            sys.x[..n_t]
                .iter()
                .filter(|t| (0..D).all(|k| t[k] > blo[k] && t[k] < bhi[k]))
                .count()
        }
        None => 0,
    };
    let summary = ImpactSummary {
        schema: "dem-fit/impact-summary/1",
        scene: scene.name.clone(),
        active_effects: scene.effects.clone(),
        n_target: n_t,
        n_projectile: n_p,
        r0_m: r0,
        dt_s: dt,
        steps,
        time_s: sys.time,
        seconds: t0.elapsed().as_secs_f64(),
        particle_steps_per_s: (sys.len() * steps) as f64 / loop_s.max(1e-12),
        broken_fraction: sys.network.broken_fraction(),
        projectile_shift_m: projectile_shift,
        projectile_velocity_m_s: (n_p > 0).then(|| {
            let (mut m, mut mv) = (0.0, Vector::<D>::zeros());
            for i in n_t..sys.len() {
                m += sys.mass[i];
                mv += sys.v[i] * sys.mass[i];
            }
            (mv / m).iter().copied().collect()
        }),
        fragments: frags.as_ref().map(|f| f.len()),
        fragments_of_two_or_more: frags
            .as_ref()
            .map(|f| f.iter().filter(|f| f.particles >= 2).count()),
        largest_fragment_mass_fraction: frags.as_ref().map(|f| {
            f.first().map_or(0.0, |g| g.mass_kg) / f.iter().map(|g| g.mass_kg).sum::<f64>()
        }),
        leading_edge_velocity_m_s: found.leading_edge.0,
        leading_edge_p999_velocity_m_s: found.leading_edge.1,
        min_pair_distance_r0: min_pair,
        target_inside_projectile: inside,
        energy_start: e0,
        energy_end: e1,
        energy_balance_rel_error: (e1.total() - e0.total()).abs() / e0.total().abs().max(1e-300),
        momentum_rel_error: (p1 - p0).norm() / p_scale.max(1e-300),
        awake_fraction: sys
            .sleep
            .as_ref()
            .map_or(1.0, |s| s.woken.len() as f64 / s.awake.len().max(1) as f64),
        wave_speed_m_s: found.wave_speed,
        bar_wave_speed_m_s: c_l,
        card_r0_m: card.calibration_r0_m(),
        r0_over_card_r0: card.calibration_r0_m().map(|c| r0 / c),
        expected_strengths_pa: card.strengths_at_r0(r0),
        stage_seconds: StageSeconds {
            setup,
            force: sys.times.force.as_secs_f64(),
            neighbour: sys.times.neighbour.as_secs_f64(),
            breaking: sys.times.breaking.as_secs_f64(),
            integrate: sys.times.integrate.as_secs_f64() + rigid_s,
            outputs: outputs_s,
        },
        files: files.clone(),
    };
    write_json(&opt.out.join("summary.json"), &summary)?;
    Ok(summary)
}

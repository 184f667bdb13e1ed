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

pub mod fragments;
pub mod scene;
pub mod vtk;

use crate::dim::{self, Vector};
use crate::engine::verlet::{drift, half_kick};
use crate::engine::{BondNetwork, DEFAULT_DT_FACTOR, EnergyLedger, Interactions, System};
use crate::error::{DemError, Result};
use crate::io::{write_atomic, write_json};
use crate::model::ModelParams;
use crate::packing::{Packing, PackingSpec, Shape};
use scene::Scene;
use serde::Serialize;
use std::fmt::Write as _;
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
    if vtk_dt.is_some() {
        std::fs::create_dir_all(opt.out.join("vtk")).map_err(|e| DemError::Io {
            path: opt.out.join("vtk").display().to_string(),
            error: e,
        })?;
    }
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
    let mut damage = String::from("time_s,broken_fraction\n");
    let mut energy = String::from("time_s,kinetic_j,spring_j,repulsion_j,dissipated_j,total_j\n");
    let mut damage_pts = Vec::new();
    let mut snapshots = String::from("index,time_s,speed_scale_m_s,broken_fraction\n");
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
    let want_front = scene.outputs.wave_front && projectile_v.is_some();
    let want_edge = scene.outputs.leading_edge && projectile_v.is_some();
    let want_fragments = scene.outputs.fragments;
    let dir = projectile_v.map_or(Vector::<D>::zeros(), |v| v / v.norm().max(1e-300));
    let view = crate::plot::side_view(dir.as_slice());
    // The rear face of the target along the impact direction: the debris cloud's leading
    // edge is measured from it.
    let rear = sys.x[..n_t]
        .iter()
        .map(|p| p.dot(&dir))
        .fold(f64::NEG_INFINITY, f64::max);
    let mut edge = String::from("time_s,edge_m,edge_p999_m\n");
    let mut edge_pts: Vec<(f64, f64, f64)> = Vec::new();
    let mut edge_scratch: Vec<f64> = Vec::new();
    let face = sys.x[..n_t]
        .iter()
        .map(|p| p.dot(&dir))
        .fold(f64::INFINITY, f64::min);
    let depth = sys.x[..n_t]
        .iter()
        .map(|p| p.dot(&dir))
        .fold(f64::NEG_INFINITY, f64::max)
        - face;
    let v_threshold = 0.01 * speed;
    let mut front = String::from("time_s,front_m\n");
    let mut front_pts: Vec<(f64, f64)> = Vec::new();
    let want_damage = scene.outputs.damage_history;
    let want_profile = scene.outputs.damage_profile && projectile_v.is_some();
    let mut profile = String::from("time_s,distance_m,bonds,broken_fraction\n");
    let mut profile_pts: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    let end_time = scene.duration_s;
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
    let mut record = |sys: &mut System<D>,
                      snap: Option<usize>,
                      vtk: Option<usize>,
                      out_s: &mut f64|
     -> Result<()> {
        let t = Instant::now();
        if want_edge {
            edge_scratch.clear();
            edge_scratch.extend(sys.x.iter().map(|p| p.dot(&dir) - rear));
            let e = edge_scratch
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            // The 1/1000 foremost: a front that a few stray particles do not set.
            let k = (edge_scratch.len() / 1000).max(1) - 1;
            let (_, q, _) = edge_scratch.select_nth_unstable_by(k, |a, b| b.total_cmp(a));
            let q = *q;
            let _ = writeln!(edge, "{},{},{}", sys.time, e, q);
            edge_pts.push((sys.time, e, q));
        }
        if let Some(idx) = vtk {
            let dmg = particle_damage(&sys.network, sys.len());
            let lab = want_fragments.then(|| fragments::labels(&sys.network, sys.len()));
            let p = opt.out.join("vtk").join(format!("particles_{idx:03}.vtk"));
            vtk::write(
                &p,
                &format!("{} t = {:.6e} s", scene.name, sys.time),
                &sys.x,
                &sys.v,
                r0,
                &body_of,
                &dmg,
                lab.as_deref(),
            )?;
            files.push(p.display().to_string());
        }
        if want_profile && sys.time > 0.0 && (snap.is_some() || sys.time >= end_time - 0.5 * dt) {
            let slabs = damage_profile(&sys.network, &sys.x, n_t, &dir, face, depth);
            let mut pts = Vec::with_capacity(slabs.len());
            for (k, (bonds, frac)) in slabs.iter().enumerate() {
                let d = (k as f64 + 0.5) * depth / slabs.len() as f64;
                let _ = writeln!(profile, "{},{d},{bonds},{frac}", sys.time);
                if *bonds > 0 {
                    pts.push((d * 1e3, frac * 100.0));
                }
            }
            profile_pts.push((format!("t = {:.2} μs", sys.time * 1e6), pts));
        }
        if want_damage {
            let bf = sys.network.broken_fraction();
            let _ = writeln!(damage, "{},{}", sys.time, bf);
            damage_pts.push((sys.time * 1e6, bf * 100.0));
        }
        if want_energy {
            let l = sys.ledger;
            let _ = writeln!(
                energy,
                "{},{},{},{},{},{}",
                sys.time,
                l.kinetic,
                l.spring,
                l.repulsion,
                l.dissipated,
                l.total()
            );
        }
        if want_front {
            let f = (0..n_t)
                .filter(|&i| sys.v[i].norm() > v_threshold)
                .map(|i| sys.x[i].dot(&dir) - face)
                .fold(0.0, f64::max);
            let _ = writeln!(front, "{},{}", sys.time, f);
            front_pts.push((sys.time, f));
        }
        if let Some(idx) = snap
            && D == 3
        {
            let p = opt.out.join(format!("snapshot-{idx:03}-bodies.png"));
            crate::plot::bodies_png(&p, &sys.x, r0, &body_of, view, 1000)?;
            files.push(p.display().to_string());
            let _ = writeln!(
                snapshots,
                "{idx},{},,{}",
                sys.time,
                sys.network.broken_fraction()
            );
        } else if let Some(idx) = snap {
            let speed: Vec<f64> = sys.v.iter().map(|v| v.norm()).collect();
            // The target's speeds set the scale (the projectile would swamp it), at their
            // 99.5th percentile, so that a few ejected particles do not wash out the wave.
            let vmax = {
                let mut s: Vec<f64> = speed[..n_t].to_vec();
                s.sort_by(f64::total_cmp);
                s[((s.len() - 1) as f64 * 0.995) as usize]
            };
            let dmg = particle_damage(&sys.network, sys.len());
            let t_us = sys.time * 1e6;
            if sys.len() <= SVG_SNAPSHOT_LIMIT {
                let p = opt.out.join(format!("snapshot-{idx:03}-speed.svg"));
                crate::plot::field_svg(
                    &p,
                    &format!("{}: t = {t_us:.2} μs, speed", scene.name),
                    &sys.x,
                    r0,
                    &speed,
                    vmax,
                    "speed (m/s)",
                )?;
                files.push(p.display().to_string());
                let p = opt.out.join(format!("snapshot-{idx:03}-damage.svg"));
                crate::plot::field_svg(
                    &p,
                    &format!(
                        "{}: t = {t_us:.2} μs, broken bonds per particle",
                        scene.name
                    ),
                    &sys.x,
                    r0,
                    &dmg,
                    1.0,
                    "broken fraction",
                )?;
                files.push(p.display().to_string());
            } else {
                for (kind, vals, top) in [("speed", &speed, vmax), ("damage", &dmg, 1.0)] {
                    let p = opt.out.join(format!("snapshot-{idx:03}-{kind}.png"));
                    crate::plot::field_png(&p, &sys.x, r0, vals, top, 1000)?;
                    files.push(p.display().to_string());
                }
            }
            let _ = writeln!(
                snapshots,
                "{idx},{},{vmax},{}",
                sys.time,
                sys.network.broken_fraction()
            );
        }
        *out_s += t.elapsed().as_secs_f64();
        Ok(())
    };
    record(
        &mut sys,
        snap_dt.map(|_| 0),
        vtk_dt.map(|_| 0),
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
            record(&mut sys, snap, vtk, &mut outputs_s)?;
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
    if want_profile {
        let p = opt.out.join("damage_profile.csv");
        write_atomic(&p, profile.as_bytes())?;
        files.push(p.display().to_string());
        let p = opt.out.join("damage_profile.svg");
        crate::plot::xy_svg(
            &p,
            &format!(
                "{}: broken bonds against distance from the impact face",
                scene.name
            ),
            "distance from the impact face (mm)",
            "broken bonds (%)",
            &profile_pts,
        )?;
        files.push(p.display().to_string());
    }
    if want_damage {
        let p = opt.out.join("damage.csv");
        write_atomic(&p, damage.as_bytes())?;
        files.push(p.display().to_string());
        let p = opt.out.join("damage.svg");
        crate::plot::xy_svg(
            &p,
            &format!("{}: broken bonds", scene.name),
            "time (μs)",
            "broken bonds (%)",
            &[("broken-bond fraction".to_string(), damage_pts.clone())],
        )?;
        files.push(p.display().to_string());
    }
    // The front speed: least squares over the records where the front is between 10 %
    // and 80 % of the target's depth (after the first contact, before the far face).
    let wave_speed = if want_front {
        let p = opt.out.join("wave_front.csv");
        write_atomic(&p, front.as_bytes())?;
        files.push(p.display().to_string());
        let pts: Vec<(f64, f64)> = front_pts
            .iter()
            .copied()
            .filter(|&(_, f)| f > 0.1 * depth && f < 0.8 * depth)
            .collect();
        least_squares_slope(&pts)
    } else {
        None
    };
    // The leading-edge velocity: least squares over the second half of the records in
    // which the edge is past the rear face (the cloud has formed).
    let leading_edge_velocity = if want_edge {
        let p = opt.out.join("leading_edge.csv");
        write_atomic(&p, edge.as_bytes())?;
        files.push(p.display().to_string());
        let fit = |col: usize| {
            let past: Vec<(f64, f64)> = edge_pts
                .iter()
                .map(|p| (p.0, if col == 1 { p.1 } else { p.2 }))
                .filter(|&(_, e)| e > 0.0)
                .collect();
            least_squares_slope(&past[past.len() / 2..])
        };
        (fit(1), fit(2))
    } else {
        (None, None)
    };
    let frags = want_fragments
        .then(|| fragments::fragments(&sys.network, &sys.x, &sys.v, &sys.mass, &body_of));
    if let Some(fr) = &frags {
        let p = opt.out.join("fragments.csv");
        write_atomic(&p, fragments::csv::<D>(fr).as_bytes())?;
        files.push(p.display().to_string());
        let p = opt.out.join("fragments.svg");
        fragments_svg(&p, &scene.name, fr, dir.as_slice())?;
        files.push(p.display().to_string());
    }
    let e_c = card
        .predicted
        .map(|p| p.values.youngs_modulus_compression.mean);
    let c_l = e_c.map(|e| (e / card.density_kg_m3).sqrt());
    if snap_dt.is_some() {
        let p = opt.out.join("snapshots.csv");
        write_atomic(&p, snapshots.as_bytes())?;
        files.push(p.display().to_string());
    }
    if want_energy {
        let p = opt.out.join("energy.csv");
        write_atomic(&p, energy.as_bytes())?;
        files.push(p.display().to_string());
    }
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
        leading_edge_velocity_m_s: leading_edge_velocity.0,
        leading_edge_p999_velocity_m_s: leading_edge_velocity.1,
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
        wave_speed_m_s: wave_speed,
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

/// Slope of the least-squares line through (t, y) points; None for fewer than 3.
fn least_squares_slope(pts: &[(f64, f64)]) -> Option<f64> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mt, mf) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mf)).sum();
    let var: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    (var > 0.0).then(|| cov / var)
}

/// `fragments.svg`: the cumulative mass distribution (fragments heavier than m, against
/// m, log-log) and the mass-weighted distribution of the velocity along the impact.
fn fragments_svg(
    path: &std::path::Path,
    name: &str,
    frags: &[fragments::Fragment],
    dir: &[f64],
) -> Result<()> {
    let total: f64 = frags.iter().map(|f| f.mass_kg).sum::<f64>().max(1e-300);
    // Cumulative count against the mass fraction, both log10.
    // (at most ~400 points, log-spaced in rank, so 10⁵ fragments make a small SVG).
    let mut cum: Vec<(f64, f64)> = Vec::new();
    let mut next = 1.0f64;
    for (k, f) in frags.iter().enumerate() {
        if (k + 1) as f64 >= next || k + 1 == frags.len() {
            cum.push(((f.mass_kg / total).log10(), ((k + 1) as f64).log10()));
            next = (next * 1.02).max(next + 1.0);
        }
    }
    // Axial velocity (km/s) in 40 bins, mass fraction per bin (%).
    let ax: Vec<f64> = frags
        .iter()
        .map(|f| {
            f.velocity_m_s
                .iter()
                .zip(dir)
                .map(|(a, b)| a * b)
                .sum::<f64>()
                * 1e-3
        })
        .collect();
    let (lo, hi) = ax
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let bins = 40usize;
    let w = ((hi - lo) / bins as f64).max(1e-9);
    let mut hist = vec![0.0; bins];
    for (f, &v) in frags.iter().zip(&ax) {
        let k = (((v - lo) / w) as usize).min(bins - 1);
        hist[k] += 100.0 * f.mass_kg / total;
    }
    let vel: Vec<(f64, f64)> = hist
        .iter()
        .enumerate()
        .map(|(k, &m)| (lo + (k as f64 + 0.5) * w, m))
        .collect();
    let stem = path.with_extension("");
    crate::plot::xy_svg(
        path,
        &format!("{name}: fragments, cumulative number heavier than m"),
        "log10(fragment mass / total mass)",
        "log10(number of fragments ≥ m)",
        &[("fragments".to_string(), cum)],
    )?;
    crate::plot::xy_svg(
        &stem.with_file_name(format!(
            "{}-velocity.svg",
            stem.file_name()
                .and_then(|s| s.to_str())
                .unwrap_or("fragments")
        )),
        &format!("{name}: mass-weighted velocity along the impact"),
        "fragment velocity along the impact (km/s)",
        "mass (% per bin)",
        &[("mass".to_string(), vel)],
    )
}

/// The broken fraction of the bonds among the first `n_t` particles (the target) in
/// [`scene::PROFILE_SLABS`] slabs of `depth` (m) by the distance of the bond's midpoint
/// from `face` (m) along `dir`: per slab, (bonds, broken fraction).
pub fn damage_profile<const D: usize>(
    net: &BondNetwork,
    x: &[Vector<D>],
    n_t: usize,
    dir: &Vector<D>,
    face: f64,
    depth: f64,
) -> Vec<(usize, f64)> {
    let k = scene::PROFILE_SLABS;
    let mut total = vec![0usize; k];
    let mut broken = vec![0usize; k];
    for (b, bond) in net.bonds.iter().enumerate() {
        let (i, j) = (bond.i as usize, bond.j as usize);
        if i >= n_t || j >= n_t {
            continue;
        }
        let d = (0.5 * (x[i] + x[j])).dot(dir) - face;
        let s = ((d / depth.max(1e-300) * k as f64).max(0.0) as usize).min(k - 1);
        total[s] += 1;
        if net.bspring[b] == 0.0 {
            broken[s] += 1;
        }
    }
    (0..k)
        .map(|s| {
            (
                total[s],
                if total[s] == 0 {
                    0.0
                } else {
                    broken[s] as f64 / total[s] as f64
                },
            )
        })
        .collect()
}

/// Broken fraction of each particle's initial bonds (0 for particles without bonds).
pub fn particle_damage(net: &BondNetwork, n: usize) -> Vec<f64> {
    let mut total = vec![0u32; n];
    let mut broken = vec![0u32; n];
    for (b, bond) in net.bonds.iter().enumerate() {
        for p in [bond.i as usize, bond.j as usize] {
            total[p] += 1;
            if net.bspring[b] == 0.0 {
                broken[p] += 1;
            }
        }
    }
    (0..n)
        .map(|i| {
            if total[i] == 0 {
                0.0
            } else {
                broken[i] as f64 / total[i] as f64
            }
        })
        .collect()
}

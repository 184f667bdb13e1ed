//! Stage 1 of a run: the assembly. The target is a packing of the card at the scene's N;
//! the projectile is a rigid body (particles of the target's radius on a lattice, moving
//! as one) or a bonded packing of the card at the target's R0, moved back along its
//! velocity until the start is force-free. Then the system with the scene's interactions,
//! the Verlet skin, the time step, and the first force evaluation.

use super::scene::{self, ProjectileKind, Scene};
use super::{FAST_SPEED_M_S, ImpactOptions, MAX_STEP_DISPLACEMENT_R0};
use crate::card::MaterialCard;
use crate::dim::{self, Vector};
use crate::engine::{BondNetwork, Interactions, System};
use crate::error::{DemError, Result};
use crate::model::ModelParams;
use crate::packing::{Packing, PackingSpec, Shape};

/// A rigid projectile: its particles move as one body.
pub(super) struct RigidBody<const D: usize> {
    /// Its particles (their inverse masses are 0: the body's kicks move them).
    pub(super) ids: Vec<usize>,
    /// The body's mass (kg).
    pub(super) mass: f64,
    /// Its velocity (m/s).
    pub(super) v: Vector<D>,
}

impl<const D: usize> RigidBody<D> {
    /// Half a velocity-Verlet kick of the body from the sum of the forces on its
    /// particles, which then take its velocity.
    pub(super) fn half_kick(&mut self, sys: &mut System<D>, dt: f64) {
        let mut f = Vector::<D>::zeros();
        for &i in &self.ids {
            f += sys.f[i];
        }
        self.v += f * (0.5 * dt / self.mass);
        for &i in &self.ids {
            sys.v[i] = self.v;
        }
    }
}

/// The assembled run, ready to step.
pub(super) struct Assembly<const D: usize> {
    /// Target particles first, then the projectile's; forces evaluated at the start.
    pub(super) sys: System<D>,
    /// The rigid projectile (None: none, or a particle projectile).
    pub(super) body: Option<RigidBody<D>>,
    /// Target particles.
    pub(super) n_t: usize,
    /// Projectile particles.
    pub(super) n_p: usize,
    /// Particle radius R0 (m).
    pub(super) r0: f64,
    /// Per particle: 0 target, 1 projectile.
    pub(super) body_of: Vec<u8>,
    /// How far the projectile was moved back to start force-free (m).
    pub(super) projectile_shift: f64,
    /// The projectile's speed (m/s; 0 without one).
    pub(super) speed: f64,
    /// The unit impact direction (zero without a projectile).
    pub(super) dir: Vector<D>,
    /// The target's extent along `dir`: its impact face and its rear face (m).
    pub(super) face: f64,
    /// See `face`.
    pub(super) rear: f64,
    /// Time step (s) and steps: `steps · dt` is the scene's duration.
    pub(super) dt: f64,
    /// See `dt`.
    pub(super) steps: usize,
}

/// Assembles `scene` with `card` (at `opt.n` target particles when given).
pub(super) fn assemble<const D: usize>(
    scene: &Scene,
    card: &MaterialCard,
    opt: &ImpactOptions,
) -> Result<Assembly<D>> {
    let n = opt.n.unwrap_or(scene.target.n);
    let size = Vector::<D>::from_column_slice(&scene.target.size_m);
    let spec = PackingSpec {
        theta: card.packing.theta,
        protocol: card.protocol()?,
        seed: scene.target.seed,
    };
    let shape = Shape::sized_box(size);
    let packing = match &opt.cache {
        Some(dir) => {
            // Under mpirun rank 0 makes (or reads) the packing and writes the cache, and
            // the other ranks then read it, rather than every rank making it.
            let ranks = crate::cluster::ranks();
            if ranks.size > 1 && ranks.rank != 0 {
                crate::cluster::all_min(&mut [0]);
                Packing::<D>::generate_cached(&shape, n, &spec, dir)?
            } else {
                let p = Packing::<D>::generate_cached(&shape, n, &spec, dir)?;
                if ranks.size > 1 {
                    crate::cluster::all_min(&mut [0]);
                }
                p
            }
        }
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
    let mut body: Option<RigidBody<D>> = None;
    let mut projectile_shift = 0.0;
    let mut n_p = 0;
    if let Some(p) = &scene.projectile {
        let region = p.region();
        let first = x.len();
        let rho = p.density_kg_m3.unwrap_or(card.density_kg_m3);
        let v = Vector::<D>::from_column_slice(&p.velocity_m_s);
        if p.kind == ProjectileKind::Rigid {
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
            body = Some(RigidBody {
                ids: (first..x.len()).collect(),
                mass: m_body,
                v,
            });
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
    if let Some(b) = &body {
        for &i in &b.ids {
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
            let stiff = sys.default_dt(super::IMPACT_DT_FACTOR);
            if speed > 0.0 {
                stiff.min(MAX_STEP_DISPLACEMENT_R0 * r0 / speed)
            } else {
                stiff
            }
        }
    };
    let steps = (scene.duration_s / dt).ceil().max(1.0) as usize;
    let dt = scene.duration_s / steps as f64;
    sys.stop = opt.stop.clone();
    sys.evaluate(true);
    sys.ledger.kinetic = sys.kinetic_energy();
    if scene.skip_at_rest {
        sys.enable_sleep();
    }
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
    Ok(Assembly {
        sys,
        body,
        n_t,
        n_p,
        r0,
        body_of,
        projectile_shift,
        speed,
        dir,
        face,
        rear,
        dt,
        steps,
    })
}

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
//! The run has four stages: assemble ([`assemble`]: the bodies, the network and the time
//! step), step (velocity Verlet with the rigid body's kicks, in `run_dim`), record (the
//! recorders in [`record`], one per declared output, each with its own buffers and
//! files) and summarise ([`summary`], `summary.json`).

mod assemble;
mod damage;
pub mod fragments;
mod record;
pub mod scene;
mod summary;
pub mod vtk;

pub use damage::{damage_profile, particle_damage};
pub use summary::{ImpactSummary, StageSeconds};

use crate::engine::System;
use crate::engine::verlet::{drift, half_kick};
use crate::error::{DemError, Result};
use crate::io::write_json;
use assemble::Assembly;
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
    /// The stop request (SIGINT or SIGTERM in the binary): the run stops at the next
    /// step and writes its outputs so far, flagged incomplete.
    pub stop: crate::stop::StopFlag,
}

/// The largest displacement of a particle in one step (units of R0) that the run
/// accepts: ten times what the default time step allows the projectile
/// ([`MAX_STEP_DISPLACEMENT_R0`]). Beyond it the integration has lost the contacts (the
/// Verlet skin is 0.3-0.8 R0), and the run stops with an error naming the particle.
pub const MAX_STEP_MOVE_R0: f64 = 0.1;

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
                        stop: crate::stop::StopFlag::new(),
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
    // Stage 1: assemble.
    let assembly = assemble::assemble::<D>(scene, card, opt)?;
    let Assembly {
        mut sys,
        mut body,
        n_t,
        r0,
        speed,
        dir,
        face,
        rear,
        dt,
        steps,
        ..
    } = assembly;
    // Stage 2: step, with stage 3, the recorders, at their times.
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
    let setting = record::Setting {
        scene,
        out: &opt.out,
        n_t,
        r0,
        body_of: &assembly.body_of,
        dir,
        speed,
        face,
        rear,
        dt,
    };
    let mut recorders = record::recorders(&setting)?;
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
    // A stop request or the numerical guard ends the loop early; the outputs so far are
    // still written, and the summary says the run is not complete.
    let mut stopped: Option<DemError> = None;
    for step in 1..=steps {
        if let Err(e) = sys.stop.check(|| {
            format!(
                "at step {step} of {steps} (t = {:.3e} s of {:.3e} s)",
                sys.time, scene.duration_s
            )
        }) {
            stopped = Some(e);
            break;
        }
        let t_next = step as f64 * dt;
        let is_snap = t_next >= next_snap - 0.5 * dt || (snap_dt.is_some() && step == steps);
        let is_vtk = t_next >= next_vtk - 0.5 * dt || (vtk_dt.is_some() && step == steps);
        let is_rec = t_next >= next_rec - 0.5 * dt || is_snap || is_vtk || step == steps;
        let energy_now = (want_energy && is_rec) || step == steps;
        half_kick(&mut sys, dt);
        let t = Instant::now();
        if let Some(b) = &mut body {
            b.half_kick(&mut sys, dt);
        }
        rigid_s += t.elapsed().as_secs_f64();
        // The guard sees the velocities the drift is about to use: a tripped step leaves
        // the positions of the last good one. A non-finite velocity ends the run at once
        // (the files already written stay as they are); a finite one still writes the
        // outputs so far.
        if let Some((e, finite)) = step_guard(&sys, step, dt, r0, speed) {
            if !finite {
                return Err(e);
            }
            stopped = Some(e);
            break;
        }
        drift(&mut sys, dt, None);
        let t = Instant::now();
        sys.wake_reached(wake_threshold);
        rigid_s += t.elapsed().as_secs_f64();
        sys.evaluate(energy_now);
        half_kick(&mut sys, dt);
        let t = Instant::now();
        if let Some(b) = &mut body {
            b.half_kick(&mut sys, dt);
        }
        rigid_s += t.elapsed().as_secs_f64();
        sys.time += dt;
        if energy_now {
            sys.ledger.kinetic = sys.kinetic_energy();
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
    let mut found = record::Findings::default();
    for r in recorders.iter_mut() {
        r.finish(&sys, &setting, &mut files, &mut found)?;
    }
    drop(recorders);
    // Stage 4: summarise.
    let assembly = Assembly {
        sys,
        body,
        ..assembly
    };
    let summary = summary::summarise(
        scene,
        card,
        &assembly,
        found,
        summary::LoopRecord {
            e0,
            p0,
            p_scale,
            seconds: t0.elapsed().as_secs_f64(),
            setup,
            loop_s,
            rigid_s,
            outputs_s,
            files,
            stop_reason: stopped.as_ref().map(|e| e.to_string()),
        },
    );
    write_json(&opt.out.join("summary.json"), &summary)?;
    match stopped {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

/// The numerical guard of one step: a non-finite velocity, or a particle about to move
/// more than [`MAX_STEP_MOVE_R0`]·R0 in the step, stops the run with an error naming the
/// step, the particle and the likely cause; with whether the velocities are finite.
fn step_guard<const D: usize>(
    sys: &System<D>,
    step: usize,
    dt: f64,
    r0: f64,
    speed: f64,
) -> Option<(DemError, bool)> {
    let limit = MAX_STEP_MOVE_R0 * r0 / dt;
    let limit2 = limit * limit;
    let i = sys.v.iter().position(|v| {
        let v2 = v.norm_squared();
        v2.is_nan() || v2 > limit2
    })?;
    let v = sys.v[i].norm();
    let finite = sys.v.iter().all(|v| v.iter().all(|c| c.is_finite()));
    let what = if v.is_finite() {
        format!(
            "would move {:.3} R0 in one step (speed {v:.3e} m/s; the guard allows {MAX_STEP_MOVE_R0} R0)",
            v * dt / r0
        )
    } else {
        "has a non-finite velocity".to_string()
    };
    let e = DemError::Numerical(format!(
        "step {step} (t = {:.3e} s): particle {i} {what}. Likely cause: the time step dt = {dt:.3e} s is too large for this scene's stiffness and speed (projectile {speed:.3e} m/s): remove the scene's dt_s to use the default step, or lower it",
        sys.time
    ));
    Some((e, finite))
}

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
pub mod checkpoint;
mod damage;
pub mod fragments;
mod record;
pub mod scene;
pub mod split;
mod summary;
pub mod vtk;

pub use damage::{damage_profile, particle_damage};
pub use summary::{CardEcho, ImpactSummary, Provenance, StageSeconds};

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

/// Time-step factor c of an impact's default step, c·2π/ω_max ([`System::default_dt`]).
/// dt·ω_max = 0.75, within velocity Verlet's stability limit 2 of the Gershgorin bound
/// at the repulsion's onset; the run's summary says how close the states it reached came
/// to that limit (`dt_omega_max`). Measured against c = 0.03 in docs/impact.md, "The time
/// step".
pub const IMPACT_DT_FACTOR: f64 = 0.12;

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
    /// step and writes its outputs so far, flagged incomplete (and a checkpoint, when
    /// checkpoints are on).
    pub stop: crate::stop::StopFlag,
    /// Wall time between checkpoints (s; [`checkpoint`]); None or 0: no checkpoints.
    pub checkpoint_every_s: Option<f64>,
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
    crate::by_dim!(scene.dim, run_dim(scene, card, opt, None))
}

/// Continues the run whose checkpoint is in `dir` (`dem-fit impact --resume DIR`): its
/// scene, card, N, cache and checkpoint interval, writing to `dir`. The checkpoint must
/// come from this build and the scene and card must be unchanged; the outputs are then
/// those of the uninterrupted run.
pub fn resume(
    dir: &std::path::Path,
    progress: bool,
    stop: crate::stop::StopFlag,
) -> Result<ImpactSummary> {
    let (header, body) = checkpoint::read(dir)?;
    let (scene, card, _) = Scene::read(&header.scene_path)?;
    checkpoint::check_run(dir, &header, &scene, &card)?;
    let opt = checkpoint::resume_options(dir, &header, progress, stop);
    if header.step >= header.steps {
        return Err(DemError::Parse {
            path: dir.join(checkpoint::CHECKPOINT_FILE).display().to_string(),
            message: format!(
                "field header.step: {} of {} steps: nothing left to run",
                header.step, header.steps
            ),
        });
    }
    crate::by_dim!(
        scene.dim,
        run_dim(&scene, &card, &opt, Some((header.step, body)))
    )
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
                        checkpoint_every_s: None,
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
    resume: Option<(usize, checkpoint::Body)>,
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
    let vtk_dt = scene.outputs.vtk_every_s;
    let wake_threshold = scene.wake_speed_fraction * speed;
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
    let ckpt_path = opt.out.join(checkpoint::CHECKPOINT_FILE);
    let bad_ckpt = |what: String| DemError::Parse {
        path: ckpt_path.display().to_string(),
        message: format!("field body.{what}"),
    };
    // The loop's state: fresh, or the checkpoint's.
    let (mut lp, first) = match resume {
        None => {
            let p0 = sys.momentum();
            let lp = checkpoint::LoopState {
                next_rec: rec_dt,
                next_snap: snap_dt.unwrap_or(f64::INFINITY),
                next_vtk: vtk_dt.unwrap_or(f64::INFINITY),
                e0: sys.ledger,
                p0: p0.iter().copied().collect(),
                p_scale: (0..sys.len()).map(|i| sys.mass[i] * sys.v[i].norm()).sum(),
                setup: t0.elapsed().as_secs_f64(),
                ..Default::default()
            };
            (lp, 1)
        }
        Some((step, ck)) => {
            sys.restore(&ck.state).map_err(bad_ckpt)?;
            match (&mut body, &ck.body_v) {
                (Some(b), Some(v)) if v.len() == D => {
                    b.v = crate::dim::Vector::<D>::from_fn(|k, _| v[k]);
                }
                (None, None) => {}
                _ => {
                    return Err(bad_ckpt(
                        "body_v: does not match the scene's projectile".into(),
                    ));
                }
            }
            if ck.recorders.len() != recorders.len() {
                return Err(bad_ckpt(format!(
                    "recorders: {} in the checkpoint, {} outputs declared",
                    ck.recorders.len(),
                    recorders.len()
                )));
            }
            for (k, (r, b)) in recorders.iter_mut().zip(&ck.recorders).enumerate() {
                r.load(b)
                    .map_err(|e| bad_ckpt(format!("recorders[{k}]: {e}")))?;
            }
            let mut lp = ck.lp;
            lp.resumed_at_steps.push(step);
            lp.setup += t0.elapsed().as_secs_f64();
            (lp, step + 1)
        }
    };
    // The decomposition over MPI ranks (one process: the whole system).
    let mut split = split::Split::<D>::new(&mut sys)?;
    let root = split.root();
    let mut shared: Vec<usize> = body.as_ref().map(|b| b.ids.clone()).unwrap_or_default();
    shared.sort_unstable();
    let e0 = lp.e0;
    let p0 = crate::dim::Vector::<D>::from_fn(|k, _| lp.p0.get(k).copied().unwrap_or(0.0));
    let p_scale = lp.p_scale;
    // Wall time of this process's part of the run, added to the checkpoint's.
    let (out0, rigid0, loop0, seconds0) = (lp.outputs_s, lp.rigid_s, lp.loop_s, lp.seconds);
    let mut outputs_s = 0.0;
    let mut rigid_s = 0.0;
    let bar = opt.progress.then(|| {
        let b = indicatif::ProgressBar::new(steps as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} steps, {elapsed}, ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_prefix(format!("impact {}", scene.name));
        b.set_position(first as u64 - 1);
        b
    });
    let t_loop = Instant::now();
    fn record<const D: usize>(
        recorders: &mut [Box<dyn record::Recorder<D>>],
        sys: &System<D>,
        at: record::Frame,
        setting: &record::Setting<D>,
        files: &mut Vec<String>,
        out_s: &mut f64,
    ) -> Result<()> {
        let t = Instant::now();
        for r in recorders.iter_mut() {
            r.record(sys, at, setting, files)?;
        }
        *out_s += t.elapsed().as_secs_f64();
        Ok(())
    }
    if first == 1 && root {
        record(
            &mut recorders,
            &sys,
            record::Frame {
                snap: snap_dt.map(|_| 0),
                vtk: vtk_dt.map(|_| 0),
            },
            &setting,
            &mut lp.files,
            &mut outputs_s,
        )?;
    }
    let every = opt.checkpoint_every_s.filter(|&t| t > 0.0);
    let mut last_ckpt = Instant::now();
    // Writes a checkpoint of the state after `step` steps.
    let save = |step: usize,
                split: &mut split::Split<D>,
                sys: &mut System<D>,
                body: &Option<assemble::RigidBody<D>>,
                recorders: &mut [Box<dyn record::Recorder<D>>],
                lp: &mut checkpoint::LoopState,
                parts: [f64; 4]|
     -> Result<()> {
        let Some(every_s) = every else {
            return Ok(());
        };
        let t = Instant::now();
        split.gather(sys, true);
        let [o, r, l, s] = parts;
        let mut lp2 = lp.clone();
        (lp2.outputs_s, lp2.rigid_s, lp2.loop_s, lp2.seconds) =
            (out0 + o, rigid0 + r, loop0 + l, seconds0 + s);
        lp2.written += 1;
        let b = checkpoint::Body {
            state: sys.state(),
            body_v: body.as_ref().map(|b| b.v.iter().copied().collect()),
            lp: lp2,
            recorders: recorders.iter_mut().map(|r| r.save()).collect(),
        };
        let h = checkpoint::header(scene, card, opt, every_s, step, steps, sys.time);
        checkpoint::write(&opt.out, &h, &b)?;
        lp.written += 1;
        lp.write_s += t.elapsed().as_secs_f64();
        Ok(())
    };
    // A stop request or the numerical guard ends the loop early; the outputs so far are
    // still written, and the summary says the run is not complete.
    let mut stopped: Option<DemError> = None;
    for step in first..=steps {
        let due = every.is_some_and(|e| last_ckpt.elapsed().as_secs_f64() >= e) && step > first;
        let (stop_any, due) = split.agree(sys.stop.requested(), due);
        if stop_any {
            // A stop requested on another rank stops this one at the same step.
            sys.stop.request();
        }
        let stop = sys
            .stop
            .check(|| {
                format!(
                    "at step {step} of {steps} (t = {:.3e} s of {:.3e} s)",
                    sys.time, scene.duration_s
                )
            })
            .err();
        // A checkpoint when one is due, and when a stop ends the run here.
        if due || stop.is_some() {
            let l = t_loop.elapsed().as_secs_f64();
            save(
                step - 1,
                &mut split,
                &mut sys,
                &body,
                &mut recorders,
                &mut lp,
                [outputs_s, rigid_s, l, t0.elapsed().as_secs_f64()],
            )?;
            last_ckpt = Instant::now();
        }
        if stop.is_some() {
            stopped = stop;
            break;
        }
        let t_next = step as f64 * dt;
        let is_snap = t_next >= lp.next_snap - 0.5 * dt || (snap_dt.is_some() && step == steps);
        let is_vtk = t_next >= lp.next_vtk - 0.5 * dt || (vtk_dt.is_some() && step == steps);
        let is_rec = t_next >= lp.next_rec - 0.5 * dt || is_snap || is_vtk || step == steps;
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
        if let Some((e, finite)) = split.guard(&sys, step, dt, r0, speed) {
            if !finite {
                return Err(e);
            }
            stopped = Some(e);
            break;
        }
        drift(&mut sys, dt, None);
        let t = Instant::now();
        split.wake(&mut sys, wake_threshold);
        rigid_s += t.elapsed().as_secs_f64();
        let flagged = split.compute_forces(&mut sys, energy_now, &shared);
        half_kick(&mut sys, dt);
        let t = Instant::now();
        if let Some(b) = &mut body {
            b.half_kick(&mut sys, dt);
        }
        rigid_s += t.elapsed().as_secs_f64();
        // Bonds that broke at this step's end pushed through its second half-kick.
        split.break_flagged(&mut sys, flagged);
        sys.time += dt;
        if energy_now {
            split.kinetic(&mut sys);
        }
        if is_rec {
            let w = dt * split.max_frequency(&sys);
            if w > lp.dt_omega.0 {
                lp.dt_omega = (w, sys.time);
            }
            split.gather(&mut sys, false);
            while lp.next_rec <= t_next + 0.5 * dt {
                lp.next_rec += rec_dt;
            }
            let snap = is_snap.then(|| {
                lp.snap_idx += 1;
                while lp.next_snap <= t_next + 0.5 * dt {
                    lp.next_snap += snap_dt.unwrap_or(f64::INFINITY);
                }
                lp.snap_idx
            });
            let vtk = is_vtk.then(|| {
                lp.vtk_idx += 1;
                while lp.next_vtk <= t_next + 0.5 * dt {
                    lp.next_vtk += vtk_dt.unwrap_or(f64::INFINITY);
                }
                lp.vtk_idx
            });
            if root {
                record(
                    &mut recorders,
                    &sys,
                    record::Frame { snap, vtk },
                    &setting,
                    &mut lp.files,
                    &mut outputs_s,
                )?;
            }
            split.rebalance(&mut sys);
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
    split.gather(&mut sys, false);
    let loop_s = loop0 + t_loop.elapsed().as_secs_f64();
    let mut found = record::Findings::default();
    let mut files = std::mem::take(&mut lp.files);
    if root {
        for r in recorders.iter_mut() {
            r.finish(&sys, &setting, &mut files, &mut found)?;
        }
    }
    if let Some((k, bounds, h)) = split.stats() {
        eprintln!(
            "domains: {k} ranks (first chunks {bounds:?}, re-dealt {} times); rank 0: {} ghosts now, {} at most, ghost lists made {} times, {:.3e} values sent, halo and reductions {:.3} s (ghost lists {:.3} s, positions {:.3} s, bonds across faces {:.3} s), gathers {:.3} s, of a {:.3} s loop",
            h.rebalances,
            h.ghosts,
            h.ghosts_max,
            h.list_builds,
            h.values_sent as f64,
            h.halo_s,
            h.lists_s,
            h.positions_s,
            h.bonds_s,
            h.gather_s,
            loop_s
        );
    }
    drop(recorders);
    // Stage 4: summarise.
    let assembly = Assembly {
        sys,
        body,
        ..assembly
    };
    let complete = stopped.is_none();
    let summary = summary::summarise(
        scene,
        card,
        &assembly,
        found,
        summary::LoopRecord {
            e0,
            p0,
            p_scale,
            seconds: seconds0 + t0.elapsed().as_secs_f64(),
            setup: lp.setup,
            loop_s,
            rigid_s: rigid0 + rigid_s,
            outputs_s: out0 + outputs_s,
            files,
            stop_reason: stopped.as_ref().map(|e| e.to_string()),
            checkpoints: every.map(|every_s| summary::CheckpointRecord {
                every_s,
                written: lp.written,
                seconds: lp.write_s,
                resumed_at_steps: lp.resumed_at_steps.clone(),
            }),
            dt_omega: lp.dt_omega,
            n_override: opt.n,
        },
    );
    write_json(&opt.out.join("summary.json"), &summary)?;
    if complete {
        checkpoint::remove(&opt.out);
    }
    match stopped {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

/// The error of the numerical guard ([`split::Split::guard`]): particle `i` at speed
/// `v` (m/s) would move more than [`MAX_STEP_MOVE_R0`]·R0 in the step, or its velocity is
/// not finite; the error names the step, the particle and the likely cause.
fn guard_error<const D: usize>(
    sys: &System<D>,
    step: usize,
    dt: f64,
    r0: f64,
    speed: f64,
    i: usize,
    v: f64,
) -> DemError {
    let what = if v.is_finite() {
        format!(
            "would move {:.3} R0 in one step (speed {v:.3e} m/s; the guard allows {MAX_STEP_MOVE_R0} R0)",
            v * dt / r0
        )
    } else {
        "has a non-finite velocity".to_string()
    };
    DemError::Numerical(format!(
        "step {step} (t = {:.3e} s): particle {i} {what}. Likely cause: the time step dt = {dt:.3e} s is too large for this scene's stiffness and speed (projectile {speed:.3e} m/s): remove the scene's dt_s to use the default step, or lower it",
        sys.time
    ))
}

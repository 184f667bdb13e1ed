//! Velocity Verlet, split into its halves so that platens, damping, walls and projectiles
//! can hook in between: `half_kick → drift → forces → half_kick → breaks`. Under a domain
//! decomposition each moves the particles of its own chunks only.
//!
//! A bond that meets its failure criterion at the end of a step breaks after the step's
//! second half-kick, not before it: the step's impulse is then the trapezoid of the
//! intact bond's force at both ends, as for any smooth force, and the energy the ledger
//! moves to `dissipated` is the bond's energy at the positions where the step's work
//! ends. Breaking before that half-kick drops half of the last step's impulse of every
//! breaking bond, an energy error of first order in dt per break.

use super::par::{CHUNK, MIN_TASK};
use super::system::System;
use rayon::prelude::*;
use std::time::Instant;

/// v ← v + ½·dt·F/m for every particle (prescribed particles have 1/m = 0).
pub fn half_kick<const D: usize>(sys: &mut System<D>, dt: f64) {
    let t = Instant::now();
    let h = 0.5 * dt;
    let own = sys.own_particles();
    let (f, im) = (&sys.f, &sys.inv_mass);
    sys.v[own.clone()]
        .par_chunks_mut(CHUNK)
        .with_min_len(MIN_TASK)
        .enumerate()
        .for_each(|(c, vs)| {
            let base = own.start + c * CHUNK;
            for (k, v) in vs.iter_mut().enumerate() {
                let i = base + k;
                *v += f[i] * (h * im[i]);
            }
        });
    sys.times.integrate += t.elapsed();
}

/// x ← x + dt·v. With `max_disp` (m) set, no particle moves further than that in one
/// step (a safety cap for hypervelocity runs; it is counted, since it breaks energy
/// conservation). Returns the number of capped particles.
pub fn drift<const D: usize>(sys: &mut System<D>, dt: f64, max_disp: Option<f64>) -> usize {
    let t = Instant::now();
    let own = sys.own_particles();
    let v = &sys.v;
    let capped: usize = sys.x[own.clone()]
        .par_chunks_mut(CHUNK)
        .with_min_len(MIN_TASK)
        .enumerate()
        .map(|(c, xs)| {
            let base = own.start + c * CHUNK;
            let mut capped = 0;
            for (k, x) in xs.iter_mut().enumerate() {
                let mut dx = v[base + k] * dt;
                if let Some(cap) = max_disp {
                    let l = dx.norm();
                    if l > cap {
                        dx *= cap / l;
                        capped += 1;
                    }
                }
                *x += dx;
            }
            capped
        })
        .sum();
    sys.times.integrate += t.elapsed();
    capped
}

/// One complete velocity-Verlet step of `dt` (s) with bond breaking. With `energy` set the
/// ledger's potential terms are computed at the new positions (and the kinetic term after
/// the step). Returns the number of bonds broken in the step.
pub fn step<const D: usize>(sys: &mut System<D>, dt: f64, energy: bool) -> usize {
    half_kick(sys, dt);
    drift(sys, dt, None);
    let flagged = sys.compute_forces(energy);
    half_kick(sys, dt);
    let broken = sys.break_flagged(flagged);
    sys.time += dt;
    if energy {
        sys.ledger.kinetic = sys.kinetic_energy();
    }
    broken
}

/// v ← v + `kick`·F/m, then x ← x + dt·v, in one pass over memory: the second half-kick
/// of one velocity-Verlet step fused with the first half-kick and drift of the next.
pub fn kick_drift<const D: usize>(sys: &mut System<D>, kick: f64, dt: f64) {
    let t = Instant::now();
    let own = sys.own_particles();
    let (f, im) = (&sys.f, &sys.inv_mass);
    sys.x[own.clone()]
        .par_chunks_mut(CHUNK)
        .with_min_len(MIN_TASK)
        .zip(
            sys.v[own.clone()]
                .par_chunks_mut(CHUNK)
                .with_min_len(MIN_TASK),
        )
        .enumerate()
        .for_each(|(c, (xs, vs))| {
            let base = own.start + c * CHUNK;
            for (k, (x, v)) in xs.iter_mut().zip(vs.iter_mut()).enumerate() {
                let i = base + k;
                *v += f[i] * (kick * im[i]);
                *x += *v * dt;
            }
        });
    sys.times.integrate += t.elapsed();
}

/// `steps` velocity-Verlet steps of `dt` (s) with bond breaking and no hooks between the
/// halves, with the half-kicks of consecutive steps fused (one pass over memory per step
/// fewer than [`step`]). Positions and velocities at the end are those of [`step`] called
/// `steps` times, up to rounding. Returns the number of bonds broken.
pub fn run<const D: usize>(sys: &mut System<D>, dt: f64, steps: usize) -> usize {
    if steps == 0 {
        return 0;
    }
    let mut broken = 0;
    kick_drift(sys, 0.5 * dt, dt);
    for s in 0..steps {
        let flagged = sys.compute_forces(false);
        sys.time += dt;
        let last = s + 1 == steps;
        if flagged == 0 || !sys.interactions.failure {
            // Nothing breaks: the two half-kicks fuse.
            if last {
                half_kick(sys, dt);
            } else {
                kick_drift(sys, dt, dt);
            }
        } else {
            // The breaking bonds push through this step's second half-kick only.
            half_kick(sys, dt);
            broken += sys.break_flagged(flagged);
            if !last {
                kick_drift(sys, 0.5 * dt, dt);
            }
        }
    }
    broken
}

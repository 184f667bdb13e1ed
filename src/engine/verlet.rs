//! Velocity Verlet, split into its halves so that platens, damping, walls and projectiles
//! can hook in between: `half_kick → drift → evaluate → half_kick`.

use super::par::CHUNK;
use super::system::System;
use rayon::prelude::*;
use std::time::Instant;

/// v ← v + ½·dt·F/m for every particle (prescribed particles have 1/m = 0).
pub fn half_kick<const D: usize>(sys: &mut System<D>, dt: f64) {
    let t = Instant::now();
    let h = 0.5 * dt;
    let (f, im) = (&sys.f, &sys.inv_mass);
    sys.v.par_chunks_mut(CHUNK).enumerate().for_each(|(c, vs)| {
        let base = c * CHUNK;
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
    let v = &sys.v;
    let capped: usize = sys
        .x
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, xs)| {
            let base = c * CHUNK;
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
    let broken = sys.evaluate(energy);
    half_kick(sys, dt);
    sys.time += dt;
    if energy {
        sys.ledger.kinetic = sys.kinetic_energy();
    }
    broken
}

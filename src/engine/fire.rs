//! FIRE energy minimisation (Bitzek et al., PRL 97, 170201, 2006), in the FIRE 2.0 form of
//! Guénolé et al. (Comput. Mater. Sci. 175, 109584, 2020), with a cap on the displacement
//! of any particle per iteration so that a relaxation can never jump a particle through
//! the r⁻¹² wall.

use super::par::{CHUNK, MIN_TASK, chunk_range, n_chunks};
#[cfg(target_arch = "x86_64")]
use super::simd::fire as sse2;
use crate::dim::{Vector, flat, flat_mut};
use rayon::prelude::*;

/// What FIRE needs from a system: its state, and a way to recompute forces.
pub trait Relax<const D: usize> {
    /// Recomputes the forces at the current positions.
    fn relax_forces(&mut self);
    /// Recomputes the forces and returns the power Σ F·v (W) and the largest force (N)
    /// over the mobile particles. The default is a separate pass after
    /// [`Relax::relax_forces`]; a system may compute them with its forces.
    fn relax_forces_fire(&mut self, scratch: &mut Vec<[f64; 3]>) -> [f64; 2] {
        self.relax_forces();
        let (_, v, f, im) = self.relax_state();
        let (v, f): (&[Vector<D>], &[Vector<D>]) = (v, f);
        chunked_pairs(f.len(), scratch, |r| {
            fire_chunk_stats(&f[r.clone()], &v[r.clone()], &im[r])
        })
    }
    /// Positions (m), velocities (m/s), forces (N) and inverse masses (1/kg; 0 = fixed).
    fn relax_state(&mut self) -> (&mut [Vector<D>], &mut [Vector<D>], &[Vector<D>], &[f64]);
}

/// FIRE settings.
#[derive(Clone, Copy, Debug)]
pub struct FireParams {
    /// Initial time step (s).
    pub dt_start: f64,
    /// Largest time step (s).
    pub dt_max: f64,
    /// Smallest time step (s).
    pub dt_min: f64,
    /// Largest displacement of a particle in one iteration (m).
    pub max_disp: f64,
    /// Converged when the largest force on a mobile particle is below this (N).
    pub f_tol: f64,
    /// Iteration limit.
    pub max_iter: usize,
    /// Steps of positive power before the time step may grow.
    pub n_delay: usize,
    /// Time-step growth factor.
    pub f_inc: f64,
    /// Time-step shrink factor.
    pub f_dec: f64,
    /// Initial mixing parameter.
    pub alpha_start: f64,
    /// Mixing decay factor.
    pub f_alpha: f64,
}

impl FireParams {
    /// Standard FIRE settings around the MD time step `dt` (s).
    pub fn new(dt: f64, max_disp: f64, f_tol: f64, max_iter: usize) -> Self {
        FireParams {
            dt_start: dt,
            dt_max: 10.0 * dt,
            dt_min: 0.02 * dt,
            max_disp,
            f_tol,
            max_iter,
            n_delay: 5,
            f_inc: 1.1,
            f_dec: 0.5,
            alpha_start: 0.1,
            f_alpha: 0.99,
        }
    }
}

/// Outcome of a minimisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FireReport {
    /// Iterations done (force evaluations after the first).
    pub iterations: usize,
    /// Whether the force tolerance was reached.
    pub converged: bool,
    /// Largest force on a mobile particle at the end (N).
    pub max_force: f64,
}

/// Minimises the energy of `sys` from its current state (velocities are reset to zero
/// first and at the end). Deterministic for any thread count.
pub fn minimize<const D: usize, S: Relax<D>>(
    sys: &mut S,
    p: &FireParams,
    scratch: &mut Vec<[f64; 3]>,
) -> FireReport {
    {
        let (_, v, _, _) = sys.relax_state();
        v.par_iter_mut()
            .with_min_len(MIN_TASK * CHUNK)
            .for_each(|v| *v = Vector::<D>::zeros());
    }
    let mut stats = sys.relax_forces_fire(scratch);
    let mut ctl = FireControl::new(p);
    let mut it = 0usize;
    let cap2 = p.max_disp * p.max_disp;
    loop {
        // The power F·v and the largest force on a mobile particle, from the evaluation.
        let [power, fmax] = stats;
        let (x, v, f, im) = sys.relax_state();
        let n = x.len();
        if !fmax.is_finite() || fmax < p.f_tol || it >= p.max_iter {
            if fmax.is_finite() {
                v.par_iter_mut()
                    .with_min_len(MIN_TASK * CHUNK)
                    .for_each(|v| *v = Vector::<D>::zeros());
            }
            return FireReport {
                iterations: it,
                converged: fmax < p.f_tol,
                max_force: fmax,
            };
        }
        let uphill = ctl.update(power, it, p);
        let dt = ctl.dt;
        // Pass 2: (uphill: FIRE 2.0 steps half back and stops), the kick, and the norms
        // for the mixing.
        let nc = n_chunks(n);
        scratch.resize(nc, [0.0; 3]);
        x.par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .zip(v.par_chunks_mut(CHUNK).with_min_len(MIN_TASK))
            .zip(scratch[..nc].par_iter_mut().with_min_len(MIN_TASK))
            .enumerate()
            .for_each(|(c, ((xs, vs), part))| {
                let r = chunk_range(c, n);
                *part = kick_chunk(xs, vs, &f[r.clone()], &im[r], dt, uphill);
            });
        let mix = ctl.mix(&scratch[..nc]);
        // Pass 3: mixing and the capped move.
        let alpha = ctl.alpha;
        x.par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .zip(v.par_chunks_mut(CHUNK).with_min_len(MIN_TASK))
            .enumerate()
            .for_each(|(c, (xs, vs))| {
                let r = chunk_range(c, n);
                move_chunk(xs, vs, &f[r.clone()], &im[r], dt, alpha, mix, cap2);
            });
        stats = sys.relax_forces_fire(scratch);
        it += 1;
    }
}

/// FIRE's adaptive state: the time step, the mixing parameter and the count of steps
/// with positive power. Shared by [`minimize`] and the crew relaxation of a system.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FireControl {
    /// Current time step (s).
    pub dt: f64,
    /// Current mixing parameter.
    pub alpha: f64,
    n_pos: usize,
}

impl FireControl {
    pub(crate) fn new(p: &FireParams) -> Self {
        FireControl {
            dt: p.dt_start,
            alpha: p.alpha_start,
            n_pos: 0,
        }
    }

    /// Adapts the step and the mixing to the power of iteration `it`; returns whether the
    /// step went uphill (power ≤ 0).
    pub(crate) fn update(&mut self, power: f64, it: usize, p: &FireParams) -> bool {
        let uphill = power <= 0.0;
        if !uphill {
            self.n_pos += 1;
            if self.n_pos > p.n_delay {
                self.dt = (self.dt * p.f_inc).min(p.dt_max);
                self.alpha *= p.f_alpha;
            }
        } else {
            self.n_pos = 0;
            if it >= p.n_delay {
                self.dt = (self.dt * p.f_dec).max(p.dt_min);
            }
            self.alpha = p.alpha_start;
        }
        uphill
    }

    /// The mixing factor α·|v|/|F| from the per-chunk norms of [`kick_chunk`] (added in
    /// chunk order).
    pub(crate) fn mix(&self, norms: &[[f64; 3]]) -> f64 {
        let (v2, f2) = norms
            .iter()
            .fold((0.0, 0.0), |(s, t), p| (s + p[0], t + p[1]));
        if f2 > 0.0 {
            self.alpha * (v2 / f2).sqrt()
        } else {
            0.0
        }
    }
}

/// FIRE's kick for one chunk (uphill: FIRE 2.0 first steps half back and stops); returns
/// the chunk's Σ|v|² and Σ|F|² over mobile particles.
#[inline]
pub(crate) fn kick_chunk<const D: usize>(
    xs: &mut [Vector<D>],
    vs: &mut [Vector<D>],
    f: &[Vector<D>],
    im: &[f64],
    dt: f64,
    uphill: bool,
) -> [f64; 3] {
    #[cfg(target_arch = "x86_64")]
    if D == 2 {
        let [v2, f2] = sse2::kick(flat_mut(xs), flat_mut(vs), flat(f), im, dt, uphill);
        return [v2, f2, 0.0];
    }
    kick_vec(xs, vs, f, im, dt, uphill)
}

/// [`kick_chunk`] in the vector form, for any D.
#[inline]
fn kick_vec<const D: usize>(
    xs: &mut [Vector<D>],
    vs: &mut [Vector<D>],
    f: &[Vector<D>],
    im: &[f64],
    dt: f64,
    uphill: bool,
) -> [f64; 3] {
    let half = 0.5 * dt;
    let mut a = [0.0; 3];
    for (((x, v), f), &im) in xs.iter_mut().zip(vs.iter_mut()).zip(f).zip(im) {
        if uphill {
            *x -= *v * half;
            *v = Vector::<D>::zeros();
        }
        *v += f * (dt * im);
        if im > 0.0 {
            a[0] += v.norm_squared();
            a[1] += f.norm_squared();
        }
    }
    a
}

/// FIRE's mixing and the move, capped at √cap2 (m) per particle, for one chunk.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn move_chunk<const D: usize>(
    xs: &mut [Vector<D>],
    vs: &mut [Vector<D>],
    f: &[Vector<D>],
    im: &[f64],
    dt: f64,
    alpha: f64,
    mix: f64,
    cap2: f64,
) {
    #[cfg(target_arch = "x86_64")]
    if D == 2 {
        return sse2::move_capped(
            flat_mut(xs),
            flat_mut(vs),
            flat(f),
            im,
            dt,
            alpha,
            mix,
            cap2,
        );
    }
    move_vec(xs, vs, f, im, dt, alpha, mix, cap2)
}

/// [`move_chunk`] in the vector form, for any D.
#[inline]
#[allow(clippy::too_many_arguments)]
fn move_vec<const D: usize>(
    xs: &mut [Vector<D>],
    vs: &mut [Vector<D>],
    f: &[Vector<D>],
    im: &[f64],
    dt: f64,
    alpha: f64,
    mix: f64,
    cap2: f64,
) {
    for (((x, v), f), &im) in xs.iter_mut().zip(vs.iter_mut()).zip(f).zip(im) {
        if im == 0.0 {
            continue;
        }
        *v = *v * (1.0 - alpha) + f * mix;
        let mut dx = *v * dt;
        let l2 = dx.norm_squared();
        if l2 > cap2 {
            dx *= (cap2 / l2).sqrt();
        }
        *x += dx;
    }
}

/// Per chunk of `n` items, `f` gives a partial sum and a partial maximum; returns the sum
/// (partials added in chunk order) and the maximum. Deterministic for any thread count.
fn chunked_pairs(
    n: usize,
    partials: &mut Vec<[f64; 3]>,
    f: impl Fn(std::ops::Range<usize>) -> [f64; 2] + Sync + Send,
) -> [f64; 2] {
    let nc = n_chunks(n);
    partials.resize(nc, [0.0; 3]);
    partials[..nc]
        .par_iter_mut()
        .with_min_len(MIN_TASK)
        .enumerate()
        .for_each(|(c, p)| {
            let [s, m] = f(chunk_range(c, n));
            *p = [s, m, 0.0];
        });
    partials[..nc]
        .iter()
        .fold([0.0, 0.0], |[s, m], p| [s + p[0], m.max(p[1])])
}

/// FIRE's per-chunk figures: the power Σ F·v and the largest |F| over the chunk's mobile
/// particles (see [`crate::engine::fire`]).
#[inline]
pub(crate) fn fire_chunk_stats<const D: usize>(
    f: &[Vector<D>],
    v: &[Vector<D>],
    im: &[f64],
) -> [f64; 2] {
    #[cfg(target_arch = "x86_64")]
    if D == 2 {
        return sse2::chunk_stats(crate::dim::flat(f), crate::dim::flat(v), im);
    }
    let mut power = 0.0;
    // The largest |F|² and one square root at the end: the same value, bit for bit, as
    // the largest |F| (a correctly rounded square root is monotone), without a square
    // root per particle.
    let mut f2max: f64 = 0.0;
    for ((f, v), &im) in f.iter().zip(v).zip(im) {
        if im > 0.0 {
            power += f.dot(v);
            f2max = f2max.max(f.norm_squared());
        }
    }
    [power, f2max.sqrt()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn random(n: usize, seed: u64) -> (Vec<Vector<2>>, Vec<Vector<2>>, Vec<Vector<2>>, Vec<f64>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut vec = |s: f64| {
            (0..n)
                .map(|_| Vector::<2>::new(rng.random_range(-s..s), rng.random_range(-s..s)))
                .collect::<Vec<_>>()
        };
        let (x, v, f) = (vec(1e-3), vec(2.0), vec(5.0));
        // Every fourth particle fixed (1/m = 0), as in a platen.
        let im = (0..n)
            .map(|i| if i % 4 == 0 { 0.0 } else { 1e3 + i as f64 })
            .collect();
        (x, v, f, im)
    }

    fn same_bits(a: &[Vector<2>], b: &[Vector<2>]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(p, q)| p.map(f64::to_bits) == q.map(f64::to_bits))
    }

    /// The 2D SSE2 passes give the vector forms' numbers bit for bit: the kick with and
    /// without the uphill correction, the move with and without capped steps, and FIRE's
    /// power and largest force.
    #[test]
    fn sse2_passes_are_bit_identical_to_the_vector_forms() {
        let (x0, v0, f, im) = random(257, 7);
        for uphill in [false, true] {
            let (mut xa, mut va, mut xb, mut vb) = (x0.clone(), v0.clone(), x0.clone(), v0.clone());
            let a = kick_chunk(&mut xa, &mut va, &f, &im, 1e-4, uphill);
            let b = kick_vec(&mut xb, &mut vb, &f, &im, 1e-4, uphill);
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
            assert!(same_bits(&xa, &xb) && same_bits(&va, &vb));
        }
        // Caps that every step, some steps (steps up to about 3·10⁻⁴ m here) and no step
        // exceeds.
        for cap in [1e-9, 1e-4, 1.0] {
            let (mut xa, mut va, mut xb, mut vb) = (x0.clone(), v0.clone(), x0.clone(), v0.clone());
            move_chunk(&mut xa, &mut va, &f, &im, 1e-4, 0.07, 0.3, cap * cap);
            move_vec(&mut xb, &mut vb, &f, &im, 1e-4, 0.07, 0.3, cap * cap);
            assert!(same_bits(&xa, &xb) && same_bits(&va, &vb));
            assert!(xa.iter().zip(&x0).any(|(p, q)| p != q), "nothing moved");
            if cap == 1e-4 {
                let steps: Vec<f64> = xa.iter().zip(&x0).map(|(p, q)| (p - q).norm()).collect();
                assert!(
                    steps.iter().any(|&d| (d - cap).abs() < 1e-9 * cap),
                    "none capped"
                );
                assert!(
                    steps.iter().any(|&d| d > 0.0 && d < 0.9 * cap),
                    "all capped"
                );
            }
        }
        let a = fire_chunk_stats(&f, &v0, &im);
        let mut b = [0.0, 0.0f64];
        for ((f, v), &m) in f.iter().zip(&v0).zip(&im) {
            if m > 0.0 {
                b[0] += f.dot(v);
                b[1] = b[1].max(f.norm());
            }
        }
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    }
}

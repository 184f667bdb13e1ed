//! FIRE relaxation of a [`System`] on a crew of threads (see [`super::crew`]): the same
//! iterations, bit for bit, as [`fire::minimize`] on the system (the same per-chunk
//! kernels, partial sums added in chunk order), with four crew phases per iteration
//! (bond forces, gather with FIRE's power, kick, move with the contact-list check)
//! instead of five rayon loops. At N = 10⁴ a rayon loop that wakes a worker costs about
//! as much as the loop's work; a crew phase costs a fraction of a microsecond.

use super::angles::AngleList;
use super::contacts::ContactList;
use super::crew::with_crew;
use super::fire::fire_chunk_stats;
use super::fire::{self, FireControl, FireParams, FireReport, kick_chunk, move_chunk};
use super::kernel::{bond_forces_any, gather_any};
use super::network::{BOND_PADDING, BondNetwork};
use super::par::{SharedMut, chunk_range, n_chunks};
use super::system::System;
use crate::dim::Vector;
use crate::model::PairKernel;
use std::slice::{from_raw_parts, from_raw_parts_mut};
use std::time::{Duration, Instant};

/// Fewest chunks of particles for which [`System::relax`] uses a crew (with fewer, one
/// thread does all the work anyway).
pub const CREW_MIN_CHUNKS: usize = 2;

/// One crew phase and its parameters.
#[derive(Clone, Copy)]
enum Phase {
    /// Stage 1 of the force evaluation: bond forces.
    Bonds,
    /// Stage 2: each particle's force, and FIRE's power and largest force per chunk.
    Gather,
    /// FIRE's kick (and uphill correction), with the norms for the mixing per chunk.
    Kick { dt: f64, uphill: bool },
    /// FIRE's mixing and capped move, then the contact list's displacement check.
    Move {
        dt: f64,
        alpha: f64,
        mix: f64,
        cap2: f64,
    },
}

/// Raw views of the system's arrays for the crew's chunks. In every phase a chunk writes
/// only its own particles' (or its own bonds') entries and reads nothing that another
/// chunk writes in the same phase.
#[derive(Clone, Copy)]
struct Views<const D: usize> {
    n: usize,
    x: SharedMut<Vector<D>>,
    v: SharedMut<Vector<D>>,
    f: SharedMut<Vector<D>>,
    im: SharedMut<f64>,
    net: SharedMut<BondNetwork>,
    con: SharedMut<ContactList<D>>,
    kernel: PairKernel,
    avx2: bool,
    bond_force: SharedMut<f64>,
    stride: usize,
    n_fail: SharedMut<u32>,
    stats: SharedMut<[f64; 2]>,
    norms: SharedMut<[f64; 3]>,
    moved: SharedMut<bool>,
    nc: usize,
    check: bool,
    /// The system's held particles (frictionless platens), if any.
    lock: Option<SharedMut<super::system::AxisLock>>,
    /// The bond-angle springs (read only) and their end forces (2·D per angle).
    angles: SharedMut<AngleList>,
    angle_force: SharedMut<f64>,
}

/// Chunk `c`'s share of phase `p`.
///
/// # Safety
/// The views point into a live system whose arrays are not resized during the crew, and
/// no other code accesses them while a phase runs.
unsafe fn chunk_work<const D: usize, const REP: bool>(w: &Views<D>, p: Phase, c: usize) {
    let n = w.n;
    let r = chunk_range(c, n);
    let len = r.len();
    // SAFETY: the ranges below are chunk c's own for every array written in this phase;
    // arrays read whole are written by no chunk in this phase (see `Views`).
    unsafe {
        let im = from_raw_parts(w.im.get().add(r.start).cast_const(), len);
        match p {
            Phase::Bonds => {
                let x = from_raw_parts(w.x.get().cast_const(), n);
                let net = &*w.net.get();
                let nf = from_raw_parts_mut(w.n_fail.get().add(r.start), len);
                bond_forces_any::<D, true, REP, false, false>(
                    w.avx2,
                    r.clone(),
                    x,
                    net,
                    &w.kernel,
                    (w.bond_force, w.stride),
                    nf,
                );
                let angles = &*w.angles.get().cast_const();
                if !angles.is_empty() {
                    let br = angles.buf_range::<D>(r.clone());
                    let buf = from_raw_parts_mut(w.angle_force.get().add(br.start), br.len());
                    angles.forces_chunk(r, x, net, w.kernel.k_angle, buf, w.avx2);
                }
            }
            Phase::Gather => {
                let x = from_raw_parts(w.x.get().cast_const(), n);
                let net = &*w.net.get();
                let con = &*w.con.get();
                let bf = from_raw_parts(w.bond_force.get().cast_const(), D * w.stride);
                let fs = from_raw_parts_mut(w.f.get().add(r.start), len);
                gather_any::<D, REP, false>(
                    w.avx2,
                    r.clone(),
                    x,
                    net,
                    con,
                    (bf, w.stride),
                    &w.kernel,
                    fs,
                );
                let angles = &*w.angles.get().cast_const();
                if !angles.is_empty() {
                    let ab = from_raw_parts(w.angle_force.get().cast_const(), 2 * D * angles.len());
                    angles.gather_chunk(r.clone(), ab, fs);
                }
                if let Some(l) = w.lock {
                    (*l.get().cast_const()).mask(r.start, fs);
                }
                let vs = from_raw_parts(w.v.get().add(r.start).cast_const(), len);
                *w.stats.get().add(c) = fire_chunk_stats(fs, vs, im);
            }
            Phase::Kick { dt, uphill } => {
                let xs = from_raw_parts_mut(w.x.get().add(r.start), len);
                let vs = from_raw_parts_mut(w.v.get().add(r.start), len);
                let fs = from_raw_parts(w.f.get().add(r.start).cast_const(), len);
                *w.norms.get().add(c) = kick_chunk(xs, vs, fs, im, dt, uphill);
            }
            Phase::Move {
                dt,
                alpha,
                mix,
                cap2,
            } => {
                let xs = from_raw_parts_mut(w.x.get().add(r.start), len);
                let vs = from_raw_parts_mut(w.v.get().add(r.start), len);
                let fs = from_raw_parts(w.f.get().add(r.start).cast_const(), len);
                move_chunk(xs, vs, fs, im, dt, alpha, mix, cap2);
                if w.check {
                    *w.moved.get().add(c) = (*w.con.get()).chunk_moved(xs, r.start);
                }
            }
        }
    }
}

impl<const D: usize> System<D> {
    /// Minimises the energy by FIRE at fixed bonds (forces without failure checks; the
    /// caller breaks at the relaxed state): [`fire::minimize`], with the same iterations
    /// bit for bit on any number of threads. A system of at least [`CREW_MIN_CHUNKS`]
    /// chunks, with cohesion on and no sleeping chunks, runs them on a crew of rayon's
    /// threads ([`super::crew`]).
    pub fn relax(&mut self, p: &FireParams, scratch: &mut Vec<[f64; 3]>) -> FireReport {
        let nc = n_chunks(self.len());
        let threads = rayon::current_num_threads();
        if nc < CREW_MIN_CHUNKS
            || threads < 2
            || self.sleep.is_some()
            || !self.interactions.cohesion
        {
            return fire::minimize(self, p, scratch);
        }
        let helpers = (threads - 1).min(nc - 1);
        if self.interactions.repulsion {
            self.relax_crew::<true>(p, scratch, helpers)
        } else {
            self.relax_crew::<false>(p, scratch, helpers)
        }
    }

    fn relax_crew<const REP: bool>(
        &mut self,
        p: &FireParams,
        scratch: &mut Vec<[f64; 3]>,
        helpers: usize,
    ) -> FireReport {
        let n = self.len();
        let nc = n_chunks(n);
        let net = &self.network;
        // The padding the SIMD loads rely on, as checked by the gather.
        let stride = net.bonds.len() + BOND_PADDING;
        assert!(
            net.bi.len() >= stride
                && net.bj.len() >= stride
                && net.bd0.len() >= stride
                && net.bspring.len() >= stride
                && net.code.len() >= net.row_start[n] as usize + BOND_PADDING,
            "bond arrays lost their padding"
        );
        self.ws.bond_force.resize(D * stride, 0.0);
        self.ws.angle_force.resize(2 * D * self.angles.len(), 0.0);
        self.v.iter_mut().for_each(|v| *v = Vector::<D>::zeros());
        // The first evaluation's neighbour update, as `compute_forces` does it.
        self.update_neighbours();
        self.energies_current = false;
        let mut stats = vec![[0.0; 2]; nc];
        scratch.resize(nc, [0.0; 3]);
        let mut moved = vec![false; nc];
        let w = Views::<D> {
            n,
            x: SharedMut(self.x.as_mut_ptr()),
            v: SharedMut(self.v.as_mut_ptr()),
            f: SharedMut(self.f.as_mut_ptr()),
            im: SharedMut(self.inv_mass.as_mut_ptr()),
            net: SharedMut(&mut self.network),
            con: SharedMut(&mut self.contacts),
            kernel: self.kernel,
            avx2: self.avx2,
            bond_force: SharedMut(self.ws.bond_force.as_mut_ptr()),
            stride,
            n_fail: SharedMut(self.ws.n_fail.as_mut_ptr()),
            stats: SharedMut(stats.as_mut_ptr()),
            norms: SharedMut(scratch.as_mut_ptr()),
            moved: SharedMut(moved.as_mut_ptr()),
            nc,
            check: REP,
            lock: self.axis_lock.as_mut().map(|l| SharedMut(l as *mut _)),
            angles: SharedMut(&mut self.angles),
            angle_force: SharedMut(self.ws.angle_force.as_mut_ptr()),
        };
        // SAFETY: `w` points into `self` and the local buffers, which outlive the crew and
        // are not resized during it; outside the phases only the leader touches them.
        let work = |ph: Phase, c: usize| unsafe { chunk_work::<D, REP>(&w, ph, c) };
        let (report, force_time, neighbour_time) =
            with_crew(nc, helpers, Phase::Bonds, &work, |crew| {
                let mut force_time = Duration::ZERO;
                let mut neighbour_time = Duration::ZERO;
                let forces = |force_time: &mut Duration| {
                    let t = Instant::now();
                    crew.run(Phase::Bonds);
                    crew.run(Phase::Gather);
                    *force_time += t.elapsed();
                    // SAFETY: the phases are done; the leader alone reads the partials.
                    let stats = unsafe { from_raw_parts(w.stats.get().cast_const(), w.nc) };
                    stats
                        .iter()
                        .fold([0.0, 0.0], |[p, m], c| [p + c[0], m.max(c[1])])
                };
                let mut stats = forces(&mut force_time);
                let mut ctl = FireControl::new(p);
                let cap2 = p.max_disp * p.max_disp;
                let mut it = 0usize;
                loop {
                    let [power, fmax] = stats;
                    if !fmax.is_finite() || fmax < p.f_tol || it >= p.max_iter {
                        if fmax.is_finite() {
                            // SAFETY: no phase runs; the leader alone writes.
                            let v = unsafe { from_raw_parts_mut(w.v.get(), w.n) };
                            v.iter_mut().for_each(|v| *v = Vector::<D>::zeros());
                        }
                        let report = FireReport {
                            iterations: it,
                            converged: fmax < p.f_tol,
                            max_force: fmax,
                        };
                        return (report, force_time, neighbour_time);
                    }
                    let uphill = ctl.update(power, it, p);
                    let dt = ctl.dt;
                    crew.run(Phase::Kick { dt, uphill });
                    // SAFETY: the phase is done; the leader alone reads the partials.
                    let mix = ctl.mix(unsafe { from_raw_parts(w.norms.get().cast_const(), w.nc) });
                    crew.run(Phase::Move {
                        dt,
                        alpha: ctl.alpha,
                        mix,
                        cap2,
                    });
                    // SAFETY: as above; a rebuild runs while no phase runs.
                    let any_moved = w.check
                        && unsafe { from_raw_parts(w.moved.get().cast_const(), w.nc) }
                            .iter()
                            .any(|&m| m);
                    if any_moved {
                        let t = Instant::now();
                        unsafe {
                            let x = from_raw_parts(w.x.get().cast_const(), w.n);
                            (*w.con.get()).build(x, &*w.net.get());
                        }
                        neighbour_time += t.elapsed();
                    }
                    stats = forces(&mut force_time);
                    it += 1;
                }
            });
        self.times.force += force_time;
        self.times.neighbour += neighbour_time;
        report
    }
}

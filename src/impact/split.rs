//! How a run is spread: one process (its threads), or one domain per MPI rank
//! ([`crate::engine::domain`]). The loop of [`super::run_dim`] calls these stages the
//! same way for both; on one process each is what the loop did before it had domains.

use crate::cluster;
use crate::engine::{Domain, HaloStats, System};
use crate::error::DemError;

/// Environment variable that runs a single process through the domain decomposition
/// (one domain): a check that the decomposed path gives the undecomposed results.
pub const DECOMPOSE_ENV: &str = "DEM_FIT_DECOMPOSE";

/// The imbalance of compute time (busiest rank over the mean, minus 1) beyond which a
/// recording step re-deals the chunks.
pub const REBALANCE_TOLERANCE: f64 = 0.1;

/// One process, or this rank's domain.
pub(super) enum Split<const D: usize> {
    /// The whole system on this process.
    One,
    /// This rank's domain.
    Domains(Box<Domain<D>>),
}

impl<const D: usize> Split<D> {
    /// Domains under `mpirun -np K` with K > 1 (or with [`DECOMPOSE_ENV`] set to 1),
    /// else one process. `sys` is then set to compute its domain only.
    pub(super) fn new(sys: &mut System<D>) -> crate::Result<Self> {
        let forced = std::env::var(DECOMPOSE_ENV).is_ok_and(|v| v == "1");
        if cluster::ranks().size == 1 && !forced {
            return Ok(Split::One);
        }
        let margin = sys.contacts.cutoff() + 2.0 * sys.contacts.skin();
        Ok(Split::Domains(Box::new(Domain::new(sys, margin)?)))
    }

    /// Whether this process writes the outputs.
    pub(super) fn root(&self) -> bool {
        match self {
            Split::One => true,
            Split::Domains(d) => d.rank() == 0,
        }
    }

    /// Stop requested on any rank, and a checkpoint due by rank 0's clock.
    pub(super) fn agree(&mut self, stop: bool, checkpoint: bool) -> (bool, bool) {
        match self {
            Split::One => (stop, checkpoint),
            Split::Domains(d) => {
                let mut f = [u64::from(!stop), u64::from(!(checkpoint && d.rank() == 0))];
                cluster::all_min(&mut f);
                (f[0] == 0, f[1] == 0)
            }
        }
    }

    /// The numerical guard over every rank's particles (see [`super::step_guard`]).
    pub(super) fn guard(
        &mut self,
        sys: &System<D>,
        step: usize,
        dt: f64,
        r0: f64,
        speed: f64,
    ) -> Option<(DemError, bool)> {
        let own = sys.own_particles();
        let limit = super::MAX_STEP_MOVE_R0 * r0 / dt;
        let limit2 = limit * limit;
        let v = &sys.v[own.clone()];
        let local = v
            .iter()
            .position(|v| {
                let v2 = v.norm_squared();
                v2.is_nan() || v2 > limit2
            })
            .map(|k| k + own.start);
        let (i, speed_i, finite) = match self {
            Split::One => {
                let i = local?;
                let finite = v.iter().all(|v| v.iter().all(|c| c.is_finite()));
                (i, sys.v[i].norm(), finite)
            }
            Split::Domains(d) => {
                let finite = local.is_none() || v.iter().all(|v| v.iter().all(|c| c.is_finite()));
                let mut f = [local.map_or(u64::MAX, |i| i as u64), u64::from(finite)];
                cluster::all_min(&mut f);
                if f[0] == u64::MAX {
                    return None;
                }
                let i = f[0] as usize;
                let mut s = [sys.v[i].norm()];
                cluster::broadcast(&mut s, d.owner(i));
                (i, s[0], f[1] == 1)
            }
        };
        Some((
            super::guard_error(sys, step, dt, r0, speed, i, speed_i),
            finite,
        ))
    }

    /// Wakes the chunks moving particles reach.
    pub(super) fn wake(&mut self, sys: &mut System<D>, threshold_m_s: f64) {
        match self {
            Split::One => {
                sys.wake_reached(threshold_m_s);
            }
            Split::Domains(d) => {
                d.wake_reached(sys, threshold_m_s);
            }
        }
    }

    /// One force evaluation, with the bonds that meet a failure criterion flagged and
    /// not yet broken; then the forces of `shared` (the rigid projectile's particles) on
    /// every rank. Returns the flagged count for [`Split::break_flagged`].
    pub(super) fn compute_forces(
        &mut self,
        sys: &mut System<D>,
        energy: bool,
        shared: &[usize],
    ) -> usize {
        match self {
            Split::One => sys.compute_forces(energy),
            Split::Domains(d) => {
                let flagged = d.compute_forces(sys, energy);
                if !shared.is_empty() {
                    d.share_forces(sys, shared);
                }
                flagged
            }
        }
    }

    /// Breaks the bonds [`Split::compute_forces`] flagged, after the step's second
    /// half-kick (see [`crate::engine::verlet`]).
    pub(super) fn break_flagged(&mut self, sys: &mut System<D>, flagged: usize) {
        match self {
            Split::One => {
                sys.break_flagged(flagged);
            }
            Split::Domains(d) => {
                d.break_flagged(sys, flagged);
            }
        }
    }

    /// The largest angular frequency the state's tangent stiffness allows (rad/s):
    /// [`System::current_max_frequency`] at no margin, over every rank (collective).
    pub(super) fn max_frequency(&mut self, sys: &System<D>) -> f64 {
        match self {
            Split::One => sys.current_max_frequency(0.0),
            Split::Domains(_) => {
                let w = sys.current_max_frequency_of(0.0, sys.own_particles());
                // The largest of non-negative floats: the smallest of their bits' complement.
                let mut m = [u64::MAX - w.to_bits()];
                cluster::all_min(&mut m);
                f64::from_bits(u64::MAX - m[0])
            }
        }
    }

    /// The kinetic energy at an energy step (domains: with the energies, at the gather).
    pub(super) fn kinetic(&mut self, sys: &mut System<D>) {
        if let Split::One = self {
            sys.ledger.kinetic = sys.kinetic_energy();
        }
    }

    /// The whole state on every rank before recorders or checkpoints read it (`full`:
    /// also the lists a checkpoint holds).
    pub(super) fn gather(&mut self, sys: &mut System<D>, full: bool) {
        if let Split::Domains(d) = self {
            d.gather(sys, full);
        }
    }

    /// At a recording step, after [`Split::gather`]: re-deals the chunks over the ranks
    /// when the work has become unbalanced by more than [`REBALANCE_TOLERANCE`].
    pub(super) fn rebalance(&mut self, sys: &mut System<D>) {
        if let Split::Domains(d) = self {
            d.rebalance(sys, REBALANCE_TOLERANCE);
        }
    }

    /// The decomposition's counters (None on one process).
    pub(super) fn stats(&self) -> Option<(usize, Vec<usize>, HaloStats)> {
        match self {
            Split::One => None,
            Split::Domains(d) => Some((cluster::ranks().size, d.bounds().to_vec(), d.stats)),
        }
    }
}

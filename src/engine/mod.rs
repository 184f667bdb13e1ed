//! The simulation engine: state, neighbour search, force kernel, integrators, minimiser
//! and the energy ledger. Everything here is generic over the dimension D.

pub mod angles;
mod cells;
mod contacts;
mod crew;
pub mod domain;
pub mod fire;
pub mod hessian;
mod kernel;
mod ledger;
mod network;
pub mod newton;
pub mod par;
mod relax;
mod simd;
mod sleep;
mod state;
mod system;
mod timestep;
pub mod verlet;
mod workspace;

pub use cells::{Boundary, CellList};
pub use contacts::ContactList;
pub use contacts::ContactState;
pub use domain::{Domain, HaloStats};
pub use fire::{FireParams, FireReport, Relax};
pub use kernel::simd_avx2_available;
pub use ledger::EnergyLedger;
pub use network::{Bond, BondEntry, BondNetwork, BreakEvent, FailureMode, pairs_within};
pub use newton::{Newton, NewtonParams, NewtonReport};
pub use sleep::{Sleep, SleepState};
pub use state::SystemState;
pub use system::AxisLock;
pub use system::{DEFAULT_DT_FACTOR, DEFAULT_SKIN_R0, Interactions, StageTimes, System};

impl<const D: usize> Relax<D> for System<D> {
    /// Forces without breaking: a relaxation never breaks bonds (the caller breaks at the
    /// relaxed state), so it does not count failures either: the kernel without failure
    /// checks gives the same forces, bit for bit, for less work.
    fn relax_forces(&mut self) {
        let failure = std::mem::replace(&mut self.interactions.failure, false);
        self.compute_forces(false);
        self.interactions.failure = failure;
        if let Some(l) = &self.axis_lock {
            l.mask(0, &mut self.f);
        }
    }

    /// The forces with FIRE's power and largest force computed in the same pass (failure
    /// checks off, as in [`Relax::relax_forces`]).
    fn relax_forces_fire(&mut self, _scratch: &mut Vec<[f64; 3]>) -> [f64; 2] {
        let failure = std::mem::replace(&mut self.interactions.failure, false);
        let stats = self.compute_forces_fire();
        self.interactions.failure = failure;
        stats
    }

    fn relax_state(
        &mut self,
    ) -> (
        &mut [crate::dim::Vector<D>],
        &mut [crate::dim::Vector<D>],
        &[crate::dim::Vector<D>],
        &[f64],
    ) {
        (&mut self.x, &mut self.v, &self.f, &self.inv_mass)
    }
}

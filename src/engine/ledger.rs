//! The energy ledger: where the energy of a run is, so that "energy is conserved" can be
//! checked even though breaking bonds removes spring energy at once.

use serde::{Deserialize, Serialize};

/// Energies of a system (J). `total()` is conserved by an isolated run: kinetic plus
/// potential plus what breaking dissipated, minus the work done on the system from outside.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EnergyLedger {
    /// Kinetic energy Σ ½mv² (J).
    pub kinetic: f64,
    /// Spring energy of intact bonds, Eq. 2 (J).
    pub spring: f64,
    /// Repulsion energy, Eq. 1 (J).
    pub repulsion: f64,
    /// Spring energy removed by broken bonds (J), accumulated.
    pub dissipated: f64,
    /// Energy removed by damping (FIRE, viscous damping) (J), accumulated.
    pub damped: f64,
    /// Work done on the system by prescribed motions and external forces (J), accumulated.
    pub external_work: f64,
}

impl EnergyLedger {
    /// Potential energy, spring plus repulsion (J).
    pub fn potential(&self) -> f64 {
        self.spring + self.repulsion
    }

    /// kinetic + potential + dissipated + damped − external work (J): constant in time.
    pub fn total(&self) -> f64 {
        self.kinetic + self.potential() + self.dissipated + self.damped - self.external_work
    }
}

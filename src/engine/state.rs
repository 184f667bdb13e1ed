//! A system's evolving state as plain data, for checkpoints: what a time loop changes
//! (positions, velocities, the forces the next kick uses, broken bonds, the contact
//! list, sleeping chunks, the ledger and the clock), with the bonds and their reference
//! lengths to check the state against the system it is put back into. What the state
//! does not hold (masses, radii, the bonds' CSR rows, the model) comes from the system
//! assembled again from the same inputs; the bonds' check refuses one that differs.
//!
//! Put back into the same assembly, the state continues bit for bit as the run it was
//! taken from: the kernel's scratch ([`super::workspace`]) and the cell list are remade
//! from it at the next evaluation.

use super::contacts::ContactState;
use super::ledger::EnergyLedger;
use super::network::{Bond, BreakEvent};
use super::sleep::SleepState;
use super::system::System;
use crate::dim::Vector;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The evolving state of a [`System`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SystemState {
    /// Dimension.
    pub dim: usize,
    /// Positions (m), D values per particle.
    pub x: Vec<f64>,
    /// Velocities (m/s), D values per particle.
    pub v: Vec<f64>,
    /// Forces of the last evaluation (N), D values per particle.
    pub f: Vec<f64>,
    /// Simulation time (s).
    pub time: f64,
    /// The energy ledger.
    pub ledger: EnergyLedger,
    /// The bonds with their reference lengths d0 (m), as the system had them.
    pub bonds: Vec<Bond>,
    /// The broken bonds, ascending.
    pub broken: Vec<u32>,
    /// The contact list.
    pub contacts: ContactState,
    /// Sleeping chunks (None: every chunk is computed).
    pub sleep: Option<SleepState>,
    /// The break log.
    pub break_log: Vec<BreakEvent>,
    /// Whether the energies of the last evaluation are current.
    pub energies_current: bool,
    /// Wall time per stage so far (s): neighbour, force, breaking, integrate.
    pub stage_seconds: [f64; 4],
}

fn flat<const D: usize>(v: &[Vector<D>]) -> Vec<f64> {
    v.iter().flat_map(|p| p.iter().copied()).collect()
}

fn unflat<const D: usize>(dst: &mut [Vector<D>], src: &[f64]) {
    for (p, c) in dst.iter_mut().zip(src.chunks_exact(D)) {
        *p = Vector::<D>::from_fn(|k, _| c[k]);
    }
}

impl<const D: usize> System<D> {
    /// The system's evolving state.
    pub fn state(&self) -> SystemState {
        let t = &self.times;
        SystemState {
            dim: D,
            x: flat(&self.x),
            v: flat(&self.v),
            f: flat(&self.f),
            time: self.time,
            ledger: self.ledger,
            bonds: self.network.bonds.clone(),
            broken: (0..self.network.bonds.len())
                .filter(|&b| !self.network.bond_intact(b))
                .map(|b| b as u32)
                .collect(),
            contacts: self.contacts.state(),
            sleep: self.sleep.as_ref().map(|s| s.state()),
            break_log: self.break_log.clone(),
            energies_current: self.energies_current,
            stage_seconds: [t.neighbour, t.force, t.breaking, t.integrate].map(|d| d.as_secs_f64()),
        }
    }

    /// Puts back a state of [`System::state`] taken from a system assembled from the
    /// same inputs. An error names what does not fit (then the system is unchanged):
    /// another dimension or particle count, other bonds or reference lengths, invalid
    /// lists.
    pub fn restore(&mut self, s: &SystemState) -> Result<(), String> {
        let n = self.len();
        if s.dim != D {
            return Err(format!("dim: {} in the checkpoint, {D} here", s.dim));
        }
        for (name, v) in [("x", &s.x), ("v", &s.v), ("f", &s.f)] {
            if v.len() != n * D {
                return Err(format!(
                    "{name}: {} values in the checkpoint, {} for {n} particles in {D}D",
                    v.len(),
                    n * D
                ));
            }
        }
        let net = &self.network;
        if s.bonds.len() != net.bonds.len() {
            return Err(format!(
                "bonds: {} in the checkpoint, {} in the packing assembled for it",
                s.bonds.len(),
                net.bonds.len()
            ));
        }
        if let Some(b) = (0..s.bonds.len()).find(|&b| {
            let (a, c) = (s.bonds[b], net.bonds[b]);
            a.i != c.i || a.j != c.j || a.d0.to_bits() != c.d0.to_bits()
        }) {
            let (a, c) = (s.bonds[b], net.bonds[b]);
            return Err(format!(
                "bonds: bond {b} is ({}, {}) with d0 = {:e} m in the checkpoint, ({}, {}) with d0 = {:e} m in the packing assembled for it",
                a.i, a.j, a.d0, c.i, c.j, c.d0
            ));
        }
        if s.broken.windows(2).any(|w| w[0] >= w[1])
            || s.broken
                .last()
                .is_some_and(|&b| b as usize >= net.bonds.len())
        {
            return Err("broken: not an ascending list of bonds".into());
        }
        if s.x.iter().chain(&s.v).chain(&s.f).any(|c| !c.is_finite()) {
            return Err("x, v, f: a value is not finite".into());
        }
        match (&self.sleep, &s.sleep) {
            (Some(_), None) | (None, Some(_)) => {
                return Err("sleep: the checkpoint and the scene disagree on skip_at_rest".into());
            }
            _ => {}
        }
        // Checked; now put it back.
        let mut contacts = self.contacts.clone();
        contacts.restore(&s.contacts, n)?;
        if let (Some(sl), Some(st)) = (&mut self.sleep, &s.sleep) {
            let mut sl2 = sl.clone();
            sl2.restore(st)?;
            *sl = sl2;
        }
        self.contacts = contacts;
        unflat(&mut self.x, &s.x);
        unflat(&mut self.v, &s.v);
        unflat(&mut self.f, &s.f);
        self.time = s.time;
        self.ledger = s.ledger;
        let net = &mut self.network;
        for b in 0..net.bonds.len() {
            net.bspring[b] = 1.0;
        }
        net.n_broken = 0;
        for &b in &s.broken {
            net.break_bond(b as usize);
        }
        self.break_log.clone_from(&s.break_log);
        self.energies_current = s.energies_current;
        let [a, b, c, d] = s.stage_seconds.map(|x| Duration::from_secs_f64(x.max(0.0)));
        self.times.neighbour = a;
        self.times.force = b;
        self.times.breaking = c;
        self.times.integrate = d;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::dim::Vector;
    use crate::engine::verlet::{drift, half_kick};
    use crate::engine::{BondNetwork, System};
    use crate::model::ModelParams;

    fn lattice() -> System<2> {
        let r0 = 1e-3;
        let mut x = Vec::new();
        for i in 0..12 {
            for j in 0..12 {
                let sh = if j % 2 == 1 { 0.5 } else { 0.0 };
                x.push(Vector::<2>::new(
                    (i as f64 + sh) * 1.8 * r0,
                    j as f64 * 1.8 * r0 * 0.866,
                ));
            }
        }
        let params = ModelParams {
            alpha: 1e8,
            beta: 1e9,
            gamma: 0.9,
            r0,
            options: Default::default(),
        };
        let net = BondNetwork::from_positions(&x, 2.0 * r0);
        let n = x.len();
        let mut sys = System::new(x, vec![1e-6; n], net, params);
        sys.evaluate(true);
        for (i, v) in sys.v.iter_mut().enumerate() {
            *v = Vector::<2>::new(((i * 7) % 5) as f64 - 2.0, ((i * 3) % 7) as f64 - 3.0) * 150.0;
        }
        sys
    }

    fn step(sys: &mut System<2>, dt: f64) {
        half_kick(sys, dt);
        drift(sys, dt, None);
        sys.evaluate(true);
        half_kick(sys, dt);
        sys.time += dt;
    }

    #[test]
    fn a_restored_state_continues_bit_for_bit() {
        let dt = 2e-9;
        let mut a = lattice();
        for _ in 0..500 {
            step(&mut a, dt);
        }
        assert!(a.network.n_broken > 0, "the test should break bonds");
        let saved = a.state();
        let mut b = lattice();
        b.restore(&saved).unwrap();
        for _ in 0..500 {
            step(&mut a, dt);
            step(&mut b, dt);
        }
        assert_eq!(a.network.n_broken, b.network.n_broken);
        for (p, q) in a.x.iter().zip(&b.x) {
            assert_eq!(p.map(f64::to_bits), q.map(f64::to_bits));
        }
        assert_eq!(a.ledger, b.ledger);
        assert_eq!(a.contacts.builds(), b.contacts.builds());
    }

    #[test]
    fn a_state_of_other_bonds_is_refused() {
        let a = lattice();
        let mut s = a.state();
        s.bonds[3].d0 *= 1.0 + 1e-15;
        let mut b = lattice();
        let e = b.restore(&s).unwrap_err();
        assert!(e.contains("bond 3"), "{e}");
        let mut s = a.state();
        s.x.pop();
        assert!(b.restore(&s).unwrap_err().starts_with("x:"));
    }
}

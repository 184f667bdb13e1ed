//! The simulated state and its force evaluation, shared by 2D and 3D. The kernel's two
//! stages are in [`super::kernel`], their scratch buffers in [`super::workspace`] and
//! sleeping chunks in [`super::sleep`].
//!
//! Pipeline of one force evaluation (named stages, as in LAMMPS or rapier):
//! neighbour update → force gather (springs, repulsion, failure flags) → break pass.
//! The gather writes only each particle's own force slot, in a fixed order, so forces are
//! bitwise identical for any thread count; energies are summed per fixed-size chunk and
//! combined in chunk order.

use super::angles::AngleList;
use super::contacts::ContactList;
use super::fire::fire_chunk_stats;
use super::kernel::{bond_forces_any, gather_any, simd_avx2_available};
use super::ledger::EnergyLedger;
use super::network::BondNetwork;
use super::network::{BreakEvent, FailureMode};
use super::par::{CHUNK, MIN_TASK, SharedMut, chunk_range, chunked_sum, n_chunks};
use super::sleep::Sleep;
use super::workspace::Workspace;
use crate::dim::Vector;
use crate::model::{ModelParams, PairKernel};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// The hook between the kernel's two stages ([`System::compute_forces_with`]): it gets
/// the bond forces (D arrays of the given stride) and the per-particle failure counts.
pub(super) type BetweenStages<'a> = dyn FnMut((&mut [f64], usize), &[u32]) + 'a;

/// Which interactions a simulation computes. A scene enables only what it declares;
/// a disabled interaction costs nothing in the kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Interactions {
    /// Springs of Eq. 2 on intact bonds.
    pub cohesion: bool,
    /// Repulsion of Eq. 1 on ever-bonded pairs and on new contacts.
    pub repulsion: bool,
    /// Bond failure, Eqs. 3-4.
    pub failure: bool,
}

impl Default for Interactions {
    fn default() -> Self {
        Interactions {
            cohesion: true,
            repulsion: true,
            failure: true,
        }
    }
}

/// Wall-clock time spent per stage (for the timing breakdown every run prints).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StageTimes {
    /// Neighbour-list checks and rebuilds.
    pub neighbour: Duration,
    /// Force gather.
    pub force: Duration,
    /// Bond breaking pass.
    pub breaking: Duration,
    /// Integration (kicks and drifts) and everything else done by integrators.
    pub integrate: Duration,
}

/// The state of a particle system: positions, velocities, forces, masses, bonds and
/// contacts; the force kernel's scratch is its [`Workspace`].
#[derive(Clone, Debug)]
pub struct System<const D: usize> {
    /// Positions (m).
    pub x: Vec<Vector<D>>,
    /// Velocities (m/s).
    pub v: Vec<Vector<D>>,
    /// Forces of the last evaluation (N).
    pub f: Vec<Vector<D>>,
    /// Masses (kg).
    pub mass: Vec<f64>,
    /// Inverse masses (1/kg); 0 for particles whose motion is prescribed (platens).
    pub inv_mass: Vec<f64>,
    /// The bond network.
    pub network: BondNetwork,
    /// Never-bonded contacts.
    pub contacts: ContactList<D>,
    /// Model parameters.
    pub params: ModelParams,
    /// Which interactions are computed.
    pub interactions: Interactions,
    /// The energy ledger.
    pub ledger: EnergyLedger,
    /// Simulation time (s).
    pub time: f64,
    /// Broken bonds, in the order they broke (only when `log_breaks` is set).
    pub break_log: Vec<BreakEvent>,
    /// Whether to record every broken bond in `break_log`.
    pub log_breaks: bool,
    /// Time per stage.
    pub times: StageTimes,
    /// Chunks at rest whose forces are not computed (None: every chunk is computed).
    /// See [`System::enable_sleep`].
    pub sleep: Option<Sleep>,
    /// Particles held on one coordinate during relaxations (frictionless platens); None:
    /// no particle is held. See [`AxisLock`].
    pub axis_lock: Option<AxisLock>,
    pub(super) kernel: PairKernel,
    /// The bond-angle springs (empty unless the model option `angle_stiffness` is set).
    pub angles: AngleList,
    /// The stop request the drivers poll (quasi-static increments, impact steps): see
    /// [`crate::stop`]. A new system's is never set.
    pub stop: crate::stop::StopFlag,
    /// The force kernel's scratch buffers, reused across evaluations.
    pub(super) ws: Workspace,
    /// The chunks this process computes under a domain decomposition
    /// ([`super::domain`]); None: every chunk.
    pub(super) own: Option<std::ops::Range<usize>>,
    /// Bonds broken in this process's chunks since the last gather of a domain
    /// decomposition (empty otherwise).
    pub(super) pending: Vec<super::domain::PendingBreak>,
    fire_stats: bool,
    pub(super) energies_current: bool,
    pub(super) avx2: bool,
}

/// Particles whose coordinate along `axis` a relaxation ([`System::relax`]) holds fixed
/// while they move freely across it: a frictionless platen. FIRE sees their force
/// component along `axis` as zero; [`System::compute_forces`] still gives the full force,
/// so the platen's reaction can be read after a relaxation.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisLock {
    /// The held axis (0-based).
    pub axis: usize,
    /// Per particle: held (true) or free.
    pub held: Vec<bool>,
}

impl AxisLock {
    /// Zeroes the held component of the forces `fs` of the particles from `start` on.
    #[inline]
    pub(super) fn mask<const D: usize>(&self, start: usize, fs: &mut [Vector<D>]) {
        for (f, &h) in fs.iter_mut().zip(&self.held[start..]) {
            if h {
                f[self.axis] = 0.0;
            }
        }
    }
}

/// Skin of the contact list, in units of R0.
pub const DEFAULT_SKIN_R0: f64 = 0.3;

/// Default time-step factor c of [`System::default_dt`].
pub const DEFAULT_DT_FACTOR: f64 = 0.03;

impl<const D: usize> System<D> {
    /// A system of particles at `x` (m) with masses `mass` (kg), bonded by `network`,
    /// at rest.
    pub fn new(
        x: Vec<Vector<D>>,
        mass: Vec<f64>,
        network: BondNetwork,
        params: ModelParams,
    ) -> Self {
        let n = x.len();
        assert_eq!(mass.len(), n);
        assert_eq!(network.n_particles(), n);
        let inv_mass = mass
            .iter()
            .map(|&m| if m > 0.0 { 1.0 / m } else { 0.0 })
            .collect();
        let r0 = params.r0;
        let contact_cutoff = 2.0 * network.max_radius().max(r0);
        let mut network = network;
        network.set_tension_cut(&params);
        let angles = if params.options.angle_stiffness > 0.0 {
            AngleList::build(&x, &network)
        } else {
            AngleList::default()
        };
        System {
            ws: Workspace::new(n, 2 * D * angles.len()),
            angles,
            v: vec![Vector::<D>::zeros(); n],
            f: vec![Vector::<D>::zeros(); n],
            x,
            mass,
            inv_mass,
            network,
            contacts: ContactList::new(contact_cutoff, DEFAULT_SKIN_R0 * r0),
            kernel: params.kernel(),
            params,
            interactions: Interactions::default(),
            ledger: EnergyLedger::default(),
            time: 0.0,
            break_log: Vec::new(),
            log_breaks: false,
            times: StageTimes::default(),
            sleep: None,
            axis_lock: None,
            stop: crate::stop::StopFlag::new(),
            own: None,
            pending: Vec::new(),
            fire_stats: false,
            energies_current: false,
            avx2: simd_avx2_available(),
        }
    }

    /// The particles this process computes: all, or a domain's (whole chunks).
    pub fn own_particles(&self) -> std::ops::Range<usize> {
        let n = self.x.len();
        match &self.own {
            None => 0..n,
            Some(c) => (c.start * CHUNK).min(n)..(c.end * CHUNK).min(n),
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the system has no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Changes the model parameters (α, β, γ; R0 must stay the same).
    pub fn set_params(&mut self, params: ModelParams) {
        assert_eq!(params.r0, self.params.r0, "R0 is fixed by the packing");
        if params.options.tension != self.params.options.tension {
            self.network.set_tension_cut(&params);
        }
        // Angle springs switched on take the current angles as their rest angles.
        if params.options.angle_stiffness > 0.0 && self.angles.is_empty() {
            self.angles = AngleList::build(&self.x, &self.network);
        } else if params.options.angle_stiffness == 0.0 {
            self.angles = AngleList::default();
        }
        self.ws.angle_force.resize(2 * D * self.angles.len(), 0.0);
        self.params = params;
        self.kernel = params.kernel();
    }

    /// Chooses the force kernel's lanes: AVX2 where `on` and the CPU has it (see
    /// [`simd_avx2_available`]), else the two-lane SSE2 (portable) path. Returns whether
    /// AVX2 is used. The paths agree to round-off (tests/kernel.rs).
    pub fn set_avx2(&mut self, on: bool) -> bool {
        self.avx2 = on && simd_avx2_available();
        self.avx2
    }

    /// The precomputed kernel constants.
    pub fn kernel(&self) -> &PairKernel {
        &self.kernel
    }

    /// Updates the contact list when needed (only when repulsion is enabled).
    pub fn update_neighbours(&mut self) {
        if self.interactions.repulsion {
            let t = Instant::now();
            self.contacts.update(&self.x, &self.network);
            self.times.neighbour += t.elapsed();
        }
    }

    /// Evaluates forces into `f` at the current positions and, when `energy` is set,
    /// stores the spring and repulsion energies in the ledger. Bonds meeting a failure
    /// criterion are only counted here; [`System::apply_breaks`] breaks them.
    /// Returns the number of bonds flagged for breaking.
    pub fn compute_forces(&mut self, energy: bool) -> usize {
        self.update_neighbours();
        self.compute_forces_with(energy, &mut |_, _| {})
    }

    /// The force evaluation of [`System::compute_forces`] without the neighbour update,
    /// calling `between` with the bond forces (D arrays of the given stride) and the
    /// per-particle failure counts after stage 1, before the gather (a domain
    /// decomposition exchanges the bonds that cross its faces there).
    pub(super) fn compute_forces_with(
        &mut self,
        energy: bool,
        between: &mut BetweenStages<'_>,
    ) -> usize {
        let t = Instant::now();
        let it = self.interactions;
        let flagged = match (it.cohesion, it.repulsion, it.failure && it.cohesion, energy) {
            (true, true, true, false) => self.gather::<true, true, true, false>(between),
            (true, true, true, true) => self.gather::<true, true, true, true>(between),
            (true, true, false, false) => self.gather::<true, true, false, false>(between),
            (true, true, false, true) => self.gather::<true, true, false, true>(between),
            (true, false, true, false) => self.gather::<true, false, true, false>(between),
            (true, false, true, true) => self.gather::<true, false, true, true>(between),
            (true, false, false, false) => self.gather::<true, false, false, false>(between),
            (true, false, false, true) => self.gather::<true, false, false, true>(between),
            (false, true, _, false) => self.gather::<false, true, false, false>(between),
            (false, true, _, true) => self.gather::<false, true, false, true>(between),
            (false, false, _, e) => {
                let r = self.own_particles();
                self.f[r].iter_mut().for_each(|f| *f = Vector::<D>::zeros());
                if e {
                    self.ledger.spring = 0.0;
                    self.ledger.repulsion = 0.0;
                }
                0
            }
        };
        self.energies_current = energy;
        self.times.force += t.elapsed();
        flagged
    }

    fn gather<const COH: bool, const REP: bool, const FAIL: bool, const EN: bool>(
        &mut self,
        between: &mut BetweenStages<'_>,
    ) -> usize {
        let n = self.x.len();
        let nb = self.network.bonds.len();
        let x = &self.x;
        let net = &self.network;
        let con = &self.contacts;
        let sleep = self.sleep.as_ref();
        let own = self.own.clone().unwrap_or(0..usize::MAX);
        let k = self.kernel;
        let avx2 = self.avx2;
        // The SIMD block loads read up to 4 bonds past a chunk's last bond: the per-bond
        // arrays must carry their padding (checked once here; the loads are unchecked).
        let padded = nb + super::network::BOND_PADDING;
        assert!(
            net.bi.len() >= padded
                && net.bj.len() >= padded
                && net.bd0.len() >= padded
                && net.bspring.len() >= padded
                && net.bcut2.len() >= padded,
            "bond arrays lost their padding"
        );
        let nc = n_chunks(n);
        self.ws.partials.resize(nc, [0.0; 2]);
        let stride = padded;
        self.ws.bond_force.resize(D * stride, 0.0);
        self.ws.partials2.resize(nc, 0.0);
        // Stage 1: every bond once, four (or two) at a time; a chunk of particles owns the
        // bonds whose first particle it holds (a contiguous range, as bonds are sorted),
        // and the angles centred on its particles.
        let fb = (SharedMut(self.ws.bond_force.as_mut_ptr()), stride);
        let angles = &self.angles;
        let fa = SharedMut(self.ws.angle_force.as_mut_ptr());
        let k_angle = k.k_angle;
        let flagged: u64 = self
            .ws
            .n_fail
            .par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .zip(self.ws.partials[..nc].par_iter_mut().with_min_len(MIN_TASK))
            .enumerate()
            .map(|(c, (nf, part))| {
                if !own.contains(&c) || sleep.is_some_and(|s| !s.bonds[c]) {
                    *part = [0.0; 2];
                    return 0;
                }
                // SAFETY: each chunk writes only the forces of the bonds it owns.
                let (mut e, flagged) = unsafe {
                    bond_forces_any::<D, COH, REP, FAIL, EN>(
                        avx2,
                        chunk_range(c, n),
                        x,
                        net,
                        &k,
                        fb,
                        nf,
                    )
                };
                if COH && !angles.is_empty() {
                    let r = chunk_range(c, n);
                    let br = angles.buf_range::<D>(r.clone());
                    // SAFETY: each chunk writes only the forces of the angles it owns.
                    let buf =
                        unsafe { std::slice::from_raw_parts_mut(fa.get().add(br.start), br.len()) };
                    e[0] += angles.forces_chunk(r, x, net, k_angle, buf, avx2);
                }
                *part = e;
                flagged
            })
            .sum();
        between((&mut self.ws.bond_force[..], stride), &self.ws.n_fail);
        // Stage 2: every particle sums its bonds' forces (with the sign of its side) and
        // its contacts, in a fixed order.
        let fbr = (&self.ws.bond_force[..], stride);
        let angle_buf = &self.ws.angle_force[..];
        // Every code names an existing bond, and the code array carries its padding; a
        // network without bonds has nothing to gather (its padding codes name bond 0).
        assert!(net.code.len() >= net.row_start[n] as usize + super::network::BOND_PADDING);
        let fire_stats = self.fire_stats;
        self.ws.fire_partials.resize(nc, [0.0; 2]);
        let (v, im) = (&self.v[..], &self.inv_mass[..]);
        let lock = self.axis_lock.as_ref().filter(|_| fire_stats);
        self.f
            .par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .zip(
                self.ws.partials2[..nc]
                    .par_iter_mut()
                    .with_min_len(MIN_TASK),
            )
            .zip(
                self.ws.fire_partials[..nc]
                    .par_iter_mut()
                    .with_min_len(MIN_TASK),
            )
            .enumerate()
            .for_each(|(c, ((fs, part), fire))| {
                let range = chunk_range(c, n);
                if !own.contains(&c) {
                    *part = 0.0;
                    return;
                }
                if sleep.is_some_and(|s| !s.awake[c]) {
                    *part = 0.0;
                } else {
                    *part = gather_any::<D, REP, EN>(avx2, range.clone(), x, net, con, fbr, &k, fs);
                    if COH && !angles.is_empty() {
                        angles.gather_chunk(range.clone(), angle_buf, fs);
                    }
                }
                if let Some(l) = lock {
                    l.mask(range.start, fs);
                }
                if fire_stats {
                    // While the chunk's forces are in cache: FIRE's power and largest force.
                    *fire = fire_chunk_stats(fs, &v[range.clone()], &im[range]);
                }
            });
        let contact_energy: f64 = self.ws.partials2[..nc].iter().sum();
        if EN {
            let mut s = 0.0;
            let mut r = 0.0;
            for p in &self.ws.partials[..nc] {
                s += p[0];
                r += p[1];
            }
            self.ledger.spring = s;
            self.ledger.repulsion = r + contact_energy;
        }
        flagged as usize
    }

    /// [`System::compute_forces`] without energies for a FIRE iteration: also returns the
    /// power Σ F·v (W) and the largest force (N) over the mobile particles (1/m > 0),
    /// computed per chunk while its forces are in cache. The same numbers, bit for bit,
    /// as a separate pass over the forces.
    pub fn compute_forces_fire(&mut self) -> [f64; 2] {
        self.fire_stats = true;
        self.compute_forces(false);
        self.fire_stats = false;
        let nc = n_chunks(self.x.len());
        self.ws.fire_partials[..nc]
            .iter()
            .fold([0.0, 0.0], |[p, m], c| [p + c[0], m.max(c[1])])
    }

    /// The bonds' part of the virial Σ (F·r̂)·r̂_a·r_a = Σ c·r_a² over the bonds whose
    /// midpoint satisfies `inside` (N·m), with c = V'(d)/d of the bond (spring while
    /// intact, plus repulsion inside d0) and r_a the separation along `axis`: divided by
    /// a volume it is the mean axial stress σ_aa there (Pa, tension positive).
    pub fn bond_virial(&self, axis: usize, inside: impl Fn(&Vector<D>) -> bool) -> f64 {
        let k = &self.kernel;
        let net = &self.network;
        (0..net.bonds.len())
            .map(|b| {
                let (i, j) = (net.bi[b] as usize, net.bj[b] as usize);
                if !inside(&((self.x[i] + self.x[j]) * 0.5)) {
                    return 0.0;
                }
                let r = self.x[j] - self.x[i];
                let r2 = r.norm_squared();
                let d0 = net.bd0[b];
                let mut c = k.repulsion_coef(d0 * d0 * k.onset_sq, r2);
                if net.bspring[b] != 0.0 {
                    c += k.spring_coef(d0, 1.0 / r2.sqrt());
                }
                c * r[axis] * r[axis]
            })
            .sum()
    }

    /// Breaks every bond flagged by the last [`System::compute_forces`], in particle
    /// order. The spring energy of each broken bond moves to the ledger's `dissipated`
    /// term, and its spring force is removed from `f`, so that `f` is the force of the
    /// potential after breaking. Returns the number of bonds broken.
    pub fn apply_breaks(&mut self, flagged: usize) -> usize {
        if flagged == 0 {
            return 0;
        }
        let t = Instant::now();
        let mut broken = 0;
        for i in self.own_particles() {
            if self.ws.n_fail[i] == 0 {
                continue;
            }
            self.ws.n_fail[i] = 0;
            for b in self.network.owned_bonds(i) {
                broken += usize::from(self.try_break(b, true));
            }
        }
        self.times.breaking += t.elapsed();
        broken
    }

    /// Breaks bond `b` if it is intact and meets a failure criterion: its spring force
    /// leaves `f`, its energy (and its angles') is dissipated. `owner`: this process
    /// accounts for the break (ledger and log; under a domain decomposition the pending
    /// list of the next gather), else it only applies it to its copy. Returns whether
    /// the bond broke.
    pub(super) fn try_break(&mut self, b: usize, owner: bool) -> bool {
        if self.network.bspring[b] == 0.0 {
            return false;
        }
        let k = self.kernel;
        let i = self.network.bi[b] as usize;
        let j = self.network.bj[b] as usize;
        let d0 = self.network.bd0[b];
        let d = self.x[j] - self.x[i];
        let r2 = d.norm_squared();
        let cut2 = self.network.bcut2[b];
        if !k.fails(d0 * d0, r2, cut2) {
            return false;
        }
        let r = r2.sqrt();
        let coef = k.spring_coef(d0, 1.0 / r);
        let energy = k.spring_energy(d0, r);
        self.f[i] -= d * coef;
        self.f[j] += d * coef;
        let local = self.own.is_none();
        if local {
            if self.energies_current {
                self.ledger.spring -= energy;
            }
            self.ledger.dissipated += energy;
        }
        // The bond's angles (with their other bond still intact) go with it.
        for &a in self.angles.of_bond(b) {
            let a = a as usize;
            let (e, fj, fk) = self.angles.eval(a, &self.x, &self.network, k.k_angle);
            let c = self.angles.centre[a] as usize;
            let [aj, ak] = self.angles.ends[a];
            self.f[aj as usize] -= fj;
            self.f[ak as usize] -= fk;
            self.f[c] += fj + fk;
            if self.energies_current {
                self.ledger.spring -= e;
            }
            self.ledger.dissipated += e;
        }
        self.network.break_bond(b);
        let mode = if r2 > cut2 {
            FailureMode::Tension
        } else {
            FailureMode::Compression
        };
        if !local {
            if owner {
                self.pending.push(super::domain::PendingBreak {
                    bond: b as u32,
                    time: self.time,
                    energy,
                    mode,
                });
            }
        } else if self.log_breaks {
            self.break_log.push(BreakEvent {
                bond: b as u32,
                time: self.time,
                mode,
            });
        }
        true
    }

    /// Forces, then breaks: one complete force evaluation of the model. Returns the
    /// number of bonds broken.
    pub fn evaluate(&mut self, energy: bool) -> usize {
        let flagged = self.compute_forces(energy);
        self.break_flagged(flagged)
    }

    /// The breaking half of [`System::evaluate`]: breaks the bonds the last
    /// [`System::compute_forces`] flagged (`flagged`: its return value), when failure is
    /// on, and takes their forces out of `f`. A time integrator calls it after the
    /// second half-kick of the step, so that a bond that breaks at the step's end still
    /// pushes through that half-kick ([`super::verlet::step`]). Returns the number of
    /// bonds broken.
    pub fn break_flagged(&mut self, flagged: usize) -> usize {
        if self.interactions.failure {
            self.apply_breaks(flagged)
        } else {
            0
        }
    }

    /// Kinetic energy Σ ½ m v² (J), summed deterministically.
    pub fn kinetic_energy(&mut self) -> f64 {
        let (v, m) = (&self.v, &self.mass);
        chunked_sum::<2>(self.x.len(), &mut self.ws.partials, |r| {
            [r.map(|i| 0.5 * m[i] * v[i].norm_squared()).sum(), 0.0]
        })[0]
    }

    /// Total momentum Σ m v (kg·m/s).
    pub fn momentum(&self) -> Vector<D> {
        let mut p = Vector::<D>::zeros();
        for (v, m) in self.v.iter().zip(&self.mass) {
            p += v * *m;
        }
        p
    }

    /// Recomputes the energies of the ledger (kinetic, spring, repulsion) at the current
    /// state without breaking anything. Forces are recomputed as a side effect.
    pub fn refresh_energies(&mut self) {
        self.compute_forces(true);
        self.ledger.kinetic = self.kinetic_energy();
    }

    /// Largest force magnitude on a mobile particle (N).
    pub fn max_force(&self) -> f64 {
        let (f, im) = (&self.f, &self.inv_mass);
        super::par::par_max(
            self.x.len(),
            |i| if im[i] > 0.0 { f[i].norm() } else { 0.0 },
        )
    }
}

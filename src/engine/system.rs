//! The simulated state and the force kernel shared by 2D and 3D.
//!
//! Pipeline of one force evaluation (named stages, as in LAMMPS or rapier):
//! neighbour update → force gather (springs, repulsion, failure flags) → break pass.
//! The gather writes only each particle's own force slot, in a fixed order, so forces are
//! bitwise identical for any thread count; energies are summed per fixed-size chunk and
//! combined in chunk order.

use super::angles::AngleList;
use super::contacts::ContactList;
use super::ledger::EnergyLedger;
use super::network::BondNetwork;
use super::network::{BreakEvent, FailureMode};
use super::par::{CHUNK, MIN_TASK, SharedMut, chunk_range, chunked_sum, n_chunks};
use super::simd::{F2, Lanes};
use crate::dim::Vector;
use crate::model::{ModelParams, PairKernel};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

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
/// contacts, plus the reusable scratch buffers of the force kernel.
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
    /// End forces of every angle from the last evaluation (N): 2·D values per angle.
    pub(super) angle_force: Vec<f64>,
    /// Force on the first particle of each bond from the last evaluation (N), one array
    /// per axis (axis c at `c·stride ..`, stride = bonds + padding).
    pub(super) bond_force: Vec<f64>,
    pub(super) n_fail: Vec<u32>,
    partials: Vec<[f64; 2]>,
    partials2: Vec<f64>,
    /// Per chunk: the power F·v and the largest force on a mobile particle of the last
    /// evaluation, when `fire_stats` asked for them.
    fire_partials: Vec<[f64; 2]>,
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

/// Which chunks (of [`CHUNK`] particles) are awake. A chunk sleeps while all its
/// particles are at rest at their initial, force-free positions, and so do all the
/// particles its bonds reach: its forces are then zero (to round-off) and are not
/// computed. Chunks wake, and stay awake, when a moving particle reaches one of their
/// particles through a bond or a contact ([`System::wake_reached`]).
#[derive(Clone, Debug)]
pub struct Sleep {
    /// Chunk awake: its particles' forces are gathered.
    pub awake: Vec<bool>,
    /// Chunk computes its bonds (stage 1): awake, or owning a bond into an awake chunk.
    pub bonds: Vec<bool>,
    /// For each chunk, the chunks that own bonds into it.
    owners: Vec<Vec<u32>>,
    /// Awake chunks, in the order they woke.
    pub woken: Vec<u32>,
    /// Awake chunks whose every bond and contact partner is awake: no need to scan them
    /// until the contact list is rebuilt.
    interior: Vec<bool>,
    /// Contact-list builds when `interior` was last valid.
    builds_seen: u64,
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
        let angle_force = vec![0.0; 2 * D * angles.len()];
        System {
            angles,
            angle_force,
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
            bond_force: Vec::new(),
            n_fail: vec![0; n],
            partials2: Vec::new(),
            fire_partials: Vec::new(),
            fire_stats: false,
            partials: Vec::new(),
            energies_current: false,
            avx2: simd_avx2_available(),
        }
    }

    /// Lets chunks at rest sleep: only the chunks holding a moving particle start awake.
    /// Exact (to round-off) for a force-free state at rest, which is what a packing is.
    /// With bond-angle springs every chunk stays awake (an angle reaches two bonds away).
    pub fn enable_sleep(&mut self) {
        if !self.angles.is_empty() {
            return;
        }
        let n = self.x.len();
        let nc = n_chunks(n);
        let mut owners: Vec<Vec<u32>> = vec![Vec::new(); nc];
        for (b, bond) in self.network.bonds.iter().enumerate() {
            let _ = b;
            let (ci, cj) = (bond.i as usize / CHUNK, bond.j as usize / CHUNK);
            if ci != cj && owners[cj].last() != Some(&(ci as u32)) {
                owners[cj].push(ci as u32);
            }
        }
        for o in &mut owners {
            o.sort_unstable();
            o.dedup();
        }
        self.sleep = Some(Sleep {
            awake: vec![false; nc],
            bonds: vec![false; nc],
            owners,
            woken: Vec::new(),
            interior: vec![false; nc],
            builds_seen: self.contacts.builds(),
        });
        for i in 0..n {
            if self.v[i] != Vector::<D>::zeros() {
                self.wake_chunk(i / CHUNK);
            }
        }
        // A sleeping chunk is exactly at rest: clear the round-off forces of the last
        // evaluation, so that the integrator leaves it where it is.
        let s = self
            .sleep
            .as_ref()
            .map(|s| s.awake.clone())
            .unwrap_or_default();
        for (c, awake) in s.iter().enumerate() {
            if !awake {
                for i in chunk_range(c, n) {
                    self.f[i] = Vector::<D>::zeros();
                    self.v[i] = Vector::<D>::zeros();
                }
            }
        }
    }

    fn wake_chunk(&mut self, c: usize) {
        if let Some(s) = &mut self.sleep
            && !s.awake[c]
        {
            s.awake[c] = true;
            s.bonds[c] = true;
            for &o in &s.owners[c] {
                s.bonds[o as usize] = true;
            }
            s.woken.push(c as u32);
        }
    }

    /// Wakes every chunk that a moving particle (speed above `threshold_m_s`) of an awake
    /// chunk reaches through a bond or a contact (call after each drift, before the
    /// forces). With a threshold of 0 this is exact, but a disturbance then spreads one
    /// bond per step, far faster than any physical wave, so everything wakes within
    /// about as many steps as the sample is particles across; a small positive threshold
    /// follows the physical front at the cost of an error of that order. Returns the
    /// number of awake chunks.
    pub fn wake_reached(&mut self, threshold_m_s: f64) -> usize {
        let thr2 = threshold_m_s * threshold_m_s;
        let n = self.x.len();
        let builds = self.contacts.builds();
        let Some(s) = &mut self.sleep else {
            return n_chunks(n);
        };
        if s.woken.len() == s.awake.len() {
            return s.woken.len();
        }
        // Contact rows change only when the list is rebuilt.
        if builds != s.builds_seen {
            s.interior.iter_mut().for_each(|b| *b = false);
            s.builds_seen = builds;
        }
        let mut wake: Vec<usize> = Vec::new();
        let mut settled: Vec<usize> = Vec::new();
        for &c in &s.woken {
            let c = c as usize;
            if s.interior[c] {
                continue;
            }
            let mut asleep_partner = false;
            for i in chunk_range(c, n) {
                let moving = self.v[i].norm_squared() > thr2 && self.v[i] != Vector::<D>::zeros();
                let net = &self.network;
                let bonds =
                    net.nbr[net.row_start[i] as usize..net.row_start[i + 1] as usize].iter();
                let contacts = self.contacts.neighbours[self.contacts.row(i)].iter();
                for &j in bonds.chain(contacts) {
                    let cj = j as usize / CHUNK;
                    if !s.awake[cj] {
                        if moving {
                            wake.push(cj);
                        } else {
                            asleep_partner = true;
                        }
                    }
                }
            }
            if !asleep_partner {
                settled.push(c);
            }
        }
        for c in settled {
            s.interior[c] = true;
        }
        for c in wake {
            self.wake_chunk(c);
        }
        self.sleep.as_ref().map_or(0, |s| s.woken.len())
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
        self.angle_force.resize(2 * D * self.angles.len(), 0.0);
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
        let t = Instant::now();
        let it = self.interactions;
        let flagged = match (it.cohesion, it.repulsion, it.failure && it.cohesion, energy) {
            (true, true, true, false) => self.gather::<true, true, true, false>(),
            (true, true, true, true) => self.gather::<true, true, true, true>(),
            (true, true, false, false) => self.gather::<true, true, false, false>(),
            (true, true, false, true) => self.gather::<true, true, false, true>(),
            (true, false, true, false) => self.gather::<true, false, true, false>(),
            (true, false, true, true) => self.gather::<true, false, true, true>(),
            (true, false, false, false) => self.gather::<true, false, false, false>(),
            (true, false, false, true) => self.gather::<true, false, false, true>(),
            (false, true, _, false) => self.gather::<false, true, false, false>(),
            (false, true, _, true) => self.gather::<false, true, false, true>(),
            (false, false, _, e) => {
                self.f.iter_mut().for_each(|f| *f = Vector::<D>::zeros());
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
    ) -> usize {
        let n = self.x.len();
        let nb = self.network.bonds.len();
        let x = &self.x;
        let net = &self.network;
        let con = &self.contacts;
        let sleep = self.sleep.as_ref();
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
        self.partials.resize(nc, [0.0; 2]);
        let stride = padded;
        self.bond_force.resize(D * stride, 0.0);
        self.partials2.resize(nc, 0.0);
        // Stage 1: every bond once, four (or two) at a time; a chunk of particles owns the
        // bonds whose first particle it holds (a contiguous range, as bonds are sorted),
        // and the angles centred on its particles.
        let fb = (SharedMut(self.bond_force.as_mut_ptr()), stride);
        let angles = &self.angles;
        let fa = SharedMut(self.angle_force.as_mut_ptr());
        let k_angle = k.k_angle;
        let flagged: u64 = self
            .n_fail
            .par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .zip(self.partials[..nc].par_iter_mut().with_min_len(MIN_TASK))
            .enumerate()
            .map(|(c, (nf, part))| {
                if sleep.is_some_and(|s| !s.bonds[c]) {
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
        // Stage 2: every particle sums its bonds' forces (with the sign of its side) and
        // its contacts, in a fixed order.
        let fbr = (&self.bond_force[..], stride);
        let angle_buf = &self.angle_force[..];
        // Every code names an existing bond, and the code array carries its padding; a
        // network without bonds has nothing to gather (its padding codes name bond 0).
        assert!(net.code.len() >= net.row_start[n] as usize + super::network::BOND_PADDING);
        let fire_stats = self.fire_stats;
        self.fire_partials.resize(nc, [0.0; 2]);
        let (v, im) = (&self.v[..], &self.inv_mass[..]);
        let lock = self.axis_lock.as_ref().filter(|_| fire_stats);
        self.f
            .par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .zip(self.partials2[..nc].par_iter_mut().with_min_len(MIN_TASK))
            .zip(
                self.fire_partials[..nc]
                    .par_iter_mut()
                    .with_min_len(MIN_TASK),
            )
            .enumerate()
            .for_each(|(c, ((fs, part), fire))| {
                let range = chunk_range(c, n);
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
        let contact_energy: f64 = self.partials2[..nc].iter().sum();
        if EN {
            let mut s = 0.0;
            let mut r = 0.0;
            for p in &self.partials[..nc] {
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
        self.fire_partials[..nc]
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
        let k = self.kernel;
        let mut broken = 0;
        for i in 0..self.x.len() {
            if self.n_fail[i] == 0 {
                continue;
            }
            self.n_fail[i] = 0;
            for b in self.network.owned_bonds(i) {
                if self.network.bspring[b] == 0.0 {
                    continue;
                }
                let j = self.network.bj[b] as usize;
                let d0 = self.network.bd0[b];
                let d = self.x[j] - self.x[i];
                let r2 = d.norm_squared();
                let cut2 = self.network.bcut2[b];
                if !k.fails(d0 * d0, r2, cut2) {
                    continue;
                }
                let r = r2.sqrt();
                let coef = k.spring_coef(d0, 1.0 / r);
                let energy = k.spring_energy(d0, r);
                self.f[i] -= d * coef;
                self.f[j] += d * coef;
                if self.energies_current {
                    self.ledger.spring -= energy;
                }
                self.ledger.dissipated += energy;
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
                if self.log_breaks {
                    let mode = if r2 > cut2 {
                        FailureMode::Tension
                    } else {
                        FailureMode::Compression
                    };
                    self.break_log.push(BreakEvent {
                        bond: b as u32,
                        time: self.time,
                        mode,
                    });
                }
                broken += 1;
            }
        }
        self.times.breaking += t.elapsed();
        broken
    }

    /// Forces, then breaks: one complete force evaluation of the model. Returns the
    /// number of bonds broken.
    pub fn evaluate(&mut self, energy: bool) -> usize {
        let flagged = self.compute_forces(energy);
        if self.interactions.failure {
            self.apply_breaks(flagged)
        } else {
            0
        }
    }

    /// Kinetic energy Σ ½ m v² (J), summed deterministically.
    pub fn kinetic_energy(&mut self) -> f64 {
        let (v, m) = (&self.v, &self.mass);
        chunked_sum::<2>(self.x.len(), &mut self.partials, |r| {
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

    /// Smallest rest length among all bonds (m), or 2R0 if there are none.
    pub fn min_d0(&self) -> f64 {
        self.network
            .bonds
            .iter()
            .map(|b| b.d0)
            .fold(2.0 * self.params.r0, f64::min)
    }

    /// Highest angular frequency of the bonded network (rad/s), bounded by Gershgorin's
    /// theorem: ω_max² ≤ max_i (2/m_i)·Σ_j k_ij, with k_ij = 2βR0 + 72αR0³/d0² the pair
    /// stiffness at rest (MODEL.md). Never-bonded contacts count as one pair at 2R0.
    pub fn max_frequency(&self) -> f64 {
        let p = &self.params;
        let mut w2: f64 = 0.0;
        for i in 0..self.len() {
            if self.inv_mass[i] == 0.0 {
                continue;
            }
            let net = &self.network;
            let ksum: f64 = net.code[net.row(i)]
                .iter()
                .map(|&c| p.max_pair_stiffness(net.bd0[(c >> 1) as usize]))
                .sum::<f64>()
                .max(p.max_pair_stiffness(2.0 * p.r0))
                + if self.angles.is_empty() {
                    0.0
                } else {
                    self.angles.stiffness_bound(i, net, self.kernel.k_angle)
                };
            w2 = w2.max(2.0 * ksum * self.inv_mass[i]);
        }
        w2.sqrt()
    }

    /// Like [`System::max_frequency`], but with each pair's tangent stiffness at the
    /// current positions (rad/s): compressed pairs stiffen steeply (the repulsion's
    /// curvature grows as (d0/d)¹⁴), which the bound at rest misses. Pairs closer than
    /// (1 + `margin`)·d0 count their repulsion, evaluated at (1 − `margin`)·min(d, d0), so
    /// the bound still holds after every pair has moved a relative `margin`. A relaxation
    /// takes its largest step from it (see `loading`).
    pub fn current_max_frequency(&self, margin: f64) -> f64 {
        let p = self.params;
        let ks = 2.0 * p.beta * p.r0;
        let a3 = p.alpha * p.r0.powi(3);
        let lam = p.options.repulsion_onset;
        let rep = |d: f64, d0: f64| {
            if d >= d0 * (1.0 + margin) {
                return 0.0;
            }
            let q = d0 / (d.min(d0) * (1.0 - margin));
            let q2 = q * q;
            let q8 = q2 * q2 * q2 * q2;
            (a3 / (d0 * d0)) * (156.0 * q8 * q2 * q2 * q2 - 84.0 * q8).max(72.0)
        };
        let (net, con, x, im) = (&self.network, &self.contacts, &self.x, &self.inv_mass);
        let repulsion = self.interactions.repulsion;
        // Before the first force evaluation the contact list is empty (not yet built).
        let contacts = repulsion && con.row_start.len() > x.len();
        let cd0 = 2.0 * p.r0;
        let (angles, k_angle) = (&self.angles, self.kernel.k_angle);
        let w2 = super::par::par_max(self.len(), |i| {
            if im[i] == 0.0 {
                return 0.0;
            }
            let mut k = 0.0;
            for (e, &j) in net.row(i).zip(&net.nbr[net.row(i)]) {
                let b = (net.code[e] >> 1) as usize;
                let d = (x[j as usize] - x[i]).norm();
                k += ks * net.bspring[b]
                    + if repulsion {
                        rep(d, lam * net.bd0[b])
                    } else {
                        0.0
                    };
            }
            if contacts {
                for &j in &con.neighbours[con.row(i)] {
                    k += rep((x[j as usize] - x[i]).norm(), cd0);
                }
            }
            if !angles.is_empty() {
                k += angles.stiffness_bound(i, net, k_angle);
            }
            2.0 * k * im[i]
        });
        w2.sqrt()
    }

    /// The default time step (s): `c`·2π/ω_max with ω_max from [`System::max_frequency`].
    /// `c` = [`DEFAULT_DT_FACTOR`] keeps the energy error of an elastic run near 10⁻³.
    pub fn default_dt(&self, c: f64) -> f64 {
        c * 2.0 * std::f64::consts::PI / self.max_frequency()
    }
}

/// Whether the force kernel uses its four-lane AVX2 path (detected once per system; set
/// `DEM_FIT_SIMD=sse2` to force the two-lane path). The paths differ only in how lanes
/// are grouped in sums, so results agree to round-off; on one machine, results never
/// depend on the thread count.
pub fn simd_avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::env::var("DEM_FIT_SIMD")
            .map(|v| v != "sse2")
            .unwrap_or(true)
            && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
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
        return super::fire::sse2::chunk_stats(crate::dim::flat(f), crate::dim::flat(v), im);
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

/// Stage 1 for the bonds owned by the chunk of particles `r` (see [`bond_forces`]) with
/// the best kernel this CPU has (four AVX2 lanes or two portable ones).
///
/// # Safety
/// As [`bond_forces`]: no other thread may access the chunk's bonds in `bond_force`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn bond_forces_any<
    const D: usize,
    const COH: bool,
    const REP: bool,
    const FAIL: bool,
    const EN: bool,
>(
    avx2: bool,
    r: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
    bond_force: (SharedMut<f64>, usize),
    n_fail: &mut [u32],
) -> ([f64; 2], u64) {
    let bonds = net.bond_start[r.start] as usize..net.bond_start[r.end] as usize;
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: AVX2 was detected on this CPU when the system was made.
        return unsafe {
            bond_forces_avx2::<D, COH, REP, FAIL, EN>(bonds, r.start, x, net, k, bond_force, n_fail)
        };
    }
    let _ = avx2;
    // SAFETY: as the caller promised.
    unsafe {
        bond_forces::<D, F2, COH, REP, FAIL, EN>(bonds, r.start, x, net, k, bond_force, n_fail)
    }
}

/// Stage 2 for one chunk with the best kernel this CPU has (AVX2 gathers or portable).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn gather_any<const D: usize, const REP: bool, const EN: bool>(
    avx2: bool,
    range: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    con: &ContactList<D>,
    bond_force: (&[f64], usize),
    k: &PairKernel,
    fs: &mut [Vector<D>],
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: AVX2 was detected on this CPU when the system was made.
        return unsafe { gather_avx2::<D, REP, EN>(range, x, net, con, bond_force, k, fs) };
    }
    let _ = avx2;
    gather_chunk::<D, F2, REP, EN>(range, x, net, con, bond_force, k, fs)
}

/// Stage 1 of the force evaluation for the bonds `bonds` (owned by the chunk of
/// particles starting at `first`): the force on each bond's first particle into
/// `bond_force`, `L::N` bonds per SIMD instruction. Eq. 2 on intact bonds, Eq. 1 on all
/// ever-bonded pairs. Counts the intact bonds that meet a failure criterion (Eqs. 3-4)
/// per first particle in `n_fail`, and returns them with, under `EN`, the spring and
/// repulsion energies of the bonds (J).
///
/// One square root and one division per bond. The repulsion reuses 1/d² and is cut off
/// at d ≥ d0 by clamping (d0/d)² to ≥ 1, which makes its force and energy exactly zero
/// there without a branch: about half the bonds of a vibrating solid are compressed, so
/// a branch would be mispredicted half of the time. Lanes past the end of the range are
/// dead (d0 = 0, no spring, unit distance): they contribute exactly nothing and are not
/// stored.
///
/// # Safety
/// `bond_force` must point to D arrays (of the given stride) of at least `bonds.end`
/// values each, and no other thread may access `bonds` of them during the call.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn bond_forces<
    const D: usize,
    L: Lanes,
    const COH: bool,
    const REP: bool,
    const FAIL: bool,
    const EN: bool,
>(
    bonds: std::ops::Range<usize>,
    first: usize,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
    bond_force: (SharedMut<f64>, usize),
    n_fail: &mut [u32],
) -> ([f64; 2], u64) {
    let one = L::splat(1.0);
    let k_spring = L::splat(k.k_spring);
    let k_rep = L::splat(k.k_rep);
    let gamma_sq = L::splat(k.gamma_sq);
    let onset_sq = L::splat(k.onset_sq);
    let mut e_s = L::splat(0.0);
    let mut e_r = L::splat(0.0);
    let mut flagged = 0u64;
    // Without failure checks the counts are not read (no bond is flagged: the break pass
    // returns at once), so they are not cleared either.
    if FAIL {
        n_fail.iter_mut().for_each(|c| *c = 0);
    }
    let arrays = (&net.bi[..], &net.bj[..], &net.bd0[..], &net.bspring[..]);
    let mut s = bonds.start;
    while s < bonds.end {
        let len = if bonds.end - s < L::N {
            bonds.end - s
        } else {
            L::N
        };
        let (dk, r2, d0, spring) = L::load_bonds::<D>(x, arrays, s, len);
        let inv_r = r2.inv_sqrt();
        let inv_r2 = inv_r.mul(inv_r);
        let d0sq = d0.mul(d0);
        let mut coef = L::splat(0.0);
        if COH {
            coef = k_spring.mul(one.sub(d0.mul(inv_r))).mul(spring);
            if EN {
                let dr = r2.mul(inv_r).sub(d0);
                e_s = e_s.add(dr.mul(dr).mul(spring));
            }
            if FAIL {
                // The padding extends BOND_PADDING (≥ L::N) past the last bond.
                let tension_sq = L::from_fn(|m| net.bcut2[s + m]);
                let m = r2.gt_mask(tension_sq) | r2.lt_mask(d0sq.mul(gamma_sq));
                if m != 0 {
                    for bit in 0..len {
                        if m & (1 << bit) != 0 && net.bspring[s + bit] != 0.0 {
                            n_fail[net.bi[s + bit] as usize - first] += 1;
                            flagged += 1;
                        }
                    }
                }
            }
        }
        if REP {
            // Eq. 1 from λ·d0 on (λ = 1: the paper's; d0² · 1 is d0² exactly).
            let q = d0sq.mul(onset_sq).mul(inv_r2).max(one);
            let q3 = q.mul(q).mul(q);
            coef = coef.add(k_rep.mul(q3.sub(q3.mul(q3))).mul(inv_r2));
            if EN {
                e_r = e_r.add(q3.mul(q3).sub(q3.add(q3)).add(one));
            }
        }
        for c in 0..D {
            // SAFETY: lanes s..s + len lie in this chunk's own bond range of axis c.
            unsafe {
                coef.mul(dk[c])
                    .store_partial(bond_force.0.get().add(c * bond_force.1 + s), len)
            };
        }
        s += L::N;
    }
    let e = if EN {
        [k.e_spring * e_s.sum(), k.e_rep * e_r.sum()]
    } else {
        [0.0, 0.0]
    };
    (e, flagged)
}

/// [`bond_forces`] with four-lane AVX2 blocks.
///
/// # Safety
/// The CPU must support AVX2 (see [`simd_avx2_available`]), and the conditions of
/// [`bond_forces`] hold.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn bond_forces_avx2<
    const D: usize,
    const COH: bool,
    const REP: bool,
    const FAIL: bool,
    const EN: bool,
>(
    bonds: std::ops::Range<usize>,
    first: usize,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
    bond_force: (SharedMut<f64>, usize),
    n_fail: &mut [u32],
) -> ([f64; 2], u64) {
    unsafe {
        bond_forces::<D, super::simd::F4, COH, REP, FAIL, EN>(
            bonds, first, x, net, k, bond_force, n_fail,
        )
    }
}

/// Stage 2 of the force evaluation for a chunk of particles: each particle's signed bond
/// forces, `L::N` row entries per SIMD instruction, plus its never-bonded contacts
/// (Eq. 1 with d0 = 2R0). Writes the forces; returns the chunk's contact energy (J)
/// under `EN` (half per particle, as each contact is in both rows).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather_chunk<const D: usize, L: Lanes, const REP: bool, const EN: bool>(
    range: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    con: &ContactList<D>,
    bond_force: (&[f64], usize),
    k: &PairKernel,
    fs: &mut [Vector<D>],
) -> f64 {
    let rad = &net.radius[..];
    let mut e_r = 0.0;
    for (slot, i) in range.enumerate() {
        let row = net.row(i);
        let mut fi = if L::N >= 4 {
            let mut acc = [L::splat(0.0); D];
            let mut s = row.start;
            while s < row.end {
                let len = if row.end - s < L::N {
                    row.end - s
                } else {
                    L::N
                };
                let g = L::gather_row::<D>(bond_force, &net.code, s, len);
                for c in 0..D {
                    acc[c] = acc[c].add(g[c]);
                }
                s += L::N;
            }
            Vector::<D>::from_fn(|c, _| acc[c].sum())
        } else {
            // Without hardware gathers a plain loop is fastest.
            let mut fi = Vector::<D>::zeros();
            for &code in &net.code[row] {
                let b = (code >> 1) as usize;
                let f = Vector::<D>::from_fn(|c, _| bond_force.0[c * bond_force.1 + b]);
                if code & 1 == 0 {
                    fi += f;
                } else {
                    fi -= f;
                }
            }
            fi
        };
        if REP {
            let (xi, ri) = (x[i], rad[i]);
            for &j in &con.neighbours[con.row(i)] {
                let d = x[j as usize] - xi;
                let r2 = d.norm_squared();
                // Never-bonded pairs repel from R_i + R_j (2R0 for one radius, exactly).
                let c = ri + rad[j as usize];
                let cd0sq = c * c;
                if r2 < cd0sq {
                    fi += d * k.repulsion_coef(cd0sq, r2);
                    if EN {
                        e_r += 0.5 * k.repulsion_energy(cd0sq, r2);
                    }
                }
            }
        }
        fs[slot] = fi;
    }
    e_r
}

/// [`gather_chunk`] with four-lane AVX2 gathers.
///
/// # Safety
/// The CPU must support AVX2 (see [`simd_avx2_available`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn gather_avx2<const D: usize, const REP: bool, const EN: bool>(
    range: std::ops::Range<usize>,
    x: &[Vector<D>],
    net: &BondNetwork,
    con: &ContactList<D>,
    bond_force: (&[f64], usize),
    k: &PairKernel,
    fs: &mut [Vector<D>],
) -> f64 {
    gather_chunk::<D, super::simd::F4, REP, EN>(range, x, net, con, bond_force, k, fs)
}

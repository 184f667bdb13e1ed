//! Domain decomposition of a [`System`] over the ranks of an MPI job (`mpirun -np K
//! dem-fit impact ...`), with results bit for bit those of one process.
//!
//! **Ownership.** Rank r owns a contiguous range of whole chunks ([`CHUNK`] particles)
//! of the global particle order. Packings are Morton-sorted, so a range of chunks is a
//! compact region of the specimen: the decomposition is a space-filling-curve one (as in
//! Gadget or ChaNGa) rather than slabs. The ranges are first cut by counted work
//! (particles, bond and contact entries of the awake chunks) and re-dealt by
//! [`Domain::rebalance`] when the measured compute times drift apart: whole chunks move
//! between ranks. Between re-deals a particle keeps its owner wherever it flies
//! (fragments that cross another domain stay with theirs, and the ghosts follow them),
//! so nothing migrates step by step and every sum keeps its order.
//!
//! **Ghosts.** Rank r receives, every step after the drift, the positions of the
//! particles of other ranks that its own particles can reach: the ever-bonded partners of
//! its particles (fixed) and every particle within `cutoff + 2·skin` of the bounding box of
//! one of its chunks (recomputed whenever the contact list is rebuilt, which all ranks do
//! together when any particle has moved more than half the skin). Its contact rows,
//! sorted by particle, are then those of one process.
//!
//! **Bonds across faces.** A bond's force is computed by the owner of its first
//! particle (stage 1 of the kernel) and sent, with that particle's failure flag, to the
//! owner of its second particle, which gathers it in its place in the row (stage 2) and,
//! when flagged, re-tests and breaks it as one process would: in particle order, first
//! the bonds that come from lower ranks, then its own.
//!
//! **Global values.** The rebuild decision, the numerical guard and stop requests are
//! all-reduced; the rigid projectile's force is summed from the gathered per-particle
//! forces in particle order; sleeping chunks are woken in one order from the gathered
//! requests. At a recording step [`Domain::gather`] brings the state to every rank: the
//! positions, velocities and forces, the broken bonds in (time, bond) order, with which
//! the dissipated energy is summed as one process sums it, and the per-chunk energies,
//! summed in chunk order. The recorders and checkpoints then see one process's state.
//!
//! Every rank holds arrays for all N particles (the state of the particles it neither
//! owns nor sees is stale): memory per rank is that of one process, which bounds the
//! decomposition to specimens one node can hold; the compute and the communication of
//! a step are per domain.

use super::par::{CHUNK, chunk_range, n_chunks};
use super::system::System;
use crate::cluster;
use crate::dim::Vector;
use crate::engine::FailureMode;
use crate::error::{DemError, Result};
use std::ops::Range;
use std::time::Instant;

/// A bond broken in a domain's chunks, waiting for the next [`Domain::gather`].
#[derive(Clone, Copy, Debug)]
pub struct PendingBreak {
    /// The bond.
    pub bond: u32,
    /// Simulation time of the break (s).
    pub time: f64,
    /// Its spring energy, dissipated (J).
    pub energy: f64,
    /// How it failed.
    pub mode: FailureMode,
}

/// Communication counters of a decomposition.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct HaloStats {
    /// Ghost particles this rank holds now.
    pub ghosts: usize,
    /// Largest number of ghosts held.
    pub ghosts_max: usize,
    /// Position and bond-force values (f64) this rank sent in halo exchanges.
    pub values_sent: u64,
    /// Wall time in halo exchanges, the bond exchange and the per-step reductions (s).
    pub halo_s: f64,
    /// Of `halo_s`: making the ghost lists (s).
    pub lists_s: f64,
    /// Of `halo_s`: the ghosts' positions (s).
    pub positions_s: f64,
    /// Of `halo_s`: the bonds across faces (s).
    pub bonds_s: f64,
    /// Wall time in the gathers of recording steps (s).
    pub gather_s: f64,
    /// Times the ghost lists were remade.
    pub list_builds: u64,
    /// Times the chunks were re-dealt ([`Domain::rebalance`]).
    pub rebalances: u64,
}

/// One rank's domain: its chunks, ghosts and exchange lists.
#[derive(Debug)]
pub struct Domain<const D: usize> {
    rank: usize,
    size: usize,
    /// First chunk of each rank, and the chunk count (size + 1 values).
    bounds: Vec<usize>,
    margin: f64,
    /// Per rank: own particles ever bonded to a particle of that rank (ascending).
    bond_send: Vec<Vec<u32>>,
    send: Vec<u32>,
    send_counts: Vec<usize>,
    recv: Vec<u32>,
    recv_counts: Vec<usize>,
    /// The counts in values (D per particle).
    send_values: Vec<usize>,
    recv_values: Vec<usize>,
    present: Vec<bool>,
    /// Bonds whose first particle is own and second on another rank, by that rank, with
    /// their first particles and the values sent to each rank (D + 1 per bond).
    cross_out: Vec<u32>,
    cross_out_first: Vec<u32>,
    cross_out_counts: Vec<usize>,
    /// Bonds whose second particle is own and first on a lower rank, ascending, with the
    /// values received from each rank.
    cross_in: Vec<u32>,
    cross_in_counts: Vec<usize>,
    incoming: Vec<u32>,
    /// Simulation time of the last evaluation (s): the breaks of that step.
    eval_time: f64,
    buf_s: Vec<f64>,
    buf_r: Vec<f64>,
    counts: Vec<usize>,
    /// The wake requests' buffers: this rank's, every rank's, the position of each chunk
    /// in `woken`.
    wake_bufs: [Vec<u32>; 3],
    lists_valid: bool,
    /// Whether the state was gathered since the last evaluation.
    gathered: bool,
    /// Compute time of the evaluations since the last [`Domain::rebalance`] (s).
    busy_s: f64,
    /// Communication counters.
    pub stats: HaloStats,
}

impl<const D: usize> Domain<D> {
    /// Splits `sys` over the ranks of the job: this rank's domain, with `sys` set to
    /// compute its chunks only. `margin` (m) is the contact range plus twice the skin.
    pub fn new(sys: &mut System<D>, margin: f64) -> Result<Self> {
        let cluster::Ranks { rank, size } = cluster::ranks();
        let n = sys.len();
        let nc = n_chunks(n);
        if !sys.angles.is_empty() {
            return Err(DemError::invalid(
                "mpirun -np",
                size,
                "1: a domain decomposition does not carry bond-angle springs (the card's angle_stiffness)",
            ));
        }
        if nc < size {
            return Err(DemError::invalid(
                "mpirun -np",
                size,
                format!(
                    "at most {nc}: a domain is whole chunks of {CHUNK} particles and this run has {n} particles"
                ),
            ));
        }
        let w = chunk_work(sys, 0..nc);
        let mut d = Domain {
            rank,
            size,
            bounds: split_work(&w, size),
            margin,
            bond_send: Vec::new(),
            send: Vec::new(),
            send_counts: vec![0; size],
            recv: Vec::new(),
            recv_counts: vec![0; size],
            send_values: vec![0; size],
            recv_values: vec![0; size],
            present: vec![false; n],
            cross_out: Vec::new(),
            cross_out_first: Vec::new(),
            cross_out_counts: Vec::new(),
            cross_in: Vec::new(),
            cross_in_counts: Vec::new(),
            incoming: Vec::new(),
            eval_time: f64::NAN,
            buf_s: Vec::new(),
            buf_r: Vec::new(),
            counts: Vec::new(),
            wake_bufs: Default::default(),
            lists_valid: false,
            gathered: true,
            busy_s: 0.0,
            stats: HaloStats::default(),
        };
        d.deal(sys);
        Ok(d)
    }

    /// Sets `sys` to this rank's chunks of `self.bounds` and makes the fixed lists: the
    /// bond partners to send, the bonds across faces.
    fn deal(&mut self, sys: &mut System<D>) {
        let (rank, size) = (self.rank, self.size);
        let n = sys.len();
        let bounds = &self.bounds;
        let net = &sys.network;
        let own = bounds[rank]..bounds[rank + 1];
        let owner = |i: usize| bounds.partition_point(|&b| b <= i / CHUNK) - 1;
        let op = (own.start * CHUNK).min(n)..(own.end * CHUNK).min(n);
        let mut bond_send = vec![Vec::new(); size];
        for i in op.clone() {
            for e in net.row(i) {
                let j = net.nbr[e] as usize;
                let o = owner(j);
                if o != rank && bond_send[o].last() != Some(&(i as u32)) {
                    bond_send[o].push(i as u32);
                }
            }
        }
        let mut out: Vec<Vec<u32>> = vec![Vec::new(); size];
        let mut cross_in_by: Vec<Vec<u32>> = vec![Vec::new(); size];
        for (b, bond) in net.bonds.iter().enumerate() {
            let (oi, oj) = (owner(bond.i as usize), owner(bond.j as usize));
            if oi == rank && oj != rank {
                out[oj].push(b as u32);
            } else if oj == rank && oi != rank {
                cross_in_by[oi].push(b as u32);
            }
        }
        self.cross_out_counts = out.iter().map(|v| v.len() * (D + 1)).collect();
        self.cross_out = out.concat();
        self.cross_out_first = self.cross_out.iter().map(|&b| net.bi[b as usize]).collect();
        self.cross_in_counts = cross_in_by.iter().map(|v| v.len() * (D + 1)).collect();
        self.cross_in = cross_in_by.concat();
        self.bond_send = bond_send;
        self.lists_valid = false;
        sys.own = Some(own);
    }

    /// Re-deals the chunks when the ranks' compute times since the last call are
    /// unbalanced: when the busiest rank took more than `1 + tolerance` times the mean,
    /// the chunks' counted work (particles, bond entries, contact entries of the awake
    /// chunks) is weighted with its rank's time per unit of it, the state is gathered and
    /// the chunks are split again by that weight. Chunks (with their particles) then move
    /// between ranks; the results stay those of one process (collective). Returns whether
    /// it re-dealt.
    pub fn rebalance(&mut self, sys: &mut System<D>, tolerance: f64) -> bool {
        let t = Instant::now();
        let own = self.bounds[self.rank]..self.bounds[self.rank + 1];
        let mut mine = chunk_work(sys, own);
        // The rank's measured compute time since the last check, last.
        mine.push(self.busy_s);
        self.busy_s = 0.0;
        let (mut all, mut counts) = (Vec::new(), Vec::new());
        cluster::all_gather_v(&mine, &mut all, &mut counts);
        // Each rank's chunks, weighted by its measured time per unit of counted work:
        // the count misses what differs between regions (contacts of a rigid body that
        // cost little, compressed zones that cost more).
        let mut rates = Vec::with_capacity(self.size);
        let mut busy = Vec::with_capacity(self.size);
        let mut off = 0;
        for &c in &counts {
            let part = &all[off..off + c];
            off += c;
            let (work, secs) = part.split_at(c - 1);
            let total: f64 = work.iter().sum();
            rates.push((total > 0.0 && secs[0] > 0.0).then(|| secs[0] / total));
            busy.push(secs[0]);
        }
        // Half-way (geometric) between the rank's rate and the mean rate: the chunks that
        // move are at a domain's edge, not necessarily those that made it slow, and the
        // full correction makes the split swing back and forth.
        let known: Vec<f64> = rates.iter().flatten().copied().collect();
        let mean_rate = known.iter().sum::<f64>() / known.len().max(1) as f64;
        let mut w = Vec::with_capacity(all.len());
        let mut off = 0;
        for (&c, rate) in counts.iter().zip(&rates) {
            let work = &all[off..off + c - 1];
            off += c;
            let f = rate.map_or(1.0, |r| (r / mean_rate).sqrt());
            w.extend(work.iter().map(|x| x * f));
        }
        let mean = busy.iter().sum::<f64>() / self.size as f64;
        let now = busy.iter().fold(0.0, |m: f64, &b| m.max(b)) / mean.max(1e-300);
        let share = |b: &[usize]| -> f64 {
            let total: f64 = w.iter().sum();
            let max = (0..self.size)
                .map(|r| w[b[r]..b[r + 1]].iter().sum::<f64>())
                .fold(0.0, f64::max);
            max * self.size as f64 / total.max(1e-300)
        };
        let new = split_work(&w, self.size);
        let then = share(&new);
        if mean <= 0.0 || now <= 1.0 + tolerance || then >= now || new == self.bounds {
            self.stats.halo_s += t.elapsed().as_secs_f64();
            return false;
        }
        self.gather(sys, true);
        self.bounds = new;
        self.deal(sys);
        self.stats.rebalances += 1;
        self.stats.gather_s += t.elapsed().as_secs_f64();
        true
    }

    /// This rank.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// The first chunk of every rank, then the number of chunks.
    pub fn bounds(&self) -> &[usize] {
        &self.bounds
    }

    /// The rank that owns particle `i`.
    pub fn owner(&self, i: usize) -> usize {
        self.bounds.partition_point(|&b| b <= i / CHUNK) - 1
    }

    fn own_range(&self, n: usize) -> Range<usize> {
        (self.bounds[self.rank] * CHUNK).min(n)..(self.bounds[self.rank + 1] * CHUNK).min(n)
    }

    /// Remakes the ghost lists from the bounding boxes of every rank's chunks.
    fn make_lists(&mut self, sys: &System<D>) {
        let n = sys.len();
        let own = self.own_range(n);
        let m = self.margin;
        // Bounding box of each own chunk, inflated by the margin: 2·D values.
        let mut boxes = Vec::new();
        for c in self.bounds[self.rank]..self.bounds[self.rank + 1] {
            let mut lo = [f64::INFINITY; D];
            let mut hi = [f64::NEG_INFINITY; D];
            for i in chunk_range(c, n) {
                for k in 0..D {
                    lo[k] = lo[k].min(sys.x[i][k]);
                    hi[k] = hi[k].max(sys.x[i][k]);
                }
            }
            boxes.extend(lo.iter().map(|l| l - m));
            boxes.extend(hi.iter().map(|h| h + m));
        }
        let (mut all, mut counts) = (Vec::new(), Vec::new());
        cluster::all_gather_v(&boxes, &mut all, &mut counts);
        let mut send: Vec<Vec<u32>> = vec![Vec::new(); self.size];
        let mut off = 0;
        for (r, &cnt) in counts.iter().enumerate() {
            let rb = &all[off..off + cnt];
            off += cnt;
            if r == self.rank {
                continue;
            }
            let inside =
                |p: &Vector<D>, b: &[f64]| (0..D).all(|k| p[k] >= b[k] && p[k] <= b[D + k]);
            // The rank's whole box first, then its chunks'.
            let mut whole = vec![f64::INFINITY; D];
            whole.extend(std::iter::repeat_n(f64::NEG_INFINITY, D));
            for b in rb.chunks_exact(2 * D) {
                for k in 0..D {
                    whole[k] = whole[k].min(b[k]);
                    whole[D + k] = whole[D + k].max(b[D + k]);
                }
            }
            let mut list: Vec<u32> = own
                .clone()
                .filter(|&i| {
                    let p = &sys.x[i];
                    inside(p, &whole) && rb.chunks_exact(2 * D).any(|b| inside(p, b))
                })
                .map(|i| i as u32)
                .collect();
            list.extend_from_slice(&self.bond_send[r]);
            list.sort_unstable();
            list.dedup();
            send[r] = list;
        }
        self.send_counts = send.iter().map(|v| v.len()).collect();
        self.send = send.concat();
        self.recv_counts = cluster::all_to_all_counts(&self.send_counts);
        let mut recv = std::mem::take(&mut self.recv);
        cluster::all_to_all_v(&self.send, &self.send_counts, &mut recv, &self.recv_counts);
        self.recv = recv;
        self.present.iter_mut().for_each(|p| *p = false);
        for i in own {
            self.present[i] = true;
        }
        for &g in &self.recv {
            self.present[g as usize] = true;
        }
        self.send_values = self.send_counts.iter().map(|c| c * D).collect();
        self.recv_values = self.recv_counts.iter().map(|c| c * D).collect();
        self.stats.ghosts = self.recv.len();
        self.stats.ghosts_max = self.stats.ghosts_max.max(self.recv.len());
        self.stats.list_builds += 1;
        self.lists_valid = true;
    }

    /// Sends the positions of this rank's particles that others see as ghosts, and
    /// receives its ghosts'.
    fn refresh_ghosts(&mut self, sys: &mut System<D>) {
        self.buf_s.clear();
        for &i in &self.send {
            self.buf_s.extend(sys.x[i as usize].iter().copied());
        }
        cluster::all_to_all_v(
            &self.buf_s,
            &self.send_values,
            &mut self.buf_r,
            &self.recv_values,
        );
        for (g, p) in self.recv.iter().zip(self.buf_r.chunks_exact(D)) {
            sys.x[*g as usize] = Vector::<D>::from_fn(|k, _| p[k]);
        }
        self.stats.values_sent += self.buf_s.len() as u64;
    }

    /// One force evaluation with bond breaking, as [`System::evaluate`] gives it on one
    /// process (collective). Returns the number of bonds this rank broke.
    pub fn evaluate(&mut self, sys: &mut System<D>, energy: bool) -> usize {
        let flagged = self.compute_forces(sys, energy);
        self.break_flagged(sys, flagged)
    }

    /// The force half of [`Domain::evaluate`], as [`System::compute_forces`] on one
    /// process (collective): the bonds flagged here and on the neighbouring ranks are
    /// broken by [`Domain::break_flagged`]. Returns this rank's flagged count.
    pub fn compute_forces(&mut self, sys: &mut System<D>, energy: bool) -> usize {
        let t = Instant::now();
        let comm0 = self.stats.halo_s;
        self.eval_time = sys.time;
        self.gathered = false;
        let chunks = self.bounds[self.rank]..self.bounds[self.rank + 1];
        let mut rebuild = false;
        if sys.interactions.repulsion {
            let t = Instant::now();
            let moved = sys.contacts.chunks_moved(&sys.x, chunks.clone());
            rebuild = self.any(moved);
            sys.times.neighbour += t.elapsed();
        }
        if rebuild || !self.lists_valid {
            let t = Instant::now();
            self.make_lists(sys);
            self.stats.lists_s += t.elapsed().as_secs_f64();
        }
        let tp = Instant::now();
        self.refresh_ghosts(sys);
        self.stats.positions_s += tp.elapsed().as_secs_f64();
        self.stats.halo_s += t.elapsed().as_secs_f64();
        if rebuild {
            let t = Instant::now();
            let present = &self.present;
            let net = &sys.network;
            sys.contacts
                .build_rows(&sys.x, chunks.clone(), Some(present), |i, j| {
                    net.ever_bonded(i, j)
                });
            sys.times.neighbour += t.elapsed();
        }
        // Stage 1, the bonds across faces, stage 2.
        let (cross_out, first, out_counts) = (
            &self.cross_out,
            &self.cross_out_first,
            &self.cross_out_counts,
        );
        let (cross_in, in_counts) = (&self.cross_in, &self.cross_in_counts);
        let (buf_s, buf_r) = (&mut self.buf_s, &mut self.buf_r);
        let incoming = &mut self.incoming;
        let mut halo_s = 0.0;
        let mut sent = 0u64;
        let flagged = sys.compute_forces_with(energy, &mut |(bf, stride), n_fail| {
            let t = Instant::now();
            buf_s.clear();
            for (&b, &i) in cross_out.iter().zip(first) {
                for k in 0..D {
                    buf_s.push(bf[k * stride + b as usize]);
                }
                buf_s.push(if n_fail[i as usize] != 0 { 1.0 } else { 0.0 });
            }
            cluster::all_to_all_v(buf_s, out_counts, buf_r, in_counts);
            incoming.clear();
            for (&b, v) in cross_in.iter().zip(buf_r.chunks_exact(D + 1)) {
                for k in 0..D {
                    bf[k * stride + b as usize] = v[k];
                }
                if v[D] != 0.0 {
                    incoming.push(b);
                }
            }
            sent += buf_s.len() as u64;
            halo_s += t.elapsed().as_secs_f64();
        });
        self.stats.halo_s += halo_s;
        self.stats.bonds_s += halo_s;
        self.stats.values_sent += sent;
        self.busy_s += t.elapsed().as_secs_f64() - (self.stats.halo_s - comm0);
        flagged
    }

    /// The breaking half of [`Domain::evaluate`], as [`System::break_flagged`]: the
    /// bonds across faces flagged on the neighbouring rank, then this rank's (local, no
    /// communication). Returns the number of bonds this rank broke.
    pub fn break_flagged(&mut self, sys: &mut System<D>, flagged: usize) -> usize {
        let mut broken = 0;
        if sys.interactions.failure {
            let tb = Instant::now();
            for k in 0..self.incoming.len() {
                broken += usize::from(sys.try_break(self.incoming[k] as usize, false));
            }
            sys.times.breaking += tb.elapsed();
            broken += sys.apply_breaks(flagged);
            self.busy_s += tb.elapsed().as_secs_f64();
        }
        broken
    }

    /// [`System::wake_reached`] over the ranks (collective).
    pub fn wake_reached(&mut self, sys: &mut System<D>, threshold_m_s: f64) -> usize {
        let t = Instant::now();
        let [mine, all, pos] = &mut self.wake_bufs;
        let counts = &mut self.counts;
        let woke = sys.wake_reached_with(threshold_m_s, &mut |pairs, woken| {
            mine.clear();
            mine.extend(pairs.iter().flat_map(|&(c, cj)| [c, cj]));
            cluster::all_gather_v(mine, all, counts);
            pos.resize(woken.iter().map(|&c| c as usize + 1).max().unwrap_or(0), 0);
            for (k, &c) in woken.iter().enumerate() {
                pos[c as usize] = k as u32;
            }
            pairs.clear();
            pairs.extend(all.chunks_exact(2).map(|p| (p[0], p[1])));
            pairs.sort_by_key(|&(c, _)| pos[c as usize]);
        });
        self.stats.halo_s += t.elapsed().as_secs_f64();
        woke
    }

    /// The forces of `ids` (ascending) from their owners, on every rank (collective).
    pub fn share_forces(&mut self, sys: &mut System<D>, ids: &[usize]) {
        let t = Instant::now();
        let own = self.own_range(sys.len());
        self.buf_s.clear();
        for &i in ids.iter().filter(|i| own.contains(i)) {
            self.buf_s.extend(sys.f[i].iter().copied());
        }
        cluster::all_gather_v(&self.buf_s, &mut self.buf_r, &mut self.counts);
        for (&i, p) in ids.iter().zip(self.buf_r.chunks_exact(D)) {
            sys.f[i] = Vector::<D>::from_fn(|k, _| p[k]);
        }
        self.stats.halo_s += t.elapsed().as_secs_f64();
    }

    /// Whether any rank has `local` set (collective).
    pub fn any(&mut self, local: bool) -> bool {
        let mut f = [u64::from(!local)];
        cluster::all_min(&mut f);
        f[0] == 0
    }

    /// Brings the whole state to every rank (collective): positions, velocities and
    /// forces, the broken bonds with their dissipated energy and log, and, when the
    /// last evaluation computed them, the energies (with the kinetic energy). With
    /// `full` also the contact rows and the sleeping chunks' scan state (for
    /// checkpoints). Afterwards every rank's state is the one process's.
    pub fn gather(&mut self, sys: &mut System<D>, full: bool) {
        let t = Instant::now();
        let n = sys.len();
        let own = self.own_range(n);
        let chunks = self.bounds[self.rank]..self.bounds[self.rank + 1];
        if self.gathered {
            if full {
                self.gather_lists(sys, own, chunks);
            }
            self.stats.gather_s += t.elapsed().as_secs_f64();
            return;
        }
        self.gathered = true;
        let (mut all, mut counts) = (Vec::new(), Vec::new());
        for which in 0..3 {
            let a = match which {
                0 => &mut sys.x,
                1 => &mut sys.v,
                _ => &mut sys.f,
            };
            let mine: Vec<f64> = a[own.clone()]
                .iter()
                .flat_map(|p| p.iter().copied())
                .collect();
            cluster::all_gather_v(&mine, &mut all, &mut counts);
            for (p, c) in a.iter_mut().zip(all.chunks_exact(D)) {
                *p = Vector::<D>::from_fn(|k, _| c[k]);
            }
        }
        // The breaks, in the order one process makes them: by time, then by bond.
        let mine: Vec<f64> = sys
            .pending
            .drain(..)
            .flat_map(|p| {
                let m = if p.mode == FailureMode::Tension {
                    0.0
                } else {
                    1.0
                };
                [f64::from(p.bond), p.time, p.energy, m]
            })
            .collect();
        cluster::all_gather_v(&mine, &mut all, &mut counts);
        let mut events: Vec<PendingBreak> = all
            .chunks_exact(4)
            .map(|e| PendingBreak {
                bond: e[0] as u32,
                time: e[1],
                energy: e[2],
                mode: if e[3] == 0.0 {
                    FailureMode::Tension
                } else {
                    FailureMode::Compression
                },
            })
            .collect();
        events.sort_by(|a, b| a.time.total_cmp(&b.time).then(a.bond.cmp(&b.bond)));
        if sys.energies_current {
            let nc = n_chunks(n);
            let mine: Vec<f64> = chunks
                .clone()
                .flat_map(|c| {
                    let p = sys.ws.partials[c];
                    let r = chunk_range(c, n);
                    let kin: f64 = r.map(|i| 0.5 * sys.mass[i] * sys.v[i].norm_squared()).sum();
                    [p[0], p[1], sys.ws.partials2[c], kin]
                })
                .collect();
            cluster::all_gather_v(&mine, &mut all, &mut counts);
            debug_assert_eq!(all.len(), 4 * nc);
            let (mut s, mut r, mut k) = (0.0, 0.0, 0.0);
            for p in all.chunks_exact(4) {
                s += p[0];
                r += p[1];
                k += p[3];
            }
            let contact: f64 = all.chunks_exact(4).map(|p| p[2]).sum();
            sys.ledger.spring = s;
            sys.ledger.repulsion = r + contact;
            sys.ledger.kinetic = k;
        }
        for e in &events {
            if sys.energies_current && e.time == self.eval_time {
                sys.ledger.spring -= e.energy;
            }
            sys.ledger.dissipated += e.energy;
            sys.network.break_bond(e.bond as usize);
            if sys.log_breaks {
                sys.break_log.push(crate::engine::BreakEvent {
                    bond: e.bond,
                    time: e.time,
                    mode: e.mode,
                });
            }
        }
        if full {
            self.gather_lists(sys, own, chunks);
        }
        self.stats.gather_s += t.elapsed().as_secs_f64();
    }

    fn gather_lists(&mut self, sys: &mut System<D>, own: Range<usize>, chunks: Range<usize>) {
        let n = sys.len();
        let (mut all, mut counts): (Vec<u32>, Vec<usize>) = (Vec::new(), Vec::new());
        let c = &sys.contacts;
        let lens: Vec<u32> = own.clone().map(|i| c.row(i).len() as u32).collect();
        let nb: Vec<u32> =
            c.neighbours[c.row_start[own.start] as usize..c.row_start[own.end] as usize].to_vec();
        cluster::all_gather_v(&lens, &mut all, &mut counts);
        let lens_all = all.clone();
        cluster::all_gather_v(&nb, &mut all, &mut counts);
        let c = &mut sys.contacts;
        c.row_start.resize(n + 1, 0);
        c.row_start[0] = 0;
        for i in 0..n {
            c.row_start[i + 1] = c.row_start[i] + lens_all[i];
        }
        c.neighbours.clone_from(&all);
        let xr: Vec<f64> = c.x_ref_mut()[own.clone()]
            .iter()
            .flat_map(|p| p.iter().copied())
            .collect();
        let (mut allf, mut cf) = (Vec::new(), Vec::new());
        cluster::all_gather_v(&xr, &mut allf, &mut cf);
        for (p, q) in c.x_ref_mut().iter_mut().zip(allf.chunks_exact(D)) {
            *p = Vector::<D>::from_fn(|k, _| q[k]);
        }
        if let Some(s) = &mut sys.sleep {
            let mine: Vec<u32> = chunks.map(|c| u32::from(s.interior[c])).collect();
            cluster::all_gather_v(&mine, &mut all, &mut counts);
            for (f, &v) in s.interior.iter_mut().zip(&all) {
                *f = v != 0;
            }
        }
    }
}

/// The work of each chunk of `chunks` in one step: its particles, bond entries and
/// contact entries; 0 for a sleeping chunk.
fn chunk_work<const D: usize>(sys: &System<D>, chunks: Range<usize>) -> Vec<f64> {
    let n = sys.len();
    let (net, con) = (&sys.network, &sys.contacts);
    let built = con.row_start.len() == n + 1;
    chunks
        .map(|c| {
            if sys.sleep.as_ref().is_some_and(|s| !s.awake[c]) {
                return 0.0;
            }
            let r = chunk_range(c, n);
            let bonds = (net.row_start[r.end] - net.row_start[r.start]) as usize;
            let contacts = if built {
                (con.row_start[r.end] - con.row_start[r.start]) as usize
            } else {
                0
            };
            (r.len() + bonds + contacts) as f64
        })
        .collect()
}

/// The first chunk of each of `size` ranks (and the chunk count) that gives each about
/// the same share of the work `w` (one value per chunk), every rank at least one chunk.
fn split_work(w: &[f64], size: usize) -> Vec<usize> {
    let nc = w.len();
    let total: f64 = w.iter().sum();
    let mut bounds = vec![0usize; size + 1];
    let mut acc = 0.0;
    let mut r = 1;
    for (c, wc) in w.iter().enumerate() {
        acc += wc;
        while r < size && acc >= total * r as f64 / size as f64 {
            bounds[r] = (c + 1).min(nc - (size - r));
            r += 1;
        }
    }
    while r < size {
        bounds[r] = nc - (size - r);
        r += 1;
    }
    bounds[size] = nc;
    for r in 1..size {
        bounds[r] = bounds[r].max(bounds[r - 1] + 1);
    }
    bounds
}

#[cfg(test)]
mod tests {
    use super::split_work;

    #[test]
    fn the_split_gives_every_rank_chunks_and_balances_the_work() {
        // Uniform work: equal shares.
        assert_eq!(split_work(&[1.0; 8], 4), vec![0, 2, 4, 6, 8]);
        // All the work in the first chunks: every rank still gets one.
        let b = split_work(&[5.0, 5.0, 0.0, 0.0, 0.0, 0.0], 3);
        assert_eq!(b, vec![0, 1, 2, 6]);
        // As many ranks as chunks.
        assert_eq!(split_work(&[1.0, 0.0, 3.0], 3), vec![0, 1, 2, 3]);
        // One heavy chunk in the middle.
        let b = split_work(&[1.0, 1.0, 10.0, 1.0, 1.0], 2);
        assert_eq!(b, vec![0, 3, 5]);
        for size in 1..6 {
            for nc in size..20 {
                let w: Vec<f64> = (0..nc).map(|c| ((c * 7) % 5) as f64).collect();
                let b = split_work(&w, size);
                assert_eq!(b.len(), size + 1);
                assert_eq!((b[0], b[size]), (0, nc));
                assert!(b.windows(2).all(|p| p[0] < p[1]), "{b:?}");
            }
        }
    }
}

//! Sleeping chunks: a chunk of particles at rest at its force-free initial positions is
//! not computed until a moving particle reaches it (impacts on large targets).

use super::par::{CHUNK, chunk_range, n_chunks};
use super::system::System;
use crate::dim::Vector;

/// The merge of [`System::wake_reached_with`]: this process's (chunk, chunk to wake)
/// pairs become every process's, given the order `woken`.
pub(super) type WakeMerge<'a> = dyn FnMut(&mut Vec<(u32, u32)>, &[u32]) + 'a;

/// Which chunks (of [`CHUNK`] particles) are awake. A chunk sleeps while all its
/// particles are at rest at their initial, force-free positions, and so do all the
/// particles its bonds reach: its forces are then zero (to round-off) and are not
/// computed. Chunks wake, and stay awake, when a moving particle reaches one of their
/// particles through a bond or a contact ([`System::wake_reached`]).
#[derive(Clone, Debug)]
pub struct Sleep {
    /// Chunk awake: its particles' forces are gathered.
    pub awake: Vec<bool>,
    /// Chunk computes its bonds and angles (stage 1): awake, or owning a bond, or
    /// centring an angle, that reaches into an awake chunk.
    pub bonds: Vec<bool>,
    /// For each chunk, the chunks that own bonds or centre angles that reach into it.
    pub(super) owners: Vec<Vec<u32>>,
    /// Awake chunks, in the order they woke.
    pub woken: Vec<u32>,
    /// Awake chunks whose every bond and contact partner is awake: no need to scan them
    /// until the contact list is rebuilt.
    pub(super) interior: Vec<bool>,
    /// Contact-list builds when `interior` was last valid.
    pub(super) builds_seen: u64,
    /// With angle springs: `far_start[i]..far_start[i + 1]` index `far`, the chunks other
    /// than particle i's own that particles two bonds from i lie in (empty without).
    pub(super) far_start: Vec<u32>,
    /// See `far_start`.
    pub(super) far: Vec<u32>,
}

impl<const D: usize> System<D> {
    /// Lets chunks at rest sleep: only the chunks holding a moving particle start awake.
    /// Exact (to round-off) for a force-free state at rest, which is what a packing is.
    /// With bond-angle springs a particle's force depends on particles two bonds away (the
    /// other end of an angle), so a moving particle wakes the chunks two bonds away, and
    /// a chunk computes the angles it centres while one of their ends is awake.
    pub fn enable_sleep(&mut self) {
        let n = self.x.len();
        let nc = n_chunks(n);
        let mut owners: Vec<Vec<u32>> = vec![Vec::new(); nc];
        for bond in &self.network.bonds {
            let (ci, cj) = (bond.i as usize / CHUNK, bond.j as usize / CHUNK);
            if ci != cj && owners[cj].last() != Some(&(ci as u32)) {
                owners[cj].push(ci as u32);
            }
        }
        for (a, ends) in self.angles.ends.iter().enumerate() {
            let cc = self.angles.centre[a] as usize / CHUNK;
            for &e in ends {
                let ce = e as usize / CHUNK;
                if cc != ce && owners[ce].last() != Some(&(cc as u32)) {
                    owners[ce].push(cc as u32);
                }
            }
        }
        for o in &mut owners {
            o.sort_unstable();
            o.dedup();
        }
        // With angle springs, the chunks two bonds away of each particle, once.
        let (mut far_start, mut far) = (vec![0u32], Vec::new());
        if !self.angles.is_empty() {
            let net = &self.network;
            let row = |i: usize| &net.nbr[net.row_start[i] as usize..net.row_start[i + 1] as usize];
            for i in 0..n {
                let from = far.len();
                for &j in row(i) {
                    for &k in row(j as usize) {
                        let ck = k / CHUNK as u32;
                        if ck as usize != i / CHUNK && !far[from..].contains(&ck) {
                            far.push(ck);
                        }
                    }
                }
                far_start.push(far.len() as u32);
            }
        }
        self.sleep = Some(Sleep {
            awake: vec![false; nc],
            bonds: vec![false; nc],
            owners,
            woken: Vec::new(),
            interior: vec![false; nc],
            builds_seen: self.contacts.builds(),
            far_start,
            far,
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
        self.wake_reached_with(threshold_m_s, &mut |_, _| {})
    }

    /// [`System::wake_reached`] over this process's own chunks; `merge` turns this
    /// process's (chunk, chunk to wake) pairs, in the order of `woken`, into every
    /// domain's, in that order (a domain decomposition gathers them; it is called on
    /// every process or on none, as the early exits depend on global state only).
    pub(super) fn wake_reached_with(
        &mut self,
        threshold_m_s: f64,
        merge: &mut WakeMerge<'_>,
    ) -> usize {
        let own = self.own.clone().unwrap_or(0..usize::MAX);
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
        let mut wake: Vec<(u32, u32)> = Vec::new();
        let mut settled: Vec<usize> = Vec::new();
        for &c in &s.woken {
            let c = c as usize;
            if s.interior[c] || !own.contains(&c) {
                continue;
            }
            let mut asleep_partner = false;
            for i in chunk_range(c, n) {
                let moving = self.v[i].norm_squared() > thr2 && self.v[i] != Vector::<D>::zeros();
                let net = &self.network;
                let bonds =
                    net.nbr[net.row_start[i] as usize..net.row_start[i + 1] as usize].iter();
                let contacts = self.contacts.neighbours[self.contacts.row(i)].iter();
                let chunks = bonds.chain(contacts).map(|&j| j as usize / CHUNK);
                // With angle springs the chunks two bonds away too.
                for cj in chunks.chain(s.far_of(i).iter().map(|&c| c as usize)) {
                    if !s.awake[cj] {
                        if moving {
                            wake.push((c as u32, cj as u32));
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
        merge(&mut wake, &s.woken);
        for (_, c) in wake {
            self.wake_chunk(c as usize);
        }
        self.sleep.as_ref().map_or(0, |s| s.woken.len())
    }
}

/// The evolving part of a [`Sleep`], as plain data for checkpoints (the owners are
/// derived from the bonds).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct SleepState {
    /// See [`Sleep::awake`].
    pub awake: Vec<bool>,
    /// See [`Sleep::bonds`].
    pub bonds: Vec<bool>,
    /// See [`Sleep::woken`].
    pub woken: Vec<u32>,
    /// Awake chunks known to have only awake partners.
    pub interior: Vec<bool>,
    /// Contact-list builds when `interior` was last valid.
    pub builds_seen: u64,
}

impl Sleep {
    /// The chunks two bonds from particle `i` (empty without angle springs).
    fn far_of(&self, i: usize) -> &[u32] {
        match (self.far_start.get(i), self.far_start.get(i + 1)) {
            (Some(&a), Some(&b)) => &self.far[a as usize..b as usize],
            _ => &[],
        }
    }

    /// The evolving state.
    pub fn state(&self) -> SleepState {
        SleepState {
            awake: self.awake.clone(),
            bonds: self.bonds.clone(),
            woken: self.woken.clone(),
            interior: self.interior.clone(),
            builds_seen: self.builds_seen,
        }
    }

    /// Puts back a state of [`Sleep::state`]; an error names what does not fit.
    pub fn restore(&mut self, s: &SleepState) -> Result<(), String> {
        let nc = self.awake.len();
        if s.awake.len() != nc
            || s.bonds.len() != nc
            || s.interior.len() != nc
            || s.woken.iter().any(|&c| c as usize >= nc)
        {
            return Err(format!(
                "sleep: {} chunks in the checkpoint, {nc} in the system",
                s.awake.len()
            ));
        }
        self.awake.clone_from(&s.awake);
        self.bonds.clone_from(&s.bonds);
        self.woken.clone_from(&s.woken);
        self.interior.clone_from(&s.interior);
        self.builds_seen = s.builds_seen;
        Ok(())
    }
}

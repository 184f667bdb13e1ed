//! The bond network: one spring per initially overlapping pair, stored twice (once in
//! each particle's row, CSR layout) so that forces can be gathered per particle without
//! write conflicts. Broken bonds stay in the rows: their rest length d0 still sets the
//! repulsion of Eq. 1 ("ever-bonded pairs keep d0").

use crate::dim::Vector;
use serde::Serialize;

/// One bond as seen from one of its particles (a view of the network's row arrays).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BondEntry {
    /// The other particle.
    pub j: u32,
    /// Whether the spring is intact.
    pub intact: bool,
    /// Rest length d0 (m): the initial distance of the pair.
    pub d0: f64,
}

/// Entries of padding after the last row, so that the force kernel may load four
/// entries from any row start without reading past the arrays.
pub const ROW_PADDING: usize = 4;

/// A bond between particles `i < j` with rest length `d0` (m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Bond {
    /// First particle (the smaller index).
    pub i: u32,
    /// Second particle.
    pub j: u32,
    /// Rest length d0 (m).
    pub d0: f64,
}

/// How a bond failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum FailureMode {
    /// d > 2R0 (Eq. 3).
    Tension,
    /// d < γ·d0 (Eq. 4).
    Compression,
}

/// A record of one broken bond, as LAMMPS's BPM package logs them.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct BreakEvent {
    /// Index of the bond in [`BondNetwork::bonds`].
    pub bond: u32,
    /// Simulation time of the break (s), or the load step in quasi-static runs.
    pub time: f64,
    /// Failure mode.
    pub mode: FailureMode,
}

/// All bonds of a system, in CSR rows per particle. The rows are stored as separate
/// arrays (neighbour, rest length, spring switch) so that the force kernel loads four
/// entries with one vector instruction each; each array has [`ROW_PADDING`] extra
/// entries (neighbour 0, d0 = 0, spring off) after the last row.
#[derive(Clone, Debug)]
pub struct BondNetwork {
    /// The bonds, each once, with i < j.
    pub bonds: Vec<Bond>,
    /// Row start of particle i in the row arrays (length N + 1).
    pub row_start: Vec<u32>,
    /// Neighbour of each entry (each bond appears in both of its particles' rows).
    pub nbr: Vec<u32>,
    /// Rest length d0 (m) of each entry.
    pub d0: Vec<f64>,
    /// 1.0 while the entry's spring is intact, 0.0 once broken (a factor of the spring
    /// force in the kernel).
    pub spring: Vec<f64>,
    /// For each entry, the index of the same bond's entry in the other particle's row.
    pub reverse: Vec<u32>,
    /// For each entry, the bond index.
    pub entry_bond: Vec<u32>,
    /// Number of broken bonds.
    pub n_broken: usize,
}

impl BondNetwork {
    /// Builds the network of `n` particles from pairs (i, j, d0); the pairs may come in
    /// any order, each pair once. Rows are sorted by neighbour index.
    pub fn from_pairs(n: usize, pairs: &[(u32, u32, f64)]) -> Self {
        let mut bonds: Vec<Bond> = pairs
            .iter()
            .map(|&(a, b, d0)| Bond {
                i: a.min(b),
                j: a.max(b),
                d0,
            })
            .collect();
        bonds.sort_by_key(|b| (b.i, b.j));
        let mut count = vec![0u32; n + 1];
        for b in &bonds {
            count[b.i as usize + 1] += 1;
            count[b.j as usize + 1] += 1;
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let row_start = count.clone();
        let m = 2 * bonds.len();
        let mut entries = vec![
            BondEntry {
                j: 0,
                intact: true,
                d0: 0.0
            };
            m
        ];
        let mut entry_bond = vec![0u32; m];
        let mut cursor = count;
        // Rows in increasing neighbour order: first the entries of bonds (k, i) with k < i,
        // which come sorted by k when bonds are sorted by (i, j) and visited per j, then
        // (i, j) with j > i. A simple way: fill, then sort each row.
        for (bi, b) in bonds.iter().enumerate() {
            for (p, q) in [(b.i, b.j), (b.j, b.i)] {
                let e = cursor[p as usize] as usize;
                entries[e] = BondEntry {
                    j: q,
                    intact: true,
                    d0: b.d0,
                };
                entry_bond[e] = bi as u32;
                cursor[p as usize] += 1;
            }
        }
        for i in 0..n {
            let (s, e) = (row_start[i] as usize, row_start[i + 1] as usize);
            let mut row: Vec<(BondEntry, u32)> =
                (s..e).map(|k| (entries[k], entry_bond[k])).collect();
            row.sort_by_key(|(en, _)| en.j);
            for (k, (en, b)) in (s..e).zip(row) {
                entries[k] = en;
                entry_bond[k] = b;
            }
        }
        let mut reverse = vec![0u32; m];
        let mut first = vec![u32::MAX; bonds.len()];
        for (k, &b) in entry_bond.iter().enumerate() {
            if first[b as usize] == u32::MAX {
                first[b as usize] = k as u32;
            } else {
                let f = first[b as usize];
                reverse[k] = f;
                reverse[f as usize] = k as u32;
            }
        }
        let mut nbr: Vec<u32> = entries.iter().map(|e| e.j).collect();
        let mut d0: Vec<f64> = entries.iter().map(|e| e.d0).collect();
        let mut spring = vec![1.0; m];
        nbr.extend([0; ROW_PADDING]);
        d0.extend([0.0; ROW_PADDING]);
        spring.extend([0.0; ROW_PADDING]);
        BondNetwork {
            bonds,
            row_start,
            nbr,
            d0,
            spring,
            reverse,
            entry_bond,
            n_broken: 0,
        }
    }

    /// Builds the network of all pairs of `x` closer than `cutoff` (m) (normally 2R0),
    /// with rest length equal to their distance. Uses a cell list, O(N).
    pub fn from_positions<const D: usize>(x: &[Vector<D>], cutoff: f64) -> Self {
        let pairs = pairs_within(x, cutoff);
        Self::from_pairs(x.len(), &pairs)
    }

    /// Number of particles.
    pub fn n_particles(&self) -> usize {
        self.row_start.len() - 1
    }

    /// The entry range of particle i's row.
    #[inline(always)]
    pub fn row(&self, i: usize) -> std::ops::Range<usize> {
        self.row_start[i] as usize..self.row_start[i + 1] as usize
    }

    /// Entry `e` of the row arrays.
    #[inline]
    pub fn entry(&self, e: usize) -> BondEntry {
        BondEntry {
            j: self.nbr[e],
            intact: self.spring[e] != 0.0,
            d0: self.d0[e],
        }
    }

    /// Whether particles i and j were ever bonded.
    #[inline]
    pub fn ever_bonded(&self, i: usize, j: usize) -> bool {
        self.nbr[self.row(i)].iter().any(|&k| k as usize == j)
    }

    /// Number of intact bonds of particle i.
    pub fn intact_degree(&self, i: usize) -> usize {
        self.spring[self.row(i)]
            .iter()
            .filter(|&&s| s != 0.0)
            .count()
    }

    /// Mean coordination z = 2·(bonds)/N (counting all initial bonds).
    pub fn mean_coordination(&self) -> f64 {
        let n = self.n_particles();
        if n == 0 {
            0.0
        } else {
            2.0 * self.bonds.len() as f64 / n as f64
        }
    }

    /// Fraction of the initial bonds that are broken.
    pub fn broken_fraction(&self) -> f64 {
        if self.bonds.is_empty() {
            0.0
        } else {
            self.n_broken as f64 / self.bonds.len() as f64
        }
    }

    /// Marks the bond of entry `e` broken in both rows. Returns false if it already was.
    pub fn break_entry(&mut self, e: usize) -> bool {
        if self.spring[e] == 0.0 {
            return false;
        }
        let r = self.reverse[e] as usize;
        self.spring[e] = 0.0;
        self.spring[r] = 0.0;
        self.n_broken += 1;
        true
    }

    /// Whether bond `b` is intact.
    pub fn bond_intact(&self, b: usize) -> bool {
        let bond = &self.bonds[b];
        self.row(bond.i as usize)
            .any(|e| self.nbr[e] == bond.j && self.spring[e] != 0.0)
    }
}

/// All pairs (i < j) of `x` with distance below `cutoff` (m), with their distance, sorted.
pub fn pairs_within<const D: usize>(x: &[Vector<D>], cutoff: f64) -> Vec<(u32, u32, f64)> {
    use super::cells::{Boundary, CellList};
    let mut cl = CellList::new(cutoff, Boundary::Open);
    cl.build(x);
    let c2 = cutoff * cutoff;
    let mut pairs = Vec::new();
    for i in 0..x.len() {
        cl.for_each_candidate(&x[i], |j| {
            if j > i {
                let r2 = (x[j] - x[i]).norm_squared();
                if r2 < c2 {
                    pairs.push((i as u32, j as u32, r2.sqrt()));
                }
            }
        });
    }
    pairs.sort_by_key(|p| (p.0, p.1));
    pairs
}

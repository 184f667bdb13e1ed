//! The bond network: one spring per initially overlapping pair. Bonds are stored once,
//! sorted by their first particle, as separate arrays (first, second, d0, spring switch)
//! so that the force kernel evaluates each bond once, four at a time; and each
//! particle's bonds are listed in a CSR row, so that it can gather its force without
//! write conflicts. Broken bonds stay: their rest length d0 still sets the repulsion of
//! Eq. 1 ("ever-bonded pairs keep d0").

use crate::dim::Vector;
use serde::{Deserialize, Serialize};

/// One bond as seen from one of its particles (a view of the network's arrays).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BondEntry {
    /// The other particle.
    pub j: u32,
    /// Whether the spring is intact.
    pub intact: bool,
    /// Rest length d0 (m): the initial distance of the pair.
    pub d0: f64,
}

/// Entries of padding after the last bond of the per-bond arrays (first and second
/// particle 0, d0 = 0, spring off), so that the force kernel may load four bonds from any
/// start without reading past the arrays.
pub const BOND_PADDING: usize = 4;

/// A bond between particles `i < j` with rest length `d0` (m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bond {
    /// First particle (the smaller index).
    pub i: u32,
    /// Second particle.
    pub j: u32,
    /// Rest length d0 (m).
    pub d0: f64,
}

/// How a bond failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FailureMode {
    /// d > R_i + R_j (Eq. 3; 2R0 for one radius).
    Tension,
    /// d < γ·d0 (Eq. 4).
    Compression,
}

/// A record of one broken bond, as LAMMPS's BPM package logs them.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct BreakEvent {
    /// Index of the bond in [`BondNetwork::bonds`].
    pub bond: u32,
    /// Simulation time of the break (s), or the load step in quasi-static runs.
    pub time: f64,
    /// Failure mode.
    pub mode: FailureMode,
}

/// All bonds of a system: per-bond arrays plus a CSR row per particle.
#[derive(Clone, Debug)]
pub struct BondNetwork {
    /// The bonds, each once, with i < j, sorted by (i, j).
    pub bonds: Vec<Bond>,
    /// `bond_start[i]..bond_start[i + 1]` are the bonds whose first particle is i.
    pub bond_start: Vec<u32>,
    /// First particle of each bond, then `BOND_PADDING` (4) zeros.
    pub bi: Vec<u32>,
    /// Second particle of each bond, then padding.
    pub bj: Vec<u32>,
    /// Rest length d0 (m) of each bond, then padding.
    pub bd0: Vec<f64>,
    /// 1.0 while the spring is intact, 0.0 once broken (a factor of the spring force in
    /// the kernel), then padding.
    pub bspring: Vec<f64>,
    /// Tensile failure threshold of each bond on d² (m²): (R_i + R_j)², Eq. 3 (4R0² for
    /// one radius), or ((1 + ε_t)·d0)² under the bond-strain criterion (set by
    /// [`BondNetwork::set_tension_cut`]), then padding.
    pub bcut2: Vec<f64>,
    /// Radius of each particle (m): R0 for the monodisperse protocols. Two particles
    /// bond when closer than R_i + R_j, a bond fails in tension beyond it, and a pair that
    /// was never bonded repels from it on (Eq. 1 with d0 = R_i + R_j).
    pub radius: Vec<f64>,
    /// Row start of particle i in `nbr` and `code` (length N + 1).
    pub row_start: Vec<u32>,
    /// The other particle of each row entry, sorted within the row.
    pub nbr: Vec<u32>,
    /// Bond of each row entry, times two, plus one when the row's particle is the bond's
    /// second particle (its force then enters with the opposite sign); then
    /// `BOND_PADDING` (4) zeros.
    pub code: Vec<u32>,
    /// Number of broken bonds.
    pub n_broken: usize,
}

impl BondNetwork {
    /// Sets every bond's tensile threshold `bcut2` for the criterion of `params`
    /// ([`ModelParams::tension_cut2`]): Eq. 3 gives (R_i + R_j)², as [`Self::from_pairs`] does.
    pub fn set_tension_cut(&mut self, params: &crate::model::ModelParams) {
        for (b, bond) in self.bonds.iter().enumerate() {
            let contact = self.radius[bond.i as usize] + self.radius[bond.j as usize];
            self.bcut2[b] = params.tension_cut2(self.bd0[b], contact);
        }
    }

    /// Builds the network of particles of radii `radius` (m) from pairs (i, j, d0); the
    /// pairs may come in any order, each pair once.
    pub fn from_pairs(radius: Vec<f64>, pairs: &[(u32, u32, f64)]) -> Self {
        let n = radius.len();
        let mut bonds: Vec<Bond> = pairs
            .iter()
            .map(|&(a, b, d0)| Bond {
                i: a.min(b),
                j: a.max(b),
                d0,
            })
            .collect();
        bonds.sort_by_key(|b| (b.i, b.j));
        let mut bond_start = vec![0u32; n + 1];
        let mut row_start = vec![0u32; n + 1];
        for b in &bonds {
            bond_start[b.i as usize + 1] += 1;
            row_start[b.i as usize + 1] += 1;
            row_start[b.j as usize + 1] += 1;
        }
        for i in 0..n {
            bond_start[i + 1] += bond_start[i];
            row_start[i + 1] += row_start[i];
        }
        let m = row_start[n] as usize;
        let mut rows: Vec<(u32, u32)> = vec![(0, 0); m];
        let mut cursor = row_start.clone();
        for (bi, b) in bonds.iter().enumerate() {
            for (p, q, second) in [(b.i, b.j, 0u32), (b.j, b.i, 1u32)] {
                let e = cursor[p as usize] as usize;
                rows[e] = (q, 2 * bi as u32 + second);
                cursor[p as usize] += 1;
            }
        }
        for i in 0..n {
            rows[row_start[i] as usize..row_start[i + 1] as usize].sort_unstable();
        }
        let pad = BOND_PADDING;
        let mut bi: Vec<u32> = bonds.iter().map(|b| b.i).collect();
        let mut bj: Vec<u32> = bonds.iter().map(|b| b.j).collect();
        let mut bd0: Vec<f64> = bonds.iter().map(|b| b.d0).collect();
        let mut bspring = vec![1.0; bonds.len()];
        bi.extend(std::iter::repeat_n(0, pad));
        bj.extend(std::iter::repeat_n(0, pad));
        bd0.extend(std::iter::repeat_n(0.0, pad));
        bspring.extend(std::iter::repeat_n(0.0, pad));
        let mut bcut2: Vec<f64> = bonds
            .iter()
            .map(|b| {
                let c = radius[b.i as usize] + radius[b.j as usize];
                c * c
            })
            .collect();
        bcut2.extend(std::iter::repeat_n(0.0, pad));
        BondNetwork {
            bcut2,
            radius,
            bonds,
            bond_start,
            bi,
            bj,
            bd0,
            bspring,
            row_start,
            nbr: rows.iter().map(|r| r.0).collect(),
            code: rows
                .iter()
                .map(|r| r.1)
                .chain(std::iter::repeat_n(0, pad))
                .collect(),
            n_broken: 0,
        }
    }

    /// Builds the network of all pairs of `x` closer than `cutoff` (m) (normally 2R0),
    /// with rest length equal to their distance. Uses a cell list, O(N).
    pub fn from_positions<const D: usize>(x: &[Vector<D>], cutoff: f64) -> Self {
        let pairs = pairs_within(x, cutoff);
        Self::from_pairs(vec![0.5 * cutoff; x.len()], &pairs)
    }

    /// Builds the network of all pairs of `x` closer than R_i + R_j, with the particle
    /// radii `radius` (m) and rest length equal to their distance. O(N).
    pub fn from_positions_radii<const D: usize>(x: &[Vector<D>], radius: Vec<f64>) -> Self {
        let rmax = radius.iter().copied().fold(0.0, f64::max);
        let mut pairs = pairs_within(x, 2.0 * rmax);
        pairs.retain(|&(i, j, d)| d < radius[i as usize] + radius[j as usize]);
        Self::from_pairs(radius, &pairs)
    }

    /// The largest particle radius (m; 0 without particles).
    pub fn max_radius(&self) -> f64 {
        self.radius.iter().copied().fold(0.0, f64::max)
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

    /// The bonds whose first particle is i.
    #[inline(always)]
    pub fn owned_bonds(&self, i: usize) -> std::ops::Range<usize> {
        self.bond_start[i] as usize..self.bond_start[i + 1] as usize
    }

    /// Row entry `e`.
    #[inline]
    pub fn entry(&self, e: usize) -> BondEntry {
        let b = (self.code[e] >> 1) as usize;
        BondEntry {
            j: self.nbr[e],
            intact: self.bspring[b] != 0.0,
            d0: self.bd0[b],
        }
    }

    /// Whether particles i and j were ever bonded.
    #[inline]
    pub fn ever_bonded(&self, i: usize, j: usize) -> bool {
        self.nbr[self.row(i)].iter().any(|&k| k as usize == j)
    }

    /// Number of intact bonds of particle i.
    pub fn intact_degree(&self, i: usize) -> usize {
        self.code[self.row(i)]
            .iter()
            .filter(|&&c| self.bspring[(c >> 1) as usize] != 0.0)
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

    /// Breaks bond `b`. Returns false if it already was broken.
    pub fn break_bond(&mut self, b: usize) -> bool {
        if self.bspring[b] == 0.0 {
            return false;
        }
        self.bspring[b] = 0.0;
        self.n_broken += 1;
        true
    }

    /// Whether bond `b` is intact.
    pub fn bond_intact(&self, b: usize) -> bool {
        self.bspring[b] != 0.0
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

//! Contacts between pairs that were never bonded: a Verlet list with a skin, built from a
//! cell list and rebuilt only when some particle has moved more than half the skin since
//! the last build. Such pairs repel with reference distance 2R0 (Eq. 1).
//!
//! Rows are full (each pair appears for both particles), so forces are gathered per
//! particle without write conflicts.

use super::cells::{Boundary, CellList};
use super::network::BondNetwork;
use super::par::{CHUNK, MIN_TASK, SharedMut, chunk_range, n_chunks};
use crate::dim::Vector;
use rayon::prelude::*;

/// The Verlet list of never-bonded pairs within `cutoff + skin`.
#[derive(Clone, Debug)]
pub struct ContactList<const D: usize> {
    boundary: Boundary<D>,
    cutoff: f64,
    skin: f64,
    cells: CellList<D>,
    /// Row start of particle i in `neighbours` (length N + 1).
    pub row_start: Vec<u32>,
    /// Neighbour indices.
    pub neighbours: Vec<u32>,
    x_ref: Vec<Vector<D>>,
    counts: Vec<u32>,
    builds: u64,
    built: bool,
}

impl<const D: usize> ContactList<D> {
    /// A list for interaction range `cutoff` (m, normally 2R0) with the given `skin` (m).
    pub fn new(cutoff: f64, skin: f64) -> Self {
        Self::with_boundary(cutoff, skin, Boundary::Open)
    }

    /// A list in the given boundary (a periodic box uses minimum-image distances).
    pub fn with_boundary(cutoff: f64, skin: f64, boundary: Boundary<D>) -> Self {
        ContactList {
            boundary,
            cutoff,
            skin,
            cells: CellList::new(cutoff + skin, boundary),
            row_start: vec![0],
            neighbours: Vec::new(),
            x_ref: Vec::new(),
            counts: Vec::new(),
            builds: 0,
            built: false,
        }
    }

    /// How many times the list was built.
    pub fn builds(&self) -> u64 {
        self.builds
    }

    /// The neighbour range of particle i.
    #[inline(always)]
    pub fn row(&self, i: usize) -> std::ops::Range<usize> {
        self.row_start[i] as usize..self.row_start[i + 1] as usize
    }

    /// Rebuilds if never built or if a particle moved more than skin/2. Returns whether
    /// it rebuilt.
    pub fn update(&mut self, x: &[Vector<D>], net: &BondNetwork) -> bool {
        self.update_excluding(x, |i, j| net.ever_bonded(i, j))
    }

    /// Like [`ContactList::update`], leaving out the pairs for which `exclude(i, j)` holds.
    pub fn update_excluding(
        &mut self,
        x: &[Vector<D>],
        exclude: impl Fn(usize, usize) -> bool + Sync,
    ) -> bool {
        if self.built && x.len() == self.x_ref.len() {
            let half = 0.5 * self.skin;
            let h2 = half * half;
            let (xr, b) = (&self.x_ref, self.boundary);
            let moved = x
                .par_iter()
                .zip(xr.par_iter())
                .with_min_len(MIN_TASK * CHUNK)
                .any(|(a, r)| b.delta(r, a).norm_squared() > h2);
            if !moved {
                return false;
            }
        }
        self.build_excluding(x, exclude);
        true
    }

    /// Builds the list unconditionally.
    pub fn build(&mut self, x: &[Vector<D>], net: &BondNetwork) {
        self.build_excluding(x, |i, j| net.ever_bonded(i, j))
    }

    /// Builds the list unconditionally, leaving out pairs for which `exclude(i, j)` holds.
    pub fn build_excluding(
        &mut self,
        x: &[Vector<D>],
        exclude: impl Fn(usize, usize) -> bool + Sync,
    ) {
        let n = x.len();
        self.cells.build(x);
        let range = self.cutoff + self.skin;
        let r2max = range * range;
        let (cells, b) = (&self.cells, self.boundary);
        let candidates = |i: usize, f: &mut dyn FnMut(u32)| {
            let xi = x[i];
            cells.for_each_candidate(&xi, |j| {
                if j != i && b.delta(&xi, &x[j]).norm_squared() < r2max && !exclude(i, j) {
                    f(j as u32);
                }
            });
        };
        self.counts.resize(n, 0);
        self.counts
            .par_chunks_mut(CHUNK)
            .with_min_len(MIN_TASK)
            .enumerate()
            .for_each(|(c, cnt)| {
                for (k, i) in chunk_range(c, n).enumerate() {
                    let mut m = 0u32;
                    candidates(i, &mut |_| m += 1);
                    cnt[k] = m;
                }
            });
        self.row_start.resize(n + 1, 0);
        self.row_start[0] = 0;
        for i in 0..n {
            self.row_start[i + 1] = self.row_start[i] + self.counts[i];
        }
        let total = self.row_start[n] as usize;
        self.neighbours.resize(total, 0);
        let out = SharedMut(self.neighbours.as_mut_ptr());
        let rs = &self.row_start;
        (0..n_chunks(n))
            .into_par_iter()
            .with_min_len(MIN_TASK)
            .for_each(|c| {
                for i in chunk_range(c, n) {
                    let mut k = rs[i] as usize;
                    candidates(i, &mut |j| {
                        // SAFETY: row i spans rs[i]..rs[i + 1], counted by the same candidate
                        // enumeration above; rows of different particles are disjoint, and
                        // each particle belongs to exactly one chunk.
                        unsafe { *out.get().add(k) = j };
                        k += 1;
                    });
                    debug_assert_eq!(k, rs[i + 1] as usize);
                }
            });
        // Sort each row so that the gather order does not depend on the cell layout.
        let nb = SharedMut(self.neighbours.as_mut_ptr());
        (0..n_chunks(n))
            .into_par_iter()
            .with_min_len(MIN_TASK)
            .for_each(|c| {
                for i in chunk_range(c, n) {
                    let (s, e) = (rs[i] as usize, rs[i + 1] as usize);
                    // SAFETY: disjoint rows, as above.
                    let row = unsafe { std::slice::from_raw_parts_mut(nb.get().add(s), e - s) };
                    row.sort_unstable();
                }
            });
        self.x_ref.clear();
        self.x_ref.extend_from_slice(x);
        self.builds += 1;
        self.built = true;
    }
}

//! Contacts between pairs that were never bonded: a Verlet list with a skin, built from a
//! cell list and rebuilt only when some particle has moved more than half the skin since
//! the last build. Such pairs repel with reference distance 2R0 (Eq. 1).
//!
//! Rows are full (each pair appears for both particles), so forces are gathered per
//! particle without write conflicts.

use super::cells::{Boundary, CellCursor, CellList};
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
    chunk_rows: Vec<Vec<u32>>,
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
            chunk_rows: Vec::new(),
            builds: 0,
            built: false,
        }
    }

    /// The interaction range (m) the list was made for.
    pub fn cutoff(&self) -> f64 {
        self.cutoff
    }

    /// The Verlet skin (m).
    pub fn skin(&self) -> f64 {
        self.skin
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
            // Per chunk a plain loop (rayon's item-wise `any` polls a shared flag per item);
            // a system of one parallel task without rayon at all.
            let moved = if x.len() < MIN_TASK * CHUNK {
                self.chunk_moved(x, 0)
            } else {
                x.par_chunks(CHUNK)
                    .with_min_len(MIN_TASK)
                    .enumerate()
                    .any(|(c, xs)| self.chunk_moved(xs, c * CHUNK))
            };
            if !moved {
                return false;
            }
        }
        self.build_excluding(x, exclude);
        true
    }

    /// Whether a particle of `xs` (the positions of particles `start..start + xs.len()`)
    /// moved more than half the skin since the last build. The list must be built for
    /// at least that many particles.
    #[inline]
    pub(crate) fn chunk_moved(&self, xs: &[Vector<D>], start: usize) -> bool {
        let half = 0.5 * self.skin;
        let h2 = half * half;
        let xr = &self.x_ref[start..start + xs.len()];
        // The largest squared displacement, without an early exit: a branch-free loop the
        // compiler vectorises (the answer is the same).
        let max2 = match self.boundary {
            Boundary::Open => xs
                .iter()
                .zip(xr)
                .map(|(a, r)| (a - r).norm_squared())
                .fold(0.0, f64::max),
            b => xs
                .iter()
                .zip(xr)
                .map(|(a, r)| b.delta(r, a).norm_squared())
                .fold(0.0, f64::max),
        };
        max2 > h2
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
        self.build_rows(x, 0..usize::MAX, None, exclude)
    }

    /// Builds the rows of the particles of chunks `chunks` (the others' rows are left
    /// empty; a domain of a decomposition builds its own) over the particles `present`
    /// marks (all without it), leaving out the pairs for which `exclude(i, j)` holds.
    /// The positions at the build are kept for every particle.
    pub fn build_rows(
        &mut self,
        x: &[Vector<D>],
        chunks: std::ops::Range<usize>,
        present: Option<&[bool]>,
        exclude: impl Fn(usize, usize) -> bool + Sync,
    ) {
        let n = x.len();
        self.cells.build_masked(x, present);
        let range = self.cutoff + self.skin;
        let r2max = range * range;
        let (cells, b) = (&self.cells, self.boundary);
        // One pass: each chunk of particles collects its sorted rows into its own buffer
        // (kept between builds), then the buffers are copied into place.
        let nc = n_chunks(n);
        self.chunk_rows.resize_with(nc, Vec::new);
        self.counts.resize(n, 0);
        self.chunk_rows
            .par_iter_mut()
            .zip(self.counts.par_chunks_mut(CHUNK))
            .with_min_len(MIN_TASK)
            .enumerate()
            .for_each(|(c, (buf, cnt))| {
                buf.clear();
                if !chunks.contains(&c) {
                    cnt.iter_mut().for_each(|k| *k = 0);
                    return;
                }
                let mut cur = CellCursor::new();
                for (k, i) in chunk_range(c, n).enumerate() {
                    let start = buf.len();
                    let xi = x[i];
                    cells.for_each_candidate_with(&xi, &mut cur, |j| {
                        if j != i && b.delta(&xi, &x[j]).norm_squared() < r2max && !exclude(i, j) {
                            buf.push(j as u32);
                        }
                    });
                    // Sorted rows: the gather order does not depend on the cell layout.
                    buf[start..].sort_unstable();
                    cnt[k] = (buf.len() - start) as u32;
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
        self.chunk_rows[..nc]
            .par_iter()
            .with_min_len(MIN_TASK)
            .enumerate()
            .for_each(|(c, buf)| {
                let s = rs[c * CHUNK] as usize;
                debug_assert_eq!(s + buf.len(), rs[((c + 1) * CHUNK).min(n)] as usize);
                // SAFETY: chunk c's rows span rs[c·CHUNK]..rs[min((c+1)·CHUNK, n)], which is
                // exactly buf.len() entries; the chunks' spans are disjoint.
                unsafe { std::ptr::copy_nonoverlapping(buf.as_ptr(), out.get().add(s), buf.len()) };
            });
        self.x_ref.clear();
        self.x_ref.extend_from_slice(x);
        self.builds += 1;
        self.built = true;
    }
}

impl<const D: usize> ContactList<D> {
    /// Whether a particle of chunks `chunks` moved more than half the skin since the
    /// last build (true when never built).
    pub(crate) fn chunks_moved(&self, x: &[Vector<D>], chunks: std::ops::Range<usize>) -> bool {
        if !self.built || x.len() != self.x_ref.len() {
            return true;
        }
        let n = x.len();
        chunks.into_par_iter().with_min_len(MIN_TASK).any(|c| {
            let r = chunk_range(c, n);
            let s = r.start;
            self.chunk_moved(&x[r], s)
        })
    }

    /// The positions at the last build (m).
    pub(crate) fn x_ref_mut(&mut self) -> &mut Vec<Vector<D>> {
        &mut self.x_ref
    }
}

/// The evolving part of a [`ContactList`], as plain data for checkpoints: the rows, the
/// positions at the last build and the build count. The cell list and the build buffers
/// are scratch, remade at every build.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct ContactState {
    /// Row starts (length N + 1; `[0]` before the first build).
    pub row_start: Vec<u32>,
    /// Neighbour indices.
    pub neighbours: Vec<u32>,
    /// Positions at the last build (m), D values per particle.
    pub x_ref: Vec<f64>,
    /// Builds so far.
    pub builds: u64,
    /// Whether the list was ever built.
    pub built: bool,
}

impl<const D: usize> ContactList<D> {
    /// The list's evolving state.
    pub fn state(&self) -> ContactState {
        ContactState {
            row_start: self.row_start.clone(),
            neighbours: self.neighbours.clone(),
            x_ref: self.x_ref.iter().flat_map(|p| p.iter().copied()).collect(),
            builds: self.builds,
            built: self.built,
        }
    }

    /// Puts back a state of [`ContactList::state`] for `n` particles; an error names
    /// what does not fit.
    pub fn restore(&mut self, s: &ContactState, n: usize) -> Result<(), String> {
        if s.built {
            if s.row_start.len() != n + 1 || s.x_ref.len() != n * D {
                return Err(format!(
                    "contacts: rows for {} particles and {} reference coordinates, for {n} particles in {D}D",
                    s.row_start.len().saturating_sub(1),
                    s.x_ref.len()
                ));
            }
            if s.row_start.windows(2).any(|w| w[0] > w[1])
                || s.row_start[n] as usize != s.neighbours.len()
                || s.neighbours.iter().any(|&j| j as usize >= n)
            {
                return Err("contacts: the rows are not a valid list".into());
            }
        }
        self.row_start.clone_from(&s.row_start);
        self.neighbours.clone_from(&s.neighbours);
        self.x_ref.clear();
        self.x_ref.extend(
            s.x_ref
                .chunks_exact(D)
                .map(|c| Vector::<D>::from_fn(|k, _| c[k])),
        );
        self.builds = s.builds;
        self.built = s.built;
        Ok(())
    }
}

//! Deterministic parallel helpers. Work is split into chunks of a fixed size that does
//! not depend on the number of threads, and partial results are combined in chunk order,
//! so every result is bitwise identical for any thread count.

use rayon::prelude::*;
use std::ops::Range;

/// Particles per chunk of parallel work. Fixed, so that results do not depend on threads.
pub const CHUNK: usize = 1024;

/// Fewest chunks per parallel task: a system of fewer than `MIN_TASK` chunks runs on the
/// calling thread alone, without waking another (whose cost, several microseconds per
/// parallel loop, would exceed the work of a small system). Results do not depend on it.
pub const MIN_TASK: usize = 4;

/// Number of chunks covering `n` items.
pub fn n_chunks(n: usize) -> usize {
    n.div_ceil(CHUNK)
}

/// The index range of chunk `c` of `n` items.
pub fn chunk_range(c: usize, n: usize) -> Range<usize> {
    c * CHUNK..((c + 1) * CHUNK).min(n)
}

/// Sums `K` quantities over `n` items: `f` maps a chunk's index range to its partial sums,
/// which are added in chunk order. `partials` is reused scratch (it only grows).
pub fn chunked_sum<const K: usize>(
    n: usize,
    partials: &mut Vec<[f64; K]>,
    f: impl Fn(Range<usize>) -> [f64; K] + Sync + Send,
) -> [f64; K] {
    let nc = n_chunks(n);
    partials.resize(nc, [0.0; K]);
    partials[..nc]
        .par_iter_mut()
        .with_min_len(MIN_TASK)
        .enumerate()
        .for_each(|(c, p)| *p = f(chunk_range(c, n)));
    let mut total = [0.0; K];
    for p in &partials[..nc] {
        for k in 0..K {
            total[k] += p[k];
        }
    }
    total
}

/// Maximum of a per-item quantity (order-independent, hence deterministic).
pub fn par_max(n: usize, f: impl Fn(usize) -> f64 + Sync + Send) -> f64 {
    (0..n)
        .into_par_iter()
        .with_min_len(MIN_TASK * CHUNK)
        .map(f)
        .reduce(|| 0.0, f64::max)
}

/// A raw pointer that may be shared between threads, for writes to disjoint index ranges
/// (CSR rows that each thread owns). Every use documents why the ranges are disjoint.
pub(crate) struct SharedMut<T>(pub *mut T);
// Copy for any T (a derive would ask T: Copy).
impl<T> Clone for SharedMut<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for SharedMut<T> {}
unsafe impl<T> Send for SharedMut<T> {}
unsafe impl<T> Sync for SharedMut<T> {}

impl<T> SharedMut<T> {
    /// The pointer. A method (rather than the field) so that closures capture the whole
    /// `Send` wrapper.
    #[inline(always)]
    pub(crate) fn get(self) -> *mut T {
        self.0
    }
}

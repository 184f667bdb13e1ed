//! Hashed cell lists for neighbour search, in open space or in a periodic box.
//!
//! Cells are cubes of side `cell_size`. In open space the cell coordinates are hashed into
//! a table of about 2N buckets, so that particles flying far apart (a debris cloud) never
//! make the grid large. In a periodic box the cells tile the box and wrap. Either way the
//! neighbouring buckets of a cell are deduplicated, so a pair is never visited twice.
//! All buffers are kept between builds: a rebuild allocates only when N grows.

use crate::dim::Vector;

/// The boundary of a neighbour search: open space, or a periodic box `[0, L)` per axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Boundary<const D: usize> {
    /// No periodicity.
    Open,
    /// Periodic box with side lengths L (m), origin at 0.
    Periodic(Vector<D>),
}

impl<const D: usize> Boundary<D> {
    /// Displacement `b − a` (m), with the minimum-image convention in a periodic box.
    #[inline(always)]
    pub fn delta(&self, a: &Vector<D>, b: &Vector<D>) -> Vector<D> {
        let mut d = b - a;
        if let Boundary::Periodic(l) = self {
            for k in 0..D {
                // round(t) as a truncating conversion of t ± ½ (f64::round is a libm call
                // on baseline x86-64).
                let t = d[k] / l[k];
                d[k] -= l[k] * ((t + 0.5f64.copysign(t)) as i64 as f64);
            }
        }
        d
    }
}

/// A cell list over a set of points. Build with [`CellList::build`], query with
/// [`CellList::for_each_candidate`].
#[derive(Clone, Debug)]
pub struct CellList<const D: usize> {
    cell_size: f64,
    boundary: Boundary<D>,
    /// Cells per axis in a periodic box.
    dims: [i64; D],
    /// Bucket count minus one (a power of two minus one) in open space.
    mask: usize,
    n_buckets: usize,
    origin: Vector<D>,
    bucket_start: Vec<u32>,
    items: Vec<u32>,
    bucket_of: Vec<u32>,
    builds: u64,
}

const HASH: [u64; 3] = [
    0x9E37_79B9_7F4A_7C15,
    0xC2B2_AE3D_27D4_EB4F,
    0x1656_67B1_9E37_79F9,
];

impl<const D: usize> CellList<D> {
    /// An empty cell list with cells of side `cell_size` (m), which must be at least the
    /// largest query radius.
    pub fn new(cell_size: f64, boundary: Boundary<D>) -> Self {
        assert!(cell_size > 0.0 && cell_size.is_finite());
        let mut dims = [1i64; D];
        if let Boundary::Periodic(l) = boundary {
            for k in 0..D {
                dims[k] = ((l[k] / cell_size).floor() as i64).max(1);
            }
        }
        CellList {
            cell_size,
            boundary,
            dims,
            mask: 0,
            n_buckets: 0,
            origin: Vector::<D>::zeros(),
            bucket_start: Vec::new(),
            items: Vec::new(),
            bucket_of: Vec::new(),
            builds: 0,
        }
    }

    /// The cell side (m).
    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }

    /// The boundary this list was made for.
    pub fn boundary(&self) -> Boundary<D> {
        self.boundary
    }

    #[inline(always)]
    fn cell_of(&self, x: &Vector<D>) -> [i64; D] {
        let mut c = [0i64; D];
        match self.boundary {
            Boundary::Open => {
                for k in 0..D {
                    c[k] = ((x[k] - self.origin[k]) / self.cell_size).floor() as i64;
                }
            }
            Boundary::Periodic(l) => {
                for k in 0..D {
                    let w = x[k] - l[k] * (x[k] / l[k]).floor();
                    c[k] = ((w / l[k] * self.dims[k] as f64) as i64).clamp(0, self.dims[k] - 1);
                }
            }
        }
        c
    }

    #[inline(always)]
    fn bucket(&self, c: &[i64; D]) -> usize {
        match self.boundary {
            Boundary::Open => {
                let mut h = 0u64;
                for k in 0..D {
                    h ^= (c[k] as u64).wrapping_mul(HASH[k]);
                }
                ((h ^ (h >> 29)) as usize) & self.mask
            }
            Boundary::Periodic(_) => {
                let mut idx = 0i64;
                for k in 0..D {
                    let w = c[k].rem_euclid(self.dims[k]);
                    idx = idx * self.dims[k] + w;
                }
                idx as usize
            }
        }
    }

    /// Sorts the points `x` into cells (counting sort; allocation-free once sized).
    pub fn build(&mut self, x: &[Vector<D>]) {
        self.build_masked(x, None)
    }

    /// Sorts the points `x` for which `mask` holds (all without a mask) into cells; the
    /// others are in no cell.
    pub fn build_masked(&mut self, x: &[Vector<D>], mask: Option<&[bool]>) {
        let n = x.len();
        let keep = |i: usize| mask.is_none_or(|m| m[i]);
        self.builds += 1;
        match self.boundary {
            Boundary::Open => {
                self.n_buckets = (2 * n).next_power_of_two().max(16);
                self.mask = self.n_buckets - 1;
                let mut lo = Vector::<D>::repeat(f64::INFINITY);
                for (i, p) in x.iter().enumerate() {
                    if !keep(i) {
                        continue;
                    }
                    for k in 0..D {
                        lo[k] = lo[k].min(p[k]);
                    }
                }
                self.origin = if lo[0].is_finite() {
                    lo
                } else {
                    Vector::<D>::zeros()
                };
            }
            Boundary::Periodic(_) => {
                self.n_buckets = self.dims.iter().product::<i64>() as usize;
            }
        }
        self.bucket_start.clear();
        self.bucket_start.resize(self.n_buckets + 1, 0);
        self.bucket_of.resize(n, 0);
        for (i, p) in x.iter().enumerate() {
            if !keep(i) {
                self.bucket_of[i] = u32::MAX;
                continue;
            }
            let b = self.bucket(&self.cell_of(p));
            self.bucket_of[i] = b as u32;
            self.bucket_start[b + 1] += 1;
        }
        for b in 0..self.n_buckets {
            self.bucket_start[b + 1] += self.bucket_start[b];
        }
        self.items.resize(n, 0);
        // Fill in increasing particle order, so that each bucket lists its particles sorted.
        let mut cursor = std::mem::take(&mut self.bucket_start);
        for i in 0..n {
            let b = self.bucket_of[i];
            if b == u32::MAX {
                continue;
            }
            let b = b as usize;
            self.items[cursor[b] as usize] = i as u32;
            cursor[b] += 1;
        }
        // Shift back: cursor[b] now holds the end of bucket b, which is the start of b + 1.
        for b in (1..=self.n_buckets).rev() {
            cursor[b] = cursor[b - 1];
        }
        cursor[0] = 0;
        self.bucket_start = cursor;
    }

    /// Calls `f(j)` for every point j in the cells around `xi` (the cell of `xi` and its
    /// 3^D − 1 neighbours), each at most once. The caller filters by distance.
    #[inline]
    pub fn for_each_candidate(&self, xi: &Vector<D>, f: impl FnMut(usize)) {
        let mut cur = CellCursor::new();
        self.for_each_candidate_with(xi, &mut cur, f)
    }

    /// Like [`CellList::for_each_candidate`], reusing the neighbour buckets of the last
    /// cell that `cur` saw when `xi` lies in the same cell (spatially sorted particles
    /// mostly do): the 3^D bucket hashes and their deduplication are then skipped.
    #[inline]
    pub fn for_each_candidate_with(
        &self,
        xi: &Vector<D>,
        cur: &mut CellCursor<D>,
        mut f: impl FnMut(usize),
    ) {
        let c = self.cell_of(xi);
        if !cur.valid || cur.cell != c || cur.build != self.builds {
            self.neighbour_buckets(&c, cur);
        }
        for &b in &cur.buckets[..cur.nb] {
            let (s, e) = (
                self.bucket_start[b] as usize,
                self.bucket_start[b + 1] as usize,
            );
            for &j in &self.items[s..e] {
                f(j as usize);
            }
        }
    }

    /// The distinct buckets of cell `c` and its neighbours, into `cur`.
    fn neighbour_buckets(&self, c: &[i64; D], cur: &mut CellCursor<D>) {
        let total = 3usize.pow(D as u32);
        let mut nb = 0;
        // Deduplication: a 64-bit filter on the bucket's low bits, and a linear search
        // only on a filter hit (hash collisions among 27 neighbours are rare).
        let mut seen = 0u64;
        let mut push = |b: usize, buckets: &mut [usize; 27]| {
            let bit = 1u64 << (b & 63);
            if seen & bit != 0 && buckets[..nb].contains(&b) {
                return;
            }
            seen |= bit;
            buckets[nb] = b;
            nb += 1;
        };
        match self.boundary {
            Boundary::Periodic(_) => {
                // Wrapped neighbour coordinates per axis, without integer division.
                let mut w = [[0i64; 3]; D];
                for k in 0..D {
                    for (o, slot) in w[k].iter_mut().enumerate() {
                        let mut v = c[k] + o as i64 - 1;
                        if v < 0 {
                            v += self.dims[k];
                        } else if v >= self.dims[k] {
                            v -= self.dims[k];
                        }
                        *slot = v;
                    }
                }
                for m in 0..total {
                    let mut r = m;
                    let mut idx = 0i64;
                    for k in 0..D {
                        idx = idx * self.dims[k] + w[k][r % 3];
                        r /= 3;
                    }
                    push(idx as usize, &mut cur.buckets);
                }
            }
            Boundary::Open => {
                // The hash is an XOR of one term per axis (see `bucket`): 3 terms per axis
                // make all 3^D neighbours.
                let mut t = [[0u64; 3]; D];
                for k in 0..D {
                    for (o, slot) in t[k].iter_mut().enumerate() {
                        *slot = ((c[k] + o as i64 - 1) as u64).wrapping_mul(HASH[k]);
                    }
                }
                for m in 0..total {
                    let mut r = m;
                    let mut h = 0u64;
                    for tk in &t {
                        h ^= tk[r % 3];
                        r /= 3;
                    }
                    push(((h ^ (h >> 29)) as usize) & self.mask, &mut cur.buckets);
                }
            }
        }
        cur.nb = nb;
        cur.cell = *c;
        cur.build = self.builds;
        cur.valid = true;
    }
}

/// The neighbour buckets of the last cell visited (see
/// [`CellList::for_each_candidate_with`]); one per thread or chunk.
#[derive(Clone, Copy, Debug)]
pub struct CellCursor<const D: usize> {
    cell: [i64; D],
    buckets: [usize; 27],
    nb: usize,
    build: u64,
    valid: bool,
}

impl<const D: usize> CellCursor<D> {
    /// An empty cursor.
    pub fn new() -> Self {
        CellCursor {
            cell: [0; D],
            buckets: [0; 27],
            nb: 0,
            build: 0,
            valid: false,
        }
    }
}

impl<const D: usize> Default for CellCursor<D> {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn brute<const D: usize>(x: &[Vector<D>], b: Boundary<D>, r: f64) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for i in 0..x.len() {
            for j in i + 1..x.len() {
                if b.delta(&x[i], &x[j]).norm() < r {
                    v.push((i, j));
                }
            }
        }
        v
    }

    fn cells<const D: usize>(x: &[Vector<D>], b: Boundary<D>, r: f64) -> Vec<(usize, usize)> {
        let mut cl = CellList::new(r, b);
        cl.build(x);
        let mut v = Vec::new();
        for i in 0..x.len() {
            cl.for_each_candidate(&x[i], |j| {
                if j > i && b.delta(&x[i], &x[j]).norm() < r {
                    v.push((i, j));
                }
            });
        }
        v.sort();
        v
    }

    fn check<const D: usize>() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let l = 10.0;
        let x: Vec<Vector<D>> = (0..400)
            .map(|_| Vector::<D>::from_fn(|_, _| rng.random_range(0.0..l)))
            .collect();
        for b in [Boundary::Open, Boundary::Periodic(Vector::<D>::repeat(l))] {
            for r in [0.7, 1.3, 4.0] {
                assert_eq!(cells(&x, b, r), brute(&x, b, r), "{b:?} r={r}");
            }
        }
        // Far-flung points (debris) in open space.
        let mut y = x.clone();
        y[3] *= 1e6;
        y[5] *= -1e5;
        assert_eq!(
            cells(&y, Boundary::Open, 1.0),
            brute(&y, Boundary::Open, 1.0)
        );
    }

    #[test]
    fn cell_list_finds_exactly_the_brute_force_pairs_2d() {
        check::<2>();
    }

    #[test]
    fn cell_list_finds_exactly_the_brute_force_pairs_3d() {
        check::<3>();
    }
}

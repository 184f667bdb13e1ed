//! Three-body bond-angle springs, a model option beyond the paper (Keating-type): for
//! every pair of intact bonds (i, j) and (i, k) that share particle i,
//! V_A = K·(cos θ_jik − cos θ⁰_jik)², K = κ·β·R0³ (J), with θ⁰ the angle of the packing
//! at rest. They need no rotational degrees of freedom, are zero (with zero force) at
//! rest, and vanish with either bond; a broken bond's angles move their energy to the
//! ledger's `dissipated` term, as the spring's does.
//!
//! Like the bonds, the angles are evaluated in two stages without write conflicts: a
//! chunk of particles computes the forces of the angles whose centre it holds (stage 1),
//! and every particle then sums the forces of the angles it takes part in, in a fixed
//! order (stage 2), so results do not depend on the thread count.

use super::network::BondNetwork;
use super::simd::{F2, Lanes};
use crate::dim::Vector;

/// The angles of a bond network, sorted by their centre particle.
#[derive(Clone, Debug, Default)]
pub struct AngleList {
    /// Centre particle i of each angle.
    pub centre: Vec<u32>,
    /// The two other particles j, k.
    pub ends: Vec<[u32; 2]>,
    /// The two bonds (i, j) and (i, k).
    pub bonds: Vec<[u32; 2]>,
    /// cos θ⁰ at rest.
    pub cos0: Vec<f64>,
    /// `start[i]..start[i + 1]` are the angles centred on particle i.
    pub start: Vec<u32>,
    /// `row_start[p]..row_start[p + 1]` index `entries` of particle p.
    pub row_start: Vec<u32>,
    /// Angle × 3 + role (0: centre, 1: first end, 2: second end) of each particle's
    /// angles, in angle order.
    pub entries: Vec<u32>,
    /// `own_at[p]`: where in `entries` particle p's own angles (role 0, the contiguous
    /// angles `start[p]..start[p + 1]`) begin.
    pub own_at: Vec<u32>,
    /// `bond_start[b]..bond_start[b + 1]` index `bond_angles` of bond b.
    pub bond_start: Vec<u32>,
    /// The angles of each bond.
    pub bond_angles: Vec<u32>,
}

impl AngleList {
    /// Every pair of bonds sharing a particle of `network` at positions `x` (m).
    pub fn build<const D: usize>(x: &[Vector<D>], network: &BondNetwork) -> Self {
        let n = x.len();
        let mut a = AngleList {
            start: vec![0; n + 1],
            ..Default::default()
        };
        for i in 0..n {
            let row = network.row(i);
            for e1 in row.clone() {
                for e2 in e1 + 1..row.end {
                    let (j, k) = (network.nbr[e1], network.nbr[e2]);
                    let (b1, b2) = (network.code[e1] >> 1, network.code[e2] >> 1);
                    let u = x[j as usize] - x[i];
                    let w = x[k as usize] - x[i];
                    a.centre.push(i as u32);
                    a.ends.push([j, k]);
                    a.bonds.push([b1, b2]);
                    a.cos0.push(u.dot(&w) / (u.norm() * w.norm()));
                }
            }
            a.start[i + 1] = a.centre.len() as u32;
        }
        // Each particle's entries, in angle order.
        let mut count = vec![0u32; n + 1];
        for (c, e) in a.centre.iter().zip(&a.ends) {
            for p in [*c, e[0], e[1]] {
                count[p as usize + 1] += 1;
            }
        }
        for p in 0..n {
            count[p + 1] += count[p];
        }
        a.row_start = count.clone();
        a.entries = vec![0; count[n] as usize];
        for (ang, (c, e)) in a.centre.iter().zip(&a.ends).enumerate() {
            for (role, p) in [*c, e[0], e[1]].into_iter().enumerate() {
                let slot = &mut count[p as usize];
                a.entries[*slot as usize] = 3 * ang as u32 + role as u32;
                *slot += 1;
            }
        }
        a.own_at = (0..n)
            .map(|p| {
                let row = a.row_start[p] as usize..a.row_start[p + 1] as usize;
                let before = a.entries[row.clone()]
                    .iter()
                    .take_while(|&&code| code / 3 < a.start[p])
                    .count();
                (row.start + before) as u32
            })
            .collect();
        let nb = network.bonds.len();
        let mut bs = vec![0u32; nb + 1];
        for b in &a.bonds {
            bs[b[0] as usize + 1] += 1;
            bs[b[1] as usize + 1] += 1;
        }
        for b in 0..nb {
            bs[b + 1] += bs[b];
        }
        a.bond_start = bs.clone();
        a.bond_angles = vec![0; bs[nb] as usize];
        for (ang, b) in a.bonds.iter().enumerate() {
            for &bb in b {
                let slot = &mut bs[bb as usize];
                a.bond_angles[*slot as usize] = ang as u32;
                *slot += 1;
            }
        }
        a
    }

    /// Number of angles.
    pub fn len(&self) -> usize {
        self.centre.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.centre.is_empty()
    }

    /// Number of angles particle `p` takes part in.
    pub fn count_of(&self, p: usize) -> usize {
        (self.row_start[p + 1] - self.row_start[p]) as usize
    }

    /// A bound on the stiffness (N/m) the angles of particle `p` add to its Gershgorin row:
    /// the Hessian of K(c − c0)² near rest is 2K∇c∇cᵀ with |∇c| ≤ 2/d for each of the
    /// three particles (d: the shorter rest length of the angle's bonds), so the row sum is
    /// at most 2K·(2/d)·(6/d) = 24K/d² per angle.
    pub fn stiffness_bound(&self, p: usize, net: &BondNetwork, k_angle: f64) -> f64 {
        self.entries[self.row_start[p] as usize..self.row_start[p + 1] as usize]
            .iter()
            .map(|&code| {
                let [b1, b2] = self.bonds[(code / 3) as usize];
                let d = net.bd0[b1 as usize].min(net.bd0[b2 as usize]);
                24.0 * k_angle / (d * d)
            })
            .sum()
    }

    /// The angles of bond `b`.
    pub fn of_bond(&self, b: usize) -> &[u32] {
        if self.bond_start.is_empty() {
            return &[];
        }
        &self.bond_angles[self.bond_start[b] as usize..self.bond_start[b + 1] as usize]
    }

    /// Energy (J) and the forces on the two ends (N) of angle `a` at positions `x`, with
    /// K = κβR0³ (J); the centre's force is minus their sum. Zero when a bond is broken.
    #[inline]
    pub fn eval<const D: usize>(
        &self,
        a: usize,
        x: &[Vector<D>],
        net: &BondNetwork,
        k_angle: f64,
    ) -> (f64, Vector<D>, Vector<D>) {
        let [b1, b2] = self.bonds[a];
        if net.bspring[b1 as usize] == 0.0 || net.bspring[b2 as usize] == 0.0 {
            return (0.0, Vector::<D>::zeros(), Vector::<D>::zeros());
        }
        let i = self.centre[a] as usize;
        let [j, k] = self.ends[a];
        let u = x[j as usize] - x[i];
        let w = x[k as usize] - x[i];
        let (lu, lw) = (u.norm(), w.norm());
        let inv = 1.0 / (lu * lw);
        let c = u.dot(&w) * inv;
        let dc = c - self.cos0[a];
        // ∂c/∂u = w/(|u||w|) − c·u/|u|², ∂c/∂w likewise; F = −2K(c − c0)·∂c/∂x.
        let g = -2.0 * k_angle * dc;
        let fj = (w * inv - u * (c / (lu * lu))) * g;
        let fk = (u * inv - w * (c / (lw * lw))) * g;
        (k_angle * dc * dc, fj, fk)
    }

    /// Stage 1 for the centres in `range`: the end forces of their angles into `buf`
    /// (2·D values per angle: first end, then second end); returns their energy (J).
    /// Computes [`AngleList::eval`] for `L::N` angles at a time (AVX2 with `avx2`, which
    /// the CPU must support; SSE2 otherwise), with the same IEEE operations in the same
    /// order, so the results are identical to it.
    pub fn forces_chunk<const D: usize>(
        &self,
        range: std::ops::Range<usize>,
        x: &[Vector<D>],
        net: &BondNetwork,
        k_angle: f64,
        buf: &mut [f64],
        avx2: bool,
    ) -> f64 {
        let angles = self.start[range.start] as usize..self.start[range.end] as usize;
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: the caller has detected AVX2.
            return unsafe { self.forces_avx2(angles, x, net, k_angle, buf) };
        }
        let _ = avx2;
        self.forces_lanes::<D, F2>(angles, x, net, k_angle, buf)
    }

    /// [`AngleList::forces_lanes`] with four AVX2 lanes.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn forces_avx2<const D: usize>(
        &self,
        angles: std::ops::Range<usize>,
        x: &[Vector<D>],
        net: &BondNetwork,
        k_angle: f64,
        buf: &mut [f64],
    ) -> f64 {
        self.forces_lanes::<D, super::simd::F4>(angles, x, net, k_angle, buf)
    }

    /// The end forces and energies of `angles` into `buf` (from its start), `L::N` at a
    /// time: nalgebra's order of [`AngleList::eval`] (|u| = √(u₀u₀ + u₁u₁ [+ u₂u₂]), the
    /// dot product likewise), and a broken angle's forces and energy exactly zero.
    #[inline(always)]
    fn forces_lanes<const D: usize, L: Lanes>(
        &self,
        angles: std::ops::Range<usize>,
        x: &[Vector<D>],
        net: &BondNetwork,
        k_angle: f64,
        buf: &mut [f64],
    ) -> f64 {
        let g2 = -2.0 * k_angle;
        let mut e = 0.0;
        let mut a = angles.start;
        while a < angles.end {
            let len = (angles.end - a).min(L::N);
            // Dead lanes repeat the last live angle; their results are not used.
            let mut ub = [[0.0f64; 4]; D];
            let mut wb = [[0.0f64; 4]; D];
            let mut c0 = [0.0f64; 4];
            for m in 0..L::N {
                let q = a + m.min(len - 1);
                let xi = &x[self.centre[q] as usize];
                let [j, k] = self.ends[q];
                let (xj, xk) = (&x[j as usize], &x[k as usize]);
                for c in 0..D {
                    ub[c][m] = xj[c] - xi[c];
                    wb[c][m] = xk[c] - xi[c];
                }
                c0[m] = self.cos0[q];
            }
            let u: [L; D] = std::array::from_fn(|c| L::from_fn(|m| ub[c][m]));
            let w: [L; D] = std::array::from_fn(|c| L::from_fn(|m| wb[c][m]));
            let (mut uu, mut ww, mut uw) = (u[0].mul(u[0]), w[0].mul(w[0]), u[0].mul(w[0]));
            for c in 1..D {
                uu = uu.add(u[c].mul(u[c]));
                ww = ww.add(w[c].mul(w[c]));
                uw = uw.add(u[c].mul(w[c]));
            }
            let (lu, lw) = (uu.sqrt(), ww.sqrt());
            let inv = L::splat(1.0).div(lu.mul(lw));
            let cth = uw.mul(inv);
            let dc = cth.sub(L::from_fn(|m| c0[m]));
            let g = L::splat(g2).mul(dc);
            let (su, sw) = (cth.div(lu.mul(lu)), cth.div(lw.mul(lw)));
            let mut fj = [[0.0f64; 4]; D];
            let mut fk = [[0.0f64; 4]; D];
            for c in 0..D {
                w[c].mul(inv).sub(u[c].mul(su)).mul(g).store(&mut fj[c]);
                u[c].mul(inv).sub(w[c].mul(sw)).mul(g).store(&mut fk[c]);
            }
            let mut en = [0.0f64; 4];
            L::splat(k_angle).mul(dc).mul(dc).store(&mut en);
            for m in 0..len {
                let qa = a + m;
                let [b1, b2] = self.bonds[qa];
                let o = 2 * D * (qa - angles.start);
                let out = &mut buf[o..o + 2 * D];
                // A broken angle adds nothing to `e` (the scalar path's + 0.0 is exact:
                // `e` is a sum of non-negative energies, never −0).
                if net.bspring[b1 as usize] == 0.0 || net.bspring[b2 as usize] == 0.0 {
                    out.fill(0.0);
                } else {
                    for c in 0..D {
                        out[c] = fj[c][m];
                        out[D + c] = fk[c][m];
                    }
                    e += en[m];
                }
            }
            a += len;
        }
        e
    }

    /// The index range of `buf` (all angles' end forces) that the centres in `range` own.
    pub fn buf_range<const D: usize>(
        &self,
        range: std::ops::Range<usize>,
    ) -> std::ops::Range<usize> {
        2 * D * self.start[range.start] as usize..2 * D * self.start[range.end] as usize
    }

    /// Stage 2 for the particles in `range`: adds each one's angle forces from `buf` (all
    /// angles) to `fs` (the chunk's forces, from `range.start`), in angle order: the
    /// angles where the particle is an end with a lower centre, its own angles (a
    /// contiguous block of `buf`), then the ends with a higher centre.
    pub fn gather_chunk<const D: usize>(
        &self,
        range: std::ops::Range<usize>,
        buf: &[f64],
        fs: &mut [Vector<D>],
    ) {
        // An end's force: the angle's first (role 1) or second (role 2) D values.
        let add_ends = |f: &mut Vector<D>, codes: &[u32]| {
            for &code in codes {
                let o = 2 * D * (code / 3) as usize + D * (code % 3 - 1) as usize;
                let v = &buf[o..o + D];
                for c in 0..D {
                    f[c] += v[c];
                }
            }
        };
        for (p, f) in range.zip(fs.iter_mut()) {
            let (r0, own, r1) = (
                self.row_start[p] as usize,
                self.own_at[p] as usize,
                self.row_start[p + 1] as usize,
            );
            let mine = (self.start[p + 1] - self.start[p]) as usize;
            add_ends(f, &self.entries[r0..own]);
            let block = &buf[2 * D * self.start[p] as usize..2 * D * self.start[p + 1] as usize];
            for v in block.chunks_exact(2 * D) {
                for c in 0..D {
                    f[c] -= v[c] + v[D + c];
                }
            }
            add_ends(f, &self.entries[own + mine..r1]);
        }
    }
}

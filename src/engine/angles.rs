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
    pub fn forces_chunk<const D: usize>(
        &self,
        range: std::ops::Range<usize>,
        x: &[Vector<D>],
        net: &BondNetwork,
        k_angle: f64,
        buf: &mut [f64],
    ) -> f64 {
        let (a0, a1) = (
            self.start[range.start] as usize,
            self.start[range.end] as usize,
        );
        let mut e = 0.0;
        for (a, out) in (a0..a1).zip(buf.chunks_exact_mut(2 * D)) {
            let (ea, fj, fk) = self.eval(a, x, net, k_angle);
            e += ea;
            out[..D].copy_from_slice(fj.as_slice());
            out[D..].copy_from_slice(fk.as_slice());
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
    /// angles) to `fs` (the chunk's forces, from `range.start`).
    pub fn gather_chunk<const D: usize>(
        &self,
        range: std::ops::Range<usize>,
        buf: &[f64],
        fs: &mut [Vector<D>],
    ) {
        for (p, f) in range.zip(fs.iter_mut()) {
            for &code in &self.entries[self.row_start[p] as usize..self.row_start[p + 1] as usize] {
                let (a, role) = ((code / 3) as usize, code % 3);
                let o = 2 * D * a;
                let end = |s: usize| Vector::<D>::from_fn(|c, _| buf[o + s + c]);
                match role {
                    0 => *f -= end(0) + end(D),
                    1 => *f += end(0),
                    _ => *f += end(D),
                }
            }
        }
    }
}

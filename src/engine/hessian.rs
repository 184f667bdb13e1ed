//! The exact Hessian of the model's energy (Eqs. 1-2 and the bond-angle springs), as
//! blocks of D×D second derivatives, for the Newton relaxation ([`super::newton`]).
//!
//! A central pair potential V(r) with r = |x_j − x_i| has the pair stiffness
//! K = c·I + (V'' − c)·n nᵀ (N/m), c = V'/r, n = (x_j − x_i)/r, and adds K to the
//! diagonal blocks of i and j and −K to their coupling block. The three terms:
//! - the spring of an intact bond (Eq. 2): c = k(1 − d0/r), V'' = k = 2βR0;
//! - the repulsion (Eq. 1 from an onset D0: λ·d0 for a pair that was bonded, R_i + R_j
//!   for a never-bonded contact), for r < D0, with q = (D0/r)⁶:
//!   c = 12αR0³·(q − q²)/r², V'' = 12αR0³·(13q² − 7q)/r²;
//! - a bond-angle spring V = K(cos θ − cos θ⁰)² on bonds u = x_j − x_i, w = x_k − x_i:
//!   2K[∇c ∇cᵀ + (c − c⁰)·∇²c], with the second derivatives of c = u·w/(|u||w|) in
//!   [`angle_blocks`].
//!
//! Everything here is the derivative of the energies that [`super::kernel`] and
//! [`super::angles`] evaluate; tests/newton.rs checks each term against finite
//! differences of the forces in 2D and 3D.

use super::angles::AngleList;
use super::network::BondNetwork;
use crate::dim::Vector;
use crate::model::PairKernel;
use nalgebra::SMatrix;

/// A D×D block of second derivatives (N/m).
pub type Block<const D: usize> = SMatrix<f64, D, D>;

/// The stiffness block K = c·I + (V'' − c)·n nᵀ (N/m) of a pair at separation `d` (m)
/// with force coefficient `c` = V'/r (N/m) and curvature `v2` = V'' (N/m).
#[inline]
pub fn pair_block<const D: usize>(d: &Vector<D>, r2: f64, c: f64, v2: f64) -> Block<D> {
    let mut k = (d * d.transpose()) * ((v2 - c) / r2);
    for a in 0..D {
        k[(a, a)] += c;
    }
    k
}

/// Force coefficient c = V'/r and curvature V'' (N/m) of the repulsion of onset² `d0sq`
/// (m²) at squared distance `r2`; zero at and beyond the onset.
#[inline]
pub fn repulsion_c_v2(k: &PairKernel, d0sq: f64, r2: f64) -> (f64, f64) {
    if r2 < d0sq {
        let s = d0sq / r2;
        let q = s * s * s;
        let kr = k.k_rep / r2;
        (kr * (q - q * q), kr * (13.0 * q * q - 7.0 * q))
    } else {
        (0.0, 0.0)
    }
}

/// The stiffness block (N/m) of bond `b` at positions `x`: its spring while intact plus
/// the repulsion from λ·d0 (the pair repels whether or not the bond is intact).
#[inline]
pub fn bond_block<const D: usize>(
    b: usize,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
) -> Block<D> {
    let (i, j) = (net.bi[b] as usize, net.bj[b] as usize);
    let d = x[j] - x[i];
    let r2 = d.norm_squared();
    let d0 = net.bd0[b];
    let (mut c, mut v2) = repulsion_c_v2(k, d0 * d0 * k.onset_sq, r2);
    let spring = net.bspring[b];
    if spring != 0.0 {
        let r = r2.sqrt();
        c += k.k_spring * (1.0 - d0 / r) * spring;
        v2 += k.k_spring * spring;
    }
    pair_block(&d, r2, c, v2)
}

/// The stiffness block (N/m) of a never-bonded contact between i and j (repulsion from
/// R_i + R_j), or None when the pair does not overlap.
#[inline]
pub fn contact_block<const D: usize>(
    i: usize,
    j: usize,
    x: &[Vector<D>],
    net: &BondNetwork,
    k: &PairKernel,
) -> Option<Block<D>> {
    let d = x[j] - x[i];
    let r2 = d.norm_squared();
    let c = net.radius[i] + net.radius[j];
    if r2 >= c * c {
        return None;
    }
    let (cf, v2) = repulsion_c_v2(k, c * c, r2);
    Some(pair_block(&d, r2, cf, v2))
}

/// The Hessian of angle `a` in the end-centred coordinates u = x_j − x_i, w = x_k − x_i:
/// the blocks (uu, uw, ww) (N/m), with K = κβR0³ (J); None when either bond is broken.
/// The blocks on the particles follow from x_j ↔ u, x_k ↔ w, x_i = −(u + w).
pub fn angle_blocks<const D: usize>(
    angles: &AngleList,
    a: usize,
    x: &[Vector<D>],
    net: &BondNetwork,
    k_angle: f64,
) -> Option<[Block<D>; 3]> {
    let [b1, b2] = angles.bonds[a];
    if net.bspring[b1 as usize] == 0.0 || net.bspring[b2 as usize] == 0.0 {
        return None;
    }
    let i = angles.centre[a] as usize;
    let [j, kk] = angles.ends[a];
    let u = x[j as usize] - x[i];
    let w = x[kk as usize] - x[i];
    let (la2, lb2) = (u.norm_squared(), w.norm_squared());
    let (la, lb) = (la2.sqrt(), lb2.sqrt());
    let inv = 1.0 / (la * lb);
    let c = u.dot(&w) * inv;
    let dc = c - angles.cos0[a];
    // ∇c.
    let gu = w * inv - u * (c / la2);
    let gw = u * inv - w * (c / lb2);
    // ∇²c.
    let uu_t = u * u.transpose();
    let ww_t = w * w.transpose();
    let uw_t = u * w.transpose();
    let wu_t = uw_t.transpose();
    let eye = Block::<D>::identity();
    let huu = (wu_t + uw_t) * (-inv / la2) + uu_t * (3.0 * c / (la2 * la2)) - eye * (c / la2);
    let hww = (uw_t + wu_t) * (-inv / lb2) + ww_t * (3.0 * c / (lb2 * lb2)) - eye * (c / lb2);
    let huw = eye * inv - ww_t * (inv / lb2) - uu_t * (inv / la2) + uw_t * (c / (la2 * lb2));
    let s = 2.0 * k_angle;
    Some([
        (gu * gu.transpose() + huu * dc) * s,
        (gu * gw.transpose() + huw * dc) * s,
        (gw * gw.transpose() + hww * dc) * s,
    ])
}

//! Structural order of a packing: is it a polycrystal or an unordered network?
//!
//! - 2D: the bond-orientational (hexatic) order |ψ6| and its correlation length, about a
//!   grain's radius;
//! - 3D: Steinhardt's local bond order q6 (Steinhardt, Nelson and Ronchetti 1983) and the
//!   fraction of crystal-like particles by the ten Wolde-Frenkel criterion (a particle
//!   is crystal-like when at least [`CRYSTAL_LINKS`] of its bonds join it to a neighbour
//!   whose normalised q6 vector overlaps its own by more than [`CRYSTAL_DOT`]).
//!
//! Both average only over particles at least 3 R0 inside the sample's bounding box, whose
//! bonds are not one-sided.

use crate::dim::Vector;
use crate::engine::BondNetwork;
use serde::Serialize;

/// Bond-orientational (hexatic) order of a 2D packing: how crystalline it is, and how far
/// the crystal orientation persists. Relaxed monodisperse packings are polycrystals of
/// hexagonal grains; a calibration specimen a grain or two wide is a single crystal or a
/// bicrystal, which is what makes their strengths scatter (docs/calibration.md, "Calibration").
#[derive(Clone, Copy, Debug, Serialize)]
pub struct HexaticOrder {
    /// Mean over interior particles of |ψ6|, ψ6 = the mean of exp(6iθ) over a particle's
    /// bonds (θ: the bond's angle). 1 for a perfect triangular lattice.
    pub psi6_mean: f64,
    /// Distance (units of R0) at which the orientational correlation
    /// g6(r) = Re⟨ψ6(i) ψ6*(j)⟩ / ⟨|ψ6|²⟩ over interior pairs at distance r first falls
    /// below 1/e: about the radius of a grain. None when it does not within the sample
    /// (one crystal).
    pub correlation_r0: Option<f64>,
    /// Particles at least 3 R0 inside the sample's bounding box that entered the average.
    pub interior: usize,
}

/// Interior particles within this many R0 of the faces are left out of [`HexaticOrder`]
/// (their bonds are one-sided).
const HEXATIC_MARGIN_R0: f64 = 3.0;
/// Width of the g6(r) bins (units of R0).
const HEXATIC_BIN_R0: f64 = 2.0;
/// At most this many reference particles for g6 (every k-th interior particle), so that
/// the cost stays O(N) for large packings.
const HEXATIC_REFERENCES: usize = 2000;

/// The hexatic order of 2D positions `x` (m) with bonds `net`, particle radius `r0` (m);
/// None in 3D or when fewer than two interior particles have bonds.
pub fn hexatic_order<const D: usize>(
    x: &[Vector<D>],
    net: &BondNetwork,
    r0: f64,
) -> Option<HexaticOrder> {
    if D != 2 || x.is_empty() {
        return None;
    }
    let n = x.len();
    let mut psi = vec![(0.0f64, 0.0f64, 0usize); n];
    for b in 0..net.bonds.len() {
        let (i, j) = (net.bi[b] as usize, net.bj[b] as usize);
        let d = x[j] - x[i];
        let a = 6.0 * d[1].atan2(d[0]);
        // exp(6iθ) is the same for the bond seen from either end (θ + π).
        for k in [i, j] {
            psi[k].0 += a.cos();
            psi[k].1 += a.sin();
            psi[k].2 += 1;
        }
    }
    let inside = interior(x, |i| psi[i].2 > 0, HEXATIC_MARGIN_R0 * r0);
    let (mut lo, mut hi) = (x[0], x[0]);
    for p in x {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if inside.len() < 2 {
        return None;
    }
    let unit: Vec<(f64, f64)> = inside
        .iter()
        .map(|&i| (psi[i].0 / psi[i].2 as f64, psi[i].1 / psi[i].2 as f64))
        .collect();
    let m = unit.len() as f64;
    let psi6_mean = unit.iter().map(|(a, b)| a.hypot(*b)).sum::<f64>() / m;
    let norm = unit.iter().map(|(a, b)| a * a + b * b).sum::<f64>() / m;
    let extent = (0..2).map(|k| hi[k] - lo[k]).fold(0.0, f64::max) * std::f64::consts::SQRT_2;
    let bins = ((extent / r0 / HEXATIC_BIN_R0).ceil() as usize).max(1);
    let (mut num, mut den) = (vec![0.0f64; bins], vec![0usize; bins]);
    let stride = inside.len().div_ceil(HEXATIC_REFERENCES);
    for a in (0..inside.len()).step_by(stride) {
        for b in 0..inside.len() {
            if a == b {
                continue;
            }
            let r = (x[inside[b]] - x[inside[a]]).norm() / r0;
            let k = ((r / HEXATIC_BIN_R0) as usize).min(bins - 1);
            num[k] += unit[a].0 * unit[b].0 + unit[a].1 * unit[b].1;
            den[k] += 1;
        }
    }
    let correlation_r0 = (1..bins)
        .find(|&k| den[k] > 0 && num[k] / den[k] as f64 / norm < (-1.0f64).exp())
        .map(|k| (k as f64 + 0.5) * HEXATIC_BIN_R0);
    Some(HexaticOrder {
        psi6_mean,
        correlation_r0,
        interior: inside.len(),
    })
}

/// Steinhardt bond order of a 3D packing.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SteinhardtOrder {
    /// Mean over interior particles of the local q6 = sqrt(4π/13 Σ_m |q6m|²), q6m = the
    /// mean of Y6m over the particle's bonds: 0.575 for fcc, 0.511 for bcc, about 0.3-0.45
    /// for a liquid or glass (depending on the number of bonds).
    pub q6_mean: f64,
    /// Fraction of interior particles that are crystal-like (ten Wolde-Frenkel).
    pub crystal_fraction: f64,
    /// Particles at least 3 R0 inside the sample's bounding box that entered the average.
    pub interior: usize,
}

/// Two bonded particles are linked when their normalised q6 vectors overlap by more than
/// this (ten Wolde, Ruiz-Montero and Frenkel 1996).
pub const CRYSTAL_DOT: f64 = 0.7;
/// A particle with at least this many links is crystal-like (of 12 in fcc).
pub const CRYSTAL_LINKS: usize = 7;

/// q6m for m = 0..=6 (the m < 0 terms follow from q6,−m = (−1)^m conj(q6m)) of the unit
/// vector `u`, as (re, im) pairs.
fn y6(u: &Vector<3>) -> [(f64, f64); 7] {
    let ct = u[2].clamp(-1.0, 1.0);
    let st = (1.0 - ct * ct).max(0.0).sqrt();
    let phi = u[1].atan2(u[0]);
    let mut out = [(0.0, 0.0); 7];
    for (m, o) in out.iter_mut().enumerate() {
        // Associated Legendre P_6^m(ct) by the standard upward recurrence in l.
        let mut pmm = 1.0;
        for k in 0..m {
            pmm *= -((2 * k + 1) as f64) * st;
        }
        let p = if m == 6 {
            pmm
        } else {
            let mut p0 = pmm;
            let mut p1 = ct * (2 * m + 1) as f64 * pmm;
            for l in (m + 2)..=6 {
                let p2 = ((2 * l - 1) as f64 * ct * p1 - (l + m - 1) as f64 * p0) / (l - m) as f64;
                p0 = p1;
                p1 = p2;
            }
            p1
        };
        // K = sqrt(13/(4π) (6−m)!/(6+m)!).
        let mut ratio = 1.0;
        for k in (6 - m + 1)..=(6 + m) {
            ratio /= k as f64;
        }
        let norm = (13.0 / (4.0 * std::f64::consts::PI) * ratio).sqrt();
        let a = m as f64 * phi;
        *o = (norm * p * a.cos(), norm * p * a.sin());
    }
    out
}

/// The particles at least `margin` (m) inside the bounding box of `x` that have bonds.
fn interior<const D: usize>(
    x: &[Vector<D>],
    bonded: impl Fn(usize) -> bool,
    margin: f64,
) -> Vec<usize> {
    let (mut lo, mut hi) = (x[0], x[0]);
    for p in x {
        for k in 0..D {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (0..x.len())
        .filter(|&i| {
            bonded(i) && (0..D).all(|k| x[i][k] > lo[k] + margin && x[i][k] < hi[k] - margin)
        })
        .collect()
}

/// The Steinhardt order of 3D positions `x` (m) with bonds `net`, particle radius `r0`
/// (m); None in 2D or when no interior particle has bonds.
pub fn steinhardt_order<const D: usize>(
    x: &[Vector<D>],
    net: &BondNetwork,
    r0: f64,
) -> Option<SteinhardtOrder> {
    if D != 3 || x.is_empty() {
        return None;
    }
    let n = x.len();
    let mut q = vec![[(0.0f64, 0.0f64); 7]; n];
    let mut nb = vec![0usize; n];
    for b in 0..net.bonds.len() {
        let (i, j) = (net.bi[b] as usize, net.bj[b] as usize);
        let d = x[j] - x[i];
        let u = Vector::<3>::new(d[0], d[1], d[2]) / d.norm();
        // Y6m(−u) = Y6m(u): l is even, so the bond counts the same from either end.
        let y = y6(&u);
        for k in [i, j] {
            for m in 0..7 {
                q[k][m].0 += y[m].0;
                q[k][m].1 += y[m].1;
            }
            nb[k] += 1;
        }
    }
    // Normalised q6 vectors (the sum over m = −6..6 counts m > 0 twice).
    let mut qn = vec![[(0.0f64, 0.0f64); 7]; n];
    let mut q6 = vec![0.0f64; n];
    for i in 0..n {
        if nb[i] == 0 {
            continue;
        }
        let mut s2 = 0.0;
        for m in 0..7 {
            let (re, im) = (q[i][m].0 / nb[i] as f64, q[i][m].1 / nb[i] as f64);
            q[i][m] = (re, im);
            s2 += if m == 0 { 1.0 } else { 2.0 } * (re * re + im * im);
        }
        q6[i] = (4.0 * std::f64::consts::PI / 13.0 * s2).sqrt();
        let norm = s2.sqrt();
        if norm > 0.0 {
            for m in 0..7 {
                qn[i][m] = (q[i][m].0 / norm, q[i][m].1 / norm);
            }
        }
    }
    let inside = interior(x, |i| nb[i] > 0, HEXATIC_MARGIN_R0 * r0);
    if inside.is_empty() {
        return None;
    }
    let dot = |i: usize, j: usize| -> f64 {
        (0..7)
            .map(|m| {
                let w = if m == 0 { 1.0 } else { 2.0 };
                w * (qn[i][m].0 * qn[j][m].0 + qn[i][m].1 * qn[j][m].1)
            })
            .sum()
    };
    let mut crystal = 0usize;
    for &i in &inside {
        let links = net
            .row(i)
            .filter(|&e| dot(i, net.entry(e).j as usize) > CRYSTAL_DOT)
            .count();
        if links >= CRYSTAL_LINKS {
            crystal += 1;
        }
    }
    let m = inside.len() as f64;
    Some(SteinhardtOrder {
        q6_mean: inside.iter().map(|&i| q6[i]).sum::<f64>() / m,
        crystal_fraction: crystal as f64 / m,
        interior: inside.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn a_triangular_lattice_is_one_crystal_and_a_random_packing_is_not() {
        // Triangular lattice of spacing 1.9 R0 (R0 = 1), 40 × 40 sites.
        let mut x = Vec::new();
        for row in 0..40 {
            for col in 0..40 {
                let off = if row % 2 == 0 { 0.0 } else { 0.95 };
                x.push(Vector::<2>::new(
                    col as f64 * 1.9 + off,
                    row as f64 * 1.9 * 0.75f64.sqrt(),
                ));
            }
        }
        let net = BondNetwork::from_positions(&x, 2.0);
        let h = hexatic_order(&x, &net, 1.0).unwrap();
        assert!((h.psi6_mean - 1.0).abs() < 1e-9, "{h:?}");
        assert_eq!(h.correlation_r0, None, "{h:?}");
        // Uniform random points at the same density: no orientational order beyond a
        // neighbour or two.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (w, hgt) = (40.0 * 1.9, 40.0 * 1.9 * 0.75f64.sqrt());
        let y: Vec<Vector<2>> = (0..1600)
            .map(|_| Vector::<2>::new(rng.random_range(0.0..w), rng.random_range(0.0..hgt)))
            .collect();
        let net = BondNetwork::from_positions(&y, 2.0);
        let h = hexatic_order(&y, &net, 1.0).unwrap();
        assert!(h.psi6_mean < 0.8, "{h:?}");
        assert!(h.correlation_r0.is_some_and(|r| r <= 5.0), "{h:?}");
        // Not defined in 3D.
        let z = vec![Vector::<3>::zeros(); 4];
        let net = BondNetwork::from_positions(&z, 2.0);
        assert!(hexatic_order(&z, &net, 1.0).is_none());
    }

    #[test]
    fn fcc_is_crystal_like_and_random_points_are_not() {
        // fcc of nearest-neighbour distance 1.9 R0 (R0 = 1): every bond is a nearest
        // neighbour (the next shell is at 2.69 R0), 12 per interior particle.
        let a = 1.9 * std::f64::consts::SQRT_2;
        let basis = [
            [0.0, 0.0, 0.0],
            [0.5, 0.5, 0.0],
            [0.5, 0.0, 0.5],
            [0.0, 0.5, 0.5],
        ];
        let mut x = Vec::new();
        for i in 0..8 {
            for j in 0..8 {
                for k in 0..8 {
                    for b in basis {
                        x.push(Vector::<3>::new(
                            (i as f64 + b[0]) * a,
                            (j as f64 + b[1]) * a,
                            (k as f64 + b[2]) * a,
                        ));
                    }
                }
            }
        }
        let net = BondNetwork::from_positions(&x, 2.0);
        let s = steinhardt_order(&x, &net, 1.0).unwrap();
        assert!((s.q6_mean - 0.574_52).abs() < 1e-4, "{s:?}");
        assert_eq!(s.crystal_fraction, 1.0, "{s:?}");
        // Uniform random points at the same density: no crystal-like particle to speak of.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let l = 8.0 * a;
        let y: Vec<Vector<3>> = (0..x.len())
            .map(|_| {
                Vector::<3>::new(
                    rng.random_range(0.0..l),
                    rng.random_range(0.0..l),
                    rng.random_range(0.0..l),
                )
            })
            .collect();
        let net = BondNetwork::from_positions(&y, 2.0);
        let s = steinhardt_order(&y, &net, 1.0).unwrap();
        assert!(s.crystal_fraction < 0.05, "{s:?}");
        assert!(s.q6_mean > 0.2 && s.q6_mean < 0.55, "{s:?}");
        // Not defined in 2D.
        let z = vec![Vector::<2>::zeros(); 4];
        let net = BondNetwork::from_positions(&z, 2.0);
        assert!(steinhardt_order(&z, &net, 1.0).is_none());
    }

    #[test]
    fn y6_is_normalised() {
        // Σ_m |Y6m|² = 13/(4π) for any direction (the addition theorem).
        for u in [
            Vector::<3>::new(0.0, 0.0, 1.0),
            Vector::<3>::new(1.0, 0.0, 0.0),
            Vector::<3>::new(0.3, -0.5, 0.8).normalize(),
        ] {
            let y = y6(&u);
            let s: f64 = (0..7)
                .map(|m| if m == 0 { 1.0 } else { 2.0 } * (y[m].0 * y[m].0 + y[m].1 * y[m].1))
                .sum();
            assert!(
                (s - 13.0 / (4.0 * std::f64::consts::PI)).abs() < 1e-12,
                "{s}"
            );
        }
    }
}

//! Statistics of a packing: coordination numbers (paper Fig. 3b) and the distribution of
//! initial distances d0 (paper Fig. 5a).

use crate::engine::BondNetwork;
use serde::Serialize;

/// Summary statistics of a bonded packing.
#[derive(Clone, Debug, Serialize)]
pub struct PackingStats {
    /// Number of particles.
    pub n: usize,
    /// Number of bonds.
    pub bonds: usize,
    /// Mean coordination number z = 2·bonds/N.
    pub mean_z: f64,
    /// `z_histogram[k]` = number of particles with k bonds.
    pub z_histogram: Vec<usize>,
    /// Smallest rest length d0 (m).
    pub d0_min: f64,
    /// Largest rest length d0 (m).
    pub d0_max: f64,
    /// Mean rest length d0 (m).
    pub d0_mean: f64,
    /// Standard deviation of d0 (m).
    pub d0_std: f64,
    /// Histogram of d0/R0 in `d0_bins` equal bins from `d0_hist_lo_r0` to `d0_hist_hi_r0`.
    pub d0_histogram: Vec<usize>,
    /// Number of bins of `d0_histogram`.
    pub d0_bins: usize,
    /// Lower edge of the histogram (d0/R0): the smallest d0, rounded down.
    pub d0_hist_lo_r0: f64,
    /// Upper edge of the histogram (d0/R0): 2 (the bonding cut-off).
    pub d0_hist_hi_r0: f64,
}

impl PackingStats {
    /// Statistics of `net` for particles of radius `r0` (m).
    pub fn of(net: &BondNetwork, r0: f64) -> Self {
        let n = net.n_particles();
        let mut z_histogram = vec![0usize; 1];
        for i in 0..n {
            let z = net.row(i).len();
            if z >= z_histogram.len() {
                z_histogram.resize(z + 1, 0);
            }
            z_histogram[z] += 1;
        }
        let d0: Vec<f64> = net.bonds.iter().map(|b| b.d0).collect();
        let m = d0.len().max(1) as f64;
        let mean = d0.iter().sum::<f64>() / m;
        let var = d0.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / m;
        let bins = 50;
        let mut hist = vec![0usize; bins];
        // From the smallest d0 (to 0.01 R0 below) to the cut-off 2R0, so that the peaks of a
        // relaxed packing (all d0 within a few per cent of 2R0) are resolved.
        let dmin = d0.iter().copied().fold(2.0 * r0, f64::min) / r0;
        let lo = ((dmin * 100.0).floor() / 100.0).clamp(0.0, 1.99);
        let hi = 2.0;
        for d in &d0 {
            let b = ((d / r0 - lo) / (hi - lo) * bins as f64).max(0.0) as usize;
            hist[b.min(bins - 1)] += 1;
        }
        PackingStats {
            n,
            bonds: net.bonds.len(),
            mean_z: net.mean_coordination(),
            z_histogram,
            d0_min: d0.iter().copied().fold(f64::INFINITY, f64::min),
            d0_max: d0.iter().copied().fold(0.0, f64::max),
            d0_mean: mean,
            d0_std: var.sqrt(),
            d0_histogram: hist,
            d0_bins: bins,
            d0_hist_lo_r0: lo,
            d0_hist_hi_r0: hi,
        }
    }
}

/// Bond-orientational (hexatic) order of a 2D packing: how crystalline it is, and how far
/// the crystal orientation persists. Relaxed monodisperse packings are polycrystals of
/// hexagonal grains; a calibration specimen a grain or two wide is a single crystal or a
/// bicrystal, which is what makes their strengths scatter (README, "Calibration").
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
    x: &[crate::dim::Vector<D>],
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
    let (mut lo, mut hi) = (x[0], x[0]);
    for p in x {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let margin = HEXATIC_MARGIN_R0 * r0;
    let inside: Vec<usize> = (0..n)
        .filter(|&i| {
            psi[i].2 > 0 && (0..2).all(|k| x[i][k] > lo[k] + margin && x[i][k] < hi[k] - margin)
        })
        .collect();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dim::Vector;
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
}

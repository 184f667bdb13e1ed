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

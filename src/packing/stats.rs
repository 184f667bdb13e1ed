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
    /// Histogram of d0/R0 over [0, 2) in `d0_bins` equal bins.
    pub d0_histogram: Vec<usize>,
    /// Number of bins of `d0_histogram`.
    pub d0_bins: usize,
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
        for d in &d0 {
            let b = ((d / r0) / 2.0 * bins as f64) as usize;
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
        }
    }
}

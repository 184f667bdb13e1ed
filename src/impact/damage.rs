//! Damage measures of the impact outputs: per particle, and by depth below the impact
//! face.

use super::scene;
use crate::dim::Vector;
use crate::engine::BondNetwork;

/// The broken fraction of the bonds among the first `n_t` particles (the target) in
/// [`scene::PROFILE_SLABS`] slabs of `depth` (m) by the distance of the bond's midpoint
/// from `face` (m) along `dir`: per slab, (bonds, broken fraction).
pub fn damage_profile<const D: usize>(
    net: &BondNetwork,
    x: &[Vector<D>],
    n_t: usize,
    dir: &Vector<D>,
    face: f64,
    depth: f64,
) -> Vec<(usize, f64)> {
    let k = scene::PROFILE_SLABS;
    let mut total = vec![0usize; k];
    let mut broken = vec![0usize; k];
    for (b, bond) in net.bonds.iter().enumerate() {
        let (i, j) = (bond.i as usize, bond.j as usize);
        if i >= n_t || j >= n_t {
            continue;
        }
        let d = (0.5 * (x[i] + x[j])).dot(dir) - face;
        let s = ((d / depth.max(1e-300) * k as f64).max(0.0) as usize).min(k - 1);
        total[s] += 1;
        if net.bspring[b] == 0.0 {
            broken[s] += 1;
        }
    }
    (0..k)
        .map(|s| {
            (
                total[s],
                if total[s] == 0 {
                    0.0
                } else {
                    broken[s] as f64 / total[s] as f64
                },
            )
        })
        .collect()
}

/// Broken fraction of each particle's initial bonds (0 for particles without bonds).
pub fn particle_damage(net: &BondNetwork, n: usize) -> Vec<f64> {
    let mut total = vec![0u32; n];
    let mut broken = vec![0u32; n];
    for (b, bond) in net.bonds.iter().enumerate() {
        for p in [bond.i as usize, bond.j as usize] {
            total[p] += 1;
            if net.bspring[b] == 0.0 {
                broken[p] += 1;
            }
        }
    }
    (0..n)
        .map(|i| {
            if total[i] == 0 {
                0.0
            } else {
                broken[i] as f64 / total[i] as f64
            }
        })
        .collect()
}

//! Fragments: the connected components of the intact bonds (a particle without intact
//! bonds is a fragment of its own), with their mass, centre of mass, velocity and how
//! much of them came from the impactor.

use crate::dim::Vector;
use crate::engine::BondNetwork;
use serde::Serialize;

/// One fragment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fragment {
    /// Particles in it.
    pub particles: usize,
    /// Mass (kg).
    pub mass_kg: f64,
    /// Particles that came from the impactor (body 1).
    pub impactor_particles: usize,
    /// Centre of mass (m).
    pub center_m: Vec<f64>,
    /// Velocity of the centre of mass (m/s).
    pub velocity_m_s: Vec<f64>,
    /// Its speed (m/s).
    pub speed_m_s: f64,
}

/// The component label of each particle (labels are 0.. in order of each component's
/// first particle), by union-find over the intact bonds.
pub fn labels(net: &BondNetwork, n: usize) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut a: u32) -> u32 {
        while p[a as usize] != a {
            let up = p[p[a as usize] as usize];
            p[a as usize] = up;
            a = up;
        }
        a
    }
    for (b, bond) in net.bonds.iter().enumerate() {
        if net.bspring[b] == 0.0 {
            continue;
        }
        let (ra, rb) = (find(&mut parent, bond.i), find(&mut parent, bond.j));
        if ra != rb {
            // The smaller root wins, so labels do not depend on the bond order.
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            parent[hi as usize] = lo;
        }
    }
    let mut label = vec![u32::MAX; n];
    let mut next = 0u32;
    let mut out = vec![0u32; n];
    for i in 0..n {
        let r = find(&mut parent, i as u32) as usize;
        if label[r] == u32::MAX {
            label[r] = next;
            next += 1;
        }
        out[i] = label[r];
    }
    out
}

/// The fragments, heaviest first (ties: the one with the lower first particle first).
pub fn fragments<const D: usize>(
    net: &BondNetwork,
    x: &[Vector<D>],
    v: &[Vector<D>],
    mass: &[f64],
    body: &[u8],
) -> Vec<Fragment> {
    let lab = labels(net, x.len());
    let k = lab.iter().map(|&l| l as usize + 1).max().unwrap_or(0);
    let mut m = vec![0.0; k];
    let mut cnt = vec![0usize; k];
    let mut imp = vec![0usize; k];
    let mut mx = vec![Vector::<D>::zeros(); k];
    let mut mv = vec![Vector::<D>::zeros(); k];
    for i in 0..x.len() {
        let l = lab[i] as usize;
        m[l] += mass[i];
        cnt[l] += 1;
        imp[l] += usize::from(body[i] == 1);
        mx[l] += x[i] * mass[i];
        mv[l] += v[i] * mass[i];
    }
    let mut out: Vec<(usize, Fragment)> = (0..k)
        .map(|l| {
            let c = mx[l] / m[l];
            let u = mv[l] / m[l];
            (
                l,
                Fragment {
                    particles: cnt[l],
                    mass_kg: m[l],
                    impactor_particles: imp[l],
                    center_m: c.iter().copied().collect(),
                    velocity_m_s: u.iter().copied().collect(),
                    speed_m_s: u.norm(),
                },
            )
        })
        .collect();
    out.sort_by(|a, b| b.1.mass_kg.total_cmp(&a.1.mass_kg).then(a.0.cmp(&b.0)));
    out.into_iter().map(|(_, f)| f).collect()
}

/// `fragments.csv`: one row per fragment, heaviest first: `fragment,particles,mass_kg,
/// impactor_particles`, the centre `x_m,y_m[,z_m]`, the velocity `vx_m_s,vy_m_s[,vz_m_s]`
/// and `speed_m_s`.
pub fn csv<const D: usize>(frags: &[Fragment]) -> crate::io::CsvTable {
    let axes = ["x", "y", "z"];
    let mut head: Vec<String> = ["fragment", "particles", "mass_kg", "impactor_particles"]
        .map(String::from)
        .to_vec();
    head.extend(axes[..D].iter().map(|a| format!("{a}_m")));
    head.extend(axes[..D].iter().map(|a| format!("v{a}_m_s")));
    head.push("speed_m_s".into());
    let mut t = crate::io::CsvTable::new(&head.iter().map(String::as_str).collect::<Vec<_>>());
    for (k, f) in frags.iter().enumerate() {
        let mut row: Vec<&dyn std::fmt::Display> =
            vec![&k, &f.particles, &f.mass_kg, &f.impactor_particles];
        row.extend(f.center_m.iter().map(|c| c as &dyn std::fmt::Display));
        row.extend(f.velocity_m_s.iter().map(|c| c as &dyn std::fmt::Display));
        row.push(&f.speed_m_s);
        t.row(&row);
    }
    t
}

/// `fragments.svg`: the cumulative mass distribution (fragments heavier than m, against
/// m, log-log) and the mass-weighted distribution of the velocity along the impact.
pub(super) fn svg(
    path: &std::path::Path,
    name: &str,
    frags: &[Fragment],
    dir: &[f64],
) -> crate::error::Result<()> {
    let total: f64 = frags.iter().map(|f| f.mass_kg).sum::<f64>().max(1e-300);
    // Cumulative count against the mass fraction, both log10.
    // (at most ~400 points, log-spaced in rank, so 10⁵ fragments make a small SVG).
    let mut cum: Vec<(f64, f64)> = Vec::new();
    let mut next = 1.0f64;
    for (k, f) in frags.iter().enumerate() {
        if (k + 1) as f64 >= next || k + 1 == frags.len() {
            cum.push(((f.mass_kg / total).log10(), ((k + 1) as f64).log10()));
            next = (next * 1.02).max(next + 1.0);
        }
    }
    // Axial velocity (km/s) in 40 bins, mass fraction per bin (%).
    let ax: Vec<f64> = frags
        .iter()
        .map(|f| {
            f.velocity_m_s
                .iter()
                .zip(dir)
                .map(|(a, b)| a * b)
                .sum::<f64>()
                * 1e-3
        })
        .collect();
    let (lo, hi) = ax
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let bins = 40usize;
    let w = ((hi - lo) / bins as f64).max(1e-9);
    let mut hist = vec![0.0; bins];
    for (f, &v) in frags.iter().zip(&ax) {
        let k = (((v - lo) / w) as usize).min(bins - 1);
        hist[k] += 100.0 * f.mass_kg / total;
    }
    let vel: Vec<(f64, f64)> = hist
        .iter()
        .enumerate()
        .map(|(k, &m)| (lo + (k as f64 + 0.5) * w, m))
        .collect();
    let stem = path.with_extension("");
    crate::plot::xy_svg(
        path,
        &format!("{name}: fragments, cumulative number heavier than m"),
        "log10(fragment mass / total mass)",
        "log10(number of fragments ≥ m)",
        &[("fragments".to_string(), cum)],
    )?;
    crate::plot::xy_svg(
        &stem.with_file_name(format!(
            "{}-velocity.svg",
            stem.file_name()
                .and_then(|s| s.to_str())
                .unwrap_or("fragments")
        )),
        &format!("{name}: mass-weighted velocity along the impact"),
        "fragment velocity along the impact (km/s)",
        "mass (% per bin)",
        &[("mass".to_string(), vel)],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_of_a_broken_chain() {
        // A chain 0-1-2-3-4 with the bond 2-3 broken: {0,1,2} and {3,4}.
        let x: Vec<Vector<2>> = (0..5).map(|i| Vector::<2>::new(i as f64, 0.0)).collect();
        let pairs: Vec<(u32, u32, f64)> = (0..4).map(|i| (i, i + 1, 1.0)).collect();
        let mut net = BondNetwork::from_pairs(vec![1.0; 5], &pairs);
        let b = net.bonds.iter().position(|b| b.i == 2 && b.j == 3).unwrap();
        net.bspring[b] = 0.0;
        assert_eq!(labels(&net, 5), vec![0, 0, 0, 1, 1]);
        let v: Vec<Vector<2>> = (0..5)
            .map(|i| Vector::<2>::new(if i < 3 { 1.0 } else { -2.0 }, 0.0))
            .collect();
        let mass = vec![1.0, 1.0, 1.0, 2.0, 2.0];
        let body = vec![0, 0, 0, 1, 1];
        let f = fragments(&net, &x, &v, &mass, &body);
        assert_eq!(f.len(), 2);
        // Heaviest first: {3,4} has mass 4.
        assert_eq!(f[0].particles, 2);
        assert_eq!(f[0].mass_kg, 4.0);
        assert_eq!(f[0].impactor_particles, 2);
        assert_eq!(f[0].center_m, vec![3.5, 0.0]);
        assert_eq!(f[0].velocity_m_s, vec![-2.0, 0.0]);
        assert_eq!(f[1].center_m, vec![1.0, 0.0]);
        // Mass and momentum are conserved by the partition.
        let m: f64 = f.iter().map(|f| f.mass_kg).sum();
        let p: f64 = f.iter().map(|f| f.mass_kg * f.velocity_m_s[0]).sum();
        assert_eq!(m, 7.0);
        assert_eq!(p, 3.0 - 8.0);
        // All broken: every particle alone.
        for s in net.bspring.iter_mut() {
            *s = 0.0;
        }
        assert_eq!(labels(&net, 5), vec![0, 1, 2, 3, 4]);
        let csv = csv::<2>(&fragments(&net, &x, &v, &mass, &body)).text();
        assert_eq!(csv.lines().count(), 6);
        assert!(csv.starts_with("fragment,particles,mass_kg,impactor_particles,x_m,y_m,vx_m_s"));
    }
}

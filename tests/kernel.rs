//! The force kernel's SIMD paths (two SSE2 lanes, four AVX2 lanes where the CPU has
//! them) against a scalar reference written from the model's pair functions
//! (`PairKernel::spring_coef`, `repulsion_coef`, `fails`, Eqs. 1-4) with a brute-force
//! search of never-bonded pairs: the same forces to round-off, the same energies, and
//! exactly the same bonds flagged and broken, on perturbed packings with broken bonds, in
//! 2D and 3D, for the paper's model and the repulsion-onset and bond-strain options.

mod common;
use common::perturb;
use dem_fit::dim::Vector;
use dem_fit::engine::System;
use dem_fit::model::{ModelOptions, TensileCriterion};
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape, default_theta};

/// Forces (N), spring and repulsion energies (J) and the bonds that fail, from the
/// scalar pair functions, pair by pair.
struct Reference<const D: usize> {
    f: Vec<Vector<D>>,
    spring: f64,
    repulsion: f64,
    failing: Vec<usize>,
}

fn reference<const D: usize>(sys: &System<D>) -> Reference<D> {
    let (x, net, k) = (&sys.x, &sys.network, *sys.kernel());
    let n = x.len();
    let mut f = vec![Vector::<D>::zeros(); n];
    let (mut spring, mut repulsion) = (0.0, 0.0);
    let mut failing = Vec::new();
    let mut bonded = std::collections::HashSet::new();
    for b in 0..net.bonds.len() {
        let (i, j) = (net.bi[b] as usize, net.bj[b] as usize);
        bonded.insert((i.min(j), i.max(j)));
        let (d0, on) = (net.bd0[b], net.bspring[b]);
        let d = x[j] - x[i];
        let r2 = d.norm_squared();
        let r = r2.sqrt();
        // A bond's pair repels from λ·d0 on, intact or broken (Eq. 1).
        let onset_sq = d0 * d0 * k.onset_sq;
        let mut coef = k.repulsion_coef(onset_sq, r2);
        repulsion += k.repulsion_energy(onset_sq, r2);
        if on != 0.0 {
            coef += k.spring_coef(d0, 1.0 / r);
            spring += k.spring_energy(d0, r);
            if k.fails(d0 * d0, r2, net.bcut2[b]) {
                failing.push(b);
            }
        }
        f[i] += d * coef;
        f[j] -= d * coef;
    }
    // Never-bonded pairs repel from R_i + R_j, found by brute force.
    for i in 0..n {
        for j in i + 1..n {
            if bonded.contains(&(i, j)) {
                continue;
            }
            let c = net.radius[i] + net.radius[j];
            let d = x[j] - x[i];
            let r2 = d.norm_squared();
            let coef = k.repulsion_coef(c * c, r2);
            repulsion += k.repulsion_energy(c * c, r2);
            f[i] += d * coef;
            f[j] -= d * coef;
        }
    }
    failing.sort_unstable();
    Reference {
        f,
        spring,
        repulsion,
        failing,
    }
}

fn system<const D: usize>(n: usize, seed: u64, options: ModelOptions) -> System<D> {
    let spec = PackingSpec {
        theta: default_theta::<D>(),
        protocol: Protocol::Bidisperse { radius_ratio: 1.4 },
        seed,
    };
    Packing::<D>::generate(&Shape::sized_box(Vector::<D>::repeat(0.01)), n, &spec)
        .unwrap()
        .to_system_with(20e9, 350e9, 0.9, 3210.0, options)
        .unwrap()
}

fn check<const D: usize>(options: ModelOptions, n: usize) {
    let mut sys = system::<D>(n, 5, options);
    // Break some bonds first, so that broken pairs (repulsion only) are in the network,
    // then move on so that more bonds are about to fail.
    perturb(&mut sys, 0.03, 11);
    sys.evaluate(false);
    let broken_before = sys.network.n_broken;
    perturb(&mut sys, 0.03, 12);
    let r = reference(&sys);
    assert!(broken_before > 0, "{D}D {options:?}: nothing broke");
    assert!(
        !r.failing.is_empty() && r.failing.len() < sys.network.bonds.len() / 2,
        "{D}D {options:?}: {} failing",
        r.failing.len()
    );
    let scale = r.f.iter().map(|f| f.norm()).fold(0.0, f64::max);
    let mut paths = vec![false];
    if dem_fit::engine::simd_avx2_available() {
        paths.push(true);
    }
    for avx2 in paths {
        let mut s = sys.clone();
        assert_eq!(s.set_avx2(avx2), avx2);
        let flagged = s.compute_forces(true);
        let label = format!("{D}D {options:?} avx2 {avx2}");
        assert_eq!(flagged, r.failing.len(), "{label}: flagged");
        let worst =
            s.f.iter()
                .zip(&r.f)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
        assert!(
            worst <= 1e-12 * scale,
            "{label}: |ΔF| {worst:e} of {scale:e}"
        );
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
        assert!(rel(s.ledger.spring, r.spring) < 1e-11, "{label}: spring");
        assert!(
            rel(s.ledger.repulsion, r.repulsion) < 1e-11,
            "{label}: repulsion"
        );
        // The break pass breaks exactly the failing bonds.
        let was: Vec<bool> = s.network.bspring.iter().map(|&x| x != 0.0).collect();
        let broken = s.apply_breaks(flagged);
        assert_eq!(broken, r.failing.len(), "{label}: broken");
        let now_broken: Vec<usize> = (0..s.network.bonds.len())
            .filter(|&b| was[b] && s.network.bspring[b] == 0.0)
            .collect();
        assert_eq!(now_broken, r.failing, "{label}: which bonds");
    }
}

const OPTIONS: ModelOptions = ModelOptions {
    repulsion_onset: 0.95,
    tension: TensileCriterion::Strain(0.01),
    angle_stiffness: 0.0,
};

#[test]
fn the_simd_kernels_match_the_scalar_reference_2d() {
    check::<2>(ModelOptions::PAPER, 600);
    check::<2>(OPTIONS, 600);
}

#[test]
fn the_simd_kernels_match_the_scalar_reference_3d() {
    check::<3>(ModelOptions::PAPER, 500);
    check::<3>(OPTIONS, 500);
}

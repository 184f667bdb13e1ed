//! The Newton relaxation: its Hessian against finite differences of the forces, term by
//! term, in 2D and 3D; Newton and FIRE reaching the same equilibrium; zero modes (a
//! frictionless sample's slide, a particle that came loose) handled.
#![allow(clippy::needless_range_loop)]

mod common;
use common::perturb;
use dem_fit::dim::Vector;
use dem_fit::engine::fire::FireParams;
use dem_fit::engine::{AxisLock, DEFAULT_DT_FACTOR, Interactions, Newton, NewtonParams, System};
use dem_fit::model::{ModelOptions, TensileCriterion};
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape, default_theta};
use rand::{RngExt, SeedableRng};

const BIDISPERSE: Protocol = Protocol::Bidisperse { radius_ratio: 1.4 };

/// Every option beyond the paper: the repulsion from 0.9·d0 (so that compressed bonds
/// cross the onset), a bond strain and angle springs.
const EXTENDED: ModelOptions = ModelOptions {
    repulsion_onset: 0.9,
    tension: TensileCriterion::Strain(2e-3),
    angle_stiffness: 0.3,
};

fn system<const D: usize>(n: usize, seed: u64, protocol: Protocol, o: ModelOptions) -> System<D> {
    let theta = match protocol {
        Protocol::Bidisperse { .. } => 1.5,
        _ => default_theta::<D>(),
    };
    let spec = PackingSpec {
        theta,
        protocol,
        seed,
    };
    Packing::<D>::generate(&Shape::sized_box(Vector::<D>::repeat(0.01)), n, &spec)
        .unwrap()
        .to_system_with(20e9, 350e9, 0.9, 3210.0, o)
        .unwrap()
}

/// Forces along the degrees of freedom at the current positions (failure checks off).
fn forces<const D: usize>(sys: &mut System<D>, nt: &Newton<D>) -> Vec<f64> {
    sys.interactions.failure = false;
    sys.compute_forces(false);
    let mut f = vec![0.0; nt.n_dof()];
    for i in 0..sys.len() {
        for k in 0..D {
            if let Some(d) = nt.dof_of(i, k) {
                f[d] = sys.f[i][k];
            }
        }
    }
    f
}

/// |H·v − (f(x − hv) − f(x + hv))/(2h)| / |H·v| along a random direction v.
fn hessian_error<const D: usize>(sys: &mut System<D>, seed: u64) -> f64 {
    let mut nt = Newton::new(sys);
    sys.compute_forces(false);
    let h_lower = nt.hessian_lower(sys);
    let m = nt.n_dof();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let v: Vec<f64> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut hv = vec![0.0; m];
    for &(r, c, val) in &h_lower {
        hv[r] += val * v[c];
        if r != c {
            hv[c] += val * v[r];
        }
    }
    let h = 1e-7 * sys.params.r0;
    let x0 = sys.x.clone();
    let shift = |sys: &mut System<D>, s: f64| {
        for i in 0..sys.len() {
            for k in 0..D {
                if let Some(d) = nt.dof_of(i, k) {
                    sys.x[i][k] = x0[i][k] + s * h * v[d];
                }
            }
        }
    };
    shift(sys, 1.0);
    let fp = forces(sys, &nt);
    shift(sys, -1.0);
    let fm = forces(sys, &nt);
    sys.x.clone_from(&x0);
    let mut num = 0.0;
    let mut den = 0.0;
    for d in 0..m {
        let fd = (fm[d] - fp[d]) / (2.0 * h);
        num += (hv[d] - fd).powi(2);
        den += hv[d].powi(2);
    }
    (num / den).sqrt()
}

fn hessian_matches_finite_differences<const D: usize>() {
    // Each term alone, then all together; with the paper's repulsion from d0 and with the
    // extended model's onset at 0.9·d0 and angle springs.
    let cases: [(&str, ModelOptions, bool, bool); 5] = [
        ("springs", ModelOptions::PAPER, true, false),
        ("repulsion", ModelOptions::PAPER, false, true),
        ("paper model", ModelOptions::PAPER, true, true),
        ("onset and angles, springs", EXTENDED, true, false),
        ("onset and angles", EXTENDED, true, true),
    ];
    for (what, o, cohesion, repulsion) in cases {
        let mut sys = system::<D>(200, 5, BIDISPERSE, o);
        perturb(&mut sys, if o.is_paper() { 0.06 } else { 0.15 }, 11);
        sys.interactions = Interactions {
            cohesion,
            repulsion,
            failure: false,
        };
        // Some bonded pairs inside the repulsion and some outside: the test crosses the
        // onset.
        let net = &sys.network;
        let inside = (0..net.bonds.len())
            .filter(|&b| {
                let d = (sys.x[net.bj[b] as usize] - sys.x[net.bi[b] as usize]).norm();
                d < o.repulsion_onset * net.bd0[b]
            })
            .count();
        if repulsion {
            assert!(
                inside > 10 && inside < net.bonds.len() - 10,
                "{what}: {inside} bonds inside"
            );
        }
        let e = hessian_error(&mut sys, 3);
        assert!(e < 1e-5, "{D}D {what}: relative error of H·v {e:e}");
    }
}

#[test]
fn hessian_matches_finite_differences_2d() {
    hessian_matches_finite_differences::<2>();
}

#[test]
fn hessian_matches_finite_differences_3d() {
    hessian_matches_finite_differences::<3>();
}

#[test]
fn the_hessian_of_a_contact_matches_finite_differences() {
    // Two never-bonded particles pressed together (the contact list's repulsion from
    // R_i + R_j) beside a bonded pair.
    use dem_fit::engine::BondNetwork;
    use dem_fit::model::ModelParams;
    let r0 = 1e-4;
    let x = vec![
        Vector::<2>::new(0.0, 0.0),
        Vector::<2>::new(1.9 * r0, 0.1 * r0),
        Vector::<2>::new(1.8 * r0, 1.7 * r0),
    ];
    let net = BondNetwork::from_pairs(vec![r0; 3], &[(0, 1, 1.95 * r0)]);
    let params = ModelParams {
        alpha: 20e9,
        beta: 350e9,
        gamma: 0.9,
        r0,
        options: ModelOptions::PAPER,
    };
    let mut sys = System::new(x, vec![1e-9; 3], net, params);
    sys.compute_forces(false);
    assert!(
        sys.contacts.neighbours.len() >= 2,
        "the never-bonded pairs are contacts"
    );
    let e = hessian_error(&mut sys, 1);
    assert!(e < 1e-6, "relative error of H·v {e:e}");
}

fn fire_params<const D: usize>(sys: &System<D>, f_tol: f64) -> FireParams {
    let dt = sys.default_dt(DEFAULT_DT_FACTOR);
    FireParams::new(dt, 0.02 * sys.params.r0, f_tol, 2_000_000)
}

/// Newton's settings of these tests: `f_tol` (N), 100 iterations, steps of 0.1 R0.
fn newton_params<const D: usize>(sys: &System<D>, f_tol: f64) -> NewtonParams {
    NewtonParams {
        f_tol,
        max_iter: 100,
        max_step: 0.1 * sys.params.r0,
    }
}

/// Holds the bottom and top layers (2 R0) of the sample, the top one displaced by
/// `strain` of the height; `sliding`: only their axial coordinate (frictionless platens).
fn load<const D: usize>(sys: &mut System<D>, strain: f64, sliding: bool) {
    let axis = D - 1;
    let (lo, hi) = sys.x.iter().fold((f64::MAX, f64::MIN), |(a, b), x| {
        (a.min(x[axis]), b.max(x[axis]))
    });
    let t = 2.0 * sys.params.r0;
    let mut held = vec![false; sys.len()];
    for i in 0..sys.len() {
        let y = sys.x[i][axis];
        if y < lo + t || y > hi - t {
            if y > hi - t {
                sys.x[i][axis] += strain * (hi - lo);
            }
            if sliding {
                held[i] = true;
            } else {
                sys.inv_mass[i] = 0.0;
            }
        } else {
            sys.x[i][axis] += strain * (y - lo);
        }
    }
    if sliding {
        sys.axis_lock = Some(AxisLock { axis, held });
    }
}

fn newton_and_fire_reach_the_same_equilibrium<const D: usize>(o: ModelOptions, sliding: bool) {
    for seed in [1, 2] {
        let mut sys = system::<D>(300, seed, BIDISPERSE, o);
        sys.interactions.failure = false;
        load(&mut sys, -2e-3, sliding);
        perturb(&mut sys, 0.003, seed);
        let f_tol = 1e-9 * sys.params.beta * sys.params.r0 * sys.params.r0;
        let mut fire_sys = sys.clone();
        let fp = fire_params(&fire_sys, f_tol);
        let fr = fire_sys.relax(&fp, &mut Vec::new());
        assert!(fr.converged, "FIRE converged: {fr:?}");
        let mut nt = Newton::new(&sys);
        let np = newton_params(&sys, f_tol);
        let nr = sys.relax_newton(&mut nt, &np, &fp, &mut Vec::new());
        assert!(
            nr.converged && nr.fallback.is_none(),
            "Newton converged alone: {nr:?}"
        );
        assert!(nr.iterations < 30, "Newton iterations {}", nr.iterations);
        sys.compute_forces(true);
        fire_sys.compute_forces(true);
        let (en, ef) = (sys.ledger.potential(), fire_sys.ledger.potential());
        assert!(
            (en - ef).abs() <= 1e-9 * ef.abs(),
            "{D}D seed {seed}: energies {en:e} (Newton) and {ef:e} (FIRE)"
        );
        // The same configuration: every bonded pair at the same distance (the positions
        // themselves are fixed only up to a frictionless sample's free slide, and in 3D
        // its free turn about the axis).
        let net = &sys.network;
        let worst = (0..net.bonds.len())
            .map(|b| {
                let (i, j) = (net.bi[b] as usize, net.bj[b] as usize);
                ((sys.x[j] - sys.x[i]).norm() - (fire_sys.x[j] - fire_sys.x[i]).norm()).abs()
            })
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-7 * sys.params.r0,
            "{D}D seed {seed}: bond lengths differ by {:e} R0",
            worst / sys.params.r0
        );
        if !sliding {
            let moved = sys
                .x
                .iter()
                .zip(&fire_sys.x)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            assert!(
                moved < 1e-6 * sys.params.r0,
                "positions differ by {moved:e} m"
            );
        }
    }
}

#[test]
fn newton_and_fire_reach_the_same_equilibrium_2d() {
    newton_and_fire_reach_the_same_equilibrium::<2>(ModelOptions::PAPER, false);
    newton_and_fire_reach_the_same_equilibrium::<2>(EXTENDED, false);
}

#[test]
fn newton_and_fire_reach_the_same_equilibrium_3d() {
    newton_and_fire_reach_the_same_equilibrium::<3>(ModelOptions::PAPER, false);
    newton_and_fire_reach_the_same_equilibrium::<3>(EXTENDED, false);
}

#[test]
fn a_frictionless_sample_converges_with_its_sliding_mode() {
    newton_and_fire_reach_the_same_equilibrium::<2>(ModelOptions::PAPER, true);
    newton_and_fire_reach_the_same_equilibrium::<3>(ModelOptions::PAPER, true);
}

#[test]
fn a_loose_particle_does_not_stop_newton() {
    // Every bond of one interior particle broken: its rows of the Hessian are zero (it
    // floats), and Newton still converges without FIRE.
    let mut sys = system::<2>(300, 3, BIDISPERSE, ModelOptions::PAPER);
    sys.interactions.failure = false;
    load(&mut sys, -1e-3, false);
    let centre = Vector::<2>::repeat(0.005);
    let loose = (0..sys.len())
        .min_by(|&a, &b| {
            (sys.x[a] - centre)
                .norm()
                .total_cmp(&(sys.x[b] - centre).norm())
        })
        .unwrap();
    let bonds: Vec<usize> = (0..sys.network.bonds.len())
        .filter(|&b| sys.network.bi[b] as usize == loose || sys.network.bj[b] as usize == loose)
        .collect();
    for b in bonds {
        sys.network.break_bond(b);
    }
    let f_tol = 1e-8 * sys.params.beta * sys.params.r0 * sys.params.r0;
    let fp = fire_params(&sys, f_tol);
    let mut nt = Newton::new(&sys);
    let np = newton_params(&sys, f_tol);
    let nr = sys.relax_newton(&mut nt, &np, &fp, &mut Vec::new());
    assert!(nr.converged && nr.fallback.is_none(), "{nr:?}");
    assert!(sys.x[loose].iter().all(|c| c.is_finite()));
}

/// A bidisperse SiC-like sample (the committed card's Θ = 2.95 and α/β ≈ 24.5).
fn sic_like(n: usize, seed: u64) -> System<2> {
    let spec = PackingSpec {
        theta: 2.95,
        protocol: BIDISPERSE,
        seed,
    };
    Packing::<2>::generate(&Shape::sized_box(Vector::<2>::repeat(0.01)), n, &spec)
        .unwrap()
        .to_system(22.9e9, 0.934e9, 0.9, 3210.0)
        .unwrap()
}

fn curve(
    sys: &System<2>,
    kind: dem_fit::loading::TestKind,
    solver: dem_fit::loading::Solver,
    f_tol_rel: f64,
) -> dem_fit::loading::Curve {
    use dem_fit::loading::{self, LoadSpec};
    let mut s = sys.clone();
    let spec = LoadSpec {
        solver,
        f_tol_rel,
        ..LoadSpec::new(kind)
    };
    loading::run(
        &mut s,
        Vector::<2>::zeros(),
        Vector::<2>::repeat(0.01),
        &spec,
    )
    .unwrap()
}

fn peak(c: &dem_fit::loading::Curve) -> f64 {
    c.points.iter().map(|p| p.stress_pa).fold(0.0, f64::max)
}

/// The same test with Newton and with FIRE, tightly converged, on the same packings: the
/// same modulus and strength (avalanches of breaking bonds resolved at fixed strain), and
/// Newton needs no FIRE.
#[test]
fn newton_and_fire_give_the_same_curve() {
    use dem_fit::loading::{Solver, TestKind};
    for (kind, seed) in [(TestKind::Compression, 1), (TestKind::Tension, 2)] {
        let sys = sic_like(300, seed);
        let f = curve(&sys, kind, Solver::Fire, 2e-5);
        let n = curve(&sys, kind, Solver::Newton, 2e-5);
        assert_eq!(n.unconverged_relaxations, 0);
        assert!(n.newton.fallbacks <= 1, "{:?}", n.newton);
        assert!(
            n.newton.iterations > 0 && n.fire_iterations < 1000,
            "{:?}",
            n.newton
        );
        let de = (n.probe_gauge_modulus_pa / f.probe_gauge_modulus_pa - 1.0).abs();
        assert!(de < 2e-3, "{kind:?}: E differs by {de:e}");
        let ds = (peak(&n) / peak(&f) - 1.0).abs();
        assert!(ds < 0.02, "{kind:?}: strength differs by {ds:e}");
        assert!(n.points.iter().any(|p| p.broken_bonds > 0), "bonds broke");
    }
}

/// Compression past the peak to 30 %: fragments come loose and are pushed onto the r⁻¹²
/// wall; Newton stays finite, every relaxation converges (alone or through FIRE, counted).
#[test]
fn newton_compression_to_thirty_percent_stays_stable() {
    use dem_fit::loading::{self, LoadSpec, Solver, TestKind};
    let mut sys = sic_like(300, 3);
    let spec = LoadSpec {
        solver: Solver::Newton,
        strain_increment: 0.01,
        stop_fraction: 0.0,
        peak_strain_factor: 0.0,
        ..LoadSpec::new(TestKind::Compression)
    };
    let c = loading::run(
        &mut sys,
        Vector::<2>::zeros(),
        Vector::<2>::repeat(0.01),
        &spec,
    )
    .unwrap();
    // The 31 points of the grid and the located first break.
    assert!(c.points.len() == 32, "{} points", c.points.len());
    assert!(c.points.iter().all(|p| p.stress_pa.is_finite()));
    let end = c.points.last().unwrap().broken_fraction;
    assert!(end > 0.2, "broken fraction at 30 %: {end}");
    assert_eq!(c.unconverged_relaxations, 0);
    assert!(sys.x.iter().all(|x| x.iter().all(|v| v.is_finite())));
}

/// The same bytes for one and two threads.
#[test]
fn newton_curve_is_the_same_for_any_thread_count() {
    use dem_fit::loading::{Solver, TestKind};
    let sys = sic_like(300, 4);
    let on = |t: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap()
            .install(|| curve(&sys, TestKind::Compression, Solver::Newton, 1e-3))
    };
    let (a, b) = (on(1), on(2));
    assert_eq!(
        serde_json::to_string(&a.points).unwrap(),
        serde_json::to_string(&b.points).unwrap()
    );
    assert_eq!(a.newton, b.newton);
}

/// A frictionless 3D sample may turn about its axis (a zero mode: the platens hold the
/// axial coordinate alone), and Newton's step along a zero mode amplifies round-off. The
/// elastic probe's Poisson's ratio is read from the Green strain of the middle third,
/// which a rigid rotation leaves unchanged, so Newton's reads FIRE's. The lab frame's
/// lateral strain did not: on these packings it carried the rotation's −θ²/2 and gave
/// ν = 0.190 against FIRE's 0.164 (N = 400, seed 1) and −0.51 against 0.18 (N = 800,
/// seed 3).
#[test]
fn a_3d_probe_reads_the_same_poissons_ratio_with_newton_and_fire() {
    use dem_fit::loading::{self, LoadSpec, Solver, TestKind};
    let o = ModelOptions {
        repulsion_onset: 0.97,
        tension: TensileCriterion::Strain(8.4e-4),
        angle_stiffness: 0.065,
    };
    for (kind, seed) in [
        (TestKind::Compression, 1),
        (TestKind::Compression, 2),
        (TestKind::Tension, 3),
    ] {
        let spec = PackingSpec {
            theta: 1.2,
            protocol: BIDISPERSE,
            seed,
        };
        let sys = Packing::<3>::generate(&Shape::sized_box(Vector::<3>::repeat(0.01)), 400, &spec)
            .unwrap()
            .to_system_with(9.74e11, 2.435e11, 0.99, 3210.0, o)
            .unwrap();
        let nu = |solver| {
            let mut s = sys.clone();
            let spec = LoadSpec {
                solver,
                f_tol_rel: 1e-4,
                max_strain: 1e-9,
                ..LoadSpec::new(kind)
            };
            let c = loading::run(
                &mut s,
                Vector::<3>::zeros(),
                Vector::<3>::repeat(0.01),
                &spec,
            )
            .unwrap();
            c.probe_poissons_ratio
        };
        let (n, f) = (nu(Solver::Newton), nu(Solver::Fire));
        assert!((0.1..0.25).contains(&f), "{kind:?} seed {seed}: FIRE ν {f}");
        assert!(
            (n / f - 1.0).abs() < 2e-3,
            "{kind:?} seed {seed}: Newton ν {n}, FIRE ν {f}"
        );
    }
}

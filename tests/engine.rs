//! Physics invariants of the engine, each in 2D and 3D.
//!
//! Over 600 lines: one test binary per area (each binary is linked separately, so
//! splitting it would lengthen the suite's build); the tests in it are independent.
#![allow(clippy::needless_range_loop)]

mod common;
use common::perturb;
use dem_fit::dim::{self, Vector};
use dem_fit::engine::{Interactions, System, verlet};
use dem_fit::model::{ModelOptions, TensileCriterion};
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape, default_theta};
use rand::{RngExt, SeedableRng};

const ALPHA: f64 = 20e9;
const BETA: f64 = 350e9;
const GAMMA: f64 = 0.9;
const RHO: f64 = 3210.0;
const BIDISPERSE: Protocol = Protocol::Bidisperse { radius_ratio: 1.4 };
const POLYDISPERSE: Protocol = Protocol::Polydisperse { width: 0.25 };

fn packing<const D: usize>(n: usize, seed: u64) -> Packing<D> {
    let spec = PackingSpec {
        theta: default_theta::<D>(),
        protocol: Protocol::Relaxed,
        seed,
    };
    Packing::<D>::generate(&Shape::sized_box(Vector::<D>::repeat(0.01)), n, &spec).unwrap()
}

fn system<const D: usize>(n: usize, seed: u64) -> System<D> {
    system_with::<D>(n, seed, ModelOptions::PAPER)
}

fn system_with<const D: usize>(n: usize, seed: u64, options: ModelOptions) -> System<D> {
    packing::<D>(n, seed)
        .to_system_with(ALPHA, BETA, GAMMA, RHO, options)
        .unwrap()
}

/// The model options beyond the paper, all at once: the repulsion from 0.9·d0, a bond
/// strain of 0.02 % in tension (small enough for the random velocities of the dynamic
/// tests to break bonds) and bond-angle springs of stiffness κ = 0.3.
const EXTENDED: ModelOptions = ModelOptions {
    repulsion_onset: 0.9,
    tension: TensileCriterion::Strain(2e-4),
    angle_stiffness: 0.3,
};

fn total_potential<const D: usize>(sys: &mut System<D>) -> f64 {
    sys.compute_forces(true);
    sys.ledger.potential()
}

fn force_scale<const D: usize>(sys: &System<D>) -> f64 {
    // Force of one spring stretched by 1 % of R0.
    2.0 * BETA * sys.params.r0 * 0.01 * sys.params.r0
}

fn force_is_minus_energy_gradient<const D: usize>() {
    let sys = system::<D>(300, 3);
    check_gradient(sys, 0.02);
}

/// Finite differences of the total potential against the forces, after a random
/// displacement of up to `amp`·R0.
fn check_gradient<const D: usize>(mut sys: System<D>, amp: f64) {
    sys.interactions.failure = false;
    perturb(&mut sys, amp, 9);
    sys.compute_forces(false);
    let f = sys.f.clone();
    let h = 1e-7 * sys.params.r0;
    let mut checked = 0;
    let scale = force_scale(&sys);
    for i in (0..sys.len()).step_by(17) {
        for k in 0..D {
            let x0 = sys.x[i][k];
            sys.x[i][k] = x0 + h;
            let ep = total_potential(&mut sys);
            sys.x[i][k] = x0 - h;
            let em = total_potential(&mut sys);
            sys.x[i][k] = x0;
            let fd = -(ep - em) / (2.0 * h);
            assert!(
                (fd - f[i][k]).abs() <= 1e-5 * scale + 1e-6 * f[i][k].abs(),
                "particle {i} axis {k}: finite difference {fd:e} vs force {:e}",
                f[i][k]
            );
            checked += 1;
        }
    }
    assert!(checked >= 2 * D);
    // The perturbation must actually load both potentials, or the test proves nothing.
    sys.compute_forces(true);
    assert!(sys.ledger.spring > 0.0 && sys.ledger.repulsion > 0.0);
}

/// Polydisperse particles: bonds and Eq. 3 at R_i + R_j, and never-bonded pairs repel
/// from R_i + R_j. The sample is squeezed by 4 % so that never-bonded pairs come into
/// contact, which the test asserts.
fn polydisperse_force_is_minus_energy_gradient<const D: usize>() {
    let spec = PackingSpec {
        theta: if D == 2 { 0.95 } else { 0.75 },
        protocol: POLYDISPERSE,
        seed: 4,
    };
    let p =
        Packing::<D>::generate(&Shape::sized_box(Vector::<D>::repeat(0.01)), 400, &spec).unwrap();
    let mut sys = p.to_system(ALPHA, BETA, GAMMA, RHO).unwrap();
    for x in &mut sys.x {
        *x *= 0.96;
    }
    let net = &sys.network;
    let rad = &net.radius;
    assert!(rad.iter().any(|&r| r < 0.8 * p.r0) && rad.iter().any(|&r| r > 1.2 * p.r0));
    let contacts = dem_fit::engine::pairs_within(&sys.x, 2.0 * net.max_radius())
        .iter()
        .filter(|&&(i, j, d)| {
            !net.ever_bonded(i as usize, j as usize) && d < rad[i as usize] + rad[j as usize]
        })
        .count();
    assert!(contacts > 0, "no never-bonded pair in contact");
    check_gradient(sys, 0.01);
}

#[test]
fn polydisperse_force_is_minus_energy_gradient_2d() {
    polydisperse_force_is_minus_energy_gradient::<2>();
}

#[test]
fn polydisperse_force_is_minus_energy_gradient_3d() {
    polydisperse_force_is_minus_energy_gradient::<3>();
}

/// A polydisperse network bonds exactly the pairs closer than R_i + R_j and breaks a
/// bond in tension once it is stretched beyond R_i + R_j (not 2R0).
#[test]
fn polydisperse_bonds_and_breaks_at_the_sum_of_the_radii() {
    let spec = PackingSpec {
        theta: 0.95,
        protocol: POLYDISPERSE,
        seed: 2,
    };
    let p =
        Packing::<2>::generate(&Shape::sized_box(Vector::<2>::repeat(0.01)), 500, &spec).unwrap();
    let net = &p.network;
    let pairs = dem_fit::engine::pairs_within(&p.x, 2.0 * net.max_radius());
    for &(i, j, d) in &pairs {
        let (i, j) = (i as usize, j as usize);
        assert_eq!(net.ever_bonded(i, j), d < net.radius[i] + net.radius[j]);
    }
    // Stretch one bond of a small-small or mixed pair to just below and just beyond its
    // R_i + R_j: it breaks only beyond.
    let b = (0..net.bonds.len())
        .find(|&b| {
            let bd = net.bonds[b];
            net.radius[bd.i as usize] + net.radius[bd.j as usize] < 1.9 * p.r0
        })
        .expect("a bond between smaller particles");
    let bd = net.bonds[b];
    let cut = net.radius[bd.i as usize] + net.radius[bd.j as usize];
    for (factor, breaks) in [(0.999, false), (1.001, true)] {
        let broke = breaks_when_stretched(&p, ModelOptions::PAPER, b, factor * cut);
        assert_eq!(broke, breaks, "factor {factor}");
    }
}

/// Whether bond `b` of a fresh system of `p` under `options` breaks when its second
/// particle is moved to distance `d` (m) from its first along the bond.
fn breaks_when_stretched(p: &Packing<2>, options: ModelOptions, b: usize, d: f64) -> bool {
    let mut sys = p.to_system_with(ALPHA, BETA, GAMMA, RHO, options).unwrap();
    let bd = p.network.bonds[b];
    let (i, j) = (bd.i as usize, bd.j as usize);
    let u = (sys.x[j] - sys.x[i]).normalize();
    sys.x[j] = sys.x[i] + u * d;
    sys.evaluate(false);
    !sys.network.bond_intact(b)
}

#[test]
fn force_is_minus_energy_gradient_2d() {
    force_is_minus_energy_gradient::<2>();
}

#[test]
fn force_is_minus_energy_gradient_3d() {
    force_is_minus_energy_gradient::<3>();
}

fn forces_sum_to_zero<const D: usize>() {
    let mut sys = system::<D>(400, 4);
    perturb(&mut sys, 0.05, 1);
    sys.compute_forces(false);
    let total: Vector<D> = sys.f.iter().sum();
    let largest = sys.f.iter().map(|f| f.norm()).fold(0.0, f64::max);
    assert!(largest > 0.0);
    assert!(
        total.norm() <= 1e-12 * largest * sys.len() as f64,
        "Σ F = {total:?}, max |F| = {largest:e}"
    );
}

#[test]
fn forces_sum_to_zero_2d() {
    forces_sum_to_zero::<2>();
}

#[test]
fn forces_sum_to_zero_3d() {
    forces_sum_to_zero::<3>();
}

fn packing_is_force_free<const D: usize>(protocol: Protocol, theta: f64) {
    packing_is_force_free_with::<D>(protocol, theta, ModelOptions::PAPER);
    packing_is_force_free_with::<D>(protocol, theta, EXTENDED);
}

/// Under the model options too: every bond at its d0 is above the onset λ·d0 and inside
/// (1 + ε_t)·d0.
fn packing_is_force_free_with<const D: usize>(
    protocol: Protocol,
    theta: f64,
    options: ModelOptions,
) {
    let spec = PackingSpec {
        theta,
        protocol,
        seed: 5,
    };
    let p =
        Packing::<D>::generate(&Shape::sized_box(Vector::<D>::repeat(0.01)), 500, &spec).unwrap();
    let mut sys = p.to_system_with(ALPHA, BETA, GAMMA, RHO, options).unwrap();
    let broken = sys.evaluate(true);
    assert_eq!(broken, 0, "a fresh packing must not break bonds");
    let scale = force_scale(&sys);
    let fmax = sys.f.iter().map(|f| f.norm()).fold(0.0, f64::max);
    // Round-off only: d0 is the distance itself, so each term is zero up to ~1e-16 relative.
    assert!(
        fmax <= 1e-9 * scale,
        "max |F| = {fmax:e} N in a fresh packing (scale {scale:e} N)"
    );
    assert!(
        sys.ledger.potential() <= 1e-20 * sys.len() as f64,
        "potential {:e} J",
        sys.ledger.potential()
    );
}

#[test]
fn packings_are_force_free_2d() {
    packing_is_force_free::<2>(Protocol::Relaxed, 0.9);
    packing_is_force_free::<2>(Protocol::Random { d_min_r0: 1.0 }, 1.5);
    packing_is_force_free::<2>(BIDISPERSE, 1.2);
    packing_is_force_free::<2>(BIDISPERSE, 2.2);
    packing_is_force_free::<2>(POLYDISPERSE, 0.95);
}

#[test]
fn packings_are_force_free_3d() {
    packing_is_force_free::<3>(Protocol::Relaxed, 0.75);
    packing_is_force_free::<3>(Protocol::Random { d_min_r0: 1.0 }, 1.2);
    packing_is_force_free::<3>(BIDISPERSE, 1.0);
    packing_is_force_free::<3>(POLYDISPERSE, 0.75);
}

/// The unordered network: the quench of the bidisperse mixture gives no crystal grains
/// (2D: |ψ6| well below the relaxed polycrystal's 0.95 and an orientational correlation
/// of a particle or two; 3D: no crystal-like particle to speak of).
#[test]
fn bidisperse_packings_are_unordered() {
    let shape = Shape::sized_box(Vector::<2>::repeat(0.01));
    for (theta, protocol) in [
        (1.0, Protocol::Relaxed),
        (1.2, BIDISPERSE),
        (2.2, BIDISPERSE),
    ] {
        let spec = PackingSpec {
            theta,
            protocol,
            seed: 3,
        };
        let h = Packing::<2>::generate(&shape, 2500, &spec)
            .unwrap()
            .hexatic()
            .unwrap();
        if protocol == Protocol::Relaxed {
            assert!(h.psi6_mean > 0.9, "relaxed Θ = {theta}: {h:?}");
            assert!(h.correlation_r0.is_none_or(|r| r > 8.0), "{h:?}");
        } else {
            assert!(h.psi6_mean < 0.7, "bidisperse Θ = {theta}: {h:?}");
            assert!(h.correlation_r0.is_some_and(|r| r <= 4.0), "{h:?}");
        }
    }
    let spec = PackingSpec {
        theta: 1.0,
        protocol: BIDISPERSE,
        seed: 3,
    };
    let s = Packing::<3>::generate(&Shape::sized_box(Vector::<3>::repeat(0.01)), 2000, &spec)
        .unwrap()
        .steinhardt()
        .unwrap();
    assert!(s.crystal_fraction < 0.02, "{s:?}");
}

/// Runs `f` on a packing of several parallel tasks' worth of particles (so that two
/// threads really split the work), made and used on a pool of `threads` threads.
fn on_pool<T: Send>(
    threads: usize,
    theta: f64,
    protocol: Protocol,
    f: impl FnOnce(Packing<2>) -> T + Send,
) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| {
            let spec = PackingSpec {
                theta,
                protocol,
                seed: 9,
            };
            let n = 3 * dem_fit::engine::par::MIN_TASK * dem_fit::engine::par::CHUNK;
            f(
                Packing::<2>::generate(&Shape::sized_box(Vector::<2>::repeat(0.01)), n, &spec)
                    .unwrap(),
            )
        })
}

/// The bidisperse packing is the same for any thread count (the quench's forces are
/// summed per particle in a fixed order).
#[test]
fn bidisperse_packing_is_the_same_for_any_thread_count() {
    let make = |threads: usize| on_pool(threads, 2.0, BIDISPERSE, |p| p.x);
    assert_eq!(make(1), make(2));
}

/// The relaxed packing is the same for any thread count.
#[test]
fn relaxed_packing_is_the_same_for_any_thread_count() {
    let make = |threads: usize| on_pool(threads, default_theta::<2>(), Protocol::Relaxed, |p| p.x);
    assert_eq!(make(1), make(2));
}

/// A polydisperse packing and a breaking run on it are the same for any thread count.
#[test]
fn polydisperse_run_is_the_same_for_any_thread_count() {
    let run = |threads: usize| {
        on_pool(threads, 0.95, POLYDISPERSE, |p| {
            let mut sys = p.to_system(ALPHA, BETA, GAMMA, RHO).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            for v in &mut sys.v {
                *v = Vector::<2>::from_fn(|_, _| rng.random_range(-5.0..5.0));
            }
            let dt = sys.default_dt(dem_fit::engine::DEFAULT_DT_FACTOR);
            let broken = verlet::run(&mut sys, dt, 200);
            (sys.x, broken)
        })
    };
    let (x1, b1) = run(1);
    let (x2, b2) = run(2);
    assert!(b1 > 0, "the run must break bonds");
    assert_eq!(b1, b2);
    assert_eq!(x1, x2);
}

/// Elastic run (no failure): 10⁴ velocity-Verlet steps at the default time step conserve
/// the ledger total. Measured: see docs/architecture.md, "Tests" (relative drift printed by this test).
fn elastic_run_conserves_energy<const D: usize>(options: ModelOptions) {
    let mut sys = system_with::<D>(300, 6, options);
    sys.interactions = Interactions {
        cohesion: true,
        repulsion: true,
        failure: false,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    for v in &mut sys.v {
        *v = Vector::<D>::from_fn(|_, _| rng.random_range(-1.0..1.0));
    }
    let dt = sys.default_dt(dem_fit::engine::DEFAULT_DT_FACTOR);
    sys.refresh_energies();
    let e0 = sys.ledger.total();
    let p0 = sys.momentum();
    let mut worst: f64 = 0.0;
    for _ in 0..100 {
        verlet::run(&mut sys, dt, 100);
        sys.refresh_energies();
        worst = worst.max(((sys.ledger.total() - e0) / e0).abs());
    }
    let dp = (sys.momentum() - p0).norm();
    let pscale: f64 = sys.mass.iter().zip(&sys.v).map(|(m, v)| m * v.norm()).sum();
    eprintln!(
        "{D}D elastic run, 10^4 steps at dt = {dt:e} s: max |ΔE/E| = {worst:e}, |Δp|/Σm|v| = {:e}",
        dp / pscale
    );
    assert!(worst < 2e-3, "energy drift {worst:e}");
    assert!(dp <= 1e-12 * pscale, "momentum drift {dp:e}");
    // Energy was exchanged between kinetic and potential, or the run tested nothing.
    assert!(sys.ledger.potential() > 0.1 * e0);
}

#[test]
fn elastic_run_conserves_energy_2d() {
    elastic_run_conserves_energy::<2>(ModelOptions::PAPER);
    elastic_run_conserves_energy::<2>(EXTENDED);
}

#[test]
fn elastic_run_conserves_energy_3d() {
    elastic_run_conserves_energy::<3>(ModelOptions::PAPER);
    elastic_run_conserves_energy::<3>(EXTENDED);
}

/// With failure on, the ledger (kinetic + potential + dissipated) is still balanced.
/// Returns the relative imbalance after 3000·`refine` steps of dt/`refine`.
fn breaking_run_imbalance<const D: usize>(options: ModelOptions, refine: usize) -> f64 {
    let mut sys = system_with::<D>(300, 7, options);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for v in &mut sys.v {
        *v = Vector::<D>::from_fn(|_, _| rng.random_range(-4.0..4.0));
    }
    let dt = sys.default_dt(dem_fit::engine::DEFAULT_DT_FACTOR) / refine as f64;
    sys.refresh_energies();
    let e0 = sys.ledger.total();
    let broken = verlet::run(&mut sys, dt, 3000 * refine);
    sys.refresh_energies();
    assert!(broken > 0, "the run must break bonds to test the ledger");
    assert!(sys.ledger.dissipated > 0.0);
    assert_eq!(sys.network.n_broken, broken);
    (sys.ledger.total() - e0) / e0
}

/// The paper's model balances to 5·10⁻³ at the default step. With the bond-strain
/// criterion hundreds of bonds break in this run. A bond breaks after the second
/// half-kick of the step that takes it past its criterion (`engine::verlet`), so the
/// imbalance is of second order in dt, as for smooth forces: it must fall at least 10×
/// when the step is 4× shorter (16× for second order; a break that drops half of its last
/// step's impulse is of first order, 4×), and be below 10⁻³ at the default step.
fn breaking_run_balances_the_ledger<const D: usize>() {
    let rel = breaking_run_imbalance::<D>(ModelOptions::PAPER, 1);
    assert!(rel.abs() < 5e-3, "paper: ledger imbalance {rel:e}");
    let coarse = breaking_run_imbalance::<D>(EXTENDED, 1);
    let fine = breaking_run_imbalance::<D>(EXTENDED, 4);
    eprintln!("{D}D extended: imbalance {coarse:e} at dt, {fine:e} at dt/4");
    assert!(
        coarse.abs() < 1e-3,
        "extended: ledger imbalance {coarse:e} at the default step"
    );
    assert!(
        fine.abs() < 0.1 * coarse.abs(),
        "extended: the imbalance is not of second order in dt: {coarse:e} → {fine:e}"
    );
}

#[test]
fn breaking_run_balances_the_ledger_2d() {
    breaking_run_balances_the_ledger::<2>();
}

#[test]
fn breaking_run_balances_the_ledger_3d() {
    breaking_run_balances_the_ledger::<3>();
}

fn forces_are_invariant_under_translation_and_rotation<const D: usize>() {
    let mut sys = system::<D>(300, 8);
    perturb(&mut sys, 0.03, 4);
    sys.compute_forces(false);
    let f0 = sys.f.clone();
    let scale = f0.iter().map(|f| f.norm()).fold(0.0, f64::max);
    assert!(scale > 0.0);
    let x0 = sys.x.clone();
    // Translation by a few millimetres.
    let shift = Vector::<D>::from_fn(|k, _| 0.003 * (k as f64 + 1.0));
    for x in &mut sys.x {
        *x += shift;
    }
    sys.contacts.build(&sys.x, &sys.network);
    sys.compute_forces(false);
    for (a, b) in f0.iter().zip(&sys.f) {
        assert!(
            (a - b).norm() <= 1e-8 * scale,
            "translation changed a force: {a:?} vs {b:?}"
        );
    }
    // Rotation about the origin.
    let r = dim::rotation::<D>([0.7, -0.3, 1.1]);
    for (x, x0) in sys.x.iter_mut().zip(&x0) {
        *x = r * x0;
    }
    sys.contacts.build(&sys.x, &sys.network);
    sys.compute_forces(false);
    for (a, b) in f0.iter().zip(&sys.f) {
        assert!(
            (r * a - b).norm() <= 1e-8 * scale,
            "rotation: {:?} vs {b:?}",
            r * a
        );
    }
}

#[test]
fn forces_are_invariant_under_translation_and_rotation_2d() {
    forces_are_invariant_under_translation_and_rotation::<2>();
}

#[test]
fn forces_are_invariant_under_translation_and_rotation_3d() {
    forces_are_invariant_under_translation_and_rotation::<3>();
}

/// Dynamics with breaking: bitwise identical for 1 and 2 threads (the packings' own
/// thread independence is tested below, so one packing serves both runs).
fn same_result_for_any_thread_count<const D: usize>(options: ModelOptions) {
    // N of several parallel tasks (each at least MIN_TASK chunks of CHUNK particles), so
    // that the two threads really split the work.
    let n = 3 * dem_fit::engine::par::MIN_TASK * dem_fit::engine::par::CHUNK;
    let start = system_with::<D>(n, 11, options);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sys = start.clone();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            for v in &mut sys.v {
                *v = Vector::<D>::from_fn(|_, _| rng.random_range(-5.0..5.0));
            }
            let dt = sys.default_dt(dem_fit::engine::DEFAULT_DT_FACTOR);
            let broken = verlet::run(&mut sys, dt, 300);
            sys.refresh_energies();
            (sys.x, sys.v, broken, sys.ledger)
        })
    };
    let (x1, v1, b1, l1) = run(1);
    let (x2, v2, b2, l2) = run(2);
    assert!(b1 > 0, "the run must break bonds");
    assert_eq!(b1, b2);
    assert_eq!(l1, l2);
    assert!(x1.iter().zip(&x2).all(|(a, b)| a == b), "positions differ");
    assert!(v1.iter().zip(&v2).all(|(a, b)| a == b), "velocities differ");
}

#[test]
fn same_result_for_any_thread_count_2d() {
    same_result_for_any_thread_count::<2>(ModelOptions::PAPER);
    same_result_for_any_thread_count::<2>(EXTENDED);
}

#[test]
fn same_result_for_any_thread_count_3d() {
    same_result_for_any_thread_count::<3>(ModelOptions::PAPER);
    same_result_for_any_thread_count::<3>(EXTENDED);
}

fn rigidity_error_fires<const D: usize>(theta: f64) {
    let spec = PackingSpec {
        theta,
        protocol: Protocol::Relaxed,
        seed: 1,
    };
    let p =
        Packing::<D>::generate(&Shape::sized_box(Vector::<D>::repeat(0.01)), 400, &spec).unwrap();
    let err = p.check_rigid().unwrap_err().to_string();
    assert!(
        err.contains("not rigid") && err.contains("--theta"),
        "{err}"
    );
    assert!(packing::<D>(400, 1).check_rigid().is_ok());
}

#[test]
fn rigidity_error_fires_2d() {
    rigidity_error_fires::<2>(0.8);
}

#[test]
fn rigidity_error_fires_3d() {
    rigidity_error_fires::<3>(0.6);
}

fn impossible_packings_are_clear_errors<const D: usize>() {
    let shape = Shape::sized_box(Vector::<D>::repeat(0.01));
    let spec = |theta, protocol| PackingSpec {
        theta,
        protocol,
        seed: 1,
    };
    let t = std::time::Instant::now();
    let too_dense =
        Packing::<D>::generate(&shape, 1000, &spec(3.0, Protocol::Random { d_min_r0: 1.5 }));
    let msg = too_dense.unwrap_err().to_string();
    assert!(msg.contains("theta") && msg.contains("d_min"), "{msg}");
    assert!(
        t.elapsed().as_secs() < 5,
        "an impossible request must fail fast"
    );
    let msg = Packing::<D>::generate(&shape, 0, &spec(0.9, Protocol::Relaxed))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("n = 0"), "{msg}");
    let flat = Shape::Box {
        lo: vec![0.0; D],
        hi: (0..D).map(|k| if k == 0 { 0.0 } else { 0.01 }).collect(),
    };
    let msg = Packing::<D>::generate(&flat, 100, &spec(0.9, Protocol::Relaxed))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("size"), "{msg}");
    let msg = Packing::<D>::generate(&shape, 100, &spec(-1.0, Protocol::Relaxed))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("theta"), "{msg}");
    let msg = Packing::<D>::generate(&shape, 100, &spec(1.0, Protocol::Random { d_min_r0: 0.0 }))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("d_min"), "{msg}");
    let p = packing::<D>(100, 1);
    let msg = p
        .to_system(ALPHA, -1.0, GAMMA, RHO)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("beta"), "{msg}");
    let msg = p.to_system(ALPHA, BETA, 1.2, RHO).unwrap_err().to_string();
    assert!(msg.contains("gamma"), "{msg}");
}

#[test]
fn impossible_packings_are_clear_errors_2d() {
    impossible_packings_are_clear_errors::<2>();
}

#[test]
fn impossible_packings_are_clear_errors_3d() {
    impossible_packings_are_clear_errors::<3>();
}

/// Θ is the packing fraction at R0, and the sample has the material's density.
fn theta_and_density_are_as_requested<const D: usize>() {
    let p = packing::<D>(400, 2);
    let measure = p.shape.measure::<D>();
    let theta = p.len() as f64 * dim::particle_measure::<D>(p.r0) / measure;
    assert!((theta - default_theta::<D>()).abs() < 1e-12);
    let total_mass = p.particle_mass(RHO) * p.len() as f64;
    assert!((total_mass - RHO * dim::volume::<D>(measure, p.r0)).abs() < 1e-12 * total_mass);
}

#[test]
fn theta_and_density_are_as_requested_2d() {
    theta_and_density_are_as_requested::<2>();
}

#[test]
fn theta_and_density_are_as_requested_3d() {
    theta_and_density_are_as_requested::<3>();
}

/// Shapes for impact scenes: a packing cut to a ball keeps only particles inside, with
/// about the requested number and the requested Θ.
fn ball_packing<const D: usize>() {
    let center = vec![0.005; D];
    let shape = Shape::Ball {
        center: center.clone(),
        radius: 0.005,
    };
    let spec = PackingSpec {
        theta: default_theta::<D>(),
        protocol: Protocol::Relaxed,
        seed: 3,
    };
    let p = Packing::<D>::generate(&shape, 800, &spec).unwrap();
    let c = Vector::<D>::from_column_slice(&center);
    assert!(p.x.iter().all(|x| (x - c).norm() < 0.005));
    let n = p.len() as f64;
    assert!((n - 800.0).abs() < 0.1 * 800.0, "got {n} particles");
    let theta = n * dim::particle_measure::<D>(p.r0) / shape.measure::<D>();
    assert!((theta - default_theta::<D>()).abs() < 0.1 * default_theta::<D>());
    // Bonds never cross the cut: every bonded pair is closer than 2R0.
    assert!(p.network.bonds.iter().all(|b| b.d0 < 2.0 * p.r0));
}

#[test]
fn ball_packing_2d() {
    ball_packing::<2>();
}

#[test]
fn ball_packing_3d() {
    ball_packing::<3>();
}

/// `System::relax` (FIRE on a crew of threads for a system of several chunks) does the
/// same iterations, bit for bit, as `fire::minimize` on one thread, with repulsion on
/// (perturbed: pairs pushed inside d0 and the contact list rebuilt) and off.
fn crew_relaxation_equals_plain_fire<const D: usize>() {
    use dem_fit::engine::{FireParams, fire};
    let n = 3 * dem_fit::engine::par::CHUNK;
    let relax = |threads: usize, crew: bool, repulsion: bool, options: ModelOptions| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sys = system_with::<D>(n, 3, options);
            sys.interactions.repulsion = repulsion;
            perturb(&mut sys, 0.2, 9);
            // A few particles held fixed, as platens are.
            for im in sys.inv_mass.iter_mut().step_by(97) {
                *im = 0.0;
            }
            let dt = sys.default_dt(dem_fit::engine::DEFAULT_DT_FACTOR);
            let r0 = sys.params.r0;
            let p = FireParams::new(dt, 0.02 * r0, 1e-5 * BETA * r0 * r0, 20_000);
            let builds = sys.contacts.builds();
            let report = if crew {
                sys.relax(&p, &mut Vec::new())
            } else {
                fire::minimize(&mut sys, &p, &mut Vec::new())
            };
            (report, sys.x, sys.contacts.builds() - builds)
        })
    };
    for (repulsion, options) in [
        (true, ModelOptions::PAPER),
        (false, ModelOptions::PAPER),
        (true, EXTENDED),
    ] {
        let (r1, x1, b1) = relax(1, false, repulsion, options);
        let (r2, x2, b2) = relax(2, true, repulsion, options);
        assert!(r1.converged && r1.iterations > 50, "{r1:?}");
        assert_eq!(r1, r2, "repulsion {repulsion}");
        assert_eq!(b1, b2);
        if repulsion {
            assert!(
                b1 > 1,
                "the contact list must be rebuilt during the relaxation"
            );
        }
        assert!(x1.iter().zip(&x2).all(|(a, b)| a == b), "positions differ");
    }
}

#[test]
fn crew_relaxation_equals_plain_fire_2d() {
    crew_relaxation_equals_plain_fire::<2>();
}

#[test]
fn crew_relaxation_equals_plain_fire_3d() {
    crew_relaxation_equals_plain_fire::<3>();
}

/// Model options: the repulsion from λ·d0 and the bond-strain criterion. Forces are minus
/// the energy gradient across the onset: the perturbation puts bonds below λ·d0 (repulsion
/// on) and between λ·d0 and d0 (compressed, the spring alone), which the test asserts.
fn extended_force_is_minus_energy_gradient<const D: usize>() {
    let mut sys = system_with::<D>(300, 3, EXTENDED);
    perturb(&mut sys, 0.15, 21);
    let net = &sys.network;
    let (mut below, mut between) = (0, 0);
    for b in 0..net.bonds.len() {
        let d = (sys.x[net.bj[b] as usize] - sys.x[net.bi[b] as usize]).norm();
        let d0 = net.bd0[b];
        if d < 0.9 * d0 {
            below += 1;
        } else if d < d0 {
            between += 1;
        }
    }
    assert!(
        below > 0 && between > 0,
        "below λd0: {below}, between: {between}"
    );
    // check_gradient perturbs again (seed 9, 0.01 R0) from this state.
    check_gradient(sys, 0.01);
}

#[test]
fn extended_force_is_minus_energy_gradient_2d() {
    extended_force_is_minus_energy_gradient::<2>();
}

#[test]
fn extended_force_is_minus_energy_gradient_3d() {
    extended_force_is_minus_energy_gradient::<3>();
}

/// With λ < 1 the repulsion of a bonded pair starts at λ·d0 (one pair alone): just above
/// it the pair carries the spring force alone, below it the repulsion adds on, and the
/// force is continuous there.
#[test]
fn the_repulsion_starts_at_the_onset() {
    let (r0, d0) = (1e-4, 1.8e-4);
    let force_at = |factor: f64, options: ModelOptions| {
        let x = vec![Vector::<2>::zeros(), Vector::<2>::new(factor * d0, 0.0)];
        let net = dem_fit::engine::BondNetwork::from_pairs(vec![r0; 2], &[(0, 1, d0)]);
        let params = dem_fit::model::ModelParams {
            alpha: ALPHA,
            beta: BETA,
            gamma: 0.5,
            r0,
            options,
        };
        let mut sys = System::new(x, vec![1e-9; 2], net, params);
        sys.compute_forces(true);
        (sys.f[1][0], sys.ledger.repulsion)
    };
    let spring = |factor: f64| -2.0 * BETA * r0 * (factor - 1.0) * d0;
    for (factor, on) in [
        (0.95, false),
        (0.9 + 1e-9, false),
        (0.9 - 1e-4, true),
        (0.85, true),
    ] {
        let (f, e_rep) = force_at(factor, EXTENDED);
        assert_eq!(
            e_rep > 0.0,
            on,
            "factor {factor}: repulsion energy {e_rep:e}"
        );
        if on {
            assert!(f > spring(factor), "factor {factor}: no repulsion in {f:e}");
        } else {
            assert!(
                (f - spring(factor)).abs() <= 1e-9 * spring(factor).abs(),
                "factor {factor}: {f:e} is not the spring's {:e}",
                spring(factor)
            );
            // The paper's repulsion acts from d0 on.
            assert!(force_at(factor, ModelOptions::PAPER).1 > 0.0);
        }
    }
    let (f_above, _) = force_at(0.9 + 1e-9, EXTENDED);
    let (f_below, _) = force_at(0.9 - 1e-9, EXTENDED);
    assert!(
        (f_above - f_below).abs() < 1e-6 * f_above.abs(),
        "the force jumps at the onset: {f_above:e} vs {f_below:e}"
    );
}

/// The bond-strain criterion breaks a bond once d > (1 + ε_t)·d0, and not before.
#[test]
fn the_bond_strain_criterion_breaks_at_one_plus_eps_t() {
    let p = packing::<2>(300, 2);
    for b in [0, p.network.bonds.len() / 2] {
        let bd = p.network.bonds[b];
        for (factor, breaks) in [(1.00019, false), (1.00021, true)] {
            let broke = breaks_when_stretched(&p, EXTENDED, b, factor * bd.d0);
            assert_eq!(broke, breaks, "bond {b} factor {factor}");
        }
    }
}

/// The angle stage in SIMD lanes (SSE2, and AVX2 where the CPU has it) gives exactly
/// `AngleList::eval` for every angle, broken ones included, and stage 2 sums each
/// particle's angle forces in angle order, bit for bit, on a perturbed packing with
/// broken bonds, in 2D and 3D.
#[test]
fn the_angle_lanes_match_the_scalar_angle_bit_for_bit() {
    fn check<const D: usize>(n: usize) {
        let mut sys = system_with::<D>(n, 7, EXTENDED);
        perturb(&mut sys, 0.02, 3);
        let flagged = sys.compute_forces(true);
        let broken = sys.apply_breaks(flagged);
        assert!(
            broken > 0 && broken < sys.network.bonds.len(),
            "{D}D: {broken} broken"
        );
        let k = sys.params.kernel().k_angle;
        let (na, np) = (sys.angles.len(), sys.len());
        let mut paths = vec![false];
        if dem_fit::engine::simd_avx2_available() {
            paths.push(true);
        }
        for avx2 in paths {
            let mut buf = vec![f64::NAN; 2 * D * na];
            let e = sys
                .angles
                .forces_chunk(0..np, &sys.x, &sys.network, k, &mut buf, avx2);
            let (mut e_ref, mut live) = (0.0, 0);
            for a in 0..na {
                let (ea, fj, fk) = sys.angles.eval(a, &sys.x, &sys.network, k);
                e_ref += ea;
                live += usize::from(ea > 0.0);
                for c in 0..D {
                    assert_eq!(
                        buf[2 * D * a + c].to_bits(),
                        fj[c].to_bits(),
                        "{D}D angle {a}"
                    );
                    assert_eq!(
                        buf[2 * D * a + D + c].to_bits(),
                        fk[c].to_bits(),
                        "{D}D angle {a}"
                    );
                }
            }
            assert!(live > 0 && live < na, "{D}D: {live} of {na} angles intact");
            assert_eq!(e.to_bits(), e_ref.to_bits(), "{D}D avx2 {avx2}");
            let mut fs = vec![Vector::<D>::zeros(); np];
            sys.angles.gather_chunk(0..np, &buf, &mut fs);
            let al = &sys.angles;
            for (p, f) in fs.iter().enumerate() {
                let mut r = Vector::<D>::zeros();
                for &code in &al.entries[al.row_start[p] as usize..al.row_start[p + 1] as usize] {
                    let o = 2 * D * (code / 3) as usize;
                    let end = |s: usize| Vector::<D>::from_fn(|c, _| buf[o + s + c]);
                    match code % 3 {
                        0 => r -= end(0) + end(D),
                        1 => r += end(0),
                        _ => r += end(D),
                    }
                }
                for c in 0..D {
                    assert_eq!(f[c].to_bits(), r[c].to_bits(), "{D}D particle {p}");
                }
            }
        }
    }
    check::<2>(400);
    check::<3>(300);
}

/// Bond-angle springs: zero with zero force at rest, present on every pair of bonds of a
/// particle, and gone with either bond (their energy moves to `dissipated`).
#[test]
fn angle_springs_act_between_intact_bonds_only() {
    let p = packing::<2>(300, 4);
    let angles_of = |i: usize| {
        let z = p.network.row(i).len();
        z * (z - 1) / 2
    };
    let mut sys = p.to_system_with(ALPHA, BETA, GAMMA, RHO, EXTENDED).unwrap();
    assert_eq!(
        sys.angles.len(),
        (0..sys.len()).map(angles_of).sum::<usize>()
    );
    sys.compute_forces(true);
    assert!(
        sys.ledger.spring <= 1e-25,
        "angle energy at rest {:e}",
        sys.ledger.spring
    );
    // Bend: move one particle sideways; its angles store energy; break one of its bonds
    // by hand through the failure pass and check that the energy goes to `dissipated`.
    let i = (0..sys.len())
        .find(|&i| p.network.row(i).len() >= 3)
        .unwrap();
    let off = 0.05 * sys.params.r0;
    sys.x[i][0] += off;
    sys.interactions.failure = false;
    sys.compute_forces(true);
    let bent = sys.ledger.potential();
    assert!(bent > 0.0);
    let b = (sys.network.entry(p.network.row(i).start)).j;
    let bond = (0..sys.network.bonds.len())
        .find(|&k| {
            let bd = sys.network.bonds[k];
            (bd.i as usize == i && bd.j == b) || (bd.j as usize == i && bd.i == b)
        })
        .unwrap();
    // Stretch that bond beyond (1 + ε_t)·d0 and let the failure pass break it.
    let (bi, bj) = (
        sys.network.bonds[bond].i as usize,
        sys.network.bonds[bond].j as usize,
    );
    let u = (sys.x[bj] - sys.x[bi]).normalize();
    sys.x[bj] += u * (1e-3 * sys.network.bonds[bond].d0);
    sys.interactions.failure = true;
    sys.compute_forces(true);
    let before = sys.ledger.potential();
    let flagged = sys.compute_forces(true);
    let broken = sys.apply_breaks(flagged);
    assert!(broken >= 1 && !sys.network.bond_intact(bond));
    let after_ledger = sys.ledger.potential() + sys.ledger.dissipated;
    let f_after_break = sys.f.clone();
    sys.compute_forces(true);
    // The ledger moved exactly what the potential lost, and the forces after the pass are
    // those of the potential without the broken bonds and their angles.
    assert!(
        (after_ledger - before).abs() <= 1e-12 * before,
        "ledger {after_ledger:e} vs {before:e}"
    );
    assert!(
        (sys.ledger.potential() + sys.ledger.dissipated - before).abs() <= 1e-9 * before,
        "potential after the break {:e} + dissipated {:e} vs {before:e}",
        sys.ledger.potential(),
        sys.ledger.dissipated
    );
    let scale = force_scale(&sys);
    for (a, b) in f_after_break.iter().zip(&sys.f) {
        assert!((a - b).norm() <= 1e-9 * scale, "{a:?} vs {b:?}");
    }
}

/// Sleeping chunks with angle springs: one particle j moves, chosen so that the other
/// end k of one of its angles lies in a chunk that no bond or contact of j reaches; the
/// rest start at rest. With a wake threshold of 10⁻⁴ m/s (far below j's 1 m/s and far
/// above the round-off velocities of particles at rest) the run with sleeping chunks
/// follows the full computation to round-off while chunks still sleep. An angle's force
/// on one end depends on the other end, two bonds away: waking only the chunks one bond
/// away would leave k at rest for a step, an error many orders above round-off.
#[test]
fn sleeping_with_angle_springs_follows_the_full_computation() {
    const CHUNK: usize = 1024;
    let base = system_with::<2>(20000, 3, EXTENDED);
    let mut base = base;
    base.evaluate(false);
    let rows = |s: &System<2>, i: usize| -> Vec<usize> {
        let net = &s.network;
        let mut v: Vec<usize> = net.nbr[net.row(i)].iter().map(|&j| j as usize).collect();
        v.extend(
            s.contacts.neighbours[s.contacts.row(i)]
                .iter()
                .map(|&j| j as usize),
        );
        v
    };
    let (j, k) = (0..base.len())
        .find_map(|j| {
            let near: Vec<usize> = rows(&base, j).iter().map(|&q| q / CHUNK).collect();
            let net = &base.network;
            net.nbr[net.row(j)].iter().find_map(|&i| {
                net.nbr[net.row(i as usize)]
                    .iter()
                    .map(|&k| k as usize)
                    .find(|&k| k / CHUNK != j / CHUNK && !near.contains(&(k / CHUNK)))
                    .map(|k| (j, k))
            })
        })
        .expect("an angle whose far end lies in a chunk one bond does not reach");
    let dt = base.default_dt(dem_fit::engine::DEFAULT_DT_FACTOR);
    let run = |sleep: bool| {
        let mut sys = base.clone();
        sys.v[j] = Vector::<2>::new(1.0, 0.5);
        if sleep {
            sys.enable_sleep();
        }
        let mut awake = 0;
        for _ in 0..2 {
            verlet::half_kick(&mut sys, dt);
            verlet::drift(&mut sys, dt, None);
            if sleep {
                awake = sys.wake_reached(1e-4);
            }
            sys.evaluate(false);
            verlet::half_kick(&mut sys, dt);
        }
        (sys, awake)
    };
    let ((full, _), (slept, awake)) = (run(false), run(true));
    let chunks = full.len().div_ceil(CHUNK);
    assert!(awake < chunks, "every chunk woke: {awake} of {chunks}");
    let moved = (full.x[j] - base.x[j]).norm();
    let far = (full.x[k] - base.x[k]).norm();
    assert!(
        far > 1e-6 * moved,
        "the far end moved {far:e} m, j {moved:e} m"
    );
    let err = full
        .x
        .iter()
        .zip(&slept.x)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(
        err <= 1e-9 * far,
        "positions differ by {err:e} m (far end moved {far:e} m)"
    );
}

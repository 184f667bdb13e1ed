//! Quasi-static tests: the paper's Fig. 4 at small N, bimodularity, and hard cases that
//! must stay numerically stable.
//!
//! Over 600 lines: one test binary per area (each binary is linked separately, so
//! splitting it would lengthen the suite's build); the tests in it are independent.

use dem_fit::app::curve::{CurveOptions, curve_csv, run_one};
use dem_fit::dim::Vector;
use dem_fit::engine::System;
use dem_fit::loading::{self, Curve, LoadSpec, TestKind};
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape};

const SIZE: f64 = 0.01;

fn sample<const D: usize>(
    n: usize,
    theta: f64,
    protocol: Protocol,
    seed: u64,
    alpha: f64,
    gamma: f64,
) -> System<D> {
    let spec = PackingSpec {
        theta,
        protocol,
        seed,
    };
    let p = Packing::<D>::generate(&Shape::sized_box(Vector::<D>::repeat(SIZE)), n, &spec).unwrap();
    p.to_system(alpha, 350e9, gamma, 3210.0).unwrap()
}

fn run<const D: usize>(sys: &mut System<D>, spec: &LoadSpec) -> Curve {
    loading::run(sys, Vector::<D>::zeros(), Vector::<D>::repeat(SIZE), spec).unwrap()
}

/// The curve is finite and no particle went anywhere absurd (beyond one sample length
/// around the sample).
fn assert_sane<const D: usize>(c: &Curve, sys: &System<D>, what: &str) {
    assert!(c.points.len() >= 2, "{what}: no loaded point");
    for p in &c.points {
        assert!(
            p.stress_pa.is_finite() && p.spring_j.is_finite() && p.repulsion_j.is_finite(),
            "{what}: {p:?}"
        );
    }
    for x in &sys.x {
        assert!(
            x.iter()
                .all(|v| v.is_finite() && *v > -SIZE && *v < 2.0 * SIZE),
            "{what}: particle at {x:?}"
        );
    }
    assert!(
        c.probe_modulus_pa.is_finite() && c.probe_modulus_pa > 0.0,
        "{what}: E = {}",
        c.probe_modulus_pa
    );
}

/// The elastic probes of the tension test (α = 20 GPa, β = 350 GPa, γ = 0.9) on packings
/// of seeds 1..=seeds: the test stops after the probe.
fn tension_probes(n: usize, theta: f64, protocol: Protocol, seeds: u64) -> Vec<Curve> {
    (1..=seeds)
        .map(|seed| {
            let mut sys = sample::<2>(n, theta, protocol, seed, 20e9, 0.9);
            let mut spec = LoadSpec::new(TestKind::Tension);
            spec.max_strain = 1e-12; // the elastic probe only
            run(&mut sys, &spec)
        })
        .collect()
}

/// The mean of one figure over curves.
fn mean_of(c: &[Curve], f: impl Fn(&Curve) -> f64) -> f64 {
    c.iter().map(f).sum::<f64>() / c.len() as f64
}

/// Fig. 4b: the tensile modulus does not depend on N (α = 20, β = 350 in the paper's
/// units, here GPa; relaxed packing at Θ = 0.9), averaged over two seeds.
#[test]
fn tensile_modulus_does_not_depend_on_n() {
    // (specimen modulus, interior modulus), each the mean over two seeds.
    let moduli = |n: usize| -> (f64, f64) {
        let c = tension_probes(n, 0.9, Protocol::Relaxed, 2);
        (
            mean_of(&c, |c| c.probe_modulus_pa),
            mean_of(&c, |c| c.probe_bulk_modulus_pa),
        )
    };
    let ((e1, b1), (e2, b2)) = (moduli(2500), moduli(5000));
    eprintln!(
        "E(N = 2500) = {:.1} GPa, E(N = 5000) = {:.1} GPa; interior {:.1} and {:.1} GPa",
        e1 / 1e9,
        e2 / 1e9,
        b1 / 1e9,
        b2 / 1e9
    );
    assert!(
        (e1 - e2).abs() < 0.05 * e1.max(e2),
        "E(2500) = {e1:e}, E(5000) = {e2:e}"
    );
    // The interior modulus (virial stress over strain in the central quarter) is a
    // local measurement: it scatters with the packing's domains far more than the
    // specimen's (docs/calibration.md, Fig. 4), so only its sanity is asserted here.
    for (e, b) in [(e1, b1), (e2, b2)] {
        assert!(b > 0.5 * e && b < 1.5 * e, "specimen {e:e}, interior {b:e}");
    }
}

/// Fig. 4 on the default calibration packing (bidisperse, Θ = 2.1): the modulus read on
/// the gauge section does not depend on N, whereas the platen strain, which counts the
/// platens' end zones, makes the small sample stiffer. Means over 8 seeds of the elastic
/// probe; measured over 64 seeds (docs/calibration.md, Fig. 4b): gauge −1.3 % from N = 625
/// to 2500, platen +5.1 %.
#[test]
fn gauge_modulus_does_not_depend_on_n_where_the_platen_modulus_does() {
    let moduli = |n: usize| -> (f64, f64) {
        let bi = Protocol::Bidisperse {
            radius_ratio: dem_fit::packing::DEFAULT_RADIUS_RATIO,
        };
        let c = tension_probes(n, 2.1, bi, 8);
        (
            mean_of(&c, |c| c.probe_gauge_modulus_pa),
            mean_of(&c, |c| c.probe_modulus_pa),
        )
    };
    let ((g1, p1), (g2, p2)) = (moduli(625), moduli(2500));
    eprintln!(
        "gauge E {:.1} / {:.1} GPa, platen E {:.1} / {:.1} GPa at N = 625 / 2500",
        g1 / 1e9,
        g2 / 1e9,
        p1 / 1e9,
        p2 / 1e9
    );
    assert!((g1 / g2 - 1.0).abs() < 0.03, "gauge: {g1:e} vs {g2:e}");
    assert!(p1 / p2 - 1.0 > 0.03, "platen: {p1:e} vs {p2:e}");
}

/// The bonds' virial is exact: for central pair forces Σ_pairs c·r_a² = −Σ_i x_i,a·f_i,a
/// over all particles (an identity, at any state), here on a stretched, perturbed sample
/// whose forces all come from bonds.
#[test]
fn bond_virial_matches_the_force_moment() {
    use rand::{RngExt, SeedableRng};
    let mut sys = sample::<2>(1500, 0.9, Protocol::Relaxed, 4, 20e9, 0.9);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let r0 = sys.params.r0;
    for x in &mut sys.x {
        // 0.2 % stretch along y and a small random shake (bonds in tension and in
        // compression, no new contacts).
        x[1] *= 1.002;
        *x += Vector::<2>::from_fn(|_, _| rng.random_range(-0.002 * r0..0.002 * r0));
    }
    sys.compute_forces(false);
    // The contacts (never-bonded pairs pushed inside 2R0 by the shake) add their own
    // term, each pair once.
    let k = *sys.kernel();
    let cd0sq = 4.0 * r0 * r0;
    let contact_virial = |axis: usize| -> f64 {
        (0..sys.len())
            .flat_map(|i| {
                sys.contacts.neighbours[sys.contacts.row(i)]
                    .iter()
                    .map(move |&j| (i, j as usize))
            })
            .filter(|&(i, j)| j > i)
            .map(|(i, j)| {
                let r = sys.x[j] - sys.x[i];
                k.repulsion_coef(cd0sq, r.norm_squared()) * r[axis] * r[axis]
            })
            .sum()
    };
    for axis in 0..2 {
        let virial = sys.bond_virial(axis, |_| true) + contact_virial(axis);
        let moment: f64 = -sys
            .x
            .iter()
            .zip(&sys.f)
            .map(|(x, f)| x[axis] * f[axis])
            .sum::<f64>();
        assert!(
            (virial - moment).abs() <= 1e-9 * virial.abs(),
            "axis {axis}: virial {virial:e}, force moment {moment:e}"
        );
        assert!(virial.abs() > 0.0);
    }
}

/// The model is bimodular: stiffer in compression (the repulsion adds 72αR0³/d0² to
/// compressed bonds) and much stronger in compression than in tension.
#[test]
fn compression_is_stiffer_and_stronger_than_tension() {
    let mut t = sample::<2>(800, 0.9, Protocol::Relaxed, 3, 20e9, 0.9);
    let mut c = t.clone();
    let ct = run(&mut t, &LoadSpec::new(TestKind::Tension));
    let cc = run(&mut c, &LoadSpec::new(TestKind::Compression));
    let (st, sc) = (loading::analyse(&ct), loading::analyse(&cc));
    assert!(
        sc.youngs_modulus_pa > 1.05 * st.youngs_modulus_pa,
        "E_c {:e} vs E_t {:e}",
        sc.youngs_modulus_pa,
        st.youngs_modulus_pa
    );
    assert!(
        sc.strength_pa > 2.0 * st.strength_pa,
        "σc {:e} vs σt {:e}",
        sc.strength_pa,
        st.strength_pa
    );
    // The tension test went past its peak and stopped by a stop rule: the stress fell
    // below the stop fraction of the peak, or the strain passed twice the strain at the
    // peak.
    let last = ct.points.last().unwrap();
    let spec = LoadSpec::new(TestKind::Tension);
    assert!(
        last.stress_pa < spec.stop_fraction * st.strength_pa + 1.0
            || last.strain > spec.peak_strain_factor * st.strain_at_peak,
        "{last:?}"
    );
    assert!(last.strain < 0.1, "ran to the strain limit: {last:?}");
    assert!(st.broken_fraction_end > st.broken_fraction_at_peak);
}

/// An avalanche: one strain increment far past the failure strain breaks a large part of
/// the network at once, resolved at fixed strain.
#[test]
fn avalanche_in_one_step_stays_stable() {
    let mut sys = sample::<2>(400, 0.9, Protocol::Relaxed, 1, 20e9, 0.9);
    let mut spec = LoadSpec::new(TestKind::Tension);
    spec.strain_increment = 0.03;
    spec.max_strain = 0.06;
    // The avalanche in one step, not located: its first point is the 3 % increment.
    spec.locate_first_break = false;
    let c = run(&mut sys, &spec);
    assert_sane(&c, &sys, "avalanche");
    // The elastic response scaled to a 3 % step would carry particles through their
    // neighbours (it blew the relaxation up before the fallback): most take the affine map.
    assert!(c.predictor_fallbacks > 100, "{}", c.predictor_fallbacks);
    assert!(
        c.points[1].broken_fraction > 0.1,
        "first step broke only {}",
        c.points[1].broken_fraction
    );
}

/// Compression far past the peak (30 % strain): broken pieces are pushed onto the stiff
/// r⁻¹² wall.
#[test]
fn compression_to_thirty_percent_stays_stable() {
    let mut sys = sample::<2>(300, 0.9, Protocol::Relaxed, 2, 20e9, 0.9);
    let mut spec = LoadSpec::new(TestKind::Compression);
    spec.strain_increment = 0.01;
    spec.max_strain = 0.3;
    spec.stop_fraction = 0.0;
    spec.peak_strain_factor = 0.0;
    let c = run(&mut sys, &spec);
    assert_sane(&c, &sys, "30 % compression");
    assert!(
        (c.points.last().unwrap().strain - 0.3).abs() < 1e-9,
        "{:?}",
        c.points.last()
    );
    assert!(c.points.last().unwrap().repulsion_j > 0.0);
}

/// γ = 0.99: bonds fail in compression at 1 % shortening.
#[test]
fn gamma_close_to_one_stays_stable() {
    let mut sys = sample::<2>(400, 0.9, Protocol::Relaxed, 4, 20e9, 0.99);
    sys.log_breaks = true;
    let mut spec = LoadSpec::new(TestKind::Compression);
    spec.strain_increment = 1e-3;
    spec.max_strain = 0.03;
    let c = run(&mut sys, &spec);
    assert_sane(&c, &sys, "gamma 0.99");
    assert!(
        sys.break_log
            .iter()
            .any(|b| b.mode == dem_fit::engine::FailureMode::Compression),
        "no compressive failure"
    );
}

/// α/β over three decades, in tension and compression.
#[test]
fn alpha_over_beta_over_three_decades_stays_stable() {
    for alpha in [0.35e9, 3.5e9, 35e9, 350e9] {
        for kind in [TestKind::Tension, TestKind::Compression] {
            let mut sys = sample::<2>(300, 0.9, Protocol::Relaxed, 5, alpha, 0.9);
            let mut spec = LoadSpec::new(kind);
            spec.strain_increment = 1e-3;
            spec.max_strain = 0.04;
            let c = run(&mut sys, &spec);
            assert_sane(
                &c,
                &sys,
                &format!("alpha/beta = {} {}", alpha / 350e9, kind.name()),
            );
        }
    }
}

/// N as small as 50, also with the random protocol, and in 3D.
#[test]
fn fifty_particles_stay_stable() {
    for kind in [TestKind::Tension, TestKind::Compression] {
        let mut spec = LoadSpec::new(kind);
        spec.strain_increment = 1e-3;
        spec.max_strain = 0.05;
        let mut sys = sample::<2>(50, 0.9, Protocol::Relaxed, 6, 20e9, 0.9);
        let c = run(&mut sys, &spec);
        assert_sane(&c, &sys, "N = 50 relaxed");
        let mut sys = sample::<2>(50, 1.5, Protocol::Random { d_min_r0: 1.0 }, 6, 20e9, 0.9);
        let c = run(&mut sys, &spec);
        assert_sane(&c, &sys, "N = 50 random");
    }
}

#[test]
fn three_dimensional_tests_run() {
    for kind in [TestKind::Tension, TestKind::Compression] {
        let mut sys = sample::<3>(1500, 0.75, Protocol::Relaxed, 1, 20e9, 0.9);
        let mut spec = LoadSpec::new(kind);
        spec.strain_increment = 5e-4;
        spec.max_strain = 0.05;
        let c = run(&mut sys, &spec);
        assert_sane(&c, &sys, "3D");
        let s = loading::analyse(&c);
        assert!(s.strength_pa > 0.0 && s.strain_at_peak > 0.0);
    }
}

/// 1 and 2 threads give byte-identical curve.csv, on a sample large enough that the
/// force loops really split between the threads.
#[test]
fn curve_csv_is_identical_for_one_and_two_threads() {
    let n = 3 * dem_fit::engine::par::MIN_TASK * dem_fit::engine::par::CHUNK;
    let mut load = LoadSpec::new(TestKind::Tension);
    load.strain_increment = 1e-3;
    load.max_strain = 0.006;
    let opt = CurveOptions {
        n,
        packing: PackingSpec {
            theta: 0.9,
            protocol: Protocol::Relaxed,
            seed: 1,
        },
        size: vec![SIZE],
        alpha: 20e9,
        beta: 350e9,
        gamma: 0.9,
        density: 3210.0,
        model: dem_fit::model::ModelOptions::PAPER,
        load,
        realizations: 1,
        out: std::env::temp_dir(),
        progress: false,
        stop: dem_fit::stop::StopFlag::new(),
    };
    let csv = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| curve_csv(&run_one::<2>(&opt, 1).unwrap().curve))
    };
    let (a, b) = (csv(1), csv(2));
    assert!(a.lines().count() > 3);
    assert!(
        a.lines().skip(2).any(|l| !l.contains(",0,0,")),
        "no bond broke: {a}"
    );
    assert_eq!(a, b);
}

#[test]
fn bad_settings_name_the_option() {
    let mut sys = sample::<2>(100, 0.9, Protocol::Relaxed, 1, 20e9, 0.9);
    let mut spec = LoadSpec::new(TestKind::Tension);
    spec.strain_increment = -1.0;
    let e = loading::run(
        &mut sys,
        Vector::<2>::zeros(),
        Vector::<2>::repeat(SIZE),
        &spec,
    )
    .unwrap_err();
    assert!(e.to_string().contains("strain_increment"), "{e}");
}

/// The predictor of an increment (the previous increment's elastic response) changes the
/// cost of a test, not its answer: in the linear regime (failure off) the minimum is
/// unique, and the curve with the predictor is the affine-map curve to the tolerance,
/// in fewer iterations (measured at this tight tolerance: 8394 against 12 504 in tension,
/// 6571 against 8200 in compression; at the default tolerance the whole tests save
/// 28-44 %, docs/calibration.md). The tolerance is 10⁻¹⁰: the sliding platens' soft modes
/// leave coherent residual forces, and at 10⁻⁸ the two curves differ by 4·10⁻⁴.
#[test]
fn the_predictor_changes_the_cost_not_the_curve() {
    for kind in [TestKind::Tension, TestKind::Compression] {
        let curve = |predictor: bool| {
            let mut sys = sample::<2>(400, 0.9, Protocol::Relaxed, 1, 20e9, 0.9);
            sys.interactions.failure = false;
            let mut spec = LoadSpec::new(kind);
            spec.strain_increment = 1e-4;
            spec.max_strain = 6e-4;
            // A tolerance far below the forces of one increment (the default is not).
            spec.f_tol_rel = 1e-10;
            spec.predictor = predictor;
            // The predictor's saving is counted in FIRE iterations.
            spec.solver = dem_fit::loading::Solver::Fire;
            run(&mut sys, &spec)
        };
        let (p, a) = (curve(true), curve(false));
        // A loosely held particle may drift and take the affine move; hardly any do (at
        // most 1 % of the 400 × 6 moves).
        assert!(
            p.predictor_fallbacks <= 24,
            "{kind:?}: {}",
            p.predictor_fallbacks
        );
        assert_eq!(p.points.last().unwrap().broken_bonds, 0);
        for (x, y) in p.points[1..].iter().zip(&a.points[1..]) {
            assert!(
                (x.stress_pa / y.stress_pa - 1.0).abs() < 1e-4,
                "{kind:?} at strain {}: {} against {} Pa",
                x.strain,
                x.stress_pa,
                y.stress_pa
            );
        }
        let later = |c: &Curve| {
            c.points[2..]
                .iter()
                .map(|q| q.fire_iterations)
                .sum::<usize>()
        };
        eprintln!(
            "{kind:?}: predictor {} iterations, affine {}",
            later(&p),
            later(&a)
        );
        assert!(
            later(&p) < later(&a),
            "{kind:?}: the predictor took {} iterations, the affine map {}",
            later(&p),
            later(&a)
        );
    }
}

/// `study paired` runs every knob value on the same packings: a value equal to the
/// reference reproduces every strength exactly (change 0 on every seed), a different
/// tolerance changes them (a different avalanche path), and the rows say so.
#[test]
fn paired_study_shares_the_packings_between_values() {
    use dem_fit::app::study;
    let base = study::reference_sample(300);
    let rows = study::paired::<2>(&base, "f_tol_rel", &[1e-4, 1e-4, 1e-3], 3).unwrap();
    assert_eq!(rows.len(), 6);
    for kind in [TestKind::Tension, TestKind::Compression] {
        let r: Vec<_> = rows.iter().filter(|r| r.test == kind).collect();
        assert_eq!(r[0].strengths, r[1].strengths, "{kind:?}");
        assert_eq!((r[1].changed, r[1].diff_mean, r[1].diff_se), (0, 0.0, 0.0));
        assert!(
            r[2].changed > 0,
            "{kind:?}: a 10x looser tolerance changed nothing"
        );
        let iterations = |r: &study::PairedRow| r.fire_iterations + r.newton_iterations;
        assert!(iterations(r[2]) < iterations(r[0]), "{kind:?}");
        assert!(r[0].strengths.iter().all(|s| s.is_finite() && *s > 0.0));
    }
    assert!(
        study::paired::<2>(&base, "nonsense", &[1.0], 1)
            .unwrap_err()
            .to_string()
            .contains("--knob")
    );
}

/// The paired study's `solver` knob: FIRE (0) and Newton (1) on the same packings (the
/// SiC card's dense bidisperse network, Θ = 2.95, at N = 300) reach the same equilibria,
/// so every seed's modulus agrees to 5·10⁻⁴ (measured 7·10⁻⁵) and its strength to 1 %
/// (a different path through nearly equal avalanches may move a strength; measured
/// 0.03 %); FIRE counts FIRE iterations and Newton Newton's. A value other than 0 or 1
/// is refused, naming the knob's values. (On a loose relaxed packing at N = 300 the
/// gauge modulus is not unique: floppy modes leave the two solvers' displacement fields
/// 0.4 % apart at the same platen stress.)
#[test]
fn paired_study_compares_the_solvers_on_the_same_packings() {
    use dem_fit::app::study;
    let mut base = study::reference_sample(300);
    base.packing.protocol = Protocol::Bidisperse { radius_ratio: 1.4 };
    base.packing.theta = 2.95;
    (base.alpha, base.beta) = (2.29e10, 9.34e8);
    let rows = study::paired::<2>(&base, "solver", &[0.0, 1.0], 2).unwrap();
    assert_eq!(rows.len(), 4);
    for kind in [TestKind::Tension, TestKind::Compression] {
        let r: Vec<_> = rows.iter().filter(|r| r.test == kind).collect();
        let (fire, newton) = (r[0], r[1]);
        assert!(
            fire.fire_iterations > 0 && fire.newton_iterations == 0,
            "{kind:?}"
        );
        assert!(newton.newton_iterations > 0, "{kind:?}");
        for (a, b) in fire.moduli.iter().zip(&newton.moduli) {
            assert!(
                (b / a - 1.0).abs() < 1e-4,
                "{kind:?}: E {a} (FIRE) against {b}"
            );
        }
        for (a, b) in fire.strengths.iter().zip(&newton.strengths) {
            assert!(
                (b / a - 1.0).abs() < 1e-2,
                "{kind:?}: {a} Pa (FIRE) against {b}"
            );
        }
    }
    let err = study::paired::<2>(&base, "solver", &[2.0], 1)
        .unwrap_err()
        .to_string();
    assert!(err.contains("0 (fire) or 1 (newton)"), "{err}");
}

/// A triangular lattice of spacing a (rows along the lateral axis) with α chosen so that
/// a compressed bond is twice as stiff as a stretched one (repulsion curvature
/// 72αR0³/a² = spring 2βR0). Returns the system and the sample's corners.
fn bimodular_lattice() -> (System<2>, Vector<2>, Vector<2>, f64) {
    use dem_fit::engine::BondNetwork;
    use dem_fit::model::ModelParams;
    let (r0, beta) = (1e-4, 350e9);
    let a = 1.8 * r0;
    let alpha = beta * a * a / (36.0 * r0 * r0);
    let h = a * 3f64.sqrt() / 2.0;
    let (nx, ny) = (36, 42);
    let mut x = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let shift = if j % 2 == 1 { 0.5 * a } else { 0.0 };
            x.push(Vector::<2>::new(
                0.5 * a + shift + i as f64 * a,
                0.5 * a + j as f64 * h,
            ));
        }
    }
    let net = BondNetwork::from_positions(&x, 2.0 * r0);
    let mass = vec![1e-9; x.len()];
    let params = ModelParams {
        alpha,
        beta,
        gamma: 0.5,
        r0,
        options: dem_fit::model::ModelOptions::PAPER,
    };
    let sys = System::new(x, mass, net, params);
    let hi = Vector::<2>::new((nx as f64 + 0.5) * a, (ny - 1) as f64 * h + a);
    (sys, Vector::<2>::zeros(), hi, r0)
}

/// Uniaxial stress on a triangular lattice with bimodular bonds (k when stretched, k_h
/// when compressed, affine response), per unit thickness: σ/ε = (2/√3)·9·k₀·k₁/(8·k₀+k₁)
/// with k₀ the stiffness of the lateral bonds and k₁ that of the two inclined ones. In
/// tension the lateral bonds are compressed (k₀ = 2k, k₁ = k), in compression the
/// inclined ones (k₀ = k, k₁ = 2k). Frictionless platens give that uniaxial stress state
/// (Poisson's ratio 3/17 in tension, 3/5 in compression); clamped platens confine the
/// ends of the sample and do not.
#[test]
fn frictionless_platens_give_the_lattice_uniaxial_modulus() {
    use dem_fit::loading::Platens;
    for kind in [TestKind::Tension, TestKind::Compression] {
        let mut got = Vec::new();
        for platens in [Platens::Frictionless, Platens::Clamped] {
            let (mut sys, lo, hi, r0) = bimodular_lattice();
            let k = 2.0 * 350e9 * r0;
            let (k0, k1) = match kind {
                TestKind::Tension => (2.0 * k, k),
                TestKind::Compression => (k, 2.0 * k),
            };
            let exact = 2.0 / 3f64.sqrt() * 9.0 * k0 * k1 / (8.0 * k0 + k1) / (2.0 * r0);
            let spec = LoadSpec {
                max_strain: 2e-4,
                platens,
                ..LoadSpec::new(kind)
            };
            let c = loading::run(&mut sys, lo, hi, &spec).unwrap();
            got.push((platens, c.probe_modulus_pa / exact - 1.0));
            if platens == Platens::Frictionless {
                // Poisson's ratio on the middle third: 3k₁/(8k₀ + k₁), 3/17 in tension and
                // 3/5 in compression (the affine response of the uniaxial stress state).
                let nu = 3.0 * k1 / (8.0 * k0 + k1);
                let got_nu = loading::analyse(&c).poissons_ratio;
                assert!(
                    (got_nu / nu - 1.0).abs() < 0.01,
                    "{kind:?}: ν = {got_nu}, closed form {nu}"
                );
                // The gauge section (an extensometer on the central half of the free
                // length) reads the strain of the free rows, whereas the platen strain
                // spreads the same displacement over the whole length 41h + a, of which
                // the held rows' outer half-spacings (a/2 at each face) do not strain:
                // the two moduli differ by that share of the length (measured to 0.11 %
                // in tension and 0.25 % in compression).
                let h = 1.8 * r0 * 3f64.sqrt() / 2.0;
                let share = (41.0 * h + 1.8 * r0) / (41.0 * h);
                let g = c.probe_modulus_pa / c.probe_gauge_modulus_pa / share - 1.0;
                assert!(g.abs() < 0.005, "{kind:?}: gauge {g}");
            }
        }
        let (free, clamped) = (got[0], got[1]);
        // The platen stress over the platen strain: the closed form to 0.2 % (measured).
        assert!(free.1.abs() < 0.005, "{kind:?}: frictionless {free:?}");
        if kind == TestKind::Compression {
            // Measured +7.4 %: the clamped ends stop the lateral expansion (ν = 0.6).
            assert!(clamped.1 > 0.04, "{kind:?}: clamped {clamped:?}");
        }
    }
}

/// Model options: with the repulsion's onset below d0 (λ = 0.95) the bonds near rest are
/// springs alone in tension and in compression, so the gauge moduli of the two tests are
/// equal at small strain (within 2 %), where the paper's model (λ = 1) is bimodular on the
/// same packing (E_c > 2 E_t at α/β = 30: k_c/k_t = 1 + 36αR0²/(βd0²) per bond).
#[test]
fn a_repulsion_onset_below_d0_gives_one_modulus() {
    use dem_fit::model::ModelOptions;
    let spec = PackingSpec {
        theta: 2.0,
        protocol: Protocol::Bidisperse { radius_ratio: 1.4 },
        seed: 3,
    };
    let p =
        Packing::<2>::generate(&Shape::sized_box(Vector::<2>::repeat(SIZE)), 400, &spec).unwrap();
    let modulus = |kind: TestKind, options: ModelOptions| {
        let mut sys = p
            .to_system_with(30.0 * 350e9, 350e9, 0.9, 3210.0, options)
            .unwrap();
        let mut load = LoadSpec::new(kind);
        load.max_strain = 1e-12; // the elastic probe only
        run(&mut sys, &load).probe_gauge_modulus_pa
    };
    let onset = ModelOptions {
        repulsion_onset: 0.95,
        ..ModelOptions::PAPER
    };
    let (et, ec) = (
        modulus(TestKind::Tension, onset),
        modulus(TestKind::Compression, onset),
    );
    let (et_paper, ec_paper) = (
        modulus(TestKind::Tension, ModelOptions::PAPER),
        modulus(TestKind::Compression, ModelOptions::PAPER),
    );
    eprintln!(
        "λ = 0.95: E_t {:.1}, E_c {:.1} GPa; paper: E_t {:.1}, E_c {:.1} GPa",
        et / 1e9,
        ec / 1e9,
        et_paper / 1e9,
        ec_paper / 1e9
    );
    assert!((ec / et - 1.0).abs() < 0.02, "E_c/E_t = {}", ec / et);
    assert!(
        ec_paper > 2.0 * et_paper,
        "paper: E_c/E_t = {}",
        ec_paper / et_paper
    );
    // Under the paper's model the tension test is stiffer too: the lateral contraction
    // compresses the lateral bonds onto the repulsion.
    assert!(et_paper > et, "E_t {et_paper:e} vs {et:e}");
}

/// Fig. 4 with the model options of the extended cards (λ 0.97, κ 0.1, a bond strain,
/// α/β 4, bidisperse Θ 1.2): the gauge moduli of tension and compression are one value,
/// and it changes by less than 5 % from N = 625 to 2500 (means of the elastic probe over
/// 8 seeds, standard error about 0.8 % each). Measured: 399.4 and 412.3 GPa, +3.2 %,
/// more than the paper's model's −1.3 % on its bidisperse packing: the free lateral
/// faces' particles have fewer bonds and angles, a soft layer whose share falls as
/// 1/√N (the fit's size check sees the same +2.8 % from N = 800 to 3200).
#[test]
fn with_the_model_options_the_one_modulus_does_not_depend_on_n() {
    use dem_fit::model::ModelOptions;
    let moduli = |n: usize| -> (f64, f64) {
        let (mut et, mut ec) = (0.0, 0.0);
        for seed in 1..=8u64 {
            let spec = PackingSpec {
                theta: dem_fit::fit::OPTIONS_THETA,
                protocol: dem_fit::fit::DEFAULT_PROTOCOL,
                seed,
            };
            let p = Packing::<2>::generate(&Shape::sized_box(Vector::<2>::repeat(SIZE)), n, &spec)
                .unwrap();
            for (kind, e) in [
                (TestKind::Tension, &mut et),
                (TestKind::Compression, &mut ec),
            ] {
                let mut sys = p
                    .to_system_with(4.0 * 385e9, 385e9, 0.988, 3210.0, ModelOptions::EXTENDED)
                    .unwrap();
                let mut load = LoadSpec::new(kind);
                load.max_strain = 1e-12; // the elastic probe only
                *e += run(&mut sys, &load).probe_gauge_modulus_pa / 8.0;
            }
        }
        (et, ec)
    };
    let ((t1, c1), (t2, c2)) = (moduli(625), moduli(2500));
    eprintln!(
        "options: gauge E_t {:.1} / {:.1} GPa, E_c {:.1} / {:.1} GPa at N = 625 / 2500",
        t1 / 1e9,
        t2 / 1e9,
        c1 / 1e9,
        c2 / 1e9
    );
    for (t, c) in [(t1, c1), (t2, c2)] {
        assert!((t / c - 1.0).abs() < 1e-3, "E_t {t:e} vs E_c {c:e}");
    }
    assert!(
        (t1 / t2 - 1.0).abs() < 0.05,
        "N-dependent: {t1:e} vs {t2:e}"
    );
}

/// A test whose relaxations cannot reach the tolerance (FIRE held to 5 iterations)
/// counts them and records the worst residual over the tolerance and its strain, which
/// `dem-fit curve` prints as a warning; a converged test records none.
#[test]
fn unconverged_relaxations_are_counted_with_the_worst_residual() {
    let mut spec = LoadSpec::new(TestKind::Tension);
    spec.max_strain = 6e-4;
    spec.solver = dem_fit::loading::Solver::Fire;
    spec.max_fire_iter = 5;
    let mut sys = sample::<2>(300, 0.9, Protocol::Relaxed, 1, 20e9, 0.9);
    let c = run(&mut sys, &spec);
    assert!(c.unconverged_relaxations > 0);
    assert!(
        c.worst_residual_over_tol > 1.0,
        "{}",
        c.worst_residual_over_tol
    );
    assert!(
        (0.0..=spec.max_strain + 1e-12).contains(&c.worst_residual_strain),
        "{}",
        c.worst_residual_strain
    );
    let mut sys = sample::<2>(300, 0.9, Protocol::Relaxed, 1, 20e9, 0.9);
    spec.max_fire_iter = 20_000;
    spec.solver = dem_fit::loading::Solver::Newton;
    let c = run(&mut sys, &spec);
    assert_eq!(
        (c.unconverged_relaxations, c.worst_residual_over_tol),
        (0, 0.0)
    );
}

/// The extended SiC card's sample (bidisperse, Θ of the model options, N = 800).
fn extended_sample(seed: u64) -> Packing<2> {
    let spec = PackingSpec {
        theta: dem_fit::fit::OPTIONS_THETA,
        protocol: dem_fit::fit::DEFAULT_PROTOCOL,
        seed,
    };
    Packing::<2>::generate(&Shape::sized_box(Vector::<2>::repeat(SIZE)), 800, &spec).unwrap()
}

/// A test of `p` with the extended SiC card's α, β, γ and density and the bond strain
/// `tensile_strain`, checked sane.
fn extended_curve(p: &Packing<2>, tensile_strain: f64, load: &LoadSpec) -> Curve {
    use dem_fit::model::{ModelOptions, TensileCriterion};
    let model = ModelOptions {
        tension: TensileCriterion::Strain(tensile_strain),
        ..ModelOptions::EXTENDED
    };
    let mut sys = p
        .to_system_with(1.5528e12, 3.8819e11, 0.98788, 3210.0, model)
        .unwrap();
    let c = run(&mut sys, load);
    assert_sane(&c, &sys, load.kind.name());
    c
}

/// The test's first break is located between two increments: in the extended model's
/// brittle tension (bond strain ε_t = 1.08·10⁻³, its peak near 0.07 % strain, a third of
/// an increment of 2·10⁻⁴) the peak is recorded off the increment grid, unbroken, with
/// the elastic stress there (E·ε within 3 %), and the next point has broken bonds. The
/// increment grid alone records a lower peak: the last grid point before the break,
/// its earlier points the same.
#[test]
fn the_first_break_is_located_between_increments() {
    let p = extended_sample(3);
    let test = |locate: bool| {
        let load = LoadSpec {
            locate_first_break: locate,
            f_tol_rel: 1e-4,
            ..LoadSpec::new(TestKind::Tension)
        };
        extended_curve(&p, 1.0789e-3, &load)
    };
    let peak = |c: &Curve| {
        let k = (0..c.points.len())
            .max_by(|&a, &b| c.points[a].stress_pa.total_cmp(&c.points[b].stress_pa))
            .unwrap();
        (k, c.points[k])
    };
    let (located, grid) = (test(true), test(false));
    let (k, top) = peak(&located);
    let steps = top.strain / 2e-4;
    assert!(
        (steps - steps.round()).abs() > 1e-6,
        "peak on the grid at {}",
        top.strain
    );
    assert_eq!(top.broken_bonds, 0);
    assert!(located.points[k + 1].broken_bonds > 0);
    let e = top.stress_pa / top.strain;
    assert!(
        (e / located.probe_modulus_pa - 1.0).abs() < 0.03,
        "secant {e:e} against the probe's {:e}",
        located.probe_modulus_pa
    );
    let (_, below) = peak(&grid);
    assert!(
        below.stress_pa < top.stress_pa && below.strain < top.strain,
        "grid {below:?} against located {top:?}"
    );
    // Up to the located point the grid's states are the same.
    for (a, b) in located.points[..k].iter().zip(&grid.points) {
        assert_eq!((a.strain, a.stress_pa), (b.strain, b.stress_pa));
    }
}

/// The stop rule applied inside an avalanche: a brittle compression test's final
/// collapse (many rounds of breaks at one strain) ends at the round whose relaxed stress
/// falls below the stop fraction of the peak. Everything up to that increment is the same
/// state, the peak is the same, and the last point lies below the bound with fewer bonds
/// broken and fewer relaxations than the resolved collapse.
#[test]
fn the_collapse_ends_at_the_stop_rule_inside_its_avalanche() {
    let p = extended_sample(1);
    let test = |cut: bool| {
        let load = LoadSpec {
            stop_in_avalanche: cut,
            f_tol_rel: 1e-4,
            ..LoadSpec::new(TestKind::Compression)
        };
        extended_curve(&p, 9.706e-4, &load)
    };
    let (cut, full) = (test(true), test(false));
    let (a, b) = (cut.points.last().unwrap(), full.points.last().unwrap());
    // Both end in the same increment, the resolved collapse further down.
    assert_eq!(cut.points.len(), full.points.len());
    assert_eq!(a.strain, b.strain);
    let peak = |c: &Curve| c.points.iter().map(|p| p.stress_pa).fold(0.0, f64::max);
    assert_eq!(peak(&cut), peak(&full));
    let peak = peak(&cut);
    assert!(
        a.stress_pa < cut.spec.stop_fraction * peak,
        "{a:?}, peak {peak:e}"
    );
    assert!(a.stress_pa > b.stress_pa, "{a:?} against {b:?}");
    assert!(a.broken_bonds < b.broken_bonds, "{a:?} against {b:?}");
    assert!(cut.relaxations < full.relaxations);
    assert_same_before_the_last(&cut, &full);
}

/// Every point of `short` but its last has the strain and stress of `long`'s point.
fn assert_same_before_the_last(short: &Curve, long: &Curve) {
    for (x, y) in short
        .points
        .iter()
        .zip(&long.points)
        .take(short.points.len() - 1)
    {
        assert_eq!((x.strain, x.stress_pa), (y.strain, y.stress_pa));
    }
}

/// The extended model's fits stop a test at a 20 % drop from the peak
/// (`fit::EXTENDED_STOP_FRACTION`, 0.8; the paper model's keep the tests' 0.6): on the
/// extended sample's compression test the peak, the strain at the peak and every point
/// before the last are those of the test at 0.6, the last point is below 0.8 of the peak
/// and above the 0.6 test's last, and fewer relaxations are needed.
#[test]
fn the_extended_fits_stop_fraction_ends_the_collapse_earlier_and_keeps_the_peak() {
    use dem_fit::fit::{EXTENDED_STOP_FRACTION, default_stop_fraction};
    use dem_fit::model::ModelOptions;
    let bidisperse = dem_fit::fit::DEFAULT_PROTOCOL;
    assert_eq!(
        default_stop_fraction(bidisperse, &ModelOptions::EXTENDED),
        EXTENDED_STOP_FRACTION
    );
    let base = LoadSpec {
        f_tol_rel: 1e-4,
        ..LoadSpec::new(TestKind::Compression)
    };
    assert_eq!(
        default_stop_fraction(bidisperse, &ModelOptions::PAPER),
        base.stop_fraction
    );
    let p = extended_sample(1);
    let test = |stop_fraction: f64| {
        let load = LoadSpec {
            stop_fraction,
            ..base
        };
        extended_curve(&p, 9.706e-4, &load)
    };
    let (early, late) = (test(EXTENDED_STOP_FRACTION), test(base.stop_fraction));
    let peak_of = |c: &Curve| {
        c.points
            .iter()
            .map(|p| (p.stress_pa, p.strain))
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
    };
    let (peak, at) = peak_of(&early);
    assert_eq!((peak, at), peak_of(&late));
    let (a, b) = (early.points.last().unwrap(), late.points.last().unwrap());
    assert!(a.strain > at, "{a:?} ends before the peak at {at}");
    assert!(
        a.stress_pa < EXTENDED_STOP_FRACTION * peak && a.stress_pa > b.stress_pa,
        "{a:?} against {b:?}, peak {peak:e}"
    );
    assert!(early.points.len() <= late.points.len());
    assert!(early.relaxations < late.relaxations);
    assert_same_before_the_last(&early, &late);
}

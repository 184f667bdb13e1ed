//! Elastic waves against the closed form c = √(E/ρ): a piston drives a step wave into a
//! long 2D strip with free lateral faces, and the wave must travel at the bar-wave speed
//! given by the same strip's quasi-static initial modulus and the model's density. The model is bimodular (bonded
//! pairs resist compression through the repulsion as well as the spring), so a pushing
//! piston must see √(E_c/ρ) and a pulling one √(E_t/ρ), several times slower. Measured
//! (Θ 0.95, α/β 3): the tension wave is within 1.3 % of √(E_t/ρ) at 15 and 30 particles
//! across; the compression wave is 17 % slow at 15 across and 6 % slow at 30 across.
//! A plane wave in a tile pushed over its whole edge (uniaxial strain) runs at
//! 1.03 × √(E_t/ρ) in tension but 1.63 × √(E_c/ρ) in compression: confined, every bond
//! stays on its stiff branch. With the model options (λ < 1, angle springs) the network
//! has one modulus: both bar waves run within 1.3 % of √(E/ρ) and the plane wave within
//! 2.1 % of √(E/(1 − ν²)/ρ), the closed forms of an isotropic solid.

use dem_fit::dim::Vector;
use dem_fit::engine::{DEFAULT_DT_FACTOR, System, verlet};
use dem_fit::loading::{self, LoadSpec, TestKind, analyse};
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape};

const W: f64 = 0.004;
const L: f64 = 0.04;
const RHO: f64 = 3210.0;

fn strip(n: usize) -> System<2> {
    let spec = PackingSpec {
        theta: 0.95,
        protocol: Protocol::Relaxed,
        seed: 3,
    };
    let p = Packing::<2>::generate(&Shape::sized_box(Vector::<2>::new(W, L)), n, &spec).unwrap();
    p.to_system(50e9, 17e9, 0.9, RHO).unwrap()
}

/// Initial tangent modulus of the strip loaded along its length (Pa).
fn modulus(sys: &System<2>, kind: TestKind) -> f64 {
    let mut s = sys.clone();
    let mut spec = LoadSpec::new(kind);
    spec.max_strain = 2.0 * spec.strain_increment;
    let c = loading::run(&mut s, Vector::<2>::zeros(), Vector::<2>::new(W, L), &spec).unwrap();
    analyse(&c).youngs_modulus_pa
}

/// The strip at 30 particles across (N = 12 000) with its compression and tension moduli
/// (Pa), made once for the tests that share it.
fn strip_12000() -> &'static (System<2>, f64, f64) {
    static STRIP: std::sync::OnceLock<(System<2>, f64, f64)> = std::sync::OnceLock::new();
    STRIP.get_or_init(|| {
        let sys = strip(12000);
        let e_c = modulus(&sys, TestKind::Compression);
        let e_t = modulus(&sys, TestKind::Tension);
        (sys, e_c, e_t)
    })
}

/// Momentum along the strip of the free particles (kg·m/s).
fn momentum(sys: &System<2>) -> f64 {
    (0..sys.len())
        .filter(|&i| sys.inv_mass[i] > 0.0)
        .map(|i| sys.v[i][1] / sys.inv_mass[i])
        .sum()
}

/// Speed of a step wave driven by a piston (the particles within 2R0 of y = 0) at `vp`
/// (m/s, + pushes into the sample) into `sys`, whose free part spans `length` (m) along
/// y: a step wave sets the material behind its front moving at `vp`, so the momentum
/// grows as (mass per length)·c·vp. Measured between the times t1 and t2 (s), which
/// averages out the ringing behind the front.
fn piston_speed(sys: &System<2>, vp: f64, length: f64, t1: f64, t2: f64) -> f64 {
    let mut s = sys.clone();
    s.interactions.failure = false;
    let r0 = s.params.r0;
    for i in 0..s.len() {
        if s.x[i][1] < 2.0 * r0 {
            s.inv_mass[i] = 0.0;
            s.v[i] = Vector::<2>::new(0.0, vp);
        }
    }
    let mass: f64 = (0..s.len())
        .filter(|&i| s.inv_mass[i] > 0.0)
        .map(|i| 1.0 / s.inv_mass[i])
        .sum();
    let per_length = mass / (length - 2.0 * r0);
    let dt = s.default_dt(DEFAULT_DT_FACTOR);
    s.evaluate(false);
    let n1 = (t1 / dt).round() as usize;
    let n2 = (t2 / dt).round() as usize;
    verlet::run(&mut s, dt, n1);
    let p1 = momentum(&s);
    verlet::run(&mut s, dt, n2 - n1);
    let p2 = momentum(&s);
    (p2 - p1) / ((n2 - n1) as f64 * dt) / (per_length * vp)
}

/// Speed of a step wave along the strip, between 20 % and 70 % of the transit time
/// (before the reflection).
fn wave_speed(sys: &System<2>, vp: f64, c_guess: f64) -> f64 {
    piston_speed(sys, vp, L, 0.2 * L / c_guess, 0.7 * L / c_guess)
}

#[test]
fn step_waves_travel_at_the_bar_speed_of_the_quasi_static_moduli() {
    // 15 and 30 particles across the strip.
    let mut push_err = Vec::new();
    for n in [3000, 12000] {
        let small;
        let (sys, e_c, e_t) = if n == 12000 {
            let (sys, e_c, e_t) = strip_12000();
            (sys, *e_c, *e_t)
        } else {
            small = strip(n);
            let e_c = modulus(&small, TestKind::Compression);
            let e_t = modulus(&small, TestKind::Tension);
            (&small, e_c, e_t)
        };
        let (c_c, c_t) = ((e_c / RHO).sqrt(), (e_t / RHO).sqrt());
        assert!(c_c > 2.0 * c_t, "bimodular: c_c {c_c} c_t {c_t}");
        let push = wave_speed(sys, 0.05, c_c);
        let pull = wave_speed(sys, -0.05, c_t);
        eprintln!(
            "N {n}: E_c {:.1} GPa, E_t {:.1} GPa; compression wave {push:.0} m/s vs √(E_c/ρ) \
             {c_c:.0} m/s ({:+.1} %), tension wave {pull:.0} m/s vs √(E_t/ρ) {c_t:.0} m/s ({:+.1} %)",
            e_c / 1e9,
            e_t / 1e9,
            100.0 * (push / c_c - 1.0),
            100.0 * (pull / c_t - 1.0)
        );
        // Tension: the closed form at either resolution.
        assert!(
            (pull / c_t - 1.0).abs() < 0.03,
            "N {n}: pull {pull} vs {c_t}"
        );
        // Compression: slower than the closed form where the strip is few particles
        // across (the ringing behind the front visits the soft tensile branch of the
        // bonds), converging to it as the resolution grows.
        assert!(
            push < 1.03 * c_c && push > 0.7 * c_c,
            "N {n}: push {push} vs {c_c}"
        );
        push_err.push((push / c_c - 1.0).abs());
    }
    assert!(
        push_err[1] < 0.5 * push_err[0] && push_err[1] < 0.08,
        "the compression wave does not converge to √(E_c/ρ): errors {push_err:?}"
    );
}

/// Speed of a plane step wave in a square tile of side `w` pushed (or pulled) over its
/// whole bottom edge: the interior is in uniaxial strain until the release waves from
/// the free sides arrive, so this is the P-wave speed √(M/ρ) of the confined modulus M.
fn plane_wave_speed(w: f64, n: usize, vp: f64, c_guess: f64) -> f64 {
    let spec = PackingSpec {
        theta: 0.95,
        protocol: Protocol::Relaxed,
        seed: 3,
    };
    let p = Packing::<2>::generate(&Shape::sized_box(Vector::<2>::new(w, w)), n, &spec).unwrap();
    let sys = p.to_system(50e9, 17e9, 0.9, RHO).unwrap();
    piston_speed(&sys, vp, w, 0.1 * w / c_guess, 0.4 * w / c_guess)
}

#[test]
fn plane_waves_show_the_confined_modulus_of_a_bimodular_network() {
    // The same material (Θ 0.95, α/β 3) as the strip at 30 particles across.
    let (_, e_c, e_t) = strip_12000();
    let c_c = (e_c / RHO).sqrt();
    let c_t = (e_t / RHO).sqrt();
    let push = plane_wave_speed(0.02, 12000, 0.05, c_c);
    let pull = plane_wave_speed(0.02, 12000, -0.05, c_t);
    eprintln!(
        "plane waves: compression {push:.0} m/s ({:.3} × √(E_c/ρ) = {c_c:.0}), tension {pull:.0} m/s ({:.3} × √(E_t/ρ) = {c_t:.0})",
        push / c_c,
        pull / c_t
    );
    // Any stable isotropic solid has M ≥ E (M/E = 1/(1 − ν²) in 2D plane stress); in
    // tension, where every bond is on its linear branch, M/E stays that of an ordinary
    // solid (ν below 0.6).
    assert!(
        pull > 0.97 * c_t && pull < 1.12 * c_t,
        "tension: {pull} vs {c_t}"
    );
    // In compression, uniaxial strain keeps every bond on its stiff compressed branch,
    // whereas the quasi-static uniaxial-stress test lets lateral bonds stretch onto the
    // soft one: the confined wave is far faster than the bar wave (measured 1.63 ×),
    // which is why an edge-on impact's front outruns √(E_c/ρ) of the card.
    assert!(push > 1.3 * c_c, "compression: {push} vs {c_c}");
}

/// The model options of the fitted extended cards (λ 0.97, κ 0.1, α/β 4) on the bidisperse
/// packing at Θ = 1.2: one modulus at small strain.
fn options_system(w: f64, l: f64, n: usize) -> System<2> {
    let spec = PackingSpec {
        theta: dem_fit::fit::OPTIONS_THETA,
        protocol: dem_fit::fit::DEFAULT_PROTOCOL,
        seed: 3,
    };
    let p = Packing::<2>::generate(&Shape::sized_box(Vector::<2>::new(w, l)), n, &spec).unwrap();
    let beta = 385e9;
    p.to_system_with(
        dem_fit::fit::OPTIONS_ALPHA_OVER_BETA * beta,
        beta,
        0.988,
        RHO,
        dem_fit::model::ModelOptions::EXTENDED,
    )
    .unwrap()
}

/// Initial modulus (Pa) and Poisson's ratio of a system loaded along y (its box w × l).
fn probe(sys: &System<2>, kind: TestKind, w: f64, l: f64) -> (f64, f64) {
    let mut s = sys.clone();
    let mut spec = LoadSpec::new(kind);
    spec.max_strain = 2.0 * spec.strain_increment;
    let c = loading::run(&mut s, Vector::<2>::zeros(), Vector::<2>::new(w, l), &spec).unwrap();
    let a = analyse(&c);
    (a.youngs_modulus_pa, a.poissons_ratio)
}

/// With the model options the network has one modulus at small strain, so a pushing and
/// a pulling piston drive bar waves at the same √(E/ρ), and a plane wave (uniaxial
/// strain) runs at √(M/ρ) with the 2D P-wave modulus M = E/(1 − ν²) of the measured E
/// and ν: the closed forms of an ordinary isotropic solid, where the paper's model runs
/// 1.6 × faster confined than its uniaxial E_c says.
#[test]
fn with_the_model_options_waves_run_at_the_closed_form_speeds_of_one_modulus() {
    let strip = options_system(W, L, 3000);
    let (e_t, nu_t) = probe(&strip, TestKind::Tension, W, L);
    let (e_c, nu_c) = probe(&strip, TestKind::Compression, W, L);
    assert!((e_t / e_c - 1.0).abs() < 1e-3, "E_t {e_t} E_c {e_c}");
    let c_bar = (e_c / RHO).sqrt();
    let push = wave_speed(&strip, 0.05, c_bar);
    let pull = wave_speed(&strip, -0.05, c_bar);
    let side = 0.02;
    let tile = options_system(side, side, 4000);
    let (e, nu) = probe(&tile, TestKind::Compression, side, side);
    let c_p = (e / (1.0 - nu * nu) / RHO).sqrt();
    let plane = |vp: f64| piston_speed(&tile, vp, side, 0.1 * side / c_p, 0.4 * side / c_p);
    // Linear at this amplitude and with one modulus: the pulled plane wave is the pushed
    // one mirrored (measured equal to 5 digits), so only the push runs.
    let plane_push = plane(0.05);
    eprintln!(
        "options: E {:.1} GPa (E_t/E_c − 1 = {:.1e}), ν {nu_t:.3}/{nu_c:.3}; bar waves: push {push:.0}, pull {pull:.0} m/s against √(E/ρ) {c_bar:.0} ({:+.1} %, {:+.1} %); tile E {:.1} GPa ν {nu:.3}: plane wave {plane_push:.0} m/s against √(E/(1 − ν²)/ρ) {c_p:.0} ({:+.1} %)",
        e_c / 1e9,
        e_t / e_c - 1.0,
        100.0 * (push / c_bar - 1.0),
        100.0 * (pull / c_bar - 1.0),
        e / 1e9,
        100.0 * (plane_push / c_p - 1.0)
    );
    assert!((push / pull - 1.0).abs() < 0.02, "push {push} pull {pull}");
    for (name, c, c0) in [
        ("bar push", push, c_bar),
        ("bar pull", pull, c_bar),
        ("plane wave", plane_push, c_p),
    ] {
        assert!((c / c0 - 1.0).abs() < 0.04, "{name}: {c} against {c0}");
    }
}

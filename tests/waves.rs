//! Elastic waves against the closed form c = √(E/ρ): a piston drives a step wave into a
//! long 2D strip with free lateral faces, and the wave must travel at the bar-wave speed
//! given by the same strip's quasi-static initial modulus and the model's density. The model is bimodular (bonded
//! pairs resist compression through the repulsion as well as the spring), so a pushing
//! piston must see √(E_c/ρ) and a pulling one √(E_t/ρ), several times slower.

use dem_fit::dim::Vector;
use dem_fit::engine::{DEFAULT_DT_FACTOR, System, verlet};
use dem_fit::loading::{self, LoadSpec, TestKind, analyse};
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape};

const W: f64 = 0.004;
const L: f64 = 0.04;
const RHO: f64 = 3210.0;

fn strip() -> System<2> {
    let spec = PackingSpec {
        theta: 0.95,
        protocol: Protocol::Relaxed,
        seed: 3,
    };
    let p = Packing::<2>::generate(&Shape::sized_box(Vector::<2>::new(W, L)), 3000, &spec).unwrap();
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

/// Momentum along the strip of the free particles (kg·m/s).
fn momentum(sys: &System<2>) -> f64 {
    (0..sys.len())
        .filter(|&i| sys.inv_mass[i] > 0.0)
        .map(|i| sys.v[i][1] / sys.inv_mass[i])
        .sum()
}

/// Front speed of a step wave from a piston at `vp` (m/s, + pushes into the strip): a
/// step wave sets the material behind its front moving at `vp`, so the strip's momentum
/// grows as (mass per length)·c·vp. Measured between 20 % and 70 % of the transit time
/// (before the reflection), which averages out the ringing behind the front.
fn wave_speed(sys: &System<2>, vp: f64, c_guess: f64) -> f64 {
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
    let per_length = mass / (L - 2.0 * r0);
    let dt = s.default_dt(DEFAULT_DT_FACTOR);
    s.evaluate(false);
    let (t1, t2) = (0.2 * L / c_guess, 0.7 * L / c_guess);
    let n1 = (t1 / dt).round() as usize;
    let n2 = (t2 / dt).round() as usize;
    verlet::run(&mut s, dt, n1);
    let p1 = momentum(&s);
    verlet::run(&mut s, dt, n2 - n1);
    let p2 = momentum(&s);
    (p2 - p1) / ((n2 - n1) as f64 * dt) / (per_length * vp)
}

#[test]
fn step_waves_travel_at_the_bar_speed_of_the_quasi_static_moduli() {
    let sys = strip();
    let (e_c, e_t) = (
        modulus(&sys, TestKind::Compression),
        modulus(&sys, TestKind::Tension),
    );
    let (c_c, c_t) = ((e_c / RHO).sqrt(), (e_t / RHO).sqrt());
    assert!(c_c > 1.5 * c_t, "bimodular: c_c {c_c} c_t {c_t}");
    let push = wave_speed(&sys, 0.05, c_c);
    let pull = wave_speed(&sys, -0.05, c_t);
    eprintln!(
        "E_c {:.1} GPa E_t {:.1} GPa; compression wave {push:.0} m/s vs √(E_c/ρ) {c_c:.0} m/s, \
         tension wave {pull:.0} m/s vs √(E_t/ρ) {c_t:.0} m/s",
        e_c / 1e9,
        e_t / 1e9
    );
    assert!((push / c_c - 1.0).abs() < 0.1, "push {push} vs {c_c}");
    assert!((pull / c_t - 1.0).abs() < 0.1, "pull {pull} vs {c_t}");
}

//! The numeric settings of a quasi-static test, through the validation the command line
//! calls (LoadSpec::validate, ModelParams::validate, ModelOptions::validate): twelve
//! f64 from the input. Never a panic; when every check accepts, the test runs on a
//! 40-particle packing and gives a finite strength.
#![no_main]
use dem_fit::dim::Vector;
use dem_fit::loading::{self, LoadSpec, TestKind};
use dem_fit::model::{ModelOptions, ModelParams};
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut f = data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap()));
    let mut next = || f.next().unwrap_or(0.5);
    let mut load = LoadSpec::new(TestKind::Tension);
    load.strain_increment = next();
    load.f_tol_rel = next();
    load.max_strain = next();
    load.peak_strain_factor = next();
    load.stop_fraction = next();
    let (alpha, beta, gamma, density, theta) = (next(), next(), next(), next(), next());
    let mut options = ModelOptions::PAPER;
    options.repulsion_onset = next();
    options.angle_stiffness = next();
    if load.validate().is_err() || options.validate().is_err() {
        return;
    }
    let params = ModelParams { alpha, beta, gamma, r0: 1e-4, options };
    if params.validate().is_err() {
        return;
    }
    // Bounded work per case: a small sample, at most 2000 increments.
    if load.max_strain / load.strain_increment > 2000.0 {
        return;
    }
    let shape = Shape::sized_box(Vector::<2>::repeat(0.01));
    let spec = PackingSpec { theta, protocol: Protocol::Relaxed, seed: 1 };
    let Ok(p) = Packing::<2>::generate(&shape, 40, &spec) else { return };
    let Ok(mut sys) = p.to_system_with(alpha, beta, gamma, density, options) else { return };
    if let Ok(c) = loading::run(&mut sys, Vector::<2>::zeros(), Vector::<2>::repeat(0.01), &load) {
        let s = loading::analyse(&c);
        assert!(s.strength_pa.is_finite() && s.strength_pa >= 0.0, "{s:?}");
    }
});

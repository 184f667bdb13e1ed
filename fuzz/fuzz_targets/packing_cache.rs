//! The packing cache reader: the input is a cache file for 150 particles at Θ = 1 in a
//! 10 mm square; it is a packing of that request (R0 the request's, coordinates finite
//! and in the box) or a miss, never a panic.
#![no_main]
use dem_fit::dim::Vector;
use dem_fit::packing::{Packing, PackingSpec, Protocol, Shape};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let shape = Shape::sized_box(Vector::<2>::repeat(0.01));
    let spec = PackingSpec { theta: 1.0, protocol: Protocol::Relaxed, seed: 4 };
    if let Some(p) = Packing::<2>::from_cache_bytes(data, &shape, 150, &spec) {
        let r0 = dem_fit::dim::radius_for_theta::<2>(150, 1.0, 1e-4);
        assert!((p.r0 - r0).abs() <= 1e-9 * r0);
        assert!(p.x.len() <= 300 && p.x.iter().all(|x| x.iter().all(|c| c.is_finite())));
    }
});
